"""The candump -L / python-can `.log` reader (see pipeline.readers.fast): lines parsed in bulk by layout, odd lines by python-can."""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from pipeline.errors import LogFormatError
from pipeline.readers.can_log import ReadStats, describe
from pipeline.readers.fast.text import DIGIT, HEX2, PRINT, by_length, hex_bytes, lines_T, parse_dec, parse_hex, parse_uint, rows_T
from pipeline.readers.frames import CHANNEL_DTYPE, FrameBatch, concat, empty_batch, from_messages

TEXT_BLOCK = 16 << 20  # bytes of a text log parsed at once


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


@dataclass(slots=True)
class _Parsed:
    """Lines parsed in bulk: per line, what python-can's parser takes from it."""

    line: np.ndarray  # (n,) line numbers in the block
    ts: np.ndarray
    cid: np.ndarray
    ext: np.ndarray
    chan: np.ndarray  # codes into the file's _ChannelNames
    fd: np.ndarray
    flag: np.ndarray  # FD flags digit
    remote: np.ndarray
    rdlc: np.ndarray  # a remote frame's DLC
    nbytes: np.ndarray
    data: np.ndarray  # (n, W) uint8
    rx: np.ndarray

    def take(self, ok: np.ndarray) -> _Parsed:
        return _Parsed(**{k: getattr(self, k)[ok] for k in _PARSED_FIELDS})


_PARSED_FIELDS = tuple(f.name for f in fields(_Parsed))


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
    ts, ts_ok = parse_dec(T[1 : s1 - 1])
    ok &= ts_ok
    name_rows = T[s1 + 1 : s2]
    same_name = np.all(name_rows == name_rows[:, :1], axis=0)  # the usual: one interface in the layout
    if same_name.all():
        ok &= bool(PRINT[name_rows[:, 0]].all())
    else:
        ok &= np.all(PRINT[name_rows], axis=0)
    cid, id_ok = parse_hex(T[s2 + 1 : h1])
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
        flag = np.where(fd, DIGIT[T[min(h1 + 2, W - 1)]], 0).astype(np.uint8)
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
        for L, idx in by_length(np.where(remote & ok, plen, 0)):
            if L >= 1:
                ps_r = pay_start[idx]
                for p0 in np.unique(ps_r).tolist():
                    sel = idx[ps_r == p0]
                    v, good = parse_uint(T[p0 + 1 : p0 + L][:, sel])
                    rdlc[sel], ok[sel] = v, ok[sel] & good
    # the payload, hex pairs as 16-bit words through one table; per payload start column (FD lines start later)
    hexrows = ok & ~remote
    starts_ = [h1 + 1, h1 + 3] if fd.any() else [h1 + 1]
    for ps in starts_:
        rows: np.ndarray | None = np.flatnonzero(hexrows & (pay_start == ps)) if len(starts_) > 1 or not hexrows.all() else None
        nb = nbytes if rows is None else nbytes[rows]
        if not len(nb):
            continue
        k = int(nb.max())
        if k == 0:
            continue
        pairs = (R[:, ps : ps + 2 * k] if rows is None else R[rows, ps : ps + 2 * k]).view("<u2")
        value = HEX2[pairs]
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
        if rows is None:
            ok &= valid
            data[:, :k] = value
        else:
            ok[rows] &= valid
            data[rows, :k] = value
    good = np.flatnonzero(ok)
    if not len(good):
        return None, none
    if len(good) < n:
        T = T[:, good]
        kept: tuple[np.ndarray, ...] = (lines, ts, cid, flag, remote, rdlc, rx, fd, nbytes, data)
        lines, ts, cid, flag, remote, rdlc, rx, fd, nbytes, data = (a[good] for a in kept)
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
    for L, idx in by_length(nl - st):
        if L < 8:
            continue
        T = rows_T(buf, st[idx], L)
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
    for L, idx in by_length(s1 - st - 2):
        v, good = parse_dec(rows_T(buf, st[idx] + 1, L))
        ts[idx], ok[idx] = v, ok[idx] & good
    for L, idx in by_length(s2 - s1 - 1):
        ok[idx] &= np.all(PRINT[rows_T(buf, s1[idx] + 1, L)], axis=0)
    for L, idx in by_length(h1 - s2 - 1):
        v, good = parse_hex(rows_T(buf, s2[idx] + 1, L))
        cid[idx], ok[idx] = v, ok[idx] & good
    flag = np.where(has_fd, DIGIT[buf[np.maximum(h2 + 1, 0)]], 0).astype(np.uint8)
    ok &= ~has_fd | ((flag != 255) & (pay_start <= pay_end))
    plen = pay_end - pay_start
    remote = (plen >= 1) & ((buf[np.minimum(pay_start, len(buf) - 1)] | 32) == ord("r"))
    rdlc = np.zeros(n, np.int64)
    for L, idx in by_length(np.where(remote, plen - 1, 0)):
        sel = idx[remote[idx]]
        if len(sel):
            v, good = parse_uint(rows_T(buf, pay_start[sel] + 1, L))
            rdlc[sel], ok[sel] = v, ok[sel] & good
    nbytes = np.where(remote, 0, plen // 2)
    ok &= remote | ((plen % 2 == 0) & (plen <= 128))
    width = max(8, int(nbytes[ok].max()) if ok.any() else 8)
    data = np.zeros((n, width), np.uint8)
    for L, idx in by_length(np.where(ok & ~remote, nbytes, 0)):
        if L:
            b, good = hex_bytes(rows_T(buf, pay_start[idx], 2 * L))
            data[idx, :L], ok[idx] = b, ok[idx] & good
    d = buf[np.maximum(s3 + 1, 0)] | 32
    ok &= ~has_dir | (d == ord("r")) | (d == ord("t"))
    rx = ~has_dir | (d == ord("r"))
    p = _Parsed(
        line=lines, ts=ts, cid=cid, ext=(h1 - s2 - 1) > 3, chan=chan, fd=has_fd, flag=flag, remote=remote, rdlc=rdlc, nbytes=nbytes, data=data, rx=rx
    )
    p = p.take(np.flatnonzero(ok))
    s1, s2 = s1[ok], s2[ok]
    for L, idx in by_length(s2 - s1 - 1):  # channel names of valid lines only (they are interned for the file)
        p.chan[idx] = names.encode(rows_T(buf, s1[idx] + 1, L))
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
        cols = {k: np.empty(total, getattr(parts[0], k).dtype) for k in _PARSED_FIELDS if k != "data"}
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
        buckets = by_length(np.searchsorted(np.array(_BUCKETS), lens, side="left"))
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
        T = lines_T(R, hi)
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
    from can.io.canutils import CanutilsLogReader  # here, not at the top: `import can` costs ~2.5 s (asammdf, sympy)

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
