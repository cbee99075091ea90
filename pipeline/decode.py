"""Vectorised DBC decoding and frame screening, as pure functions over a `FrameBatch`.

The DBC is read with cantools and its signal definitions (start bit, length,
byte order, sign, float, scale, offset, multiplexing) are compiled once into a
`DecodePlan`. Decoding groups frames by ID and extracts every signal's bits for
all frames of that ID at once with numpy; the result equals cantools'
`decode_message(..., decode_choices=False)` frame for frame (tests check this).

Both `screen_frames` and `decode_frames` work on any batch: a whole log, or the
chunk a streaming listener just received (pass the previous `ScreenState` on).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import DbcError
from pipeline.readers.frames import FrameBatch

# Reasons a frame is not decoded, in the order they are checked (a frame counts under the first).
REASONS: tuple[str, ...] = ("error_frame", "remote_frame", "unknown_id", "wrong_length", "out_of_order", "duplicate")
_DENSE = 2048  # standard 11-bit IDs
OK = 0  # reason code of an accepted frame; reason i is code i + 1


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


@dataclass(frozen=True)
class DecodePlan:
    by_id: Mapping[int, MessagePlan]  # every message of the DBC (for screening)
    lengths: Mapping[int, int]

    def lut(self) -> tuple[np.ndarray, np.ndarray]:
        """Sorted frame IDs and their DBC lengths, for vectorised lookups."""
        ids = np.array(sorted(self.by_id), dtype=np.uint32)
        return ids, np.array([self.lengths[int(i)] for i in ids], dtype=np.int16)

    def codes(self, arbitration_id: np.ndarray) -> np.ndarray:
        """Index of each frame's message in `lut()` order, -1 for an ID the DBC lacks.

        Standard IDs go through a dense table (one gather); only IDs above it need a
        binary search, which costs ~10x more per frame.
        """
        ids, _ = self.lut()
        table = np.full(_DENSE, -1, np.int32)
        small = ids < _DENSE
        table[ids[small]] = np.flatnonzero(small)
        aid = np.asarray(arbitration_id, np.uint32)
        code = table[np.minimum(aid, _DENSE - 1)]
        code[aid == _DENSE - 1] = table[_DENSE - 1]
        big = np.flatnonzero(aid >= _DENSE)
        if len(big) and (~small).any():
            big_ids = ids[~small]
            p = np.clip(np.searchsorted(big_ids, aid[big]), 0, len(big_ids) - 1)
            hit = big_ids[p] == aid[big]
            code[big] = np.where(hit, p + int(small.sum()), -1)
        elif len(big):
            code[big] = -1
        return code


def load_dbc(path: str | Path) -> Any:
    """A cantools database from a DBC file, or a one-line DbcError."""
    import cantools

    path = Path(path)
    if not path.is_file():
        raise DbcError(path, "DBC file not found")
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except Exception as exc:  # noqa: BLE001 - cantools raises many unrelated types on a bad file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DbcError(path, f"does not parse as a DBC ({first[:200]})") from None
    if not db.messages:
        raise DbcError(path, "DBC defines no messages")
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


def compile_plan(db: Any, wanted: Mapping[str, Sequence[str]] | None = None) -> DecodePlan:
    """Compile the cantools database `db`; decode only `wanted` message -> signals (None: all)."""
    by_id: dict[int, MessagePlan] = {}
    lengths: dict[int, int] = {}
    for msg in db.messages:
        lengths[msg.frame_id] = msg.length
        sigs = {s.name: s for s in msg.signals}
        if wanted is None:
            names = list(sigs)
        else:
            names = list(wanted.get(msg.name, ()))
        order = _selectors_first(names, sigs)
        plans = tuple(
            SignalPlan(
                name=n,
                little_endian=sigs[n].byte_order == "little_endian",
                start=int(sigs[n].start),
                length=int(sigs[n].length),
                signed=bool(sigs[n].is_signed),
                is_float=bool(sigs[n].is_float),
                scale=float(sigs[n].scale),
                offset=float(sigs[n].offset),
                mux_selector=sigs[n].multiplexer_signal,
                mux_ids=tuple(int(i) for i in (sigs[n].multiplexer_ids or ())),
            )
            for n in order
        )
        by_id[msg.frame_id] = MessagePlan(msg.name, msg.frame_id, msg.length, plans)
    return DecodePlan(by_id, lengths)


# --------------------------------------------------------------------------- screening


@dataclass(frozen=True)
class ScreenState:
    """What screening carries from one batch to the next (for streaming)."""

    running_max: float = -np.inf  # latest accepted timestamp of the current epoch
    epoch: int = 0
    last_by_id: Mapping[int, tuple[float, bytes]] = field(default_factory=dict)


@dataclass(frozen=True)
class Screened:
    reason: np.ndarray  # (N,) int8: OK or 1 + index into REASONS
    epoch: np.ndarray  # (N,) int32: time-base epoch of each frame (a big backwards jump starts a new one)
    state: ScreenState

    def counts(self) -> dict[str, int]:
        c = np.bincount(self.reason, minlength=len(REASONS) + 1)
        return {r: int(c[i + 1]) for i, r in enumerate(REASONS)}

    @property
    def accepted(self) -> np.ndarray:
        return self.reason == OK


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


def screen_frames(frames: FrameBatch, plan: DecodePlan, backjump: float, state: ScreenState | None = None) -> Screened:
    """Classify every frame: accepted, or rejected for the first reason that applies.

    out_of_order: earlier than the latest accepted frame. A jump back of more than
    `backjump` seconds is not an error but a new time base: it starts a new epoch
    (and so a new segment), and the frame is accepted.
    """
    state = state or ScreenState()
    n = len(frames)
    reason = np.zeros(n, np.int8)
    code = {r: i + 1 for i, r in enumerate(REASONS)}
    reason[frames.is_error] = code["error_frame"]
    reason[(reason == 0) & frames.is_remote] = code["remote_frame"]
    lut_ids, lut_len = plan.lut()
    mcode = plan.codes(frames.arbitration_id)
    known = mcode >= 0
    pos = np.maximum(mcode, 0)
    reason[(reason == 0) & ~known] = code["unknown_id"]
    reason[(reason == 0) & (frames.length != lut_len[pos])] = code["wrong_length"]

    # ordering over the frames still in, epoch by epoch
    cand = np.flatnonzero(reason == 0)
    ooo, cand_epoch, run_max, cur_epoch = order_screen(frames.timestamp[cand], backjump, state.running_max, state.epoch)
    reason[cand[ooo]] = code["out_of_order"]
    epoch = np.full(n, state.epoch, np.int32)
    epoch[cand] = cand_epoch
    # frames rejected before ordering take the epoch of the frame before them
    if n:
        idx = np.full(n, -1, np.int64)
        idx[cand] = cand
        np.maximum.accumulate(idx, out=idx)
        epoch = np.where(idx >= 0, epoch[np.maximum(idx, 0)], state.epoch).astype(np.int32)

    # duplicates: same id, timestamp and payload as the previous accepted frame of that id
    last = dict(state.last_by_id)
    cand = np.flatnonzero(reason == 0)
    if len(cand):
        # group by a small per-message code: numpy's stable sort is a radix sort for 8/16-bit ints
        ccode = pos[cand].astype(np.uint8 if len(lut_ids) <= 256 else np.uint16)
        order = cand[np.argsort(ccode, kind="stable")]
        sid, st = frames.arbitration_id[order], frames.timestamp[order]
        words = _words(frames.data)[order]  # payload as 64-bit words: one compare per 8 bytes
        same_prev = np.zeros(len(order), bool)
        same_prev[1:] = (sid[1:] == sid[:-1]) & (st[1:] == st[:-1]) & np.all(words[1:] == words[:-1], axis=1)
        first = np.ones(len(order), bool)
        first[1:] = sid[1:] != sid[:-1]
        for k in np.flatnonzero(first):
            prev = last.get(int(sid[k]))
            if prev is not None and prev[0] == st[k] and prev[1] == frames.data[order[k]].tobytes():
                same_prev[k] = True
        reason[order[same_prev]] = code["duplicate"]
        lastk = np.ones(len(order), bool)
        lastk[:-1] = sid[1:] != sid[:-1]
        for k in np.flatnonzero(lastk):
            last[int(sid[k])] = (float(st[k]), frames.data[order[k]].tobytes())
    return Screened(reason, epoch, ScreenState(run_max, cur_epoch, last))


# --------------------------------------------------------------------------- decoding


@dataclass(frozen=True)
class MessageSamples:
    """Decoded signals of one message: one sample per accepted frame of its ID."""

    rows: np.ndarray  # (M,) int64 index of each frame in the batch
    t: np.ndarray  # (M,) float64
    signals: Mapping[str, np.ndarray]  # name -> (M,) float64 physical value; NaN where a mux hides it


def _words(data: np.ndarray) -> np.ndarray:
    """(N, W) uint8 -> (N, ceil(W/8)) uint64 (zero-padded)."""
    w = -(-data.shape[1] // 8) * 8
    if w != data.shape[1]:
        data = np.pad(data, ((0, 0), (0, w - data.shape[1])))
    return np.ascontiguousarray(data).view(np.uint64)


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
    return val * s.scale + s.offset


def decode_frames(frames: FrameBatch, plan: DecodePlan, accepted: np.ndarray | None = None) -> dict[str, MessageSamples]:
    """Physical values of the planned signals, per message, for the accepted frames of `frames`."""
    n = len(frames)
    rows_all = np.flatnonzero(accepted) if accepted is not None else np.arange(n)
    out: dict[str, MessageSamples] = {}
    if not len(rows_all):
        for mp in plan.by_id.values():
            if mp.signals:
                out[mp.name] = MessageSamples(np.zeros(0, np.int64), np.zeros(0), {s.name: np.zeros(0) for s in mp.signals})
        return out
    lut_ids, _ = plan.lut()
    code = plan.codes(frames.arbitration_id[rows_all])
    for k, fid in enumerate(lut_ids):
        mp = plan.by_id[int(fid)]
        if not mp.signals:
            continue
        rows = rows_all[code == k]  # screening left only known IDs: code k <=> this message
        if mp.length <= 8:
            # classic CAN: the payload is one 64-bit word; every signal is a shift and a mask
            le = np.ascontiguousarray(frames.data[rows, :8]).view("<u8")[:, 0]
            cache = {(0, True): le, (0, False): le.byteswap()}
            data = None
        else:
            data = np.pad(frames.data[rows], ((0, 0), (0, 8)))  # spare bytes so every 8-byte window exists
            cache = {}
        raws: dict[str, np.ndarray] = {}
        visible: dict[str, np.ndarray] = {}
        sigs: dict[str, np.ndarray] = {}
        for s in mp.signals:
            raw = _raw(data, s, cache) if len(rows) else np.zeros(0, np.uint64)
            raws[s.name] = raw
            vis = np.ones(len(rows), bool)
            if s.mux_selector is not None:
                vis = visible[s.mux_selector] & np.isin(raws[s.mux_selector], np.asarray(s.mux_ids, np.uint64))
            visible[s.name] = vis
            val = _physical(raw, s)
            sigs[s.name] = np.where(vis, val, np.nan) if s.mux_selector is not None else val
        out[mp.name] = MessageSamples(rows, frames.timestamp[rows], sigs)
    return out
