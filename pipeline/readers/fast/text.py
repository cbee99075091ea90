"""Text logs as numpy byte matrices: byte classes, line and column layouts, token parsers (decimal, hex, payload bytes)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

# byte classes
_HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i
    _HEX[_c - 32] = 10 + _i
DIGIT = np.full(256, 255, np.uint8)
DIGIT[48:58] = np.arange(10)
PRINT = np.zeros(256, bool)
PRINT[0x21:0x7F] = True
_POW10 = 10.0 ** np.arange(23)
# two hex digits as a little-endian 16-bit word (first digit in the low byte) -> their byte, or 0xFFFF
_pair = np.arange(1 << 16)
HEX2 = np.where((_HEX[_pair & 255] < 16) & (_HEX[_pair >> 8] < 16), (_HEX[_pair & 255].astype(np.uint16) << 4) | _HEX[_pair >> 8], 0xFFFF).astype(
    np.uint16
)
del _pair
TWO53 = 1 << 53  # integers below are exact in float64


def rows_T(buf: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """(width, n) bytes buf[start + j]: one row per character position (contiguous for fast column ops)."""
    return buf[start[None, :] + np.arange(width)[:, None]]


def lines_T(rows: np.ndarray, L: int, index: np.ndarray | None = None) -> np.ndarray:
    """(L, n) transposed copy of the first L columns of rows (or of rows[index]), in cache-sized blocks
    (a plain transposed copy of a large matrix is ten times slower)."""
    n = rows.shape[0] if index is None else len(index)
    out = np.empty((L, n), np.uint8)
    step = 2048
    for a in range(0, n, step):
        block = rows[a : a + step, :L] if index is None else rows[index[a : a + step], :L]
        out[:, a : a + step] = block.T
    return out


def by_length(length: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """(L, indices of the entries of length L) for each distinct length."""
    if len(length) == 0:
        return
    lo, hi = int(length.min()), int(length.max())
    if lo == hi:
        yield lo, np.arange(len(length))
        return
    if lo >= 0 and hi < 4096:  # one stable counting sort instead of a pass per length
        order = np.argsort(length.astype(np.uint16), kind="stable")
        counts = np.bincount(length, minlength=hi + 1)
        ends = np.cumsum(counts)
        for L in np.flatnonzero(counts).tolist():
            yield L, order[ends[L] - counts[L] : ends[L]]
        return
    for L in np.unique(length):
        yield int(L), np.flatnonzero(length == L)


# Token parsers over a column matrix C: (L, n) bytes, row j = the j-th character of each of n tokens.


def _digits_value(dig: np.ndarray, cols: list[int]) -> np.ndarray:
    """The integer the digit rows `cols` of dig spell (int64; exact up to 18 digits): 4-digit groups in uint16 first."""
    n = dig.shape[1]
    m = np.zeros(n, np.int64)
    for a in range(0, len(cols), 4):
        group = cols[a : a + 4]
        g = dig[group[0]].astype(np.uint16)
        for j in group[1:]:
            g *= 10
            g += dig[j]
        m *= 10 ** len(group)
        m += g
    return m


def parse_dec(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decimal numbers `digits[.digits]` -> (float64 exactly as Python's float() gives, valid)."""
    L, n = C.shape
    if L == 0 or n == 0:
        return np.zeros(n), np.zeros(n, bool)
    dig = C - np.uint8(48)  # digits 0..9; anything else >= 10 (uint8 wraps)
    dots0 = np.flatnonzero(C[:, 0] == 46)
    if len(dots0) == 1 and 0 < dots0[0] and L - dots0[0] - 1 <= 18 and L - 1 <= 18:  # the usual: every dot in one column
        dc = int(dots0[0])
        cols = [j for j in range(L) if j != dc]
        ok = (C[dc] == 46) & (np.max(dig[cols], axis=0) < 10)
        if ok.all():
            m = _digits_value(dig, cols)
            if m.max() < TWO53:  # else the general path below (Arrow's parser for the big ones)
                return m / _POW10[L - 1 - dc], ok
    dig = DIGIT[C]
    is_dot = C == 46
    n_dots = is_dot.sum(axis=0, dtype=np.int32)
    ok = np.all((dig != 255) | is_dot, axis=0) & (n_dots <= 1) & (dig[0] != 255)
    dig[dig == 255] = 0  # dots (and garbage, rejected by ok) count as 0 below
    first = np.flatnonzero(is_dot[:, 0])
    if len(first) and is_dot[first[0]].all() and (n_dots == 1).all():  # the usual: every dot in one column
        dot_cols = first[:1]
    elif not n_dots.any():
        dot_cols = np.array([L])
    else:
        dot_cols = np.unique(np.where(n_dots > 0, is_dot.argmax(axis=0), L))
    out = np.zeros(n)
    exact = np.zeros(n, bool)
    for dc in dot_cols.tolist():  # usually one: every number with its dot in the same column
        rows = slice(None) if len(dot_cols) == 1 else np.flatnonzero(np.where(n_dots > 0, is_dot.argmax(axis=0), L) == dc)
        cols = [j for j in range(L) if j != dc]
        frac = max(0, L - 1 - dc)
        if len(cols) > 18 or frac > 22:
            continue
        d = dig if isinstance(rows, slice) else dig[:, rows]
        m = _digits_value(d, cols)
        out[rows] = m / _POW10[frac]
        exact[rows] = m < TWO53
    slow = np.flatnonzero(ok & ~exact)
    if len(slow):  # too many digits for int64 / 2**53: Arrow's correctly rounded parser, like Python's float()
        text = np.ascontiguousarray(C[:, slow].T)
        try:
            arr = pa.StringArray.from_buffers(len(slow), pa.py_buffer(np.arange(len(slow) + 1, dtype=np.int32) * L), pa.py_buffer(text.tobytes()))
            out[slow] = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        except pa.ArrowInvalid:  # a form Arrow does not take ("1."): Python's float, one by one
            out[slow] = [float(r.tobytes()) for r in text]
    return out, ok


def parse_hex(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hex numbers of 1..8 digits -> (uint64, valid)."""
    L, n = C.shape
    if not 1 <= L <= 8:
        return np.zeros(n, np.uint64), np.zeros(n, bool)
    h = _HEX[C]
    v = h[0].astype(np.uint32)
    bad = h[0].copy()
    for j in range(1, L):
        v <<= 4
        v |= h[j]
        bad |= h[j]
    return v.astype(np.uint64), bad < 16


def parse_uint(C: np.ndarray, max_digits: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Decimal integers of 0..max_digits digits (none = 0) -> (int64, valid)."""
    L, n = C.shape
    if L > max_digits:
        return np.zeros(n, np.int64), np.zeros(n, bool)
    d = DIGIT[C]
    v = np.zeros(n, np.int64)
    for j in range(L):
        v = v * 10 + (d[j] % 10)
    return v, np.all(d != 255, axis=0)


def hex_bytes(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2L hex digits -> ((n, L) bytes, valid)."""
    h = _HEX[C]
    ok = np.all(h != 255, axis=0)
    return ((h[0::2] << 4) | (h[1::2] & 15)).T, ok
