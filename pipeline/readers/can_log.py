"""CAN logs in every format python-can's LogReader reads (its suffix registry, `.gz` too).

python-can does the parsing; this module only wraps it so that a bad file ends
in a one-line `LogFormatError` naming the file and where it broke, and so that
what the reader passes over is counted rather than lost silently:

- text formats (ASC, candump .log, TRC, python-can CSV): a line-counting file
  wrapper gives the line number of a line that makes the reader raise, and the
  number of lines it skipped (headers, comments, events it does not support,
  garbage: python-can's ASC and TRC readers skip what they cannot parse);
- BLF: the header records the file size and object count that the writer saw;
  a file shorter than its header says is truncated (python-can would stop
  silently at the last complete object).
"""

from __future__ import annotations

import gzip
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from can.io.generic import TextIOMessageReader
from can.io.player import MESSAGE_READERS

from pipeline.errors import LogFormatError
from pipeline.readers.frames import FrameBatch, from_messages

# Exceptions python-can's readers raise on malformed input (BLFParseError is a Exception subclass
# with no common base, so it is caught by name below).
_PARSE_ERRORS = (ValueError, IndexError, KeyError, struct.error, zlib.error, EOFError, UnicodeDecodeError, OSError)


@dataclass
class ReadStats:
    """What a reader saw besides the frames it returned."""

    lines_skipped: int = 0  # text formats: lines python-can passed over without yielding a frame
    truncated: bool = False  # BLF: file shorter than its header says (only with allow_truncated)
    notes: list[str] = field(default_factory=list)


class _CountingText:
    """A text file whose iteration counts lines, so errors can name the line."""

    def __init__(self, f: Any) -> None:
        self._f = f
        self.lineno = 0

    def __iter__(self) -> _CountingText:
        return self

    def __next__(self) -> str:
        line = next(self._f)
        self.lineno += 1
        return line

    def readline(self, *args: Any) -> str:
        line = self._f.readline(*args)
        if line:
            self.lineno += 1
        return line

    def read(self, *args: Any) -> str:
        return self._f.read(*args)

    def close(self) -> None:
        self._f.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


# python-can's ASC reader reports times relative to the file start unless told
# otherwise; the pipeline's grid needs absolute times (docs/contracts.md).
_READER_KWARGS: dict[str, dict[str, Any]] = {".asc": {"relative_timestamp": False}}


def can_suffixes() -> tuple[str, ...]:
    """Suffixes python-can reads (plugins included), lower case with the dot."""
    return tuple(sorted(MESSAGE_READERS))


def _real_suffix(path: Path) -> tuple[str, bool]:
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        if len(suffixes) < 2:
            raise LogFormatError(path, "a .gz log must name its format, e.g. .asc.gz")
        return suffixes[-2], True
    return (suffixes[-1] if suffixes else ""), False


def read_can_log(path: str | Path, allow_truncated: bool = False) -> tuple[FrameBatch, ReadStats]:
    """All frames of a CAN log, in file order, and the read statistics."""
    path = Path(path)
    suffix, gz = _real_suffix(path)
    reader_cls = MESSAGE_READERS.get(suffix)
    if reader_cls is None:
        raise LogFormatError(path, f"unknown log format {suffix!r} (python-can reads {', '.join(can_suffixes())})")
    if not path.is_file():
        raise LogFormatError(path, "log file not found")
    stats = ReadStats()
    text = issubclass(reader_cls, TextIOMessageReader)
    counting: _CountingText | None = None
    n_yielded = 0

    def counted(reader: Any) -> Iterator:
        nonlocal n_yielded
        for m in reader:
            n_yielded += 1
            yield m

    reader: Any = None
    try:
        if text:
            raw = gzip.open(path, "rt", encoding="utf-8", errors="replace") if gz else open(path, encoding="utf-8", errors="replace")
            counting = _CountingText(raw)
            reader = reader_cls(counting, **_READER_KWARGS.get(suffix, {}))
        else:
            reader = reader_cls(gzip.open(path, "rb") if gz else path, **_READER_KWARGS.get(suffix, {}))
        with reader:
            if suffix == ".blf":
                _check_blf_size(path, reader, stats, allow_truncated, gz)
            batch = from_messages(counted(reader))
    except LogFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - python-can's parse errors have no common base
        if not isinstance(exc, _PARSE_ERRORS) and type(exc).__name__ not in ("BLFParseError", "MdfException"):
            raise
        raise LogFormatError(path, _where(suffix, counting, reader, n_yielded) + _describe(exc)) from None
    if counting is not None:
        stats.lines_skipped = max(0, counting.lineno - n_yielded)
    return batch, stats


def _where(suffix: str, counting: _CountingText | None, reader: Any, n: int) -> str:
    if counting is not None:
        return f"line {counting.lineno}: "
    pos = None
    try:
        pos = reader.file.tell()
    except Exception:  # noqa: BLE001 - position is a courtesy in the message
        pass
    kind = suffix.lstrip(".").upper() or "log"
    return f"corrupt {kind} after {n} frames" + (f" (near byte {pos})" if pos is not None else "") + ": "


def _describe(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}" + (f" ({msg})" if msg else "")


def _check_blf_size(path: Path, reader: Any, stats: ReadStats, allow_truncated: bool, gz: bool) -> None:
    if gz:
        return
    expected = int(getattr(reader, "file_size", 0) or 0)
    actual = path.stat().st_size
    if expected and actual < expected:
        problem = f"truncated BLF: header says {expected} bytes, file has {actual} (cut at byte {actual})"
        if not allow_truncated:
            raise LogFormatError(path, problem)
        stats.truncated = True
        stats.notes.append(problem)
