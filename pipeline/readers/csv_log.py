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
            first = f.readline()
            f.seek(0)
            header_row = next(csv.reader(f), None)
    except (OSError, csv.Error) as exc:
        raise LogFormatError(path, f"not a readable CSV ({exc})") from None
    if header_row is not None and '"' not in first:  # a quoted header may span lines: the row reader's job
        header, need, idx = _header(path, header_row, time_column, columns)
        table = _read_columnar(path, len(header), need, idx, time_scale)
        if table is not None:
            return table
    return _read_rows(path, time_column, time_scale, columns)


def _header(path: Path, row: list[str], time_column: str, columns: Sequence[str]) -> tuple[list[str], list[str], dict[str, int]]:
    """The header's names, the columns read (time first) and where each is; a missing one is an error."""
    header = [h.strip() for h in row]
    commented = bool(header) and header[0].startswith("#")
    if commented:  # a commented header line ("# time_s,x_m,..."), as many loggers write
        header[0] = header[0].lstrip("#").strip()
    need = [time_column, *dict.fromkeys(columns)]
    found = {c: _column_index(header, commented, c) for c in need}
    missing = [c for c, j in found.items() if j is None]
    if missing:
        raise LogFormatError(path, f"column(s) {', '.join(missing)} missing from the header (the profile maps them)")
    return header, need, {c: j for c, j in found.items() if j is not None}


def _read_columnar(path: Path, width: int, need: list[str], idx: dict[str, int], time_scale: float) -> CsvTable | None:
    """A CSV whose every row has the header's fields and whose read columns hold only numbers and empty cells,
    through pyarrow's CSV reader (columnar, 20x the row reader); None for any other file: the row reader then
    reads it and counts its damage (a row of other width, text in a number column) as it always has.

    The values equal the row reader's bit for bit: both parse decimals correctly rounded and accept the same
    spellings (nan, inf, 1e3, .5; pyarrow refuses the rest, which sends the file to the row reader), and a
    blank line is a row without a time (garbage) in both."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [f"c{j}" for j in range(width)]
    wanted = sorted(set(idx.values()))
    try:
        raw = path.read_bytes()
        table = pacsv.read_csv(
            pa.py_buffer(raw),
            read_options=pacsv.ReadOptions(column_names=names, skip_rows=1, use_threads=False),
            # a file without quotes has no newline inside a value: the parser's quicker path (a fifth of the read)
            parse_options=pacsv.ParseOptions(ignore_empty_lines=False, newlines_in_values=b'"' in raw),
            convert_options=pacsv.ConvertOptions(
                column_types={names[j]: pa.float64() for j in wanted},
                include_columns=[names[j] for j in wanted],
                null_values=[""],
                quoted_strings_can_be_null=True,
            ),
        )
    except (pa.ArrowInvalid, OSError):
        return None
    if not table.num_rows:
        return None
    values: dict[int, np.ndarray] = {}
    empty_at: dict[int, np.ndarray] = {}
    for j in wanted:
        col = table.column(names[j])
        v = np.asarray(col.to_numpy(zero_copy_only=False), np.float64)
        if not col.null_count and _maybe_integers_with_minus_zero(v):
            return None
        values[j] = v
        empty_at[j] = np.asarray(col.is_null().to_numpy(zero_copy_only=False), bool)
    t = values[idx[need[0]]] * time_scale
    t_ok = np.isfinite(t)
    if not t_ok.any():  # no row with a time: the row reader says why (only a header, blank lines, ...)
        return None
    cols: dict[str, np.ndarray] = {}
    bad: dict[str, int] = {}
    empty: dict[str, int] = {}
    for c in need[1:]:
        v = values[idx[c]][t_ok]
        nonempty = ~empty_at[idx[c]][t_ok]
        bad[c] = int((~np.isfinite(v) & nonempty).sum())
        empty[c] = int((~nonempty).sum())
        cols[c] = v
    line = np.flatnonzero(t_ok).astype(np.int64) + 2
    return CsvTable(line, t[t_ok], cols, int((~t_ok).sum()), bad, empty)


def _maybe_integers_with_minus_zero(v: np.ndarray) -> bool:
    """A column of whole numbers holding -0.0: `pandas.to_numeric` reads a column of integers ("-0", "12") as
    integers, where "-0" is 0.0, while "-0.0" in a column of decimals stays -0.0; the text, not the value, says
    which, so the row reader decides."""
    zero = v == 0
    if not (zero & np.signbit(v)).any():
        return False
    with np.errstate(invalid="ignore"):
        return bool(np.all(np.isfinite(v) & (v == np.floor(v))))


def _read_rows(path: Path, time_column: str, time_scale: float, columns: Sequence[str]) -> CsvTable:
    """Any CSV, row by row (the standard library's reader, `pandas.to_numeric` of each stripped cell)."""
    import pandas as pd

    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
            rows = list(csv.reader(f))
    except (OSError, csv.Error) as exc:
        raise LogFormatError(path, f"not a readable CSV ({exc})") from None
    if not rows:
        raise LogFormatError(path, "empty CSV (no header)")
    header, need, idx = _header(path, rows[0], time_column, columns)
    width = len(header)
    body = rows[1:]
    if not any(body):
        raise LogFormatError(path, "no data rows: the CSV has only its header")
    good = [i for i, r in enumerate(body) if len(r) == width]
    if not good:
        raise LogFormatError(path, f"no data row has the header's {width} fields (all {len(body)} rows after the header are garbage)")
    garbage = len(body) - len(good)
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
