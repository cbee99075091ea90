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

Coordinates (`Normalisation.coordinates`, DDK's `model.coordinates`): "velocities" is the above, an affine map
of each channel. "curvature" first divides the lateral velocity and the yaw rate by the speed, beta = vy / max(vx,
v0) and kappa = yaw_rate / max(vx, v0) (v0 = `floor`, 1 m/s), then normalises affinely: in those coordinates the
kinematic car's steering gain (kappa = delta / L) is the same at every speed, while its yaw rate's is vx / L, which
a model linear in its lifted state with one input matrix cannot hold (docs/2026-12-24-curvature.md). vx is kept, so
the map is exactly invertible. `in_curvature` derives the normalisation a model trains with from the episodes'.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1
COORDINATES = ("velocities", "curvature")
CURVED = ("vy", "yaw_rate")  # the channels "curvature" divides by max(vx, floor)


@dataclass(frozen=True)
class Normalisation:
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    state_center: np.ndarray  # (m,)
    state_scale: np.ndarray  # (m,)  normalised = (value - center) / scale
    control_center: np.ndarray  # (n,)
    control_scale: np.ndarray  # (n,)
    # "velocities": normalised = (value - center) / scale; "curvature": vy, yaw_rate divided by max(vx, floor) first
    coordinates: str = "velocities"
    floor: float = 1.0  # [m/s] v0 of the curvature coordinates

    def __post_init__(self) -> None:
        if self.coordinates not in COORDINATES:
            raise ValueError(f"coordinates must be one of {COORDINATES}, got {self.coordinates!r}")
        if self.coordinates == "curvature":
            missing = sorted(set(("vx", *CURVED)) - set(self.state_names))
            if missing:
                raise ValueError(f"curvature coordinates need the states vx, vy, yaw_rate; {missing} missing from {list(self.state_names)}")
            if not (np.isfinite(self.floor) and self.floor > 0):
                raise ValueError(f"the curvature coordinates' floor must be a positive speed, got {self.floor!r}")

    @property
    def affine(self) -> bool:
        """True where normalising is (value - center) / scale alone: what a consumer that applies
        center and scale itself (the exports, LTV-MPC) needs."""
        return self.coordinates == "velocities"

    def _curved(self) -> tuple[int, list[int]]:
        names = list(self.state_names)
        return names.index("vx"), [names.index(c) for c in CURVED]

    def to_coordinates(self, s: np.ndarray) -> np.ndarray:
        """Physical states (..., m) -> the model's coordinates (..., m), physical units (a copy)."""
        s = np.array(s, dtype=np.float64)
        if self.coordinates == "curvature":
            ivx, rows = self._curved()
            s[..., rows] /= np.maximum(s[..., ivx], self.floor)[..., None]
        return s

    def from_coordinates(self, t: np.ndarray) -> np.ndarray:
        """The model's coordinates (..., m) -> physical states (..., m) (a copy); the inverse of `to_coordinates`."""
        t = np.array(t, dtype=np.float64)
        if self.coordinates == "curvature":
            ivx, rows = self._curved()
            t[..., rows] *= np.maximum(t[..., ivx], self.floor)[..., None]
        return t

    def state_jacobian(self, s_norm: np.ndarray) -> np.ndarray:
        """d denormalise_state / d s_norm at normalised states (..., m): (..., m, m) (diag(scale) where affine).
        At vx = floor exactly the one-sided derivative from above."""
        s_norm = np.asarray(s_norm, dtype=np.float64)
        J = np.zeros((*s_norm.shape[:-1], self.m, self.m))
        idx = np.arange(self.m)
        J[..., idx, idx] = self.state_scale
        if self.coordinates == "curvature":
            ivx, rows = self._curved()
            t = s_norm * self.state_scale + self.state_center  # the model's coordinates, physical units
            vx = t[..., ivx]
            above = (vx > self.floor).astype(np.float64)
            for r in rows:
                J[..., r, r] = self.state_scale[r] * np.maximum(vx, self.floor)
                J[..., r, ivx] = t[..., r] * above * self.state_scale[ivx]
        return J

    @property
    def m(self) -> int:
        return len(self.state_names)

    @property
    def n(self) -> int:
        return len(self.control_names)

    def normalise_state(self, s: np.ndarray) -> np.ndarray:
        if self.coordinates != "velocities":
            s = self.to_coordinates(s)
        return (np.asarray(s) - self.state_center) / self.state_scale

    def denormalise_state(self, s: np.ndarray) -> np.ndarray:
        out = np.asarray(s) * self.state_scale + self.state_center
        return out if self.coordinates == "velocities" else self.from_coordinates(out)

    def normalise_control(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u) - self.control_center) / self.control_scale

    def denormalise_control(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(u) * self.control_scale + self.control_center

    def to_dict(self) -> dict:
        out = {
            "format_version": FORMAT_VERSION,
            "state": {name: {"center": float(c), "scale": float(s)} for name, c, s in zip(self.state_names, self.state_center, self.state_scale)},
            "control": {
                name: {"center": float(c), "scale": float(s)} for name, c, s in zip(self.control_names, self.control_center, self.control_scale)
            },
        }
        if self.coordinates != "velocities":  # a file without the key is in velocities (every file before curvature)
            out["coordinates"] = {"kind": self.coordinates, "floor_m_s": float(self.floor)}
        return out

    @classmethod
    def from_dict(cls, d: dict) -> Normalisation:
        if d.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"normalisation format_version {d.get('format_version')!r}, expected {FORMAT_VERSION}")
        st, ct = d["state"], d["control"]
        coords = d.get("coordinates", {"kind": "velocities", "floor_m_s": 1.0})
        if not isinstance(coords, dict) or set(coords) != {"kind", "floor_m_s"}:
            raise ValueError(f"normalisation coordinates must be {{kind, floor_m_s}}, got {coords!r}")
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
            coordinates=coords["kind"],
            floor=float(coords["floor_m_s"]),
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


def in_curvature(norm: Normalisation, speed: float, vx_weight: float = 1.0, floor: float = 1.0) -> Normalisation:
    """The normalisation of a model in curvature coordinates, from the episodes' `norm` (in velocities): beta and
    kappa normalised as the lateral velocity and yaw rate they make at `speed` [m/s] (center and scale of vy,
    yaw_rate divided by it), so that in the loss a kappa error weighs as the yaw-rate error it makes there; vx's
    scale divided by `vx_weight` (its errors weigh vx_weight^2 as much: the lateral channels, normalised finer, would
    otherwise take the loss from it; docs/2026-12-24-curvature.md)."""
    if not norm.affine:
        raise ValueError(f"in_curvature takes a normalisation in velocities, got {norm.coordinates!r}")
    if not (speed > 0 and vx_weight > 0):
        raise ValueError(f"curvature coordinates need a positive speed and vx weight, got {speed!r}, {vx_weight!r}")
    names = list(norm.state_names)
    if "vx" not in names:
        raise ValueError(f"curvature coordinates need the state vx, not in {names}")
    center, scale = norm.state_center.copy(), norm.state_scale.copy()
    for ch in CURVED:
        if ch in names:
            center[names.index(ch)] /= speed
            scale[names.index(ch)] /= speed
    scale[names.index("vx")] /= vx_weight
    return dataclasses.replace(norm, state_center=center, state_scale=scale, coordinates="curvature", floor=float(floor))
