"""Steering excitation in the synthetic drives, read back from the recorded CAN logs (python-can + cantools):
the excited drive's steering carries steps a human driver does not make, inside the tyres' linear range;
the other drives are the same bytes as without excitation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.synth import SynthConfig
from tests.helpers.synth_logs import decoded, synth_runs

RUN: dict[str, Any] = dict(seed=3, episodes=2, duration_s=60.0, workers=1, recording="clean")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[float, tuple[Path, dict]]:
    return synth_runs(tmp_path_factory, RUN, "excitation", (0.0, 2.0))


def _steering(folder: Path, episode: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, steering-wheel angle [rad]) as the SAS sensor put it on the bus."""
    t, deg = decoded(folder, episode, "SAS_Status", ["SteeringWheelAngle"]).T
    return t, np.deg2rad(deg)


def _band_rms(t: np.ndarray, x: np.ndarray, lo: float, hi: float) -> float:
    """RMS of the detrended signal's content between lo and hi [Hz] (Parseval on its rfft; sampled evenly)."""
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    spectrum = np.fft.rfft(x)
    f = np.fft.rfftfreq(x.size, float(np.median(np.diff(t))))
    weight = np.where((f == 0) | (f == f[-1]), 1.0, 2.0)  # one-sided: every bin but DC and Nyquist counts twice
    band = (f >= lo) & (f < hi)
    return float(np.sqrt(np.sum(weight[band] * np.abs(spectrum[band]) ** 2)) / x.size)


def test_only_the_excited_drive_changes(runs) -> None:
    (off, m_off), (on, m_on) = runs[0.0], runs[2.0]
    # recording.json names the excited drives; with none it is what it was before excitation existed
    assert "excited_drives" not in m_off and "excitation" not in m_off["config"] and m_on["excited_drives"] == ["suv_001"]
    assert (off / "logs/suv_000.blf").read_bytes() == (on / "logs/suv_000.blf").read_bytes()
    assert (off / "logs/suv_001.blf").read_bytes() != (on / "logs/suv_001.blf").read_bytes()
    assert m_on["config"]["excitation"] == 2.0


def test_excited_steering_has_steps_a_driver_does_not_make(runs) -> None:
    (off, _), (on, _) = runs[0.0], runs[2.0]
    t0, sw0 = _steering(off, "suv_001")
    t1, sw1 = _steering(on, "suv_001")
    # The driver's own steering is slow; the steps put content into 0.5-3 Hz, around the yaw mode
    # (the same drive: 0.04 rad without, 0.15 rad with 2 m/s^2).
    rms0, rms1 = _band_rms(t0, sw0, 0.5, 3.0), _band_rms(t1, sw1, 0.5, 3.0)
    assert rms1 > 3 * rms0 and rms1 > 0.1, (rms0, rms1)
    # Steps: the steering wheel turned fast (> 4 rad/s; ISO 7401 asks 200-500 deg/s), which this drive's
    # driver alone never does.
    fast0 = np.mean(np.abs(np.diff(sw0) / np.diff(t0)) > 4.0)
    fast1 = np.mean(np.abs(np.diff(sw1) / np.diff(t1)) > 4.0)
    assert fast0 < 0.001 and fast1 > 0.01, (fast0, fast1)


def test_excitation_stays_in_the_tyres_linear_range(runs) -> None:
    on, m = runs[2.0]
    truth = pd.read_parquet(on / m["episodes"][1]["truth"])
    # Lateral acceleration of the body (v_x r + dv_y/dt): well below the tyres' limit (mu 0.9, 8.8 m/s^2).
    ay = truth.vx * truth.yaw_rate + np.gradient(truth.vy, truth.t)
    assert np.abs(ay).max() < 5.0
    assert np.abs(truth.steer).max() < 8.0  # inside the rack (8.32 rad at the steering wheel)


def test_bad_excitation_is_rejected(tmp_path: Path) -> None:
    from pipeline.cli import app

    with pytest.raises(ValueError, match="excitation"):
        SynthConfig(excitation=-1.0)
    params = tmp_path / "params.yaml"
    params.write_text("synth:\n  episodes: 1\n  duration_s: 3\n  workers: 1\n  excitation: -1\n")
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "excitation" in res.output
