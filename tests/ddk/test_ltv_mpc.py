"""LTV-MPC: its linearisation against the nonlinear model, its physics, and closed-loop tracking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ddk.channels import DT, STATE
from ddk.ltv_mpc import BicycleParams, LtvMpc, affine_latent_model, bicycle_step, linearise
from ddk.mpc import MpcConfig, MpcConfigError
from ddk.normalise import Normalisation

# A mid-size SUV as a test car (ddk.bicycle has no default car)
CAR = BicycleParams(mass=2100.0, iz=3900.0, lf=1.35, lr=1.55, cf=1.3e5, cr=1.5e5, steering_ratio=16.0, a_throttle=3.5, a_brake=8.0, drag=4e-4)


def integrate(p: BicycleParams, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The plant of these tests: the nonlinear model, RK4 at 2 ms."""
    return bicycle_step(p, s, u, DT, 10)


def norm() -> Normalisation:
    return Normalisation(
        state_names=STATE,
        control_names=("steer", "pedal"),
        state_center=np.array([0, 0, 0, 10.0, 0, 0]),
        state_scale=np.array([5.0, 2.0, 0.5, 5.0, 0.5, 0.3]),
        control_center=np.zeros(2),
        control_scale=np.array([8.0, 1.0]),
    )


def test_linearisation_is_first_order_accurate() -> None:
    p = CAR
    s0, u0 = np.array([0.0, 0.0, 0.0, 12.0, 0.3, 0.1]), np.array([0.8, 0.3])
    Ad, Bd, w = linearise(p, s0, u0, DT)
    # at the linearisation point the step is exact up to the motion within dt (O(dt^2) curvature)
    np.testing.assert_allclose(Ad @ s0 + Bd @ u0 + w, integrate(p, s0, u0), atol=1e-4)
    rng = np.random.default_rng(0)
    ds, du = rng.normal(size=6) * [0.1, 0.1, 0.05, 0.5, 0.1, 0.05], rng.normal(size=2) * [0.3, 0.1]
    errs = []
    for scale in (1.0, 0.5, 0.25):
        s, u = s0 + scale * ds, u0 + scale * du
        errs.append(np.abs(Ad @ s + Bd @ u + w - integrate(p, s, u)).max())
    # second-order remainder: halving the offset quarters the error
    assert errs[1] / errs[0] == pytest.approx(0.25, abs=0.06)
    assert errs[2] / errs[1] == pytest.approx(0.25, abs=0.06)


def test_steady_cornering_matches_the_linear_understeer_formula() -> None:
    p = replace(CAR, drag=0.0, a_throttle=0.0)
    steer = 0.5  # small wheel angle: tyres linear
    s = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0])
    for _ in range(250):
        s = integrate(p, s, np.array([steer, 0.0]))
        s[3] = 10.0  # hold speed: the formula is for constant vx
    L = p.lf + p.lr
    k_us = p.mass / L * (p.lr / p.cf - p.lf / p.cr)
    r_expected = 10.0 * (steer / p.steering_ratio) / (L + k_us * 10.0**2)
    assert s[5] == pytest.approx(r_expected, rel=0.02)
    assert s[5] > 0  # positive steer turns left (CCW)


def test_affine_latent_model_reproduces_the_affine_step_in_normalised_units() -> None:
    p, nm = CAR, norm()
    s0, u0 = np.array([0.0, 0.0, 0.0, 9.0, 0.1, 0.05]), np.array([1.0, 0.2])
    Ad, Bd, w = linearise(p, s0, u0, DT)
    lm = affine_latent_model(Ad, Bd, w, nm)
    z = np.concatenate([nm.normalise_state(s0), [1.0]])
    z1 = lm.A @ z + lm.B @ nm.normalise_control(u0)
    np.testing.assert_allclose(nm.denormalise_state(z1[:6]), Ad @ s0 + Bd @ u0 + w, atol=1e-12)
    assert z1[6] == 1.0


def test_tracks_a_reference_driven_by_the_same_plant() -> None:
    p, nm = CAR, norm()
    T, N = 150, 20
    t = np.arange(T + N) * DT
    u_ref = np.stack([1.5 * np.sin(2 * np.pi * t / 3.0), 0.15 + 0.2 * np.sin(2 * np.pi * t / 2.0)], axis=1)
    s = np.array([3.0, -2.0, 0.4, 10.0, 0.0, 0.0])
    ref_rows = []
    sr = s.copy()
    for k in range(T + N):
        sr = integrate(p, sr, u_ref[k])
        ref_rows.append(sr)
    ref = np.array(ref_rows)
    cfg = MpcConfig(n_p=N, n_c=N, q=(50.0, 50.0, 20.0, 5.0, 1.0, 1.0), r=(0.1, 0.1))
    ctl = LtvMpc(p, nm, cfg, dt=DT, u_phys_min=(-8.0, -1.0), u_phys_max=(8.0, 1.0))
    u_prev, errs = np.zeros(2), []
    for k in range(T):
        u, plan = ctl.step(s, ref[k : k + N], u_prev)
        assert plan.status == "solved" and np.all(np.abs(u) <= [8.0, 1.0])
        s = integrate(p, s, u)
        u_prev = u
        errs.append(np.hypot(*(s[:2] - ref[k, :2])))
    assert ctl.solver.fallbacks == {}
    assert max(errs[50:]) < 0.05  # cm-level once the initial control offset has been worked off


def test_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="mass must be positive"):
        replace(CAR, mass=0.0)
    with pytest.raises(MpcConfigError):
        LtvMpc(CAR, norm(), MpcConfig(), dt=0.0)


def test_the_pose_scale_is_fitted_from_the_cars_own_predictions_and_linearised() -> None:
    """Oracle: the test car's own drives with vx logged 1 % high and the pose the truth's: the fitted scale's s_x is
    1 / 1.01 (s_y 1: vy as logged); the linearised step with a scale moves the position by the scaled velocities."""
    from ddk.ltv_mpc import fit_pose_scale

    rng = np.random.default_rng(2)
    segments = []
    for _ in range(3):
        s = np.zeros((601, 6))
        s[0, 3] = rng.uniform(10, 15)
        t = np.arange(600) * DT
        u = np.column_stack([1.5 * np.sin(0.5 * t + rng.uniform(0, 6)), 0.1 + 0.1 * np.sin(0.2 * t)])
        for k in range(600):
            s[k + 1] = integrate(CAR, s[k], u[k])
        logged = s.copy()
        logged[:, 3] *= 1.01
        segments.append((logged, np.vstack([u, u[-1:]])))
    scale = fit_pose_scale(CAR, segments)
    # a 1 %-fast start the car then drives on by its own dynamics: within 1e-3 of 1 / 1.01
    assert scale[0] == pytest.approx(1 / 1.01, abs=1e-3) and scale[1] == pytest.approx(1.0, abs=0.05)
    s0, u0 = np.array([0.0, 0.0, 0.3, 12.0, 0.3, 0.1]), np.array([0.8, 0.3])
    plain, scaled = linearise(CAR, s0, u0, DT), linearise(CAR, s0, u0, DT, np.array([0.99, 1.25]))
    np.testing.assert_array_equal(plain[0][2:], scaled[0][2:])  # yaw and velocities: the scale is the pose's alone
    step = lambda m: m[0] @ s0 + m[1] @ u0 + m[2]  # noqa: E731
    moved = step(scaled)[:2] - s0[:2]
    want = DT * np.array([0.99 * 12.0 * np.cos(0.3) - 1.25 * 0.3 * np.sin(0.3), 0.99 * 12.0 * np.sin(0.3) + 1.25 * 0.3 * np.cos(0.3)])
    np.testing.assert_allclose(moved, want, rtol=2e-2)  # the step's own motion within dt (yaw and speed change) aside
    with pytest.raises(ValueError, match="longer than 100 steps"):
        fit_pose_scale(CAR, [(s[:50], u[:50]) for s, u in segments])
