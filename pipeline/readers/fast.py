"""Vectorised CAN log readers: the file's bytes -> `FrameBatch` columns with numpy, no Python object per frame.

Each reader gives exactly the frames python-can's reader gives (tests/readers check
it frame for frame on every fixture and on random bytes), and it never guesses:

- candump `.log`: lines in the form candump -L and python-can write,
  `(<seconds>) <interface> <id>#<payload>[ R|T]`, with the CAN FD `##<flags>` and
  remote `R[<dlc>]` forms, are parsed in bulk. Any other line (extra whitespace,
  odd tokens, non-ASCII, garbage) goes through python-can's own line parser, one
  line at a time, in its place: the same frame, the same skip, or the same error
  at the same line number. `ReadStats.lines_by_python_can` counts them.
- BLF: the reader walks the file's objects like python-can does, decompresses each
  log container, and parses the objects inside in bulk: CAN_MESSAGE,
  CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64 and CAN_ERROR_EXT (every CAN
  object python-can reads). Objects of other types (LIN, Ethernet, markers,
  statistics...) are not frames for python-can either: they are counted in
  `ReadStats.skipped_objects`. Anything off the well-formed path (a broken object
  chain, an object too small for its type, an unknown header version, a file
  header python-can would reject) hands the file over to python-can from the
  frame reached (`ReadStats.fallback` says why), so the error, or the frames,
  are python-can's. One difference: an object of size 0 inside a container makes
  python-can loop forever; here it is a `LogFormatError`.

Timestamps are computed as python-can computes them, bit for bit (BLF: the
object's 10 us or 1 ns ticks, exactly divided, plus the header's start).
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from can.io.blf import FILE_HEADER_STRUCT, systemtime_to_timestamp
from can.io.canutils import CanutilsLogReader

try:  # libdeflate: whole-buffer inflate, about 3x zlib's; zlib (what python-can uses) whenever it cannot say the same
    import deflate as _libdeflate
except ImportError:  # pragma: no cover - a declared dependency; the reader stays exact without it
    _libdeflate = None

from pipeline.errors import LogFormatError
from pipeline.readers.can_log import FAST_READERS, ReadStats, _blf_header_stats, describe, python_can_fallback
from pipeline.readers.frames import CHANNEL_DTYPE, FrameBatch, concat, empty_batch, from_messages

TEXT_BLOCK = 16 << 20  # bytes of a text log parsed at once
BLF_BLOCK = 16 << 20  # bytes of decompressed BLF objects parsed at once

# byte classes
_HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i
    _HEX[_c - 32] = 10 + _i
_DIGIT = np.full(256, 255, np.uint8)
_DIGIT[48:58] = np.arange(10)
_PRINT = np.zeros(256, bool)
_PRINT[0x21:0x7F] = True
_POW10 = 10.0 ** np.arange(23)
# two hex digits as a little-endian 16-bit word (first digit in the low byte) -> their byte, or 0xFFFF
_pair = np.arange(1 << 16)
_HEX2 = np.where((_HEX[_pair & 255] < 16) & (_HEX[_pair >> 8] < 16), (_HEX[_pair & 255].astype(np.uint16) << 4) | _HEX[_pair >> 8], 0xFFFF).astype(
    np.uint16
)
del _pair
_TWO53 = 1 << 53


def _rows_T(buf: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """(width, n) bytes buf[start + j]: one row per character position (contiguous for fast column ops)."""
    return buf[start[None, :] + np.arange(width)[:, None]]


def _lines_T(rows: np.ndarray, L: int, index: np.ndarray | None = None) -> np.ndarray:
    """(L, n) transposed copy of the first L columns of rows (or of rows[index]), in cache-sized blocks
    (a plain transposed copy of a large matrix is ten times slower)."""
    n = rows.shape[0] if index is None else len(index)
    out = np.empty((L, n), np.uint8)
    step = 2048
    for a in range(0, n, step):
        block = rows[a : a + step, :L] if index is None else rows[index[a : a + step], :L]
        out[:, a : a + step] = block.T
    return out


def _by_length(length: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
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


# --------------------------------------------------------------------------- candump .log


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


def _dec(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
            if m.max() < _TWO53:  # else the general path below (Arrow's parser for the big ones)
                return m / _POW10[L - 1 - dc], ok
    dig = _DIGIT[C]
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
        exact[rows] = m < _TWO53
    slow = np.flatnonzero(ok & ~exact)
    if len(slow):  # too many digits for int64 / 2**53: Arrow's correctly rounded parser, like Python's float()
        text = np.ascontiguousarray(C[:, slow].T)
        try:
            arr = pa.StringArray.from_buffers(len(slow), pa.py_buffer(np.arange(len(slow) + 1, dtype=np.int32) * L), pa.py_buffer(text.tobytes()))
            out[slow] = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
        except pa.ArrowInvalid:  # a form Arrow does not take ("1."): Python's float, one by one
            out[slow] = [float(r.tobytes()) for r in text]
    return out, ok


def _hex(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _uint(C: np.ndarray, max_digits: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Decimal integers of 0..max_digits digits (none = 0) -> (int64, valid)."""
    L, n = C.shape
    if L > max_digits:
        return np.zeros(n, np.int64), np.zeros(n, bool)
    d = _DIGIT[C]
    v = np.zeros(n, np.int64)
    for j in range(L):
        v = v * 10 + (d[j] % 10)
    return v, np.all(d != 255, axis=0)


def _hex_bytes(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2L hex digits -> ((n, L) bytes, valid)."""
    h = _HEX[C]
    ok = np.all(h != 255, axis=0)
    return ((h[0::2] << 4) | (h[1::2] & 15)).T, ok


class _ChannelNames:
    """Interface names -> channel values as python-can makes them (all digits: int), interned per file."""

    def __init__(self) -> None:
        self.values: list = []  # code -> value
        self._codes: dict[bytes, int] = {}

    def code(self, name: bytes) -> int:
        c = self._codes.get(name)
        if c is None:
            s = name.decode("ascii")
            c = self._codes[name] = len(self.values)
            self.values.append(int(s) if s.isdigit() else s)
        return c

    def encode(self, C: np.ndarray) -> np.ndarray:
        """Codes of n names of one length (C: (L, n) bytes)."""
        L, n = C.shape
        codes = np.zeros(n, CHANNEL_DTYPE)
        if n == 0:
            return codes
        left = np.arange(n)
        for t in range(16):  # peel the names off one by one (a log has a few interfaces)
            name = C[:, left[0]]
            hit = np.all((C if t == 0 else C[:, left]) == name[:, None], axis=0)
            codes[left[hit]] = self.code(name.tobytes())
            left = left[~hit]
            if not len(left):
                return codes
        C = C[:, left]
        sub = self.encode_sorted(C)
        codes[left] = sub
        return codes

    def encode_sorted(self, C: np.ndarray) -> np.ndarray:
        L = C.shape[0]
        raw = np.ascontiguousarray(C.T).view(f"S{L}").ravel()
        u, inv = np.unique(raw, return_inverse=True)
        table = np.array([self.code(bytes(x)) for x in u], CHANNEL_DTYPE)
        return table[inv.ravel()]


class _Parsed:
    """Lines parsed in bulk: per line, what python-can's parser takes from it."""

    __slots__ = ("line", "ts", "cid", "ext", "chan", "fd", "flag", "remote", "rdlc", "nbytes", "data", "rx")

    def __init__(self, **kw: np.ndarray) -> None:
        for k, v in kw.items():
            setattr(self, k, v)

    def take(self, ok: np.ndarray) -> _Parsed:
        return _Parsed(**{k: getattr(self, k)[ok] for k in self.__slots__})


def _template(
    T: np.ndarray, R: np.ndarray, buf: np.ndarray, st: np.ndarray, lens: np.ndarray, lines: np.ndarray, names: _ChannelNames
) -> tuple[_Parsed | None, np.ndarray]:
    """Lines whose start is laid out like the first one's: `(<ts>) <interface> <id>#` in the same columns.

    T is (W, n): the lines' bytes, each padded with whatever follows it to W >= its length `lens`; R the
    same bytes row by row (n, >= W), for the payload's hex pairs.
    What follows the '#' (FD flags, payload, direction) may differ from line to line. The token checks
    (digits, hex, printable) rule out whitespace anywhere but the separators, so python-can's split()
    sees the same fields. Returns the parsed lines and which rows they were."""
    W, n = T.shape
    none = np.zeros(n, bool)
    row0 = T[: int(lens[0]), 0]  # st: where each line starts in buf (per-line characters come from there, in order)
    spaces = np.flatnonzero(row0 == 32)
    if len(spaces) < 2:
        return None, none
    s1, s2 = int(spaces[0]), int(spaces[1])
    hashes = np.flatnonzero(row0[s2:] == 35)
    if not len(hashes):
        return None, none
    h1 = s2 + int(hashes[0])
    if s1 < 3 or s2 - s1 < 2 or not 1 <= h1 - s2 - 1 <= 8:
        return None, none
    ok = (lens > h1) & (T[s1] == 32) & (T[s2] == 32) & (T[h1] == 35) & (T[0] == 40) & (T[s1 - 1] == 41)
    ts, ts_ok = _dec(T[1 : s1 - 1])
    ok &= ts_ok
    name_rows = T[s1 + 1 : s2]
    same_name = np.all(name_rows == name_rows[:, :1], axis=0)  # the usual: one interface in the layout
    if same_name.all():
        ok &= bool(_PRINT[name_rows[:, 0]].all())
    else:
        ok &= np.all(_PRINT[name_rows], axis=0)
    cid, id_ok = _hex(T[s2 + 1 : h1])
    ok &= id_ok
    # direction: python-can's rule, the stripped line ends in " r" or " t"
    end = lens
    nl = st + end  # each line's newline in buf
    last = buf[nl - 1] | 32
    has_dir = (lens >= h1 + 3) & (buf[nl - 2] == 32) & ((last == ord("r")) | (last == ord("t")))
    rx = ~has_dir | (last == ord("r"))
    pay_end = end - 2 * has_dir
    fd = (pay_end > h1 + 1) & (T[min(h1 + 1, W - 1)] == 35)
    if fd.any():
        flag = np.where(fd, _DIGIT[T[min(h1 + 2, W - 1)]], 0).astype(np.uint8)
        ok &= ~fd | ((flag != 255) & (pay_end >= h1 + 3))
        pay_start = np.where(fd, h1 + 3, h1 + 1)
    else:  # classic CAN only: one payload column for all
        flag = np.zeros(n, np.uint8)
        pay_start = np.full(n, h1 + 1)
    plen = pay_end - pay_start
    ok &= plen >= 0
    first = (T[min(h1 + 1, W - 1)] if not fd.any() else buf[np.minimum(st + pay_start, nl - 1)]) | 32
    remote = (plen >= 1) & (first == ord("r"))
    rdlc = np.zeros(n, np.int64)
    nbytes = np.where(remote, 0, plen // 2)
    ok &= remote | ((plen % 2 == 0) & (plen <= 128))
    width = max(8, int(nbytes[ok].max()) if ok.any() else 8)
    data = np.zeros((n, width), np.uint8)
    # remote frames: the digits after the R, per length
    if remote.any():
        for L, idx in _by_length(np.where(remote & ok, plen, 0)):
            if L >= 1:
                ps_r = pay_start[idx]
                for p0 in np.unique(ps_r).tolist():
                    sel = idx[ps_r == p0]
                    v, good = _uint(T[p0 + 1 : p0 + L][:, sel])
                    rdlc[sel], ok[sel] = v, ok[sel] & good
    # the payload, hex pairs as 16-bit words through one table; per payload start column (FD lines start later)
    hexrows = ok & ~remote
    starts_ = [h1 + 1, h1 + 3] if fd.any() else [h1 + 1]
    for ps in starts_:
        idx = np.flatnonzero(hexrows & (pay_start == ps)) if len(starts_) > 1 or not hexrows.all() else None
        nb = nbytes if idx is None else nbytes[idx]
        if not len(nb):
            continue
        k = int(nb.max())
        if k == 0:
            continue
        pairs = (R[:, ps : ps + 2 * k] if idx is None else R[idx, ps : ps + 2 * k]).view("<u2")
        value = _HEX2[pairs]
        beyond = np.arange(k)[None, :] >= nb[:, None]
        if (nb != k).any():
            value[beyond] = 0
        pad = -k % 4
        words = np.pad(value, ((0, 0), (0, pad))) if pad else value
        w64 = np.ascontiguousarray(words).view("<u8")
        acc = w64[:, 0].copy()
        for j in range(1, w64.shape[1]):
            acc |= w64[:, j]
        valid = (acc & np.uint64(0xFF00FF00FF00FF00)) == 0
        if idx is None:
            ok &= valid
            data[:, :k] = value
        else:
            ok[idx] &= valid
            data[idx, :k] = value
    good = np.flatnonzero(ok)
    if not len(good):
        return None, none
    if len(good) < n:
        T = T[:, good]
        lines, ts, cid, flag, remote, rdlc, rx, fd, nbytes, data = (a[good] for a in (lines, ts, cid, flag, remote, rdlc, rx, fd, nbytes, data))
    m = len(lines)
    parsed = _Parsed(
        line=lines,
        ts=ts,
        cid=cid,
        ext=np.full(m, h1 - s2 - 1 > 3),
        chan=np.full(m, names.code(name_rows[:, 0].tobytes()), CHANNEL_DTYPE) if same_name.all() else names.encode(T[s1 + 1 : s2]),
        fd=fd,
        flag=flag,
        remote=remote,
        rdlc=rdlc,
        nbytes=nbytes,
        data=data,
        rx=rx,
    )
    return parsed, ok


def _generic(buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, lines: np.ndarray, names: _ChannelNames) -> _Parsed:
    """Lines of any layout (each its own separator positions), token by token."""
    n = len(lines)
    st, nl = starts[lines], ends[lines]
    # separators of these lines only: gather each line's bytes per length group
    s1 = np.full(n, -1, np.int64)
    s2 = s1.copy()
    h1 = s1.copy()
    h2 = s1.copy()
    s3 = s1.copy()
    ok = np.zeros(n, bool)
    for L, idx in _by_length(nl - st):
        if L < 8:
            continue
        T = _rows_T(buf, st[idx], L)
        issep = (T == 32) | (T == 35)
        cnt = issep.sum(axis=0)
        for k in (3, 4, 5):
            sel = np.flatnonzero(cnt == k)
            if not len(sel):
                continue
            cols = np.sort(np.argsort(~issep[:, sel], axis=0, kind="stable")[:k], axis=0)  # the k separator columns
            kinds = np.take_along_axis(T[:, sel], cols, axis=0)
            good = (kinds[0] == 32) & (kinds[1] == 32) & (kinds[2] == 35)
            if k == 3:
                fd = np.zeros(len(sel), bool)
                dr = fd
            else:
                fd = (kinds[3] == 35) & (cols[3] == cols[2] + 1)
                dr = kinds[k - 1] == 32
                good &= (fd | dr) if k == 4 else (fd & dr)
            base = st[idx[sel]]
            s1[idx[sel]], s2[idx[sel]], h1[idx[sel]] = base + cols[0], base + cols[1], base + cols[2]
            h2[idx[sel]] = np.where(fd, base + cols[min(3, k - 1)], -1)
            s3[idx[sel]] = np.where(dr, base + cols[k - 1], -1)
            ok[idx[sel]] = good
    has_fd = h2 >= 0
    has_dir = s3 >= 0
    pay_start = np.where(has_fd, h2 + 2, h1 + 1)
    pay_end = np.where(has_dir, s3, nl)
    ok &= (s1 - st >= 3) & (s2 - s1 >= 2) & (h1 - s2 - 1 >= 1) & (h1 - s2 - 1 <= 8) & (pay_end >= pay_start)
    ok &= ~has_dir | (nl == s3 + 2)
    keep = np.flatnonzero(ok)
    lines, st, nl, s1, s2, h1, h2, s3 = (a[keep] for a in (lines, st, nl, s1, s2, h1, h2, s3))
    has_fd, has_dir, pay_start, pay_end = has_fd[keep], has_dir[keep], pay_start[keep], pay_end[keep]
    n = len(lines)
    ok = (buf[st] == 40) & (buf[s1 - 1] == 41)
    ts = np.zeros(n)
    cid = np.zeros(n, np.uint64)
    chan = np.zeros(n, CHANNEL_DTYPE)
    for L, idx in _by_length(s1 - st - 2):
        v, good = _dec(_rows_T(buf, st[idx] + 1, L))
        ts[idx], ok[idx] = v, ok[idx] & good
    for L, idx in _by_length(s2 - s1 - 1):
        ok[idx] &= np.all(_PRINT[_rows_T(buf, s1[idx] + 1, L)], axis=0)
    for L, idx in _by_length(h1 - s2 - 1):
        v, good = _hex(_rows_T(buf, s2[idx] + 1, L))
        cid[idx], ok[idx] = v, ok[idx] & good
    flag = np.where(has_fd, _DIGIT[buf[np.maximum(h2 + 1, 0)]], 0).astype(np.uint8)
    ok &= ~has_fd | ((flag != 255) & (pay_start <= pay_end))
    plen = pay_end - pay_start
    remote = (plen >= 1) & ((buf[np.minimum(pay_start, len(buf) - 1)] | 32) == ord("r"))
    rdlc = np.zeros(n, np.int64)
    for L, idx in _by_length(np.where(remote, plen - 1, 0)):
        sel = idx[remote[idx]]
        if len(sel):
            v, good = _uint(_rows_T(buf, pay_start[sel] + 1, L))
            rdlc[sel], ok[sel] = v, ok[sel] & good
    nbytes = np.where(remote, 0, plen // 2)
    ok &= remote | ((plen % 2 == 0) & (plen <= 128))
    width = max(8, int(nbytes[ok].max()) if ok.any() else 8)
    data = np.zeros((n, width), np.uint8)
    for L, idx in _by_length(np.where(ok & ~remote, nbytes, 0)):
        if L:
            b, good = _hex_bytes(_rows_T(buf, pay_start[idx], 2 * L))
            data[idx, :L], ok[idx] = b, ok[idx] & good
    d = buf[np.maximum(s3 + 1, 0)] | 32
    ok &= ~has_dir | (d == ord("r")) | (d == ord("t"))
    rx = ~has_dir | (d == ord("r"))
    p = _Parsed(
        line=lines, ts=ts, cid=cid, ext=(h1 - s2 - 1) > 3, chan=chan, fd=has_fd, flag=flag, remote=remote, rdlc=rdlc, nbytes=nbytes, data=data, rx=rx
    )
    p = p.take(np.flatnonzero(ok))
    s1, s2 = s1[ok], s2[ok]
    for L, idx in _by_length(s2 - s1 - 1):  # channel names of valid lines only (they are interned for the file)
        p.chan[idx] = names.encode(_rows_T(buf, s1[idx] + 1, L))
    return p


def _assemble(parts: list[_Parsed], names: _ChannelNames) -> FrameBatch:
    """The frames of parsed lines, in line order (python-can's Message fields, as from_messages collects them)."""
    parts = [q for q in parts if len(q.line)]
    if not parts:
        return empty_batch()
    width = max(8, *(q.data.shape[1] for q in parts))
    if len(parts) == 1:
        p = parts[0]
        data = p.data if p.data.shape[1] == width else np.pad(p.data, ((0, 0), (0, width - p.data.shape[1])))
    else:  # scatter each part into line order (lines are disjoint; a line's rank among them is its place)
        last = max(int(q.line.max()) for q in parts) + 1
        has = np.zeros(last, bool)
        for q in parts:
            has[q.line] = True
        rank = np.cumsum(has) - 1
        total = int(has.sum())
        cols = {k: np.empty(total, getattr(parts[0], k).dtype) for k in _Parsed.__slots__ if k != "data"}
        data = np.zeros((total, width), np.uint8)
        for q in parts:
            at = rank[q.line]
            for k, col in cols.items():
                col[at] = getattr(q, k)
            data[at, : q.data.shape[1]] = q.data
        p = _Parsed(**cols, data=data)
    cid = p.cid
    err = ((cid & np.uint64(0x20000000)) != 0) & ((cid & np.uint64(0x80)) != 0)
    rem = p.remote & ~err
    dlc = np.where(rem, p.rdlc, p.nbytes)
    length = np.where(rem, dlc, p.nbytes)
    fd = p.fd & ~err
    chan = p.chan
    channels = tuple(names.values) if names.values else (None,)
    if err.any():  # python-can's error frames: Message(timestamp, is_error_frame=True), every other field default
        dlc = np.where(err, 0, dlc)
        length = np.where(err, 0, length)
        data = data.copy()
        data[err] = 0
        channels = (*channels, None)
        chan = np.where(err, len(channels) - 1, chan).astype(CHANNEL_DTYPE)
    return FrameBatch(
        p.ts,
        np.where(err, 0, cid & np.uint64(0x1FFFFFFF)).astype(np.uint32),
        length.astype(np.int32),
        data,
        p.ext | err,
        err,
        rem,
        channel=chan,
        is_rx=p.rx | err,
        is_fd=fd,
        bitrate_switch=fd & ((p.flag & 1) != 0),
        error_state_indicator=fd & ((p.flag & 2) != 0),
        dlc=dlc.astype(np.int32),
        channels=channels,
    )


MAX_TEMPLATES = 8  # line layouts tried per length bucket before the token-by-token parse
_BUCKETS = [8, 64, 200]  # line lengths: (8, 64] classic frames, (64, 200] CAN FD; shorter or longer: token by token


def _candump_block(block: bytes, first_line: int, names: _ChannelNames, path: Path, stats: ReadStats) -> tuple[FrameBatch, int]:
    """Frames of a block of whole lines (ending in \\n, newlines already universal) and its line count."""
    buf = np.frombuffer(block, np.uint8)
    nl = np.flatnonzero(buf == 10)
    n_lines = len(nl)
    if n_lines == 0:
        return empty_batch(), 0
    starts = np.empty(n_lines, np.int64)
    starts[0] = 0
    starts[1:] = nl[:-1] + 1
    lens = nl - starts
    parts: list[_Parsed] = []
    done = np.zeros(n_lines, bool)
    padded = None
    # lines in length buckets (classic frames, longer, CAN FD), each bucket one matrix of its widest line
    lo_all, hi_all = int(lens.min()), int(lens.max())
    if _BUCKETS[0] < lo_all and hi_all <= _BUCKETS[1]:  # the usual block: classic frames only
        buckets: Iterator[tuple[int, np.ndarray]] = iter([(1, np.arange(n_lines))])
    else:
        buckets = _by_length(np.searchsorted(np.array(_BUCKETS), lens, side="left"))
    for b, idx in buckets:
        if b == 0 or b == len(_BUCKETS):  # too short to be a frame / too long: the token-by-token path
            continue
        lo, hi = int(lens[idx].min()), int(lens[idx].max())
        if lo == hi and len(idx) == n_lines:  # every line of the block has the same length: a reshape, no gather
            R = buf[: n_lines * (hi + 1)].reshape(n_lines, hi + 1)
        else:
            if padded is None:
                padded = np.concatenate([buf, np.zeros(_BUCKETS[-1] + 1, np.uint8)])
            R = np.lib.stride_tricks.sliding_window_view(padded, hi)[starts[idx]]
        T = _lines_T(R, hi)
        left = np.arange(len(idx))
        for _ in range(MAX_TEMPLATES):  # peel off the layouts one by one (each takes at least its first line)
            if not len(left):
                break
            every = len(left) == len(idx)
            got, ok = _template(T if every else T[:, left], R if every else R[left], buf, starts[idx[left]], lens[idx[left]], idx[left], names)
            if got is not None:
                parts.append(got)
                done[got.line] = True
            ok[0] = True  # a first line that does not parse goes to the token-by-token path below
            left = left[~ok]
    rest = np.flatnonzero(~done & (lens > 0))
    if len(rest):
        got = _generic(buf, starts, nl, rest, names)
        parts.append(got)
        done[got.line] = True
    batch = _assemble(parts, names)
    # every other non-empty line: python-can's own parser, in its place
    odd = np.flatnonzero(~done & (lens > 0))
    if len(odd) == 0:
        return batch, n_lines
    stats.lines_by_python_can += len(odd)
    msgs, msg_lines = [], []
    for i in odd.tolist():
        line = block[starts[i] : nl[i]].decode("utf-8", errors="replace")
        try:
            got_msgs = list(CanutilsLogReader(io.StringIO(line + "\n")))
        except Exception as exc:  # noqa: BLE001 - python-can's line errors, reported as it reports them
            raise LogFormatError(path, f"line {first_line + i + 1}: " + describe(exc)) from None
        if got_msgs:
            msgs.append(got_msgs[0])
            msg_lines.append(i)
    if not msgs:
        return batch, n_lines
    fast_lines = np.flatnonzero(done)
    both = concat([batch, from_messages(msgs)])
    order = np.argsort(np.concatenate([fast_lines, np.asarray(msg_lines, np.int64)]), kind="stable")
    return both.take(order), n_lines


def candump_chunks(path: Path, chunk_frames: int, stats: ReadStats, **_: object) -> Iterator[FrameBatch]:
    """candump -L / python-can .log files, block by block."""
    names = _ChannelNames()
    line0 = 0
    frames = 0
    carry = b""
    with open(path, "rb") as f:
        while True:
            raw = f.read(TEXT_BLOCK)
            eof = not raw
            data = carry + raw
            if not data:
                break
            if eof:
                block, carry = (data if data.endswith((b"\n", b"\r")) else data + b"\n"), b""
            else:
                cut = data.rfind(b"\n")
                if cut < 0:
                    cut = data.rfind(b"\r", 0, len(data) - 1)
                if cut < 0:
                    carry = data
                    continue
                block, carry = data[: cut + 1], data[cut + 1 :]
            if b"\r" in block:  # universal newlines, as a text-mode file reads them
                block = block.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
            batch, n = _candump_block(block, line0, names, path, stats)
            line0 += n
            frames += len(batch)
            if len(batch):
                yield batch
            if eof:
                break
    stats.lines_skipped = line0 - frames


# --------------------------------------------------------------------------- BLF

_OBJ_BASE = struct.Struct("<4sHHLL")
_CONTAINER = struct.Struct("<H6xL4x")
_LOG_CONTAINER = 10
_CAN_TYPES = {1: "CAN_MESSAGE", 86: "CAN_MESSAGE2", 73: "CAN_ERROR_EXT", 100: "CAN_FD_MESSAGE", 101: "CAN_FD_MESSAGE_64"}
_FD_DLC = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64] + [64] * 240, np.int32)
_OBJECT_NAMES = {
    2: "CAN_ERROR",
    3: "CAN_OVERLOAD",
    4: "CAN_STATISTIC",
    5: "APP_TRIGGER",
    6: "ENV_INTEGER",
    10: "LOG_CONTAINER",
    11: "LIN_MESSAGE",
    65: "APP_TEXT",
    96: "GLOBAL_MARKER",
    72: "CAN_DRIVER_ERROR_EXT",
    71: "ETHERNET_FRAME",
    115: "CAN_SETTING_CHANGED",
}


class _Handover(Exception):
    """The fast BLF parse met something off the well-formed path: python-can takes over."""


_DTYPES = {2: np.dtype("<u2"), 4: np.dtype("<u4"), 8: np.dtype("<u8")}


def _u(buf: np.ndarray, off: np.ndarray, nbytes: int) -> np.ndarray:
    """Little-endian unsigned integers of nbytes at buf[off] (each inside buf), through aligned views of buf."""
    if nbytes == 1:
        return buf[off]
    dt = _DTYPES[nbytes]
    out = np.empty(len(off), dt)
    if len(off) == 0:
        return out
    shift = nbytes.bit_length() - 1
    res = off & (nbytes - 1)
    r0 = int(res[0])
    groups = [(r0, None)] if (res == r0).all() else [(r, np.flatnonzero(res == r)) for r in range(nbytes)]
    for r, sel in groups:
        view = buf[r : r + (len(buf) - r) // nbytes * nbytes].view(dt)
        if sel is None:
            out[:] = view[off >> shift]
        elif len(sel):
            out[sel] = view[off[sel] >> shift]
    return out


def _bytes_at(buf: np.ndarray, off: np.ndarray, count: np.ndarray, width: int) -> np.ndarray:
    """(n, width) bytes: count[i] bytes of buf from off[i], then zeros."""
    n = len(off)
    words = -(-width // 8)
    out = np.zeros((n, words * 8), np.uint8)
    if n == 0 or not count.any():
        return out[:, :width]
    fits = off + 8 * words <= len(buf)
    quick = np.flatnonzero(fits) if not fits.all() else None
    sel_off = off if quick is None else off[quick]
    cols = np.empty((len(sel_off), words), np.uint64)
    for w in range(words):
        cols[:, w] = _u(buf, sel_off + 8 * w, 8)
    raw = cols.view(np.uint8).reshape(len(sel_off), words * 8)
    if quick is None:
        out[:] = raw
    else:
        out[quick] = raw
        for i in np.flatnonzero(~fits).tolist():  # the last objects of a buffer: byte by byte
            out[i, : int(count[i])] = buf[off[i] : off[i] + int(count[i])]
    out[np.arange(words * 8)[None, :] >= count[:, None]] = 0
    return out[:, :width]


_SIG = np.frombuffer(b"LOBJ", "<u4")[0]


def _find_lobj(buf: np.ndarray) -> np.ndarray:
    """Offsets of every b"LOBJ" in buf: the 'L's, then the three bytes after each."""
    at = np.flatnonzero(buf[: max(len(buf) - 3, 0)] == 76)
    return at[(buf[at + 1] == 79) & (buf[at + 2] == 66) & (buf[at + 3] == 74)]


def _uniform_objects(buf: np.ndarray) -> tuple[np.ndarray, int] | None:
    """The common case without a scan: every object of one size (a multiple of 4) back to back from byte 0.
    The objects and python-can's tail, or None when buf is not like that."""
    n = len(buf)
    if n < 16 or buf[:4].tobytes() != b"LOBJ":
        return None
    size = int(buf[8:12].view("<u4")[0])
    if size < 16 or size % 4 or size > n:
        return None
    whole = n // size  # objects that fit completely
    offs = np.arange(whole, dtype=np.int64) * size
    words = buf[: whole * size].view("<u4").reshape(whole, size // 4)
    good = (words[:, 0] == _SIG) & (words[:, 2] == size)
    if not good.all():
        return None
    end = whole * size
    rest = n - end
    if rest >= 8:  # python-can looks for the next object here: it must be this size's, cut off by the buffer's end
        if buf[end : end + 4].tobytes() != b"LOBJ" or rest < 16 or int(buf[end + 8 : end + 12].view("<u4")[0]) <= rest:
            return None
    return offs, end


def _blf_objects(buf: np.ndarray) -> tuple[np.ndarray, int]:
    """Offsets of the complete objects python-can would parse from buf, in order, and where its tail starts."""
    n = len(buf)
    quick = _uniform_objects(buf)
    if quick is not None:
        return quick
    cand = _find_lobj(buf)
    if len(cand) == 0:
        if n >= 8:
            raise _Handover("no object signature where one must start")
        return cand, 0
    size = np.full(len(cand), n + 1, np.int64)  # a candidate without a whole size field: incomplete
    whole = cand + 12 <= n
    size[whole] = _u(buf, cand[whole] + 8, 4)
    nxt = cand + size
    j = np.arange(1, len(cand) + 1)  # the usual: the next candidate is the next object
    nc = np.empty(len(cand), np.int64)
    nc[:-1] = cand[1:]
    nc[-1] = n + 8
    odd = np.flatnonzero((nc < nxt) | (nc > nxt + 4))
    if len(odd):
        j[odd] = np.searchsorted(cand, nxt[odd], side="left")
    jj = np.minimum(j, len(cand) - 1)
    linked = (j < len(cand)) & (cand[jj] <= nxt + 4) & (size > 0)
    succ = np.where(linked, j, -1)
    breaks = np.flatnonzero(succ != np.arange(len(cand)) + 1)
    if cand[0] > 4:
        if n >= 8:
            raise _Handover(f"no object signature at byte {0} of a container")
        return cand[:0], 0
    path_parts = []
    cur = 0
    while True:
        b = int(breaks[np.searchsorted(breaks, cur)])  # the run cur..b links contiguously (breaks includes the last)
        path_parts.append(np.arange(cur, b + 1))
        if succ[b] < 0:
            break
        cur = int(succ[b])
    path = np.concatenate(path_parts)
    offs = cand[path]
    sizes = size[path]
    if (sizes == 0).any():
        raise LogFormatError("", f"corrupt BLF object of size 0 at byte {int(offs[np.argmax(sizes == 0)])} of a container")
    if (sizes < 16).any():
        raise _Handover(f"an object of size {int(sizes[np.argmax(sizes < 16)])}")
    # the last object: complete, or the start of python-can's tail
    last = offs[-1]
    tail = int(last)
    complete = (last + 16 <= n) and (last + sizes[-1] <= n)
    if complete:
        end = int(last + sizes[-1])
        if end + 8 <= n:  # room for the next signature, and none found: python-can raises
            raise _Handover(f"no object signature after the object at byte {int(last)}")
        # python-can's tail starts at the end of the last object (padding included)
        tail = end
    else:
        offs = offs[:-1]
        # the tail starts where the previous object ended (python-can keeps from the search start)
        tail = int(offs[-1] + size[path[-2]]) if len(offs) else 0
    return offs, tail


_BASE_FIELDS = {"hdr_size": ("<u2", 4), "version": ("<u2", 6), "size": ("<u4", 8), "type": ("<u4", 12)}
# per CAN object type: its structure's fields (offset after the object header) and size, as python-can unpacks them
_STRUCTS: dict[int, tuple[dict[str, tuple], int]] = {
    # <HBBL8s: channel, flags, dlc and id read as one 64-bit word (fewer passes over the records)
    1: ({"head": ("<u8", 0), "data": ("<u8", 8)}, 16),
    86: ({"head": ("<u8", 0), "data": ("<u8", 8)}, 16),
    73: ({"chan": ("<u2", 0), "code": ("u1", 10), "id": ("<u4", 16), "data": (("u1", 8), 24)}, 32),  # <HHLBBBxLLH2x8s
    100: (  # <HBBLLBBB5x64s
        {"chan": ("<u2", 0), "fl": ("u1", 2), "code": ("u1", 3), "id": ("<u4", 4), "fdf": ("u1", 13), "valid": ("u1", 14), "data": (("u1", 64), 20)},
        84,
    ),
    101: (  # <BBBBLLLLLLLHBBL, then the payload
        {"chan": ("u1", 0), "code": ("u1", 1), "valid": ("u1", 2), "id": ("<u4", 4), "fdf": ("<u4", 12), "dir": ("u1", 34), "ext_off": ("u1", 35)},
        40,
    ),
}
_STRUCT_SIZE = {t: size for t, (_, size) in _STRUCTS.items()}


def _record_dtype(fields: dict[str, tuple], hlen: int, size: int) -> np.dtype:
    names = ["flags", "ticks", *fields]
    formats = ["<u4", "<u8", *(f[0] for f in fields.values())]
    offsets = [16, 24, *(hlen + f[1] for f in fields.values())]
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": hlen + size})


def _records(buf: np.ndarray, offs: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Records of `dtype` at byte offsets offs: a zero-copy strided view when evenly spaced, else one gather."""
    n = len(offs)
    if n == 1 or (n > 1 and (d := int(offs[1] - offs[0])) > 0 and (np.diff(offs) == d).all()):
        step = int(offs[1] - offs[0]) if n > 1 else dtype.itemsize
        return np.ndarray((n,), dtype, buffer=buf, offset=int(offs[0]), strides=(step,))
    raw = np.lib.stride_tricks.sliding_window_view(buf, dtype.itemsize)[offs]
    return np.ascontiguousarray(raw).view(dtype).ravel()


def _blf_frames(buf: np.ndarray, offs: np.ndarray, start: float, stats: ReadStats) -> FrameBatch:
    """The CAN frames of the complete objects at offs (the rest counted by type)."""
    if len(offs) == 0:
        return empty_batch()
    base_dt = np.dtype(
        {
            "names": list(_BASE_FIELDS),
            "formats": [f for f, _ in _BASE_FIELDS.values()],
            "offsets": [o for _, o in _BASE_FIELDS.values()],
            "itemsize": 16,
        }
    )
    base = np.ascontiguousarray(_records(buf, offs, base_dt))  # one pass over the objects; the checks run on 16 B records
    version, obj_size, otype = base["version"], base["size"], base["type"]
    t0, v0 = int(otype[0]), int(version[0])
    uniform = bool((otype == t0).all() and (version == v0).all())
    if uniform:
        if v0 not in (1, 2):
            raise _Handover(f"object header version {v0}")
        hlen: int | np.ndarray = 32 if v0 == 1 else 40
    else:
        bad_version = (version != 1) & (version != 2)
        if bad_version.any():
            raise _Handover(f"object header version {int(version[np.argmax(bad_version)])}")
        hlen = np.where(version == 1, 32, 40)
    if ((obj_size < hlen) & (offs + hlen > len(buf))).any():
        raise _Handover("an object shorter than its header at the end of a container")
    groups = [(t0, v0)] if uniform else sorted({(int(t), int(v)) for t, v in np.unique(np.stack([otype, version.astype(np.uint32)]), axis=1).T})
    n_all = len(offs)
    pieces = []  # (rows into offs, columns)
    for t, v in groups:
        rows = slice(None) if uniform else np.flatnonzero((otype == t) & (version == v))
        count = n_all if uniform else len(rows)
        if t not in _STRUCTS:
            name = _OBJECT_NAMES.get(t, f"type {t}")
            stats.skipped_objects[name] = stats.skipped_objects.get(name, 0) + count
            continue
        fields, size = _STRUCTS[t]
        h = 32 if v == 1 else 40
        if (obj_size[rows] < h + size).any():
            raise _Handover(f"a {_CAN_TYPES[t]} object shorter than its structure")
        o = offs[rows]
        if t in (1, 86):  # base-header flags to the payload as one block of words: one pass over the objects
            dtype = np.dtype({"names": ["w"], "formats": [("<u8", (h + 16 - 16) // 8)], "offsets": [16], "itemsize": h + size})
        else:
            dtype = _record_dtype(fields, h, size)
        rec = _records(buf, o, dtype)
        pieces.append((rows, _columns(t, rec, buf, o + h, obj_size[rows].astype(np.int64), base["hdr_size"][rows].astype(np.int64))))
    if not pieces:
        return empty_batch()
    if len(pieces) == 1 and isinstance(pieces[0][0], slice):
        cols = pieces[0][1]
    else:
        keep = np.sort(np.concatenate([np.arange(n_all)[r] for r, _ in pieces]))
        where = np.full(n_all, -1, np.int64)
        where[keep] = np.arange(len(keep))
        width = max(c["data"].shape[1] for _, c in pieces)
        cols = {}
        for name in pieces[0][1]:
            if name == "data":
                out = np.zeros((len(keep), width), np.uint8)
            else:
                out = np.zeros(len(keep), pieces[0][1][name].dtype)
            for r, c in pieces:
                at = where[np.arange(n_all)[r]]
                if name == "data":
                    out[at, : c["data"].shape[1]] = c["data"]
                else:
                    out[at] = c[name]
            cols[name] = out
    chan = cols.pop("chan")
    present = np.zeros(1 << 16, bool)  # channel + 1 is a u16 (u8 for CAN_FD_MESSAGE_64)
    present[chan] = True
    values = np.flatnonzero(present)
    lut = np.zeros(1 << 16, CHANNEL_DTYPE)
    lut[values] = np.arange(len(values))
    ts = _ticks_to_seconds(cols.pop("ticks"), cols.pop("ten_us")) + start
    return FrameBatch(ts, **cols, channel=lut[chan], channels=tuple(int(v) - 1 for v in values))


def _columns(t: int, rec: np.ndarray, buf: np.ndarray, struct_at: np.ndarray, obj_size: np.ndarray, hdr_size: np.ndarray) -> dict[str, np.ndarray]:
    """FrameBatch columns of n objects of CAN type t (python-can's Message fields, as from_messages collects them)."""
    n = len(rec)
    if t in (1, 86):
        # words: flags (low half), ticks, [v2: 8 bytes], <HBBL> channel/flags/dlc/id, the 8 payload bytes (little-endian)
        words = np.ascontiguousarray(rec["w"]).reshape(n, -1)
        head = np.ascontiguousarray(words[:, -2]).view(_CAN_HEAD)
        fields = {"chan": head["chan"], "fl": head["fl"], "code": head["code"], "id": head["id"], "data": words[:, -1]}
        ticks, ten_us = words[:, 1], (words[:, 0] & 0xFFFFFFFF) == 1
    else:
        fields = {k: rec[k] for k in rec.dtype.names}
        ticks, ten_us = rec["ticks"], rec["flags"] == 1
    code = fields["code"].astype(np.int32)
    raw_id = fields["id"]
    false = np.zeros(n, bool)
    out = {
        "ticks": ticks,
        "ten_us": ten_us,
        "chan": fields["chan"].astype(np.uint16),  # the file's channel (u2, u1 in CAN_FD_MESSAGE_64); python-can's is one less
        "arbitration_id": (raw_id & 0x1FFFFFFF).astype(np.uint32, copy=False),
        "is_extended": (raw_id & 0x80000000) != 0,
        "is_error": false,
        "is_fd": false,
        "bitrate_switch": false,
        "error_state_indicator": false,
    }
    if t in (1, 86, 100):
        fl = fields["fl"]
        remote = (fl & 0x80) != 0
        out["is_remote"], out["is_rx"] = remote, (fl & 1) == 0
        if t == 100:
            fdf = rec["fdf"]
            out["is_fd"], out["bitrate_switch"], out["error_state_indicator"] = (fdf & 1) != 0, (fdf & 2) != 0, (fdf & 4) != 0
            dlc = _FD_DLC[code]
            stored = np.where(remote, 0, np.minimum(rec["valid"].astype(np.int32), 64))
            data = rec["data"]
            data = _masked(data, stored)
        else:
            dlc = code
            stored = np.where(remote, 0, np.minimum(code, 8))
            data = (fields["data"] & _FIRST_BYTES[stored]).astype("<u8", copy=False).view(np.uint8).reshape(n, 8)
        length = np.where(remote, dlc, stored)
    elif t == 73:
        dlc = code
        length = np.minimum(code, 8)
        out["is_remote"], out["is_rx"], out["is_error"] = false, np.ones(n, bool), np.ones(n, bool)
        data = _masked(rec["data"], length)
    else:  # 101
        fdf = rec["fdf"]
        remote = (fdf & 0x10) != 0
        out["is_remote"], out["is_rx"] = remote, rec["dir"] == 0
        out["is_fd"], out["bitrate_switch"], out["error_state_indicator"] = (fdf & 0x1000) != 0, (fdf & 0x2000) != 0, (fdf & 0x4000) != 0
        dlc = _FD_DLC[code]
        valid = rec["valid"].astype(np.int32)
        ext_off = rec["ext_off"].astype(np.int64)
        # `valid` payload bytes: those inside the object, then zeros (python-can's ljust, after CANoe)
        field_len = np.minimum(valid, np.where(ext_off != 0, ext_off, obj_size) - hdr_size - 40)
        stored = np.where(remote, 0, np.clip(np.minimum(field_len, len(buf) - (struct_at + 40)), 0, None))
        length = np.where(remote, dlc, valid)
        data = _bytes_at(buf, struct_at + 40, stored, max(8, int(length.max())))
    out["length"], out["dlc"] = length.astype(np.int32), dlc.astype(np.int32)
    width = max(8, int(length.max()) if n else 8)
    if data.shape[1] > width:
        data = data[:, :width]
    if data.shape[1] < 8:
        data = np.pad(data, ((0, 0), (0, 8 - data.shape[1])))
    out["data"] = data
    return out


_CAN_HEAD = np.dtype({"names": ["chan", "fl", "code", "id"], "formats": ["<u2", "u1", "u1", "<u4"], "offsets": [0, 2, 3, 4], "itemsize": 8})
_FIRST_BYTES = np.array([(1 << (8 * k)) - 1 for k in range(9)], np.uint64)  # the low k bytes of a little-endian word


def _masked(data: np.ndarray, count: np.ndarray) -> np.ndarray:
    """A copy of (n, W) payload bytes with everything from column count[i] on zeroed."""
    out = np.array(data, np.uint8)
    if (count < out.shape[1]).any():
        out[np.arange(out.shape[1])[None, :] >= count[:, None]] = 0
    return out


def _ticks_to_seconds(ticks: np.ndarray, ten_us: np.ndarray) -> np.ndarray:
    """float(Decimal(ticks) * 1e-5 or 1e-9), exactly: a correctly rounded quotient of an exactly represented integer."""
    out = ticks.astype(np.float64) / (np.where(ten_us, 1e5, 1e9) if ten_us.any() else 1e9)
    big = np.flatnonzero(ticks >= np.uint64(_TWO53))
    for k in big.tolist():  # beyond 2**53 ticks the float of the integer is inexact: Decimal, as python-can does
        out[k] = float(Decimal(int(ticks[k])) * (Decimal("1e-5") if ten_us[k] else Decimal("1e-9")))
    return out


def _inflate(payload: bytes, declared: int) -> bytes:
    """A container's objects: exactly what python-can's zlib.decompressobj().decompress gives (a cut-off stream: its
    readable part), through libdeflate when the stream is whole and as long as the container says."""
    if _libdeflate is not None and declared:
        try:
            out = _libdeflate.zlib_decompress(payload, declared)
            if len(out) == declared:
                return out
        except _libdeflate.DeflateError:
            pass
    try:
        return zlib.decompressobj().decompress(payload)
    except zlib.error as exc:
        raise _Handover(f"zlib: {exc}") from None


def blf_chunks(path: Path, chunk_frames: int, stats: ReadStats, allow_truncated: bool = False, time_zone: str | None = "UTC") -> Iterator[FrameBatch]:
    """BLF files: python-can's walk over the containers, the objects inside parsed in bulk."""
    yielded = 0

    def handover(why: str) -> Iterator[FrameBatch]:
        yield from python_can_fallback(path, chunk_frames, stats, why, skip=yielded, allow_truncated=allow_truncated, time_zone=time_zone)

    with open(path, "rb") as f:
        head = f.read(FILE_HEADER_STRUCT.size)
        if len(head) < FILE_HEADER_STRUCT.size or head[:4] != b"LOGG":
            yield from handover("not a BLF file header")
            return
        header = FILE_HEADER_STRUCT.unpack(head)
        if header[1] < FILE_HEADER_STRUCT.size:
            yield from handover(f"BLF header size {header[1]}")
            return
        start = systemtime_to_timestamp(header[14:22])
        _blf_header_stats(path, start, header[10], stats, allow_truncated, False)
        f.read(header[1] - FILE_HEADER_STRUCT.size)
        pending: list[bytes] = []
        pending_size = 0
        tail = b""

        def parse(final: bool) -> tuple[FrameBatch, bytes]:
            buf = np.empty(len(tail) + pending_size, np.uint8)  # numpy-aligned, so the word views below are aligned
            at = 0
            for piece in (tail, *pending):
                buf[at : at + len(piece)] = np.frombuffer(piece, np.uint8)
                at += len(piece)
            offs, end = _blf_objects(buf)
            batch = _blf_frames(buf, offs, start, stats)
            rest = buf[end:].tobytes()
            if final and rest:
                stats.notes.append(f"BLF: {len(rest)} bytes after the last complete object (an object cut off at the end)")
            return batch, rest

        try:
            while True:
                obj = f.read(16)
                if not obj:
                    break
                if len(obj) < 16:
                    raise _Handover("an object header cut off")
                sig, _, _, obj_size, obj_type = _OBJ_BASE.unpack(obj)
                if sig != b"LOBJ" or obj_size < 16:
                    raise _Handover(f"object signature {sig!r} / size {obj_size}")
                body = f.read(obj_size - 16)
                f.read(obj_size % 4)
                if obj_type != _LOG_CONTAINER:
                    name = "top-level " + _OBJECT_NAMES.get(obj_type, f"type {obj_type}")
                    stats.skipped_objects[name] = stats.skipped_objects.get(name, 0) + 1
                    continue
                if len(body) < _CONTAINER.size:
                    raise _Handover("a log container header cut off")
                method, declared = _CONTAINER.unpack_from(body)
                payload = body[_CONTAINER.size :]
                if method == 0:
                    chunk = payload
                elif method == 2:
                    chunk = _inflate(payload, declared)
                else:
                    stats.notes.append(f"BLF: log container with unknown compression method {method} skipped (as python-can does)")
                    stats.skipped_objects["LOG_CONTAINER (unknown compression)"] = (
                        stats.skipped_objects.get("LOG_CONTAINER (unknown compression)", 0) + 1
                    )
                    continue
                pending.append(chunk)
                pending_size += len(chunk)
                if pending_size >= BLF_BLOCK:
                    batch, tail = parse(False)
                    pending, pending_size = [], 0
                    if len(batch):
                        yielded += len(batch)
                        yield batch
            batch, tail = parse(True)
            if len(batch):
                yielded += len(batch)
                yield batch
        except _Handover as exc:
            yield from handover(f"fast BLF reader: {exc}")
        except LogFormatError as exc:
            raise LogFormatError(path, exc.problem) from None


FAST_READERS[".log"] = candump_chunks
FAST_READERS[".blf"] = blf_chunks
