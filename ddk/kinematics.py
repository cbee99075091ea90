"""Planar rigid-body kinematics: the pose a velocity trajectory drives to.

The state (DESIGN.md) is (x, y, yaw) in a fixed frame and (vx, vy, yaw_rate) in the body
frame. The pose is not dynamics to be learned: it is the integral

    yaw' = yaw_rate,    x' = vx cos(yaw) - vy sin(yaw),    y' = vx sin(yaw) + vy cos(yaw),

which a linear latent model can only approximate (the rotation is a product of state entries).
`integrate_pose` evaluates it on the 20 ms grid by the trapezoidal rule, first the yaw from the
yaw rate, then the position from the body velocities rotated by that yaw. Second order in the
step: on a constant-speed circle its error over 10 s at 20 ms is below a millimetre.
"""

from __future__ import annotations

import numpy as np

GRID_DT = 0.02  # [s] the pipeline's grid (DESIGN.md; pipeline.channels.DT, a test holds them equal)


def integrate_pose(states: np.ndarray, dt: float = GRID_DT) -> np.ndarray:
    """states (..., T, 6) as (x, y, yaw, vx, vy, yaw_rate) -> a copy whose pose at steps 1..T-1 is
    integrated from the pose at step 0 and the velocities at every step (trapezoidal rule).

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
    yaw = np.concatenate([s[..., :1, 2], s[..., :1, 2] + np.cumsum(half * (r[..., 1:] + r[..., :-1]), axis=-1)], axis=-1)
    c, sn = np.cos(yaw), np.sin(yaw)
    xdot, ydot = vx * c - vy * sn, vx * sn + vy * c
    out[..., 2] = yaw
    out[..., 1:, 0] = s[..., :1, 0] + np.cumsum(half * (xdot[..., 1:] + xdot[..., :-1]), axis=-1)
    out[..., 1:, 1] = s[..., :1, 1] + np.cumsum(half * (ydot[..., 1:] + ydot[..., :-1]), axis=-1)
    return out
