"""Affine normalisation of states and controls (paper Sec. V-A).

Velocities map to [-bound_v, bound_v] (2), controls to [-1, 1], poses (after the
frame change) to [-2, 2] with their centre fixed at 0 so that the frame origin
stays the origin. Statistics come from the training split only; the object is
stored beside the episodes and inside every model file.

The paper centres each velocity and control on its range's midpoint. The channels named `zero_centred`
keep 0 at 0 instead (scale: the largest |value| over the bound): the lateral ones, whose physics is odd
(steering left and right mirror each other), so that driving straight (no steering, no yaw rate, no
lateral velocity) is the origin of the normalised space, which a map without a bias (DDK's A z + B u)
holds exactly. With midpoint centres, straight driving sat at steer -0.20, yaw rate -0.035 normalised
on the default run (the range of the steering wheel is not symmetric), a steady state a linear model
must learn to hold; centred at 0, DDK's test RMSE fell on all 18 cells of the default run, yaw rate
at 2 s by 21 % (docs/2026-12-24-zero-centred.md).
"""

from __future__ import annotations

import json
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Normalisation:
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    state_center: np.ndarray  # (m,)
    state_scale: np.ndarray  # (m,)  normalised = (value - center) / scale
    control_center: np.ndarray  # (n,)
    control_scale: np.ndarray  # (n,)

    @property
    def m(self) -> int:
        return len(self.state_names)

    @property
    def n(self) -> int:
        return len(self.control_names)

    def normalise_state(self, s: np.ndarray) -> np.ndarray:
        return (np.asarray(s) - self.state_center) / self.state_scale

    def denormalise_state(self, s: np.ndarray) -> np.ndarray:
        return np.asarray(s) * self.state_scale + self.state_center

    def normalise_control(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u) - self.control_center) / self.control_scale

    def denormalise_control(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u) * self.control_scale + self.control_center

    def to_dict(self) -> dict:
        return {
            "format_version": FORMAT_VERSION,
            "state": {name: {"center": float(c), "scale": float(s)} for name, c, s in zip(self.state_names, self.state_center, self.state_scale)},
            "control": {
                name: {"center": float(c), "scale": float(s)} for name, c, s in zip(self.control_names, self.control_center, self.control_scale)
            },
        }

    @classmethod
    def from_dict(cls, d: dict) -> Normalisation:
        if d.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"normalisation format_version {d.get('format_version')!r}, expected {FORMAT_VERSION}")
        st, ct = d["state"], d["control"]
        scales = [v["scale"] for v in st.values()] + [v["scale"] for v in ct.values()]
        if not all(np.isfinite(s) and s > 0 for s in scales):
            raise ValueError("normalisation scales must be finite and positive")
        return cls(
            state_names=tuple(st),
            control_names=tuple(ct),
            state_center=np.array([v["center"] for v in st.values()], dtype=np.float64),
            state_scale=np.array([v["scale"] for v in st.values()], dtype=np.float64),
            control_center=np.array([v["center"] for v in ct.values()], dtype=np.float64),
            control_scale=np.array([v["scale"] for v in ct.values()], dtype=np.float64),
        )

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Normalisation:
        return cls.from_dict(json.loads(Path(path).read_text()))


def fit_normalisation(
    state_names: tuple[str, ...],
    control_names: tuple[str, ...],
    velocities: np.ndarray,
    poses_in_frame: np.ndarray,
    controls: np.ndarray,
    pose_bound: float = 2.0,
    velocity_bound: float = 2.0,
    control_bound: float = 1.0,
    n_pose: int = 3,
    zero_centred: Collection[str] = (),
) -> Normalisation:
    """Fit from training data.

    velocities: (N, m - n_pose) samples; poses_in_frame: (N, n_pose) poses of
    training windows already moved into their vehicle frames; controls: (N, n).
    zero_centred: velocity and control names normalised about 0 (module docstring); ValueError for a name that is
    neither.
    """
    velocity_names, control_names = tuple(state_names[n_pose:]), tuple(control_names)
    unknown = sorted(set(zero_centred) - set(velocity_names) - set(control_names))
    if unknown:
        raise ValueError(f"zero_centred names {unknown} are neither a velocity {list(velocity_names)} nor a control {list(control_names)}")
    v_center, v_scale = _centre_and_scale(velocities, velocity_bound, [n in zero_centred for n in velocity_names])
    p_scale = np.maximum(np.abs(poses_in_frame).max(axis=0) / pose_bound, 1e-9)
    c_center, c_scale = _centre_and_scale(controls, control_bound, [n in zero_centred for n in control_names])
    return Normalisation(
        state_names=tuple(state_names),
        control_names=tuple(control_names),
        state_center=np.concatenate([np.zeros(n_pose), v_center]),
        state_scale=np.concatenate([p_scale, v_scale]),
        control_center=c_center,
        control_scale=c_scale,
    )


def _centre_and_scale(values: np.ndarray, bound: float, zero: list[bool]) -> tuple[np.ndarray, np.ndarray]:
    """Per column: the range's midpoint and half-range over `bound`, or where `zero` says, 0 and max |value| over `bound`
    (so that [-bound, bound] holds every value either way)."""
    vmin, vmax = values.min(axis=0), values.max(axis=0)
    zero_col = np.asarray(zero, dtype=bool)
    centre = np.where(zero_col, 0.0, (vmax + vmin) / 2)
    scale = np.where(zero_col, np.maximum(np.abs(vmin), np.abs(vmax)) / bound, (vmax - vmin) / (2 * bound))
    return centre, np.maximum(scale, 1e-9)
