"""ddk.kinematics.integrate_pose against closed-form trajectories (the oracle: exact planar motion)."""

from __future__ import annotations

import numpy as np
import pytest

from ddk.channels import DT
from ddk.frames import to_vehicle_frame
from ddk.kinematics import integrate_pose


def _circle(v: float, omega: float, psi0: float, T: float, dt: float) -> np.ndarray:
    """Exact states of a constant-speed circle (no side slip): yaw = psi0 + omega t,
    x = (v / omega)(sin yaw - sin psi0), y = -(v / omega)(cos yaw - cos psi0)."""
    t = np.arange(int(round(T / dt)) + 1) * dt
    yaw = psi0 + omega * t
    s = np.zeros((len(t), 6))
    s[:, 0] = v / omega * (np.sin(yaw) - np.sin(psi0))
    s[:, 1] = -v / omega * (np.cos(yaw) - np.cos(psi0))
    s[:, 2], s[:, 3], s[:, 5] = yaw, v, omega
    return s


def test_a_circle_is_followed_to_second_order() -> None:
    """On a 15 m/s circle of 75 m radius the 10 s pose is within 1 mm at 20 ms, and halving the step
    quarters the error (the trapezoidal rule is second order)."""
    errs = []
    for dt in (0.02, 0.01):
        true = _circle(15.0, 0.2, 0.4, 10.0, dt)
        given = true.copy()
        given[1:, :3] = 1e6  # only step 0's pose may be read
        got = integrate_pose(given, dt)
        np.testing.assert_allclose(got[:, 2], true[:, 2], atol=1e-12)  # yaw: exact for a constant rate
        errs.append(np.abs(got[:, :2] - true[:, :2]).max())
    assert errs[0] < 1e-3
    assert 3.5 < errs[0] / errs[1] < 4.5


def test_a_straight_line_with_side_slip_is_exact() -> None:
    """Constant body velocities at a fixed heading: the position moves along the rotated velocity, exactly."""
    T = 501
    s = np.zeros((T, 6))
    s[0, :3] = (3.0, -2.0, 0.7)
    s[:, 3], s[:, 4] = 12.0, -0.8
    got = integrate_pose(s)
    t = np.arange(T) * DT
    c, sn = np.cos(0.7), np.sin(0.7)
    np.testing.assert_allclose(got[:, 0], 3.0 + t * (12.0 * c + 0.8 * sn), atol=1e-10)
    np.testing.assert_allclose(got[:, 1], -2.0 + t * (12.0 * sn - 0.8 * c), atol=1e-10)
    np.testing.assert_allclose(got[:, 2], 0.7, atol=0)


def test_a_linearly_growing_yaw_rate_gives_the_exact_yaw() -> None:
    s = np.zeros((3, 201, 6))
    t = np.arange(201) * DT
    s[:, :, 5] = 0.05 + 0.3 * t
    s[:, 0, 2] = (-1.0, 0.0, 2.0)
    got = integrate_pose(s)
    np.testing.assert_allclose(got[:, :, 2], s[:, :1, 2] + 0.05 * t + 0.15 * t**2, atol=1e-12)


def test_the_pose_moves_with_the_frame_and_step_zero_and_velocities_stay() -> None:
    rng = np.random.default_rng(3)
    s = rng.normal(size=(4, 60, 6)) * (5, 5, 1, 10, 1, 0.3)
    origin = rng.normal(size=(4, 3)) * (20, 20, 2)
    got = integrate_pose(s)
    np.testing.assert_array_equal(got[:, 0], s[:, 0])
    np.testing.assert_array_equal(got[..., 3:], s[..., 3:])
    np.testing.assert_allclose(integrate_pose(to_vehicle_frame(s, origin)), to_vehicle_frame(got, origin), atol=1e-9)


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="states"):
        integrate_pose(np.zeros((10, 5)))
    with pytest.raises(ValueError, match="dt"):
        integrate_pose(np.zeros((10, 6)), dt=0.0)


def test_the_pose_linearisation_is_the_integral_and_its_jacobian() -> None:
    """linearise_pose: the poses are integrate_pose's from pose 0, and J is their central difference
    quotient in every velocity entry."""
    from ddk.kinematics import linearise_pose

    rng = np.random.default_rng(5)
    v = np.column_stack([12 + rng.normal(size=41), 0.3 * rng.normal(size=41), 0.2 * rng.normal(size=41)])
    poses, J = linearise_pose(v)
    s = np.zeros((41, 6))
    s[:, 3:] = v
    np.testing.assert_allclose(poses, integrate_pose(s)[:, :3], atol=1e-12)
    h = 1e-6
    for j in (0, 1, 17, 40):
        for b in range(3):
            vp, vm = v.copy(), v.copy()
            vp[j, b] += h
            vm[j, b] -= h
            fd = (linearise_pose(vp)[0] - linearise_pose(vm)[0]) / (2 * h)
            np.testing.assert_allclose(J[:, :, j, b], fd, atol=1e-7)


def test_a_velocity_scale_moves_the_position_by_it_and_leaves_the_yaw() -> None:
    """Oracle: the straight line's closed form (x = s_x vx t, y = s_y vy t at heading 0) and, on a circle, the same
    integral of the velocities multiplied beforehand; the yaw is the yaw rate's whatever the scale."""
    s = np.zeros((251, 6))
    s[:, 3], s[:, 4] = 10.0, 0.4
    got = integrate_pose(s, scale=np.array([0.99, 1.25]))
    t = np.arange(251) * DT
    np.testing.assert_allclose(got[:, 0], 0.99 * 10.0 * t, atol=1e-9)
    np.testing.assert_allclose(got[:, 1], 1.25 * 0.4 * t, atol=1e-9)
    circle = _circle(15.0, 0.2, 0.4, 10.0, DT)
    circle[:, 4] = 0.3
    pre = circle.copy()
    pre[:, 3] *= 0.99
    pre[:, 4] *= 1.25
    scaled = integrate_pose(circle, scale=np.array([0.99, 1.25]))
    np.testing.assert_allclose(scaled[:, :3], integrate_pose(pre)[:, :3], atol=1e-12)
    np.testing.assert_array_equal(scaled[:, 3:], circle[:, 3:])  # the velocities are returned as given
    np.testing.assert_array_equal(integrate_pose(circle, scale=np.array([1.0, 1.0])), integrate_pose(circle))
    for bad in ([0.0, 1.0], [1.0, -1.0], [np.nan, 1.0], [1.0]):
        with pytest.raises(ValueError, match="velocity scale"):
            integrate_pose(circle, scale=np.array(bad))


def test_the_scaled_pose_linearisation_is_its_integral_and_jacobian() -> None:
    """linearise_pose with a scale: the poses are integrate_pose's with it, J their central difference quotient."""
    from ddk.kinematics import linearise_pose

    rng = np.random.default_rng(6)
    v = np.column_stack([12 + rng.normal(size=31), 0.3 * rng.normal(size=31), 0.2 * rng.normal(size=31)])
    k = np.array([0.99, 1.25])
    poses, J = linearise_pose(v, scale=k)
    s = np.zeros((31, 6))
    s[:, 3:] = v
    np.testing.assert_allclose(poses, integrate_pose(s, scale=k)[:, :3], atol=1e-12)
    h = 1e-6
    for j in (0, 9, 30):
        for b in range(3):
            vp, vm = v.copy(), v.copy()
            vp[j, b] += h
            vm[j, b] -= h
            fd = (linearise_pose(vp, scale=k)[0] - linearise_pose(vm, scale=k)[0]) / (2 * h)
            np.testing.assert_allclose(J[:, :, j, b], fd, atol=1e-7)
