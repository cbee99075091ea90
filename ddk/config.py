"""How a config is declared and built: frozen pydantic dataclasses, checked once, errors naming the key.

Every config of the project (one per params.yaml section, and the ddk ones nested inside them)
is declared with `@config`: a frozen dataclass whose fields pydantic checks on construction,
types (strict scalars: `true` is not a number, `"3"` is not an integer), ranges and vector
lengths, and which refuses unknown keys. Cross-field rules live in `__post_init__` and raise
ValueError (or ConfigError); `build` turns whatever went wrong into one ConfigError that names
the key (`params.yaml: track.mpc.q: needs 6 entries, got 5`).

The dataclass API is kept (`dataclasses.replace`, `asdict`, `fields`), so a config can be
changed with `replace` and saved with `asdict`; `replace` re-checks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Annotated, Any, TypeVar

from pydantic import ConfigDict, Field, Strict, ValidationError
from pydantic.dataclasses import dataclass as _pydantic_dataclass

from ddk.errors import ConfigError

T = TypeVar("T")

# Scalars are strict (YAML's `true` is no number, `"3"` no integer; an int is a fine float);
# containers are lax (YAML lists become the tuples the configs hold).
Int = Annotated[int, Strict()]
Float = Annotated[float, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]
PositiveInt = Annotated[int, Strict(), Field(ge=1)]
NonNegativeInt = Annotated[int, Strict(), Field(ge=0)]
PositiveFloat = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]

_CONFIG = ConfigDict(extra="forbid", arbitrary_types_allowed=False)


def config(cls: type[T]) -> type[T]:
    """Declare a config: a frozen, checked dataclass that refuses unknown keys."""
    return _pydantic_dataclass(frozen=True, config=_CONFIG)(cls)  # type: ignore[return-value]


def vector(length: int, item: Any = Float) -> Any:
    """A tuple of exactly `length` items (a YAML list in params)."""
    return Annotated[tuple[item, ...], Field(min_length=length, max_length=length)]


@config
class FrameOffsets:
    """Uniform offsets of a window's vehicle-frame origin from its first pose (paper Sec. V-A): [-d, d] each."""

    dx: Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False, description="[m]")] = 2.0
    dy: Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False, description="[m]")] = 2.0
    dpsi_deg: Annotated[float, Strict(), Field(ge=0, lt=90, description="[deg]")] = 20.0

    @property
    def dpsi(self) -> float:
        """The yaw bound [rad]."""
        return math.radians(self.dpsi_deg)


def _describe(exc: ValidationError, where: str) -> str:
    """One line per problem, each naming its key: 'where.key: problem (got value)'."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = [str(p) for p in err.get("loc", ())]
        key = ".".join([where, *loc]) if where else ".".join(loc)
        msg = str(err.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ").removeprefix("Assertion failed, ")
        kind = err.get("type", "")
        got = err.get("input")
        if kind == "unexpected_keyword_argument":
            msg = "unknown parameter"
        elif kind == "missing_argument" or kind == "missing":
            msg = "required parameter missing"
        elif loc and not isinstance(got, (dict, Mapping)) and kind not in ("value_error", "assertion_error"):
            msg += f" (got {got!r})"
        lines.append(f"{key}: {msg}" if key else msg)
    return "; ".join(lines)


def build(cls: Callable[..., T], mapping: Mapping[str, Any] | None, where: str = "") -> T:
    """cls(**mapping), with every problem (unknown key, type, range, cross-field rule) as one ConfigError naming the key.

    where: the section's name for messages, e.g. "params.yaml: track".
    """
    mapping = dict(mapping or {})
    if dataclasses.is_dataclass(cls):
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in set(mapping) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    try:
        return cls(**mapping)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, where)) from None
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}" if where else str(exc)) from None


__all__ = [
    "Bool",
    "ConfigError",
    "FiniteFloat",
    "Float",
    "FrameOffsets",
    "Int",
    "NonNegativeFloat",
    "NonNegativeInt",
    "PositiveFloat",
    "PositiveInt",
    "Str",
    "build",
    "config",
    "vector",
]
