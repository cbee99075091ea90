"""Vectorised DBC decoding and frame screening, as pure functions over a `FrameBatch`.

The DBC is read with cantools and its signal definitions (start bit, length,
byte order, sign, float, scale, offset, multiplexing) are compiled once into a
`DecodePlan`, together with the profile's rules per message (bus, transmitted,
checksum, counter). A message is keyed on (frame ID, extended flag): an
extended frame never decodes as the standard message of the same number.
Decoding groups frames by message and extracts every signal's bits for all
frames of that message at once with numpy; the result equals cantools'
`decode_message(..., decode_choices=False)` frame for frame (tests check this).

Both `screen_frames` and `decode_frames` work on any batch: a whole log, a chunk
of it, or the chunk a streaming listener just received (pass the previous
`ScreenState` on); the answer does not depend on the chunking.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.checksums import CHECKSUMS, counter_skips
from pipeline.errors import DbcError
from pipeline.readers.frames import FrameBatch

# Reasons a frame is not decoded, in the order they are checked (a frame counts under the first).
REASONS: tuple[str, ...] = (
    "bad_timestamp",  # NaN, inf, negative, or after 2100-01-01
    "error_frame",
    "remote_frame",
    "unknown_id",  # no DBC message has this (ID, extended flag)
    "other_bus",  # a DBC message's ID on a channel other than its bus
    "transmitted",  # direction tx, and the profile does not count transmitted frames of this message
    "wrong_length",  # shorter than the DBC length (a longer payload is decoded from its prefix: `long_payload`)
    "out_of_order",
    "duplicate",
    "bad_checksum",
    "counter_skip",
)
WARNINGS: tuple[str, ...] = ("long_payload",)  # counted, frame decoded
MAX_TIMESTAMP = 4102444800.0  # [s] 2100-01-01 UTC: later is not a time a logger wrote
_DENSE = 2048  # standard 11-bit IDs
_EXT = np.uint64(1 << 32)  # key = id | extended << 32
OK = 0  # reason code of an accepted frame; reason i is code i + 1
CODE = {r: i + 1 for i, r in enumerate(REASONS)}


class BusConflict(ValueError):
    """A message with no bus named in the profile seen on two channels (never merged silently)."""

    def __init__(self, message: str, channels: Sequence[Any]) -> None:
        self.message, self.channels = message, tuple(channels)
        super().__init__(
            f"message {message} is on channels {', '.join(repr(c) for c in channels)}: name its bus in the profile (buses:, default_bus:)"
        )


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
    checksum: str | None = None  # algorithm of pipeline.checksums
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
        code = np.full(len(aid), -1, np.int32)
        small = ~ext & (aid < _DENSE)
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


def _signal_plan(s: Any) -> SignalPlan:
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
    )


def compile_plan(db: Any, wanted: Mapping[str, Sequence[str]] | None = None, profile: Any = None) -> DecodePlan:
    """Compile the cantools database `db`; decode only `wanted` message -> signals (None: all).

    `profile` (a `VehicleProfile`) adds its frame rules per message: the bus, whether
    transmitted frames count, the checksum and the counter. Without one, every message
    is taken from any channel, transmitted frames are rejected, nothing is verified.
    """
    out = []
    for msg in db.messages:
        sigs = {s.name: s for s in msg.signals}
        names = list(sigs) if wanted is None else list(wanted.get(msg.name, ()))
        plans = tuple(_signal_plan(sigs[n]) for n in _selectors_first(names, sigs))
        kw: dict[str, Any] = {}
        if profile is not None:
            bus = profile.bus_of(msg.name)
            rule = profile.messages.get(msg.name)
            kw = {"bus": bus, "channels": None if bus is None else tuple(profile.buses[bus]), "transmitted": profile.transmitted_counts(msg.name)}
            if rule is not None and rule.checksum is not None:
                kw["checksum"], kw["checksum_byte"] = rule.checksum, int(sigs[rule.checksum_signal].start) // 8
            if rule is not None and rule.counter_signal is not None:
                kw["counter"] = _signal_plan(sigs[rule.counter_signal])
        out.append(MessagePlan(msg.name, int(msg.frame_id), int(msg.length), plans, bool(msg.is_extended_frame), **kw))
    out.sort(key=lambda m: m.key)
    return DecodePlan(tuple(out), None if profile is None else str(profile.path))


# --------------------------------------------------------------------------- screening


@dataclass(frozen=True)
class ScreenState:
    """What screening carries from one batch to the next (chunked reads, streaming)."""

    running_max: float = -np.inf  # latest accepted timestamp of the current epoch
    epoch: int = 0
    last_by_id: Mapping[int, tuple[float, bytes]] = field(default_factory=dict)  # message code -> last accepted (t, payload)
    counters: Mapping[int, int] = field(default_factory=dict)  # message code -> last counter
    channels_seen: Mapping[int, Any] = field(default_factory=dict)  # message code (no bus named) -> its channel


@dataclass(frozen=True)
class Screened:
    reason: np.ndarray  # (N,) int8: OK or 1 + index into REASONS
    epoch: np.ndarray  # (N,) int32: time-base epoch of each frame (a big backwards jump starts a new one)
    state: ScreenState
    code: np.ndarray  # (N,) int32: message index in the plan, -1 unknown
    long_payload: np.ndarray  # (N,) bool: accepted frames longer than their DBC length (decoded from the prefix)

    def counts(self) -> dict[str, int]:
        c = np.bincount(self.reason, minlength=len(REASONS) + 1)
        return {r: int(c[i + 1]) for i, r in enumerate(REASONS)}

    def warnings(self) -> dict[str, int]:
        return {"long_payload": int(self.long_payload.sum())}

    @property
    def accepted(self) -> np.ndarray:
        return self.reason == OK

    def by_message(self, frames: FrameBatch, plan: DecodePlan) -> dict[str, dict[str, int]]:
        """Rejects (and warnings) per message x reason; frames of IDs the DBC lacks under their hex ID."""
        out: dict[str, dict[str, int]] = {}
        bad = np.flatnonzero((self.reason != OK) | self.long_payload)
        if not len(bad):
            return out
        names = [*REASONS, *WARNINGS]
        reason = np.where(self.reason[bad] != OK, self.reason[bad].astype(np.int64) - 1, len(REASONS))
        code = self.code[bad].astype(np.int64)
        err = frames.is_error[bad]
        kind = np.where(err, 2, np.where(code >= 0, 0, 1))  # 0: a DBC message, 1: an unknown ID, 2: an error frame
        ident = np.where(kind == 0, code, np.where(kind == 1, frames.arbitration_id[bad].astype(np.int64), 0))
        ext = np.where(kind == 1, frames.is_extended[bad], False).astype(np.int64)
        uniq, counts = np.unique(np.stack([kind, ident, ext, reason], axis=1), axis=0, return_counts=True)
        for (kd, i, e, r), n in zip(uniq.tolist(), counts.tolist()):
            if kd == 0:
                label = plan.messages[i].name
            elif kd == 1:
                label = f"0x{i:08X} (extended)" if e else f"0x{i:03X}"
            else:
                label = "error frames"
            out.setdefault(label, {})[names[r]] = n
        return out


def order_screen(t: np.ndarray, backjump: float, running_max: float = -np.inf, epoch: int = 0) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Out-of-order mask and epoch of each timestamp in arrival order.

    A time earlier than the running maximum is out of order, unless it is more than
    `backjump` earlier: then a new epoch (time base) starts with it. Returns
    (out_of_order, epoch, running_max, last_epoch) so a stream can carry the last two on.
    """
    ooo = np.zeros(len(t), bool)
    ep = np.full(len(t), epoch, np.int32)
    start = 0
    while start < len(t):
        seg = t[start:]
        prev_max = np.maximum.accumulate(np.concatenate(([running_max], seg)))[:-1]
        jumps = np.flatnonzero(seg < prev_max - backjump)
        stop = len(seg) if len(jumps) == 0 else int(jumps[0])
        ooo[start : start + stop] = seg[:stop] < prev_max[:stop]
        ep[start : start + stop] = epoch
        if stop:
            running_max = max(running_max, float(seg[:stop].max()))
        if stop == len(seg):
            break
        epoch += 1
        running_max = -np.inf
        start += stop
    return ooo, ep, running_max, epoch


def bad_timestamps(t: np.ndarray) -> np.ndarray:
    """NaN, inf, negative, or after 2100: no clock a logger runs on."""
    t = np.asarray(t, np.float64)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(t) | (t < 0) | (t > MAX_TIMESTAMP)


def _channel_ok(plan: DecodePlan, code: np.ndarray, frames: FrameBatch) -> np.ndarray:
    """Frames whose channel is on the bus of their message (messages without a bus: any channel)."""
    values = list(frames.channels)
    allowed = np.ones((len(plan.messages), len(values)), bool)
    for k, mp in enumerate(plan.messages):
        if mp.channels is not None:
            allowed[k] = [any(_same(v, c) for c in mp.channels) for v in values]
    return allowed[np.maximum(code, 0), frames.channel]


def screen_frames(frames: FrameBatch, plan: DecodePlan, backjump: float, state: ScreenState | None = None) -> Screened:
    """Classify every frame: accepted, or rejected for the first reason of `REASONS` that applies.

    out_of_order: earlier than the latest accepted frame. A jump back of more than
    `backjump` seconds is not an error but a new time base: it starts a new epoch
    (and so a new segment), and the frame is accepted. Raises `BusConflict` for a
    message with no bus named that arrives on two channels.
    """
    state = state or ScreenState()
    n = len(frames)
    reason = np.zeros(n, np.int8)
    reason[bad_timestamps(frames.timestamp)] = CODE["bad_timestamp"]
    reason[(reason == 0) & frames.is_error] = CODE["error_frame"]
    reason[(reason == 0) & frames.is_remote] = CODE["remote_frame"]
    code = plan.codes(frames.arbitration_id, frames.is_extended)
    reason[(reason == 0) & (code < 0)] = CODE["unknown_id"]
    pos = np.maximum(code, 0)
    channels_seen = dict(state.channels_seen)
    if any(mp.channels is not None for mp in plan.messages):
        reason[(reason == 0) & ~_channel_ok(plan, code, frames)] = CODE["other_bus"]
    _check_one_channel(plan, code, frames.channel, list(frames.channels), reason == 0, channels_seen)
    counts_tx = np.array([mp.transmitted for mp in plan.messages], bool)
    rx = frames.is_rx
    if len(counts_tx):
        reason[(reason == 0) & ~rx & ~counts_tx[pos]] = CODE["transmitted"]
    lengths = plan.lengths()
    dbc_len = lengths[pos] if len(lengths) else np.zeros(n, np.int16)
    reason[(reason == 0) & (frames.length < dbc_len)] = CODE["wrong_length"]

    # ordering over the frames still in, epoch by epoch
    cand = np.flatnonzero(reason == 0)
    ooo, cand_epoch, run_max, cur_epoch = order_screen(frames.timestamp[cand], backjump, state.running_max, state.epoch)
    reason[cand[ooo]] = CODE["out_of_order"]
    epoch = np.full(n, state.epoch, np.int32)
    epoch[cand] = cand_epoch
    # frames rejected before ordering take the epoch of the frame before them
    if n:
        idx = np.full(n, -1, np.int64)
        idx[cand] = cand
        np.maximum.accumulate(idx, out=idx)
        epoch = np.where(idx >= 0, epoch[np.maximum(idx, 0)], state.epoch).astype(np.int32)

    last = dict(state.last_by_id)
    counters = dict(state.counters)
    cand = np.flatnonzero(reason == 0)
    if len(cand):
        # group by message code: numpy's stable sort is a radix sort for 8/16-bit ints
        ccode = pos[cand].astype(np.uint8 if len(plan.messages) <= 256 else np.uint16)
        order = cand[np.argsort(ccode, kind="stable")]
        sid, st = pos[order], frames.timestamp[order]
        # duplicates: same message, timestamp and payload as the previous accepted frame of that message
        words = _words(frames.data)[order]  # payload as 64-bit words: one compare per 8 bytes
        same_prev = np.zeros(len(order), bool)
        same_prev[1:] = (sid[1:] == sid[:-1]) & (st[1:] == st[:-1]) & np.all(words[1:] == words[:-1], axis=1)
        first = np.ones(len(order), bool)
        first[1:] = sid[1:] != sid[:-1]
        for k in np.flatnonzero(first):
            prev = last.get(int(sid[k]))
            if prev is not None and prev[0] == st[k] and prev[1] == frames.data[order[k]].tobytes():
                same_prev[k] = True
        reason[order[same_prev]] = CODE["duplicate"]
        lastk = np.ones(len(order), bool)
        lastk[:-1] = sid[1:] != sid[:-1]
        for k in np.flatnonzero(lastk):  # a duplicate equals the frame before it: either is "last"
            last[int(sid[k])] = (float(st[k]), frames.data[order[k]].tobytes())
        # checksums and counters, per message with a rule, in arrival (= time) order
        bounds = np.flatnonzero(first).tolist() + [len(order)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            mp = plan.messages[int(sid[a])]
            if mp.checksum is None and mp.counter is None:
                continue
            rows = order[a:b][reason[order[a:b]] == 0]  # arrival order within the message (stable sort)
            if not len(rows):
                continue
            data = frames.data[rows, : mp.length]
            if mp.checksum is not None:
                want = CHECKSUMS[mp.checksum].fn(data, frames.arbitration_id[rows], frames.is_extended[rows], mp.checksum_byte)
                bad = want != data[:, mp.checksum_byte]
            else:
                bad = np.zeros(len(rows), bool)
            if mp.counter is not None:
                cnt = _raw(None, mp.counter, _word_cache(data)) if mp.length <= 8 else _raw(np.pad(data, ((0, 0), (0, 8))), mp.counter, {})
                skip, counters[int(sid[a])] = counter_skips(cnt.astype(np.int64), mp.counter.length, counters.get(int(sid[a])))
                reason[rows[skip & ~bad]] = CODE["counter_skip"]
            reason[rows[bad]] = CODE["bad_checksum"]
    long_payload = (reason == OK) & (frames.length > dbc_len)
    return Screened(reason, epoch, ScreenState(run_max, cur_epoch, last, counters, channels_seen), code, long_payload)


def _check_one_channel(plan: DecodePlan, code: np.ndarray, ch_code: np.ndarray, ch_values: list[Any], live: np.ndarray, seen: dict) -> None:
    """A message without a bus must come from one channel; the first is remembered in `seen` (carried across chunks)."""
    nv = len(ch_values)
    if not live.any():
        return
    key = np.unique(code[live].astype(np.int64) * nv + ch_code[live])
    for x in key.tolist():
        k, c = divmod(x, nv)
        if plan.messages[k].channels is not None:
            continue
        v = ch_values[c]
        if k not in seen:
            seen[k] = v
        elif not _same(seen[k], v):
            raise BusConflict(plan.messages[k].name, [seen[k], v])


def _same(a: Any, b: Any) -> bool:
    # exact: bus 0 is not "can0" (pipeline.readers: an all-digit candump interface name is already an int)
    return type(a) is type(b) and a == b


# --------------------------------------------------------------------------- decoding


@dataclass(frozen=True)
class MessageSamples:
    """Decoded signals of one message (or table source): one sample per accepted frame (row)."""

    rows: np.ndarray  # (M,) int64 index of each frame in the batch
    t: np.ndarray  # (M,) float64
    signals: Mapping[str, np.ndarray]  # name -> (M,) float64 physical value; NaN where a mux hides it


def _words(data: np.ndarray) -> np.ndarray:
    """(N, W) uint8 -> (N, ceil(W/8)) uint64 (zero-padded)."""
    w = -(-data.shape[1] // 8) * 8
    if w != data.shape[1]:
        data = np.pad(data, ((0, 0), (0, w - data.shape[1])))
    return np.ascontiguousarray(data).view(np.uint64)


def _word_cache(data: np.ndarray) -> dict:
    if data.shape[1] < 8:
        data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
    le = np.ascontiguousarray(data[:, :8]).view("<u8")[:, 0]
    return {(0, True): le, (0, False): le.byteswap()}


def _window(data: np.ndarray, b0: int, little: bool) -> np.ndarray:
    """The 8 payload bytes from b0 on, as one unsigned 64-bit word per frame."""
    w = np.ascontiguousarray(data[:, b0 : b0 + 8])
    return w.view("<u8" if little else ">u8")[:, 0].astype(np.uint64)


def _raw(data: np.ndarray | None, s: SignalPlan, cache: dict) -> np.ndarray:
    """Unsigned raw value of signal s for every frame (data: payloads padded with >= 8 spare bytes, or None for classic frames)."""
    length = s.length
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    if data is None:  # classic frame: cache holds the payload as a little- and a big-endian word
        if s.little_endian:
            return (cache[(0, True)] >> np.uint64(s.start)) & mask
        msb = (s.start // 8) * 8 + (7 - s.start % 8)
        return (cache[(0, False)] >> np.uint64(64 - msb - length)) & mask
    if s.little_endian:
        lsb = s.start  # Intel: start is the least significant bit, bits numbered LSB-first
        b0 = lsb // 8
        shift = lsb - 8 * b0
        if shift + length <= 64:
            key = (b0, True)
            if key not in cache:
                cache[key] = _window(data, b0, True)
            return (cache[key] >> np.uint64(shift)) & mask
    else:
        # Motorola: start is the most significant bit in DBC "sawtooth" numbering;
        # msb counts from the first payload bit (byte 0, bit 7) downwards.
        msb = (s.start // 8) * 8 + (7 - s.start % 8)
        b0 = msb // 8
        rel = msb - 8 * b0
        if rel + length <= 64:
            key = (b0, False)
            if key not in cache:
                cache[key] = _window(data, b0, False)
            return (cache[key] >> np.uint64(64 - rel - length)) & mask
    # a signal spanning 9 bytes: rare (unaligned 58..64-bit), done with Python ints
    out = np.empty(data.shape[0], np.uint64)
    for i, row in enumerate(data):
        if s.little_endian:
            v = int.from_bytes(bytes(row), "little") >> s.start
        else:
            total = 8 * data.shape[1]
            v = int.from_bytes(bytes(row), "big") >> (total - msb - length)
        out[i] = v & int(mask)
    return out


def _physical(raw: np.ndarray, s: SignalPlan) -> np.ndarray:
    if s.is_float:
        with np.errstate(invalid="ignore"):  # NaN payloads stay NaN (and are then dropped as samples)
            val = (raw.astype(np.uint32).view(np.float32) if s.length == 32 else raw.view(np.float64)).astype(np.float64)
    elif s.signed:
        if s.length == 64:
            val = raw.view(np.int64).astype(np.float64)
        else:
            iv = raw.astype(np.int64)
            sign = np.int64(1 << (s.length - 1))
            val = np.where(iv & sign, iv - (sign << 1), iv).astype(np.float64)
    else:
        val = raw.astype(np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return val * s.scale + s.offset


def decode_frames(
    frames: FrameBatch, plan: DecodePlan, accepted: np.ndarray | None = None, code: np.ndarray | None = None
) -> dict[str, MessageSamples]:
    """Physical values of the planned signals, per message, for the accepted frames of `frames`.

    `code`: the frames' message codes (`Screened.code`), to save looking them up again.
    A payload longer than the DBC length is decoded from its first DBC-length bytes.
    """
    n = len(frames)
    rows_all = np.flatnonzero(accepted) if accepted is not None else np.arange(n)
    out: dict[str, MessageSamples] = {}
    empty = {
        mp.name: MessageSamples(np.zeros(0, np.int64), np.zeros(0), {s.name: np.zeros(0) for s in mp.signals}) for mp in plan.messages if mp.signals
    }
    if not len(rows_all):
        return empty
    mcode = (code if code is not None else plan.codes(frames.arbitration_id, frames.is_extended))[rows_all]
    order = np.argsort(mcode, kind="stable")
    sorted_codes = mcode[order]
    for k, mp in enumerate(plan.messages):
        if not mp.signals:
            continue
        a, b = np.searchsorted(sorted_codes, [k, k + 1])
        if a == b:
            out[mp.name] = empty[mp.name]
            continue
        rows = rows_all[order[a:b]]  # in arrival order (stable sort)
        if mp.length <= 8:
            # classic CAN: the payload is one 64-bit word; every signal is a shift and a mask
            cache = _word_cache(frames.data[rows])
            data = None
        else:
            data = np.pad(frames.data[rows, : mp.length], ((0, 0), (0, 8)))  # spare bytes so every 8-byte window exists
            cache = {}
        raws: dict[str, np.ndarray] = {}
        visible: dict[str, np.ndarray] = {}
        sigs: dict[str, np.ndarray] = {}
        for s in mp.signals:
            raw = _raw(data, s, cache)
            raws[s.name] = raw
            vis = np.ones(len(rows), bool)
            if s.mux_selector is not None:
                vis = visible[s.mux_selector] & np.isin(raws[s.mux_selector], np.asarray(s.mux_ids, np.uint64))
            visible[s.name] = vis
            val = _physical(raw, s)
            sigs[s.name] = np.where(vis, val, np.nan) if s.mux_selector is not None else val
        out[mp.name] = MessageSamples(rows, frames.timestamp[rows], sigs)
    return out
