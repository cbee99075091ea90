"""DDK-MPC: a linear MPC on an LTI latent model (paper Sec. IV, eqs. (17)-(20), Alg. 2).

Nouns and one verb, as in qpmpc:

    LatentModel + MpcConfig -> MpcProblem -> QP -> MpcSolver.solve(...) -> Plan

One concept a file:
    ddk.mpc_problem   the latent model, MpcConfig, the condensed prediction and the QP (eqs. (17)-(20))
    ddk.mpc_solver    the solvers (OSQP, DAQP) set up once, warm starts, the fallback plan
    ddk.mpc           (here) tracking in physical units (Alg. 2): DdkTracker (a constant read-out),
                      the vehicle-frame reference, the error profile
    ddk.mpc_linearised  the trackers whose outputs are linearised each step along a nominal plan:
                      LinearisedTracker (the model's read-out), KinematicTracker (the pose integrated)

Every name of the first two is re-exported here (`from ddk.mpc import MpcConfig` keeps working).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ddk.frames import to_vehicle_frame
from ddk.input_lag import LagState, augment
from ddk.mpc_problem import (
    QP,
    SOLVERS,
    LatentModel,
    MpcConfig,
    MpcConfigError,
    MpcProblem,
    MpcSettings,
    QpSolver,
    block_diagonal_powers,
    build_qp,
    fit_readout,
    matrix_powers,
    qp_cost,
    vector,
)
from ddk.mpc_solver import MpcSolver, Plan
from ddk.normalise import Normalisation

__all__ = [
    "QP",
    "SOLVERS",
    "DdkTracker",
    "ErrorProfile",
    "LatentModel",
    "MpcConfig",
    "MpcConfigError",
    "MpcProblem",
    "MpcSettings",
    "MpcSolver",
    "Plan",
    "QpSolver",
    "block_diagonal_powers",
    "build_qp",
    "fit_readout",
    "in_current_frame",
    "latent_rollout",
    "matrix_powers",
    "pedal_to_throttle_brake",
    "qp_cost",
    "relative_yaw",
    "vector",
]

# ----------------------------------------------------------------------------- physical tracking (Alg. 2)


def relative_yaw(yaw: np.ndarray, origin_yaw: float) -> np.ndarray:
    """yaw - origin_yaw with the first entry wrapped to (-pi, pi] and the rest kept continuous with it."""
    d = np.unwrap(np.asarray(yaw, dtype=np.float64) - origin_yaw)
    return d - 2 * np.pi * np.round(d[0] / (2 * np.pi))


def in_current_frame(state: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Alg. 2, step 3: the state (6,) and the reference horizon (N_p, 6) in the vehicle frame at the current pose.

    The state's pose becomes (0, 0, 0); the reference yaw is made relative and continuous (relative_yaw).
    """
    state = np.asarray(state, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    origin = state[:3]
    s_v = to_vehicle_frame(state[None], origin)[0]
    s_v[2] = 0.0
    r_v = to_vehicle_frame(reference, origin)
    r_v[:, 2] = relative_yaw(reference[:, 2], state[2])
    return s_v, r_v


def pedal_to_throttle_brake(pedal: np.ndarray, throttle_full: float = 100.0, brake_full: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of the ingest transform pedal = throttle/throttle_full - brake/brake_full (signed, [-1, 1])."""
    p = np.clip(np.asarray(pedal, dtype=np.float64), -1.0, 1.0)
    return np.maximum(p, 0.0) * throttle_full, np.maximum(-p, 0.0) * brake_full


class DdkTracker:
    """DDK-MPC in physical units with a constant read-out y = C z + d: one call per 20 ms control step (Alg. 2).

    Current state and the reference horizon are moved into the vehicle frame at
    the current pose (so the current x = y = yaw = 0), normalised, the state is
    encoded; the QP runs in normalised units (`plan`); the first control is denormalised
    back to actuator units (steering wheel [rad], signed pedal) and clipped to
    the physical actuator range `u_phys_min .. u_phys_max`.

    This class is the paper's controller (C = [I 0]) and the one on a fitted read-out (C_ls): the
    QP's Hessian is built once. The variants whose outputs are linearised each step along a
    nominal plan subclass it and replace `plan` (ddk.mpc_linearised): LinearisedTracker (the
    model's own nonlinear read-out) and KinematicTracker (the pose integrated from the velocities).

    anchor: offset-free tracking with a constant output disturbance (the
    standard output-disturbance model of offset-free MPC). Each step the read-out
    of the encoded current state, C z_0 + d, is compared with the measured state;
    the difference b = s_0 - (C z_0 + d) is added to every predicted output of
    the horizon (equivalently: the QP tracks r_i - b). With the paper's C = [I 0]
    and an encoder that keeps the state b is 0; with a fitted read-out it removes
    the read-out's bias at the operating point, which otherwise shows as a steady
    lag behind the reference. `Plan.y` stays the model's own prediction (without b).

    error_profile (0 = off): the weight of an `ErrorProfile`, the model's recent i-step errors
    added to its i-step predictions.

    input_lag: the model's actuator lag coefficients a (n,) (`ddk.input_lag`; a model with
    `model.input_lag_s`): its A, B act on the lagged commands, so the tracker plans on the model with
    the lag's states appended to the latent (`input_lag.augment`), [z; w], w carried from the commands
    it is told were applied (`step`'s u_prev; the first one taken as settled).
    """

    def __init__(
        self,
        model: LatentModel,
        normalisation: Normalisation,
        config: MpcConfig,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
        warm_start: bool = True,
        anchor: bool = False,
        error_profile: float = 0.0,
        input_lag: np.ndarray | None = None,
    ) -> None:
        if model.encode is None:
            raise MpcConfigError(f"{type(self).__name__} needs a model with an encoder")
        if not 0.0 <= error_profile <= 1.0:
            raise MpcConfigError(f"error_profile must lie in [0, 1], got {error_profile}")
        if normalisation.m != model.m or normalisation.n != model.n:
            raise MpcConfigError(f"normalisation has m = {normalisation.m}, n = {normalisation.n}; model has m = {model.m}, n = {model.n}")
        self.lag: LagState | None = None
        if input_lag is not None and np.any(np.asarray(input_lag) > 0):
            if error_profile > 0:
                raise MpcConfigError(
                    "an error profile rolls the model out from past states, which a lagged model's past lag states do not give: error_profile 0 with an input lag"
                )
            a = np.asarray(input_lag, dtype=np.float64)
            if a.shape != (model.n,) or np.any(a < 0) or np.any(a >= 1):
                raise MpcConfigError(f"input_lag must be ({model.n},) coefficients in [0, 1), got {a.tolist()}")
            self.lag = LagState(a)
            model = _with_lag(model, self.lag)
        self.model, self.norm, self.anchor = model, normalisation, bool(anchor)
        self.solver = MpcSolver(MpcProblem(model, config), warm_start=warm_start)
        self.error_profile = ErrorProfile(model, normalisation, self.horizon, error_profile) if error_profile > 0 else None
        n = model.n
        self.u_phys_min = np.full(n, -np.inf) if u_phys_min is None else vector(u_phys_min, n, "u_phys_min")
        self.u_phys_max = np.full(n, np.inf) if u_phys_max is None else vector(u_phys_max, n, "u_phys_max")

    @property
    def horizon(self) -> int:
        return self.solver.problem.n_p

    def step(self, state: np.ndarray, reference: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, Plan]:
        """state (6,) and reference s_{k+1}..s_{k+Np} (N_p, 6) physical in one fixed frame; u_prev (n,) physical."""
        s_v, r_v = in_current_frame(state, reference)
        s_n = self.norm.normalise_state(s_v)
        u_prev_n = self.norm.normalise_control(np.asarray(u_prev, dtype=np.float64))
        if self.lag is not None:  # the actuators' state after u_prev, which the latent then carries
            self.lag.apply(u_prev_n)
        z0 = np.asarray(_encode(self.model, s_n), dtype=np.float64)
        r_n = self.norm.normalise_state(r_v)
        if self.error_profile is not None:
            r_n = r_n - self.error_profile.update(np.asarray(state, dtype=np.float64), np.asarray(u_prev, dtype=np.float64))
        plan = self.plan(z0, s_v, s_n, u_prev_n, r_n)
        u = np.clip(self.norm.denormalise_control(plan.first), self.u_phys_min, self.u_phys_max)
        return u, plan

    def plan(self, z0: np.ndarray, s_v: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        """One step's plan in normalised units: latent z0 (K,), the state in the vehicle frame s_v (6,)
        physical and s_n normalised, u_prev_n (n,), the reference r_n (N_p, m), all in the vehicle frame."""
        if self.anchor:  # output disturbance b = s_0 - y_0, held over the horizon
            C, d = self.model.output
            r_n = r_n - (s_n - (C @ z0 + d))
        return self.solver.solve(z0, u_prev_n, r_n)


class ErrorProfile:
    """The model's own recent open-loop error at each horizon, (N_p, m) normalised (0 until N_p steps are known).

    The model is rolled out from the state N_p steps ago under the controls actually applied
    since, in that state's vehicle frame; E_i = s_i - s_hat_i is what an i-step prediction
    missed, in the frame of its start, which is the frame the new prediction is made in. The
    profile (smoothed over steps, `weight` for the newest) is added to this step's prediction
    (DdkTracker subtracts it from the reference): an output-disturbance model whose disturbance
    grows with the horizon as the model's error does. It assumes the next N_p steps resemble the
    last N_p. The read-out is the model's own (`LatentModel.linearise`) where it has one, else (C, d).
    """

    def __init__(self, model: LatentModel, normalisation: Normalisation, horizon: int, weight: float) -> None:
        if not 0.0 < weight <= 1.0:
            raise MpcConfigError(f"the error profile's weight must lie in (0, 1], got {weight}")
        self.model, self.norm, self.horizon, self.weight = model, normalisation, int(horizon), float(weight)
        self._past: list[tuple[np.ndarray, np.ndarray]] = []  # (state, control applied after it), physical, oldest first
        self.profile: np.ndarray | None = None  # smoothed error profile (N_p, m), normalised scale

    def update(self, state: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Record this step's state (and u_prev as the control applied after the last one); the profile now."""
        n_p = self.horizon
        if self._past:
            self._past[-1] = (self._past[-1][0], u_prev)
        self._past.append((state, np.zeros_like(u_prev)))
        del self._past[: -(n_p + 1)]
        if len(self._past) <= n_p:
            return np.zeros((n_p, self.model.m))
        S = np.array([p[0] for p in self._past])  # s_{k-N} .. s_k
        U = np.array([p[1] for p in self._past[:-1]])
        loc = to_vehicle_frame(S, S[0, :3])
        loc[:, 2] = relative_yaw(S[:, 2], S[0, 2])
        s_n = self.norm.normalise_state(loc)
        Z = latent_rollout(self.model.A, self.model.B, _encode(self.model, s_n[0]), self.norm.normalise_control(U))
        linearise, (C, d) = self.model.linearise, self.model.output
        read = linearise(Z[1:], slice(None))[0] if linearise is not None else Z[1:] @ C.T + d
        E = s_n[1:] - read
        a = self.weight
        self.profile = E if self.profile is None else a * E + (1 - a) * self.profile
        return self.profile


def _with_lag(model: LatentModel, lag: LagState) -> LatentModel:
    """`model` with the lag's states w (`lag`, which the tracker keeps current) appended to its latent:
    A, B augmented (`input_lag.augment`), the encoding [z; w], the read-outs reading z alone."""
    A2, B2, _ = augment(model.A, model.B, lag.a)
    K, nL = model.K, len(lag.lagged)
    encode, linearise = model.encode, model.linearise
    assert encode is not None  # DdkTracker refuses a model without one

    def encode_lagged(s_n: np.ndarray) -> np.ndarray:
        if lag.w is None:
            raise MpcConfigError("the lag's state is not known yet: apply a command first (DdkTracker.step does)")
        return np.concatenate([np.asarray(encode(s_n), dtype=np.float64), lag.w])

    def linearise_lagged(Z: np.ndarray, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        assert linearise is not None
        S, J = linearise(np.ascontiguousarray(np.asarray(Z)[:, :K]), rows)
        J = np.asarray(J, dtype=np.float64)
        return S, np.concatenate([J, np.zeros((*J.shape[:2], nL))], axis=2)

    C, d = model.output
    return LatentModel(
        A=A2,
        B=B2,
        m=model.m,
        encode=encode_lagged,
        C=np.hstack([C, np.zeros((model.m, nL))]),
        d=d,
        linearise=None if linearise is None else linearise_lagged,
    )


def _encode(model: LatentModel, s_n: np.ndarray) -> np.ndarray:
    encode = model.encode
    if encode is None:  # refused by DdkTracker
        raise MpcConfigError("DdkTracker needs a model with an encoder")
    return encode(s_n)


def latent_rollout(A: np.ndarray, B: np.ndarray, z0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """z_0 .. z_H (H + 1, K) of z' = A z + B u from z0 (K,) under controls (H, n)."""
    Z = [np.asarray(z0, dtype=np.float64)]
    for u in np.asarray(controls, dtype=np.float64):
        Z.append(A @ Z[-1] + B @ u)
    return np.array(Z)
