"""A known drive as a CSV export (the columns a vehicle profile maps), the CSV twin of tests.helpers.drive."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from tests.helpers.drive import T0, truth

COLUMNS = {"x": "pos_e", "y": "pos_n", "yaw": "yaw_rad", "vx": "v_long", "vy": "v_lat", "yaw_rate": "r", "steer": "swa", "pedal": "ped"}


def write_csv_drive(path: Path, duration_s: float = 3.0, rate_s: float = 0.01, bom: bool = False) -> Path:
    """The drive of tests.helpers.drive.truth sampled every `rate_s`, time in ms (column time_ms)."""
    t = T0 + np.arange(0.0, duration_s, rate_s)
    tr = truth(t)
    df = pd.DataFrame({"time_ms": t * 1000.0, **{n: tr[c] for c, n in COLUMNS.items()}})
    text = df.to_csv(index=False, float_format="%.9f")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def write_csv_profile(path: Path) -> Path:
    prof = {
        "name": "csv-car",
        "longitudinal": "pedal",
        "gap": 0.1,
        "channels": {c: {"columns": [n], "max_age": 0.05} for c, n in COLUMNS.items()},
        "csv": {"time": {"column": "time_ms", "scale": 0.001}},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(prof))
    return path
