"""The synthetic SUV's clean recording read back as a car's logger wrote it: run_synth folders that differ in one
`synth` key, and one message's signals decoded from a drive's BLF with python-can and cantools (the recording's DBC)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest

from pipeline.synth import SynthConfig, run_synth


def synth_runs(factory: pytest.TempPathFactory, base: dict[str, Any], key: str, values: Sequence[Any]) -> dict[Any, tuple[Path, dict]]:
    """value -> (folder, recording) of `run_synth(SynthConfig(**base, key=value))`, each in a folder of its own."""
    out = {}
    for value in values:
        folder = factory.mktemp(f"{key}_{value}")
        out[value] = folder, run_synth(SynthConfig(**base, **{key: value}), folder)
    return out


def decoded(folder: Path, episode: str, message: str, names: Sequence[str]) -> np.ndarray:
    """(frames, 1 + len(names)): each frame of `message` in the clean recording's `episode`, its timestamp and then
    the named signals' physical values (as cantools scales them from the DBC)."""
    db = cantools.database.load_file(str(folder / "suv.dbc"))
    assert isinstance(db, cantools.database.can.Database)
    msg = db.get_message_by_name(message)
    rows = []
    for m in can.LogReader(str(folder / "logs" / f"{episode}.blf")):
        if m.arbitration_id == msg.frame_id:
            signals = msg.decode(bytes(m.data))
            assert isinstance(signals, dict)  # decoded signals (decode's type also allows raw containers)
            values = []
            for n in names:
                v = signals[n]
                assert isinstance(v, int | float)  # a scaled number, not a named value
                values.append(float(v))
            rows.append((m.timestamp, *values))
    return np.array(rows)
