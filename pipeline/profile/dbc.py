"""The check of a resolved vehicle profile against the DBC: every message and signal it names exists, and
the checksum and counter signals have a shape the screening can read."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import ProfileError
from pipeline.profile.resolved import VehicleProfile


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
        for sname in rule.plausible:
            if sname not in sigs:
                raise ProfileError(path, f"messages.{mname}.signals: signal {sname!r} is not in message {mname}")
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
