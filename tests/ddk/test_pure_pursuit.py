"""Pure Pursuit + speed PID: its geometry on a circle, and closed-loop path tracking on a bicycle plant."""

from __future__ import annotations

import numpy as np
import pytest

from ddk.bicycle import BicycleParams, bicycle_step
from ddk.channels import DT
from ddk.mpc import MpcConfigError
from ddk.pure_pursuit import PurePursuit, PurePursuitCar, PurePursuitConfig

# A mid-size SUV as a test car (ddk.bicycle has no default car)
CAR = BicycleParams(mass=2100.0, iz=3900.0, lf=1.35, lr=1.55, cf=1.3e5, cr=1.5e5, steering_ratio=16.0, a_throttle=3.5, a_brake=8.0, drag=4e-4)


def circle(radius: float, speed: float, n: int = 4000) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n)
    return np.stack(
        [radius * np.sin(th), radius * (1 - np.cos(th)), th, np.full(n, speed), np.zeros(n), np.full(n, speed / radius)],
        axis=1,
    )


def test_on_a_circle_the_steering_is_the_geometric_atan_of_wheelbase_over_radius() -> None:
    R, L = 25.0, 2.9
    pp = PurePursuit(circle(R, 10.0), PurePursuitCar(wheelbase=L, steering_ratio=1.0, max_steer_wheel=1.0))
    steer, _ = pp.step(np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0]), DT)
    # the chord to the look-ahead point (arc 2 m) subtends alpha = s/(2R): delta = atan(2 L sin(alpha)/chord) = atan(L/R)
    assert steer == pytest.approx(np.arctan(L / R), rel=1e-3)


def test_tracks_a_circle_path_and_its_speed_on_a_bicycle_plant() -> None:
    p = CAR
    ref = circle(30.0, 9.0)
    pp = PurePursuit(ref, PurePursuitCar(wheelbase=p.lf + p.lr, steering_ratio=p.steering_ratio, max_steer_wheel=8.0))
    s = np.array([0.0, -1.0, 0.0, 6.0, 0.0, 0.0])  # 1 m off the path, slower than the reference
    lat, speed = [], []
    for _ in range(800):
        steer, pedal = pp.step(s, DT)
        assert -1 <= pedal <= 1
        s = bicycle_step(p, s, np.array([steer, pedal]), DT)
        lat.append(np.hypot(ref[:, 0] - s[0], ref[:, 1] - s[1]).min())
        speed.append(s[3])
    assert lat[0] > 0.5 and max(lat[300:]) < 0.3
    assert abs(np.mean(speed[600:]) - 9.0) < 0.05


def test_rejects_bad_input() -> None:
    with pytest.raises(MpcConfigError):
        PurePursuit(np.zeros((1, 6)), PurePursuitCar(wheelbase=2.9, steering_ratio=16.0, max_steer_wheel=8.0))
    with pytest.raises(MpcConfigError, match=r"pure_pursuit\.k_d: Input should be greater than 0"):
        PurePursuitConfig(k_d=0.0)
    with pytest.raises(MpcConfigError, match="pure pursuit wheelbase must be positive"):
        PurePursuitCar(wheelbase=0.0, steering_ratio=16.0, max_steer_wheel=8.0)


def test_a_stop_with_jittering_positions_does_not_stall_the_vehicle() -> None:
    """A reference that stops for 4 s (positions jitter by sensor noise) and drives on: the vehicle drives on too."""
    p = CAR
    rng = np.random.default_rng(0)
    v = np.concatenate([np.full(200, 8.0), np.linspace(8.0, 0.0, 150), np.zeros(200), np.linspace(0.0, 8.0, 200), np.full(300, 8.0)])
    x = np.cumsum(v) * DT
    ref = np.zeros((len(v), 6))
    ref[:, 0] = x + rng.normal(0.0, 0.02, len(v))  # 2 cm noise: 200 stopped samples add ~4 m of fake arc length
    ref[:, 1] = rng.normal(0.0, 0.02, len(v))
    ref[:, 3] = v
    pp = PurePursuit(ref, PurePursuitCar(wheelbase=p.lf + p.lr, steering_ratio=p.steering_ratio, max_steer_wheel=8.0))
    s = np.array([0.0, 0.0, 0.0, 8.0, 0.0, 0.0])
    for _ in range(len(v) + 200):
        s = bicycle_step(p, s, np.array(pp.step(s, DT)), DT, 5)
    assert s[0] > x[-1] - 5.0  # reached the end of the path, not held at the stop (x ~ 30 m)
