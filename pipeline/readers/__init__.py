"""Log readers: one module per source kind, one registry keyed by file suffix.

- `registry`: `READERS`, file suffix -> `Reader` (its kind, python-can's reader, the fast reader where one
  exists), and the factory over it: `iter_can_log` (a CAN log in bounded chunks) and `read_can_log` (whole),
  `kind_of(path)` (which kind a file is), `find_logs` (the logs in a folder), `log_stem` (a log's output name);
- `can_log`: every format python-can's LogReader reads (.asc, .blf, .log, .trc, .mf4, .db, python-can .csv,
  and their .gz forms), frames -> `FrameBatch`, with the read statistics (`ReadStats`, `classify_time_base`);
- `fast`: the numpy readers (candump .log, BLF) registered for their suffixes; they hand over to python-can,
  never silently;
- `csv_log`: CSV exports whose columns a vehicle profile maps;
- `frames`: `FrameBatch`, the columns every CAN reader returns.
"""

from __future__ import annotations

from pipeline.readers.can_log import DEFAULT_CHUNK_FRAMES, TIME_BASES, ReadStats, classify_time_base, empty_log_problem
from pipeline.readers.csv_log import CsvTable, is_python_can_csv, read_csv_log
from pipeline.readers.frames import FrameBatch, concat, from_messages, to_messages
from pipeline.readers.registry import READERS, FastReader, Reader, find_logs, iter_can_log, kind_of, log_stem, read_can_log

__all__ = [
    "DEFAULT_CHUNK_FRAMES",
    "READERS",
    "TIME_BASES",
    "CsvTable",
    "FastReader",
    "FrameBatch",
    "ReadStats",
    "Reader",
    "classify_time_base",
    "concat",
    "empty_log_problem",
    "find_logs",
    "from_messages",
    "is_python_can_csv",
    "iter_can_log",
    "kind_of",
    "log_stem",
    "read_can_log",
    "read_csv_log",
    "to_messages",
]
