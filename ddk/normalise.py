"""Affine normalisation of states and controls (paper Sec. V-A).

Velocities map to [-bound_v, bound_v] (2), controls to [-1, 1], poses (after the
frame change) to [-2, 2] with their centre fixed at 0 so that the frame origin
stays the origin. Statistics come from the training split only; the object is
stored beside the episodes and inside every model file.
"""

from __future__ import annotations

import json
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
) -> Normalisation:
    """Fit from training data.

    velocities: (N, m - n_pose) samples; poses_in_frame: (N, n_pose) poses of
    training windows already moved into their vehicle frames; controls: (N, n).
    """
    vmin, vmax = velocities.min(axis=0), velocities.max(axis=0)
    v_center = (vmax + vmin) / 2
    v_scale = np.maximum((vmax - vmin) / (2 * velocity_bound), 1e-9)
    p_scale = np.maximum(np.abs(poses_in_frame).max(axis=0) / pose_bound, 1e-9)
    cmin, cmax = controls.min(axis=0), controls.max(axis=0)
    c_center = (cmax + cmin) / 2
    c_scale = np.maximum((cmax - cmin) / (2 * control_bound), 1e-9)
    return Normalisation(
        state_names=tuple(state_names),
        control_names=tuple(control_names),
        state_center=np.concatenate([np.zeros(n_pose), v_center]),
        state_scale=np.concatenate([p_scale, v_scale]),
        control_center=c_center,
        control_scale=c_scale,
    )
