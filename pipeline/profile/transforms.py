"""Transforms from DBC signals / table columns to a pipeline channel (docs/contracts.md, "Transforms").

A registry of name -> `Transform`; a vehicle profile names one per channel. Each
is a pure function of its input arrays (one per named signal or column, in the
order the profile lists them), the channel's `params` and a `TransformContext`
(the local frame's reference), so batch ingest and a streaming listener get the
same values. The channel value is `scale * transform(inputs) + offset`.

Angle transforms that unwrap (`period` set) are unwrapped by `unwrap`, which
carries its state from one chunk of samples to the next and adds whole periods
only, so a log unwrapped in chunks equals the log unwrapped whole, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from pipeline.profile.geodesy import local_from_geodetic

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class TransformContext:
    """What a transform may need beyond its inputs: the origin of the local x/y frame.

    One context serves the channels of one batch of samples: x (geodetic_east) and y (geodetic_north) of one
    latitude/longitude pair are one projection, made once (`_projected`) and kept here for the other."""

    reference: tuple[float, float] | None = None  # (lat0, lon0) [deg]
    _projections: list[tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]] = field(default_factory=list, compare=False, repr=False)


@dataclass(frozen=True)
class Param:
    """One transform parameter: its default (None: required) and what values it takes."""

    default: float | None
    kind: str = "positive"  # positive (a number > 0) | weights (one finite number per input, any sign)
    doc: str = ""


@dataclass(frozen=True)
class Transform:
    fn: Callable[[list[np.ndarray], Mapping, TransformContext], np.ndarray]
    arity: int | None  # number of inputs; None: one or more
    doc: str  # what it computes, with the units of its inputs and output
    params: Mapping[str, Param] = field(default_factory=dict)
    # Transforms that must see raw samples in time order (unwrapping) take all their
    # inputs from one message or table source.
    needs_samples: bool = False
    period: float | None = None  # output unwrapped with this period (`unwrap`)

    def arity_ok(self, n: int) -> bool:
        return n >= 1 if self.arity is None else n == self.arity

    def arity_text(self) -> str:
        return "one or more inputs" if self.arity is None else f"{self.arity} signal(s)"

    def defaults(self) -> dict[str, float]:
        return {k: p.default for k, p in self.params.items() if p.default is not None}


def _f(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _linear(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return _f(x[0])  # scale/offset are applied by the caller for every transform


def _sum(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    out = _f(x[0]).copy()
    for v in x[1:]:
        out = out + _f(v)
    return out


def _mean(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return _sum(x, p, ctx) / float(len(x))


def _weighted(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    w = p["weights"]
    out = float(w[0]) * _f(x[0])
    for wi, v in zip(w[1:], x[1:]):
        out = out + float(wi) * _f(v)
    return out


def _need_reference(ctx: TransformContext) -> tuple[float, float]:
    if ctx.reference is None:
        raise ValueError("geodetic transform without a reference (no position fix yet)")
    return ctx.reference


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _projected(x: list[np.ndarray], ctx: TransformContext) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) of latitude x[0], longitude x[1]: one PROJ call for both channels of a batch (the x and the y
    channel pass the same samples, as equal arrays, not the same objects), matched bit for bit."""
    lat0, lon0 = _need_reference(ctx)
    lat, lon = _f(x[0]), _f(x[1])
    for a, b, out in ctx._projections:
        if _same_bits(a, lat) and _same_bits(b, lon):
            return out
    out = local_from_geodetic(lat, lon, lat0, lon0)
    ctx._projections[:] = [(lat, lon, out)]  # the last one only: x and y are asked for one after the other
    return out


def _geodetic_east(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return _projected(x, ctx)[0]


def _geodetic_north(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return _projected(x, ctx)[1]


def _compass_heading_deg(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    # clockwise-from-true-north degrees -> counter-clockwise-from-east radians (unwrapped by `unwrap`). The
    # meridian convergence needs the position, which another message may carry at other times: the
    # gridder adds it on the grid, at each row's x/y (pipeline.grid.gridding, geodesy.yaw_from_heading).
    return np.pi / 2.0 - np.deg2rad(_f(x[0]))


def _rad(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return _f(x[0])


def _deg_to_rad(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    return np.deg2rad(_f(x[0]))


def _pedal_from_throttle_brake(x: list[np.ndarray], p: Mapping, ctx: TransformContext) -> np.ndarray:
    throttle = _f(x[0]) / float(p["throttle_full"])
    brake = _f(x[1]) / float(p["brake_full"])
    return np.clip(throttle - brake, -1.0, 1.0)


TRANSFORMS: dict[str, Transform] = {
    "linear": Transform(_linear, 1, "the input as it is: value = scale * x + offset (units: the input's, times scale)"),
    "sum": Transform(_sum, None, "x1 + x2 + ... (inputs in one unit; output in it), e.g. a coarse + a fine steering angle"),
    "mean": Transform(_mean, None, "(x1 + ... + xn) / n (inputs in one unit; output in it), e.g. the four wheel speeds"),
    "weighted": Transform(
        _weighted,
        None,
        "w1 * x1 + ... + wn * xn, weights of any sign (output: the inputs' unit times the weights')",
        {"weights": Param(None, "weights", "one weight per input, in the order of the inputs")},
    ),
    "unwrap_rad": Transform(_rad, 1, "an angle [rad] wrapped to any 2 pi range -> the same angle unwrapped [rad]", needs_samples=True, period=TWO_PI),
    "unwrap_deg": Transform(
        _deg_to_rad, 1, "an angle [deg] wrapped to any 360 deg range -> the angle unwrapped, in [rad]", needs_samples=True, period=TWO_PI
    ),
    "geodetic_east": Transform(_geodetic_east, 2, "latitude, longitude [deg] -> map metres east of the reference (transverse Mercator at it)"),
    "geodetic_north": Transform(_geodetic_north, 2, "latitude, longitude [deg] -> map metres north of the reference (transverse Mercator at it)"),
    "compass_heading_deg": Transform(
        _compass_heading_deg,
        1,
        "heading clockwise from true north [deg] -> yaw counter-clockwise from east [rad], unwrapped (with geodetic x/y, turned to grid north on the grid)",
        needs_samples=True,
        period=TWO_PI,
    ),
    "pedal_from_throttle_brake": Transform(
        _pedal_from_throttle_brake,
        2,
        "throttle, brake (any units) -> throttle/throttle_full - brake/brake_full, clipped to [-1, 1] [-]",
        {"throttle_full": Param(100.0, doc="throttle input at full throttle"), "brake_full": Param(100.0, doc="brake input at full braking")},
    ),
}

GEODETIC = ("geodetic_east", "geodetic_north")


def check_params(name: str, params: Mapping, n_inputs: int) -> dict:
    """The params of transform `name` with defaults filled in; ValueError naming the first bad one."""
    t = TRANSFORMS[name]
    unknown = sorted(set(params) - set(t.params))
    if unknown:
        raise ValueError(f"transform {name} takes no param(s) {', '.join(unknown)}" + (f" (params: {', '.join(t.params)})" if t.params else ""))
    out: dict = {}
    for key, spec in t.params.items():
        v = params.get(key, spec.default)
        if v is None:
            raise ValueError(f"transform {name} needs params.{key} ({spec.doc})")
        if spec.kind == "weights":
            if not isinstance(v, Sequence) or isinstance(v, str) or len(v) != n_inputs:
                raise ValueError(f"params.{key} must be a list of {n_inputs} numbers (one per input), not {v!r}")
            if not all(_finite_number(w) for w in v):
                raise ValueError(f"params.{key} must hold finite numbers, not {v!r}")
            out[key] = tuple(float(w) for w in v)
        else:
            if not _finite_number(v) or v <= 0:
                raise ValueError(f"params.{key} must be a number > 0, not {v!r}")
            out[key] = float(v)
    return out


def _finite_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def apply(name: str, inputs: list[np.ndarray], params: Mapping, ctx: TransformContext, scale: float = 1.0, offset: float = 0.0) -> np.ndarray:
    """`scale * transform(inputs) + offset`, without unwrapping (see `unwrap`); overflow gives inf, not a warning."""
    t = TRANSFORMS[name]
    full = {**t.defaults(), **dict(params)}
    with np.errstate(over="ignore", invalid="ignore"):
        return scale * t.fn(inputs, full, ctx) + offset


@dataclass(frozen=True)
class UnwrapState:
    """Where an unwrap stopped: the last finite input value and the whole periods added to it."""

    last: float
    turns: float  # an integer, as float


def unwrap(values: np.ndarray, period: float, state: UnwrapState | None = None) -> tuple[np.ndarray, UnwrapState | None, int]:
    """Unwrap `values` (NaN/inf stay as they are and are skipped) -> (unwrapped, state, wraps).

    Like numpy.unwrap, a step of more than half a period between consecutive finite
    values is taken as a wrap; unlike it, only whole periods are added (k * period,
    k an integer), and `state` continues a previous chunk, so chunked == whole exactly.
    `wraps`: how many wraps were removed.
    """
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    x = v[ok]
    if not len(x):
        return v.copy(), state, 0
    prev = np.concatenate(([state.last], x)) if state is not None else x
    steps = -np.round(np.diff(prev) / period)
    base = state.turns if state is not None else 0.0
    turns = np.empty(len(x))
    if state is not None:
        turns[:] = base + np.cumsum(steps)
    else:
        turns[0] = base
        turns[1:] = base + np.cumsum(steps)
    out = v.copy()
    out[ok] = x + period * turns
    return out, UnwrapState(float(x[-1]), float(turns[-1])), int(np.count_nonzero(steps))
