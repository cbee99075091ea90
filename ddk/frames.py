"""Vehicle-frame change of poses (DESIGN.md): rotate/translate x, y, yaw; velocities are body-frame."""

from __future__ import annotations

import numpy as np


def to_vehicle_frame(states: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Move states into the frame of `origin`.

    states: (..., T, 6) with columns (x, y, yaw, vx, vy, yaw_rate).
    origin: (..., 3) as (xo, yo, psio), broadcast over T.
    """
    states = np.asarray(states, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    xo = origin[..., 0, None]
    yo = origin[..., 1, None]
    po = origin[..., 2, None]
    c, s = np.cos(po), np.sin(po)
    dx = states[..., 0] - xo
    dy = states[..., 1] - yo
    out = states.copy()
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = states[..., 2] - po
    return out


def from_vehicle_frame(states: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Inverse of `to_vehicle_frame`."""
    states = np.asarray(states, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    xo = origin[..., 0, None]
    yo = origin[..., 1, None]
    po = origin[..., 2, None]
    c, s = np.cos(po), np.sin(po)
    xl, yl = states[..., 0], states[..., 1]
    out = states.copy()
    out[..., 0] = c * xl - s * yl + xo
    out[..., 1] = s * xl + c * yl + yo
    out[..., 2] = states[..., 2] + po
    return out
