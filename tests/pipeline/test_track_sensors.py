"""The closed loop's sensor view (pipeline/track/sensors.py): the recording's sensors between the SUV and its controllers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from pipeline.channels import DT
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from pipeline.synth.sensor_errors import A_REAL_CAR, SWITCHED_OFF, VY_LAG_S, VY_SCALE
from pipeline.synth.stage import SynthConfig
from pipeline.synth.vehicle import SuvPlant
from pipeline.track.references import hand_made_course
from pipeline.track.sensors import MeasuredPlant, SensorView, VyEstimator
from tests.helpers.ingested import make_logs

REAL = SensorView(lever_arm=(-1.4, 0.3), vx_scale=1.01, yaw_rate_bias=0.003, vy_lag_s=VY_LAG_S, vy_scale=0.95, vy_bias=0.02)


def test_the_view_of_the_synth_keys_is_none_where_the_recording_logs_the_truth() -> None:
    assert SensorView.from_synth(SynthConfig(**SWITCHED_OFF)) is None
    assert SensorView.from_synth(SynthConfig(recording="clean", **A_REAL_CAR)) is None  # a clean recording has no sensor errors
    view = SensorView.from_synth(SynthConfig(**A_REAL_CAR))
    assert view is not None
    # the per-drive draws at their expected values: the gain's range's middle, biases of either sign 0
    assert (view.lever_arm, view.vx_scale, view.vy_lag_s) == ((-1.4, 0.3), 1.01, VY_LAG_S)
    assert view.vy_scale == pytest.approx(sum(VY_SCALE) / 2) and view.vy_bias == 0.0 and view.yaw_rate_bias == 0.0
    one = SensorView.from_synth(SynthConfig(**{**SWITCHED_OFF, "vx_scale_error": 0.01}))
    assert one == SensorView(vx_scale=1.01)
    # the arm the production profile states (the default) is taken back off; one it does not state stays in
    assert view.declared_lever_arm == (-1.4, 0.3)
    assert SensorView.from_synth(SynthConfig(**A_REAL_CAR, lever_arm_declared=False)).declared_lever_arm == (0.0, 0.0)  # type: ignore[union-attr]
    assert SensorView.from_synth(SynthConfig(**{**SWITCHED_OFF, "ins_lever_arm": (-1.4, 0.3)})) is None  # stated, nothing else: the truth
    arm_only = SensorView.from_synth(SynthConfig(**{**SWITCHED_OFF, "ins_lever_arm": (-1.4, 0.3)}, lever_arm_declared=False))
    assert arm_only == SensorView(lever_arm=(-1.4, 0.3))


def test_a_straight_drive_north_logs_the_ins_point_behind_and_left_and_the_scaled_speed() -> None:
    """Oracle by hand: heading north (yaw pi/2), forward is +y and left is -x, so an INS 1.4 m behind and 0.3 m left
    of the reference point is at (x - 0.3, y - 1.4) on every step."""
    car = MeasuredPlant(SuvPlant(), REAL)
    first = car.reset(10.0, 5.0, np.pi / 2, 20.2, vy=0.02, yaw_rate=0.003)  # the estimator's and the gyro's biases on a truth of 0
    np.testing.assert_allclose(car.plant.state, [10.3, 6.4, np.pi / 2, 20.0, 0.0, 0.0], atol=1e-12)  # the truth the measurement came from
    np.testing.assert_allclose(first[[0, 1, 3]], [10.0, 5.0, 20.2], atol=1e-12)
    for _ in range(50):
        s = car.step(0.0, 0.1)
        true = car.plant.state
        assert abs(true[5]) < 1e-9  # straight: the plant turns nothing
        np.testing.assert_allclose(s[:2], true[:2] + [-0.3, -1.4], atol=1e-9)
        assert s[3] == pytest.approx(1.01 * true[3], rel=1e-12) and s[2] == true[2]


def test_a_stated_arm_gives_the_controllers_the_reference_points_position_in_a_turn() -> None:
    """Oracle: the plant's own state. The INS's point swings sideways in a turn; the arm the profile states, taken back
    off with the (unbiased) heading, leaves the reference point on every step, the other effects as before."""
    stated = SensorView(**{**REAL.__dict__, "declared_lever_arm": REAL.lever_arm})
    car, unstated = MeasuredPlant(SuvPlant(), stated), MeasuredPlant(SuvPlant(), REAL)
    for c in (car, unstated):
        c.reset(0.0, 0.0, 0.3, 12.0)
    swing = 0.0
    for _ in range(150):
        s, u = car.step(2.0, 0.05), unstated.step(2.0, 0.05)
        true = car.plant.state
        np.testing.assert_allclose(s[:2], true[:2], atol=1e-9)
        other = unstated.plant.state  # reset from the same measurement, so another true position
        arm = [-1.4 * np.cos(other[2]) - 0.3 * np.sin(other[2]), -1.4 * np.sin(other[2]) + 0.3 * np.cos(other[2])]
        np.testing.assert_allclose(u[:2] - other[:2], arm, atol=1e-9)
        assert s[3] == pytest.approx(1.01 * true[3], rel=1e-12) and s[5] - true[5] == pytest.approx(0.003, abs=1e-12)
        swing = max(swing, abs(true[2] - 0.3))
    assert swing > 0.5  # it turned: the arm's direction moved


def test_a_constant_yaw_rate_logs_the_gyro_bias_added() -> None:
    car = MeasuredPlant(SuvPlant(), REAL)
    car.reset(0.0, 0.0, 0.0, 12.0)
    for _ in range(200):  # into a steady circle
        s = car.step(1.5, 0.05)
    true = car.plant.state
    assert true[5] > 0.1
    assert s[5] - true[5] == pytest.approx(0.003, abs=1e-12)


def test_the_estimator_step_response_is_the_first_order_lag_closed_form() -> None:
    """Oracle: tau y' = u - y solved in closed form for a vy that steps from 0 to 1 between two 20 ms samples
    (linear between them, then held): y(t) = (t - tau (1 - exp(-t/tau))) / dt on the first step, then
    1 - (1 - y(dt)) exp(-(t - dt) / tau); and, for an input that is not a step, the ODE integrated numerically."""
    tau = VY_LAG_S
    est = VyEstimator(tau, 0.0)
    got = np.array([est.step(1.0) for _ in range(40)])
    t = DT * np.arange(1, 41)
    y1 = 1.0 - tau / DT * (1.0 - np.exp(-DT / tau))
    np.testing.assert_allclose(got, 1.0 - (1.0 - y1) * np.exp(-(t - DT) / tau), rtol=0, atol=1e-13)
    # a sine, linear between its samples, against the ODE integrated at a fine step
    samples = np.sin(2 * np.pi * 0.7 * DT * np.arange(101))
    est = VyEstimator(tau, float(samples[0]))
    got = np.array([est.step(float(u)) for u in samples[1:]])
    ode = solve_ivp(
        lambda s, y: (np.interp(s, DT * np.arange(101), samples) - y) / tau,
        (0.0, 100 * DT),
        [samples[0]],
        t_eval=DT * np.arange(1, 101),
        max_step=DT / 20,
        rtol=1e-10,
        atol=1e-12,
    )
    np.testing.assert_allclose(got, ode.y[0], atol=1e-8)


def test_reset_from_a_measured_state_starts_the_plant_at_the_truth_behind_it() -> None:
    """Round trip: the measured state a reset returns is the state it was given; its truth measures back to it."""
    measured = np.array([3.0, -2.0, 0.7, 15.15, 0.4, 0.25])
    car = MeasuredPlant(SuvPlant(), REAL)
    np.testing.assert_allclose(car.reset(*measured), measured, atol=1e-12)
    true = car.plant.state
    assert true[4] == pytest.approx((0.4 - 0.02) / 0.95, rel=1e-12) and true[5] == pytest.approx(0.247, rel=1e-12)


def test_the_hand_made_course_replayed_through_the_view_is_its_measured_reference() -> None:
    """Oracle: the course driven open loop on the true plant, seen through the view, and the same controls driven
    from its measured first state through the measured plant, must be the same measured states (one estimator, one truth)."""
    true = hand_made_course(preview_steps=20)
    ref = REAL.measured_reference(true)
    assert ref.states.shape == true.states.shape and ref.preview.shape == true.preview.shape
    np.testing.assert_array_equal(ref.controls, true.controls)
    assert np.abs(ref.states[:, :2] - true.states[:, :2]).max() > 1.0  # the lever arm is in it
    car = MeasuredPlant(SuvPlant(), REAL)
    car.reset(*ref.states[0], steer_wheel=float(true.controls[0, 0]), pedal=float(true.controls[0, 1]))  # as the course starts
    np.testing.assert_allclose(car.plant.state, true.states[0], atol=1e-12)
    driven = np.array([car.step(*u) for u in true.controls])
    np.testing.assert_allclose(driven, ref.states[1:], atol=1e-8)
    # the preview continues the same drive (the course's last segment held: steer 0, pedal 0.2) and the same estimator
    np.testing.assert_allclose([car.step(0.0, 0.2) for _ in range(20)], ref.preview, atol=1e-8)


# ---------------------------------------------------------------- `ddk track` through params.yaml's synth keys

# the test window as logged (reference_smoothing_s 0) and the paper's normalisation (episodes zero_centred ()): the pin
# below was taken before either existed
TRACK = {"horizons": [10], "controllers": ["ltv", "pure_pursuit"], "references": 1, "reference_s": 4.0, "reference_smoothing_s": 0.0, "workers": 1}
# metrics.json without the wall-clock timings: a pin of the sensors-off closed loop. First taken (as a sha256) on commit
# 17d2b4a, before the view existed (so then an oracle: the view off changed nothing); renewed on the h/cells branch of
# 4cd5c79 by the change that starts the car at the reference's first controls (docs/2026-12-24-tracking-cells.md), which
# touches no sensor code: since then a regression pin of that commit's sensors-off output, not an independent oracle.
# Its values, not its bytes, since a CPU with AVX-512 gave other last bits (numpy's SIMD math differs by an ulp between
# CPUs, and the closed loop carries it): the file was written from 4cd5c79's output on such a CPU, and every float is
# compared to 1e-6 relative. Its noise_floor entry came with the references' noise floor (pipeline/track/noise.py),
# rewritten from that commit's output after checking the rest still equal to the file before.
TODAY = Path(__file__).parent.parent / "fixtures" / "track" / "sensors_off_metrics.json"


def _track(tmp_path: Path, name: str, synth: dict[str, Any]) -> dict[str, Any]:
    from tests.helpers.cli import ddk

    ep = tmp_path / "ep"
    if not ep.exists():
        make_logs(tmp_path / "in", n_logs=6, rows=240)
        run_episodes(
            tmp_path / "in", ep, EpisodesConfig(seed=3, min_length_s=2.0, pose_horizon=20, window_steps=50, window_stride=20, zero_centred=())
        )
    params = tmp_path / f"{name}.yaml"
    params.write_text(yaml.safe_dump({"track": TRACK, "synth": {k: list(v) if isinstance(v, tuple) else v for k, v in synth.items()}}))
    out = ddk("track", "--episodes", ep, "--out", tmp_path / name, "--params", params)
    assert out.code == 0, out.describe()
    return json.loads((tmp_path / name / "metrics.json").read_text())


def _untimed(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k not in ("step_ms", "solve_ms")}
    return [_untimed(v) for v in value] if isinstance(value, list) else value


def _assert_close(got: Any, want: Any, where: str = "metrics") -> None:
    """got equals want with every float to 1e-6 relative (1e-12 absolute), everything else exactly."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), where
        for k in want:
            _assert_close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(got, bool):
        assert got == pytest.approx(want, rel=1e-6, abs=1e-12), where
    else:
        assert type(got) is type(want) and got == want, where


@pytest.mark.slow  # two `ddk track` runs (LTV-MPC and Pure Pursuit on a test window and the hand-made course): 20 s
def test_track_with_every_sensor_key_off_is_todays_and_with_them_on_sees_the_sensors(tmp_path: Path) -> None:
    off = _track(tmp_path, "off", SWITCHED_OFF)
    # the references against the training envelope came after the pin: the CLI places both (the hand-made course's
    # script brakes at pedal -0.9, beyond anything these logs' drivers did), and the closed loop is the pin's
    envelope = off.pop("envelope")
    assert set(envelope["references"]) == set(off["references"]) and envelope["references"]["hand_made_two_bends"]["range"]["pedal"][0] == -0.9
    assert envelope["box"]["pedal"][0] > -0.9 and envelope["references"]["hand_made_two_bends"]["share_by_quantity"]["pedal"] > 0
    _assert_close(_untimed(off), json.loads(TODAY.read_text()))
    assert "sensors" not in off["plant"]
    on = _track(tmp_path, "on", A_REAL_CAR)
    assert on["plant"]["sensors"]["lever_arm_m"] == [-1.4, 0.3] and "measured" in on["plant"]["sensors"]["scored"]
    assert "seen through the recording's sensors" in on["plant"]["name"]
    assert on["references"] == off["references"]
    # the same references, another car: the test windows' scores move (the controllers see the sensors now)
    ref = off["references"][0]
    assert on["runs"]["ltv"]["10|10"][ref]["mean"] != off["runs"]["ltv"]["10|10"][ref]["mean"]


def _track_text(car: Any, **extra: Any) -> str:
    """The report's track paragraph for one LTV-MPC run on one reference, the plant `car`, `extra` metrics.json keys."""
    from pipeline.artifacts.results import validate
    from pipeline.artifacts.tracking import Tracking, tracking_dict
    from pipeline.report.sections import track_section

    run = {
        "mean": dict.fromkeys(("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"), 0.1),
        "max": dict.fromkeys(("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate"), 0.2),
        "steps": 10,
        "completed": True,
        "fallbacks": {},
    }
    return track_section(validate(Tracking, {**tracking_dict(["r"], {"ltv": {"10|10": {"r": run}}}, [], car.describe()), **extra}, "track"))


def test_the_report_says_where_the_errors_were_scored_when_the_plant_was_seen_through_its_sensors() -> None:
    from pipeline.track.car import suv_car

    for car, said in ((suv_car(), False), (suv_car(sensors=REAL), True)):
        text = _track_text(car)
        assert ("seen through the recording's sensors" in text and "scored on what they measure" in text) == said


def test_the_report_names_the_mpcs_pose_scales_where_they_were_fitted() -> None:
    from pipeline.track.car import suv_car

    assert "fitted scale" not in _track_text(suv_car())
    text = _track_text(suv_car(), pose_scale={"ddk": [0.9906, 1.0758], "ltv": None})
    assert "DDK-MPC s<sub>x</sub> 0.9906, s<sub>y</sub> 1.0758" in text and "LTV-MPC none" in text
    alone = _track_text(suv_car(), pose_scale={"ddk": [0.9906, 1.0758]})  # LTV-MPC did not run
    assert "DDK-MPC s<sub>x</sub> 0.9906" in alone and "LTV-MPC" not in alone.split("fitted scale")[1].split(".")[0]
