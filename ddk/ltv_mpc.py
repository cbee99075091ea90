"""LTV-MPC comparator (paper ref. [falcone2008linear]): a dynamic bicycle model linearised
about the current state and control at every step, with DDK-MPC's cost and constraints.

Each step, in the vehicle frame at the current pose (as DDK-MPC):

  1. f(s, u): the car's single-track model (`ddk.bicycle`): tyre forces saturating
     (tanh of a linear cornering stiffness, or linear), pedal -> acceleration piecewise linear.
  2. Jacobians of f at (s_0, u_prev) by central differences (one batched call),
     exact zero-order-hold discretisation of the affine model
     s' = Ad s + Bd u + w  (one matrix exponential).
  3. In the same normalised units as DDK-MPC (so Q, R, bounds mean the same), the
     affine model becomes the LTI latent model z = [s_n; 1] (K = m + 1), and the
     same `MpcSolver` takes it via `update_model` (new Hessian, same constraints).

The time each step costs therefore includes the linearisation and the QP rebuild,
which is the price the paper reports for LTV-MPC.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from scipy.linalg import expm

from ddk.bicycle import BicycleParams, bicycle_derivative, bicycle_step
from ddk.channels import DT
from ddk.mpc import LatentModel, MpcConfig, MpcConfigError, MpcProblem, MpcSolver, Plan, in_current_frame
from ddk.normalise import Normalisation
from ddk.pose_readout import fit_velocity_scale, scale_windows


def linearise(
    p: BicycleParams, s0: np.ndarray, u0: np.ndarray, dt: float, pose_scale: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ad (6,6), Bd (6,2), w (6,) with s_{k+1} ~= Ad s_k + Bd u_k + w near (s0, u0), ZOH over dt (the pose with the
    velocity scale `pose_scale` where given, `fit_pose_scale`)."""
    x0 = np.concatenate([s0, u0])
    h = 1e-6 * np.maximum(1.0, np.abs(x0))
    # one batched call: x0, then +h_i and -h_i for each of the 8 inputs
    X = np.tile(x0, (17, 1))
    idx = np.arange(8)
    X[1 + idx, idx] += h
    X[9 + idx, idx] -= h
    F = bicycle_derivative(p, X[:, :6], X[:, 6:], pose_scale)
    J = ((F[1:9] - F[9:17]) / (2 * h[:, None])).T  # (6, 8)
    Ac, Bc = J[:, :6], J[:, 6:]
    wc = F[0] - Ac @ s0 - Bc @ u0
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:8], M[:6, 8] = Ac, Bc, wc
    E = expm(M * dt)
    return E[:6, :6], E[:6, 6:8], E[:6, 8]


def fit_pose_scale(p: BicycleParams, segments: Sequence[tuple[np.ndarray, np.ndarray]], dt: float = DT) -> np.ndarray:
    """The velocity scale of the car's own bicycle's pose (`ddk.pose_readout.fit_velocity_scale`): its predictions of
    the training `segments` (states, controls) cut into the scale's 2 s windows (`ddk.pose_readout.scale_windows`),
    from each window's logged first state under its logged controls, against the logged pose.
    What DDK's and the fitted bicycle's pose scales are (train.pose_scale), for LTV-MPC's model: the same chance."""
    T, U = scale_windows(segments)
    pred = np.empty_like(T)
    pred[:, 0] = T[:, 0]
    for k in range(U.shape[1]):
        pred[:, k + 1] = bicycle_step(p, pred[:, k], U[:, k], dt)
    return fit_velocity_scale(pred, T)


def affine_latent_model(Ad: np.ndarray, Bd: np.ndarray, w: np.ndarray, norm: Normalisation | None) -> LatentModel:
    """The affine model in normalised units as an LTI model on z = [s_n; 1]."""
    m, n = Bd.shape
    if norm is None:
        S, c, Su, cu = np.ones(m), np.zeros(m), np.ones(n), np.zeros(n)
    else:
        S, c, Su, cu = norm.state_scale, norm.state_center, norm.control_scale, norm.control_center
    An = Ad * S[None, :] / S[:, None]
    Bn = Bd * Su[None, :] / S[:, None]
    wn = (Ad @ c + Bd @ cu + w - c) / S
    A = np.zeros((m + 1, m + 1))
    A[:m, :m], A[:m, m], A[m, m] = An, wn, 1.0
    B = np.zeros((m + 1, n))
    B[:m] = Bn
    return LatentModel(A=A, B=B, m=m)


class LtvMpc:
    """LTV-MPC with the DdkTracker interface: `step(state, reference, u_prev) -> (u, plan)` (physical units)."""

    def __init__(
        self,
        params: BicycleParams,
        normalisation: Normalisation | None,
        config: MpcConfig,
        dt: float = DT,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
        pose_scale: np.ndarray | None = None,
    ) -> None:
        if not dt > 0:
            raise MpcConfigError(f"dt must be positive, got {dt}")
        if normalisation is not None and (normalisation.m != 6 or normalisation.n != 2):
            raise MpcConfigError(f"LTV-MPC needs m = 6, n = 2; normalisation has {normalisation.m}, {normalisation.n}")
        if normalisation is not None and not normalisation.affine:
            raise MpcConfigError(f"LTV-MPC's model is affine in the states: it needs a normalisation in velocities, got {normalisation.coordinates}")
        self.params, self.norm, self.dt = params, normalisation, dt
        # (s_x, s_y) on the body velocities in the pose (`fit_pose_scale`); None: as they are
        self.pose_scale = None if pose_scale is None else np.asarray(pose_scale, dtype=np.float64)
        Ad, Bd, w = linearise(params, np.array([0, 0, 0, 10.0, 0, 0]), np.zeros(2), dt, self.pose_scale)
        self.solver = MpcSolver(MpcProblem(affine_latent_model(Ad, Bd, w, normalisation), config))
        self.u_phys_min = np.full(2, -np.inf) if u_phys_min is None else np.asarray(u_phys_min, dtype=np.float64)
        self.u_phys_max = np.full(2, np.inf) if u_phys_max is None else np.asarray(u_phys_max, dtype=np.float64)
        self.last_step_time_s = 0.0

    @property
    def horizon(self) -> int:
        return self.solver.problem.n_p

    def _n_state(self, s: np.ndarray) -> np.ndarray:
        return s if self.norm is None else self.norm.normalise_state(s)

    def _n_control(self, u: np.ndarray) -> np.ndarray:
        return u if self.norm is None else self.norm.normalise_control(u)

    def step(self, state: np.ndarray, reference: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, Plan]:
        t0 = time.perf_counter()
        u_prev = np.asarray(u_prev, dtype=np.float64)
        s_v, r_v = in_current_frame(state, reference)
        Ad, Bd, w = linearise(self.params, s_v, u_prev, self.dt, self.pose_scale)
        self.solver.update_model(affine_latent_model(Ad, Bd, w, self.norm))
        z0 = np.concatenate([self._n_state(s_v), [1.0]])
        plan = self.solver.solve(z0, self._n_control(u_prev), self._n_state(r_v))
        u_n = plan.first
        u = u_n if self.norm is None else self.norm.denormalise_control(u_n)
        u = np.clip(u, self.u_phys_min, self.u_phys_max)
        self.last_step_time_s = time.perf_counter() - t0
        return u, plan


__all__ = ["BicycleParams", "LtvMpc", "affine_latent_model", "bicycle_derivative", "bicycle_step", "fit_pose_scale", "linearise"]
