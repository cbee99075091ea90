"""Frame screening against a `DecodePlan`: every frame accepted or rejected for the first reason that applies.

The reasons (`REASONS`, in the order they are checked) are counted in the stage's report;
`screen_frames` works on any batch (a whole log, a chunk, what a streaming listener just
received) given the previous `ScreenState`; `FrameScreen` feeds it so that its answer does not
depend on the chunking (it holds back the frames at the latest time, see below).

One time, one value. Frames of one message at one time (in one time base) with one payload are
one frame sent twice: the first is kept, the others are `duplicate`. With two or more payloads
the log says two things at once and nothing tells which is true, so every frame of that message
at that time is `conflicting_duplicate`: keeping the first or the last would be a guess.
Whether a frame at the latest time has a twin is only known once a later time arrives, so
`FrameScreen` holds those frames back until then (one frame period in a stream).

Plausibility. A frame is decoded whole or not at all: one whose signal (one the profile reads)
is named not available by the DBC's value table (`pipeline.decode.plan.NOT_AVAILABLE`, e.g.
255 = "SNA") is `not_available`, one whose signal lies outside its DBC range (more than half a
raw step) is `out_of_range`. The frame, not the signal, because the frame count must add up
(frames_read == decoded + rejected) and because an ECU that sends one signal as not available
or impossible is not to be trusted with the rest of that frame; the gridder bridges the lost
sample as it bridges a bad checksum. The first signal that fails names the reason
(`Screened.by_signal` counts per signal). A profile widens or drops a signal's check
(`messages.<m>.signals.<s>: {range: [lo, hi]}` or `{check: false}`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.decode.checksums import CHECKSUMS, counter_skips
from pipeline.decode.plan import DecodePlan, MessagePlan
from pipeline.decode.signals import payload_words, physical_values, raw_values, word_cache
from pipeline.readers.frames import FrameBatch, concat, empty_batch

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
    "duplicate",  # same message, time and payload as a frame kept
    "conflicting_duplicate",  # same message and time as another frame, different payload: every frame of that time
    "bad_checksum",
    "counter_skip",
    "not_available",  # a signal the profile reads holds a raw value its DBC value table names not available / invalid
    "out_of_range",  # a signal the profile reads lies outside its DBC [minimum|maximum] (or the profile's range)
)
WARNINGS: tuple[str, ...] = ("long_payload",)  # counted, frame decoded
assert len(REASONS) + len(WARNINGS) <= 64  # Screened.by_message packs a reason into 6 bits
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
    signal: np.ndarray | None = None  # (N,) int16: not_available / out_of_range frames: the failing signal's index in its message, else -1

    def counts(self) -> dict[str, int]:
        c = np.bincount(self.reason, minlength=len(REASONS) + 1)
        return {r: int(c[i + 1]) for i, r in enumerate(REASONS)}

    def warnings(self) -> dict[str, int]:
        return {"long_payload": int(self.long_payload.sum())}

    @property
    def accepted(self) -> np.ndarray:
        return self.reason == OK

    def by_signal(self, plan: DecodePlan) -> dict[str, dict[str, int]]:
        """Plausibility rejects per Message.Signal x reason (the signal that failed first)."""
        out: dict[str, dict[str, int]] = {}
        if self.signal is None:
            return out
        bad = np.flatnonzero(self.signal >= 0)
        if not len(bad):
            return out
        key = np.stack([self.code[bad].astype(np.int64), self.signal[bad].astype(np.int64), self.reason[bad].astype(np.int64) - 1], axis=1)
        uniq, counts = np.unique(key, axis=0, return_counts=True)
        for (c, k, r), n in zip(uniq.tolist(), counts.tolist()):
            mp = plan.messages[c]
            out.setdefault(f"{mp.name}.{mp.signals[k].name}", {})[REASONS[r]] = n
        return out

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
        # one int64 per (kind, ident, ext, reason), ordered as the tuples are (kind < 4, ident < 2^32, ext < 2, reason < 64):
        # a sort of one column, not np.unique(axis=0)'s of rows (10x the time for the 40% of a production drive rejected)
        key = ((kind << 32 | ident) << 1 | ext) << 6 | reason
        # the DBC's messages (kind 0, the usual rejects: other bus, transmitted) counted into a dense table by
        # (code, reason), only the unknown IDs and error frames sorted: the same keys in the same order
        known = kind == 0
        dense = np.bincount(key[known], minlength=len(plan.messages) << 7)
        uniq_known = np.flatnonzero(dense)
        uniq_rest, counts_rest = np.unique(key[~known], return_counts=True)
        uniq = np.concatenate((uniq_known, uniq_rest))
        counts = np.concatenate((dense[uniq_known], counts_rest))
        rows = np.stack([uniq >> 39, (uniq >> 7) & 0xFFFFFFFF, (uniq >> 6) & 1, uniq & 63], axis=1)
        for (kd, i, e, r), n in zip(rows.tolist(), counts.tolist()):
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
    if len(t) and backjump >= 0 and t[0] >= running_max and bool((t[1:] >= t[:-1]).all()):
        # in time order (the usual log): nothing out of order and no jump back; the running maximum's
        # accumulate below costs ten times this comparison
        return ooo, ep, max(running_max, float(t[-1])), epoch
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
    return allowed.ravel()[np.maximum(code, 0) * len(values) + frames.channel]  # (one gather: a third of 2-D indexing's time)


Before = tuple[np.ndarray, np.ndarray, np.ndarray]  # (reason, message code, DBC length) of each frame: `_before_order`


def _before_order(frames: FrameBatch, plan: DecodePlan) -> Before:
    """The checks that need no state: (reason, message code, DBC length of each frame's message)."""
    n = len(frames)
    reason = np.zeros(n, np.int8)
    reason[bad_timestamps(frames.timestamp)] = CODE["bad_timestamp"]
    reason[(reason == 0) & frames.is_error] = CODE["error_frame"]
    reason[(reason == 0) & frames.is_remote] = CODE["remote_frame"]
    code = plan.codes(frames.arbitration_id, frames.is_extended)
    reason[(reason == 0) & (code < 0)] = CODE["unknown_id"]
    pos = np.maximum(code, 0)
    if any(mp.channels is not None for mp in plan.messages):
        reason[(reason == 0) & ~_channel_ok(plan, code, frames)] = CODE["other_bus"]
    counts_tx = np.array([mp.transmitted for mp in plan.messages], bool)
    if len(counts_tx):
        reason[(reason == 0) & ~frames.is_rx & ~counts_tx[pos]] = CODE["transmitted"]
    lengths = plan.lengths()
    dbc_len = lengths[pos] if len(lengths) else np.zeros(n, np.int16)
    reason[(reason == 0) & (frames.length < dbc_len)] = CODE["wrong_length"]
    return reason, code, dbc_len


def final_prefix(frames: FrameBatch, plan: DecodePlan, backjump: float, state: ScreenState | None = None, pre: Before | None = None) -> int:
    """How many leading frames of `frames` screening can classify for good now.

    The frames from the first one at the latest time (of the last time base) on may still get
    a twin at that time in the next batch (`conflicting_duplicate` rejects both), so they wait;
    a later time, or a new time base, settles them. Frames before it cannot: a frame of their
    time arriving later is out of order. `pre`: `_before_order` of `frames`, when the caller has it.
    """
    state = state or ScreenState()
    reason, _, _ = pre if pre is not None else _before_order(frames, plan)
    cand = np.flatnonzero(reason == 0)
    if not len(cand):
        return len(frames)
    t = frames.timestamp[cand]
    _, ep, run_max, last_epoch = order_screen(t, backjump, state.running_max, state.epoch)
    at_latest = np.flatnonzero((ep == last_epoch) & (t == run_max))
    return int(cand[at_latest[0]]) if len(at_latest) else len(frames)


def screen_frames(frames: FrameBatch, plan: DecodePlan, backjump: float, state: ScreenState | None = None, pre: Before | None = None) -> Screened:
    """Classify every frame: accepted, or rejected for the first reason of `REASONS` that applies.

    out_of_order: earlier than the latest accepted frame. A jump back of more than
    `backjump` seconds is not an error but a new time base: it starts a new epoch
    (and so a new segment), and the frame is accepted. Raises `BusConflict` for a
    message with no bus named that arrives on two channels.

    Frames of one message at one time are judged together only within one batch: a
    twin in the next batch is rejected, but the frame kept here stays kept. `FrameScreen`
    cuts batches so that never happens.
    """
    state = state or ScreenState()
    n = len(frames)
    reason, code, dbc_len = (a.copy() for a in pre) if pre is not None else _before_order(frames, plan)
    pos = np.maximum(code, 0)
    channels_seen = dict(state.channels_seen)
    _check_one_channel(plan, code, frames.channel, list(frames.channels), reason == 0, channels_seen)

    # ordering over the frames still in, epoch by epoch
    cand = np.flatnonzero(reason == 0)
    ooo, cand_epoch, run_max, cur_epoch = order_screen(frames.timestamp[cand], backjump, state.running_max, state.epoch)
    reason[cand[ooo]] = CODE["out_of_order"]
    epoch = np.full(n, state.epoch, np.int32)
    # frames rejected before ordering take the epoch of the frame before them (epochs only grow: when the last
    # candidate is still in the batch's first time base, so is every frame)
    if n and len(cand) and cand_epoch[-1] != state.epoch:
        epoch[cand] = cand_epoch
        idx = np.full(n, -1, np.int64)
        idx[cand] = cand
        np.maximum.accumulate(idx, out=idx)
        epoch = np.where(idx >= 0, epoch[np.maximum(idx, 0)], state.epoch).astype(np.int32)

    last = dict(state.last_by_id)
    counters: dict[int, int | None] = dict(state.counters)
    signal = np.full(n, -1, np.int16)
    cand = np.flatnonzero(reason == 0)
    if len(cand):
        # group by message code: numpy's stable sort is a radix sort for 8/16-bit ints
        ccode = pos[cand].astype(np.uint8 if len(plan.messages) <= 256 else np.uint16)
        order = cand[np.argsort(ccode, kind="stable")]
        sid, st, sep = pos[order], frames.timestamp[order], epoch[order]
        first = np.ones(len(order), bool)
        first[1:] = sid[1:] != sid[:-1]
        lastk = np.ones(len(order), bool)
        lastk[:-1] = sid[1:] != sid[:-1]
        prev_last = {int(sid[k]): last.get(int(sid[k])) for k in np.flatnonzero(first)}
        for k in np.flatnonzero(lastk):
            last[int(sid[k])] = (float(st[k]), frames.data[order[k]].tobytes())
        dup, conflict = _same_time(sid, st, sep, np.take(payload_words(frames.data), order, axis=0))
        for k in np.flatnonzero(first):  # the last frame of the batch before (a caller that does not use FrameScreen)
            prev = prev_last[int(sid[k])]
            if prev is not None and prev[0] == st[k] and not conflict[k]:
                if prev[1] == frames.data[order[k]].tobytes():
                    dup[k] = True
                else:
                    conflict[k] = True
        reason[order[dup]] = CODE["duplicate"]
        reason[order[conflict]] = CODE["conflicting_duplicate"]
        # checksums, counters and plausibility, per message, in arrival (= time) order
        bounds = np.flatnonzero(first).tolist() + [len(order)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            mp = plan.messages[int(sid[a])]
            if mp.checksum is None and mp.counter is None and not any(sp.checked for sp in mp.signals):
                continue
            rows = order[a:b][reason[order[a:b]] == 0]  # arrival order within the message (stable sort)
            if not len(rows):
                continue
            data = np.take(frames.data, rows, axis=0)[:, : mp.length]  # (take: a tenth of the time of 2-D fancy indexing)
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
            live = reason[rows] == 0
            if live.any():
                why, which = implausible(data if live.all() else np.take(data, np.flatnonzero(live), axis=0), mp)
                r = rows[live][why > 0]
                reason[r], signal[r] = why[why > 0], which[why > 0]
    long_payload = (reason == OK) & (frames.length > dbc_len)
    return Screened(reason, epoch, ScreenState(run_max, cur_epoch, last, counters, channels_seen), code, long_payload, signal)


def _same_time(sid: np.ndarray, t: np.ndarray, ep: np.ndarray, words: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames sorted by message (arrival order within) -> (duplicate, conflicting_duplicate) masks.

    A run of frames of one message at one time and epoch: one payload, all but the first are
    duplicates; two or more payloads, all of them conflict.
    """
    m = len(sid)
    dup = np.zeros(m, bool)
    conflict = np.zeros(m, bool)
    if m < 2:
        return dup, conflict
    same_time = (sid[1:] == sid[:-1]) & (t[1:] == t[:-1]) & (ep[1:] == ep[:-1])
    if not same_time.any():
        return dup, conflict
    start = np.concatenate(([True], ~same_time))
    run = np.cumsum(start) - 1  # run id of each frame
    size = np.bincount(run)
    in_run = size[run] > 1
    if not in_run.any():
        return dup, conflict
    # a run conflicts if any frame's payload differs from its run's first frame
    head = np.flatnonzero(start)[run]
    differs = np.any(words != words[head], axis=1)
    bad_run = np.bincount(run, weights=differs, minlength=len(size)) > 0
    conflict = in_run & bad_run[run]
    dup = in_run & ~bad_run[run] & ~start
    return dup, conflict


def implausible(data: np.ndarray, mp: MessagePlan) -> tuple[np.ndarray, np.ndarray]:
    """Plausibility of frames of one message (payloads of its DBC length) -> (reason code or OK, failing signal index or -1).

    Only the planned signals (those the profile reads) are checked, each where its multiplexer shows it.
    A value within half a raw step of a bound is the bound rounded, not out of range.
    """
    n = len(data)
    why = np.zeros(n, np.int8)
    which = np.full(n, -1, np.int16)
    if not n or not any(sp.checked for sp in mp.signals):
        return why, which
    if mp.length <= 8:
        cache, padded = word_cache(data), None
    else:
        cache, padded = {}, np.pad(data, ((0, 0), (0, 8)))
    raws: dict[str, np.ndarray] = {}
    visible: dict[str, np.ndarray | None] = {}  # None: in every frame (no multiplexer)
    for k, sp in enumerate(mp.signals):
        raw = raw_values(padded, sp, cache)
        raws[sp.name] = raw
        vis: np.ndarray | None = None
        if sp.mux_selector is not None:
            shown = np.isin(raws[sp.mux_selector], np.asarray(sp.mux_ids, np.uint64))
            sel = visible[sp.mux_selector]
            vis = shown if sel is None else sel & shown
        visible[sp.name] = vis
        if not sp.checked:
            continue
        na = np.isin(raw, np.asarray(sp.not_available, np.uint64)) if sp.not_available else None
        out = None
        if sp.minimum is not None or sp.maximum is not None:
            val = physical_values(raw, sp)
            tol = 0.5 * abs(sp.scale) if not sp.is_float else 0.0
            with np.errstate(invalid="ignore"):  # NaN (a float signal) is no range violation: the sample is dropped as non-finite later
                lo = val < sp.minimum - tol - 1e-9 * max(1.0, abs(sp.minimum)) if sp.minimum is not None else None
                hi = val > sp.maximum + tol + 1e-9 * max(1.0, abs(sp.maximum)) if sp.maximum is not None else None
            out = lo if hi is None else hi if lo is None else lo | hi
        if (na is None or not na.any()) and (out is None or not out.any()):
            continue  # every value of the signal plausible (the usual case): nothing to mark
        open_ = (why == 0) if vis is None else vis & (why == 0)
        if na is not None:
            na &= open_
            why[na], which[na] = CODE["not_available"], k
            open_ &= ~na
        if out is not None:
            oor = open_ & out
            why[oor], which[oor] = CODE["out_of_range"], k
    return why, which


class FrameScreen:
    """`screen_frames` over batches in arrival order, cut so that the answer does not depend on the cuts.

    `push` returns the frames classified for good (held-back frames of the batch before first)
    and their `Screened`; the frames at the latest time wait for a later one (`final_prefix`),
    `finish` classifies what still waits. Raises `StuckClock` when more than `max_held`
    frames wait at one time: a clock that does not advance (memory stays bounded).
    """

    def __init__(self, plan: DecodePlan, backjump: float, max_held: int = 100_000) -> None:
        self.plan, self.backjump, self.max_held = plan, float(backjump), int(max_held)
        self.state: ScreenState | None = None
        self._held: FrameBatch | None = None

    @property
    def held(self) -> int:
        return 0 if self._held is None else len(self._held)

    def push(self, frames: FrameBatch) -> tuple[FrameBatch, Screened]:
        batch = frames if self._held is None or not len(self._held) else concat([self._held, frames])
        pre = _before_order(batch, self.plan)  # stateless per frame: computed once, the prefix's part reused below
        k = final_prefix(batch, self.plan, self.backjump, self.state, pre)
        if len(batch) - k > self.max_held:
            t = float(batch.timestamp[k])
            raise StuckClock(f"{len(batch) - k} frames in a row carry the same time {t:g} s: the log's timestamps do not advance")
        self._held = batch.take(slice(k, len(batch)))
        return self._screen(batch.take(slice(0, k)), (pre[0][:k], pre[1][:k], pre[2][:k]))

    def finish(self) -> tuple[FrameBatch, Screened]:
        batch = self._held if self._held is not None else empty_batch()
        self._held = None
        return self._screen(batch)

    def run(self, batches: Iterable[FrameBatch]) -> Iterator[tuple[FrameBatch, Screened]]:
        """Every batch pushed, then `finish`: each frame comes out once, classified for good."""
        for b in batches:
            yield self.push(b)
        yield self.finish()

    def _screen(self, batch: FrameBatch, pre: Before | None = None) -> tuple[FrameBatch, Screened]:
        scr = screen_frames(batch, self.plan, self.backjump, self.state, pre)
        self.state = scr.state
        return batch, scr


class StuckClock(ValueError):
    """Frames that never reach a later time (every timestamp equal): the log has no usable clock."""


def _check_one_channel(plan: DecodePlan, code: np.ndarray, ch_code: np.ndarray, ch_values: list[Any], live: np.ndarray, seen: dict) -> None:
    """A message without a bus must come from one channel; the first is remembered in `seen` (carried across chunks)."""
    nv = len(ch_values)
    if not live.any():
        return
    key = np.flatnonzero(np.bincount(code[live].astype(np.int64) * nv + ch_code[live]))  # the sorted distinct keys (small ints)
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
