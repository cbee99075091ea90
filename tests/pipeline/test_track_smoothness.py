"""pipeline.track.smoothness against signals whose rate and spectrum are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.track.smoothness import high_frequency_fraction, rate_rms, smoothness

DT = 0.02  # the control step: 50 Hz, so the Nyquist frequency is 25 Hz
T = 1500  # 30 s; a sine of k / 30 Hz then lies on an rfft bin


@pytest.mark.parametrize(("freq_hz", "expected"), [(6.0, 1.0), (0.5, 0.0), (2.5, 1.0), (1.5, 0.0)])
def test_a_pure_sine_lies_wholly_above_or_below_the_cutoff(freq_hz: float, expected: float) -> None:
    t = np.arange(T) * DT
    u = 0.3 * np.sin(2 * np.pi * freq_hz * t) + 0.7  # the offset is no oscillation: detrended away
    assert high_frequency_fraction(u, DT) == pytest.approx(expected, abs=1e-3)


def test_two_sines_split_the_power_by_their_squared_amplitudes() -> None:
    t = np.arange(T) * DT
    # power ~ amplitude^2: 1^2 below 2 Hz, 0.5^2 above -> 0.25 / 1.25 = 0.2 above
    u = np.sin(2 * np.pi * 0.4 * t) + 0.5 * np.sin(2 * np.pi * 6.0 * t)
    assert high_frequency_fraction(u, DT) == pytest.approx(0.2, abs=2e-3)


def test_a_ramp_has_its_slope_as_rate_rms_and_no_high_frequency_power() -> None:
    # 0.1 rad per step over 0.02 s: 5 rad/s every step, so the RMS is 5
    u = 0.1 * np.arange(200)
    assert rate_rms(u, DT) == pytest.approx(5.0)
    assert high_frequency_fraction(u, DT) == 0.0


def test_an_alternating_signal_has_its_step_over_dt_as_rate_rms() -> None:
    # +-0.01 each step: |du| = 0.02 every step -> 0.02 / 0.02 = 1 rad/s; all its power at 25 Hz
    u = 0.01 * (-1.0) ** np.arange(400)
    assert rate_rms(u, DT) == pytest.approx(1.0)
    assert high_frequency_fraction(u, DT) == pytest.approx(1.0, abs=1e-4)  # the detrend removes a little of it (its linear fit)


def test_a_run_of_one_control_step_is_smooth_by_definition() -> None:
    assert smoothness(np.array([[0.3, -0.2]]), DT) == {"steer_rate_rms": 0.0, "steer_hf": 0.0, "pedal_rate_rms": 0.0, "pedal_hf": 0.0}


def test_steer_and_pedal_are_measured_from_their_own_columns() -> None:
    t = np.arange(T) * DT
    controls = np.column_stack([np.sin(2 * np.pi * 6.0 * t), np.sin(2 * np.pi * 0.5 * t)])
    m = smoothness(controls, DT)
    assert m["steer_hf"] == pytest.approx(1.0, abs=1e-3)
    assert m["pedal_hf"] == pytest.approx(0.0, abs=1e-3)
    # RMS of a sine's derivative A w cos(w t) is A w / sqrt(2); the first difference is close at 50 Hz
    assert m["pedal_rate_rms"] == pytest.approx(2 * np.pi * 0.5 / np.sqrt(2), rel=1e-2)


def test_table_ix_rows_hold_the_mean_and_max_smoothness_over_the_references() -> None:
    from pipeline.artifacts.tracking import SMOOTHNESS, tracking_dict
    from pipeline.track.smoothness import METRICS

    assert SMOOTHNESS == METRICS  # the artifact's columns are the ones each run measures

    def run(s: float) -> dict:
        err = dict.fromkeys(("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"), 0.1)
        return {
            "mean": err,
            "max": err,
            "steps": 10,
            "completed": True,
            "fallbacks": {},
            "smoothness": {k: s * (i + 1) for i, k in enumerate(METRICS)},
        }

    row = tracking_dict(["a", "b"], {"ddk": {"30|30": {"a": run(1.0), "b": run(3.0)}}}, [])["table_ix"][0]
    assert row["smoothness"]["mean"] == {"steer_rate_rms": 2.0, "steer_hf": 4.0, "pedal_rate_rms": 6.0, "pedal_hf": 8.0}
    assert row["smoothness"]["max"] == {"steer_rate_rms": 3.0, "steer_hf": 6.0, "pedal_rate_rms": 9.0, "pedal_hf": 12.0}
    # metrics written before the columns existed: the row has none, not zeros
    old = {k: v for k, v in run(1.0).items() if k != "smoothness"}
    assert tracking_dict(["a"], {"ddk": {"30|30": {"a": old}}}, [])["table_ix"][0]["smoothness"] == {}
