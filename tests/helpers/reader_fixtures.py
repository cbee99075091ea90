"""Real CAN log files for the reader tests, written by python-can's own writers.

`mixed_messages` is a traffic mix with every kind of frame a log carries:
standard and extended IDs (the same numbers), two channels, received and
transmitted frames, remote frames, error frames, CAN FD (with BRS/ESI, up to 64
bytes), empty payloads; `write` puts it into any format python-can writes. Each
writer drops what its format cannot hold (TRC: error/remote/FD frames), so the
oracle of a fixture is python-can's LogReader on that same file.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import can
import numpy as np

T0 = 1_700_000_000.123456  # an absolute epoch start, sub-ms part on purpose


def mixed_messages(n: int = 600, seed: int = 0, t0: float = T0, fd: bool = True, channels: tuple = (0, 1)) -> list[can.Message]:
    rng = np.random.default_rng(seed)
    out = []
    t = t0
    for _ in range(n):
        t += float(rng.uniform(1e-4, 3e-3))
        kind = rng.choice(["std", "ext", "remote", "error", "fd", "empty"], p=[0.45, 0.2, 0.05, 0.05, 0.2 if fd else 0.0, 0.05 if fd else 0.25])
        ch = channels[int(rng.integers(len(channels)))]
        rx = bool(rng.random() < 0.8)
        arb = int(rng.integers(0, 0x800))
        if kind == "ext":
            arb = arb if rng.random() < 0.5 else int(rng.integers(0, 1 << 29))  # extended with a standard-looking number too
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        if kind == "remote":
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=arb,
                    is_extended_id=bool(rng.random() < 0.5),
                    is_remote_frame=True,
                    dlc=int(rng.integers(0, 9)),
                    channel=ch,
                    is_rx=rx,
                )
            )
        elif kind == "error":
            out.append(can.Message(timestamp=t, is_error_frame=True, arbitration_id=0, dlc=0, channel=ch))
        elif kind == "fd":
            length = int(rng.choice([0, 1, 8, 12, 16, 20, 24, 32, 48, 64]))
            out.append(
                can.Message(
                    timestamp=t,
                    arbitration_id=arb,
                    is_extended_id=bool(rng.random() < 0.3),
                    is_fd=True,
                    bitrate_switch=bool(rng.random() < 0.5),
                    error_state_indicator=bool(rng.random() < 0.2),
                    data=bytes(rng.integers(0, 256, length, dtype=np.uint8)),
                    dlc=length,
                    channel=ch,
                    is_rx=rx,
                )
            )
        elif kind == "empty":
            out.append(can.Message(timestamp=t, arbitration_id=arb, is_extended_id=False, data=b"", dlc=0, channel=ch, is_rx=rx))
        else:
            out.append(can.Message(timestamp=t, arbitration_id=arb, is_extended_id=kind == "ext", data=data, dlc=len(data), channel=ch, is_rx=rx))
    return out


def write(messages: list[can.Message], path: Path, **writer_kwargs) -> Path:
    """Write messages with python-can's writer for path's suffix (can.Logger picks it)."""
    path = Path(path)
    with can.Logger(str(path), **writer_kwargs) as w:
        for m in messages:
            w.on_message_received(m)
    return path


def write_in_tz(messages: list[can.Message], path: Path, tz: str) -> Path:
    """Write under the process-wide time zone `tz` (python-can's ASC writer stamps local dates)."""
    old = os.environ.get("TZ")
    os.environ["TZ"] = tz
    import time

    time.tzset()
    try:
        return write(messages, path)
    finally:
        if old is None:
            os.environ.pop("TZ", None)
        else:
            os.environ["TZ"] = old
        time.tzset()


def log_reader_batch(path: Path, **kwargs):
    """The oracle: python-can's LogReader over the file, collected into a FrameBatch."""
    from pipeline.readers.frames import from_messages

    with can.LogReader(str(path), **kwargs) as r:
        return from_messages(list(r))


# --------------------------------------------------------------------------- hand-built BLF files
# python-can's BLF writer only writes CAN_MESSAGE, CAN_FD_MESSAGE, CAN_ERROR_EXT and GLOBAL_MARKER objects with
# version-1 headers; these build the other objects a Vector tool writes, in the same container format, so that
# python-can's reader (the oracle) reads them too.

OBJ_BASE = struct.Struct("<4sHHLL")
OBJ_V1 = struct.Struct("<LHHQ")
OBJ_V2 = struct.Struct("<LBxHQ8x")


def blf_object(obj_type: int, body: bytes, ticks: int = 0, version: int = 1, ten_us: bool = False, pad: bool = True) -> bytes:
    """One BLF object: base header, v1 or v2 header, body, padding (size % 4 bytes, as python-can writes)."""
    head = OBJ_V1.pack(1 if ten_us else 2, 0, 0, ticks) if version == 1 else OBJ_V2.pack(1 if ten_us else 2, 0, 0, ticks)
    size = OBJ_BASE.size + len(head) + len(body)
    return OBJ_BASE.pack(b"LOBJ", OBJ_BASE.size + len(head), version, size, obj_type) + head + body + (b"\0" * (size % 4) if pad else b"")


def can_message(channel: int, arb: int, data: bytes, *, ext: bool = False, remote: bool = False, tx: bool = False, dlc: int | None = None) -> bytes:
    flags = (0x80 if remote else 0) | (1 if tx else 0)
    return struct.pack("<HBBL8s", channel, flags, len(data) if dlc is None else dlc, arb | (0x80000000 if ext else 0), data)


def can_fd_message(channel: int, arb: int, data: bytes, dlc: int, *, ext=False, brs=False, esi=False, tx=False, remote=False) -> bytes:
    fd = 1 | (2 if brs else 0) | (4 if esi else 0)
    return struct.pack(
        "<HBBLLBBB5x64s", channel, (0x80 if remote else 0) | (1 if tx else 0), dlc, arb | (0x80000000 if ext else 0), 0, 0, fd, len(data), data
    )


def can_fd_message_64(
    channel: int,
    arb: int,
    data: bytes,
    dlc: int,
    *,
    valid: int | None = None,
    ext=False,
    brs=False,
    esi=False,
    tx=False,
    remote=False,
    fd=True,
    ext_off=0,
) -> bytes:
    flags = (0x10 if remote else 0) | (0x1000 if fd else 0) | (0x2000 if brs else 0) | (0x4000 if esi else 0)
    valid = len(data) if valid is None else valid
    return (
        struct.pack("<BBBBLLLLLLLHBBL", channel, dlc, valid, 0, arb | (0x80000000 if ext else 0), 0, flags, 0, 0, 0, 0, 0, 1 if tx else 0, ext_off, 0)
        + data
    )


def can_error_ext(channel: int, arb: int, data: bytes, dlc: int) -> bytes:
    return struct.pack("<HHLBBBxLLH2x8s", channel, 0, 0, 0, 0, dlc, 0, arb, 0, data)


def blf_file(
    path: Path, objects: list[bytes], *, container: int = 128 * 1024, method: int = 2, start: float | None = T0, extra_top: bytes = b""
) -> Path:
    """A BLF of these objects (already serialised) in log containers of `container` uncompressed bytes."""
    from can.io.blf import FILE_HEADER_SIZE, FILE_HEADER_STRUCT, LOG_CONTAINER_STRUCT, timestamp_to_systemtime

    stream = b"".join(objects)
    body = bytearray()
    for a in range(0, len(stream), container):
        raw = stream[a : a + container]
        data = zlib.compress(raw) if method == 2 else raw
        size = OBJ_BASE.size + LOG_CONTAINER_STRUCT.size + len(data)
        body += OBJ_BASE.pack(b"LOBJ", OBJ_BASE.size, 1, size, 10) + LOG_CONTAINER_STRUCT.pack(method, len(raw)) + data + b"\0" * (size % 4)
    body += extra_top
    total = FILE_HEADER_SIZE + len(body)
    header = [b"LOGG", FILE_HEADER_SIZE, 5, 0, 0, 0, 2, 6, 8, 1, total, len(stream), len(objects), 0]
    header += [*timestamp_to_systemtime(start), *timestamp_to_systemtime(start)]
    head = FILE_HEADER_STRUCT.pack(*header)
    Path(path).write_bytes(head + b"\0" * (FILE_HEADER_SIZE - len(head)) + bytes(body))
    return Path(path)


def write_same_clock(messages: list[can.Message], path: Path) -> Path:
    """Write with python-can's writer, compensating what it loses of the clock (what pipeline.synth does):

    - BLF: python-can writes no header start before 1990 (a boot clock would read back relative): the
      header's start/stop are patched to the writer's own start (ms) after writing;
    - ASC: python-can dates the trigger block with t0 truncated to the ms but counts event times from the
      exact t0: an event at the truncated start, written first, makes the events count from there. Dates in UTC.
    """
    from can.io.blf import FILE_HEADER_STRUCT

    path = Path(path)
    t0 = messages[0].timestamp
    if path.suffix == ".asc":
        old = os.environ.get("TZ")
        os.environ["TZ"] = "UTC"
        import time

        time.tzset()
        try:
            w = can.ASCWriter(str(path))
            w.log_event("clock start", timestamp=int(t0 * 1000) / 1000)
            for m in messages:
                w.on_message_received(m)
            w.stop()
        finally:
            if old is None:
                os.environ.pop("TZ", None)
            else:
                os.environ["TZ"] = old
            time.tzset()
        return path
    write(messages, path)
    if path.suffix == ".blf":
        from datetime import datetime, timezone

        raw = bytearray(path.read_bytes())
        header = list(FILE_HEADER_STRUCT.unpack_from(raw))
        start = datetime.fromtimestamp(int(t0 * 1000) / 1000, timezone.utc)
        st = [start.year, start.month, start.isoweekday() % 7, start.day, start.hour, start.minute, start.second, start.microsecond // 1000]
        if header[14] == 0:  # python-can dropped it (before 1990)
            header[14:22] = st
            header[22:30] = st
            raw[: FILE_HEADER_STRUCT.size] = FILE_HEADER_STRUCT.pack(*header)
            path.write_bytes(bytes(raw))
    return path


# --------------------------------------------------------------------------- large logs, written in bulk
# For the memory tests: many frames quickly (numpy, no can.Message per frame), the oracle returned beside the file
# as aggregates (count, sums, first/last timestamp), since a log large enough to measure memory on is too slow
# to hold as python-can objects.

_CAN_MESSAGE_V1 = np.dtype(
    {
        "names": ["sig", "hsize", "hver", "osize", "otype", "flags", "client", "ver", "ticks", "chan", "fl", "dlc", "id", "data"],
        "formats": ["S4", "<u2", "<u2", "<u4", "<u4", "<u4", "<u2", "<u2", "<u8", "<u2", "u1", "u1", "<u4", ("u1", 8)],
        "offsets": [0, 4, 6, 8, 12, 16, 20, 22, 24, 32, 34, 35, 36, 40],
        "itemsize": 48,
    }
)


def _bulk_frames(k: int, per: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block k of a 1 kHz-ish classic-CAN recording: ns offsets, IDs (standard), channel (0/1), 8-byte payloads."""
    j = np.arange(per, dtype=np.int64) + k * per
    t_ns = j * 1_000_000 + rng.integers(0, 500_000, per)
    ids = rng.integers(0, 0x800, per).astype(np.uint32)
    chan = (j % 2).astype(np.uint16)
    data = rng.integers(0, 256, (per, 8), dtype=np.uint8)
    return t_ns, ids, chan, data


def _oracle_add(oracle: dict, t: np.ndarray, ids: np.ndarray, data: np.ndarray) -> None:
    oracle["frames"] += len(ids)
    oracle["id_sum"] += int(ids.sum(dtype=np.int64))
    oracle["byte_sum"] += int(data.sum(dtype=np.int64))
    oracle["first"] = float(t[0]) if oracle["first"] is None else oracle["first"]
    oracle["last"] = float(t[-1])


def big_blf(path: Path, n_frames: int, seed: int = 0, container: int = 128 * 1024) -> dict:
    """A BLF of n_frames CAN_MESSAGE objects in zlib containers, written block by block; returns the oracle."""
    from can.io.blf import FILE_HEADER_SIZE, FILE_HEADER_STRUCT, LOG_CONTAINER_STRUCT, systemtime_to_timestamp, timestamp_to_systemtime

    rng = np.random.default_rng(seed)
    oracle: dict = {"frames": 0, "id_sum": 0, "byte_sum": 0, "first": None, "last": None}
    per = 50_000
    uncompressed = 0
    start = systemtime_to_timestamp(timestamp_to_systemtime(T0))  # the header holds whole milliseconds
    with open(path, "wb") as f:
        f.write(b"\0" * FILE_HEADER_SIZE)
        tail = b""
        for k in range(-(-n_frames // per)):
            n = min(per, n_frames - k * per)
            t_ns, ids, chan, data = _bulk_frames(k, per, rng)
            t_ns, ids, chan, data = t_ns[:n], ids[:n], chan[:n], data[:n]
            rec = np.zeros(n, _CAN_MESSAGE_V1)
            rec["sig"], rec["hsize"], rec["hver"], rec["osize"], rec["otype"], rec["flags"] = b"LOBJ", 32, 1, 48, 1, 2
            rec["ticks"], rec["chan"], rec["dlc"], rec["id"], rec["data"] = t_ns, chan + 1, 8, ids, data
            _oracle_add(oracle, start + t_ns / 1e9, ids, data)
            raw = tail + rec.tobytes()
            whole = len(raw) // container * container
            if k == -(-n_frames // per) - 1:
                whole = len(raw)
            for a in range(0, whole, container):
                piece = raw[a : a + container]
                comp = zlib.compress(piece, 1)
                size = OBJ_BASE.size + LOG_CONTAINER_STRUCT.size + len(comp)
                f.write(OBJ_BASE.pack(b"LOBJ", OBJ_BASE.size, 1, size, 10) + LOG_CONTAINER_STRUCT.pack(2, len(piece)) + comp + b"\0" * (size % 4))
                uncompressed += len(piece)
            tail = raw[whole:]
        total = f.tell()
        header = [b"LOGG", FILE_HEADER_SIZE, 5, 0, 0, 0, 2, 6, 8, 1, total, uncompressed, n_frames, 0]
        header += [*timestamp_to_systemtime(T0), *timestamp_to_systemtime(T0)]
        f.seek(0)
        f.write(FILE_HEADER_STRUCT.pack(*header))
    oracle["file_bytes"] = total
    return oracle


def big_candump(path: Path, n_frames: int, seed: int = 0) -> dict:
    """A candump -L log of n_frames classic frames on can0/can1, written block by block; returns the oracle."""
    rng = np.random.default_rng(seed)
    oracle: dict = {"frames": 0, "id_sum": 0, "byte_sum": 0, "first": None, "last": None}
    per = 50_000
    t0_us = int(round(T0 * 1e6))
    with open(path, "w", encoding="ascii", newline="\n") as f:
        for k in range(-(-n_frames // per)):
            n = min(per, n_frames - k * per)
            t_ns, ids, chan, data = (a[:n] for a in _bulk_frames(k, per, rng))
            t_us = t0_us + t_ns // 1000
            _oracle_add(oracle, t_us / 1e6, ids, data)
            hexes = [row.tobytes().hex().upper() for row in data]
            f.writelines(
                f"({u // 1_000_000}.{u % 1_000_000:06d}) can{c} {i:03X}#{h}\n"
                for u, c, i, h in zip(t_us.tolist(), chan.tolist(), ids.tolist(), hexes)
            )
    oracle["file_bytes"] = Path(path).stat().st_size
    return oracle
