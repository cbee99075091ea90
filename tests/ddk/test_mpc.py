"""DDK-MPC against exact linear plants: condensing, tracking, saturation, fallback, frames."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from ddk.channels import DT, STATE
from ddk.frames import from_vehicle_frame
from ddk.mpc import (
    DdkTracker,
    LatentModel,
    MpcConfig,
    MpcConfigError,
    MpcProblem,
    MpcSolver,
    block_diagonal_powers,
    fit_readout,
    latent_rollout,
    matrix_powers,
    pedal_to_throttle_brake,
    relative_yaw,
)
from ddk.mpc_linearised import KinematicTracker, LinearisedTracker, Nominal
from ddk.normalise import Normalisation


def random_model(K: int = 8, m: int = 3, n: int = 2, seed: int = 0) -> LatentModel:
    rng = np.random.default_rng(seed)
    j = K // 2
    r, t = rng.uniform(0.9, 1.0, j), rng.uniform(0, 0.3, j)
    powers = block_diagonal_powers(r * np.cos(t), r * np.sin(t), rng.uniform(0.8, 0.99, K % 2), 2)
    return LatentModel(A=powers[1], B=rng.normal(0, 0.2, (K, n)), m=m)


def rollout(model: LatentModel, z0: np.ndarray, u_prev: np.ndarray, du: np.ndarray, n_p: int) -> np.ndarray:
    """Step-by-step y_1..y_Np with u held after the control horizon."""
    z, u, ys = z0.copy(), u_prev.copy(), []
    for i in range(n_p):
        if i < len(du):
            u = u + du[i]
        z = model.A @ z + model.B @ u
        ys.append(z[: model.m].copy())
    return np.array(ys)


@pytest.mark.parametrize("n_p,n_c", [(12, 12), (12, 4), (1, 1)])
def test_condensed_prediction_equals_rollout(n_p: int, n_c: int) -> None:
    model = random_model(K=9, m=4)
    pb = MpcProblem(model, MpcConfig(n_p=n_p, n_c=n_c, q=(1.0,) * 4))
    rng = np.random.default_rng(1)
    z0, u_prev, du = rng.normal(size=9), rng.normal(size=2), rng.normal(size=(n_c, 2))
    np.testing.assert_allclose(pb.predict(np.concatenate([z0, u_prev]), du), rollout(model, z0, u_prev, du, n_p), atol=1e-12)


def test_latent_rollout_is_the_exact_motion_of_known_linear_systems() -> None:
    """Oracles in closed form, not a loop like latent_rollout's: a ZOH double integrator under a constant
    acceleration a is exact, p_k = p_0 + v_0 k dt + a (k dt)^2 / 2 and v_k = v_0 + a k dt; a rotation by
    theta with no input turns z_0 by k theta at step k; and with both, z_k = A^k z_0 + sum_j A^(k-1-j) B u_j."""
    dt, a, p0, v0, H = 0.1, 1.5, 2.0, -3.0, 40
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = np.array([[dt**2 / 2], [dt]])
    Z = latent_rollout(A, B, np.array([p0, v0]), np.full((H, 1), a))
    t = dt * np.arange(H + 1)
    assert Z.shape == (H + 1, 2)
    np.testing.assert_allclose(Z[:, 0], p0 + v0 * t + a * t**2 / 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Z[:, 1], v0 + a * t, rtol=0, atol=1e-12)

    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    Z = latent_rollout(R, np.zeros((2, 1)), np.array([1.0, 0.0]), np.zeros((25, 1)))
    k = np.arange(26)
    np.testing.assert_allclose(Z, np.stack([np.cos(k * th), np.sin(k * th)], axis=1), atol=1e-12)

    model = random_model(K=6, m=3, n=2, seed=5)
    rng = np.random.default_rng(6)
    z0, U = rng.normal(size=6), rng.normal(size=(9, 2))
    P = [np.linalg.matrix_power(model.A, i) for i in range(10)]
    want = [P[i] @ z0 + sum((P[i - 1 - j] @ model.B @ U[j] for j in range(i)), np.zeros(6)) for i in range(10)]
    np.testing.assert_allclose(latent_rollout(model.A, model.B, z0, U), np.array(want), atol=1e-12)
    np.testing.assert_array_equal(latent_rollout(model.A, model.B, z0, U[:0]), z0[None])  # no controls: z_0 alone


def test_closed_form_powers_match_repeated_products_and_stay_bounded() -> None:
    rng = np.random.default_rng(2)
    C, P = rng.uniform(-0.7, 0.7, 5), rng.uniform(-0.7, 0.7, 5)
    mod = np.hypot(C, P)
    C, P = C / mod, P / mod  # |mu| = 1 exactly: the hardest case for long horizons
    R = np.array([1.0, 0.5])
    closed = block_diagonal_powers(C, P, R, 400)
    product = matrix_powers(closed[1], 400)
    for k in (0, 1, 2, 17, 399):
        np.testing.assert_allclose(closed[k], product[k], atol=1e-11)
    # a rotation's power stays orthogonal in closed form
    M = closed[399][:10, :10]
    np.testing.assert_allclose(M @ M.T, np.eye(10), atol=1e-12)


def test_tracks_a_feasible_reference_to_near_zero_error() -> None:
    model = random_model(K=8, m=3, seed=3)
    cfg = MpcConfig(n_p=20, n_c=20, q=(1.0, 1.0, 1.0), r=(1e-6, 1e-6), eps_abs=1e-9, eps_rel=1e-9)
    solver = MpcSolver(MpcProblem(model, cfg))
    # reference: the plant's own outputs under small, smooth controls from the same initial state
    T = 120
    t = np.arange(T + cfg.n_p)
    u_ref = 0.3 * np.stack([np.sin(t / 15.0), np.cos(t / 23.0)], axis=1)
    z = np.zeros(model.K)
    ref_rows, zr = [], np.zeros(model.K)
    for k in range(T + cfg.n_p):
        zr = model.A @ zr + model.B @ u_ref[k]
        ref_rows.append(zr[: model.m].copy())
    ref = np.array(ref_rows)
    u_prev = np.zeros(2)
    errs = []
    for k in range(T):
        plan = solver.solve(z, u_prev, ref[k : k + cfg.n_p])
        assert not plan.fallback
        z = model.A @ z + model.B @ plan.first
        u_prev = plan.first
        errs.append(np.abs(z[: model.m] - ref[k]).max())
    assert max(errs) < 1e-3 * np.abs(ref).max()
    assert solver.fallbacks == {}


def test_demand_beyond_actuator_limits_gives_bounded_controls_and_positive_slack() -> None:
    model = random_model(K=8, m=3, seed=4)
    cfg = MpcConfig(n_p=15, n_c=15, q=(100.0,) * 3, r=(0.01, 0.01), rho=1.0)
    solver = MpcSolver(MpcProblem(model, cfg))
    z, u_prev = np.zeros(model.K), np.zeros(2)
    target = np.full((cfg.n_p, model.m), 50.0)  # far outside what |u| <= 1 can reach
    eps_seen = []
    for _ in range(30):
        plan = solver.solve(z, u_prev, target)
        assert plan.status == "solved"
        assert np.all(plan.u >= -1 - 1e-4) and np.all(plan.u <= 1 + 1e-4)
        assert 0 - 1e-6 <= plan.eps <= cfg.eps_max + 1e-6
        assert np.all(np.abs(plan.du) <= 0.5 + plan.eps + 1e-4)
        eps_seen.append(plan.eps)
        z = model.A @ z + model.B @ plan.first
        u_prev = plan.first
    assert max(eps_seen) > 1e-3  # the first moves want more than the du bound
    assert np.isfinite(z).all()


def test_first_move_matches_an_interior_point_reference_solve() -> None:
    model = random_model(K=10, m=4, seed=5)
    cfg = MpcConfig(n_p=25, n_c=25, q=(5.0, 5.0, 1.0, 1.0), eps_abs=1e-7, eps_rel=1e-7)
    solver = MpcSolver(MpcProblem(model, cfg))
    rng = np.random.default_rng(6)
    z0, u_prev, y_ref = rng.normal(size=10), np.array([0.9, -0.8]), rng.normal(0, 3, (25, 4))
    plan = solver.solve(z0, u_prev, y_ref)
    q, l, u = solver.qp.vectors(np.concatenate([z0, u_prev]), u_prev, y_ref)
    P, A = solver.qp.dense()
    fu, fl = np.isfinite(u), np.isfinite(l)
    x = qpsolvers.solve_qp(
        sp.csc_matrix(P), q, np.vstack([A[fu], -A[fl]]), np.concatenate([u[fu], -l[fl]]), solver="cvxopt", abstol=1e-12, reltol=1e-12, feastol=1e-12
    )
    assert x is not None
    np.testing.assert_allclose(plan.first, u_prev + x[:2], atol=1e-4)
    np.testing.assert_allclose(plan.eps, x[-1], atol=1e-4)


def test_failed_solve_takes_the_shifted_previous_plan_and_is_counted() -> None:
    model = random_model(K=8, m=3, seed=7)
    good = MpcSolver(MpcProblem(model, MpcConfig(n_p=10, n_c=10, q=(1.0,) * 3, solver="osqp")))
    rng = np.random.default_rng(8)
    z0, u_prev, ref = rng.normal(size=8), np.zeros(2), rng.normal(0, 2, (10, 3))
    first = good.solve(z0, u_prev, ref)
    # the same workspace, now limited to 1 iteration at a tolerance it cannot reach in one
    good._osqp.update_settings(max_iter=1, eps_abs=1e-12, eps_rel=1e-12)
    u1 = first.first
    plan = good.solve(rng.normal(size=8), u1, ref)
    assert plan.fallback and plan.status != "solved"
    assert sum(good.fallbacks.values()) == 1 and good.solves == 2
    # shifted (re-based on u1 = first.u[0]), last one held, clipped to the bounds
    np.testing.assert_allclose(plan.u[:-1], np.clip(first.u[1:], -1, 1), atol=1e-12)
    np.testing.assert_allclose(plan.u[-1], np.clip(first.u[-1], -1, 1), atol=1e-12)


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
def test_infeasible_solve_holds_the_clipped_control_and_is_counted(qp_solver: Literal["osqp", "daqp"]) -> None:
    model = random_model(K=6, m=2, seed=9)
    cfg = MpcConfig(n_p=8, n_c=8, q=(1.0, 1.0), eps_max=0.0, solver=qp_solver)  # no slack allowed
    solver = MpcSolver(MpcProblem(model, cfg))
    # u_prev = 5 outside [-1, 1] and |du| <= 0.5 without slack: no feasible u_0
    plan = solver.solve(np.zeros(6), np.array([5.0, 0.0]), np.zeros((8, 2)))
    assert plan.fallback and "infeasible" in plan.status
    assert solver.fallbacks[plan.status] == 1
    np.testing.assert_allclose(plan.u, np.tile([1.0, 0.0], (8, 1)))


def test_construction_rejects_inconsistent_input() -> None:
    model = random_model()
    with pytest.raises(MpcConfigError):
        MpcProblem(model, MpcConfig(n_p=5, n_c=6, q=(1.0,) * 3))
    with pytest.raises(MpcConfigError):
        MpcProblem(model, MpcConfig(q=(1.0, 1.0)))  # m = 3
    with pytest.raises(MpcConfigError):
        MpcProblem(model, MpcConfig(q=(1.0,) * 3, r=(0.0, 1.0)))
    with pytest.raises(MpcConfigError):
        MpcProblem(model, MpcConfig(q=(1.0,) * 3, u_min=(2.0, -1.0)))
    with pytest.raises(MpcConfigError):
        LatentModel(A=np.eye(3), B=np.ones((2, 1)), m=1)
    with pytest.raises(MpcConfigError):
        MpcProblem(LatentModel(A=np.eye(3), B=np.ones((3, 1)), m=1, powers=[np.eye(3)]), MpcConfig(n_p=4, n_c=4, q=(1.0,), r=(1.0,)))
    solver = MpcSolver(MpcProblem(model, MpcConfig(n_p=5, n_c=5, q=(1.0,) * 3)))
    with pytest.raises(MpcConfigError):
        solver.solve(np.zeros(8), np.zeros(2), np.zeros((4, 3)))


# ----------------------------------------------------------------------------- physical tracker


def kinematic_model() -> tuple[LatentModel, Normalisation]:
    """A linear vehicle-like model in the vehicle frame (K = m = 6, identity encoder)."""
    dt = DT  # the grid step, as the tracker's default dt
    A = np.eye(6)
    A[0, 3] = dt  # x += vx dt
    A[1, 4] = dt  # y += vy dt
    A[2, 5] = dt  # yaw += r dt
    A[3, 3], A[4, 4], A[5, 5] = 0.999, 0.95, 0.95
    A[1, 5] = 0.5 * dt  # heading change moves y
    B = np.zeros((6, 2))
    B[3, 1] = 0.05  # pedal -> vx
    B[5, 0] = 0.02  # steer -> yaw rate
    B[4, 0] = 0.01
    norm = Normalisation(
        state_names=STATE,
        control_names=("steer", "pedal"),
        state_center=np.array([0, 0, 0, 10.0, 0, 0]),
        state_scale=np.array([5.0, 2.0, 0.5, 5.0, 0.5, 0.3]),
        control_center=np.array([0.0, 0.1]),
        control_scale=np.array([7.0, 0.9]),
    )
    return LatentModel(A=A, B=B, m=6, encode=lambda s: np.asarray(s, dtype=float)), norm


def test_tracker_is_invariant_to_the_global_frame() -> None:
    model, norm = kinematic_model()
    cfg = MpcConfig(n_p=20, n_c=20, eps_abs=1e-9, eps_rel=1e-9)
    state_local = np.array([0.0, 0.0, 0.0, 9.0, 0.1, 0.02])
    ref_local = np.cumsum(np.tile([0.2, 0.01, 0.001, 0.0, 0.0, 0.0], (20, 1)), axis=0) + [0, 0, 0, 10.0, 0, 0.01]
    u_prev = np.array([0.3, 0.2])
    out = []
    for origin in ([0.0, 0.0, 0.0], [120.0, -40.0, 2.5], [-3.0, 7.0, -2 * np.pi + 0.4]):
        o = np.array(origin)
        state = from_vehicle_frame(state_local[None], o)[0]
        ref = from_vehicle_frame(ref_local, o)
        tracker = DdkTracker(model, norm, cfg)
        u, plan = tracker.step(state, ref, u_prev)
        assert not plan.fallback
        out.append(u)
    for u in out[1:]:
        np.testing.assert_allclose(u, out[0], atol=1e-6)


def test_tracker_denormalises_controls_exactly_as_the_normalisation() -> None:
    model, norm = kinematic_model()
    tracker = DdkTracker(model, norm, MpcConfig(n_p=10, n_c=10), u_phys_min=(-8.0, -1.0), u_phys_max=(8.0, 1.0))
    state = np.array([5.0, 3.0, 0.3, 10.0, 0.0, 0.0])
    ref = np.tile(state, (10, 1))
    ref[:, 3] = 10.0
    u_prev = np.array([0.7, 0.5])
    u, plan = tracker.step(state, ref, u_prev)
    np.testing.assert_allclose(u, np.clip(norm.denormalise_control(plan.first), [-8, -1], [8, 1]))
    # the QP ran in normalised units: its u_prev is the normalised physical one
    np.testing.assert_allclose(plan.u[0] - plan.du[0], norm.normalise_control(u_prev))


def test_relative_yaw_and_pedal_split() -> None:
    d = relative_yaw(np.array([3.1, 3.2, 3.3, 9.5]), -3.1)
    assert abs(d[0] - (6.2 - 2 * np.pi)) < 1e-12 and np.all(np.abs(np.diff(d)[:2] - 0.1) < 1e-12)
    th, br = pedal_to_throttle_brake(np.array([0.5, -0.25, 0.0, 1.7]), 100.0, 80.0)
    np.testing.assert_allclose(th, [50.0, 0.0, 0.0, 100.0])
    np.testing.assert_allclose(br, [0.0, 20.0, 0.0, 0.0])
    # round trip through the ingest transform throttle/full - brake/full
    np.testing.assert_allclose(th / 100.0 - br / 80.0, [0.5, -0.25, 0.0, 1.0])


# ----------------------------------------------------------------------------- output read-out C z + d


def test_fit_readout_recovers_an_exact_linear_map() -> None:
    rng = np.random.default_rng(11)
    C_true, d_true = rng.normal(size=(3, 7)), rng.normal(size=3)
    Z = rng.normal(size=(400, 7))
    C, d = fit_readout(Z, Z @ C_true.T + d_true, ridge=0.0)
    np.testing.assert_allclose(C, C_true, atol=1e-10)
    np.testing.assert_allclose(d, d_true, atol=1e-10)
    with pytest.raises(MpcConfigError):
        fit_readout(Z[:5], Z[:5, :3])  # fewer rows than latents


def test_condensed_prediction_with_a_readout_equals_rollout() -> None:
    base = random_model(K=9, m=4, seed=12)
    rng = np.random.default_rng(13)
    C, d = rng.normal(size=(4, 9)), rng.normal(size=4)
    model = LatentModel(A=base.A, B=base.B, m=4, C=C, d=d)
    pb = MpcProblem(model, MpcConfig(n_p=15, n_c=6, q=(1.0,) * 4))
    z0, u_prev, du = rng.normal(size=9), rng.normal(size=2), rng.normal(size=(6, 2))
    expect = rollout(LatentModel(A=base.A, B=base.B, m=9), z0, u_prev, du, 15) @ C.T + d  # all of z, then C z + d
    np.testing.assert_allclose(pb.predict(np.concatenate([z0, u_prev]), du), expect, atol=1e-12)
    with pytest.raises(MpcConfigError):
        LatentModel(A=base.A, B=base.B, m=4, C=np.ones((3, 9)))


def test_tracks_through_a_readout_to_near_zero_error() -> None:
    """Outputs that are a mix of every latent entry plus an offset: the offset is removed from the reference."""
    base = random_model(K=8, m=3, seed=14)
    rng = np.random.default_rng(15)
    C, d = rng.normal(size=(3, 8)), np.array([0.5, -1.0, 2.0])
    model = LatentModel(A=base.A, B=base.B, m=3, C=C, d=d)
    cfg = MpcConfig(n_p=20, n_c=20, q=(1.0,) * 3, r=(1e-6, 1e-6), eps_abs=1e-9, eps_rel=1e-9)
    solver = MpcSolver(MpcProblem(model, cfg))
    T = 100
    t = np.arange(T + cfg.n_p)
    u_ref = 0.3 * np.stack([np.sin(t / 15.0), np.cos(t / 23.0)], axis=1)
    zr, ref_rows = np.zeros(8), []
    for k in range(T + cfg.n_p):
        zr = model.A @ zr + model.B @ u_ref[k]
        ref_rows.append(C @ zr + d)
    ref = np.array(ref_rows)
    z, u_prev, errs = np.zeros(8), np.zeros(2), []
    for k in range(T):
        plan = solver.solve(z, u_prev, ref[k : k + cfg.n_p])
        assert not plan.fallback
        z = model.A @ z + model.B @ plan.first
        u_prev = plan.first
        errs.append(np.abs(C @ z + d - ref[k]).max())
    assert max(errs) < 1e-3 * np.abs(ref).max()


def test_anchor_removes_a_constant_readout_bias_exactly() -> None:
    # With encode = identity and C = I, a read-out offset d is a pure bias: b = s_0 - (z_0 + d) = -d,
    # so the anchored tracker on the biased model must plan exactly as the unbiased one, and the
    # unanchored biased tracker must not.
    model, norm = kinematic_model()
    biased = LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, d=np.array([0.05, -0.03, 0.02, 0.1, 0.0, 0.0]))
    cfg = MpcConfig(n_p=20, n_c=20, eps_abs=1e-9, eps_rel=1e-9)
    state = np.array([4.0, -2.0, 0.2, 9.0, 0.1, 0.02])
    ref_local = np.cumsum(np.tile([0.2, 0.01, 0.001, 0.0, 0.0, 0.0], (20, 1)), axis=0) + [0, 0, 0, 10.0, 0, 0.01]
    ref = from_vehicle_frame(ref_local, state[:3])
    u_prev = np.array([0.3, 0.2])
    u_true, _ = DdkTracker(model, norm, cfg).step(state, ref, u_prev)
    u_anch, _ = DdkTracker(biased, norm, cfg, anchor=True).step(state, ref, u_prev)
    u_bias, _ = DdkTracker(biased, norm, cfg).step(state, ref, u_prev)
    np.testing.assert_allclose(u_anch, u_true, atol=1e-6)
    assert np.abs(u_bias - u_true).max() > 1e-3


def _qp_case(seed: int, wide: bool):
    """A random DDK-shaped QP instance: (solver pair, q, l, u) with bounds far away (wide) or tight."""
    model = random_model(K=10, m=4, seed=seed)
    bound = 1e3 if wide else 0.3
    cfg = dict(n_p=15, n_c=15, q=(5.0, 5.0, 1.0, 1.0), u_min=(-bound,) * 2, u_max=(bound,) * 2, du_min=(-bound / 3,) * 2, du_max=(bound / 3,) * 2)
    rng = np.random.default_rng(seed + 100)
    z0, u_prev, y_ref = rng.normal(size=10), rng.uniform(-0.2, 0.2, 2), rng.normal(0, 2.0, (15, 4))
    return model, cfg, z0, u_prev, y_ref


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_daqp_equals_the_unconstrained_minimiser_and_osqp_when_no_bound_is_active(seed: int) -> None:
    model, cfg, z0, u_prev, y_ref = _qp_case(seed, wide=True)
    daqp_s = MpcSolver(MpcProblem(model, MpcConfig(solver="daqp", **cfg)))
    osqp_s = MpcSolver(MpcProblem(model, MpcConfig(solver="osqp", eps_abs=1e-10, eps_rel=1e-10, polish=True, **cfg)))
    qp = daqp_s.qp
    q, _, _ = qp.vectors(np.concatenate([z0, u_prev]), u_prev, y_ref)
    P, _ = qp.dense()
    x_free = np.linalg.solve(P[:-1, :-1], -q[:-1])  # the floor: slack 0, no bound active
    plan = daqp_s.solve(z0, u_prev, y_ref)
    assert plan.status == "solved" and not plan.fallback
    np.testing.assert_allclose(plan.du.ravel(), x_free, rtol=1e-9, atol=1e-10)
    assert plan.eps == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(osqp_s.solve(z0, u_prev, y_ref).du.ravel(), x_free, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_daqp_satisfies_kkt_on_constrained_qps_and_stays_exact_when_warm(seed: int) -> None:
    """Stationarity, primal and dual feasibility, complementarity, over a closed loop whose active set moves."""
    model, cfg, z0, u_prev, y_ref = _qp_case(seed, wide=False)
    solver = MpcSolver(MpcProblem(model, MpcConfig(solver="daqp", **cfg)))
    qp = solver.qp
    P, A = qp.dense()
    active_seen = 0
    for _ in range(12):
        phi = np.concatenate([z0, u_prev])
        q, l, u = qp.vectors(phi, u_prev, y_ref)
        plan = solver.solve(z0, u_prev, y_ref)
        assert plan.status == "solved"
        x = np.concatenate([plan.du.ravel(), [plan.eps]])
        Ax = A @ x
        assert np.all(Ax >= l - 1e-9) and np.all(Ax <= u + 1e-9)
        # multipliers of the active rows by non-negative least squares on the stationarity condition
        lo, hi = np.isclose(Ax, l, atol=1e-8), np.isclose(Ax, u, atol=1e-8)
        G = np.vstack([-A[lo], A[hi]])  # P x + q + G' lam = 0, lam >= 0
        from scipy.optimize import nnls

        lam, res = nnls(G.T, -(P @ x + q)) if len(G) else (np.zeros(0), np.linalg.norm(P @ x + q))
        assert res < 1e-7 * max(1.0, float(np.linalg.norm(q)))
        active_seen += int(lo.sum() + hi.sum() > 1)
        # move on: a new state and reference, as in closed loop
        z0 = model.A @ z0 + model.B @ plan.first
        u_prev = plan.first
        y_ref = np.roll(y_ref, -1, axis=0)
    assert active_seen >= 3  # the bounds did bind


def test_daqp_and_osqp_solvers_plan_the_same_constrained_moves() -> None:
    model, cfg, z0, u_prev, y_ref = _qp_case(5, wide=False)
    a = MpcSolver(MpcProblem(model, MpcConfig(solver="daqp", **cfg))).solve(z0, u_prev, y_ref)
    b = MpcSolver(MpcProblem(model, MpcConfig(solver="osqp", eps_abs=1e-10, eps_rel=1e-10, polish=True, **cfg))).solve(z0, u_prev, y_ref)
    np.testing.assert_allclose(a.u, b.u, atol=1e-6)
    with pytest.raises(MpcConfigError, match="solver"):
        MpcConfig(solver="cplex")  # type: ignore[arg-type]  # deliberately not a solver: the runtime check under test


def test_condensed_prediction_with_a_readout_per_step_equals_rollout() -> None:
    """y_i = C_i z_i + d_i with one (C_i, d_i) per prediction step, against a step-by-step rollout."""
    base = random_model(K=9, m=4, seed=21)
    rng = np.random.default_rng(22)
    n_p, n_c = 14, 5
    C, d = rng.normal(size=(n_p, 4, 9)), rng.normal(size=(n_p, 4))
    pb = MpcProblem(base, MpcConfig(n_p=n_p, n_c=n_c, q=(1.0,) * 4))
    pb.set_readout(C, d)
    z0, u_prev, du = rng.normal(size=9), rng.normal(size=2), rng.normal(size=(n_c, 2))
    Z = rollout(LatentModel(A=base.A, B=base.B, m=9), z0, u_prev, du, n_p)  # z_1 .. z_Np
    expect = np.einsum("imk,ik->im", C, Z) + d
    np.testing.assert_allclose(pb.predict(np.concatenate([z0, u_prev]), du), expect, atol=1e-12)
    # a constant read-out given per step is the LTI problem
    C0, d0 = rng.normal(size=(4, 9)), rng.normal(size=4)
    lti = MpcProblem(LatentModel(A=base.A, B=base.B, m=4, C=C0, d=d0), MpcConfig(n_p=n_p, n_c=n_c, q=(1.0,) * 4))
    pb.set_readout(np.tile(C0, (n_p, 1, 1)), np.tile(d0, (n_p, 1)))
    np.testing.assert_allclose(pb.Sx, lti.Sx, atol=1e-14)
    np.testing.assert_allclose(pb.Su, lti.Su, atol=1e-14)
    with pytest.raises(MpcConfigError):
        pb.set_readout(C[:3], d[:3])


@pytest.mark.parametrize("n_c", [14, 5])
def test_problem_rollout_and_condensing_of_some_rows_are_the_step_by_step_ones(n_c: int) -> None:
    """MpcProblem.rollout (one product from the powers) against z' = A z + B u stepped, and `condense` of
    a read-out's rows against those rows of the whole read-out's condensing."""
    base = random_model(K=9, m=4, seed=25)
    rng = np.random.default_rng(26)
    n_p = 14
    pb = MpcProblem(base, MpcConfig(n_p=n_p, n_c=n_c, q=(1.0,) * 4))
    z0, controls = rng.normal(size=9), rng.normal(size=(n_p, 2))
    z, Z = z0, [z0]
    for u in controls:
        z = base.A @ z + base.B @ u
        Z.append(z)
    np.testing.assert_allclose(pb.rollout(z0, controls), np.array(Z), atol=1e-12)
    C = rng.normal(size=(n_p, 4, 9))
    pb.set_readout(C, np.zeros((n_p, 4)))
    Sx, Su = pb.condense(C[:, 1:3])
    rows = (np.arange(n_p)[:, None] * 4 + np.arange(1, 3)).ravel()
    np.testing.assert_allclose(Sx, pb.Sx[rows], atol=1e-14)
    np.testing.assert_allclose(Su, pb.Su[rows], atol=1e-14)


def _curved_readout(C: np.ndarray, d: np.ndarray):
    """A smooth nonlinear read-out y = C z + d + 0.3 tanh(z[:m]) and its exact Jacobian."""
    m = C.shape[0]

    def read(Z: np.ndarray, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        Z = np.atleast_2d(Z)
        t = np.tanh(Z[:, :m])
        J = np.tile(C, (len(Z), 1, 1))
        J[:, np.arange(m), np.arange(m)] += 0.3 * (1 - t**2)
        return (Z @ C.T + d + 0.3 * t)[:, rows], J[:, rows]

    return read


def test_linearised_readout_predicts_the_nonlinear_readout_along_the_nominal_trajectory() -> None:
    """At the controls it was linearised along, the condensed time-varying prediction is the
    model's nonlinear read-out of the latent rollout, step by step."""
    model, norm = kinematic_model()
    rng = np.random.default_rng(23)
    C, d = np.eye(6) + rng.normal(0, 0.1, (6, 6)), rng.normal(0, 0.1, 6)
    read = _curved_readout(C, d)
    lat = LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, linearise=read)
    tr = LinearisedTracker(lat, norm, MpcConfig(n_p=12, n_c=12))
    z0, u_prev = rng.normal(size=6), rng.normal(size=2)
    controls = u_prev + np.cumsum(rng.normal(0, 0.1, (12, 2)), axis=0)
    Ck, dk, s0 = tr.linearise_along(z0, controls)
    np.testing.assert_allclose(s0, read(z0)[0][0], atol=1e-14)
    pb = tr.solver.problem
    pb.set_readout(Ck, dk)
    du = np.diff(np.vstack([u_prev, controls]), axis=0)
    Z, z = [], z0
    for u in controls:
        z = model.A @ z + model.B @ u
        Z.append(z)
    np.testing.assert_allclose(pb.predict(np.concatenate([z0, u_prev]), du), read(np.array(Z))[0], atol=1e-12)


@pytest.mark.parametrize("anchor", [False, True])
def test_linearised_tracker_with_a_linear_readout_plans_as_the_constant_readout(anchor: bool) -> None:
    """A read-out that is linear (y = C z + d) linearises to itself along any trajectory: the
    linearised tracker must apply exactly the LTI tracker's controls, step after step."""
    model, norm = kinematic_model()
    rng = np.random.default_rng(24)
    C, d = np.eye(6) + rng.normal(0, 0.1, (6, 6)), rng.normal(0, 0.05, 6)
    linear = lambda Z, rows=slice(None): ((np.atleast_2d(Z) @ C.T + d)[:, rows], np.tile(C[rows], (len(np.atleast_2d(Z)), 1, 1)))  # noqa: E731
    cfg = MpcConfig(n_p=15, n_c=15)
    lti = DdkTracker(LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, C=C, d=d), norm, cfg, anchor=anchor)
    lin = LinearisedTracker(LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, linearise=linear), norm, cfg, anchor=anchor)
    state, u_prev = np.array([1.0, -0.5, 0.1, 9.0, 0.1, 0.02]), np.array([0.3, 0.2])
    ref_local = np.cumsum(np.tile([0.2, 0.01, 0.001, 0.0, 0.0, 0.0], (40, 1)), axis=0) + [0, 0, 0, 10.0, 0, 0.01]
    ref = from_vehicle_frame(ref_local, state[:3])
    for k in range(8):
        u1, p1 = lti.step(state, ref[k : k + 15], u_prev)
        u2, p2 = lin.step(state, ref[k : k + 15], u_prev)
        np.testing.assert_allclose(u2, u1, atol=1e-9)
        s_n = norm.normalise_state(np.zeros(6) + [0, 0, 0, *state[3:]])
        state = from_vehicle_frame(norm.denormalise_state(model.A @ s_n + model.B @ norm.normalise_control(u1))[None], state[:3])[0]
        u_prev = u1


def test_error_profile_of_an_exact_model_is_zero_and_changes_nothing() -> None:
    """With the plant equal to the model, every past i-step prediction was exact: the error
    profile is 0 and the tracker with it plans as the one without. (The model keeps the pose, so
    stepping it in each step's vehicle frame is stepping it in the frame N steps ago.)"""
    kin, norm = kinematic_model()
    A = kin.A.copy()
    A[:3] = np.eye(6)[:3]
    model = LatentModel(A=A, B=kin.B, m=6, encode=kin.encode)
    cfg = MpcConfig(n_p=10, n_c=10)
    plain = DdkTracker(model, norm, cfg)
    fed = DdkTracker(model, norm, cfg, error_profile=1.0)
    state, u_prev = np.array([2.0, 1.0, 0.3, 9.0, 0.1, 0.02]), np.array([0.3, 0.2])
    ref_local = np.cumsum(np.tile([0.19, 0.02, 0.002, 0.0, 0.0, 0.0], (60, 1)), axis=0) + [0, 0, 0, 9.5, 0, 0.02]
    ref = from_vehicle_frame(ref_local, state[:3])
    for k in range(25):
        u1, _ = plain.step(state, ref[k : k + 10], u_prev)
        u2, _ = fed.step(state, ref[k : k + 10], u_prev)
        np.testing.assert_allclose(u2, u1, atol=1e-9)
        # the plant: the model itself, stepped in the current vehicle frame
        s_n = norm.normalise_state(np.array([0, 0, 0, *state[3:]]))
        local = norm.denormalise_state(model.A @ s_n + model.B @ norm.normalise_control(u1))
        state = from_vehicle_frame(local[None], state[:3])[0]
        u_prev = u1
    assert fed.error_profile is not None and fed.error_profile.profile is not None
    assert np.abs(fed.error_profile.profile).max() < 1e-9


def _kin_tracker(n_p: int = 12, **kw) -> tuple[KinematicTracker, LatentModel, Normalisation]:
    model, norm = kinematic_model()
    return KinematicTracker(model, norm, MpcConfig(n_p=n_p, n_c=n_p), **kw), model, norm


@pytest.mark.parametrize("coordinates", ["velocities", "curvature"])
def test_kinematic_outputs_are_the_integrated_pose_at_the_nominal_and_second_order_near_it(coordinates: str) -> None:
    """DDK-MPC with pose kinematic: at the controls it linearised along, the condensed prediction's
    velocities are the read-out's and its pose is integrate_pose of them from pose 0 (exact); for
    controls off the nominal the pose error is second order (half the offset, a quarter the error).
    In curvature coordinates the same, the physical velocities a product of the model's (vy = beta vx):
    the oracle maps them back with the normalisation, the tracker linearises that map too."""
    from ddk.kinematics import integrate_pose
    from ddk.normalise import in_curvature

    model, norm = kinematic_model()
    if coordinates == "curvature":
        norm = in_curvature(norm, 25.0, 3.0)
    tr = KinematicTracker(model, norm, MpcConfig(n_p=12, n_c=12))
    rng = np.random.default_rng(31)
    s0 = np.array([0.0, 0.0, 0.0, 11.0, 0.3, 0.15])
    z0, u_prev = norm.normalise_state(s0), rng.normal(0, 0.3, 2)
    controls = u_prev + np.cumsum(rng.normal(0, 0.1, (12, 2)), axis=0)
    pb = tr.solver.problem
    pb.set_condensed(*tr.kinematic_outputs(z0, s0[3:], u_prev, controls))
    phi = np.concatenate([z0, u_prev])

    def truth(ctl: np.ndarray) -> np.ndarray:
        # the oracle's own rollout, z_{k+1} = A z_k + B u_k step by step (not latent_rollout, which the tracker uses)
        z, zs = z0, []
        for u in ctl:
            z = model.A @ z + model.B @ u
            zs.append(z)
        s = np.vstack([s0, norm.denormalise_state(np.array(zs))])
        return integrate_pose(s)[1:]

    def pred(ctl: np.ndarray) -> np.ndarray:
        return norm.denormalise_state(pb.predict(phi, np.diff(np.vstack([u_prev, ctl]), axis=0)))

    np.testing.assert_allclose(pred(controls), truth(controls), atol=1e-10)
    off = rng.normal(0, 0.3, (12, 2))
    e1, e2 = (np.abs(pred(controls + a * off)[:, :3] - truth(controls + a * off)[:, :3]).max() for a in (1.0, 0.5))
    assert e1 > 1e-6 and 3.5 < e1 / e2 < 4.5
    np.testing.assert_allclose(pred(controls + off)[:, 3:], truth(controls + off)[:, 3:], atol=1e-10)  # velocities stay linear


def test_kinematic_tracker_on_linearised_velocities_predicts_the_nonlinear_readout_and_its_pose() -> None:
    """linearise_velocities: at the nominal controls the condensed prediction's velocities are the
    nonlinear read-out of the latent rollout (the oracle's own rollout and read-out) and its pose
    integrate_pose of them from pose 0; off the nominal the velocity error is second order (half the
    offset, a quarter the error), where a constant read-out's would not vanish."""
    from ddk.kinematics import integrate_pose

    model, norm = kinematic_model()
    rng = np.random.default_rng(37)
    C, d = np.eye(6) + rng.normal(0, 0.1, (6, 6)), rng.normal(0, 0.05, 6)
    read = _curved_readout(C, d)
    lat = LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, linearise=read)
    tr = KinematicTracker(lat, norm, MpcConfig(n_p=12, n_c=12), linearise_velocities=True)
    s0 = np.array([0.0, 0.0, 0.0, 11.0, 0.3, 0.15])
    z0, u_prev = norm.normalise_state(s0) + rng.normal(0, 0.2, 6), rng.normal(0, 0.3, 2)
    controls = u_prev + np.cumsum(rng.normal(0, 0.1, (12, 2)), axis=0)
    np.testing.assert_allclose(tr.linearise_readout(z0, controls), read(z0)[0][0, 3:], atol=1e-14)
    pb = tr.solver.problem
    pb.set_condensed(*tr.kinematic_outputs(z0, s0[3:], u_prev, controls))
    phi = np.concatenate([z0, u_prev])

    def truth(ctl: np.ndarray) -> np.ndarray:
        z, zs = z0, []
        for u in ctl:
            z = model.A @ z + model.B @ u
            zs.append(z)
        s = np.vstack([s0, norm.denormalise_state(read(np.array(zs))[0])])
        return integrate_pose(s)[1:]

    def pred(ctl: np.ndarray) -> np.ndarray:
        return norm.denormalise_state(pb.predict(phi, np.diff(np.vstack([u_prev, ctl]), axis=0)))

    np.testing.assert_allclose(pred(controls), truth(controls), atol=1e-10)
    off = rng.normal(0, 0.3, (12, 2))
    e1, e2 = (np.abs(pred(controls + a * off)[:, 3:] - truth(controls + a * off)[:, 3:]).max() for a in (1.0, 0.5))
    assert e1 > 1e-6 and 3.5 < e1 / e2 < 4.5


@pytest.mark.parametrize("observer", [0.0, 0.05])
def test_kinematic_tracker_on_linearised_velocities_of_a_linear_readout_plans_as_the_constant_readout(observer: float) -> None:
    """A linear read-out (y = C z + d) linearises to itself along any trajectory: the tracker on
    linearised velocities must apply exactly the constant read-out's controls, step after step
    (with the velocity observer too, which starts from the read-out's error at z_0)."""
    model, norm = kinematic_model()
    rng = np.random.default_rng(38)
    C, d = np.eye(6) + rng.normal(0, 0.1, (6, 6)), rng.normal(0, 0.05, 6)
    linear = lambda Z, rows=slice(None): ((np.atleast_2d(Z) @ C.T + d)[:, rows], np.tile(C[rows], (len(np.atleast_2d(Z)), 1, 1)))  # noqa: E731
    cfg = MpcConfig(n_p=15, n_c=15)
    const = KinematicTracker(LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, C=C, d=d), norm, cfg, observer=observer)
    lin = KinematicTracker(
        LatentModel(A=model.A, B=model.B, m=6, encode=model.encode, linearise=linear), norm, cfg, observer=observer, linearise_velocities=True
    )
    plant = _kinematic_plant(model, norm, -1.0)
    state, u_prev = np.array([1.0, -0.5, 0.1, 9.0, 0.1, 0.02]), np.array([0.3, 0.2])
    ref_local = np.cumsum(np.tile([0.2, 0.01, 0.001, 0.0, 0.0, 0.0], (40, 1)), axis=0) + [0, 0, 0, 10.0, 0, 0.01]
    ref = from_vehicle_frame(ref_local, state[:3])
    for k in range(10):
        u1, _ = const.step(state, ref[k : k + 15], u_prev)
        u2, _ = lin.step(state, ref[k : k + 15], u_prev)
        np.testing.assert_allclose(u2, u1, atol=1e-9)
        state, u_prev = plant(state, u1), u1


def _kinematic_plant(model: LatentModel, norm: Normalisation, extra_accel: float = 0.0):
    """The model's own velocity dynamics, the pose integrated exactly, plus an unmodelled constant
    acceleration on vx [m/s^2]."""
    from ddk.kinematics import integrate_pose

    def step(state: np.ndarray, u: np.ndarray) -> np.ndarray:
        local = np.zeros(6)
        local[3:] = state[3:]
        nxt = norm.denormalise_state(model.A @ norm.normalise_state(local) + model.B @ norm.normalise_control(u))
        nxt[3] += extra_accel * 0.02
        two = integrate_pose(np.array([local, [0, 0, 0, *nxt[3:]]]))[1]
        return from_vehicle_frame(two[None], state[:3])[0]

    return step


@pytest.mark.parametrize("coordinates", ["velocities", "curvature"])
@pytest.mark.parametrize("extra_accel", [0.0, -1.5])
def test_the_velocity_observer_learns_an_unmodelled_acceleration_and_nothing_else(extra_accel: float, coordinates: str) -> None:
    """With the plant equal to the model the observer's estimate stays 0 and the controls are those
    without it; with a constant unmodelled braking it converges to that acceleration per step. In curvature
    coordinates the same (the plant linear in them; driving straight, the braking moves vx alone)."""
    from ddk.normalise import in_curvature

    model, norm = kinematic_model()
    if coordinates == "curvature":
        norm = in_curvature(norm, 25.0, 3.0)
    cfg = MpcConfig(n_p=15, n_c=15)
    obs, plain = KinematicTracker(model, norm, cfg, observer=0.05), KinematicTracker(model, norm, cfg)
    plant = _kinematic_plant(model, norm, extra_accel)
    state, u_prev = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0]), np.array([0.0, 0.1])
    ref = np.zeros((400, 6))
    ref[:, 3] = 10.0
    ref[:, 0] = 10.0 * 0.02 * np.arange(1, 401)
    assert obs.observer is not None and plain.observer is None
    for k in range(300):
        u, _ = obs.step(state, ref[k : k + 15], u_prev)
        if extra_accel == 0.0:
            np.testing.assert_allclose(u, plain.step(state, ref[k : k + 15], u_prev)[0], atol=1e-8)
            np.testing.assert_allclose(obs.observer.accel, 0.0, atol=1e-10)
        state, u_prev = plant(state, u), u
    np.testing.assert_allclose(obs.observer.accel, [extra_accel * 0.02, 0.0, 0.0], atol=1e-6)


def test_linearised_and_kinematic_tracking_are_refused_where_they_cannot_apply() -> None:
    model, norm = kinematic_model()
    cfg = MpcConfig(n_p=5, n_c=5)
    with pytest.raises(MpcConfigError, match="read-out to linearise"):
        LinearisedTracker(model, norm, cfg)  # no LatentModel.linearise
    other = Normalisation(
        ("a", "b", "c", "d", "e", "f"), norm.control_names, norm.state_center, norm.state_scale, norm.control_center, norm.control_scale
    )
    with pytest.raises(MpcConfigError, match="needs the states"):
        KinematicTracker(model, other, cfg)
    with pytest.raises(MpcConfigError, match="observer"):
        KinematicTracker(model, norm, cfg, observer=1.5)
    with pytest.raises(MpcConfigError, match="dt"):
        KinematicTracker(model, norm, cfg, dt=0.0)
    with pytest.raises(MpcConfigError, match="read-out to linearise"):
        KinematicTracker(model, norm, cfg, linearise_velocities=True)  # no LatentModel.linearise
    with pytest.raises(MpcConfigError, match="nominal"):
        Nominal(along="future")
    with pytest.raises(MpcConfigError, match="iterations"):
        Nominal(iterations=0)
    with pytest.raises(MpcConfigError, match="error_profile"):
        DdkTracker(model, norm, cfg, error_profile=1.5)


@pytest.mark.parametrize("coordinates", ["velocities", "curvature"])
def test_the_kinematic_tracker_follows_a_feasible_braking_turn_of_its_own_model_to_millimetres(coordinates: str) -> None:
    """The plant is the model itself (its velocity dynamics linear in the normalisation's coordinates, the pose their
    exact kinematics); the reference is that plant driven by a steering sine and a brake after 4 s, so it is feasible.
    With the velocity observer on, DDK-MPC's kinematic tracker follows it to a mean P2P under 5 mm (measured 0.94 mm
    in curvature coordinates, 0.89 mm in velocities, the same with the observer off), whatever the coordinates."""
    from ddk.normalise import in_curvature

    model, norm = kinematic_model()
    if coordinates == "curvature":
        norm = in_curvature(norm, 25.0, 2.0)
    tr = KinematicTracker(model, norm, MpcConfig(n_p=30, n_c=30), observer=0.05)
    plant = _kinematic_plant(model, norm)
    t = np.arange(400) * 0.02
    u = np.column_stack([4.0 * np.sin(0.8 * t), np.where(t < 4, 0.3, -0.2)])
    ref = [np.array([0.0, 0.0, 0.0, 15.0, 0.0, 0.0])]
    for k in range(400):
        ref.append(plant(ref[-1], u[k]))
    states = np.array(ref)
    assert np.ptp(states[:, 3]) > 5.0 and np.abs(states[:, 5]).max() > 0.04  # it brakes (to 6-10 m/s) and it turns
    state, u_prev, errors = states[0].copy(), u[0], []
    for k in range(370):
        cmd, _ = tr.step(state, states[k + 1 : k + 31], u_prev)
        state, u_prev = plant(state, cmd), cmd
        errors.append(np.hypot(*(state[:2] - states[k + 1, :2])))
    assert np.mean(errors) < 0.005 and np.max(errors) < 0.05
