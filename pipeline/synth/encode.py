"""Vectorised DBC encoding: physical signal arrays -> CAN payloads, driven by a cantools Message.

Packing one frame at a time with cantools costs ~20 microseconds; a synthetic
drive has millions of frames, so the bit packing here works on whole columns:
raw integers are shifted into one little-endian and one big-endian 64-bit
accumulator per frame and the two byte views are OR-ed. Tests check the bytes
against `cantools` `encode_message` and `decode_message`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cantools.database.can import Message, Signal

# CRC8 SAE J1850: poly 0x1D, init 0xFF, final XOR 0xFF.
_CRC_POLY = 0x1D


def _crc_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ _CRC_POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


_CRC_TABLE = _crc_table()


def crc8_j1850(data: np.ndarray) -> np.ndarray:
    """CRC8 (SAE J1850) of each row of a (n, k) uint8 array."""
    crc = np.full(data.shape[0], 0xFF, dtype=np.uint8)
    for j in range(data.shape[1]):
        crc = _CRC_TABLE[crc ^ data[:, j]]
    return crc ^ np.uint8(0xFF)


def additive_id_len(frame_id: int, data: np.ndarray) -> np.ndarray:
    """The additive checksum several OEM DBCs use (opendbc's Toyota checksum) of each row of a (n, k)
    uint8 array, the payload without its checksum byte: (sum of the ID's bytes + the frame's payload
    length k + 1 + sum of the k bytes) mod 256. Leading zero bytes of the ID add nothing, so a
    standard and an extended ID of the same number give the same sum."""
    base = sum(frame_id.to_bytes(4, "big")) + data.shape[1] + 1
    return ((base + data.astype(np.int64).sum(axis=1)) % 256).astype(np.uint8)


CHECKSUMS = ("crc8_sae_j1850", "additive_id_len")


def raw_values(signal: Signal, phys: np.ndarray) -> np.ndarray:
    """Physical values -> raw integers (rounded half-to-even as cantools does), saturated at the DBC range."""
    phys = np.asarray(phys, dtype=np.float64)
    lo = signal.minimum if signal.minimum is not None else -np.inf
    hi = signal.maximum if signal.maximum is not None else np.inf
    raw = np.rint((np.clip(phys, lo, hi) - signal.offset) / signal.scale)
    bits = signal.length
    rmin, rmax = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signal.is_signed else (0, 2**bits - 1)
    return np.clip(raw, rmin, rmax).astype(np.int64)


def encode(message: Message, values: dict[str, np.ndarray], n: int | None = None, checksum: str = "crc8_sae_j1850") -> np.ndarray:
    """(n, message.length) uint8 payloads for `values` (signal name -> array or scalar).

    Signals missing from `values` encode as raw 0. A signal named like the message's
    checksum (ending in `_Checksum`, one byte) is filled in last over the payload's
    other bytes, in order, with `checksum` (one of `CHECKSUMS`: CRC8 SAE J1850, or
    the additive ID + length + payload sum), so callers pass counters but never checksums.
    """
    if checksum not in CHECKSUMS:
        raise ValueError(f"unknown checksum {checksum!r} (known: {', '.join(CHECKSUMS)})")
    if n is None:
        n = max((np.size(v) for v in values.values()), default=0)
    le = np.zeros(n, dtype=np.uint64)
    be = np.zeros(n, dtype=np.uint64)
    checksum_signal = None
    for sig in message.signals:
        if sig.name.endswith("_Checksum"):
            checksum_signal = sig
            continue
        if sig.name not in values:
            continue
        raw = np.broadcast_to(raw_values(sig, values[sig.name]), (n,))
        u = raw.astype(np.uint64) & np.uint64((1 << sig.length) - 1)  # two's complement bits
        if sig.byte_order == "little_endian":
            le |= u << np.uint64(sig.start)
        else:
            # DBC Motorola: start is the MSB in "sawtooth" numbering; in a big-endian
            # 64-bit word (byte 0 most significant) that MSB sits at this position.
            msb = (7 - sig.start // 8) * 8 + sig.start % 8
            be |= u << np.uint64(msb - sig.length + 1)
    data = le.astype("<u8").view(np.uint8).reshape(n, 8) | be.astype(">u8").view(np.uint8).reshape(n, 8)
    data = np.ascontiguousarray(data[:, : message.length])
    if checksum_signal is not None:
        byte = checksum_signal.start // 8
        others = np.delete(data, byte, axis=1)
        if checksum == "crc8_sae_j1850":
            data[:, byte] = crc8_j1850(others)
        else:
            data[:, byte] = additive_id_len(message.frame_id, others)
    return data
