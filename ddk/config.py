"""How a config is declared and built: frozen pydantic dataclasses, checked once, errors naming the key.

Every config of the project (one per params.yaml section, and the ddk ones nested inside them)
is declared with `@config`: a frozen dataclass whose fields pydantic checks on construction,
types (strict scalars: `true` is not a number, `"3"` is not an integer), ranges and vector
lengths, and which refuses unknown keys. Cross-field rules live in `__post_init__` and raise
ConfigError (the one error a config raises; pydantic's own ValidationError is turned into one,
naming the key); `build` adds the file: `params.yaml: track.mpc.q: needs 6 entries, got 5`.

The dataclass API is kept (`dataclasses.replace`, `asdict`, `fields`), so a config can be
changed with `replace` and saved with `asdict`; `replace` re-checks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from typing import Annotated, Any, TypeVar, cast, dataclass_transform, overload

from pydantic import ConfigDict, Field, GetCoreSchemaHandler, GetJsonSchemaHandler, Strict, ValidationError
from pydantic.dataclasses import dataclass as _pydantic_dataclass
from pydantic_core import core_schema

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

_CONFIG = ConfigDict(extra="forbid")


@overload
def config(cls: type[T], /) -> type[T]: ...
@overload
def config(*, section: str | None = None, error: type[ConfigError] = ConfigError) -> Callable[[type[T]], type[T]]: ...


@dataclass_transform(frozen_default=True, field_specifiers=(Field, dataclasses.field))
def config(
    cls: type[T] | None = None, /, *, section: str | None = None, error: type[ConfigError] = ConfigError
) -> type[T] | Callable[[type[T]], type[T]]:
    """Declare a config: a frozen, checked dataclass that refuses unknown keys.

    section: its name in params.yaml ("track", "track.mpc"), which every error message starts
    with; constructing one (directly, via `dataclasses.replace` or `build`) raises `error`
    (a ConfigError subclass a module may have for its own configs).
    """

    def wrap(c: type[T]) -> type[T]:
        pd = _pydantic_dataclass(frozen=True, config=_CONFIG)(c)
        checked = pd.__init__
        where = section or ""

        @functools.wraps(checked)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            try:
                checked(self, *args, **kwargs)
            except ValidationError as exc:
                raise error(_describe(exc, where)) from None

        pd.__init__ = __init__  # type: ignore[method-assign]
        pd.__ddk_section__ = where  # type: ignore[attr-defined]
        return cast("type[T]", pd)

    return wrap(cls) if cls is not None else wrap


@dataclasses.dataclass(frozen=True)
class Number:
    """Field metadata, `Annotated[float, Number(ge=0)]`: a finite number kept as given (`260` stays an int, `260.0` a float).

    For values a stage writes back out (a manifest, a summary), so that what it writes reads as the
    params file said; a `Float` field would turn `260` into `260.0`. Strict: `true` and `"3"` are no numbers.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None

    def check(self, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"Input should be a number (got {v!r})")
        if not math.isfinite(v):
            raise ValueError(f"Input should be a finite number (got {v!r})")
        for bound, ok, words in (
            (self.ge, v >= (self.ge or 0), "greater than or equal to"),
            (self.gt, v > (self.gt or 0), "greater than"),
            (self.le, v <= (self.le or 0), "at most"),
        ):
            if bound is not None and not ok:
                raise ValueError(f"Input should be {words} {bound} (got {v!r})")
        return v

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.no_info_plain_validator_function(self.check)

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler) -> dict[str, Any]:
        out: dict[str, Any] = {"type": "number"}
        for key, bound in (("minimum", self.ge), ("exclusiveMinimum", self.gt), ("maximum", self.le)):
            if bound is not None:
                out[key] = bound
        return out


@dataclasses.dataclass(frozen=True)
class Length:
    """Annotated metadata: a tuple of exactly `n` items, `Annotated[tuple[Float, ...], Length(2)]` (a YAML list of 2).

    An error says `needs 2 entries, got 3`; the JSON Schema gets minItems = maxItems = n. (A class, not a
    function returning the annotation, so that type checkers read the field as the tuple it is.)
    """

    n: int

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        def check(v: Any) -> Any:
            if len(v) != self.n:
                raise ValueError(f"needs {self.n} entries, got {len(v)}")
            return v

        return core_schema.no_info_after_validator_function(check, handler(source))

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema, handler: GetJsonSchemaHandler) -> dict[str, Any]:
        out = dict(handler(schema))
        out.update(minItems=self.n, maxItems=self.n)
        return out


@config(section="offsets")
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
        if where and not loc and (msg.startswith(f"{where}.") or msg.startswith(f"{where}:")):
            key = ""  # a cross-field check that names its keys itself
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
    """cls(**mapping) for a `@config` class, with every problem (unknown key, type, range, cross-field rule) as one
    ConfigError naming the file and the key.

    where: what the mapping is, for messages: "params.yaml: track"; the class's own errors name the
    section and the key already (`track.mpc.q: ...`), so only the file part of `where` is added.
    The one way a config reports a problem: a ConfigError (pydantic's ValidationError and a
    `__post_init__`'s ConfigError both arrive as one); nothing else is converted here.
    """
    section = getattr(cls, "__ddk_section__", None)
    if section is None:
        raise TypeError(f"build: {getattr(cls, '__name__', cls)!r} is not a @config class")
    mapping = dict(mapping or {})
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(str(k) for k in set(mapping) - known)
    if unknown:  # the keys it knows, for a typo
        raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    file = where.rpartition(": ")[0] or where
    try:
        return cls(**mapping)
    except ConfigError as exc:
        raise type(exc)(f"{file}: {exc}" if file else str(exc)) from None


__all__ = [
    "Bool",
    "ConfigError",
    "FiniteFloat",
    "Float",
    "FrameOffsets",
    "Int",
    "Length",
    "NonNegativeFloat",
    "NonNegativeInt",
    "Number",
    "PositiveFloat",
    "PositiveInt",
    "Str",
    "build",
    "config",
]
