"""Typed forms of the JSON the result stages write, shared by their writers and readers.

`Metrics` is evaluate's metrics.json layout (model -> horizon key '2s' -> channel ->
`Stat`), also the replay summary's `metrics`. The pydantic models validate a file
once, where it is read, with one error line naming the file and the key; the
report then reads attributes, never guesses keys.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.channels import STATE
from pipeline.errors import InputError


class Record(BaseModel):
    """A JSON object of a stage output: unknown keys are kept (newer writers may add some), types checked."""

    model_config = ConfigDict(extra="allow", frozen=True)


def validate(cls: type[Record], obj: Any, where: str | Path) -> Any:
    """`cls.model_validate(obj)`, a validation failure as one InputError line naming the first bad key."""
    try:
        return cls.model_validate(obj)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(x) for x in err["loc"]) or "(top level)"
        raise InputError(where, f"{key}: {err['msg']} ({exc.error_count()} problem{'s' if exc.error_count() > 1 else ''})") from None


# ---------------------------------------------------------------- metrics


@dataclass(frozen=True)
class Stat:
    """One channel at one horizon: the paper's RMSE (mean of per-window RMSE), the pooled RMSE, the max |error|.
    None where a model's prediction was not finite in some window (never a number over a subset).

    Where evaluate computed them (pipeline.evaluate's docstring): rmse_lo, rmse_hi, the bootstrap interval of
    `rmse` over the windows, and the spread of `rmse` over the seeds' models (seed_mean, seed_std, seed_min,
    seed_max; None with one seed)."""

    rmse: float | None
    rmse_pooled: float | None
    max_abs: float | None
    rmse_lo: float | None = None
    rmse_hi: float | None = None
    seed_mean: float | None = None
    seed_std: float | None = None
    seed_min: float | None = None
    seed_max: float | None = None

    def to_dict(self) -> dict[str, float | None]:
        out = {"rmse": self.rmse, "rmse_pooled": self.rmse_pooled, "max_abs": self.max_abs}
        for key, v in zip(OPTIONAL_KEYS, self.optional):
            if v is not None:
                out[key] = v
        return out

    @property
    def optional(self) -> tuple[float | None, ...]:
        return (self.rmse_lo, self.rmse_hi, self.seed_mean, self.seed_std, self.seed_min, self.seed_max)

    @property
    def interval(self) -> tuple[float, float] | None:
        """(lo, hi) of the RMSE over the windows, or None where none was computed."""
        return (self.rmse_lo, self.rmse_hi) if self.rmse_lo is not None and self.rmse_hi is not None else None


STAT_KEYS = ("rmse", "rmse_pooled", "max_abs")
OPTIONAL_KEYS = ("rmse_lo", "rmse_hi", "rmse_seed_mean", "rmse_seed_std", "rmse_seed_min", "rmse_seed_max")  # Stat's optional fields, as keys


Metrics = dict[str, dict[str, dict[str, Stat]]]  # model -> horizon key -> channel -> Stat


def horizon_seconds(key: str) -> float:
    """'2s' -> 2.0."""
    return float(str(key).rstrip("s"))


def _stat_value(v: Any, where: str | Path, key: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(where, f"{key}: a number or null expected, got {v!r}")
    return float(v) if math.isfinite(v) else None


def parse_metrics(obj: Any, where: str | Path) -> Metrics:
    """metrics.json's dict -> `Metrics`; every horizon holds every state channel with rmse, rmse_pooled, max_abs
    (and the optional keys where evaluate wrote them)."""
    if not isinstance(obj, Mapping):
        raise InputError(where, "metrics: a JSON object of models expected")
    out: Metrics = {}
    for name, by_h in obj.items():
        if not isinstance(by_h, Mapping) or not by_h:
            raise InputError(where, f"{name}: a JSON object of horizons expected")
        out[str(name)] = {}
        for h, by_ch in by_h.items():
            try:
                horizon_seconds(h)
            except ValueError:
                raise InputError(where, f"{name}.{h}: not a horizon key like '2s'") from None
            if not isinstance(by_ch, Mapping) or set(by_ch) != set(STATE):
                got = sorted(by_ch) if isinstance(by_ch, Mapping) else by_ch
                raise InputError(where, f"{name}.{h}: the channels {list(STATE)} expected, got {got}")
            out[str(name)][str(h)] = {}
            for ch in STATE:
                s = by_ch[ch]
                if not isinstance(s, Mapping):
                    raise InputError(where, f"{name}.{h}.{ch}: an object expected")
                vals = [_stat_value(s.get(k), where, f"{name}.{h}.{ch}.{k}") for k in (*STAT_KEYS, *OPTIONAL_KEYS)]
                out[str(name)][str(h)][ch] = Stat(*vals)
    return out


def metrics_to_dict(metrics: Metrics) -> dict[str, Any]:
    return {n: {h: {ch: s.to_dict() for ch, s in by_ch.items()} for h, by_ch in by_h.items()} for n, by_h in metrics.items()}


def rmse(metrics: Metrics, name: str, h: str, ch: str) -> float | None:
    """The RMSE of one model, horizon and channel; None when absent or not finite."""
    s = metrics.get(name, {}).get(h, {}).get(ch)
    return s.rmse if s is not None else None


# ---------------------------------------------------------------- ratios (evaluate's ratios.json)


@dataclass(frozen=True)
class Ratio:
    """Model a's RMSE (or group score) over model b's, with its paired bootstrap interval over the windows."""

    ratio: float | None
    lo: float | None
    hi: float | None

    @property
    def known(self) -> bool:
        return self.ratio is not None and self.lo is not None and self.hi is not None

    @property
    def distinguishable(self) -> bool:
        """The interval excludes 1: the order of the two models is supported by the windows."""
        return self.known and (self.hi < 1.0 or self.lo > 1.0)  # type: ignore[operator]


@dataclass(frozen=True)
class Ratios:
    """ratios.json: horizon key -> score (a channel or a group) -> model a -> model b -> Ratio."""

    level: float
    resamples: int
    table: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Ratio]]]]

    def get(self, h: str, score: str, a: str, b: str) -> Ratio | None:
        return self.table.get(h, {}).get(score, {}).get(a, {}).get(b)


def parse_ratios(obj: Any, where: str | Path) -> Ratios:
    """ratios.json's dict -> `Ratios` (every leaf checked to be {ratio, lo, hi} numbers or null)."""
    if not isinstance(obj, Mapping) or not isinstance(obj.get("ratios"), Mapping):
        raise InputError(where, "a JSON object with `ratios` expected")
    level, resamples = obj.get("level"), obj.get("resamples")
    if not isinstance(level, float) or not 0 < level < 1 or not isinstance(resamples, int) or isinstance(resamples, bool):
        raise InputError(where, f"level in (0, 1) and an integer resamples expected, got {level!r}, {resamples!r}")
    table: dict[str, dict[str, dict[str, dict[str, Ratio]]]] = {}
    for h, by_score in obj["ratios"].items():
        for score, by_a in _mapping(by_score, where, h).items():
            for a, by_b in _mapping(by_a, where, f"{h}.{score}").items():
                for b, r in _mapping(by_b, where, f"{h}.{score}.{a}").items():
                    key = f"{h}.{score}.{a}.{b}"
                    r = _mapping(r, where, key)
                    vals = [_stat_value(r.get(k), where, f"{key}.{k}") for k in ("ratio", "lo", "hi")]
                    table.setdefault(h, {}).setdefault(score, {}).setdefault(a, {})[b] = Ratio(*vals)
    return Ratios(level, resamples, table)


def _mapping(v: Any, where: str | Path, key: str) -> Mapping[str, Any]:
    if not isinstance(v, Mapping):
        raise InputError(where, f"{key}: an object expected")
    return v


# ---------------------------------------------------------------- the training envelope (evaluate's envelope.json)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Share = Annotated[float, Field(ge=0, le=1)]


class QuantityRange(Record):
    """One quantity over one split's rows: min, 1st percentile, 99th percentile, max."""

    min: Finite
    p1: Finite
    p99: Finite
    max: Finite

    @model_validator(mode="after")
    def _ordered(self) -> QuantityRange:
        if not self.min <= self.p1 <= self.p99 <= self.max:
            raise ValueError(f"min <= p1 <= p99 <= max expected, got {self.min}, {self.p1}, {self.p99}, {self.max}")
        return self


class QuantityInfo(Record):
    unit: str
    source: str  # the channel, or how it is computed (lat_accel: vx * yaw_rate)


class EnvelopeBox(Record):
    split: str
    low_percentile: Finite
    high_percentile: Finite
    lo: dict[str, Finite]  # quantity -> the box's lower bound
    hi: dict[str, Finite]


class EnvelopeWindows(Record):
    scored: Annotated[int, Field(ge=0)]
    outside: Annotated[int, Field(ge=0)]
    share_outside: Share
    train_stretches: Annotated[int, Field(ge=0)] = 0
    train_share_outside: Share | None = None  # the rule on the training split's own stretches of the same length
    outside_by_quantity: dict[str, Annotated[int, Field(ge=0)]]


class SubsetCell(Record):
    """The mean per-window RMSE over a subset of windows, with its bootstrap interval where it has one."""

    rmse: float | None
    rmse_lo: float | None = None
    rmse_hi: float | None = None

    @property
    def interval(self) -> tuple[float, float] | None:
        return (self.rmse_lo, self.rmse_hi) if self.rmse_lo is not None and self.rmse_hi is not None else None


class SubsetRmse(Record):
    windows: Annotated[int, Field(ge=0)]
    models: dict[str, dict[str, dict[str, SubsetCell]]]  # model -> horizon key -> channel -> cell

    @model_validator(mode="after")
    def _channels(self) -> SubsetRmse:
        for name, by_h in self.models.items():
            for h, by_ch in by_h.items():
                if set(by_ch) != set(STATE):
                    raise ValueError(f"{name}.{h}: the channels {list(STATE)} expected, got {sorted(by_ch)}")
        return self


class Envelope(Record):
    """envelope.json: the splits' ranges, the training box, the scored windows outside it, RMSE inside and outside."""

    split: str
    quantities: dict[str, QuantityInfo]
    ranges: dict[str, dict[str, QuantityRange]]  # split -> quantity -> range
    box: EnvelopeBox
    max_outside_share: Share
    min_windows_for_interval: Annotated[int, Field(ge=1)]
    windows: EnvelopeWindows
    window_share_outside: dict[str, Share]  # window id -> share of its rows outside the box
    rmse: dict[Literal["inside", "outside"], SubsetRmse]

    @model_validator(mode="after")
    def _consistent(self) -> Envelope:
        for s in (self.box.split, self.split):
            if s not in self.ranges:
                raise ValueError(f"ranges: no {s!r} split")
        keyed: list[tuple[str, Mapping[str, object]]] = [(f"ranges.{k}", v) for k, v in self.ranges.items()]
        for s, by_q in [*keyed, ("box.lo", self.box.lo), ("box.hi", self.box.hi)]:
            if set(by_q) != set(self.quantities):
                raise ValueError(f"{s}: the quantities {list(self.quantities)} expected, got {sorted(by_q)}")
        w = self.windows
        if w.outside > w.scored or len(self.window_share_outside) != w.scored:
            raise ValueError(f"windows: {w.outside} outside of {w.scored} scored, {len(self.window_share_outside)} window shares")
        if (
            set(self.rmse) != {"inside", "outside"}
            or self.rmse["outside"].windows != w.outside
            or self.rmse["inside"].windows != w.scored - w.outside
        ):
            raise ValueError("rmse: inside and outside expected, their windows adding up to windows.scored and windows.outside")
        return self

    @property
    def majority_outside(self) -> bool:
        """More than half of the scored windows lie outside the training envelope."""
        return self.windows.share_outside > 0.5
