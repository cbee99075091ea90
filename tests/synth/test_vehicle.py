"""Physics oracles for the two-track SUV model."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.synth.vehicle import G, SuvPlant, VehicleParams

P = VehicleParams()


def _hold_speed(plant: SuvPlant, sw: float, v: float, seconds: float) -> np.ndarray:
    s = plant.state
    for _ in range(int(seconds / 0.02)):
        s = plant.step(sw, float(np.clip(0.6 * (v - s[3]) + 0.03, -1, 1)))
    return s


@pytest.mark.parametrize("v, sw", [(10.0, 0.5), (20.0, 0.25), (27.0, 0.12)])
def test_steady_cornering_matches_linear_bicycle_gain(v: float, sw: float) -> None:
    plant = SuvPlant()
    plant.reset(0.0, 0.0, 0.0, v)
    s = _hold_speed(plant, sw, v, 20.0)
    ay = plant.outputs(sw)["ay"]
    assert abs(ay) < 2.5  # the linear range
    delta = sw / P.steering_ratio
    expected = s[3] / (P.wheelbase + P.understeer_gradient() * s[3] ** 2) * delta
    assert s[5] == pytest.approx(expected, rel=0.03)


def test_understeer_is_nonlinear_at_high_lateral_acceleration() -> None:
    # Well past the linear range the yaw rate falls clearly below the linear gain.
    v, sw = 15.0, 3.0
    plant = SuvPlant()
    plant.reset(0.0, 0.0, 0.0, v)
    s = _hold_speed(plant, sw, v, 15.0)
    linear = s[3] / (P.wheelbase + P.understeer_gradient() * s[3] ** 2) * sw / P.steering_ratio
    assert s[5] < 0.8 * linear


def test_coast_down_follows_drag_and_rolling_resistance() -> None:
    v0, seconds = 25.0, 30.0
    plant = SuvPlant()
    plant.reset(0.0, 0.0, 0.0, v0)
    for _ in range(int(seconds / 0.02)):
        s = plant.step(0.0, 0.0)
    a = 0.5 * P.rho_air * P.cd_a
    c = P.c_rr * P.mass * G
    k = np.sqrt(a / c)
    expected = np.tan(np.arctan(v0 * k) - np.sqrt(a * c) * seconds / P.mass) / k
    assert s[3] == pytest.approx(expected, rel=2e-3)
    assert s[3] < v0 - 3.0
    assert abs(s[1]) < 1e-9 and abs(s[5]) < 1e-12


def test_friction_limit_caps_lateral_acceleration() -> None:
    plant = SuvPlant()
    plant.reset(0.0, 0.0, 0.0, 20.0)
    peak = 0.0
    for k in range(200):
        sw = min(k / 100, 1.0) * P.max_steering_wheel
        plant.step(sw, 0.0)
        peak = max(peak, abs(plant.outputs(sw)["ay"]))
    assert 0.8 * P.mu * G < peak <= P.mu * G


def test_brake_holds_at_standstill_and_throttle_accelerates() -> None:
    plant = SuvPlant()
    plant.reset(0.0, 0.0, 0.0, 5.0)
    for _ in range(250):
        s = plant.step(2.0, -0.4)
    x_stop = s[0]
    for _ in range(250):
        s = plant.step(2.0, -0.4)
    assert abs(s[3]) < 1e-3 and abs(s[0] - x_stop) < 1e-3
    for _ in range(250):
        s = plant.step(0.0, 0.5)
    assert 5.0 < s[3] < 5 * 0.5 * P.max_drive_torque / P.wheel_radius / P.mass + 1.0


def test_plant_api_checks_input() -> None:
    plant = SuvPlant(dt=0.002)
    assert plant.reset(1.0, 2.0, 0.3, 10.0).shape == (6,)
    assert plant.step(0.0, 0.0, duration=0.01).shape == (6,)
    assert plant.t == pytest.approx(0.01)
    with pytest.raises(ValueError):
        plant.step(0.0, 0.0, duration=0.003)
    with pytest.raises(ValueError):
        plant.step(float("nan"), 0.0)
    with pytest.raises(ValueError):
        SuvPlant(dt=0.0)
