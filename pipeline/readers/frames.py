"""A batch of CAN frames as flat arrays: what decoding works on.

Readers turn python-can `Message` objects into one `FrameBatch`; a streaming
listener can build one per received chunk the same way (`from_messages`), so
screening and decoding are the same pure functions offline and online.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrameBatch:
    """N frames in arrival order.

    data is (N, W) uint8, zero-padded to W >= 8 bytes; `length` holds each frame's
    real payload length in bytes (python-can's `len(msg.data)`, or `dlc` for remote frames).
    """

    timestamp: np.ndarray  # (N,) float64 [s], absolute as python-can reports it
    arbitration_id: np.ndarray  # (N,) uint32
    length: np.ndarray  # (N,) int16, payload bytes
    data: np.ndarray  # (N, W) uint8
    is_extended: np.ndarray  # (N,) bool
    is_error: np.ndarray  # (N,) bool
    is_remote: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return int(self.timestamp.shape[0])

    def take(self, index: np.ndarray) -> FrameBatch:
        """The frames at `index` (an integer or boolean index)."""
        return FrameBatch(
            self.timestamp[index],
            self.arbitration_id[index],
            self.length[index],
            self.data[index],
            self.is_extended[index],
            self.is_error[index],
            self.is_remote[index],
        )


def empty_batch(width: int = 8) -> FrameBatch:
    return FrameBatch(
        np.zeros(0, np.float64),
        np.zeros(0, np.uint32),
        np.zeros(0, np.int16),
        np.zeros((0, width), np.uint8),
        np.zeros(0, bool),
        np.zeros(0, bool),
        np.zeros(0, bool),
    )


def from_messages(messages: Iterable) -> FrameBatch:
    """Collect python-can `Message` objects (any iterable, e.g. a LogReader) into a batch.

    One pass with plain list appends: the per-message cost here is what bounds
    ingest throughput, so it touches each attribute exactly once.
    """
    ts: list[float] = []
    ids: list[int] = []
    lens: list[int] = []
    payloads: list[bytes] = []
    ext: list[bool] = []
    err: list[bool] = []
    rtr: list[bool] = []
    for m in messages:
        ts.append(m.timestamp)
        ids.append(m.arbitration_id)
        d = bytes(m.data) if m.data is not None else b""
        payloads.append(d)
        rem = m.is_remote_frame
        lens.append(m.dlc if rem else len(d))
        ext.append(m.is_extended_id)
        err.append(m.is_error_frame)
        rtr.append(rem)
    return from_lists(ts, ids, lens, payloads, ext, err, rtr)


def from_lists(
    ts: list[float],
    ids: list[int],
    lens: list[int],
    payloads: list[bytes],
    ext: list[bool],
    err: list[bool],
    rtr: list[bool],
) -> FrameBatch:
    n = len(ts)
    if n == 0:
        return empty_batch()
    width = max(8, max(len(p) for p in payloads))
    if all(len(p) == width for p in payloads):
        data = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(n, width).copy()
    else:
        data = np.frombuffer(b"".join(p.ljust(width, b"\0") for p in payloads), dtype=np.uint8).reshape(n, width).copy()
    return FrameBatch(
        np.asarray(ts, dtype=np.float64),
        np.asarray(ids, dtype=np.uint32),
        np.asarray(lens, dtype=np.int16),
        data,
        np.asarray(ext, dtype=bool),
        np.asarray(err, dtype=bool),
        np.asarray(rtr, dtype=bool),
    )


def concat(batches: list[FrameBatch]) -> FrameBatch:
    """Join batches in order (payload widths are padded to the widest)."""
    batches = [b for b in batches if len(b)]
    if not batches:
        return empty_batch()
    width = max(b.data.shape[1] for b in batches)
    data = np.concatenate([np.pad(b.data, ((0, 0), (0, width - b.data.shape[1]))) for b in batches])
    return FrameBatch(
        np.concatenate([b.timestamp for b in batches]),
        np.concatenate([b.arbitration_id for b in batches]),
        np.concatenate([b.length for b in batches]),
        data,
        np.concatenate([b.is_extended for b in batches]),
        np.concatenate([b.is_error for b in batches]),
        np.concatenate([b.is_remote for b in batches]),
    )
