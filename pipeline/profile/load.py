"""Loading a vehicle profile: the YAML read, checked against the schema (one line per problem) and resolved.

`load_profile` / `profile_from_dict` validate the file as `ProfileFile` (pipeline.profile.schema),
turn pydantic's error into one line naming the key, then check what spans keys (sources used,
buses named, offsets anchored) and resolve it into a `VehicleProfile` (pipeline.profile.resolved).
All raise `ProfileError` naming the profile file.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ValidationError

from pipeline.channels import STATE, controls_for
from pipeline.errors import ProfileError
from pipeline.profile.resolved import ChannelSpec, MessageRules, SourceSpec, VehicleProfile
from pipeline.profile.schema import (
    Align,
    AlignChannel,
    CanSource,
    ChannelFile,
    ChecksumRule,
    CounterRule,
    CsvSection,
    LatLon,
    LeverArm,
    MessageRule,
    ProfileFile,
    SignalRule,
    TableSource,
    TimeColumn,
    VehicleParams,
)
from pipeline.profile.transforms import TRANSFORMS, check_params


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
    ("position_lever_arm",): LeverArm,
    ("csv",): CsvSection,
    ("csv", "time"): TimeColumn,
    ("channels", "*"): ChannelFile,
    ("messages", "*"): MessageRule,
    ("messages", "*", "checksum"): ChecksumRule,
    ("messages", "*", "counter"): CounterRule,
    ("messages", "*", "signals", "*"): SignalRule,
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
        is_key = (len(shape) == 1 and shape[0] in ("channels", "messages", "sources", "buses")) or shape[:1] + shape[2:] == ["messages", "signals"]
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
    if shown == ("position_lever_arm",):  # the union's two branches: say both, as for reference
        msg = "must be auto or {forward: ..., left: ...} (metres in the body frame)"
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
            {n: (sr.range if sr.range is not None else sr.check) for n, sr in r.signals.items() if sr.range is not None or not sr.check},
        )
    if rules and not by_kind["can"]:
        raise bad("messages: rules for DBC messages, but no channel reads a CAN source")
    return VehicleProfile(
        name=f.name,
        longitudinal=f.longitudinal,
        steer_is=f.steer_is,
        gap=f.gap,
        reference=None if f.reference == "first_fix" else (f.reference.lat, f.reference.lon),
        channels=channels,
        vehicle=vehicle,
        sources=sources,
        buses=buses,
        default_bus=f.default_bus,
        transmitted=f.transmitted,
        messages=rules,
        time_zone=f.time_zone,
        position_lever_arm=_lever_arm(f.position_lever_arm),
        path=str(path),
    )


def _lever_arm(arm: LeverArm | Literal["auto"] | None) -> tuple[float, float] | Literal["auto"] | None:
    return arm if arm is None or arm == "auto" else (arm.forward, arm.left)


def _sources(f: ProfileFile, bad: Callable[[str], ProfileError]) -> dict[str, SourceSpec]:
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


def _channel(
    name: str, ch: ChannelFile, sources: Mapping[str, SourceSpec], by_kind: Mapping[str, list[SourceSpec]], bad: Callable[[str], ProfileError]
) -> ChannelSpec:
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


def _check_offsets(
    f: ProfileFile,
    sources: dict[str, SourceSpec],
    channels: Mapping[str, ChannelSpec],
    by_kind: Mapping[str, list[SourceSpec]],
    bad: Callable[[str], ProfileError],
) -> dict[str, SourceSpec]:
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
