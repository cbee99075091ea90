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
