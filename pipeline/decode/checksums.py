"""Checksum and rolling-counter algorithms a vehicle profile can name per message (docs/contracts.md).

Each checksum is a vectorised function over a batch of frames of one message:
the payload bytes (the DBC length of them), the arbitration IDs, the extended
flags, and the index of the checksum's own byte (which the sum or CRC leaves
out). It returns the expected checksum byte of every frame; screening compares
it with the byte in the frame and rejects a mismatch as `bad_checksum`.

A checksum signal must be 8 bits long and byte aligned (checked against the DBC).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def _crc8_table(poly: int) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


_J1850 = _crc8_table(0x1D)


def _others(data: np.ndarray, byte: int) -> np.ndarray:
    return np.delete(data, byte, axis=1)


def crc8_sae_j1850(data: np.ndarray, frame_id: np.ndarray, extended: np.ndarray, byte: int) -> np.ndarray:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the payload bytes other than `byte`."""
    crc = np.full(data.shape[0], 0xFF, dtype=np.uint8)
    for col in _others(data, byte).T:
        crc = _J1850[crc ^ col]
    return crc ^ np.uint8(0xFF)


def additive_id_len(data: np.ndarray, frame_id: np.ndarray, extended: np.ndarray, byte: int) -> np.ndarray:
    """(ID bytes + payload length + payload bytes other than `byte`) mod 256.

    The ID's bytes: 2 for a standard ID (id >> 8, id & 0xFF), 4 for an extended one.
    The length is the DBC length of the message (the bytes summed plus the checksum's).
    """
    fid = frame_id.astype(np.uint64)
    id_sum = (fid & 0xFF) + ((fid >> np.uint64(8)) & 0xFF)
    id_sum = id_sum + np.where(extended, ((fid >> np.uint64(16)) & 0xFF) + ((fid >> np.uint64(24)) & 0xFF), 0).astype(np.uint64)
    total = id_sum + np.uint64(data.shape[1]) + _others(data, byte).astype(np.uint64).sum(axis=1)
    return (total & np.uint64(0xFF)).astype(np.uint8)


@dataclass(frozen=True)
class ChecksumAlgorithm:
    fn: Callable[[np.ndarray, np.ndarray, np.ndarray, int], np.ndarray]
    doc: str


CHECKSUMS: dict[str, ChecksumAlgorithm] = {
    "crc8_sae_j1850": ChecksumAlgorithm(crc8_sae_j1850, "CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF) over every other payload byte"),
    "additive_id_len": ChecksumAlgorithm(additive_id_len, "(ID bytes + length + every other payload byte) mod 256"),
}


def counter_skips(counter: np.ndarray, bits: int, last: int | None) -> tuple[np.ndarray, int | None]:
    """Rolling-counter continuity of one message's frames in time order -> (skip mask, last counter).

    A frame whose counter is not (previous + 1) mod 2**bits is a skip (a lost, repeated
    or stale frame). The previous is the counter of the frame before, skipped or not,
    so one lost frame costs one reject, not every frame after it. `last` carries the
    previous chunk's last counter (None: the first frame is accepted).
    """
    c = np.asarray(counter, dtype=np.int64)
    if not len(c):
        return np.zeros(0, bool), last
    prev = np.concatenate(([last if last is not None else -1], c[:-1]))
    skip = c != (prev + 1) % (1 << bits)
    if last is None:
        skip[0] = False
    return skip, int(c[-1])
