"""LTV-MPC comparator (paper ref. [falcone2008linear]): a dynamic bicycle model linearised
about the current state and control at every step, with DDK-MPC's cost and constraints.

Each step, in the vehicle frame at the current pose (as DDK-MPC):

  1. f(s, u): dynamic single-track model, tyre forces saturating (tanh of a linear
     cornering stiffness), pedal -> longitudinal acceleration piecewise linear.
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
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ddk.mpc import LatentModel, MpcConfig, MpcConfigError, MpcProblem, MpcSolver, Plan, in_current_frame
from ddk.normalise import Normalisation


@dataclass(frozen=True)
class BicycleParams:
    """Dynamic single-track model of an SUV (SI). Controls: steering wheel angle [rad], signed pedal [-1, 1]."""

    mass: float = 2100.0  # [kg]
    iz: float = 3900.0  # yaw inertia [kg m^2]
    lf: float = 1.35  # CoG to front axle [m]
    lr: float = 1.55  # CoG to rear axle [m]
    cf: float = 1.3e5  # front axle cornering stiffness [N/rad]
    cr: float = 1.5e5  # rear axle cornering stiffness [N/rad]
    mu: float = 1.0  # road friction: axle force saturates at mu Fz
    steering_ratio: float = 16.0
    a_throttle: float = 3.5  # [m/s^2] at pedal = +1
    a_brake: float = 8.0  # [m/s^2] at pedal = -1
    drag: float = 4e-4  # [1/m]: a_drag = drag vx |vx|
    v_min: float = 1.0  # [m/s] slip angles use max(vx, v_min) (the model is singular at standstill)

    def __post_init__(self) -> None:
        for name in ("mass", "iz", "lf", "lr", "cf", "cr", "mu", "steering_ratio", "v_min"):
            if not getattr(self, name) > 0:
                raise MpcConfigError(f"bicycle parameter {name} must be positive, got {getattr(self, name)}")


def bicycle_derivative(p: BicycleParams, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """ds/dt for states s (..., 6) = (x, y, yaw, vx, vy, yaw_rate) and controls u (..., 2)."""
    x_, y_, yaw, vx, vy, r = np.moveaxis(s, -1, 0)
    steer, pedal = np.moveaxis(u, -1, 0)
    delta = steer / p.steering_ratio
    ve = np.maximum(vx, p.v_min)
    g = 9.81
    L = p.lf + p.lr
    fzf, fzr = p.mass * g * p.lr / L, p.mass * g * p.lf / L
    alpha_f = delta - np.arctan2(vy + p.lf * r, ve)
    alpha_r = -np.arctan2(vy - p.lr * r, ve)
    fyf = p.mu * fzf * np.tanh(p.cf * alpha_f / (p.mu * fzf))
    fyr = p.mu * fzr * np.tanh(p.cr * alpha_r / (p.mu * fzr))
    ax = p.a_throttle * np.maximum(pedal, 0.0) + p.a_brake * np.minimum(pedal, 0.0) - p.drag * vx * np.abs(vx)
    c, s_ = np.cos(yaw), np.sin(yaw)
    return np.stack(
        [
            vx * c - vy * s_,
            vx * s_ + vy * c,
            r,
            ax + r * vy - fyf * np.sin(delta) / p.mass,
            (fyf * np.cos(delta) + fyr) / p.mass - r * vx,
            (p.lf * fyf * np.cos(delta) - p.lr * fyr) / p.iz,
        ],
        axis=-1,
    )


def bicycle_step(p: BicycleParams, s: np.ndarray, u: np.ndarray, dt: float = 0.02, substeps: int = 10) -> np.ndarray:
    """Integrate the nonlinear model over dt with u held (RK4): the model's own plant, for tests and checks."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = bicycle_derivative(p, s, u)
        k2 = bicycle_derivative(p, s + h / 2 * k1, u)
        k3 = bicycle_derivative(p, s + h / 2 * k2, u)
        k4 = bicycle_derivative(p, s + h * k3, u)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


def linearise(p: BicycleParams, s0: np.ndarray, u0: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ad (6,6), Bd (6,2), w (6,) with s_{k+1} ~= Ad s_k + Bd u_k + w near (s0, u0), ZOH over dt."""
    x0 = np.concatenate([s0, u0])
    h = 1e-6 * np.maximum(1.0, np.abs(x0))
    # one batched call: x0, then +h_i and -h_i for each of the 8 inputs
    X = np.tile(x0, (17, 1))
    idx = np.arange(8)
    X[1 + idx, idx] += h
    X[9 + idx, idx] -= h
    F = bicycle_derivative(p, X[:, :6], X[:, 6:])
    J = ((F[1:9] - F[9:17]) / (2 * h[:, None])).T  # (6, 8)
    Ac, Bc = J[:, :6], J[:, 6:]
    wc = F[0] - Ac @ s0 - Bc @ u0
    M = np.zeros((9, 9))
    M[:6, :6], M[:6, 6:8], M[:6, 8] = Ac, Bc, wc
    E = expm(M * dt)
    return E[:6, :6], E[:6, 6:8], E[:6, 8]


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
        dt: float = 0.02,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
    ) -> None:
        if not dt > 0:
            raise MpcConfigError(f"dt must be positive, got {dt}")
        if normalisation is not None and (normalisation.m != 6 or normalisation.n != 2):
            raise MpcConfigError(f"LTV-MPC needs m = 6, n = 2; normalisation has {normalisation.m}, {normalisation.n}")
        self.params, self.norm, self.dt = params, normalisation, dt
        Ad, Bd, w = linearise(params, np.array([0, 0, 0, 10.0, 0, 0]), np.zeros(2), dt)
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
        Ad, Bd, w = linearise(self.params, s_v, u_prev, self.dt)
        self.solver.update_model(affine_latent_model(Ad, Bd, w, self.norm))
        z0 = np.concatenate([self._n_state(s_v), [1.0]])
        plan = self.solver.solve(z0, self._n_control(u_prev), self._n_state(r_v))
        u_n = plan.first
        u = u_n if self.norm is None else self.norm.denormalise_control(u_n)
        u = np.clip(u, self.u_phys_min, self.u_phys_max)
        self.last_step_time_s = time.perf_counter() - t0
        return u, plan
