"""Writing frames to CAN log files with python-can, one writer per format (registry by suffix).

python-can's writers stamp some headers from the wall clock or the absolute
output path (ASC's `date` line, TRC's path line); these are rewritten from the
data afterwards so that the same frames always give the same bytes. ASC dates
are written in UTC (python-can would use the machine's time zone). A log on a
boot clock (first frame before 1990) keeps it in every format: python-can's BLF
writer leaves such a start out of the header (the file would read back relative
to its first frame), so the header's start and stop are written afterwards as
the 1970 dates a logger without a real-time clock stamps.

Every recording starts on a whole millisecond (the synth's first frame): ASC and
BLF headers hold milliseconds, so a start between them would shift the times
read back.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

import can
from can.io.blf import FILE_HEADER_STRUCT

from pipeline.errors import ConfigError
from pipeline.synth.sensors import Frames

WRITERS: dict[str, type] = {
    "blf": can.BLFWriter,
    "asc": can.ASCWriter,
    "log": can.CanutilsLogWriter,
    "trc": can.TRCWriter,
}


def _fix_asc(path: Path, t0: float) -> None:
    # The `date` line comes from datetime.now(), python-can's `Begin Triggerblock` line from the
    # first frame in the machine's time zone: both become the first frame's time in UTC.
    lines = path.read_text().split("\n")
    dt = datetime.fromtimestamp(t0, timezone.utc)
    stamp = dt.strftime(can.ASCWriter.FORMAT_DATE.format(dt.microsecond // 1000 % 1000))
    lines[0] = f"date {stamp}"
    block = next(i for i, line in enumerate(lines) if line.startswith("Begin Triggerblock "))
    lines[block] = f"Begin Triggerblock {stamp}"
    path.write_text("\n".join(lines))


EPOCH_CLOCK_MIN = 631152000.0  # [s] 1990-01-01: python-can's BLF writer takes earlier starts for no date


def _systemtime(t: float) -> tuple[int, ...]:
    dt = datetime.fromtimestamp(round(t, 3), timezone.utc)
    return (dt.year, dt.month, dt.isoweekday() % 7, dt.day, dt.hour, dt.minute, dt.second, dt.microsecond // 1000)


def _fix_blf(path: Path, t0: float, t1: float) -> None:
    # the writer counts object times from int(t0 * 1000) / 1000 and stores t1 as the stop
    with open(path, "r+b") as f:
        header = list(FILE_HEADER_STRUCT.unpack(f.read(FILE_HEADER_STRUCT.size)))
        header[14:22] = _systemtime(int(t0 * 1000) / 1000)
        header[22:30] = _systemtime(t1)
        f.seek(0)
        f.write(FILE_HEADER_STRUCT.pack(*header))


def _fix_trc(path: Path) -> None:
    with open(path, newline="") as f:  # keep the CRLF line ends TRCWriter wrote
        text = f.read()
    with open(path, "w", newline="") as f:
        f.write(text.replace(f";   {os.path.abspath(str(path))}", f";   {path.name}", 1))


def write_log(frames: Frames, path: Path, fmt: str) -> None:
    """Write `frames` to `path` in format `fmt` (a key of `WRITERS`)."""
    if fmt not in WRITERS:
        raise ConfigError(f"synth.format: unknown log format {fmt!r} (known: {', '.join(WRITERS)})")
    writer = WRITERS[fmt](str(path))
    payload = frames.data.tobytes()
    n = frames.t.size
    t = frames.t.tolist()
    ids = frames.can_id.tolist()
    ext = frames.extended.tolist()
    channel = frames.channel.tolist() if frames.channel is not None else [0] * n
    rx = frames.rx.tolist() if frames.rx is not None else [True] * n
    try:
        for i in range(n):
            writer.on_message_received(
                can.Message(
                    timestamp=t[i],
                    arbitration_id=ids[i],
                    is_extended_id=ext[i],
                    dlc=8,
                    data=payload[8 * i : 8 * i + 8],
                    channel=channel[i],
                    is_rx=rx[i],
                    check=False,
                )
            )
    finally:
        writer.stop()
    if fmt == "blf" and n and frames.t[0] < EPOCH_CLOCK_MIN:
        _fix_blf(path, float(frames.t[0]), float(frames.t[-1]))
    elif fmt == "asc":
        _fix_asc(path, float(frames.t[0]))
    elif fmt == "trc":
        _fix_trc(path)
