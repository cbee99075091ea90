"""What the fitted bicycle knows, as a start for DDK's state block: its discrete linearisation.

The physics baseline (`ddk.baselines.physics`) is a non-linear single-track model. About straight
driving at its reference speed v = vx_ref, with the pedal that holds that speed (vx' = 0), its
Jacobians are (state x, y, yaw, vx, vy, r; controls steer, pedal; delta = steer / ratio):

    x'  = vx                                  y'  = v yaw + vy
    yaw' = r                                  vx' = -2 c_d v vx + k_pos pedal
    vy' = (a_v / v) vy + (a_r / v - v) r + (a_delta / ratio) steer
    r'  = (b_v / v) vy + (b_r / v) r     + (b_delta / ratio) steer

Discretised exactly over one step dt with the control held (the zero-order hold, one matrix
exponential of [[J, G], [0, 0]] dt), then moved into the normalised units DDK trains in:
s = c + S s_n, u = c_u + S_u u_n gives A_n = S^-1 A_d S, B_n = S^-1 B_d S_u (the offsets of the
operating point are not a linear map's to hold: DDK has no bias, and its features learn the rest).

With few training windows DDK's state block, which starts as s' = s (D = 0, `ddk.koopman
.CoupledOperator`), has to learn from the data alone what this five-parameter model already
identifies; starting it here (`KoopmanNet.start_state_block`) hands it that knowledge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ddk.baselines.physics import BicycleModel
from ddk.channels import STATE
from ddk.normalise import Normalisation

CONTROLS: tuple[str, ...] = ("steer", "pedal")  # the bicycle's, in its order


@dataclass(frozen=True)
class StateBlock:
    """The linear map s_{k+1} = A s_k + B u_k of the state, normalised units, and where it came from."""

    A: np.ndarray  # (m, m)
    B: np.ndarray  # (m, n)
    vx_ref: float  # [m/s] the speed of the linearisation
    pedal_trim: float  # the pedal that holds vx_ref


def trim_pedal(model: BicycleModel) -> float:
    """The pedal at which vx' = 0 at vx_ref on a straight (drag and rolling resistance balanced)."""
    p, v = model.params, model.vx_ref
    resist = p.c_d * v * abs(v) + p.c_r
    if resist >= 0:
        return resist / p.k_pos if p.k_pos > 0 else 0.0
    return resist / p.k_neg if p.k_neg > 0 else 0.0


def continuous_jacobians(model: BicycleModel) -> tuple[np.ndarray, np.ndarray]:
    """(J (6, 6), G (6, 2)): d(ds/dt)/ds and d(ds/dt)/du at straight driving, vx_ref, pedal trim (module doc)."""
    p, v, ratio = model.params, model.vx_ref, model.config.steering_ratio
    if ratio is None:
        raise ValueError("the physics model has no steering ratio")
    J = np.zeros((6, 6))
    J[0, 3] = 1.0
    J[1, 2], J[1, 4] = v, 1.0
    J[2, 5] = 1.0
    J[3, 3] = -2.0 * p.c_d * abs(v)
    J[4, 4], J[4, 5] = p.a_v / v, p.a_r / v - v
    J[5, 4], J[5, 5] = p.b_v / v, p.b_r / v
    G = np.zeros((6, 2))
    G[3, 1] = p.k_pos if trim_pedal(model) >= 0 else p.k_neg
    G[4, 0], G[5, 0] = p.a_delta / ratio, p.b_delta / ratio
    return J, G


def discrete_linearisation(model: BicycleModel) -> tuple[np.ndarray, np.ndarray]:
    """(A_d (6, 6), B_d (6, 2)) in physical units over one step, the control held (zero-order hold)."""
    J, G = continuous_jacobians(model)
    M = np.zeros((8, 8))
    M[:6, :6], M[:6, 6:] = J, G
    E = expm(M * model.config.dt)
    return E[:6, :6], E[:6, 6:]


def state_block(model: BicycleModel, normalisation: Normalisation) -> StateBlock:
    """The bicycle's discrete linearisation in the normalised units of `normalisation` (DESIGN.md's
    six states, `ddk.channels`' order, and the controls steer, pedal)."""
    if tuple(normalisation.state_names) != STATE or tuple(normalisation.control_names) != CONTROLS:
        raise ValueError(f"the bicycle's states and controls are {list(STATE)}, {list(CONTROLS)}; the data's differ")
    A_d, B_d = discrete_linearisation(model)
    S, Su = normalisation.state_scale, normalisation.control_scale
    A = A_d * S[None, :] / S[:, None]
    B = B_d * Su[None, :] / S[:, None]
    return StateBlock(A, B, model.vx_ref, trim_pedal(model))


def velocity_rows(block: StateBlock) -> tuple[np.ndarray, np.ndarray]:
    """(A (m, m), B (m, n)): the bicycle's velocity rows (vx, vy, yaw rate), the pose rows NaN (free:
    `KoopmanNet.start_state_block` leaves them where a fresh net starts, `ddk.train.state_pull` does not pull them).

    The pose rows are left free: x' = x + dt vx is affine in the normalised state (vx's
    centre, the mean speed, times dt), which a map without a bias cannot hold (started there, the
    latent x would fall behind by the mean speed x the horizon); the velocity rows' offsets are the
    small lateral centres and the pedal's distance from the trim. The pose DDK predicts by default
    is integrated from these velocities (model.pose), not read from these rows."""
    A, B = np.full_like(block.A, np.nan), np.full_like(block.B, np.nan)
    v = slice(len(STATE) - 3, len(STATE))
    A[v], B[v] = block.A[v], block.B[v]
    return A, B


def simulated_episodes(
    model: BicycleModel, episodes: list[tuple[np.ndarray, np.ndarray]], steer_gain: float, length: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The fitted bicycle driven past the training data's envelope: each episode cut into `length`-step
    pieces, each piece re-simulated by the bicycle from its real first state with the steer scaled by
    `steer_gain` (the pedal as logged). Restarting from the real state every piece keeps the speeds
    near the logged ones (an open-loop run of minutes would drift). Returns (states, controls) pieces."""
    out = []
    for s, u in episodes:
        for a in range(0, len(s) - length + 1, length):
            uu = u[a : a + length].copy()
            uu[:, 0] *= steer_gain
            pred = model.predict(s[None, a : a + 1], uu[None, :-1])[0]  # (length, 6): the first state, then length - 1 steps
            out.append((pred, uu))
    return out
