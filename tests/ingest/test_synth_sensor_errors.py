"""The production recording's sensors that disagree (pipeline/synth/sensor_errors.py), through the real ingest.

Oracles: the simulator's truth at the reference point (truth/<episode>.parquet) and plain geometry and
statistics written here: the logged position minus the truth is the lever arm rotated by the true yaw; the
logged vx over the true vx is the scale; the yaw rate minus the truth is the bias; the cross-correlation of the
logged vy with the truth peaks at the estimator's lag. Each effect's value comes from recording.json, which
must state it. Switched off, an effect gives back the recording as it was before the effects existed: all off,
the logs are byte for byte those of commit 91484a4 (hashes below) and the truth's values theirs to rounding (a
fingerprint: the simulator's floats move by an ulp from one CPU's numpy to another's); one off, the columns it
touches are those of the all-off recording and no others.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, cast

import can
import cantools
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.artifacts.synth import read_synth
from pipeline.channels import STATE
from pipeline.episodes import biases
from pipeline.episodes.stage import split_runs
from pipeline.ingest.stage import IngestConfig, run_ingest
from pipeline.synth.sensor_errors import A_REAL_CAR, SWITCHED_OFF
from pipeline.synth.stage import SynthConfig, run_synth

ALL_OFF: dict[str, Any] = SWITCHED_OFF
DEG = np.pi / 180
INS_XY_SIGMA = 0.02  # [m] the INS's position noise (the production recording's, before the effects)
INS_V_SIGMA = 0.02  # [m/s] its velocity noise
ESC_YAW_RATE_SIGMA = 0.1 * DEG  # [rad/s] the ESC's yaw-rate noise


def _synth(d: Path, duration_s: float, fmt: str = "log", **switches: Any) -> dict:
    """A drive with the effects on (or `switches`), the profile not stating the arm: ingest keeps the INS's point."""
    base = {"seed": 5, "episodes": 1, "duration_s": duration_s, "format": fmt, "workers": 1, "recording": "production", "lever_arm_declared": False}
    cfg = SynthConfig(**{**base, **A_REAL_CAR, **switches})
    return run_synth(cfg, d)


@pytest.fixture(scope="module")
def on(tmp_path_factory: pytest.TempPathFactory) -> tuple[pd.DataFrame, dict]:
    """A 40 s drive with every effect on (a real car's values), ingested, joined row for row with the truth."""
    d = tmp_path_factory.mktemp("errors_on")
    manifest = _synth(d, 40.0)
    (rep,) = run_ingest([d / "logs"], d / "suv_production.dbc", d / "suv_production_profile.yaml", d / "out", IngestConfig(workers=1))["logs"]
    ep = manifest["episodes"][0]
    assert abs(rep["sources"]["ins"]["offset_s"] - ep["ins_clock_offset_s"]) < 0.002  # the bias does not move the clock estimate
    truth = read_synth(d).truth(read_synth(d).recording.episodes[0]).to_pandas()  # the oracles' path to the truth
    df = pd.read_parquet(rep["output"])
    key = lambda f: f.assign(k=np.round(f["t"] / 0.02).astype(int))  # noqa: E731
    return key(df).merge(key(truth), on="k", suffixes=("", "_true")), ep


def test_the_manifest_states_each_effect_as_a_real_car_would_have_it(on) -> None:
    _, ep = on
    e = ep["sensor_errors"]
    assert e["lever_arm_m"] == [-1.4, 0.3] and 1.0 <= np.hypot(*e["lever_arm_m"]) <= 2.0
    assert 0.01 <= e["vy_lag_s"] <= 0.2 and 0.9 <= e["vy_scale"] < 1.0 and abs(e["vy_bias"]) <= 0.05 and e["vy_noise"] > 0
    assert e["vx_scale"] == pytest.approx(1.01)
    assert 0.0015 <= abs(e["yaw_rate_bias"]) <= 0.003


def test_the_ins_position_is_the_lever_arm_rotated_by_the_true_yaw(on) -> None:
    j, ep = on
    fwd, left = ep["sensor_errors"]["lever_arm_m"]
    # the arm in the map frame, from the true yaw: (fwd, left) turned counter-clockwise by yaw
    arm = (fwd + 1j * left) * np.exp(1j * j["yaw_true"].to_numpy())
    dx, dy = (j["x"] - j["x_true"]).to_numpy(), (j["y"] - j["y_true"]).to_numpy()
    assert np.abs(dx + 1j * dy).min() > 1.0  # the logged position is never the reference point's
    res = (dx + 1j * dy) - arm
    # what is left is the INS's noise (and the 50 Hz rows' interpolation: mm at these speeds)
    assert np.sqrt(np.mean(res.real**2)) < 1.2 * INS_XY_SIGMA and np.sqrt(np.mean(res.imag**2)) < 1.2 * INS_XY_SIGMA
    assert np.abs(res).max() < 6 * INS_XY_SIGMA


def test_vx_reads_the_tyre_radius_scale(on) -> None:
    j, ep = on
    ratio = float(np.sum(j["vx"] * j["vx_true"]) / np.sum(j["vx_true"] ** 2))  # least squares through 0
    assert ratio == pytest.approx(ep["sensor_errors"]["vx_scale"], abs=0.001)
    assert np.sqrt(np.mean((j["vx"] - ratio * j["vx_true"]) ** 2)) < 1.2 * INS_V_SIGMA


def test_the_yaw_rate_carries_the_gyro_bias(on) -> None:
    j, ep = on
    err = (j["yaw_rate"] - j["yaw_rate_true"]).to_numpy()
    assert np.mean(err) == pytest.approx(ep["sensor_errors"]["yaw_rate_bias"], abs=3 * ESC_YAW_RATE_SIGMA / np.sqrt(len(err)) + 1e-4)
    assert np.std(err) < 1.3 * ESC_YAW_RATE_SIGMA


def test_the_episodes_bias_fit_finds_the_recordings_biases(on) -> None:
    """episodes.sensor_biases' fit (pipeline.episodes.biases) on the ingested drive, its x/y moved to the reference
    point by the arm recording.json states: the gyro's bias and the vy estimator's, as the recording drew them."""
    j, ep = on
    e = ep["sensor_errors"]
    fwd, left = e["lever_arm_m"]
    yaw = j["yaw"].to_numpy()
    frame = j[["t", "segment", *STATE]].copy()
    frame["x"] -= np.cos(yaw) * fwd - np.sin(yaw) * left
    frame["y"] -= np.sin(yaw) * fwd + np.cos(yaw) * left
    runs, _ = split_runs("drive", frame)  # the gap-free runs the stage fits on
    fit = biases.estimate([r.frame[list(STATE)].to_numpy(np.float64) for r in runs], min_windows=10)
    assert fit.yaw_rate == pytest.approx(e["yaw_rate_bias"], abs=4 * fit.yaw_rate_se + 1e-5)
    assert fit.vy == pytest.approx(e["vy_bias"], abs=4 * fit.vy_se + 2e-3)
    assert fit.vx_scale == pytest.approx(1 / e["vx_scale"], abs=2e-3)


def test_vy_lags_the_truth_by_the_estimators_lag(on) -> None:
    j, ep = on
    e = ep["sensor_errors"]
    t, vy = j["t"].to_numpy(), j["vy"].to_numpy()
    tt, true_vy = j["t_true"].to_numpy(), j["vy_true"].to_numpy()
    lags = np.arange(0.0, 0.5, 0.005)
    corr = [np.corrcoef(vy, np.interp(t - lag, tt, true_vy))[0, 1] for lag in lags]
    peak = float(lags[int(np.argmax(corr))])
    # a first-order lag delays a signal much slower than itself by its time constant
    assert peak == pytest.approx(e["vy_lag_s"], abs=0.04), peak
    gain, offset = np.polyfit(np.interp(t - peak, tt, true_vy), vy, 1)
    assert gain == pytest.approx(e["vy_scale"], abs=0.04) and offset == pytest.approx(e["vy_bias"], abs=0.015)


# The production recording at commit 91484a4, before these effects: run_synth(SynthConfig(seed=5, episodes=1,
# duration_s=6.0, format=F, workers=1, recording="production"), d); sha256 of each log file (python-can 4.6.1). Their
# values are quantised to the DBC's and the CSV's resolution, so the bytes hold on any CPU.
BEFORE_SHA256 = {
    "blf": {
        "logs/suv_000/suv_000.blf": "5c727820e07954fdade0edf09c49c715398427a104e4df6450773eff04d14cbe",
        "logs/suv_000/suv_000_ins.csv": "3458613894d26e0c8fafecdc12763e60ca09f861b321987cae9144b4e4d91b7a",
    },
    "log": {
        "logs/suv_000/suv_000.log": "1dc0072852599b2ba6bc1455ea4435ce73b3e141bf8a38018e0224aba854afee",
        "logs/suv_000/suv_000_ins.csv": "3458613894d26e0c8fafecdc12763e60ca09f861b321987cae9144b4e4d91b7a",
    },
}
# The truth of the same drive (truth/suv_000.parquet, float64 states, both formats): per column (sum, sum of |v|,
# sum of v_k cos k). Its file's sha256 was pinned too (a46198a6...) until a CPU with AVX-512 gave other last bits:
# numpy's SIMD sin / exp differ by an ulp between CPUs, so the simulator's floats do. Taken on such a CPU from this
# test's drive, whose logs still hash as above (as they did on 91484a4), so the truth they quantise is that
# commit's; compared to 1e-9 of each column's sum of |v| (ulps stay near 1e-16 relative).
BEFORE_TRUTH = {
    "t": (168535.92, 168535.92, -242.86482922056769),
    "x": (367649.1553828796, 367649.1553828796, -524.5202245801876),
    "y": (370390.3138971819, 370390.3138971819, -520.7154154974226),
    "yaw": (-215.57553440291298, 215.57553440291298, 0.30515634318884094),
    "vx": (338.2865800707754, 338.2865800707754, -2.0733923203411813),
    "vy": (0.0009115987804409016, 0.15079660558626284, 0.0005644416051181006),
    "yaw_rate": (0.00046906006285486876, 0.09910259512221177, 0.0003706460440287161),
    "steer": (-0.01850049011896418, 2.7265237191098555, 0.009970588888193707),
    "pedal": (19.155026205938682, 52.15502620593869, -0.0886754039963161),
}


BEFORE_TRUTH_META = {
    "episode": "suv_000",
    "drive": "logs/suv_000",
    "longitudinal": "pedal",
    "clock": "CAN boot clock",
    "kind": "ground truth (tests/oracles only)",
}


def _fingerprint(path: Path) -> dict[str, tuple[float, float, float]]:
    table = pd.read_parquet(path)
    w = np.cos(np.arange(len(table)))
    return {c: (float(v.sum()), float(np.abs(v).sum()), float(v @ w)) for c, v in ((c, table[c].to_numpy(np.float64)) for c in table.columns)}


def test_the_effects_are_deterministic_and_the_pool_changes_no_byte(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    run_synth(SynthConfig(seed=5, episodes=2, duration_s=6.0, format="log", workers=1, recording="production", **A_REAL_CAR), a)
    run_synth(SynthConfig(seed=5, episodes=2, duration_s=6.0, format="log", workers=2, recording="production", **A_REAL_CAR), b)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)
    rec = read_synth(a).recording
    e0, e1 = (cast(dict, e.sensor_errors) for e in rec.episodes)
    assert e0["yaw_rate_bias"] != e1["yaw_rate_bias"] and e0["vy_bias"] != e1["vy_bias"]  # drawn per drive


@pytest.mark.parametrize("fmt", ["blf", "log"])
def test_all_effects_off_is_the_recording_before_them(tmp_path: Path, fmt: str) -> None:
    m = _synth(tmp_path, 6.0, fmt, **ALL_OFF)
    for rel, sha in BEFORE_SHA256[fmt].items():
        assert hashlib.sha256((tmp_path / rel).read_bytes()).hexdigest() == sha, rel
    truth = _fingerprint(tmp_path / "truth" / "suv_000.parquet")
    assert list(truth) == list(BEFORE_TRUTH)
    assert json.loads(pq.read_schema(tmp_path / "truth" / "suv_000.parquet").metadata[b"ddk"]) == BEFORE_TRUTH_META
    for c, (total, size, wave) in BEFORE_TRUTH.items():
        assert truth[c][0] == pytest.approx(total, abs=1e-9 * size) and truth[c][2] == pytest.approx(wave, abs=1e-9 * size), c
        assert truth[c][1] == pytest.approx(size, rel=1e-9), c
    assert m["episodes"][0]["sensor_errors"] == {
        "lever_arm_m": [0.0, 0.0],
        "vy_lag_s": 0.0,
        "vy_scale": 1.0,
        "vy_bias": 0.0,
        "vy_noise": 0.0,
        "vx_scale": 1.0,
        "yaw_rate_bias": 0.0,
    }


def _columns(d: Path, m: dict) -> dict[str, np.ndarray]:
    """The INS export's columns and the ESC messages' payloads, as python-can and pandas read them."""
    ep = m["episodes"][0]
    ins = pd.read_csv(d / ep["ins"])
    db = cast(cantools.database.can.Database, cantools.database.load_file(str(d / "suv_production.dbc")))
    ids = {db.get_message_by_name(n).frame_id: n for n in ("ESC_Dynamics", "ESC_WheelSpeeds")}
    payload: dict[str, list[bytes]] = {n: [] for n in ids.values()}
    for msg in can.LogReader(str(d / ep["log"])):
        if msg.channel == "can0" and msg.is_rx and not msg.is_extended_id and msg.arbitration_id in ids:
            payload[ids[msg.arbitration_id]].append(bytes(msg.data))
    out = {c: ins[c].to_numpy() for c in ins.columns}
    out.update({n: np.array(p) for n, p in payload.items()})
    return out


# what each switch touches: INS columns and ESC payloads (Speed2D is the INS's |v| and follows vx and vy)
TOUCHES = {
    "ins_lever_arm": {"Latitude (deg)", "Longitude (deg)"},
    "vy_estimator": {"VelLateral (m/s)", "Speed2D (m/s)"},
    "vx_scale_error": {"VelForward (m/s)", "Speed2D (m/s)", "ESC_WheelSpeeds"},
    "yaw_rate_bias": {"ESC_Dynamics"},
}


@pytest.fixture(scope="module")
def off(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    d = tmp_path_factory.mktemp("errors_off")
    return _columns(d, _synth(d, 8.0, **ALL_OFF))


@pytest.fixture(scope="module")
def all_on(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    d = tmp_path_factory.mktemp("errors_all_on")
    return _columns(d, _synth(d, 8.0))


@pytest.mark.parametrize("switch", list(TOUCHES))
def test_each_switch_alone_gives_back_its_channels(tmp_path: Path, off: dict[str, np.ndarray], all_on: dict[str, np.ndarray], switch: str) -> None:
    only_this_off = _columns(tmp_path, _synth(tmp_path, 8.0, **{switch: ALL_OFF[switch]}))
    touched_by_others = set().union(*(v for k, v in TOUCHES.items() if k != switch))
    for col, before in off.items():
        if col in TOUCHES[switch] and col not in touched_by_others:
            assert np.array_equal(only_this_off[col], before), (switch, col)  # switched off: as before the effects
            assert not np.array_equal(all_on[col], before), (switch, col)  # switched on, it was not
        elif col not in set().union(*TOUCHES.values()):
            assert np.array_equal(only_this_off[col], before) and np.array_equal(all_on[col], before), (switch, col)


@pytest.mark.parametrize("written_by", ["synth", "hand"])
def test_a_profile_that_declares_the_lever_arm_gets_the_reference_points_position(tmp_path: Path, written_by: str) -> None:
    """The car's own profile states where the INS sits (`synth.lever_arm_declared`, the default), or the user who
    knows it says so by hand: either way ingest gives the reference point's x/y."""
    from pipeline.profile.load import load_profile
    from pipeline.synth.stage import PRODUCTION_PROFILE_PATH

    m = _synth(tmp_path, 40.0, **{**ALL_OFF, "ins_lever_arm": (-1.4, 0.3), "lever_arm_declared": written_by == "synth"})
    ep = m["episodes"][0]
    written = tmp_path / "suv_production_profile.yaml"
    if written_by == "synth":
        profile = written
        assert m["config"]["lever_arm_declared"] is True
    else:
        assert written.read_bytes() == PRODUCTION_PROFILE_PATH.read_bytes()  # not declared: the packaged profile as it is
        profile = tmp_path / "with_arm.yaml"
        profile.write_text(written.read_text() + "position_lever_arm: {forward: -1.4, left: 0.3}\n")
    assert load_profile(profile).position_lever_arm == (-1.4, 0.3)
    (rep,) = run_ingest([tmp_path / "logs"], tmp_path / "suv_production.dbc", profile, tmp_path / "out", IngestConfig(workers=1))["logs"]
    truth = pd.read_parquet(tmp_path / ep["truth"])
    key = lambda f: f.assign(k=np.round(f["t"] / 0.02).astype(int))  # noqa: E731
    j = key(pd.read_parquet(rep["output"])).merge(key(truth), on="k", suffixes=("", "_true"))
    assert len(j) > 1500
    for ch in ("x", "y"):
        err = (j[ch] - j[ch + "_true"]).to_numpy()
        # the INS's noise, and the logged yaw's (0.05 deg x 1.4 m = 1 mm) in the arm's direction
        assert np.sqrt(np.mean(err**2)) < 1.2 * INS_XY_SIGMA and np.abs(err).max() < 6 * INS_XY_SIGMA, ch


def test_without_an_arm_the_profile_and_the_recording_are_as_before_the_declaration(tmp_path: Path) -> None:
    """Nothing to declare: the packaged profile byte for byte and no `lever_arm_declared` in recording.json."""
    from pipeline.synth.stage import PRODUCTION_PROFILE_PATH

    m = _synth(tmp_path, 6.0, **{**ALL_OFF, "lever_arm_declared": True})
    assert (tmp_path / "suv_production_profile.yaml").read_bytes() == PRODUCTION_PROFILE_PATH.read_bytes()
    assert "lever_arm_declared" not in m["config"] and "lever_arm_declared" not in json.loads((tmp_path / "recording.json").read_text())["config"]


def test_a_lever_arm_without_its_left_part_is_refused(tmp_path: Path) -> None:
    from pipeline.errors import ProfileError
    from pipeline.profile.load import load_profile
    from pipeline.synth.stage import PRODUCTION_PROFILE_PATH

    profile = tmp_path / "p.yaml"
    profile.write_text(PRODUCTION_PROFILE_PATH.read_text() + "position_lever_arm: {forward: -1.4}\n")
    with pytest.raises(ProfileError, match=r"p.yaml.*position_lever_arm.left"):
        load_profile(profile)
