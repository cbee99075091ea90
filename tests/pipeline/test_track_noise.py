"""The references' noise floor (pipeline.track.noise): what a car on the true trajectory would score against them.

Oracles: noise drawn here and added to a smooth drive (its own mean |.| and, for P2P, its 2-D length), and a
course driven on the plant itself (no noise: a floor near zero).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.artifacts.results import validate
from pipeline.artifacts.tracking import COLUMNS, Tracking, tracking_dict
from pipeline.report.sections import track_section
from pipeline.track.noise import noise_floor
from pipeline.track.references import hand_made_course

DT = 0.02
SIGMA = np.array([0.02, 0.02, 0.001, 0.02, 0.02, 0.0017])  # the production recording's INS / ESC noise


def _smooth_drive(seconds: float = 10.0) -> np.ndarray:
    t = np.arange(0.0, seconds, DT)
    return np.column_stack([10 * t, 2 * np.sin(0.3 * t), 0.2 * np.sin(0.5 * t), 10 + np.sin(0.7 * t), 0.1 * np.sin(1.1 * t), 0.2 * np.sin(0.9 * t)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_floor_is_the_drawn_noises_mean_magnitude(seed: int) -> None:
    drive = _smooth_drive()
    noise = np.random.default_rng(seed).normal(size=drive.shape) * SIGMA
    f = noise_floor(drive + noise, DT)
    assert f is not None
    want = dict(zip(("yaw", "vx", "vy", "yaw_rate"), np.abs(noise[:, 2:]).mean(axis=0), strict=True))
    want["p2p"] = float(np.hypot(noise[:, 0], noise[:, 1]).mean())
    want["lateral"] = float(np.abs(noise[:, :2]).mean())
    for c in COLUMNS:
        assert f[c] == pytest.approx(want[c], rel=0.08), c


def test_a_course_driven_on_the_plant_has_almost_no_floor_and_a_short_one_none() -> None:
    f = noise_floor(hand_made_course().states, DT)
    assert f is not None and f["p2p"] < 0.002 and f["vy"] < 0.002 and f["yaw_rate"] < 0.001
    assert noise_floor(_smooth_drive(0.9), DT) is None  # shorter than two windows: no floor, not a floor of 0
    with pytest.raises(ValueError, match=r"must be \(T, 6\)"):
        noise_floor(_smooth_drive()[:, :4], DT)


def test_the_metrics_keep_each_references_floor_and_their_mean_and_the_report_shows_them() -> None:
    run = {"mean": dict.fromkeys(COLUMNS, 0.02), "max": dict.fromkeys(COLUMNS, 0.1), "steps": 10, "completed": True, "fallbacks": {}}
    noise = {"a": dict.fromkeys(COLUMNS, 0.01), "b": dict.fromkeys(COLUMNS, 0.004)}
    d = tracking_dict(["a", "b"], {"ltv": {"30|30": {"a": run, "b": run}}}, [], noise=noise)
    assert d["noise_floor"]["mean"] == pytest.approx(dict.fromkeys(COLUMNS, 0.007))
    text = track_section(validate(Tracking, d, "metrics.json"))
    assert "a car that drove the true trajectory exactly would score this much" in text
    assert "| **mean** (Table IX's mean rows) | **0.0070** |" in text
    assert "noise_floor" not in tracking_dict(["a"], {"ltv": {"30|30": {"a": run}}}, [])  # none given, none stored


def test_the_track_stage_stores_a_floor_only_when_every_reference_has_one() -> None:
    from pipeline.track.controllers import TrackConfig
    from pipeline.track.loop import run_track
    from pipeline.track.references import Reference

    course = hand_made_course(preview_steps=20)
    cfg = TrackConfig(horizons=(10,), references=0, controllers=("pure_pursuit",), compare_outputs=False)
    metrics, _ = run_track([course], cfg)
    assert set(metrics["noise_floor"]["references"]) == {course.name}
    short = Reference("short", course.states[:30], course.states[30:50], course.controls[:29])  # 0.6 s
    metrics, _ = run_track([course, short], cfg)
    assert "noise_floor" not in metrics  # a floor of 0 for the short one would read as a reference without noise


def test_smoothing_passes_a_cubic_unchanged_and_keeps_yaw_on_its_branch() -> None:
    from pipeline.track.noise import smooth

    t = np.arange(0.0, 3.0, DT)
    cubic = np.column_stack([5 * t + 0.1 * t**3, 0.3 * t**2, 3.0 + 0.5 * t - 0.02 * t**3, 10 - t, 0.1 * t**2 - 0.01 * t**3, 0.05 * t])
    logged = cubic.copy()
    logged[:, 2] = np.angle(np.exp(1j * cubic[:, 2]))  # wrapped: it jumps by -2 pi where it crosses pi
    out = smooth(logged, DT)
    np.testing.assert_allclose(out, logged, atol=1e-9)  # the fit reproduces a cubic; yaw back on the logged branch
    with pytest.raises(ValueError, match="shorter than the 0.5 s smoothing window"):
        smooth(logged[:20], DT)


@pytest.mark.parametrize("seed", [0, 1])
def test_smoothing_leaves_the_share_of_white_noise_a_projection_keeps(seed: int) -> None:
    """A least-squares fit over n samples keeps white noise's variance times its centre weight h0 (the sum of its
    squared weights): in the interior the smoothed drive is off the clean one by sqrt(h0) of the noise."""
    from scipy.signal import savgol_coeffs

    from pipeline.track.noise import smooth

    drive = _smooth_drive(30.0)
    noise = np.random.default_rng(seed).normal(size=drive.shape) * SIGMA
    err = (smooth(drive + noise, DT) - drive)[12:-12]
    keep = np.sqrt(savgol_coeffs(25, 3)[12])
    for c in (0, 1, 3, 4, 5):
        assert np.std(err[:, c]) == pytest.approx(keep * SIGMA[c], rel=0.15), c


def test_a_smoothed_reference_keeps_its_log_and_the_stage_says_what_it_took_away() -> None:
    from pipeline.errors import ConfigError
    from pipeline.track.controllers import TrackConfig
    from pipeline.track.loop import run_track
    from pipeline.track.references import Reference

    course = hand_made_course(preview_steps=20)
    noise = np.random.default_rng(5).normal(size=(len(course.states) + 20, 6)) * SIGMA
    noisy = Reference("noisy", course.states + noise[:-20], course.preview + noise[-20:], course.controls)
    assert noisy.smoothed(0.0) is noisy
    ref = noisy.smoothed(0.5)
    assert ref.logged is noisy.states and ref.states.shape == noisy.states.shape and ref.preview.shape == noisy.preview.shape
    assert np.abs(ref.states - course.states)[:, 4].mean() < 0.5 * np.abs(noise[:, 4]).mean()  # closer to the drive than the log
    np.testing.assert_array_equal(ref.controls, noisy.controls)
    with pytest.raises(ConfigError, match="track.reference_smoothing_s 5.0: reference noisy"):
        Reference("noisy", noisy.states[:100], noisy.preview, noisy.controls).smoothed(5.0)

    cfg = TrackConfig(horizons=(10,), references=0, controllers=("pure_pursuit",), compare_outputs=False)
    metrics, _ = run_track([course, ref], cfg)
    assert metrics["reference_smoothing_s"] == 0.5
    # the floor is the log's noise (what the smoothing took away), not the smoothed reference's (about none)
    assert metrics["noise_floor"]["references"]["noisy"]["vy"] == pytest.approx(np.abs(noise[:, 4]).mean(), rel=0.1)
    text = track_section(validate(Tracking, metrics, "metrics.json"))
    assert "smoothed before the controllers tracked them" in text and "over 0.5 s" in text
    assert "reference_smoothing_s" not in run_track([course, noisy], cfg)[0]  # none smoothed: none recorded


def test_a_smoothing_window_too_short_for_its_cubic_is_refused_in_one_line() -> None:
    from pipeline.errors import ConfigError
    from pipeline.track.references import Reference

    course = hand_made_course(preview_steps=20)
    with pytest.raises(ConfigError, match=r"track.reference_smoothing_s 0.05: reference c: a 0.05 s window holds 3 sample\(s\)"):
        Reference("c", course.states, course.preview, course.controls).smoothed(0.05)
