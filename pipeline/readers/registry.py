"""The reader registry: file suffix -> `Reader` (which kind of source, python-can's reader, the fast reader where
one exists), and the factory over it (`iter_can_log` / `read_can_log` for CAN logs; `kind_of`, `find_logs`).

Every format python-can's LogReader reads is registered under its suffix with python-can's reader class (its
`can.io.player.MESSAGE_READERS` entry, plugins included); the fast readers of `pipeline.readers.fast` are named
here, by hand, for their suffixes. `.csv` is a table (`csv_log`) unless its header is python-can's own, then a
CAN log: `kind_of` reads the header.

The table is built on first use, and without importing python-can: `import can` loads asammdf and sympy (for its
MF4 reader, ~2.5 s), which listing logs and the fast BLF and candump readers never need. The suffixes are python-can's
built-in readers' (named here; tests/readers/test_registry.py holds them equal to python-can's) and its
`can.io.message_reader` plugins' entry points, which python-can's own table adds; `Reader.python_can` imports the
class where a file is read through it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, MutableMapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

from pipeline.errors import LogFormatError
from pipeline.readers.can_log import DEFAULT_CHUNK_FRAMES, ReadStats, can_suffixes, finish_time_base, python_can_chunks, real_suffix, zone
from pipeline.readers.csv_log import CsvTable, is_python_can_csv, read_csv_log
from pipeline.readers.fast.blf import blf_chunks
from pipeline.readers.fast.candump import candump_chunks
from pipeline.readers.frames import FrameBatch, concat

if TYPE_CHECKING:
    from can.io.generic import MessageReader


class FastReader(Protocol):
    """A fast chunk reader: the file's frames as batches (any sizes; the factory rechunks), `stats` filled as it goes.
    Whatever it does not handle it hands to python-can (`can_log.python_can_fallback`), never silently."""

    def __call__(self, path: Path, chunk_frames: int, stats: ReadStats, *, allow_truncated: bool, time_zone: str | None) -> Iterator[FrameBatch]: ...


TableReader = Callable[..., CsvTable]  # (path, time_column, time_scale, columns) -> the mapped columns


@dataclass(frozen=True)
class Reader:
    """How files of one suffix are read."""

    kind: Literal["can", "table"]  # a CAN log (frames) or a table whose columns a profile maps
    python_can_suffix: str | None  # the suffix python-can reads it under (None: python-can does not read it)
    fast: FastReader | None = None  # the numpy reader used in its place (plain files; python-can where it hands over)
    table: TableReader | None = None  # the table reader (kind "table")

    @property
    def python_can(self) -> type[MessageReader] | None:
        """python-can's reader class (its MESSAGE_READERS entry; importing python-can on first use)."""
        if self.python_can_suffix is None:
            return None
        from can.io.player import MESSAGE_READERS

        return MESSAGE_READERS[self.python_can_suffix]


# python-can's built-in readers, by suffix: the keys of can.io.player.MESSAGE_READERS before its plugins
PYTHON_CAN_BUILTIN = (".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc")


def _build() -> dict[str, Reader]:
    plugins = [ep.name for ep in entry_points(group="can.io.message_reader")]  # as python-can's MESSAGE_READERS adds them
    return {
        **{suffix: Reader("can", suffix) for suffix in (*PYTHON_CAN_BUILTIN, *plugins)},
        ".log": Reader("can", ".log", fast=candump_chunks),
        ".blf": Reader("can", ".blf", fast=blf_chunks),
        # a table, unless its header is python-can's own (then python-can's CSVReader reads it as a CAN log: kind_of)
        ".csv": Reader("table", ".csv", table=read_csv_log),
    }


class _Registry(MutableMapping[str, Reader]):
    """The reader table, built on first use (`_build`)."""

    def __init__(self) -> None:
        self._table: dict[str, Reader] | None = None

    @property
    def table(self) -> dict[str, Reader]:
        if self._table is None:
            self._table = _build()
        return self._table

    def __getitem__(self, suffix: str) -> Reader:
        return self.table[suffix]

    def __setitem__(self, suffix: str, reader: Reader) -> None:
        self.table[suffix] = reader

    def __delitem__(self, suffix: str) -> None:
        del self.table[suffix]

    def __iter__(self) -> Iterator[str]:
        return iter(self.table)

    def __len__(self) -> int:
        return len(self.table)


READERS: MutableMapping[str, Reader] = _Registry()


def _suffix(path: Path) -> str:
    suffixes = [s.lower() for s in path.suffixes]
    if len(suffixes) >= 2 and suffixes[-1] == ".gz":
        return suffixes[-2]
    return suffixes[-1] if suffixes else ""


def kind_of(path: str | Path) -> str:
    """'can' or 'table' for a log file, or a LogFormatError for an unknown suffix."""
    path = Path(path)
    suffix = _suffix(path)
    reader = READERS.get(suffix)
    if reader is None:
        raise LogFormatError(path, f"unknown log format {suffix or '(no suffix)'!r} (known: {', '.join(sorted(READERS))})")
    if suffix == ".csv" and not path.name.lower().endswith(".gz") and is_python_can_csv(path):
        return "can"
    return reader.kind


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


def iter_can_log(
    path: str | Path,
    chunk_frames: int = DEFAULT_CHUNK_FRAMES,
    allow_truncated: bool = False,
    time_zone: str | None = "UTC",
    stats: ReadStats | None = None,
    fast: bool = True,
) -> Iterator[FrameBatch]:
    """The frames of a CAN log in file order, as batches of at most `chunk_frames` frames.

    The batches joined are exactly what `read_can_log` returns (the same frames as
    python-can's LogReader). `stats` (optional) is filled as reading goes and is
    complete once the iterator is exhausted. `fast=False` (or the environment variable
    DDK_FAST_READERS=0, e.g. to compare or to rule the fast readers out) forces python-can's readers.
    """
    path = Path(path)
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be >= 1, not {chunk_frames}")
    suffix, gz = real_suffix(path)
    reader = READERS.get(suffix)
    if reader is None or reader.python_can_suffix is None:
        raise LogFormatError(path, f"unknown log format {suffix!r} (python-can reads {', '.join(can_suffixes())})")
    if not path.is_file():
        raise LogFormatError(path, "log file not found")
    if path.stat().st_size == 0:
        raise LogFormatError(path, "empty file (0 bytes): no CAN frame in it")
    zone(time_zone)  # an unknown zone fails before any reading
    stats = stats if stats is not None else ReadStats()
    stats.format = suffix
    fast_reader = reader.fast if fast and os.environ.get("DDK_FAST_READERS", "1") != "0" else None
    if fast_reader is not None and gz:
        stats.fallback = f"gzipped {suffix}: read by python-can (the fast reader reads plain files)"
        fast_reader = None
    if fast_reader is not None:
        stats.reader = "fast"
        source = fast_reader(path, chunk_frames, stats, allow_truncated=allow_truncated, time_zone=time_zone)
    else:
        source = python_can_chunks(path, suffix, gz, chunk_frames, stats, allow_truncated, time_zone)
    for batch in rechunk(source, chunk_frames):
        stats.observe(batch)
        yield batch
    finish_time_base(stats)
    stats.notes = list(dict.fromkeys(stats.notes))


def rechunk(batches: Iterable[FrameBatch], n: int) -> Iterator[FrameBatch]:
    """The same frames in batches of exactly n (the last one shorter), whatever sizes come in (slices are views)."""
    pending: list[FrameBatch] = []
    have = 0
    for b in batches:
        pos = 0
        if have:
            need = n - have
            if len(b) < need:
                pending.append(b)
                have += len(b)
                continue
            pending.append(b.take(slice(0, need)))
            yield concat(pending)
            pending, have, pos = [], 0, need
        if pos == 0 and len(b) == n:
            yield b
            continue
        while len(b) - pos >= n:
            yield b.take(slice(pos, pos + n))
            pos += n
        if pos < len(b):
            pending, have = [b.take(slice(pos, None))], len(b) - pos
    if have:
        yield concat(pending)


def read_can_log(path: str | Path, allow_truncated: bool = False, time_zone: str | None = "UTC", fast: bool = True) -> tuple[FrameBatch, ReadStats]:
    """All frames of a CAN log, in file order, and the read statistics."""
    stats = ReadStats()
    batches = list(iter_can_log(path, DEFAULT_CHUNK_FRAMES, allow_truncated, time_zone, stats, fast))
    return concat(batches), stats
