"""Frame screening against a `DecodePlan`: every frame accepted or rejected for the first reason that applies.

The reasons (`REASONS`, in the order they are checked) are counted in the stage's report;
`screen_frames` works on any batch (a whole log, a chunk, what a streaming listener just
received) given the previous `ScreenState`, and its answer does not depend on the chunking.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.decode.checksums import CHECKSUMS, counter_skips
from pipeline.decode.plan import DecodePlan
from pipeline.decode.signals import payload_words, raw_values, word_cache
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
class ScreenState:
    """What screening carries from one batch to the next (chunked reads, streaming)."""

    running_max: float = -np.inf  # latest accepted timestamp of the current epoch
    epoch: int = 0
    last_by_id: Mapping[int, tuple[float, bytes]] = field(default_factory=dict)  # message code -> last accepted (t, payload)
    counters: Mapping[int, int | None] = field(default_factory=dict)  # message code -> last counter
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
    counters: dict[int, int | None] = dict(state.counters)
    cand = np.flatnonzero(reason == 0)
    if len(cand):
        # group by message code: numpy's stable sort is a radix sort for 8/16-bit ints
        ccode = pos[cand].astype(np.uint8 if len(plan.messages) <= 256 else np.uint16)
        order = cand[np.argsort(ccode, kind="stable")]
        sid, st = pos[order], frames.timestamp[order]
        # duplicates: same message, timestamp and payload as the previous accepted frame of that message
        words = payload_words(frames.data)[order]  # payload as 64-bit words: one compare per 8 bytes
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
                cnt = raw_values(None, mp.counter, word_cache(data)) if mp.length <= 8 else raw_values(np.pad(data, ((0, 0), (0, 8))), mp.counter, {})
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
