"""Decoding a batch: `decode_frames` -> `MessageSamples` per message, vectorised over a `FrameBatch`.

Decoding groups frames by message and extracts every signal's bits for all frames of that
message at once with numpy; the result equals cantools' `decode_message(..., decode_choices=False)`
frame for frame (tests check this).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.decode.plan import DecodePlan
from pipeline.decode.signals import physical_values, raw_values, word_cache
from pipeline.readers.frames import FrameBatch

FEW_MESSAGES = 16  # up to this many messages decoded: their frames picked out message by message, not by one sort


@dataclass(frozen=True)
class MessageSamples:
    """Decoded signals of one message (or table source): one sample per accepted frame (row)."""

    rows: np.ndarray  # (M,) int64 index of each frame in the batch
    t: np.ndarray  # (M,) float64
    signals: Mapping[str, np.ndarray]  # name -> (M,) float64 physical value; NaN where a mux hides it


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
    codes = code if code is not None else plan.codes(frames.arbitration_id, frames.is_extended)
    wanted = [k for k, mp in enumerate(plan.messages) if mp.signals]
    if len(wanted) <= FEW_MESSAGES:  # one pass over the frames per message beats sorting them all (and keeps arrival order)
        ok = accepted if accepted is not None else np.ones(n, bool)
        groups = {k: np.flatnonzero(ok & (codes == k)) for k in wanted}
    else:
        mcode = codes[rows_all]
        if len(plan.messages) < 255:  # as 8-bit keys (unknown -1 last), numpy's stable sort is a radix sort: the same order, faster
            mcode = np.where(mcode < 0, 255, mcode).astype(np.uint8)
        order = np.argsort(mcode, kind="stable")
        bounds = np.searchsorted(mcode[order], np.arange(len(plan.messages) + 1))
        groups = {k: rows_all[order[bounds[k] : bounds[k + 1]]] for k in wanted}  # in arrival order (stable sort)
    for k in wanted:
        mp = plan.messages[k]
        rows = groups[k]
        if not len(rows):
            out[mp.name] = empty[mp.name]
            continue
        if mp.length <= 8:
            # classic CAN: the payload is one 64-bit word; every signal is a shift and a mask
            cache = word_cache(np.take(frames.data, rows, axis=0))  # (take: a tenth of the time of 2-D fancy indexing)
            data = None
        else:
            data = np.pad(np.take(frames.data, rows, axis=0)[:, : mp.length], ((0, 0), (0, 8)))  # spare bytes so every 8-byte window exists
            cache = {}
        raws: dict[str, np.ndarray] = {}
        visible: dict[str, np.ndarray] = {}
        sigs: dict[str, np.ndarray] = {}
        for s in mp.signals:
            raw = raw_values(data, s, cache)
            raws[s.name] = raw
            vis = np.ones(len(rows), bool)
            if s.mux_selector is not None:
                vis = visible[s.mux_selector] & np.isin(raws[s.mux_selector], np.asarray(s.mux_ids, np.uint64))
            visible[s.name] = vis
            val = physical_values(raw, s)
            sigs[s.name] = np.where(vis, val, np.nan) if s.mux_selector is not None else val
        out[mp.name] = MessageSamples(rows, frames.timestamp[rows], sigs)
    return out
