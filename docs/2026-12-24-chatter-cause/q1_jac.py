# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Q1 fix candidate: DDK-MPC (kinematic pose) whose velocity read-out is the model's own decoder
linearised along the nominal latent plan each step (the Jacobian), instead of the constant C_ls.

usage: q1_jac.py quick|full hold|plan [N ...]   (hold|plan: the nominal controls, track.readout_nominal)
"""

import sys

import harness as H
import numpy as np

from ddk.mpc import latent_rollout
from ddk.mpc_linearised import KinematicTracker
from pipeline.track import controllers as ctl


class JacKinematic(KinematicTracker):
    def plan(self, z0, s_v, s_n, u_prev_n, r_n):
        controls = self.nominal_controls(u_prev_n)
        pb = self.solver.problem
        Z = latent_rollout(self.model.A, self.model.B, z0, controls)
        S, J = self.model.linearise(Z)
        pb.set_readout(J[1:], S[1:] - np.einsum("imk,ik->im", J[1:], Z[1:]))
        self._lti = (pb.Sx.copy(), pb.Su.copy(), pb.offset.copy())
        bias = np.zeros(self.model.m)
        if self.observer is not None:
            bias = bias + (s_n - S[0])  # 0 for DDK's read-out (exact at step 0)
            bias = bias + self.observer.ramp(s_v[3:], self.horizon, self.model.m, self.norm.state_scale)
        self.solver.set_condensed(*self.kinematic_outputs(z0, s_v[3:], u_prev_n, controls, bias))
        plan = self.solver.solve(z0, u_prev_n, r_n)
        if self.observer is not None:
            self.observer.predicted(plan.y[0, 3:] * self.norm.state_scale[3:] + self.norm.state_center[3:])
        self._plan_u = plan.u
        return plan


def builder(st, h, ref):

    from ddk.mpc import LatentModel
    from ddk.mpc_linearised import Nominal
    from pipeline.channels import DT

    model, norm, cfg = st.model, st.normalisation, st.cfg
    C, d, _ = st.readout(h)
    latent = LatentModel(
        A=np.asarray(model.A), B=np.asarray(model.B), m=norm.m, encode=ctl._encoder(model), C=C, d=d, linearise=model.read_linearised
    )
    lo, hi = st.u_phys
    tr = JacKinematic(
        latent, norm, st.mpc(h), Nominal(along=cfg.readout_nominal, iterations=1), observer=cfg.observer, dt=DT, u_phys_min=lo, u_phys_max=hi
    )

    def c(s, r, u):
        out, plan = tr.step(s, r, u)
        return out, plan.solve_time_s

    return c, (lambda: dict(tr.solver.fallbacks))


if __name__ == "__main__":
    mode, nominal = sys.argv[1], sys.argv[2]
    Ns = [int(x) for x in sys.argv[3:]] or [30]
    for N in Ns:
        if mode == "quick":
            H.quick(f"jacobian {nominal}", h=N, builder=builder, overrides={"readout_nominal": nominal})
        else:
            H.run(f"jacobian {nominal}", horizons=(N,), builder=builder, overrides={"readout_nominal": nominal})
