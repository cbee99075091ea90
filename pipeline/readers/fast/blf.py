"""The BLF reader (see pipeline.readers.fast): python-can's walk over the log containers, the objects inside parsed in bulk."""

from __future__ import annotations

import datetime
import struct
import zlib
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import numpy as np

try:  # libdeflate: whole-buffer inflate, about 3x zlib's; zlib (what python-can uses) whenever it cannot say the same
    import deflate as _libdeflate

    _HAVE_LIBDEFLATE = True
except ImportError:  # pragma: no cover - a declared dependency; the reader stays exact without it
    _HAVE_LIBDEFLATE = False

from pipeline.errors import LogFormatError
from pipeline.readers.can_log import ReadStats, blf_container_problem, blf_header_stats, python_can_fallback
from pipeline.readers.fast.text import TWO53
from pipeline.readers.frames import CHANNEL_DTYPE, FrameBatch, empty_batch

BLF_BLOCK = 16 << 20  # bytes of decompressed BLF objects parsed at once

# python-can's BLF file header (can.io.blf.FILE_HEADER_STRUCT) and its SYSTEMTIME -> epoch seconds, restated so that
# the fast reader does not import python-can (`import can` loads asammdf and sympy, ~2.5 s); tests/readers/test_fast.py
# holds both equal to python-can's
FILE_HEADER_STRUCT = struct.Struct("<4sLBBBBBBBBQQLL8H8H")


def systemtime_to_timestamp(systemtime: tuple[int, ...]) -> float:
    """A BLF SYSTEMTIME (year, month, weekday, day, hour, minute, second, ms) as UTC epoch seconds; 0 where it is no date."""
    try:
        year, month, _, day, hour, minute, second, ms = systemtime
        t = datetime.datetime(year, month, day, hour, minute, second, ms * 1000, tzinfo=datetime.timezone.utc)
    except ValueError:
        return 0
    return t.timestamp()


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


_DTYPES: dict[int, np.dtype] = {2: np.dtype("<u2"), 4: np.dtype("<u4"), 8: np.dtype("<u8")}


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
    formats, offsets = zip(*_BASE_FIELDS.values())
    base_dt = np.dtype({"names": list(_BASE_FIELDS), "formats": list(formats), "offsets": list(offsets), "itemsize": 16})
    # strided views into buf when the objects are evenly spaced (the usual case): each column below is one pass over
    # them, where a contiguous copy of the records first was one pass more over the whole buffer
    base = _records(buf, offs, base_dt)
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
        count = n_all if isinstance(rows, slice) else len(rows)  # a slice: every object (uniform)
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
    if len(chan) and (chan == chan[0]).all():  # one bus (the usual log): every frame's code is 0
        values, code = chan[:1], np.zeros(len(chan), CHANNEL_DTYPE)
    else:
        present = np.zeros(1 << 16, bool)  # channel + 1 is a u16 (u8 for CAN_FD_MESSAGE_64)
        present[chan] = True
        values = np.flatnonzero(present)
        lut = np.zeros(1 << 16, CHANNEL_DTYPE)
        lut[values] = np.arange(len(values))
        code = lut[chan]
    ts = _ticks_to_seconds(cols.pop("ticks"), cols.pop("ten_us")) + start
    return FrameBatch(ts, **cols, channel=code, channels=tuple(int(v) - 1 for v in values))


def _columns(t: int, rec: np.ndarray, buf: np.ndarray, struct_at: np.ndarray, obj_size: np.ndarray, hdr_size: np.ndarray) -> dict[str, np.ndarray]:
    """FrameBatch columns of n objects of CAN type t (python-can's Message fields, as from_messages collects them)."""
    n = len(rec)
    if t in (1, 86):
        # words: flags (low half), ticks, [v2: 8 bytes], <HBBL> channel/flags/dlc/id, the 8 payload bytes (little-endian)
        words = rec["w"].reshape(n, -1)  # (a view: the records' words, strided when rec is)
        head = words[:, -2].view(_CAN_HEAD)  # (same item size: a view at any stride)
        fields = {"chan": head["chan"], "fl": head["fl"], "code": head["code"], "id": head["id"], "data": words[:, -1]}
        ticks, ten_us = words[:, 1], (words[:, 0] & 0xFFFFFFFF) == 1
    else:
        fields = {k: rec[k] for k in rec.dtype.names or ()}  # rec is structured: names is never None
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
    big = np.flatnonzero(ticks >= np.uint64(TWO53))
    for k in big.tolist():  # beyond 2**53 ticks the float of the integer is inexact: Decimal, as python-can does
        out[k] = float(Decimal(int(ticks[k])) * (Decimal("1e-5") if ten_us[k] else Decimal("1e-9")))
    return out


def _inflate(payload: bytes, declared: int) -> bytes | bytearray:
    """A container's objects: exactly what python-can's zlib.decompressobj().decompress gives (a cut-off stream: its
    readable part), through libdeflate when the stream is whole and as long as the container says."""
    if _HAVE_LIBDEFLATE and declared:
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
        blf_header_stats(path, start, header[10], stats, allow_truncated, False)
        f.read(header[1] - FILE_HEADER_STRUCT.size)
        pending: list[bytes | bytearray] = []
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
            at = header[1]  # the file offset of the object read next (for the error message)
            while True:
                obj = f.read(16)
                if not obj:
                    break
                if len(obj) < 16:
                    raise _Handover("an object header cut off")
                sig, hdr_size, _, obj_size, obj_type = _OBJ_BASE.unpack(obj)
                if sig != b"LOBJ" or obj_size < 16:
                    raise _Handover(f"object signature {sig!r} / size {obj_size}")
                body = f.read(obj_size - 16)
                f.read(obj_size % 4)
                # a damaged container, which python-can would skip with its frames (the same rule on its path)
                whole = len(body) >= 2 and obj_size >= 16 + _CONTAINER.size
                problem = blf_container_problem(at, hdr_size, obj_type, int.from_bytes(body[:2], "little") if whole else None)
                if problem is not None:
                    raise LogFormatError("", problem)
                at += obj_size + obj_size % 4
                if obj_type != _LOG_CONTAINER:  # a foreign top-level object (a marker, an event): not frames
                    name = "top-level " + _OBJECT_NAMES.get(obj_type, f"type {obj_type}")
                    stats.skipped_objects[name] = stats.skipped_objects.get(name, 0) + 1
                    continue
                if len(body) < _CONTAINER.size:
                    raise _Handover("a log container header cut off")
                method, declared = _CONTAINER.unpack_from(body)
                payload = body[_CONTAINER.size :]
                chunk: bytes | bytearray = payload if method == 0 else _inflate(payload, declared)  # 0 or 2: the rule above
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
