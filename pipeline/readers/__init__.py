"""Log readers: one module per source kind, one registry keyed by file suffix.

- `can_log`: every format python-can's LogReader reads (.asc, .blf, .log, .trc,
  .mf4, .db, python-can .csv, and their .gz forms), frames -> `FrameBatch`, whole
  (`read_can_log`) or in bounded chunks (`iter_can_log`); the fast readers of
  `fast` (candump .log, BLF) sit behind it and hand over to python-can, never silently;
- `csv_log`: CSV exports whose columns a vehicle profile maps.

`kind_of(path)` says which one a file needs; `find_logs` lists the logs in a folder.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import LogFormatError
from pipeline.readers import fast as _fast  # noqa: F401  (registers the fast readers behind iter_can_log)
from pipeline.readers.can_log import (
    DEFAULT_CHUNK_FRAMES,
    TIME_BASES,
    ReadStats,
    can_suffixes,
    classify_time_base,
    empty_log_problem,
    iter_can_log,
    read_can_log,
)
from pipeline.readers.csv_log import CsvTable, is_python_can_csv, read_csv_log
from pipeline.readers.frames import FrameBatch, concat, from_messages, to_messages

# suffix -> source kind; ".csv" is resolved by its header (python-can's own CSV is a CAN log)
READERS: dict[str, str] = {**{s: "can" for s in can_suffixes()}, ".csv": "table"}


def _suffix(path: Path) -> str:
    suffixes = [s.lower() for s in path.suffixes]
    if len(suffixes) >= 2 and suffixes[-1] == ".gz":
        return suffixes[-2]
    return suffixes[-1] if suffixes else ""


def kind_of(path: str | Path) -> str:
    """'can' or 'table' for a log file, or a LogFormatError for an unknown suffix."""
    path = Path(path)
    suffix = _suffix(path)
    kind = READERS.get(suffix)
    if kind is None:
        raise LogFormatError(path, f"unknown log format {suffix or '(no suffix)'!r} (known: {', '.join(sorted(READERS))})")
    if suffix == ".csv" and not path.name.lower().endswith(".gz") and is_python_can_csv(path):
        return "can"
    return kind


def find_logs(path: str | Path) -> list[Path]:
    """The log files at `path`: the file itself, or every file with a known suffix in the folder (recursive, sorted)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise LogFormatError(path, "no such log file or folder")
    logs = sorted(p for p in path.rglob("*") if p.is_file() and _suffix(p) in READERS)
    if not logs:
        raise LogFormatError(path, f"no logs found (suffixes: {', '.join(sorted(READERS))})")
    return logs


def log_stem(log: str | Path) -> str:
    """Output name of a log: its name without the format suffix and a .gz (a.b.blf.gz -> a.b); the one rule of ingest, replay and drives."""
    name = Path(log).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    return Path(name).stem


__all__ = [
    "DEFAULT_CHUNK_FRAMES",
    "READERS",
    "TIME_BASES",
    "CsvTable",
    "FrameBatch",
    "ReadStats",
    "classify_time_base",
    "concat",
    "empty_log_problem",
    "find_logs",
    "from_messages",
    "iter_can_log",
    "kind_of",
    "log_stem",
    "read_can_log",
    "read_csv_log",
    "to_messages",
]
