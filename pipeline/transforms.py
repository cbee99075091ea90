"""Transforms from DBC signals / CSV columns to a pipeline channel (docs/contracts.md).

A registry of name -> `Transform`; a vehicle profile names one per channel. Each
is a pure function of its input arrays (one per named signal, in the order the
profile lists them), the channel's `params` and a `TransformContext` (the local
frame's reference), so batch ingest and a streaming listener get the same values.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.geodesy import local_from_geodetic


@dataclass(frozen=True)
class TransformContext:
    """What a transform may need beyond its inputs: the origin of the local x/y frame."""

    reference: tuple[float, float] | None = None  # (lat0, lon0) [deg]


@dataclass(frozen=True)
class Transform:
    fn: Callable[[list[np.ndarray], Mapping, TransformContext], np.ndarray]
    arity: int  # number of input signals
    params: Mapping[str, float]  # accepted params and their defaults
    # Nonlinear-in-time transforms (unwrapping) must see raw samples, in order;
    # `needs_samples` forbids feeding them from signals of different messages.
    needs_samples: bool = False


def _linear(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    # scale/offset are applied by the caller for every transform
    return np.asarray(x[0], dtype=np.float64)


def _need_reference(ctx: TransformContext) -> tuple[float, float]:
    if ctx.reference is None:
        raise ValueError("geodetic transform without a reference (no position fix yet)")
    return ctx.reference


def _geodetic_east(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    lat0, lon0 = _need_reference(ctx)
    return local_from_geodetic(x[0], x[1], lat0, lon0)[0]


def _geodetic_north(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    lat0, lon0 = _need_reference(ctx)
    return local_from_geodetic(x[0], x[1], lat0, lon0)[1]


def _compass_heading_deg(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    # clockwise-from-north degrees -> counter-clockwise-from-east radians, then unwrapped
    # so that linear interpolation between samples never runs the long way round.
    yaw = np.pi / 2.0 - np.deg2rad(np.asarray(x[0], dtype=np.float64))
    out = np.full_like(yaw, np.nan)
    ok = np.isfinite(yaw)
    out[ok] = np.unwrap(yaw[ok])
    return out


def _pedal_from_throttle_brake(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    throttle = np.asarray(x[0], dtype=np.float64) / float(p["throttle_full"])
    brake = np.asarray(x[1], dtype=np.float64) / float(p["brake_full"])
    return np.clip(throttle - brake, -1.0, 1.0)


TRANSFORMS: dict[str, Transform] = {
    "linear": Transform(_linear, 1, {}),
    "geodetic_east": Transform(_geodetic_east, 2, {}),
    "geodetic_north": Transform(_geodetic_north, 2, {}),
    "compass_heading_deg": Transform(_compass_heading_deg, 1, {}, needs_samples=True),
    "pedal_from_throttle_brake": Transform(_pedal_from_throttle_brake, 2, {"throttle_full": 100.0, "brake_full": 100.0}),
}

GEODETIC = ("geodetic_east", "geodetic_north")


def apply(name: str, inputs: list[np.ndarray], params: Mapping, ctx: TransformContext, scale: float = 1.0, offset: float = 0.0) -> np.ndarray:
    """`scale * transform(inputs) + offset` (for `linear`: `scale * signal + offset`)."""
    t = TRANSFORMS[name]
    full = {**t.params, **dict(params)}
    return scale * t.fn(inputs, full, ctx) + offset
