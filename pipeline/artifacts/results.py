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
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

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
    None where a model's prediction was not finite in some window (never a number over a subset)."""

    rmse: float | None
    rmse_pooled: float | None
    max_abs: float | None

    def to_dict(self) -> dict[str, float | None]:
        return {"rmse": self.rmse, "rmse_pooled": self.rmse_pooled, "max_abs": self.max_abs}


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
    """metrics.json's dict -> `Metrics`; every horizon holds every state channel with rmse, rmse_pooled, max_abs."""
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
                vals = [_stat_value(s.get(k), where, f"{name}.{h}.{ch}.{k}") for k in ("rmse", "rmse_pooled", "max_abs")]
                out[str(name)][str(h)][ch] = Stat(*vals)
    return out


def metrics_to_dict(metrics: Metrics) -> dict[str, Any]:
    return {n: {h: {ch: s.to_dict() for ch, s in by_ch.items()} for h, by_ch in by_h.items()} for n, by_h in metrics.items()}


def rmse(metrics: Metrics, name: str, h: str, ch: str) -> float | None:
    """The RMSE of one model, horizon and channel; None when absent or not finite."""
    s = metrics.get(name, {}).get(h, {}).get(ch)
    return s.rmse if s is not None else None
