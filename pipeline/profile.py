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

One concept a file, every name re-exported here (`from pipeline.profile import load_profile` keeps working):
    pipeline.profile_schema     the file as written (pydantic models), its JSON Schema
    pipeline.profile_resolved   the resolved VehicleProfile (ChannelSpec, SourceSpec, MessageRules)
    pipeline.profile_load       loading, the one-line errors, the checks across keys, resolving
    pipeline.profile            (here) the check against the DBC
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import ProfileError
from pipeline.profile_load import load_profile, profile_from_dict
from pipeline.profile_resolved import FEATURES, ChannelSpec, MessageRules, SourceSpec, VehicleProfile
from pipeline.profile_schema import (
    KINDS,
    SCHEMA_VERSION,
    Align,
    AlignChannel,
    BusChannel,
    CanSource,
    ChannelFile,
    ChecksumRule,
    ClockOffset,
    CounterRule,
    CsvSection,
    Finite,
    LatLon,
    MessageRule,
    Name,
    Positive,
    ProfileFile,
    TableSource,
    TimeColumn,
    VehicleParams,
    profile_json_schema,
    write_json_schema,
)

__all__ = [
    "FEATURES",
    "KINDS",
    "SCHEMA_VERSION",
    "Align",
    "AlignChannel",
    "BusChannel",
    "CanSource",
    "ChannelFile",
    "ChannelSpec",
    "ChecksumRule",
    "ClockOffset",
    "CounterRule",
    "CsvSection",
    "Finite",
    "LatLon",
    "MessageRule",
    "MessageRules",
    "Name",
    "Positive",
    "ProfileFile",
    "SourceSpec",
    "TableSource",
    "TimeColumn",
    "VehicleParams",
    "VehicleProfile",
    "check_against_dbc",
    "load_profile",
    "profile_from_dict",
    "profile_json_schema",
    "write_json_schema",
]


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
