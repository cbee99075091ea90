"""Planar rigid-body kinematics: the pose a velocity trajectory drives to.

The state (DESIGN.md) is (x, y, yaw) in a fixed frame and (vx, vy, yaw_rate) in the body
frame. The pose is not dynamics to be learned: it is the integral

    yaw' = yaw_rate,    x' = vx cos(yaw) - vy sin(yaw),    y' = vx sin(yaw) + vy cos(yaw),

which a linear latent model can only approximate (the rotation is a product of state entries).
`integrate_pose` evaluates it on the 20 ms grid by the trapezoidal rule, first the yaw from the
yaw rate, then the position from the body velocities rotated by that yaw. Second order in the
step: on a constant-speed circle its error over 10 s at 20 ms is below a millimetre.

`scale` (s_x, s_y) multiplies the body velocities in the position integral only (the yaw is the yaw
rate's): the pose a model integrates from velocities that read `1 / s` of what moves the logged pose
(a tyre radius off, a lateral-velocity estimator's gain; `ddk.pose_readout.fit_velocity_scale`).
None is (1, 1), bit for bit.
"""

from __future__ import annotations

import functools

import numpy as np

from ddk.channels import DT


def integrate_pose(states: np.ndarray, dt: float = DT, scale: np.ndarray | None = None) -> np.ndarray:
    """states (..., T, 6) as (x, y, yaw, vx, vy, yaw_rate) -> a copy whose pose at steps 1..T-1 is
    integrated from the pose at step 0 and the velocities at every step (trapezoidal rule), the body
    velocities times `scale` (s_x, s_y) in the position integral where given.

    Step 0 and the velocity columns are returned unchanged.
    """
    s = np.asarray(states, dtype=np.float64)
    if s.ndim < 2 or s.shape[-1] != 6:
        raise ValueError(f"states must be (..., T, 6), got {s.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    out = s.copy()
    half = 0.5 * dt
    vx, vy, r = s[..., 3], s[..., 4], s[..., 5]
    if scale is not None:
        sx, sy = _scale(scale)
        vx, vy = sx * vx, sy * vy
    yaw = np.concatenate([s[..., :1, 2], s[..., :1, 2] + np.cumsum(half * (r[..., 1:] + r[..., :-1]), axis=-1)], axis=-1)
    c, sn = np.cos(yaw), np.sin(yaw)
    xdot, ydot = vx * c - vy * sn, vx * sn + vy * c
    out[..., 2] = yaw
    out[..., 1:, 0] = s[..., :1, 0] + np.cumsum(half * (xdot[..., 1:] + xdot[..., :-1]), axis=-1)
    out[..., 1:, 1] = s[..., :1, 1] + np.cumsum(half * (ydot[..., 1:] + ydot[..., :-1]), axis=-1)
    return out


@functools.lru_cache(maxsize=16)
def trapezoid_weights(steps: int, dt: float = DT) -> np.ndarray:
    """(T, T) W with (W f)_i = the trapezoidal integral of f_0 .. f_i over [0, i dt] (row 0 is zero).

    Read-only and cached: DDK-MPC's kinematic pose linearises with it every control step."""
    W = np.tril(np.full((steps, steps), dt))
    W[:, 0] = 0.5 * dt
    W[np.arange(steps), np.arange(steps)] = 0.5 * dt
    W[0] = 0.0
    W.flags.writeable = False
    return W


def _scale(scale: np.ndarray) -> tuple[float, float]:
    a = np.asarray(scale, dtype=np.float64)
    if a.shape != (2,) or not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"velocity scale must be two positive finite numbers, got {scale!r}")
    return float(a[0]), float(a[1])


def linearise_pose(velocities: np.ndarray, dt: float = DT, scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pose `integrate_pose` drives to from pose 0 and its Jacobian in the velocities (the body
    velocities times `scale` in the position integral where given).

    velocities (T, 3) as (vx, vy, yaw_rate) at steps 0 .. T-1 -> poses (T, 3) as (x, y, yaw) and
    J (T, 3, T, 3) with J[i, a, j, b] = d pose_i[a] / d velocity_j[b]: what a linear MPC needs to
    predict the pose of a velocity plan near this one to first order (DDK-MPC, pose kinematic).
    """
    v = np.asarray(velocities, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"velocities must be (T, 3), got {v.shape}")
    if scale is not None:
        sx, sy = _scale(scale)
        poses, J = linearise_pose(v * [sx, sy, 1.0], dt)
        return poses, J * np.array([sx, sy, 1.0])  # d/dv = d/d(scaled v) times the scale
    T = len(v)
    W = trapezoid_weights(T, dt)
    yaw = W @ v[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    xdot, ydot = v[:, 0] * c - v[:, 1] * s, v[:, 0] * s + v[:, 1] * c
    poses = np.stack([W @ xdot, W @ ydot, yaw], axis=1)
    J = np.zeros((T, 3, T, 3))
    J[:, 0, :, 0], J[:, 0, :, 1], J[:, 0, :, 2] = W * c, -W * s, -(W * ydot) @ W
    J[:, 1, :, 0], J[:, 1, :, 1], J[:, 1, :, 2] = W * s, W * c, (W * xdot) @ W
    J[:, 2, :, 2] = W
    return poses, J
