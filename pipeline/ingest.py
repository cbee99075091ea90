"""The ingest stage: logs + DBC + vehicle profile -> one Parquet per log on the 20 ms grid + report.json.

`ingest_log` is a pure per-log function (paths in, a `LogReport` out, one
Parquet file written), picklable and free of globals, so the stage is a map
over logs on any `concurrent.futures.Executor`: a local process pool, or a
Dask cluster's `Client.get_executor()` (params `executor: dask`).

Per log: the frames are read in chunks, and each chunk screened, decoded and
gridded by `pipeline.gridding.CanGridder` (a table log by `Gridder`), the same
code a streaming listener runs on what it receives, so the rows equal those of
reading the log whole and those of a replay. Memory: the chunk, the samples a
grid point can still depend on, and the rows.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.decode import REASONS, WARNINGS, BusConflict, MessageSamples, compile_plan, decode_frames, load_dbc, order_screen, screen_frames
from pipeline.drive import Drive, SourceClock, TableSamples, align_source, find_drives, read_table
from pipeline.errors import ConfigError, LogFormatError, PipelineError, ProfileError
from pipeline.gridding import CanGridder, Gridder, GridRows, GridStats, TimeBaseError, channel_at_samples
from pipeline.profile import SourceSpec, VehicleProfile, check_against_dbc, load_profile
from pipeline.readers import (
    DEFAULT_CHUNK_FRAMES,
    FrameBatch,
    ReadStats,
    classify_time_base,
    concat,
    find_logs,
    iter_can_log,
    kind_of,
    read_csv_log,
)

CHUNK_FRAMES = DEFAULT_CHUNK_FRAMES  # frames read, screened, decoded and gridded at a time


# The v2 profile features this stage implements; a profile that uses another is refused (never silently ignored).
SUPPORTED_FEATURES: frozenset[str] = frozenset({"buses", "transmitted", "checksum", "counter", "several_sources", "clock_offset", "time_zone"})


@dataclass(frozen=True)
class IngestConfig:
    """params.yaml `ingest:` section."""

    logs: str | list[str] = "data/synth/logs"  # a log, a folder of logs, or a list of them
    dbc: str | None = "data/synth/suv.dbc"
    profile: str = "data/synth/suv_profile.yaml"
    out: str = "data/ingested"
    workers: int = 1  # processes for the map over logs (1 = in-process)
    executor: str = "local"  # local | dask
    dask_address: str | None = None  # scheduler address for executor: dask (None: a local cluster)
    backjump_s: float = 1.0  # a timestamp this much earlier than the latest starts a new segment
    allow_truncated: bool = False  # truncated BLF: process the readable part (flagged) instead of failing
    on_bad_log: str = "fail"  # fail | skip (skip: the log's error goes into the report)

    def __post_init__(self) -> None:
        if not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"workers must be an integer >= 1, not {self.workers!r}")
        if self.executor not in ("local", "dask"):
            raise ValueError(f"executor must be local or dask, not {self.executor!r}")
        if self.on_bad_log not in ("fail", "skip"):
            raise ValueError(f"on_bad_log must be fail or skip, not {self.on_bad_log!r}")
        if not self.backjump_s > 0:
            raise ValueError(f"backjump_s must be > 0, not {self.backjump_s!r}")
        if isinstance(self.logs, list) and (not self.logs or not all(isinstance(p, str) and p for p in self.logs)):
            raise ValueError(f"logs must be a path or a non-empty list of paths, not {self.logs!r}")

    @property
    def log_paths(self) -> list[str]:
        return [self.logs] if isinstance(self.logs, str) else list(self.logs)


@dataclass
class LogReport:
    log: str
    output: str | None = None
    kind: str = "can"
    frames_read: int = 0  # CAN frames (or CSV data lines) in the file
    frames_decoded: int = 0  # passed every check (CSV: rows kept)
    rejected: dict[str, int] = field(default_factory=dict)
    rejected_by_message: dict[str, dict[str, int]] = field(default_factory=dict)  # message (or hex ID) -> reason -> frames
    warnings: dict[str, int] = field(default_factory=dict)  # long_payload: decoded from the DBC-length prefix
    lines_skipped: int = 0  # text CAN formats: lines the python-can reader passed over
    bad_values: dict[str, int] = field(default_factory=dict)  # CSV: unparseable cells per column
    nonfinite: dict[str, int] = field(default_factory=dict)  # channel -> values not finite after its transform (invalid)
    yaw_wraps: int = 0  # 2 pi jumps removed from the yaw samples
    truncated: bool = False
    epochs: int = 0  # time bases (a big backwards jump starts another)
    gaps: int = 0  # silences longer than the profile's `gap` in a required message
    gap_list: list[dict] = field(default_factory=list)  # the first few: message, start, duration
    segments: int = 0
    grid_points: int = 0  # grid points inside the intervals with data
    rows: int = 0  # rows written (grid points valid for every channel)
    coverage: dict[str, float] = field(default_factory=dict)  # channel -> valid fraction of grid points
    error: str | None = None  # on_bad_log: skip
    read: dict = field(default_factory=dict)  # the reader's ReadStats (which reader, fallbacks, skipped objects, time base)
    drive: str | None = None  # the drive's name (= the output's stem)
    files: dict[str, list[str]] = field(default_factory=dict)  # source -> the files read for it
    ignored_files: list[str] = field(default_factory=list)  # files in the drive folder no source claims (not read)
    sources: dict[str, dict] = field(default_factory=dict)  # source -> its time base, clock offset and rejected rows (tables)

    def to_dict(self) -> dict:
        return asdict(self)


def log_stem(log: str | Path) -> str:
    """Output name of a log: its name without the format suffix and a .gz (a.b.blf.gz -> a.b)."""
    name = Path(log).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    return Path(name).stem


# --------------------------------------------------------------------------- reading in chunks


def _grid_table(log: Path, profile: VehicleProfile, backjump: float, report: LogReport) -> tuple[GridRows, GridStats]:
    source = profile.sources_of("table")[0]
    cols = sorted({c for spec in profile.channels.values() for c in spec.inputs})
    table = read_csv_log(log, source.time_column, source.time_scale, cols)
    n = len(table.t)
    ooo, ep, _, last_epoch = order_screen(table.t, backjump)
    dup = np.zeros(n, bool)
    if n > 1:
        same = table.t[1:] == table.t[:-1]
        for c in cols:
            a, b = table.columns[c][1:], table.columns[c][:-1]
            same &= (a == b) | (np.isnan(a) & np.isnan(b))
        dup[1:] = same & ~ooo[1:] & ~ooo[:-1]
    keep = ~ooo & ~dup
    report.frames_read = n + table.garbage_lines
    report.rejected = {"garbage_line": table.garbage_lines, "out_of_order": int(ooo.sum()), "duplicate": int(dup.sum())}
    report.bad_values = table.bad_values
    report.frames_decoded = int(keep.sum())
    report.epochs = last_epoch + 1 if n else 0
    grid = Gridder(profile)
    parts: list[GridRows] = []
    for e in range(report.epochs):
        rows = np.flatnonzero(keep & (ep == e))
        if e:
            parts.append(grid.new_epoch())
        parts.append(grid.push({source.name: MessageSamples(rows, table.t[rows], {c: table.columns[c][rows] for c in cols})}))
    parts.append(grid.finish())
    return GridRows.concat(parts, len(profile.output_channels)), grid.stats


def _check_sources(log: Path, profile: VehicleProfile, stats: GridStats, report: LogReport) -> None:
    """A channel whose input never has a value in this log is an error naming why, not a zero-coverage log."""
    for spec in profile.channels.values():
        for src, (g, s) in zip(spec.inputs, spec.pairs()):
            if stats.finite.get(f"{g}.{s}", 0):
                continue
            if spec.from_table:
                raise LogFormatError(log, f"column {s!r} has no value in this log; channel {spec.name} needs it")
            if stats.samples.get(g, 0):
                raise LogFormatError(
                    log, f"signal {src} has no value in this log (every frame of {g} hides or lacks it); channel {spec.name} needs it"
                )
            why = report.rejected_by_message.get(g, {})
            detail = ", ".join(f"{n} {r}" for r, n in why.items() if r not in WARNINGS)
            bus = profile.bus_of(g)
            hint = f"; the profile takes {g} from bus {bus} = {list(profile.buses[bus])}" if bus is not None and "other_bus" in why else ""
            hint += "; the profile counts no transmitted frames of it (transmitted: true to count them)" if "transmitted" in why else ""
            raise LogFormatError(
                log,
                f"signal {src} has no value in this log (no valid frame of message {g}{': ' + detail if detail else ''}{hint}); channel {spec.name} needs it",
            )


def ingest_log(
    log: str | Path,
    dbc: str | Path | None,
    profile_path: str | Path,
    out_dir: str | Path,
    backjump: float = 1.0,
    allow_truncated: bool = False,
) -> LogReport:
    """Ingest one log (a profile of one source): read, screen, decode, grid, write `<out_dir>/<stem>.parquet`."""
    profile = _profile(profile_path)
    log = Path(log)
    source = next(iter(profile.sources), "can")
    return ingest_drive(Drive(log_stem(log), None, {source: (log,)}), dbc, profile_path, out_dir, backjump, allow_truncated)


def ingest_drive(
    drive: Drive,
    dbc: str | Path | None,
    profile_path: str | Path,
    out_dir: str | Path,
    backjump: float = 1.0,
    allow_truncated: bool = False,
) -> LogReport:
    """Ingest one drive (`pipeline.drive.find_drives`): its CAN logs and table sources on the CAN clock,
    screened, decoded and gridded together; write `<out_dir>/<drive>.parquet`; return its report."""
    profile = _profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    can_src, tables = _drive_sources(profile)
    one_file = drive.folder is None and len(profile.sources) <= 1
    log = Path(next(iter(drive.files.values()))[0]) if one_file or drive.folder is None else Path(drive.folder)
    report = LogReport(log=str(log), drive=drive.name)
    report.files = {s: [str(p) for p in ps] for s, ps in drive.files.items()}
    report.ignored_files = [str(p) for p in drive.ignored]
    can_files = [Path(p) for p in drive.of(can_src.name)] if can_src is not None else []
    report.kind = kind_of(log) if one_file else "can"
    if report.kind == "can":
        if not profile.uses_can:
            raise LogFormatError(
                log, f"is a CAN log, but profile {profile.path} maps only table columns (a CAN log needs a profile with DBC signals)"
            )
        if dbc is None:
            raise LogFormatError(log, f"is a CAN log and profile {profile.path} maps DBC signals, but no DBC was given (--dbc)")
        if not can_files:  # a one-source profile given a CAN log under another source name
            can_files = [log]
        plan = _plan(dbc, profile_path)
        rows, stats = _grid_drive(log, can_files, profile, plan, tables, drive, backjump, allow_truncated, report)
    else:
        if not profile.sources_of("table"):
            raise LogFormatError(
                log, f"is a table (CSV) log, but profile {profile.path} maps DBC signals (a CSV needs a profile with columns and csv:)"
            )
        rows, stats = _grid_table(log, profile, backjump, report)
    _check_sources(log, profile, stats, report)

    chans = profile.output_channels
    report.gaps, report.gap_list, report.segments = stats.gaps, stats.gap_list, stats.segments
    report.grid_points, report.nonfinite, report.yaw_wraps = stats.grid_points, dict(stats.nonfinite), stats.yaw_wraps
    report.coverage = {c: (stats.valid[c] / stats.grid_points if stats.grid_points else 0.0) for c in chans}
    df = pd.DataFrame({"t": rows.t, "segment": rows.segment.astype(np.int32), **{c: rows.values[:, j] for j, c in enumerate(chans)}})
    report.rows = len(df)
    out = Path(out_dir) / f"{drive.name}.parquet"
    meta = {"log": str(log), "profile": profile.name, "longitudinal": profile.longitudinal}
    _write_parquet(df, out, meta if one_file else {**meta, "drive": drive.name, "files": report.files})
    report.output = str(out)
    return report


def _drive_sources(profile: VehicleProfile) -> tuple[SourceSpec | None, list[SourceSpec]]:
    """The CAN source (the reference clock) and the table sources put on its clock; what ingest cannot do is a ProfileError."""
    cans, tables = profile.sources_of("can"), profile.sources_of("table")
    if len(profile.sources) <= 1:
        return (cans[0] if cans else None), []
    if len(cans) != 1:
        raise ProfileError(
            profile.path,
            f"sources: ingest puts table sources on the clock of one CAN source; this profile has {len(cans)} "
            "(several CAN logs of one drive, e.g. one per bus, are files of one CAN source)",
        )
    if cans[0].clock_offset != 0.0:
        raise ProfileError(profile.path, f"sources.{cans[0].name}: the CAN source is the reference clock; its clock_offset must be 0")
    for t in tables:
        ch = t.align_channel
        if t.clock_offset is None and ch is not None and (ch.from_table or len(ch.groups()) != 1):
            what = "a table source's channel" if ch.from_table else f"{len(ch.groups())} messages"
            raise ProfileError(
                profile.path, f"sources.{t.name}.align.with: ingest aligns a table with signals of ONE message of the CAN source, not {what}"
            )
    return cans[0], tables


def _time_base(t: np.ndarray) -> str:
    ok = t[np.isfinite(t)]
    return classify_time_base(float(ok[0]) if len(ok) else None)


def _read_tables(drive: Drive, profile: VehicleProfile, tables: Sequence[SourceSpec]) -> dict[str, TableSamples]:
    out: dict[str, TableSamples] = {}
    for src in tables:
        files = drive.of(src.name)
        if len(files) != 1:
            raise LogFormatError(drive.folder or Path(drive.name), f"source {src.name} needs one file, the drive has {len(files)}")
        cols = sorted({c for spec in profile.channels.values() if spec.from_table and spec.source == src.name for c in spec.inputs})
        if src.align_column is not None:
            cols = sorted({*cols, src.align_column})
        assert src.time_column is not None  # the profile requires time: of a table source
        out[src.name] = read_table(files[0], src.time_column, src.time_scale, cols)
    return out


def table_feed(drive: Drive, profile: VehicleProfile | str | Path, offsets: Mapping[str, float]) -> dict[str, MessageSamples]:
    """A drive's table sources read and screened as batch ingest reads them, each shifted by its clock offset
    onto the CAN clock (`offsets`: source -> seconds, e.g. report.json's `sources.<name>.offset_s`): the
    `tables` a stream (`pipeline.stream.GridStream`) grids with the frames of a replay."""
    if not isinstance(profile, VehicleProfile):
        profile = _profile(profile)
    _, tables = _drive_sources(profile)
    samples = _read_tables(drive, profile, tables)
    missing = [s.name for s in tables if s.name not in offsets]
    if missing:
        raise ConfigError(f"no clock offset for source(s) {', '.join(missing)} of drive {drive.name} (ingest's report.json has them)")
    return {s.name: _feed(samples[s.name], float(offsets[s.name])) for s in tables}


def _feed(tbl: TableSamples, offset: float) -> MessageSamples:
    return MessageSamples(np.arange(len(tbl.t)), tbl.t + offset, dict(tbl.columns))


def _can_chunks(files: Sequence[Path], allow_truncated: bool, time_zone: str, reads: list[ReadStats]) -> Iterator[FrameBatch]:
    """The CAN frames of a drive in chunks: one file read in chunks (bounded memory); several files (one per bus,
    or parts) merged in time order, each file's own order kept (its out-of-order frames stay out of order)."""
    if len(files) == 1:
        stats = ReadStats()
        reads.append(stats)
        yield from iter_can_log(files[0], CHUNK_FRAMES, allow_truncated=allow_truncated, time_zone=time_zone, stats=stats)
        return
    parts, keys = [], []
    for f in files:
        stats = ReadStats()
        reads.append(stats)
        batch = concat(list(iter_can_log(f, CHUNK_FRAMES, allow_truncated=allow_truncated, time_zone=time_zone, stats=stats)))
        t = np.where(np.isfinite(batch.timestamp), batch.timestamp, -np.inf)
        parts.append(batch)
        keys.append(np.maximum.accumulate(t) if len(t) else t)
    merged = concat(parts)
    order = np.argsort(np.concatenate(keys), kind="stable")  # running maxima: each file's order is kept
    merged = merged.take(order)
    for i in range(0, len(merged), CHUNK_FRAMES):
        yield merged.take(slice(i, i + CHUNK_FRAMES))


def _fill_read(report: LogReport, files: Sequence[Path], reads: Sequence[ReadStats]) -> None:
    report.lines_skipped = sum(r.lines_skipped for r in reads)
    report.truncated = any(r.truncated for r in reads)
    report.read = reads[0].to_dict() if len(reads) == 1 else {"files": {str(f): r.to_dict() for f, r in zip(files, reads)}}


def _align_series(
    log: Path, files: Sequence[Path], profile: VehicleProfile, plan, backjump: float, allow_truncated: bool, autos: Sequence[SourceSpec]
):
    """First pass over the CAN logs for `clock_offset: auto`: each alignment channel at its message's accepted
    sample times (after bus, direction, checksum and counter screening), and the accepted frames' time span."""
    reads: list[ReadStats] = []
    state = None
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {s.name: ([], []) for s in autos}
    span: tuple[float, float] | None = None
    try:
        for chunk in _can_chunks(files, allow_truncated, profile.time_zone_name, reads):
            scr = screen_frames(chunk, plan, backjump, state)
            state = scr.state
            acc = scr.accepted
            if not acc.any():
                continue
            if (scr.epoch[acc] != 0).any():
                raise TimeBaseError(
                    "the CAN log jumps back in time (a second time base): one clock offset cannot place the table sources on both; split the log at the jump"
                )
            t = chunk.timestamp[acc]
            span = (float(t.min()), float(t.max())) if span is None else (min(span[0], float(t.min())), max(span[1], float(t.max())))
            decoded = decode_frames(chunk, plan, acc, scr.code)
            for s in autos:
                assert s.align_channel is not None
                ts, vs = channel_at_samples(s.align_channel, decoded, profile.reference)
                series[s.name][0].append(ts)
                series[s.name][1].append(vs)
    except (BusConflict, TimeBaseError) as exc:
        raise LogFormatError(log, str(exc)) from None
    if span is None:
        raise LogFormatError(log, "no CAN frame passed screening: no reference clock for the table sources")
    out = {n: (np.concatenate(ts) if ts else np.zeros(0), np.concatenate(vs) if vs else np.zeros(0)) for n, (ts, vs) in series.items()}
    return out, span


def _estimated_clocks(
    log: Path,
    can_files: Sequence[Path],
    profile: VehicleProfile,
    plan,
    tables: Sequence[SourceSpec],
    samples: Mapping[str, TableSamples],
    backjump: float,
    allow_truncated: bool,
) -> dict[str, SourceClock]:
    """The clocks of the tables with `clock_offset: auto`, estimated against their `align.with` signal (a first pass over the CAN logs)."""
    clocks: dict[str, SourceClock] = {}
    autos = [s for s in tables if s.clock_offset is None]
    if not autos:
        return clocks
    ref, span = _align_series(log, can_files, profile, plan, backjump, allow_truncated, autos)
    for s in autos:
        tbl = samples[s.name]
        assert s.align_column is not None and s.align_channel is not None
        name = s.align_with if s.align_with and not s.align_with.startswith("align:") else " + ".join(s.align_channel.inputs)
        clocks[s.name] = align_source(
            s.name,
            [tbl.path],
            tbl.t,
            None,
            can_files,
            span,
            align=(ref[s.name][0], ref[s.name][1], tbl.t, tbl.columns[s.align_column]),
            reference_name=name,
        )
    return clocks


def drive_tables(
    drive: Drive, dbc: str | Path, profile_path: str | Path, backjump: float = 1.0, allow_truncated: bool = False
) -> tuple[dict[str, MessageSamples], dict[str, float]]:
    """A drive's table sources on the CAN clock, each offset given or estimated exactly as batch ingest does
    (the same first pass over the drive's CAN logs): the `tables` a replay streams with the frames, and the offsets."""
    profile = _profile(profile_path)
    can_src, tables = _drive_sources(profile)
    if not tables or can_src is None:
        return {}, {}
    plan = _plan(dbc, profile_path)
    can_files = [Path(p) for p in drive.of(can_src.name)]
    log = Path(drive.folder) if drive.folder is not None else can_files[0]
    samples = _read_tables(drive, profile, tables)
    clocks = _estimated_clocks(log, can_files, profile, plan, tables, samples, backjump, allow_truncated)
    offsets = {s.name: (clocks[s.name].offset_s if s.name in clocks else float(s.clock_offset or 0.0)) for s in tables}
    return {s.name: _feed(samples[s.name], offsets[s.name]) for s in tables}, offsets


def _grid_drive(
    log: Path,
    can_files: Sequence[Path],
    profile: VehicleProfile,
    plan,
    tables: Sequence[SourceSpec],
    drive: Drive,
    backjump: float,
    allow_truncated: bool,
    report: LogReport,
) -> tuple[GridRows, GridStats]:
    """The CAN logs (the reference clock) and the table sources, each table shifted by its clock offset (given, or
    estimated against its `align.with` signal in a first pass over the CAN logs), gridded together."""
    samples = _read_tables(drive, profile, tables)
    clocks = _estimated_clocks(log, can_files, profile, plan, tables, samples, backjump, allow_truncated)
    offsets = {s.name: (clocks[s.name].offset_s if s.name in clocks else float(s.clock_offset or 0.0)) for s in tables}
    feed = {s.name: _feed(samples[s.name], offsets[s.name]) for s in tables}
    cg = CanGridder(profile, plan, backjump, tables=feed or None)
    parts: list[GridRows] = []
    reads: list[ReadStats] = []
    try:
        for chunk in _can_chunks(can_files, allow_truncated, profile.time_zone_name, reads):
            parts.append(cg.push(chunk))
        parts.append(cg.finish())
    except (BusConflict, TimeBaseError) as exc:
        raise LogFormatError(log, str(exc)) from None
    _fill_read(report, can_files, reads)
    s = cg.summary()
    report.frames_read, report.frames_decoded = s["frames_read"], s["frames_decoded"]
    report.rejected, report.warnings, report.rejected_by_message = s["rejected"], s["warnings"], s["rejected_by_message"]
    report.epochs = cg.epochs
    can_name = next((n for n, sp in profile.sources.items() if sp.kind == "can"), "can")
    report.sources[can_name] = {
        "kind": "can",
        "files": [str(f) for f in can_files],
        "time_base": reads[0].time_base if len(reads) == 1 else [r.time_base for r in reads],
        "span": None if cg.span is None else list(cg.span),
        "offset_s": 0.0,
        "method": "reference",  # the clock every other source is put on
    }
    if tables:
        if cg.span is None:
            raise LogFormatError(log, "no CAN frame passed screening: no reference clock for the table sources")
        for src in tables:
            if src.name not in clocks:
                tbl = samples[src.name]
                clocks[src.name] = align_source(src.name, [tbl.path], tbl.t, offsets[src.name], can_files, cg.span)
        for src in tables:
            tbl = samples[src.name]
            report.sources[src.name] = {
                "kind": "table",
                **clocks[src.name].to_dict(),
                "time_base": _time_base(tbl.t),
                "rows": tbl.rows,
                "rows_kept": len(tbl.t),
                "rejected": tbl.rejected,
                "bad_values": tbl.bad_values,
            }
    return GridRows.concat(parts, len(profile.output_channels)), cg.grid.stats


def _file_key(path: str | Path) -> tuple[str, int, int]:
    """A file's identity for the caches below: its resolved path, mtime and size (an edited file is read again)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        return (str(p), -1, -1)  # the loader names the missing file
    return (str(p.resolve()), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _profile_cached(key: tuple[str, int, int], path: str) -> VehicleProfile:
    return load_profile(path)


@functools.lru_cache(maxsize=16)
def _plan_cached(dbc_key: tuple[str, int, int], profile_key: tuple[str, int, int], dbc: str, profile_path: str):
    profile = _profile_cached(profile_key, profile_path)
    db = load_dbc(dbc)
    check_against_dbc(profile, db)
    return compile_plan(db, profile.can_signals(), profile)


def _profile(path: str | Path) -> VehicleProfile:
    """load_profile, once per process and file version (a map over 1,000 logs parses it once per worker)."""
    return _profile_cached(_file_key(path), str(path))


def _plan(dbc: str | Path, profile_path: str | Path):
    """The checked decode plan of a DBC and profile, once per process and file versions (cantools' parse is slow)."""
    return _plan_cached(_file_key(dbc), _file_key(profile_path), str(dbc), str(profile_path))


def _write_parquet(df: pd.DataFrame, out: Path, meta: Mapping) -> None:
    """Atomically: a temporary file in the same folder, then renamed over the output."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tbl = pa.Table.from_pandas(df, preserve_index=False)
    tbl = tbl.replace_schema_metadata({**(tbl.schema.metadata or {}), b"ddk": json.dumps(dict(meta)).encode()})
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(tbl, tmp)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


# --------------------------------------------------------------------------- the stage


def _total(reports: Sequence[LogReport]) -> dict:
    ok = [r for r in reports if r.error is None]

    def add(dicts) -> dict:
        out: dict[str, int] = {}
        for d in dicts:
            for k, v in d.items():
                out[k] = out.get(k, 0) + v
        return out

    by_msg: dict[str, dict[str, int]] = {}
    for r in ok:
        for m, per in r.rejected_by_message.items():
            by_msg[m] = add([by_msg.get(m, {}), per])
    grid_points = sum(r.grid_points for r in ok)
    chans = sorted({c for r in ok for c in r.coverage})
    cov = {c: (sum(r.coverage.get(c, 0.0) * r.grid_points for r in ok) / grid_points if grid_points else 0.0) for c in chans}
    return {
        "logs": len(reports),
        "logs_failed": len(reports) - len(ok),
        "frames_read": sum(r.frames_read for r in ok),
        "frames_decoded": sum(r.frames_decoded for r in ok),
        "rejected": add(r.rejected for r in ok),
        "rejected_by_message": dict(sorted(by_msg.items())),
        "warnings": add(r.warnings for r in ok),
        "nonfinite": add(r.nonfinite for r in ok),
        "lines_skipped": sum(r.lines_skipped for r in ok),
        "truncated_logs": sum(r.truncated for r in ok),
        "gaps": sum(r.gaps for r in ok),
        "segments": sum(r.segments for r in ok),
        "grid_points": grid_points,
        "rows": sum(r.rows for r in ok),
        "coverage": cov,
    }


def make_executor(cfg: IngestConfig) -> Executor | None:
    """The executor for the map over logs: None (in-process), a process pool, or Dask's."""
    if cfg.executor == "dask":
        try:
            from dask.distributed import Client  # optional dependency
        except ImportError:
            raise ConfigError("ingest.executor: dask needs dask.distributed installed (pip install 'dask[distributed]')") from None
        client = Client(cfg.dask_address) if cfg.dask_address else Client(n_workers=cfg.workers, threads_per_worker=1)
        return _DaskExecutor(client)
    return ProcessPoolExecutor(cfg.workers) if cfg.workers > 1 else None


class _DaskExecutor(Executor):
    """Dask's concurrent.futures executor that also closes its client (and a local cluster) on shutdown."""

    def __init__(self, client) -> None:  # client: dask.distributed.Client
        self._client = client
        self._executor = client.get_executor()

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[override]
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._executor.shutdown(wait=wait)
        self._client.close()


def find_inputs(paths: Sequence[str | Path], profile: VehicleProfile | str | Path) -> list[Drive]:
    """The drives under `paths` for a profile: each log file (one source), or each drive folder (several sources)."""
    if not isinstance(profile, VehicleProfile):
        profile = _profile(profile)
    sources = list(profile.sources.values())
    if len(sources) <= 1:
        files = find_all_logs(paths)
        seen: dict[str, Path] = {}
        for f in files:  # one message per clash, naming both files
            stem = log_stem(f)
            if stem in seen:
                raise LogFormatError(f, f"same name as {seen[stem]}: both would be written to {stem}.parquet")
            seen[stem] = f
        name = sources[0].name if sources else "can"
        return [Drive(log_stem(f), None, {name: (f,)}) for f in files]
    return find_drives(list(paths), sources)


def find_all_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Every log under each path (a file, or a folder searched recursively), in order, each once."""
    out: dict[Path, None] = {}
    for p in paths:
        for log in find_logs(p):
            out.setdefault(log, None)
    return list(out)


def run_ingest(
    logs: Sequence[str | Path | Drive],
    dbc: str | Path | None,
    profile_path: str | Path,
    out_dir: str | Path,
    cfg: IngestConfig = IngestConfig(),
    executor: Executor | None = None,
    progress: Callable[[LogReport], None] | None = None,
) -> dict:
    """Ingest every drive; write report.json into out_dir and return it.

    `logs`: drives (`find_inputs`), or paths they are found under (log files and
    folders; drive folders for a profile of several sources). The DBC and profile
    are checked once up front, so a bad one fails before any work. `executor`: any
    concurrent.futures executor (default from `cfg`).
    """
    profile = _profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    _drive_sources(profile)
    if profile.uses_can:
        if dbc is None:
            raise ProfileError(profile_path, "maps DBC signals, so ingest needs a DBC (--dbc or params ingest.dbc)")
        _plan(dbc, profile_path)  # checks the profile against the DBC; in-process logs reuse the plan
        use_dbc: str | None = str(dbc)
    else:
        use_dbc = None  # a table profile: the DBC (a params default) is not used
    out_dir = Path(out_dir)
    drives = [d if isinstance(d, Drive) else None for d in logs]
    if any(d is None for d in drives):
        drives = find_inputs([p for p in logs if not isinstance(p, Drive)], profile) + [d for d in drives if d is not None]
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(d, use_dbc, str(profile_path), str(out_dir), cfg.backjump_s, cfg.allow_truncated) for d in drives]
    results: dict[int, LogReport] = {}
    own = executor is None
    ex = make_executor(cfg) if own else executor

    def done(i: int, fut_result: Callable[[], LogReport]) -> None:
        try:
            rep = fut_result()
        except PipelineError as exc:  # picklable (pipeline.errors), so it crosses process pools as itself
            if cfg.on_bad_log == "fail":
                raise
            d = jobs[i][0]
            rep = LogReport(log=str(d.folder or d.files[next(iter(d.files))][0]), drive=d.name, error=str(exc))
        results[i] = rep
        if progress is not None:
            progress(rep)

    try:
        if ex is None:
            for i, job in enumerate(jobs):
                done(i, lambda job=job: ingest_drive(*job))
        else:
            futures = {ex.submit(ingest_drive, *job): i for i, job in enumerate(jobs)}
            try:
                for fut in as_completed(futures):
                    done(futures[fut], fut.result)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    finally:
        if own and ex is not None:
            ex.shutdown(wait=True, cancel_futures=True)
    reports = [results[i] for i in range(len(jobs))]
    report = {"total": _total(reports), "reasons": [*REASONS, *WARNINGS], "logs": [r.to_dict() for r in reports]}
    tmp = out_dir / ".report.json.tmp"
    tmp.write_text(json.dumps(report, indent=2))
    os.replace(tmp, out_dir / "report.json")
    return report
