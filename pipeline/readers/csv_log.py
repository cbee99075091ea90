"""CSV logs whose columns a vehicle profile maps (`channels.*.columns`, `csv.time`).

One row is one sample of every mapped column. Rows that do not parse (wrong
number of fields, a time that is not a number) are counted as `garbage_line`;
a cell that is not a number (a literal `nan` included) is a missing sample of
that column, counted as `bad_value` per column, and an empty cell (a sparse
export's "no sample") as `empty_value` per column. A python-can CSV (its own header) is a CAN log instead:
`is_python_can_csv` tells them apart.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import LogFormatError

PYTHON_CAN_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"


def is_python_can_csv(path: str | Path) -> bool:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            return f.readline().strip().replace(" ", "") == PYTHON_CAN_HEADER
    except OSError as exc:
        raise LogFormatError(path, f"cannot read ({exc.strerror})") from None


@dataclass(frozen=True)
class CsvTable:
    line: np.ndarray  # (M,) int64 file line number of each kept row (1 = header)
    t: np.ndarray  # (M,) float64 [s]
    columns: dict[str, np.ndarray]  # name -> (M,) float64, NaN where a cell did not parse
    garbage_lines: int = 0
    bad_values: dict[str, int] = field(default_factory=dict)
    empty_values: dict[str, int] = field(default_factory=dict)  # empty cells per column (NaN in `columns`)


def read_csv_log(path: str | Path, time_column: str, time_scale: float, columns: Sequence[str]) -> CsvTable:
    """The time column (times `time_scale` -> seconds) and the named columns of a CSV log."""
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(path, "log file not found")
    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:  # -sig: a UTF-8 BOM (Excel's) is no part of the header
            rows = list(csv.reader(f))
    except (OSError, csv.Error) as exc:
        raise LogFormatError(path, f"not a readable CSV ({exc})") from None
    if not rows:
        raise LogFormatError(path, "empty CSV (no header)")
    header = [h.strip() for h in rows[0]]
    commented = bool(header) and header[0].startswith("#")
    if commented:  # a commented header line ("# time_s,x_m,..."), as many loggers write
        header[0] = header[0].lstrip("#").strip()
    need = [time_column, *dict.fromkeys(columns)]
    found = {c: _column_index(header, commented, c) for c in need}
    missing = [c for c, j in found.items() if j is None]
    if missing:
        raise LogFormatError(path, f"column(s) {', '.join(missing)} missing from the header (the profile maps them)")
    width = len(header)
    body = rows[1:]
    if not any(body):
        raise LogFormatError(path, "no data rows: the CSV has only its header")
    good = [i for i, r in enumerate(body) if len(r) == width]
    if not good:
        raise LogFormatError(path, f"no data row has the header's {width} fields (all {len(body)} rows after the header are garbage)")
    garbage = len(body) - len(good)
    idx = {c: j for c, j in found.items() if j is not None}  # every one (missing ones were refused above)
    frame = pd.DataFrame({c: [body[i][idx[c]] for i in good] for c in need})
    t = pd.to_numeric(frame[time_column].str.strip(), errors="coerce").to_numpy(np.float64) * time_scale
    t_ok = np.isfinite(t)
    garbage += int((~t_ok).sum())
    cols: dict[str, np.ndarray] = {}
    bad: dict[str, int] = {}
    empty: dict[str, int] = {}
    for c in need[1:]:
        raw = frame[c].str.strip()
        v = pd.to_numeric(raw, errors="coerce").to_numpy(np.float64)[t_ok]
        # an empty cell is "no sample" (sparse exports), text that is not a number is damage: both counted, apart
        nonempty = (raw != "").to_numpy()[t_ok]
        bad[c] = int((~np.isfinite(v) & nonempty).sum())
        empty[c] = int((~nonempty).sum())
        cols[c] = v
    line = np.asarray(good, np.int64)[t_ok] + 2
    return CsvTable(line, t[t_ok], cols, garbage, bad, empty)


def _column_index(header: list[str], commented: bool, name: str) -> int | None:
    """Where a profile's column is: by its name, or, for the first column of a commented header, by the name as
    the header writes it (`# time(s)`: v1 profiles named it so before the reader dropped the `# `)."""
    if name in header:
        return header.index(name)
    if commented and name.startswith("#") and name.lstrip("#").strip() == header[0]:
        return 0
    return None
