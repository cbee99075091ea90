"""CAN logs in every format python-can's LogReader reads (its suffix registry, `.gz` too).

Two paths, one result (`pipeline.readers.registry.iter_can_log` picks one by the suffix's `Reader`):

- the fast readers (`pipeline.readers.fast`: candump `.log`, BLF) parse the file's
  bytes with numpy into `FrameBatch` columns, no Python object per frame;
- python-can's readers do every other format, and whatever a fast reader does not
  handle (it hands over, and says why in `ReadStats.fallback`: never silently).

Both give the same frames as python-can's `LogReader`, frame for frame (tests/readers
verify it on every fixture), and a bad file ends in the same one-line `LogFormatError`
naming the file and where it broke. What a reader passes over is counted, not lost:

- text formats (ASC, candump .log, TRC, python-can CSV): lines that gave no frame
  (headers, comments, events, garbage python-can skips) are `lines_skipped`;
- BLF: objects that are not CAN frames (`skipped_objects`, by type); a file shorter
  than its header says is truncated (python-can would stop silently at the last
  complete object): an error, or with `allow_truncated` the readable part, flagged.
  A damaged log container is an error, where python-can skips it and loses its frames
  (see `blf_container_problem`: a container-shaped top-level object whose type is not
  a container's, or a container of a compression method the format does not define).

The channel (bus) of each frame, as each format names it (FrameBatch.channel/channels):

- BLF, ASC: the file's channel number minus one, as python-can reports it (file
  channel 1 -> 0; python-can's writers write channel c as c + 1);
- TRC: the file's bus number minus one too. python-can's TRC reader reports the
  file's number (1-based) while its writer adds one, so its round trip shifts the
  bus; made 0-based here so that one profile names the same bus in every format.
  A TRC 1.x file without a bus column is bus 0;
- candump .log: the interface name as written (`can0`, `vcan1`; an all-digit name
  is an int, as python-can reports it); error frames carry no channel (None);
- python-can CSV: none (None), the format has no channel column.

Direction (`is_rx`): candump `R`/`T` (no flag: rx), ASC/TRC `Rx`/`Tx`, the BLF
direction bit; python-can CSV has none (rx).

Time (ReadStats.time_base, see `classify_time_base`): each file's clock is reported as
`absolute` (Unix epoch), `relative` (starts near 0) or `boot_clock` (seconds since
some power-up), with where the origin came from. ASC header dates are parsed in the
time zone given (`time_zone`, default UTC), never the machine's. Timestamps that are
NaN, infinite or absurd are passed through unchanged: screening rejects them.
"""

from __future__ import annotations

import functools
import gzip
import math
import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from pipeline.errors import ConfigError, LogFormatError
from pipeline.readers.frames import FrameBatch, from_messages

if TYPE_CHECKING:
    from can.io.asc import ASCReader

# python-can is imported where a file is read through it, not here: `import can` loads asammdf and sympy (for its MF4
# reader, ~2.5 s), which the fast BLF and candump readers never need.

# Exceptions python-can's readers raise on malformed input (BLFParseError is a Exception subclass
# with no common base, so it is caught by name below).
_PARSE_ERRORS = (ValueError, IndexError, KeyError, struct.error, zlib.error, EOFError, UnicodeDecodeError, OSError, OverflowError)

DEFAULT_CHUNK_FRAMES = 1_000_000  # frames per FrameBatch of iter_can_log (about 30 MB of columns for 8-byte frames)

EPOCH_1990 = 631152000.0  # python-can's BLF writer drops header start times before this
EPOCH_2100 = 4102444800.0
RELATIVE_BELOW = 1.0  # [s] a first timestamp below this: the clock counts from the recording's start
TIME_BASES = ("absolute", "relative", "boot_clock", "unknown")


@dataclass
class ReadStats:
    """What a reader saw besides the frames it returned (goes into the ingest report, `read`)."""

    format: str = ""  # the file's format suffix, e.g. ".blf"
    reader: str = "python-can"  # fast | python-can (which produced the frames)
    fallback: str | None = None  # why python-can read a file (or part of it) that a fast reader exists for
    frames: int = 0
    lines_skipped: int = 0  # text formats: lines that gave no frame (headers, comments, events, blank lines)
    lines_by_python_can: int = 0  # fast text readers: odd lines handed to python-can's parser one by one
    skipped_objects: dict[str, int] = field(default_factory=dict)  # BLF: objects that are not CAN frames, by type
    truncated: bool = False  # BLF: file shorter than its header says (only with allow_truncated)
    time_base: str = "unknown"  # absolute | relative | boot_clock | unknown (no plausible timestamp)
    time_origin: str = ""  # where the clock's origin comes from, in words
    time_start: float | None = None  # first plausible timestamp [s]
    time_end: float | None = None  # latest plausible timestamp [s]
    bad_timestamps: int = 0  # NaN, infinite, negative or after 2100: passed on, screening rejects them
    header_start: float | None = None  # BLF header / ASC date / TRC start time [s since epoch], where the file has one
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)

    def observe(self, batch: FrameBatch) -> None:
        """Count a batch the reader is about to yield (frames, time span, implausible stamps)."""
        import numpy as np

        self.frames += len(batch)
        t = batch.timestamp
        ok = np.isfinite(t) & (t >= 0) & (t < EPOCH_2100)
        self.bad_timestamps += int(len(t) - ok.sum())
        if ok.any():
            good = t[ok]
            if self.time_start is None:
                self.time_start = float(good[0])
            hi = float(good.max())
            self.time_end = hi if self.time_end is None else max(self.time_end, hi)


def classify_time_base(first: float | None) -> str:
    """absolute / relative / boot_clock from a clock's first plausible timestamp (None: unknown)."""
    if first is None or not math.isfinite(first):
        return "unknown"
    if EPOCH_1990 <= first < EPOCH_2100:
        return "absolute"
    if 0 <= first < RELATIVE_BELOW:
        return "relative"
    return "boot_clock" if 0 <= first < EPOCH_1990 else "unknown"


def finish_time_base(stats: ReadStats) -> None:
    stats.time_base = classify_time_base(stats.time_start)
    if stats.time_origin:
        return
    stats.time_origin = {
        "absolute": "the frames' timestamps (Unix epoch)",
        "relative": "the frames' timestamps, counted from the start of the recording",
        "boot_clock": "the frames' timestamps, seconds since an unknown origin (a boot or power-up clock)",
        "unknown": "no frame with a plausible timestamp",
    }[stats.time_base]


# --------------------------------------------------------------------------- time zones (ASC dates)


def zone(name: str | None) -> ZoneInfo:
    """The IANA time zone `name` (None: UTC), or a ConfigError naming it."""
    try:
        return ZoneInfo(name or "UTC")
    except (ZoneInfoNotFoundError, ValueError):
        raise ConfigError(f"unknown time zone {name!r} (an IANA name such as UTC or Europe/Berlin)") from None


_MONTHS = {
    **{m: i + 1 for i, m in enumerate(("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"))},
    "Mär": 3,
    "Mai": 5,
    "Okt": 10,
    "Dez": 12,
}
_SHORT_MS = re.compile(r"(\d{1,2}:\d{2}:\d{2})\.(\d{1,2})(?!\d)")
_ASC_DATE_FORMATS = ("%m %d %I:%M:%S.%f %p %Y", "%m %d %I:%M:%S %p %Y", "%m %d %H:%M:%S.%f %Y", "%m %d %H:%M:%S %Y")


def asc_date_to_timestamp(text: str, tz: ZoneInfo) -> float:
    """An ASC `date`/`Begin Triggerblock` date (weekday already removed) as seconds since the epoch, read in `tz`.

    The same formats and (English and German) month names as python-can's ASCReader,
    which reads them in the machine's local time zone instead. A fraction of one to three
    digits is milliseconds: Vector tools write three, python-can's ASCWriter writes the
    milliseconds unpadded ("…:05.7" for 7 ms), which python-can's reader takes for 700 ms.
    """
    for name, number in _MONTHS.items():
        text = text.replace(name, f"{number:02d}")
    text = _SHORT_MS.sub(lambda m: f"{m.group(1)}.{m.group(2).zfill(3)}", text)
    for fmt in _ASC_DATE_FORMATS:
        try:
            return datetime.strptime(text, fmt).replace(tzinfo=tz).timestamp()
        except ValueError:
            continue
    raise ValueError(f"Incompatible datetime string {text}")


@functools.cache
def zoned_asc_reader() -> type[ASCReader]:
    """python-can's ASCReader with its header dates read in a named time zone and the last one kept (a class made on
    first use, so that importing this module does not import python-can)."""
    from can.io.asc import ASCReader

    class ZonedASCReader(ASCReader):
        def __init__(self, file: Any, time_zone: str | None = None, **kwargs: Any) -> None:
            super().__init__(file, **kwargs)
            self._tz = zone(time_zone)
            self.header_start: float | None = None

        def _datetime_to_timestamp(self, datetime_string: str) -> float:  # type: ignore[override]  # python-can's is a staticmethod; ours reads self._tz
            t = asc_date_to_timestamp(datetime_string, self._tz)
            self.header_start = t if self.header_start is None else self.header_start
            return t

    return ZonedASCReader


# --------------------------------------------------------------------------- the python-can path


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


def can_suffixes() -> tuple[str, ...]:
    """Suffixes python-can reads (plugins included), lower case with the dot."""
    from can.io.player import MESSAGE_READERS

    return tuple(sorted(MESSAGE_READERS))


def real_suffix(path: Path) -> tuple[str, bool]:
    """The format suffix of a log and whether it is gzipped (`x.asc.gz` -> ('.asc', True))."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        if len(suffixes) < 2:
            raise LogFormatError(path, "a .gz log must name its format, e.g. .asc.gz")
        return suffixes[-2], True
    return (suffixes[-1] if suffixes else ""), False


def _open_python_can(path: Path, suffix: str, gz: bool, time_zone: str | None) -> tuple[Any, _CountingText | None]:
    from can.io.asc import ASCReader
    from can.io.generic import TextIOMessageReader
    from can.io.player import MESSAGE_READERS

    reader_cls = MESSAGE_READERS[suffix]
    if reader_cls is ASCReader:
        reader_cls = zoned_asc_reader()
    kwargs: dict[str, Any] = {"relative_timestamp": False, "time_zone": time_zone} if reader_cls is zoned_asc_reader() else {}
    if issubclass(reader_cls, TextIOMessageReader):
        raw = gzip.open(path, "rt", encoding="utf-8", errors="replace") if gz else open(path, encoding="utf-8", errors="replace")
        counting = _CountingText(raw)
        return reader_cls(counting, **kwargs), counting
    # python-can types its reader table as type[MessageReader] (a path only), yet BLFReader/MF4Reader take a binary file
    return reader_cls(gzip.open(path, "rb") if gz else path, **kwargs), None  # type: ignore[arg-type]


def python_can_chunks(
    path: Path, suffix: str, gz: bool, chunk_frames: int, stats: ReadStats, allow_truncated: bool, time_zone: str | None, skip: int = 0
) -> Iterator[FrameBatch]:
    """python-can's reader over the file, collected into batches of at most chunk_frames (after `skip` frames)."""
    counting: _CountingText | None = None
    reader: Any = None
    n_yielded = 0
    try:
        reader, counting = _open_python_can(path, suffix, gz, time_zone)
        with reader:
            if suffix == ".blf":
                blf_header_stats(path, reader.start_timestamp, getattr(reader, "file_size", 0), stats, allow_truncated, gz)
                check_blf_containers(path, gz)
            buf: list = []
            for m in reader:
                n_yielded += 1
                if n_yielded <= skip:
                    continue
                buf.append(m)
                if len(buf) >= chunk_frames:
                    yield _normalised(from_messages(buf), suffix)
                    buf = []
            if buf:
                yield _normalised(from_messages(buf), suffix)
            if isinstance(reader, zoned_asc_reader()):
                _asc_header_stats(cast(Any, reader).header_start, time_zone, stats)  # a ZonedASCReader (made on first use)
            elif suffix == ".trc" and getattr(reader, "_start_time", None):
                stats.header_start = float(reader._start_time)
                stats.time_origin = "TRC $STARTTIME + message offsets"
    except LogFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - python-can's parse errors have no common base
        if isinstance(exc, ConfigError):
            raise
        if not isinstance(exc, _PARSE_ERRORS) and type(exc).__name__ not in ("BLFParseError", "MdfException"):
            raise
        raise LogFormatError(path, _where(suffix, counting, reader, n_yielded) + describe(exc)) from None
    if counting is not None:
        stats.lines_skipped = max(0, counting.lineno - n_yielded)


def _normalised(batch: FrameBatch, suffix: str) -> FrameBatch:
    """TRC buses 0-based like BLF/ASC (see the module docs)."""
    if suffix != ".trc":
        return batch
    table = tuple(v - 1 if isinstance(v, int) and not isinstance(v, bool) else v for v in batch.channels)
    return FrameBatch(**batch.columns(), channels=table)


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


def describe(exc: BaseException) -> str:
    """An exception as `Type (first line of its message)`."""
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}" + (f" ({msg})" if msg else "")


BLF_CONTAINER = 10  # LOG_CONTAINER's object type
BLF_BASE_HEADER = 16  # bytes of ObjectHeaderBase: a log container's whole object header
BLF_METHODS = {0: "none", 2: "zlib"}  # the compression methods BLF defines (python-can and vector_blf know these two)


def blf_container_problem(at: int, header_size: int, obj_type: int, method: int | None) -> str | None:
    """What is wrong with a top-level BLF object that must be a damaged log container, or None.

    python-can skips a top-level object that is not a log container (type 10), and a log
    container whose compression method it does not know; whatever frames were inside are lost
    and nothing counts them. Foreign top-level objects are legitimate (a marker, an event a
    tool writes outside the containers) and stay skipped and counted; a damaged container is
    told from them by the format's own layout:

    - the header size: a log container's object header is ObjectHeaderBase alone (16 bytes,
      python-can's and vector_blf's writers); every other object carries ObjectHeader (v1, 32)
      or ObjectHeader2 (v2, 40). A top-level object with a 16-byte header is a container, so a
      type other than 10 there is a damaged type field (a flipped bit of 10 is 11, LIN_MESSAGE,
      a real type: the type alone cannot tell);
    - the compression method: BLF defines 0 (none) and 2 (zlib). Any other value cannot be told
      from a damaged field (2 with a bit flipped is 3) and its frames can be neither read nor
      counted, so it is an error too.

    `at` is the object's byte offset in the file; `method` the container's compression field
    (None where the object is too short to hold one: the readers report that themselves).
    """
    if header_size == BLF_BASE_HEADER and obj_type != BLF_CONTAINER:
        return (
            f"corrupt BLF: damaged log container at byte {at}: object type {obj_type} with a container's "
            f"{BLF_BASE_HEADER}-byte header (a container is type {BLF_CONTAINER}; other objects' headers are 32 or 40 bytes)"
        )
    if obj_type == BLF_CONTAINER and method is not None and method not in BLF_METHODS:
        return f"corrupt BLF: damaged log container at byte {at}: compression method {method} (BLF defines 0, none, and 2, zlib): its frames cannot be read"
    return None


def check_blf_containers(path: Path, gz: bool) -> None:
    """Walk a BLF's top-level objects as python-can's BLFReader does (header, body, padding) and raise
    LogFormatError for the first damaged log container (`blf_container_problem`). The python-can path's
    check (python-can itself skips them); the walk stops quietly where python-can's would break (bad
    signature, cut-off object): the reader reports that itself."""
    from can.io.blf import FILE_HEADER_STRUCT

    try:
        with gzip.open(path, "rb") if gz else open(path, "rb") as f:
            head = f.read(FILE_HEADER_STRUCT.size)
            if len(head) < FILE_HEADER_STRUCT.size or head[:4] != b"LOGG":
                return
            (header_size,) = struct.unpack_from("<L", head, 4)
            if header_size < FILE_HEADER_STRUCT.size:  # python-can then reads the whole file as its header: no objects
                return
            at = header_size
            f.seek(at)
            while True:
                obj = f.read(18)  # the base header and a container's compression field
                if len(obj) < 16 or obj[:4] != b"LOBJ":
                    return
                _, hdr, _, size, obj_type = struct.unpack_from("<4sHHLL", obj)
                whole = len(obj) == 18 and size >= BLF_BASE_HEADER + 16  # room for the container header python-can unpacks
                method = struct.unpack_from("<H", obj, 16)[0] if whole else None
                problem = blf_container_problem(at, hdr, obj_type, method)
                if problem is not None:
                    raise LogFormatError(path, problem)
                if size < 16:
                    return
                at += size + size % 4
                f.seek(at)
    except (OSError, EOFError, zlib.error):  # an unreadable file (or gzip stream): the reader says what
        return


def blf_header_stats(path: Path, start: float, expected_size: int, stats: ReadStats, allow_truncated: bool, gz: bool) -> None:
    """BLF: the header's start time (its time base) and the size check."""
    stats.header_start = float(start) if start else None
    if start:
        stamp = datetime.fromtimestamp(start, timezone.utc).replace(tzinfo=None).isoformat(timespec="milliseconds")
        kind = "absolute" if classify_time_base(start) == "absolute" else "a pre-1990 date (a boot clock)"
        stats.time_origin = f"BLF header start {stamp} UTC ({kind}, ms resolution) + object times"
    else:
        stats.time_origin = "no start date in the BLF header: times count from the first object"
        stats.notes.append(
            "BLF header has no start date: python-can's BLFWriter writes none for start times before 1990, so a "
            "boot-clock recording reads as relative (its offset, to the ms, is lost)"
        )
    if gz:
        return
    expected = int(expected_size or 0)
    actual = path.stat().st_size
    if expected and actual < expected:
        problem = f"truncated BLF: header says {expected} bytes, file has {actual} (cut at byte {actual})"
        if not allow_truncated:
            raise LogFormatError(path, problem)
        stats.truncated = True
        stats.notes.append(problem)


def _asc_header_stats(header_start: float | None, time_zone: str | None, stats: ReadStats) -> None:
    if header_start is None:
        stats.time_origin = "no date in the ASC header: times as written"
        return
    stats.header_start = header_start
    stats.time_origin = f"ASC date read in {time_zone or 'UTC'} (ms resolution) + event times"
    stats.notes.append(
        "ASC dates have ms resolution; python-can's ASCWriter stamps its start truncated to the ms but counts event "
        "times from the exact first frame, so an ASC it wrote reads up to 1 ms early against the other formats"
    )


# --------------------------------------------------------------------------- shared with the fast readers and the factory


def empty_log_problem(path: str | Path, stats: ReadStats) -> str:
    """What to say of a log that gave no CAN frame at all: empty, or not a log of its format."""
    path = Path(path)
    kind = (stats.format or real_suffix(path)[0]).lstrip(".").upper() or "CAN"
    size = path.stat().st_size if path.is_file() else 0
    if size == 0:
        return "empty file (0 bytes): no CAN frame in it"
    if stats.lines_skipped:
        lines = f"{stats.lines_skipped} line" + ("s" if stats.lines_skipped != 1 else "")
        return f"no CAN frame in it: none of its {lines} is a frame of the {kind} format (the file is not in that format, or has no frames)"
    other = sum(stats.skipped_objects.values())
    return f"no CAN frame in it ({size} bytes" + (f", {other} objects that are not CAN frames" if other else "") + ")"


def python_can_fallback(
    path: Path, chunk_frames: int, stats: ReadStats, why: str, skip: int = 0, allow_truncated: bool = False, time_zone: str | None = "UTC"
) -> Iterator[FrameBatch]:
    """A fast reader's hand-over: python-can reads the file from the start, the first `skip` frames (already
    yielded by the fast reader) are passed over. Recorded in stats.fallback and the notes."""
    suffix, gz = real_suffix(path)
    stats.reader = "python-can" if skip == 0 else "fast+python-can"
    stats.fallback = why
    stats.notes.append(f"read by python-can from frame {skip}: {why}")
    stats.skipped_objects.clear()
    yield from python_can_chunks(path, suffix, gz, chunk_frames, stats, allow_truncated, time_zone, skip=skip)
