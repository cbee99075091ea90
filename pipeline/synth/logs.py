"""Writing frames to CAN log files with python-can, one writer per format (registry by suffix).

python-can's writers stamp some headers from the wall clock or the absolute
output path (ASC's `date` line, TRC's path line); these are rewritten from the
data afterwards so that the same frames always give the same bytes.
"""

from __future__ import annotations

import os
from datetime import datetime
from pathlib import Path

import can

from pipeline.errors import ConfigError
from pipeline.synth.sensors import Frames

WRITERS: dict[str, type] = {
    "blf": can.BLFWriter,
    "asc": can.ASCWriter,
    "log": can.CanutilsLogWriter,
    "trc": can.TRCWriter,
}


def _fix_asc(path: Path, t0: float) -> None:
    # The `date` line comes from datetime.now(); python-can's own `Begin Triggerblock`
    # line is formatted from the first frame (local time), so use the same.
    lines = path.read_text().split("\n", 1)
    dt = datetime.fromtimestamp(t0)
    stamp = dt.strftime(can.ASCWriter.FORMAT_DATE.format(dt.microsecond // 1000 % 1000))
    path.write_text(f"date {stamp}\n{lines[1]}")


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
    try:
        for i in range(n):
            writer.on_message_received(
                can.Message(
                    timestamp=t[i], arbitration_id=ids[i], is_extended_id=ext[i], dlc=8, data=payload[8 * i : 8 * i + 8], channel=0, check=False
                )
            )
    finally:
        writer.stop()
    if fmt == "asc":
        _fix_asc(path, float(frames.t[0]))
    elif fmt == "trc":
        _fix_trc(path)
