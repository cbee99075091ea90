"""DDK-MPC whose outputs are linearised each control step along a nominal plan.

Two ways to predict the outputs, each a DdkTracker (ddk.mpc) with its own `plan`:

    LinearisedTracker  the model's own nonlinear read-out, linearised along the latent trajectory
                       the model predicts under the nominal controls (one output matrix per step)
    KinematicTracker   the pose integrated from the read-out's velocities (ddk.kinematics),
                       linearised along the velocities the model predicts under the nominal controls;
                       the velocities read by the constant (C, d), or by the model's own read-out
                       linearised along the nominal latent trajectory (`linearise_velocities`)

The dynamics stay the model's LTI A, B, so the problem stays a QP; its condensed outputs, and
so its Hessian, change each step. A `Nominal` says which controls to linearise along and how
many linearise-and-solve passes a step makes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ddk.channels import DT, STATE
from ddk.kinematics import linearise_pose
from ddk.mpc import DdkTracker, latent_rollout
from ddk.mpc_problem import LatentModel, MpcConfig, MpcConfigError
from ddk.mpc_solver import Plan
from ddk.normalise import Normalisation

__all__ = ["KinematicTracker", "LinearisedTracker", "Nominal", "VelocityObserver"]


VELOCITIES = slice(3, 6)  # (vx, vy, yaw_rate) among the states STATE
NOMINALS = ("hold", "plan")  # the controls a step linearises along: u_prev held, or the last plan shifted


@dataclass(frozen=True)
class Nominal:
    """The controls (N_p, n) a step's outputs are linearised along, and how often.

    along "hold": u_prev held over the horizon; "plan": the last plan shifted by one step, its last
    control held (u_prev held at the first step). iterations > 1 re-linearises along the plan just
    found and solves again (a real-time iteration scheme's loop).
    """

    along: str = "hold"
    iterations: int = 1

    def __post_init__(self) -> None:
        if self.along not in NOMINALS:
            raise MpcConfigError(f"nominal must be one of {NOMINALS}, got {self.along!r}")
        if int(self.iterations) < 1:
            raise MpcConfigError(f"iterations must be >= 1, got {self.iterations}")
        object.__setattr__(self, "iterations", int(self.iterations))

    def controls(self, u_prev_n: np.ndarray, last_plan: np.ndarray | None, n_p: int) -> np.ndarray:
        """(N_p, n) normalised controls to linearise along, from u_prev_n (n,) and the last plan's controls."""
        if last_plan is None or self.along == "hold":
            return np.tile(u_prev_n, (n_p, 1))
        return _held(last_plan[1:], n_p, last_plan[-1])


class LinearisedTracker(DdkTracker):
    """DDK-MPC on the model's own read-out (`LatentModel.linearise`), linearised each step along the
    latent trajectory the model predicts under the nominal controls:

        y_i = J_i z_i + (read(zbar_i) - J_i zbar_i),  J_i = d read / d z at zbar_i,

    one output matrix per prediction step. anchor: b = s_0 - read(z_0), from the same linearisation.
    """

    def __init__(
        self,
        model: LatentModel,
        normalisation: Normalisation,
        config: MpcConfig,
        nominal: Nominal | None = None,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
        warm_start: bool = True,
        anchor: bool = False,
        error_profile: float = 0.0,
        input_lag: np.ndarray | None = None,
    ) -> None:
        if model.linearise is None:
            raise MpcConfigError("LinearisedTracker needs a model with a read-out to linearise (LatentModel.linearise)")
        super().__init__(model, normalisation, config, u_phys_min, u_phys_max, warm_start, anchor, error_profile, input_lag)
        self.nominal = nominal or Nominal()
        self._plan_u: np.ndarray | None = None  # the last plan's controls (normalised), for the nominal trajectory

    def nominal_controls(self, u_prev_n: np.ndarray) -> np.ndarray:
        return self.nominal.controls(u_prev_n, self._plan_u, self.horizon)

    def linearise_along(self, z0: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The read-out linearised along the latent rollout from z0 under controls (N_p, n):
        (C (N_p, m, K), d (N_p, m)) for y_1 .. y_Np, and read(z_0) (m,)."""
        linearise = self.model.linearise
        if linearise is None:  # refused by __init__
            raise MpcConfigError("linearise_along needs a model with a read-out to linearise (LatentModel.linearise)")
        Z = latent_rollout(self.model.A, self.model.B, z0, controls)  # z_0 .. z_Np
        S, J = linearise(Z, slice(None))
        S, J = np.asarray(S, dtype=np.float64), np.asarray(J, dtype=np.float64)
        return J[1:], S[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]), S[0]

    def plan(self, z0: np.ndarray, s_v: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        controls = self.nominal_controls(u_prev_n)
        for _ in range(self.nominal.iterations):
            C, d, s0 = self.linearise_along(z0, controls)
            self.solver.set_readout(C, d)
            # The model's read-out is exact at step 0 for DDK's residual read-outs (b = 0 to rounding);
            # for a pure decoder b is its reconstruction error at the current state.
            ref = r_n - (s_n - s0) if self.anchor else r_n
            plan = self.solver.solve(z0, u_prev_n, ref)
            controls = _held(plan.u, self.horizon, plan.u[-1])
        self._plan_u = plan.u
        return plan


class VelocityObserver:
    """An integrating disturbance observer of the velocities: a constant unmodelled acceleration
    (e.g. braking harder than the model learned), estimated from what the last plan predicted for
    this step:

        a <- a + gain (v_measured - v_predicted),   v_i += i a  (i = 1 .. N_p).
    """

    def __init__(self, gain: float) -> None:
        if not 0.0 < gain <= 1.0:
            raise MpcConfigError(f"observer must lie in [0, 1], got {gain}")
        self.gain = float(gain)
        self.accel = np.zeros(3)  # estimated velocity drift per step the model misses, physical
        self._v_pred: np.ndarray | None = None  # the last plan's velocities at this step, physical

    def ramp(self, v_measured: np.ndarray, n_p: int, m: int, state_scale: np.ndarray, to_normalised: np.ndarray | None = None) -> np.ndarray:
        """Update the estimate from this step's measured velocities (3,); the drift i a of each step
        (N_p, m), normalised, on the velocity rows (the pose rows 0). `to_normalised` (3, 3): where the
        normalisation is not affine (curvature coordinates), the inverse of its velocity Jacobian at the
        current state, which maps the physical drift into normalised units instead of / state_scale."""
        if self._v_pred is not None:
            self.accel = self.accel + self.gain * (v_measured - self._v_pred)
        ramp = np.zeros((n_p, m))
        drift = np.arange(1, n_p + 1)[:, None] * self.accel
        ramp[:, 3:] = drift / state_scale[3:] if to_normalised is None else drift @ to_normalised.T
        return ramp

    def predicted(self, v_next: np.ndarray) -> None:
        """What the plan just made predicts for the velocities at the next step (3,), physical."""
        self._v_pred = v_next


class KinematicTracker(DdkTracker):
    """DDK-MPC with the pose outputs integrated from the predicted velocities (`ddk.kinematics`, as a
    model with pose kinematic predicts), not read from the latent, linearised each step along the
    velocities the model predicts under the nominal controls:

        pose_i ~= pose(vbar)_i + sum_j J_ij (v_j - vbar_j),  v_j = the read-out's velocity rows,

    so every pose output is a linear function of the whole velocity plan; the velocities stay the
    read-out's (C, d). Needs the states (x, y, yaw, vx, vy, yaw_rate) in that order.

    anchor: the read-out's velocity error at the current state, held over the horizon (the pose
    starts exact). observer (0 = off): a `VelocityObserver` of that gain on top of the anchor
    (offset-free velocity prediction); the pose integrates the corrected velocities.

    pose_scale: (s_x, s_y) on the body velocities in the pose's integral, the model's own
    (`LatentLinearModel.pose_scale`, train.pose_scale); None: the velocities as they are.

    linearise_velocities: the velocities read by the model's own read-out (`LatentModel.linearise`)
    linearised along the latent trajectory of the nominal controls, v_i ~= read(zbar_i) + J_i (z_i -
    zbar_i), one output matrix per step, instead of the constant (C, d). Why: a constant C fitted to
    the recorded windows reads back a fraction of the model's steering response (the human driver's
    steering is slow and answers the state, so the fit credits the state, not the input), while the
    model's own read-out carries it; DDK-MPC on that C asked several times the steering the car
    needs and chattered (docs/2026-12-24-chatter-cause.md). The anchor and the observer then start
    from the read-out's error at z_0, which DDK's residual read-outs make 0.
    """

    def __init__(
        self,
        model: LatentModel,
        normalisation: Normalisation,
        config: MpcConfig,
        nominal: Nominal | None = None,
        observer: float = 0.0,
        dt: float = DT,
        u_phys_min: Sequence[float] | None = None,
        u_phys_max: Sequence[float] | None = None,
        warm_start: bool = True,
        anchor: bool = False,
        error_profile: float = 0.0,
        linearise_velocities: bool = False,
        input_lag: np.ndarray | None = None,
        pose_scale: np.ndarray | None = None,
    ) -> None:
        if linearise_velocities and model.linearise is None:
            raise MpcConfigError("linearise_velocities needs a model with a read-out to linearise (LatentModel.linearise)")
        if tuple(normalisation.state_names) != STATE:
            raise MpcConfigError(f"KinematicTracker needs the states {STATE}, got {tuple(normalisation.state_names)}")
        if not dt > 0:
            raise MpcConfigError(f"dt must be positive, got {dt}")
        super().__init__(model, normalisation, config, u_phys_min, u_phys_max, warm_start, anchor, error_profile, input_lag)
        self.nominal, self.dt = nominal or Nominal(), float(dt)
        self.observer = VelocityObserver(observer) if observer != 0 else None
        self._plan_u: np.ndarray | None = None  # the last plan's controls (normalised), for the nominal trajectory
        self.linearise_velocities = bool(linearise_velocities)
        self.pose_scale = None if pose_scale is None else np.asarray(pose_scale, dtype=np.float64)  # ddk.kinematics.integrate_pose
        pb = self.solver.problem
        rows_v = (np.arange(pb.n_p)[:, None] * pb.m + np.arange(3, 6)).ravel()
        # the velocity rows of the read-out's condensed outputs (Sx, Su, offset): all the pose needs of them
        self._lti = (pb.Sx[rows_v].copy(), pb.Su[rows_v].copy(), pb.offset[:, 3:].copy())
        S, c = normalisation.state_scale, normalisation.state_center
        self._scales = (np.tile(S[3:], pb.n_p), np.tile(S[:3], pb.n_p), np.tile(c[:3], pb.n_p))  # stacked over the horizon

    def nominal_controls(self, u_prev_n: np.ndarray) -> np.ndarray:
        return self.nominal.controls(u_prev_n, self._plan_u, self.horizon)

    def kinematic_outputs(
        self, z0: np.ndarray, v0: np.ndarray, u_prev_n: np.ndarray, controls: np.ndarray, bias: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The condensed outputs (Sx, Su, offset) with the pose integrated from the velocities and
        linearised along the nominal `controls` (N_p, n) (normalised), from latent z0, the measured
        velocities v0 (3,) (physical) at step 0 and pose 0; `bias` (m,) is added to the read-out's
        velocity outputs (the anchor)."""
        pb = self.solver.problem
        n_p, n_c, m = pb.n_p, pb.n_c, pb.m
        Sxv, Suv, offv = self._lti  # the velocities' rows
        offv = offv.copy()
        if bias is not None:  # (m,) held, or (N_p, m) per step
            offv += np.asarray(bias)[..., 3:]
        phi = np.concatenate([z0, u_prev_n])
        du = np.diff(np.vstack([u_prev_n, controls[:n_c]]), axis=0).ravel()
        S, c = self.norm.state_scale, self.norm.state_center
        Yv = (Sxv @ phi + Suv @ du).reshape(n_p, 3) + offv  # nominal velocities, normalised
        Sv, Sp, cp = self._scales
        Sx, Su, off = np.empty((n_p, m, pb.K + pb.n)), np.empty((n_p, m, n_c * pb.n)), np.empty((n_p, m))
        Sx[:, 3:], Su[:, 3:], off[:, 3:] = Sxv.reshape(n_p, 3, -1), Suv.reshape(n_p, 3, -1), offv
        if self.norm.affine:
            V = np.vstack([np.asarray(v0, dtype=np.float64), Yv * S[3:] + c[3:]])  # physical, steps 0 .. N_p
            P, J = linearise_pose(V, self.dt, self.pose_scale)
            J = J[1:, :, 1:, :].reshape(3 * n_p, 3 * n_p)  # pose_1..N_p by velocity_1..N_p
            v_const = (offv * S[3:] + c[3:]).ravel()  # the velocities' constant part, physical
            Sx[:, :3] = ((J @ (Sxv * Sv[:, None])) / Sp[:, None]).reshape(n_p, 3, -1)
            Su[:, :3] = ((J @ (Suv * Sv[:, None])) / Sp[:, None]).reshape(n_p, 3, -1)
            off[:, :3] = ((P[1:].ravel() + J @ (v_const - V[1:].ravel()) - cp) / Sp).reshape(n_p, 3)
            return Sx.reshape(n_p * m, -1), Su.reshape(n_p * m, -1), off
        # curvature coordinates: the physical velocities a product of the normalised ones, linearised along the
        # nominal too, v ~= V + D_i (y - Ybar_i) with D_i their Jacobian at step i (Normalisation.state_jacobian)
        Y = np.zeros((n_p, m))
        Y[:, 3:] = Yv
        V = np.vstack([np.asarray(v0, dtype=np.float64), self.norm.denormalise_state(Y)[:, 3:]])
        P, J = linearise_pose(V, self.dt, self.pose_scale)
        J = J[1:, :, 1:, :].reshape(3 * n_p, 3 * n_p)
        D = self.norm.state_jacobian(Y)[:, 3:, 3:]  # (N_p, 3, 3)
        JD = np.einsum("pjb,jbc->pjc", J.reshape(3 * n_p, n_p, 3), D).reshape(3 * n_p, 3 * n_p)  # J blockdiag(D)
        Sx[:, :3] = ((JD @ Sxv) / Sp[:, None]).reshape(n_p, 3, -1)
        Su[:, :3] = ((JD @ Suv) / Sp[:, None]).reshape(n_p, 3, -1)
        off[:, :3] = ((P[1:].ravel() + JD @ (offv - Yv).ravel() - cp) / Sp).reshape(n_p, 3)
        return Sx.reshape(n_p * m, -1), Su.reshape(n_p * m, -1), off

    def linearise_readout(self, z0: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """linearise_velocities: the model's read-out linearised along the latent rollout from z0 under
        the nominal `controls` (N_p, n), condensed as the velocities' outputs (`_lti`); returns the
        velocities read at z_0 (3,), normalised."""
        linearise = self.model.linearise
        if linearise is None:  # refused by __init__
            raise MpcConfigError("linearise_velocities needs a model with a read-out to linearise (LatentModel.linearise)")
        Z = self.solver.problem.rollout(z0, controls)  # z_0 .. z_Np
        # only the velocity rows: kinematic_outputs integrates the pose from them
        V, J = (np.asarray(a, dtype=np.float64) for a in linearise(Z, VELOCITIES))
        Sx, Su = self.solver.problem.condense(J[1:])
        self._lti = (Sx, Su, V[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]))
        return V[0]

    def plan(self, z0: np.ndarray, s_v: np.ndarray, s_n: np.ndarray, u_prev_n: np.ndarray, r_n: np.ndarray) -> Plan:
        controls = self.nominal_controls(u_prev_n)
        v0 = self.linearise_readout(z0, controls) if self.linearise_velocities else None
        bias = np.zeros(self.model.m)
        if self.anchor or self.observer is not None:  # the read-out's velocity error at step 0, held (the pose starts exact)
            C, d = self.model.output
            bias[3:] = s_n[3:] - ((C @ z0 + d)[3:] if v0 is None else v0)
        S = self.norm.state_scale
        if self.observer is not None:
            inv = None if self.norm.affine else np.linalg.inv(self.norm.state_jacobian(s_n)[3:, 3:])
            bias = bias + self.observer.ramp(s_v[3:], self.horizon, self.model.m, S, inv)
        for i in range(self.nominal.iterations):
            if i > 0 and self.linearise_velocities:  # re-linearised along the plan just found
                self.linearise_readout(z0, controls)
            self.solver.set_condensed(*self.kinematic_outputs(z0, s_v[3:], u_prev_n, controls, bias))
            plan = self.solver.solve(z0, u_prev_n, r_n)
            controls = _held(plan.u, self.horizon, plan.u[-1])
        if self.observer is not None:
            self.observer.predicted(self.norm.denormalise_state(plan.y[0])[3:])
        self._plan_u = plan.u
        return plan


def _held(u: np.ndarray, n: int, last: np.ndarray) -> np.ndarray:
    """The first n rows of u, padded with `last` held."""
    u = np.asarray(u, dtype=np.float64)[:n]
    return np.vstack([u, np.tile(last, (n - len(u), 1))]) if len(u) < n else u
