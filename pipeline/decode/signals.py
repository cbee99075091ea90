"""A DBC signal's bits out of CAN payloads, vectorised over frames: raw unsigned values, then physical values.

Classic frames (<= 8 bytes) are one 64-bit word each (`word_cache`: little- and big-endian),
so every signal is a shift and a mask; longer (FD) payloads are read through 8-byte windows
(`payload_window`), and the rare signal spanning 9 bytes with Python ints.
"""

from __future__ import annotations

import numpy as np

from pipeline.decode.plan import SignalPlan


def payload_words(data: np.ndarray) -> np.ndarray:
    """(N, W) uint8 -> (N, ceil(W/8)) uint64 (zero-padded)."""
    w = -(-data.shape[1] // 8) * 8
    if w != data.shape[1]:
        data = np.pad(data, ((0, 0), (0, w - data.shape[1])))
    return np.ascontiguousarray(data).view(np.uint64)


def word_cache(data: np.ndarray) -> dict:
    if data.shape[1] < 8:
        data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
    le = np.ascontiguousarray(data[:, :8]).view("<u8")[:, 0]
    return {(0, True): le, (0, False): le.byteswap()}


def payload_window(data: np.ndarray, b0: int, little: bool) -> np.ndarray:
    """The 8 payload bytes from b0 on, as one unsigned 64-bit word per frame."""
    w = np.ascontiguousarray(data[:, b0 : b0 + 8])
    return w.view("<u8" if little else ">u8")[:, 0].astype(np.uint64)


def raw_values(data: np.ndarray | None, s: SignalPlan, cache: dict) -> np.ndarray:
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
                cache[key] = payload_window(data, b0, True)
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
                cache[key] = payload_window(data, b0, False)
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


def physical_values(raw: np.ndarray, s: SignalPlan) -> np.ndarray:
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
    with np.errstate(over="ignore", invalid="ignore"):  # in place (val is a new array): the same operations, no temporaries
        np.multiply(val, s.scale, out=val)
        return np.add(val, s.offset, out=val)
