"""The decode plan: a DBC read with cantools and compiled once, with the profile's rules per message.

Every signal's definition (start bit, length, byte order, sign, float, scale, offset,
multiplexing) becomes a `SignalPlan`; each message a `MessagePlan` keyed on (frame ID,
extended flag), carrying the profile's rules (bus, transmitted, checksum, counter). Each signal
carries its plausibility: the DBC's [minimum|maximum] (cantools gives None for [0|0], the DBC's
"no range") and the raw values its value table names not available (`NOT_AVAILABLE`), which a
profile may replace or switch off per signal.
pipeline.decode.screening classifies frames against it and pipeline.decode.messages decodes them.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import DbcError

_DENSE = 2048  # standard 11-bit IDs
_EXT = np.uint64(1 << 32)  # key = id | extended << 32


@dataclass(frozen=True)
class SignalPlan:
    name: str
    little_endian: bool
    start: int  # cantools/DBC start bit
    length: int
    signed: bool
    is_float: bool
    scale: float
    offset: float
    mux_selector: str | None = None  # name of the multiplexer signal this one depends on
    mux_ids: tuple[int, ...] = ()
    # plausibility (screening rejects a frame whose value breaks it: out_of_range, not_available)
    minimum: float | None = None  # physical range: the DBC's [minimum|maximum] (or the profile's), None: unbounded
    maximum: float | None = None
    not_available: tuple[int, ...] = ()  # raw bit patterns (unsigned) the DBC's value table names not available / invalid

    @property
    def checked(self) -> bool:
        return self.minimum is not None or self.maximum is not None or bool(self.not_available)


@dataclass(frozen=True)
class MessagePlan:
    name: str
    frame_id: int
    length: int
    signals: tuple[SignalPlan, ...]  # selectors before the signals that depend on them
    extended: bool = False
    bus: str | None = None  # the profile's bus name (None: any channel)
    channels: tuple[Any, ...] | None = None  # python-can channel values of that bus
    transmitted: bool = False  # direction tx frames count
    checksum: str | None = None  # algorithm of pipeline.decode.checksums
    checksum_byte: int = -1
    counter: SignalPlan | None = None

    @property
    def key(self) -> int:
        return int(self.frame_id) | (int(self.extended) << 32)


@dataclass(frozen=True)
class DecodePlan:
    messages: tuple[MessagePlan, ...]  # every message of the DBC (for screening), sorted by key
    rules_from: str | None = None  # the profile whose frame rules the plan holds (None: compiled without one)

    @property
    def by_name(self) -> dict[str, MessagePlan]:
        return {m.name: m for m in self.messages}

    @property
    def by_id(self) -> dict[int, MessagePlan]:
        """Standard-ID messages by ID, extended ones by ID too where no standard one has it (v1 helper for tests)."""
        out = {m.frame_id: m for m in self.messages if m.extended}
        out.update({m.frame_id: m for m in self.messages if not m.extended})
        return out

    def keys(self) -> np.ndarray:
        return np.array([m.key for m in self.messages], dtype=np.uint64)

    def lengths(self) -> np.ndarray:
        return np.array([m.length for m in self.messages], dtype=np.int16)

    def codes(self, arbitration_id: np.ndarray, extended: np.ndarray | None = None) -> np.ndarray:
        """Index of each frame's message in `messages`, -1 where the DBC has no (ID, extended) like it.

        Standard IDs go through a dense table (one gather); extended ones through a
        binary search over the sorted keys.
        """
        keys = self.keys()
        aid = np.asarray(arbitration_id, np.uint32)
        ext = np.zeros(len(aid), bool) if extended is None else np.asarray(extended, bool)
        std = np.flatnonzero(keys < _DENSE)
        table = np.full(_DENSE, -1, np.int32)
        table[keys[std].astype(np.int64)] = std
        small = ~ext & (aid < _DENSE)
        if small.all():  # standard IDs only (most buses): one gather, no masked copies
            return table[aid]
        code = np.full(len(aid), -1, np.int32)
        code[small] = table[aid[small]]
        rest = np.flatnonzero(~small)
        if len(rest) and len(keys):
            k = aid[rest].astype(np.uint64) | (ext[rest].astype(np.uint64) * _EXT)
            p = np.clip(np.searchsorted(keys, k), 0, len(keys) - 1)
            code[rest] = np.where(keys[p] == k, p, -1)
        return code


def load_dbc(path: str | Path) -> Any:
    """A cantools database from a DBC file, or a one-line DbcError."""
    import cantools

    path = Path(path)
    if not path.is_file():
        raise DbcError(path, "DBC file not found")
    quiet = logging.getLogger("cantools")  # its "Overwriting message" warning: a duplicate ID is refused below
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as exc:  # noqa: BLE001 - cantools raises many unrelated types on a bad file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DbcError(path, f"does not parse as a DBC ({first[:200]})") from None
    finally:
        quiet.setLevel(level)
    if not isinstance(db, cantools.database.can.Database):  # what a DBC always gives (load_file's type also allows a CDD's)
        raise DbcError(path, "does not parse as a CAN database")
    if not db.messages:
        raise DbcError(path, "DBC defines no messages")
    seen: dict[tuple[int, bool], str] = {}
    for m in db.messages:  # cantools keeps the last of two (with a log warning): the frames would decode as either
        # (the same number as a standard and as an extended ID is two messages: the plan keys on both)
        key = (int(m.frame_id), bool(m.is_extended_frame))
        if key in seen:
            kind = "extended" if key[1] else "standard"
            raise DbcError(path, f"frame ID 0x{key[0]:X} ({kind}) is defined twice, by {seen[key]} and {m.name}")
        seen[key] = m.name
    return db


def _selectors_first(names: Sequence[str], sigs: Mapping[str, Any]) -> list[str]:
    """`names` with each multiplexed signal's selector before it (a multiplexed signal needs its selector's raw value)."""
    order: list[str] = []

    def add(n: str) -> None:
        if n in order:
            return
        sel = sigs[n].multiplexer_signal
        if sel is not None:
            add(sel)
        order.append(n)

    for n in names:
        add(n)
    return order


# A value-table entry naming one of these marks a raw value that carries no measurement (the ECU's
# "signal not available": usually all ones). Whole words, case-insensitive: SNA, N/A, not available,
# unavailable, invalid, error, fault, init(ial) -- never a name that merely contains them.
NOT_AVAILABLE = re.compile(r"(?i)(?<![a-z])(sna|n/a|not[ _-]*avail(able)?|unavailable|invalid|error|fault|init|initial)(?![a-z])")


def not_available_raws(s: Any) -> tuple[int, ...]:
    """The raw values (as unsigned bit patterns) the signal's value table names not available / invalid."""
    mask = (1 << int(s.length)) - 1
    return tuple(sorted(int(k) & mask for k, v in (s.choices or {}).items() if NOT_AVAILABLE.search(str(v))))


def _signal_plan(s: Any, rule: tuple[float, float] | bool = True) -> SignalPlan:
    """`rule`: True, the DBC's range and value table; False, no plausibility check; (lo, hi): that range instead of the DBC's."""
    lo = None if s.minimum is None else float(s.minimum)
    hi = None if s.maximum is None else float(s.maximum)
    if isinstance(rule, tuple):
        lo, hi = float(rule[0]), float(rule[1])
    if lo is not None and hi is not None and lo > hi:  # a DBC range written backwards checks nothing rather than everything
        lo = hi = None
    na = not_available_raws(s)
    if rule is False:
        lo = hi = None
        na = ()
    return SignalPlan(
        name=s.name,
        little_endian=s.byte_order == "little_endian",
        start=int(s.start),
        length=int(s.length),
        signed=bool(s.is_signed),
        is_float=bool(s.is_float),
        scale=float(s.scale),
        offset=float(s.offset),
        mux_selector=s.multiplexer_signal,
        mux_ids=tuple(int(i) for i in (s.multiplexer_ids or ())),
        minimum=lo,
        maximum=hi,
        not_available=na,
    )


def compile_plan(db: Any, wanted: Mapping[str, Sequence[str]] | None = None, profile: Any = None) -> DecodePlan:
    """Compile the cantools database `db`; decode only `wanted` message -> signals (None: all).

    `profile` (a `VehicleProfile`) adds its frame rules per message: the bus, whether
    transmitted frames count, the checksum and the counter, and its plausibility rules per
    signal (`messages.<m>.signals.<s>`: another range, or none). Without one, every message
    is taken from any channel, transmitted frames are rejected, no checksum or counter is
    verified; every decoded signal is held to its DBC range and value table either way.
    """
    out = []
    for msg in db.messages:
        sigs = {s.name: s for s in msg.signals}
        names = list(sigs) if wanted is None else list(wanted.get(msg.name, ()))
        rule = profile.messages.get(msg.name) if profile is not None else None
        plausible = rule.plausible if rule is not None else {}
        plans = tuple(_signal_plan(sigs[n], plausible.get(n, True)) for n in _selectors_first(names, sigs))
        kw: dict[str, Any] = {}
        if profile is not None:
            bus = profile.bus_of(msg.name)
            kw = {"bus": bus, "channels": None if bus is None else tuple(profile.buses[bus]), "transmitted": profile.transmitted_counts(msg.name)}
            if rule is not None and rule.checksum is not None:
                kw["checksum"], kw["checksum_byte"] = rule.checksum, int(sigs[rule.checksum_signal].start) // 8
            if rule is not None and rule.counter_signal is not None:
                kw["counter"] = _signal_plan(sigs[rule.counter_signal], False)
        out.append(MessagePlan(msg.name, int(msg.frame_id), int(msg.length), plans, bool(msg.is_extended_frame), **kw))
    out.sort(key=lambda m: m.key)
    return DecodePlan(tuple(out), None if profile is None else str(profile.path))
