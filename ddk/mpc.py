"""DDK-MPC: a linear MPC on an LTI latent model (paper Sec. IV, eqs. (17)-(20), Alg. 2).

Nouns and one verb, as in qpmpc:

    LatentModel + MpcConfig -> MpcProblem -> QP -> MpcSolver.solve(...) -> Plan

One concept a file:
    ddk.mpc_problem   the latent model, MpcConfig, the condensed prediction and the QP (eqs. (17)-(20))
    ddk.mpc_solver    the solvers (OSQP, DAQP) set up once, warm starts, the fallback plan
    ddk.mpc           (here) tracking in physical units (Alg. 2): DdkTracker, the vehicle-frame
                      reference, the read-out linearised along the predicted trajectory

Every name of the first two is re-exported here (`from ddk.mpc import MpcConfig` keeps working).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ddk.channels import DT, STATE
from ddk.frames import to_vehicle_frame
from ddk.kinematics import linearise_pose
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
    "NOMINALS",
    "QP",
    "SOLVERS",
    "DdkTracker",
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
    """DDK-MPC in physical units: one call per 20 ms control step (Alg. 2).

    Current state and the reference horizon are moved into the vehicle frame at
    the current pose (so the current x = y = yaw = 0), normalised, the state is
    encoded; the QP runs in normalised units; the first control is denormalised
    back to actuator units (steering wheel [rad], signed pedal) and clipped to
    the physical actuator range `u_phys_min .. u_phys_max`.

    linearised: the outputs are the model's own read-out (`LatentModel.linearise`), linearised
    each step along the latent trajectory the model predicts under the previous plan (shifted
    by one step, its last control held; at the first step u_prev held):
        y_i = J_i z_i + (read(zbar_i) - J_i zbar_i),  J_i = d read / d z at zbar_i,
    one output matrix per prediction step. The dynamics stay the model's LTI A, B, so the
    problem stays a QP, with a new Hessian each step. `iterations` > 1 re-linearises along the
    trajectory of the plan just found and solves again (a real-time iteration scheme's loop).
    Without it the read-out is one constant (C, d) for the whole horizon.

    kinematic: the pose outputs are not read from the latent but integrated from the predicted
    velocities (`ddk.kinematics`, as a model with pose kinematic predicts), linearised each step
    along the velocities the model predicts under the nominal controls (`nominal`, as above):
        pose_i ~= pose(vbar)_i + sum_j J_ij (v_j - vbar_j),  v_j = the read-out's velocity rows,
    so every pose output is a linear function of the whole velocity plan; the velocities stay the
    read-out's (C, d). The condensed outputs, and so the Hessian, change each step (as linearised);
    `iterations` > 1 re-linearises along the plan just found. Needs the states (x, y, yaw, vx, vy,
    yaw_rate) in that order.

    observer (kinematic only; 0 = off): offset-free velocity prediction. The read-out's velocity
    error at the current state is held over the horizon (as `anchor`), and a velocity drift per
    step that the model misses, a, is estimated from what the last plan predicted for this step:
        a <- a + observer (v_measured - v_predicted),   v_i += i a  (i = 1 .. N_p),
    an integrating disturbance observer (a constant unmodelled acceleration, e.g. braking harder
    than the model learned); the pose integrates the corrected velocities.

    anchor: offset-free tracking with a constant output disturbance (the
    standard output-disturbance model of offset-free MPC). Each step the read-out
    of the encoded current state, C z_0 + d, is compared with the measured state;
    the difference b = s_0 - (C z_0 + d) is added to every predicted output of
    the horizon (equivalently: the QP tracks r_i - b). With the paper's C = [I 0]
    and an encoder that keeps the state b is 0; with a fitted read-out it removes
    the read-out's bias at the operating point, which otherwise shows as a steady
    lag behind the reference. `Plan.y` stays the model's own prediction (without b).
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
        linearised: bool = False,
        iterations: int = 1,
        nominal: str = "hold",
        error_profile: float = 0.0,
        kinematic: bool = False,
        dt: float = DT,
        observer: float = 0.0,
    ) -> None:
        if model.encode is None:
            raise MpcConfigError("DdkTracker needs a model with an encoder")
        if linearised and model.linearise is None:
            raise MpcConfigError("DdkTracker(linearised=True) needs a model with a read-out to linearise (LatentModel.linearise)")
        if linearised and kinematic:
            raise MpcConfigError("DdkTracker: linearised and kinematic are two ways to output the pose; choose one")
        if kinematic and tuple(normalisation.state_names) != KINEMATIC_STATES:
            raise MpcConfigError(f"DdkTracker(kinematic=True) needs the states {KINEMATIC_STATES}, got {tuple(normalisation.state_names)}")
        if not dt > 0:
            raise MpcConfigError(f"dt must be positive, got {dt}")
        if not 0.0 <= observer <= 1.0 or (observer > 0 and not kinematic):
            raise MpcConfigError(f"observer must lie in [0, 1] and needs kinematic=True, got {observer} (kinematic={kinematic})")
        if int(iterations) < 1:
            raise MpcConfigError(f"iterations must be >= 1, got {iterations}")
        if nominal not in NOMINALS:
            raise MpcConfigError(f"nominal must be one of {NOMINALS}, got {nominal!r}")
        if not 0.0 <= error_profile <= 1.0:
            raise MpcConfigError(f"error_profile must lie in [0, 1], got {error_profile}")
        self.linearised, self.iterations, self.nominal = bool(linearised), int(iterations), nominal
        self.error_profile = float(error_profile)
        self._plan_u: np.ndarray | None = None  # the last plan's controls (normalised), for the nominal trajectory
        self._past: list[tuple[np.ndarray, np.ndarray]] = []  # (state, control applied after it), physical, oldest first
        self._profile: np.ndarray | None = None  # smoothed error profile (N_p, m), normalised scale
        if normalisation.m != model.m or normalisation.n != model.n:
            raise MpcConfigError(f"normalisation has m = {normalisation.m}, n = {normalisation.n}; model has m = {model.m}, n = {model.n}")
        self.model, self.norm, self.anchor = model, normalisation, bool(anchor)
        self.solver = MpcSolver(MpcProblem(model, config), warm_start=warm_start)
        self.kinematic, self.dt = bool(kinematic), float(dt)
        self.observer = float(observer)
        self._accel = np.zeros(3)  # estimated velocity drift per step the model misses (kinematic, observer > 0)
        self._v_pred: np.ndarray | None = None  # last plan's prediction of the velocities at the next step, physical
        pb = self.solver.problem
        self._lti = (pb.Sx.copy(), pb.Su.copy(), pb.offset.copy())  # the read-out's own condensed outputs
        n = model.n
        self.u_phys_min = np.full(n, -np.inf) if u_phys_min is None else vector(u_phys_min, n, "u_phys_min")
        self.u_phys_max = np.full(n, np.inf) if u_phys_max is None else vector(u_phys_max, n, "u_phys_max")

    @property
    def horizon(self) -> int:
        return self.solver.problem.n_p

    def _encode(self, s_n: np.ndarray) -> np.ndarray:
        encode = self.model.encode
        if encode is None:  # refused by __init__
            raise MpcConfigError("DdkTracker needs a model with an encoder")
        return encode(s_n)

    def step(self, state: np.ndarray, reference: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, Plan]:
        """state (6,) and reference s_{k+1}..s_{k+Np} (N_p, 6) physical in one fixed frame; u_prev (n,) physical."""
        s_v, r_v = in_current_frame(state, reference)
        s_n = self.norm.normalise_state(s_v)
        z0 = np.asarray(self._encode(s_n), dtype=np.float64)
        r_n = self.norm.normalise_state(r_v)
        u_prev_n = self.norm.normalise_control(np.asarray(u_prev, dtype=np.float64))
        if self.error_profile > 0:
            r_n = r_n - self._error_profile(np.asarray(state, dtype=np.float64), np.asarray(u_prev, dtype=np.float64))
        if self.linearised:
            plan = self._solve_linearised(z0, s_n, u_prev_n, r_n)
        elif self.kinematic:
            plan = self._solve_kinematic(z0, s_v, s_n, u_prev_n, r_n)
        else:
            if self.anchor:  # output disturbance b = s_0 - y_0, held over the horizon
                C, d = self.model.output
                r_n = r_n - (s_n - (C @ z0 + d))
            plan = self.solver.solve(z0, u_prev_n, r_n)
        self._plan_u = plan.u
        u = np.clip(self.norm.denormalise_control(plan.first), self.u_phys_min, self.u_phys_max)
        return u, plan

    def nominal_controls(self, u_prev_n: np.ndarray) -> np.ndarray:
        """(N_p, n) normalised controls to linearise along: the last plan shifted by one step, its
        last control held; u_prev held when there is no plan yet."""
        n_p = self.horizon
        if self._plan_u is None or self.nominal == "hold":
            return np.tile(u_prev_n, (n_p, 1))
        return _held(self._plan_u[1:], n_p, self._plan_u[-1])

    def _error_profile(self, state: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The model's own recent open-loop error at each horizon, (N_p, m) normalised (0 until N_p steps are known).

        The model is rolled out from the state N_p steps ago under the controls actually applied
        since, in that state's vehicle frame; E_i = s_i - s_hat_i is what an i-step prediction
        missed, in the frame of its start, which is the frame the new prediction is made in. The
        profile (smoothed over steps, weight `error_profile` for the newest) is added to this
        step's prediction: an output-disturbance model whose disturbance grows with the horizon
        as the model's error does. It assumes the next N_p steps resemble the last N_p.
        """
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
        Z = latent_rollout(self.model.A, self.model.B, self._encode(s_n[0]), self.norm.normalise_control(U))
        linearise, (C, d) = self.model.linearise, self.model.output
        read = linearise(Z[1:])[0] if linearise is not None else Z[1:] @ C.T + d
        E = s_n[1:] - read
        a = self.error_profile
        self._profile = E if self._profile is None else a * E + (1 - a) * self._profile
        return self._profile

    def linearise_along(self, z0: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The read-out linearised along the latent rollout from z0 under controls (N_p, n):
        (C (N_p, m, K), d (N_p, m)) for y_1 .. y_Np, and read(z_0) (m,)."""
        linearise = self.model.linearise
        if linearise is None:
            raise MpcConfigError("linearise_along needs a model with a read-out to linearise (LatentModel.linearise)")
        Z = latent_rollout(self.model.A, self.model.B, z0, controls)  # z_0 .. z_Np
        S, J = linearise(Z)
        S, J = np.asarray(S, dtype=np.float64), np.asarray(J, dtype=np.float64)
        return J[1:], S[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]), S[0]

    def _solve_linearised(self, z0: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        controls = self.nominal_controls(u_prev_n)
        for _ in range(self.iterations):
            C, d, s0 = self.linearise_along(z0, controls)
            self.solver.set_readout(C, d)
            # The model's read-out is exact at step 0 for DDK's residual read-outs (b = 0 to rounding);
            # for a pure decoder b is its reconstruction error at the current state.
            ref = r_n - (s_n - s0) if self.anchor else r_n
            plan = self.solver.solve(z0, u_prev_n, ref)
            controls = _held(plan.u, self.horizon, plan.u[-1])
        return plan

    def kinematic_outputs(
        self, z0: np.ndarray, v0: np.ndarray, u_prev_n: np.ndarray, controls: np.ndarray, bias: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The condensed outputs (Sx, Su, offset) with the pose integrated from the velocities and
        linearised along the nominal `controls` (N_p, n) (normalised), from latent z0, the measured
        velocities v0 (3,) (physical) at step 0 and pose 0; `bias` (m,) is added to the read-out's
        velocity outputs (the anchor)."""
        pb = self.solver.problem
        n_p, n_c, m = pb.n_p, pb.n_c, pb.m
        Sx0, Su0, off = self._lti
        off = off.copy()
        if bias is not None:  # (m,) held, or (N_p, m) per step
            off[:, 3:] += np.asarray(bias)[..., 3:]
        phi = np.concatenate([z0, u_prev_n])
        du = np.diff(np.vstack([u_prev_n, controls[:n_c]]), axis=0).ravel()
        S, c = self.norm.state_scale, self.norm.state_center
        Y = (Sx0 @ phi + Su0 @ du).reshape(n_p, m) + off  # nominal outputs, normalised
        V = np.vstack([np.asarray(v0, dtype=np.float64), Y[:, 3:] * S[3:] + c[3:]])  # physical, steps 0 .. N_p
        P, J = linearise_pose(V, self.dt)
        J = J[1:, :, 1:, :].reshape(3 * n_p, 3 * n_p)  # pose_1..N_p by velocity_1..N_p
        steps = np.arange(n_p)[:, None] * m
        rows_p, rows_v = (steps + np.arange(3)).ravel(), (steps + np.arange(3, 6)).ravel()
        Sv, Sp, cp = np.tile(S[3:], n_p), np.tile(S[:3], n_p), np.tile(c[:3], n_p)
        v_const = (off[:, 3:] * S[3:] + c[3:]).ravel()  # the velocities' constant part, physical
        Sx, Su = Sx0.copy(), Su0.copy()
        Sx[rows_p] = (J @ (Sx0[rows_v] * Sv[:, None])) / Sp[:, None]
        Su[rows_p] = (J @ (Su0[rows_v] * Sv[:, None])) / Sp[:, None]
        off[:, :3] = ((P[1:].ravel() + J @ (v_const - V[1:].ravel()) - cp) / Sp).reshape(n_p, 3)
        return Sx, Su, off

    def _solve_kinematic(self, z0: np.ndarray, s_v: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        bias = np.zeros(self.model.m)
        if self.anchor or self.observer > 0:  # the read-out's velocity error at step 0, held (the pose starts exact)
            C, d = self.model.output
            bias = s_n - (C @ z0 + d)
        S = self.norm.state_scale
        if self.observer > 0:
            if self._v_pred is not None:
                self._accel = self._accel + self.observer * (s_v[3:] - self._v_pred)
            ramp = np.zeros((self.horizon, self.model.m))
            ramp[:, 3:] = np.arange(1, self.horizon + 1)[:, None] * self._accel / S[3:]
            bias = bias + ramp
        controls = self.nominal_controls(u_prev_n)
        for _ in range(self.iterations):
            self.solver.set_condensed(*self.kinematic_outputs(z0, s_v[3:], u_prev_n, controls, bias))
            plan = self.solver.solve(z0, u_prev_n, r_n)
            controls = _held(plan.u, self.horizon, plan.u[-1])
        self._v_pred = plan.y[0, 3:] * S[3:] + self.norm.state_center[3:]
        return plan


NOMINALS = ("hold", "plan")
KINEMATIC_STATES = STATE  # a kinematic pose integrates the velocities of the full state, in its order


def _held(u: np.ndarray, n: int, last: np.ndarray) -> np.ndarray:
    """The first n rows of u, padded with `last` held."""
    u = np.asarray(u, dtype=np.float64)[:n]
    return np.vstack([u, np.tile(last, (n - len(u), 1))]) if len(u) < n else u


def latent_rollout(A: np.ndarray, B: np.ndarray, z0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """z_0 .. z_H (H + 1, K) of z' = A z + B u from z0 (K,) under controls (H, n)."""
    Z = [np.asarray(z0, dtype=np.float64)]
    for u in np.asarray(controls, dtype=np.float64):
        Z.append(A @ Z[-1] + B @ u)
    return np.array(Z)
