"""Vehicle profiles (schema v2): the car, its buses, its sources, and which signals feed each channel.

Schema: docs/contracts.md ("Vehicle profile"); JSON Schema for editors:
docs/profile.schema.json (`profile_json_schema()`). Every v1 profile is a v2
profile with one source and no bus rules.

Two layers: `ProfileFile` (pydantic) is the YAML exactly as written, with types
and ranges; `load_profile` checks it and resolves it into a frozen
`VehicleProfile` (every channel knows its source, v1 spellings become v2 ones)
and checks what spans keys (sources used, buses named, offsets anchored).
`check_against_dbc` checks every named message/signal exists. All raise
`ProfileError` with one line naming the profile file and the problem.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import yaml
from pydantic import BaseModel, ConfigDict, Field, Strict, StrictBool, ValidationError, field_validator, model_validator

from pipeline.channels import LONGITUDINAL, STATE, controls_for
from pipeline.checksums import CHECKSUMS
from pipeline.errors import ProfileError
from pipeline.transforms import TRANSFORMS, check_params

SCHEMA_VERSION = 2
KINDS = ("continuous", "discrete")

Positive = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Name = Annotated[str, Strict(), Field(min_length=1)]
BusChannel = Annotated[int, Strict(), Field(ge=0)] | Name  # a channel as python-can reports it: 0, 1, ... or "can0"


# --------------------------------------------------------------------------- the file (pydantic)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class VehicleParams(_Model):
    """The car itself. Every key is optional; a consumer that needs a missing one says so (`VehicleProfile.need`)."""

    mass: Positive | None = Field(None, description="[kg] vehicle mass")
    lf: Positive | None = Field(None, description="[m] centre of gravity -> front axle")
    lr: Positive | None = Field(None, description="[m] centre of gravity -> rear axle")
    steering_ratio: Positive | None = Field(None, description="steering-wheel angle / road-wheel angle (1 or absent with steer_is: road_wheel)")
    steer_range: tuple[Finite, Finite] | None = Field(None, description="[rad] range of the steer channel, in its own units")
    longitudinal_range: tuple[Finite, Finite] | None = Field(None, description="range of the pedal [-] or accel [m/s^2] channel")
    iz: Positive | None = Field(None, description="[kg m^2] yaw moment of inertia")
    h_cg: Positive | None = Field(None, description="[m] height of the centre of gravity")
    track: Positive | None = Field(None, description="[m] track width")

    @field_validator("steer_range", "longitudinal_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and not v[0] < v[1]:
            raise ValueError(f"must be [low, high] with low < high, not {list(v)}")
        return v

    @property
    def wheelbase(self) -> float | None:
        return None if self.lf is None or self.lr is None else self.lf + self.lr


class LatLon(_Model):
    lat: Annotated[Finite, Field(ge=-90, le=90)]
    lon: Annotated[Finite, Field(ge=-180, le=180)]


class TimeColumn(_Model):
    column: Name = Field(description="the table's time column")
    scale: Positive = Field(1.0, description="seconds per unit of the time column (0.001 for milliseconds)")


class AlignChannel(_Model):
    """A signal of another source made like a channel, only to estimate a clock offset (e.g. the mean wheel speed)."""

    source: Name | None = None
    signals: list[Name] | None = Field(None, min_length=1)
    columns: list[Name] | None = Field(None, min_length=1)
    transform: Name = "linear"
    scale: Finite = 1.0
    offset: Finite = 0.0
    params: dict[Name, Any] = Field(default_factory=dict)


class Align(_Model):
    column: Name = Field(description="a column of this source that another source also carries (e.g. speed)")
    with_: Name | AlignChannel = Field(
        alias="with", description="the channel (of another source) it is cross-correlated with, or such a signal spelled like a channel"
    )


ClockOffset = Finite | Literal["auto"]


class CanSource(_Model):
    kind: Literal["can"]
    match: Name | None = Field(None, description="glob of this source's files in a drive folder (default: every CAN log)")
    clock_offset: ClockOffset = Field(0.0, description="[s] added to this source's time, or auto (estimated with align)")
    align: Align | None = None


class TableSource(_Model):
    kind: Literal["table"]
    match: Name | None = Field(None, description="glob of this source's file in a drive folder (CSV or Parquet)")
    time: TimeColumn
    clock_offset: ClockOffset = Field(0.0, description="[s] added to this source's time, or auto (estimated with align)")
    align: Align | None = None


class ChecksumRule(_Model):
    algorithm: Literal[tuple(CHECKSUMS)]  # type: ignore[valid-type]
    signal: Name = Field(description="the message's checksum signal (8 bits, byte aligned)")


class CounterRule(_Model):
    signal: Name = Field(description="the message's rolling counter signal (wraps at 2**bits)")


class MessageRule(_Model):
    bus: Name | None = Field(None, description="the bus (a name under buses:) this message is taken from")
    transmitted: StrictBool | None = Field(None, description="frames of this message sent by the logger's own node count too")
    checksum: ChecksumRule | None = None
    counter: CounterRule | None = None


class ChannelFile(_Model):
    source: Name | None = Field(None, description="the source (under sources:) of this channel's inputs")
    signals: list[Name] | None = Field(None, min_length=1, description="DBC signals written Message.Signal (CAN sources)")
    columns: list[Name] | None = Field(None, min_length=1, description="table columns (table sources)")
    transform: Name = "linear"
    scale: Finite = 1.0
    offset: Finite = 0.0
    kind: Literal[KINDS] = "continuous"  # type: ignore[valid-type]
    max_age: Positive = Field(0.1, description="[s] a grid point whose sample is older is invalid for this channel")
    params: dict[Name, Any] = Field(default_factory=dict)


class CsvSection(_Model):
    time: TimeColumn


class ProfileFile(_Model):
    """A vehicle profile file, schema v2 (docs/contracts.md)."""

    name: Name
    longitudinal: Literal[LONGITUDINAL]  # type: ignore[valid-type]
    steer_is: Literal["steering_wheel", "road_wheel"] = "steering_wheel"
    steering_ratio: Positive | None = Field(None, description="v1 spelling of vehicle.steering_ratio")
    vehicle: VehicleParams | None = None
    gap: Positive = Field(0.1, description="[s] a required message silent for longer splits a segment")
    reference: Literal["first_fix"] | LatLon = "first_fix"
    time_zone: Name | None = Field(None, description="IANA zone of ASC header dates (default UTC, never the machine's)")
    buses: dict[Name, BusChannel | list[BusChannel]] | None = Field(None, description="bus name -> channel(s) as python-can reports them")
    default_bus: Name | None = None
    transmitted: StrictBool = Field(False, description="frames the logger's own node sent (direction tx) count; default: rejected")
    messages: dict[Name, MessageRule] = Field(default_factory=dict)
    sources: dict[Name, Annotated[CanSource | TableSource, Field(discriminator="kind")]] | None = None
    channels: dict[Name, ChannelFile]
    csv: CsvSection | None = Field(None, description="v1 spelling of one table source")
    checksum: Any = Field(None, description="not a key: checksums are named per message (messages.<name>.checksum)")

    @field_validator("time_zone")
    @classmethod
    def _zone(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                ZoneInfo(v)
            except (ZoneInfoNotFoundError, ValueError):
                raise ValueError(f"{v!r} is not an IANA time zone (e.g. UTC, Europe/Berlin)") from None
        return v

    @model_validator(mode="after")
    def _no_checksum_key(self) -> ProfileFile:
        if self.checksum is not None:
            raise ValueError("checksum: is not a top-level key; name a checksum per message under messages.<name>.checksum")
        return self


def profile_json_schema() -> dict:
    """JSON Schema of a profile file, for editors (docs/profile.schema.json is this, written out)."""
    schema = ProfileFile.model_json_schema(by_alias=True)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "ddk vehicle profile (schema v2)"
    return schema


def write_json_schema(path: str | Path) -> None:
    Path(path).write_text(json.dumps(profile_json_schema(), indent=2, sort_keys=True) + "\n")


# --------------------------------------------------------------------------- the resolved profile


@dataclass(frozen=True)
class ChannelSpec:
    """How one pipeline channel is made from one source's inputs."""

    name: str
    inputs: tuple[str, ...]  # "Message.Signal" (CAN source) or column names (table source)
    from_table: bool
    source: str = "can"
    transform: str = "linear"
    scale: float = 1.0
    offset: float = 0.0
    kind: str = "continuous"  # continuous: linear interpolation; discrete: sample-and-hold
    max_age: float = 0.1  # [s]
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def sources(self) -> tuple[str, ...]:  # v1 name of `inputs`
        return self.inputs

    @property
    def from_csv(self) -> bool:  # v1 name of `from_table`
        return self.from_table

    def pairs(self) -> tuple[tuple[str, str], ...]:
        """(group, name) of each input: (message, signal) for CAN, (source, column) for a table source."""
        if self.from_table:
            return tuple((self.source, c) for c in self.inputs)
        return tuple(tuple(s.split(".", 1)) for s in self.inputs)  # type: ignore[misc]

    def groups(self) -> tuple[str, ...]:
        """The sample groups (DBC messages, or the table source) this channel reads, in first-use order."""
        return tuple(dict.fromkeys(g for g, _ in self.pairs()))

    def messages(self) -> tuple[str, ...]:
        """The DBC messages this channel reads (CAN only), in first-use order."""
        return () if self.from_table else self.groups()


@dataclass(frozen=True)
class SourceSpec:
    """One source of a drive: CAN logs, or a table (CSV/Parquet) with its own clock."""

    name: str
    kind: str  # can | table
    match: str | None = None
    time_column: str | None = None  # table
    time_scale: float = 1.0
    clock_offset: float | None = 0.0  # [s] added to its time; None: auto (estimated with align)
    align_column: str | None = None
    align_with: str | None = None  # the channel of another source it is aligned with ("align:<source>" for an inline one)
    align_channel: ChannelSpec | None = None  # how that signal is made (the channel's spec, or the inline one)


@dataclass(frozen=True)
class MessageRules:
    bus: str | None = None
    transmitted: bool | None = None
    checksum: str | None = None  # algorithm (pipeline.checksums.CHECKSUMS)
    checksum_signal: str | None = None
    counter_signal: str | None = None


# Features of schema v2 a consumer may not implement yet: it must refuse a profile that uses one (`refuse_unsupported`).
FEATURES = ("buses", "transmitted", "checksum", "counter", "several_sources", "clock_offset", "time_zone")


@dataclass(frozen=True)
class VehicleProfile:
    name: str
    longitudinal: str
    steer_is: str
    gap: float  # [s] a required message silent for longer splits a segment
    reference: tuple[float, float] | None  # (lat0, lon0) or None for the first fix
    channels: Mapping[str, ChannelSpec]
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    sources: Mapping[str, SourceSpec] = field(default_factory=dict)
    buses: Mapping[str, tuple[int | str, ...]] = field(default_factory=dict)
    default_bus: str | None = None
    transmitted: bool = False
    messages: Mapping[str, MessageRules] = field(default_factory=dict)
    time_zone: str | None = None  # as written; None: UTC
    path: str = ""

    # -- the car
    @property
    def steering_ratio(self) -> float:
        """Steering-wheel / road-wheel angle: 1 for steer_is: road_wheel; a steering_wheel profile must give it."""
        if self.vehicle.steering_ratio is not None:
            return self.vehicle.steering_ratio
        if self.steer_is == "road_wheel":
            return 1.0
        raise ProfileError(self.path, "vehicle.steering_ratio missing (steer_is: steering_wheel needs it)")

    def need(self, key: str, consumer: str) -> Any:
        """vehicle.<key>, or a ProfileError saying that `consumer` needs it."""
        v = self.steering_ratio if key == "steering_ratio" else getattr(self.vehicle, key)
        if v is None:
            raise ProfileError(self.path, f"vehicle.{key} missing ({consumer} needs it)")
        return v

    # -- channels
    @property
    def output_channels(self) -> tuple[str, ...]:
        return STATE + controls_for(self.longitudinal)

    def required_groups(self) -> list[str]:
        """Every sample group (DBC message or table source) a channel reads, in first-use order."""
        return list(dict.fromkeys(g for spec in self.channels.values() for g in spec.groups()))

    def can_signals(self) -> dict[str, tuple[str, ...]]:
        """message -> signals the profile needs from it (channels, checksums and counters)."""
        out: dict[str, dict[str, None]] = {}
        for ch in self.channels.values():
            if not ch.from_table:
                for m, sig in ch.pairs():
                    out.setdefault(m, {})[sig] = None
        for src in self.sources.values():
            if src.align_channel is not None and not src.align_channel.from_table:
                for m, sig in src.align_channel.pairs():
                    out.setdefault(m, {})[sig] = None
        for m, rule in self.messages.items():
            for sig in (rule.checksum_signal, rule.counter_signal):
                if sig is not None:
                    out.setdefault(m, {})[sig] = None
        return {m: tuple(s) for m, s in out.items()}

    # -- sources
    def sources_of(self, kind: str) -> list[SourceSpec]:
        return [s for s in self.sources.values() if s.kind == kind]

    @property
    def uses_can(self) -> bool:
        return any(not ch.from_table for ch in self.channels.values())

    @property
    def csv_time_column(self) -> str | None:  # v1: the time column of the one table source
        tables = self.sources_of("table")
        return tables[0].time_column if len(tables) == 1 else None

    @property
    def csv_time_scale(self) -> float:
        tables = self.sources_of("table")
        return tables[0].time_scale if len(tables) == 1 else 1.0

    # -- buses and frame rules
    def bus_of(self, message: str) -> str | None:
        """The bus a message is taken from (None: any bus; seen on two is an error)."""
        rule = self.messages.get(message)
        return rule.bus if rule is not None and rule.bus is not None else self.default_bus

    def transmitted_counts(self, message: str) -> bool:
        rule = self.messages.get(message)
        return rule.transmitted if rule is not None and rule.transmitted is not None else self.transmitted

    @property
    def time_zone_name(self) -> str:
        return self.time_zone or "UTC"

    def features(self) -> set[str]:
        """The v2 features (`FEATURES`) this profile uses."""
        out = set()
        if self.buses or self.default_bus or any(r.bus for r in self.messages.values()):
            out.add("buses")
        if self.transmitted or any(r.transmitted for r in self.messages.values()):
            out.add("transmitted")
        if any(r.checksum for r in self.messages.values()):
            out.add("checksum")
        if any(r.counter_signal for r in self.messages.values()):
            out.add("counter")
        if len(self.sources) > 1:
            out.add("several_sources")
        if any(s.clock_offset != 0.0 for s in self.sources.values()):
            out.add("clock_offset")
        if self.time_zone is not None:
            out.add("time_zone")
        return out

    def refuse_unsupported(self, supported: set[str] | frozenset[str], consumer: str) -> None:
        """A ProfileError if the profile uses a feature `consumer` does not implement (never silently ignored)."""
        missing = sorted(self.features() - set(supported), key=FEATURES.index)
        if missing:
            raise ProfileError(self.path, f"uses {', '.join(missing)}, which {consumer} does not implement yet (docs/contracts.md)")


# --------------------------------------------------------------------------- loading


def load_profile(path: str | Path) -> VehicleProfile:
    """Read and check a vehicle profile YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ProfileError(path, "profile file not found") from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ProfileError(path, f"not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ProfileError(path, "a profile must be a YAML mapping")
    return profile_from_dict(data, path)


_NESTED: dict[tuple[str, ...], type[BaseModel]] = {
    (): ProfileFile,
    ("vehicle",): VehicleParams,
    ("reference",): LatLon,
    ("csv",): CsvSection,
    ("csv", "time"): TimeColumn,
    ("channels", "*"): ChannelFile,
    ("messages", "*"): MessageRule,
    ("messages", "*", "checksum"): ChecksumRule,
    ("messages", "*", "counter"): CounterRule,
    ("sources", "*", "can"): CanSource,
    ("sources", "*", "table"): TableSource,
    ("sources", "*", "can", "align"): Align,
    ("sources", "*", "table", "align"): Align,
    ("sources", "*", "table", "time"): TimeColumn,
    ("sources", "*", "can", "align", "with"): AlignChannel,
    ("sources", "*", "table", "align", "with"): AlignChannel,
}


_MODEL_NAMES = {m.__name__ for m in _NESTED.values()}


def _clean_loc(loc: tuple) -> tuple[tuple, tuple]:
    """pydantic's error location -> (the shape used by _NESTED, the location shown to the user)."""
    shape: list[str] = []
    shown: list[str] = []
    for p in loc:
        p = str(p)
        if p.startswith(("function-", "literal[", "constrained-")) or p in _MODEL_NAMES or p in ("str", "int", "list[...]"):
            continue
        if p in ("can", "table") and len(shape) == 2 and shape[0] == "sources":
            shape.append(p)  # the discriminator tag, not a key the user wrote
            continue
        is_key = len(shape) == 1 and shape[0] in ("channels", "messages", "sources", "buses")
        shape.append("*" if is_key else p)
        shown.append(p)
    return tuple(shape), tuple(shown)


def _one_line(exc: ValidationError) -> str:
    errs = exc.errors()
    err = max(errs, key=lambda e: len(e["loc"])) if len(errs) > 1 else errs[0]  # a union: the branch that got furthest
    shape, shown = _clean_loc(tuple(err["loc"]))
    where = ".".join(shown)
    if err["type"] == "extra_forbidden":
        model = _NESTED.get(shape[:-1])
        known = [f.alias or k for k, f in model.model_fields.items()] if model else []
        return f"{where}: unknown key" + (f" (known: {', '.join(known)})" if known else "")
    if err["type"] == "missing":
        return f"missing key {where}"
    msg = err["msg"].removeprefix("Value error, ")
    if shown[:1] == ("reference",):
        msg, where = "must be first_fix or {lat: ..., lon: ...} (a latitude/longitude in degrees)", "reference"
    val = err.get("input")
    shown_val = "" if isinstance(val, (dict, list)) or val is None or err["type"].startswith("value_error") else f" (got {val!r})"
    return f"{where}: {msg}{shown_val}" if where else msg


def profile_from_dict(data: Mapping[str, Any], path: str | Path = "<profile>") -> VehicleProfile:
    path = Path(path)
    try:
        f = ProfileFile.model_validate(dict(data))
    except ValidationError as exc:
        raise ProfileError(path, _one_line(exc)) from None
    return _resolve(f, path)


def _resolve(f: ProfileFile, path: Path) -> VehicleProfile:
    def bad(problem: str) -> ProfileError:
        return ProfileError(path, problem)

    wanted = STATE + controls_for(f.longitudinal)
    missing = [c for c in wanted if c not in f.channels]
    if missing:
        raise bad(f"channel(s) {', '.join(missing)} missing (a profile maps every one of {', '.join(wanted)})")
    extra = sorted(set(f.channels) - set(wanted))
    if extra:
        raise bad(f"unknown channel(s) {', '.join(extra)} (channels: {', '.join(wanted)})")

    # -- the car
    vehicle = f.vehicle or VehicleParams()
    if f.steering_ratio is not None:
        if vehicle.steering_ratio is not None and vehicle.steering_ratio != f.steering_ratio:
            raise bad(f"steering_ratio {f.steering_ratio} and vehicle.steering_ratio {vehicle.steering_ratio} differ (give one)")
        vehicle = vehicle.model_copy(update={"steering_ratio": f.steering_ratio})
    if f.steer_is == "road_wheel" and vehicle.steering_ratio not in (None, 1.0):
        raise bad(f"steer_is: road_wheel with steering_ratio {vehicle.steering_ratio} (the steer channel is the road-wheel angle: 1 or absent)")

    # -- sources
    for name, ch in f.channels.items():
        if (ch.signals is None) == (ch.columns is None):
            raise bad(f"channel {name}: give exactly one of signals (DBC, a CAN source) or columns (a table source)")
    sources = _sources(f, bad)
    by_kind = {k: [s for s in sources.values() if s.kind == k] for k in ("can", "table")}
    channels: dict[str, ChannelSpec] = {}
    for name in wanted:
        channels[name] = _channel(name, f.channels[name], sources, by_kind, bad)
    used = {ch.source for ch in channels.values()}
    unused = [s for s in sources if s not in used]
    if unused:
        raise bad(f"source(s) {', '.join(unused)}: no channel reads them")
    sources = _check_offsets(f, sources, channels, by_kind, bad)

    # -- buses and message rules
    buses: dict[str, tuple[int | str, ...]] = {}
    owner: dict[int | str, str] = {}
    for bname, chans in (f.buses or {}).items():
        values = tuple(chans) if isinstance(chans, list) else (chans,)
        if not values:
            raise bad(f"buses.{bname}: name at least one channel")
        for v in values:
            if v in owner:
                raise bad(f"buses: channel {v!r} belongs to both {owner[v]} and {bname}")
            owner[v] = bname
        buses[bname] = values
    if f.default_bus is not None and f.default_bus not in buses:
        raise bad(f"default_bus {f.default_bus!r} is not under buses: ({', '.join(buses) or 'none named'})")
    rules: dict[str, MessageRules] = {}
    for mname, r in f.messages.items():
        if r.bus is not None and r.bus not in buses:
            raise bad(f"messages.{mname}.bus {r.bus!r} is not under buses: ({', '.join(buses) or 'none named'})")
        rules[mname] = MessageRules(
            r.bus,
            r.transmitted,
            r.checksum.algorithm if r.checksum else None,
            r.checksum.signal if r.checksum else None,
            r.counter.signal if r.counter else None,
        )
    if rules and not by_kind["can"]:
        raise bad("messages: rules for DBC messages, but no channel reads a CAN source")
    return VehicleProfile(
        name=f.name,
        longitudinal=f.longitudinal,
        steer_is=f.steer_is,
        gap=f.gap,
        reference=None if f.reference == "first_fix" else (f.reference.lat, f.reference.lon),  # type: ignore[union-attr]
        channels=channels,
        vehicle=vehicle,
        sources=sources,
        buses=buses,
        default_bus=f.default_bus,
        transmitted=f.transmitted,
        messages=rules,
        time_zone=f.time_zone,
        path=str(path),
    )


def _sources(f: ProfileFile, bad) -> dict[str, SourceSpec]:
    uses_can = any(ch.signals is not None for ch in f.channels.values())
    uses_table = any(ch.columns is not None for ch in f.channels.values())
    if f.sources is None:  # v1: one source, named by its kind
        if uses_can and uses_table:
            raise bad("channels read DBC signals and table columns: declare both sources under sources: (docs/contracts.md)")
        if uses_table:
            if f.csv is None:
                raise bad("channels use table columns, so csv: {time: {column: ..., scale: ...}} (or sources:) is required")
            return {"table": SourceSpec("table", "table", time_column=f.csv.time.column, time_scale=f.csv.time.scale)}
        if f.csv is not None:
            raise bad("csv: is given but no channel reads table columns")
        return {"can": SourceSpec("can", "can")}
    if f.csv is not None:
        raise bad("csv: is the v1 spelling of one table source; with sources:, give the table source a time: key")
    out: dict[str, SourceSpec] = {}
    for name, s in f.sources.items():
        if len(f.sources) > 1 and s.kind == "table" and s.match is None:
            raise bad(f"sources.{name}: a table source of a drive with several sources needs match: (a glob of its file)")
        out[name] = SourceSpec(
            name,
            s.kind,
            s.match,
            s.time.column if isinstance(s, TableSource) else None,
            s.time.scale if isinstance(s, TableSource) else 1.0,
            None if s.clock_offset == "auto" else float(s.clock_offset),
            s.align.column if s.align else None,
            (s.align.with_ if isinstance(s.align.with_, str) else f"align:{name}") if s.align else None,
        )
    return out


def _channel(name: str, ch: ChannelFile, sources: Mapping[str, SourceSpec], by_kind, bad) -> ChannelSpec:
    where = f"channel {name}"
    from_table = ch.columns is not None
    kind = "table" if from_table else "can"
    if ch.source is not None:
        src = sources.get(ch.source)
        if src is None:
            raise bad(f"{where}: source {ch.source!r} is not under sources: ({', '.join(sources)})")
        if src.kind != kind:
            raise bad(f"{where}: source {ch.source} is a {src.kind} source, so give {'signals' if src.kind == 'can' else 'columns'}")
    else:
        cands = by_kind[kind]
        if len(cands) != 1:
            if not cands:
                raise bad(f"{where}: reads {'columns' if from_table else 'signals'} but there is no {kind} source")
            raise bad(f"{where}: several {kind} sources ({', '.join(s.name for s in cands)}): name one with source:")
        src = cands[0]
    inputs: list[str] = list(ch.columns if from_table else ch.signals)  # type: ignore[arg-type]
    if not from_table:
        bad_sig = [s for s in inputs if s.count(".") < 1 or not all(s.split(".", 1))]
        if bad_sig:
            raise bad(f"{where}: signal {bad_sig[0]!r} must be written Message.Signal")
    t = TRANSFORMS.get(ch.transform)
    if t is None:
        raise bad(f"{where}: unknown transform {ch.transform!r} (known: {', '.join(TRANSFORMS)})")
    if not t.arity_ok(len(inputs)):
        raise bad(f"{where}: transform {ch.transform} takes {t.arity_text()}, {len(inputs)} given")
    n_groups = len({s.split(".", 1)[0] for s in inputs}) if not from_table else 1
    if t.needs_samples and n_groups > 1:
        raise bad(f"{where}: transform {ch.transform} needs all its signals from one message")
    if name == "yaw" and n_groups > 1:
        raise bad(f"{where}: yaw is unwrapped on its samples, so its signals must come from one message")
    try:
        params = check_params(ch.transform, ch.params, len(inputs))
    except ValueError as exc:
        raise bad(f"{where}: {exc}") from None
    return ChannelSpec(
        name=name,
        inputs=tuple(inputs),
        from_table=from_table,
        source=src.name,
        transform=ch.transform,
        scale=ch.scale,
        offset=ch.offset,
        kind=ch.kind,
        max_age=ch.max_age,
        params=params,
    )


def _check_offsets(f: ProfileFile, sources: dict[str, SourceSpec], channels: Mapping[str, ChannelSpec], by_kind, bad) -> dict[str, SourceSpec]:
    """auto offsets need align with a signal of another source; the alignments form no cycle. Returns the sources with align_channel set."""
    target: dict[str, str] = {}
    out = dict(sources)
    for s in sources.values():
        if s.align_with is None:
            if s.clock_offset is None:
                raise bad(f"sources.{s.name}: clock_offset: auto needs align: {{column: ..., with: <channel>}}")
            continue
        if s.clock_offset is not None:
            raise bad(f"sources.{s.name}: align: is used with clock_offset: auto only")
        spec = f.sources[s.name].align.with_  # type: ignore[index,union-attr]
        if isinstance(spec, str):
            ch = channels.get(spec)
            if ch is None:
                raise bad(f"sources.{s.name}.align.with: {spec!r} is not a channel")
        else:
            as_channel = ChannelFile(**spec.model_dump(by_alias=True), kind="continuous")
            if (as_channel.signals is None) == (as_channel.columns is None):
                raise bad(f"sources.{s.name}.align.with: give exactly one of signals or columns")
            ch = _channel(s.align_with, as_channel, sources, by_kind, bad)
        if ch.source == s.name:
            raise bad(f"sources.{s.name}.align.with: channel {s.align_with} comes from this source itself")
        target[s.name] = ch.source
        out[s.name] = replace(s, align_channel=ch)
    for start in target:
        seen, cur = {start}, start
        while cur in target:
            cur = target[cur]
            if cur in seen:
                raise bad(f"sources: the clock alignments of {', '.join(sorted(seen))} form a cycle (one source must have a fixed offset)")
            seen.add(cur)
    return out


# --------------------------------------------------------------------------- against the DBC


def check_against_dbc(profile: VehicleProfile, db: Any) -> None:
    """Every message and signal the profile names exists in the cantools database `db`."""
    path = Path(profile.path)
    by_name = {m.name: m for m in db.messages}
    if not profile.uses_can:
        raise ProfileError(path, "maps only table columns, so it takes no DBC and no CAN logs (drop the DBC, pass the table logs)")
    for ch in profile.channels.values():
        if ch.from_table:
            continue
        for src in ch.inputs:
            msg_name, sig_name = src.split(".", 1)
            msg = by_name.get(msg_name)
            if msg is None:
                raise ProfileError(path, f"channel {ch.name}: message {msg_name!r} is not in the DBC")
            if sig_name not in {s.name for s in msg.signals}:
                raise ProfileError(path, f"channel {ch.name}: signal {src!r} is not in the DBC")
    clash = sorted(set(by_name) & {s.name for s in profile.sources_of("table")})
    if clash:
        raise ProfileError(path, f"source {clash[0]!r} has the name of a DBC message: rename the source")
    for mname, rule in profile.messages.items():
        msg = by_name.get(mname)
        if msg is None:
            raise ProfileError(path, f"messages.{mname}: not a message of the DBC")
        sigs = {s.name: s for s in msg.signals}
        if rule.checksum_signal is not None:
            s = sigs.get(rule.checksum_signal)
            if s is None:
                raise ProfileError(path, f"messages.{mname}.checksum: signal {rule.checksum_signal!r} is not in message {mname}")
            if s.length != 8 or s.start % 8 != 0 or s.multiplexer_ids:
                raise ProfileError(path, f"messages.{mname}.checksum: signal {s.name} must be one whole byte (8 bits, byte aligned, not multiplexed)")
        if rule.counter_signal is not None:
            s = sigs.get(rule.counter_signal)
            if s is None:
                raise ProfileError(path, f"messages.{mname}.counter: signal {rule.counter_signal!r} is not in message {mname}")
            if s.is_signed or s.is_float or s.scale != 1 or s.offset != 0 or s.length > 16 or s.multiplexer_ids:
                raise ProfileError(
                    path, f"messages.{mname}.counter: signal {s.name} must be an unsigned integer of at most 16 bits, scale 1, offset 0"
                )
