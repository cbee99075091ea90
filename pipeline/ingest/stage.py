"""The ingest stage: drives (logs) + DBC + vehicle profile -> one Parquet per drive on the 20 ms grid + report.json.

`ingest_drive` (and `ingest_log` for one file) is a pure per-drive function (paths
in, a `LogReport` out, one Parquet file written), picklable and free of globals
but the per-process caches of `pipeline.ingest.sources`, so the stage is a map over
drives on any `concurrent.futures.Executor`: a local process pool, or a Dask
cluster's `Client.get_executor()` (params `executor: dask`). A drive is a log
file (a profile of one source) or a folder of a CAN log and its table sources
(`pipeline.ingest.drive.find_drives`).

Per drive: the frames are read in chunks (`pipeline.ingest.sources`), and each chunk
screened, decoded and gridded by `pipeline.grid.gridding.CanGridder` together with the
table sources' samples on the CAN clock (a table log alone by `Gridder`), the same
code a streaming listener runs on what it receives, so the rows equal those of
reading the log whole and those of a replay. Memory: the chunk, the samples a
grid point can still depend on, the table sources, and the rows.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, Future, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, ParamSpec, TypeVar

import numpy as np

from ddk.config import Bool, PositiveFloat, PositiveInt, Str, config
from pipeline.artifacts import ingested
from pipeline.decode.messages import MessageSamples
from pipeline.decode.plan import DecodePlan
from pipeline.decode.screening import REASONS, WARNINGS, BusConflict, order_screen
from pipeline.errors import ConfigError, LogFormatError, PipelineError, ProfileError
from pipeline.grid import lever_arm
from pipeline.grid.gridding import CanGridder, Gridder, GridRows, GridStats, TimeBaseError
from pipeline.ingest.drive import Drive, align_source, check_advances, find_drives, same_time_screen
from pipeline.ingest.sources import (
    FirstPass,
    can_chunks,
    drive_sources,
    estimated_clocks,
    plan_of,
    profile_of,
    read_tables,
    table_samples,
    time_base_of,
)
from pipeline.profile.resolved import SourceSpec, VehicleProfile
from pipeline.readers import ReadStats, find_logs, kind_of, log_stem, read_csv_log
from pipeline.workers import process_pool

if TYPE_CHECKING:
    from dask.distributed import Client

_P = ParamSpec("_P")
_T = TypeVar("_T")

# The v2 profile features this stage implements; a profile that uses another is refused (never silently ignored).
SUPPORTED_FEATURES: frozenset[str] = frozenset(
    {"buses", "transmitted", "checksum", "counter", "several_sources", "clock_offset", "time_zone", "position_lever_arm", "position_lever_arm_auto"}
)


@config(section="ingest")
class IngestConfig:
    """params.yaml `ingest:` section."""

    logs: Str | list[Str] = "data/synth/logs"  # a log, a folder of logs, or a list of them
    dbc: Str | None = "data/synth/suv_production.dbc"  # null for CSV logs
    profile: Str = "data/synth/suv_production_profile.yaml"
    out: Str = "data/ingested"
    workers: PositiveInt = 2  # processes for the map over logs (1 = in-process)
    executor: Literal["local", "dask"] = "local"
    dask_address: Str | None = None  # scheduler address for executor: dask (None: a local cluster)
    backjump_s: PositiveFloat = 1.0  # a timestamp this much earlier than the latest starts a new segment
    allow_truncated: Bool = False  # truncated BLF: process the readable part (flagged) instead of failing
    on_bad_log: Literal["fail", "skip"] = "fail"  # skip: the log's error goes into the report

    def __post_init__(self) -> None:
        if isinstance(self.logs, list) and (not self.logs or not all(self.logs)):
            raise ConfigError(f"ingest.logs: a path or a non-empty list of paths, not {self.logs!r}")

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
    rejected_by_signal: dict[str, dict[str, int]] = field(default_factory=dict)  # Message.Signal -> not_available/out_of_range -> frames
    warnings: dict[str, int] = field(default_factory=dict)  # long_payload: decoded from the DBC-length prefix
    lines_skipped: int = 0  # text CAN formats: lines the python-can reader passed over
    bad_values: dict[str, int] = field(default_factory=dict)  # CSV: unparseable cells per column
    empty_values: dict[str, int] = field(default_factory=dict)  # CSV: empty cells per column (no sample there)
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
    lever_arm: dict | None = None  # position_lever_arm auto: the drive's fitted arm (pipeline.grid.lever_arm)

    def to_dict(self) -> dict:
        out = asdict(self)
        if out["lever_arm"] is None:  # only a profile with `auto` has the key: every other report stays as it was
            del out["lever_arm"]
        return out


# --------------------------------------------------------------------------- reading in chunks


def _grid_table(log: Path, profile: VehicleProfile, backjump: float, report: LogReport, emit: Callable[[GridRows], None]) -> GridStats:
    source = profile.sources_of("table")[0]
    cols = sorted({c for spec in profile.channels.values() for c in spec.inputs})
    assert source.time_column is not None  # the profile requires time: of a table source
    table = read_csv_log(log, source.time_column, source.time_scale, cols)
    n = len(table.t)
    check_advances(log, table.t, source.time_column)
    ooo, ep, _, last_epoch = order_screen(table.t, backjump)
    kept = np.flatnonzero(~ooo)  # in order within each epoch, so rows of one time are neighbours
    dup_k, conflict_k = same_time_screen(table.t[kept], {c: table.columns[c][kept] for c in cols})
    dup, conflict = np.zeros(n, bool), np.zeros(n, bool)
    dup[kept[dup_k]], conflict[kept[conflict_k]] = True, True
    keep = ~ooo & ~dup & ~conflict
    report.frames_read = n + table.garbage_lines
    report.rejected = {
        "garbage_line": table.garbage_lines,
        "out_of_order": int(ooo.sum()),
        "duplicate": int(dup.sum()),
        "conflicting_duplicate": int(conflict.sum()),
    }
    report.bad_values = table.bad_values
    report.empty_values = table.empty_values
    report.frames_decoded = int(keep.sum())
    report.epochs = last_epoch + 1 if n else 0
    grid = Gridder(profile)
    for e in range(report.epochs):
        rows = np.flatnonzero(keep & (ep == e))
        if e:
            emit(grid.new_epoch())
        emit(grid.push({source.name: MessageSamples(rows, table.t[rows], {c: table.columns[c][rows] for c in cols})}))
    emit(grid.finish())
    return grid.stats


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
    profile = profile_of(profile_path)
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
    """Ingest one drive (`pipeline.ingest.drive.find_drives`): its CAN logs and table sources on the CAN clock,
    screened, decoded and gridded together; write `<out_dir>/<drive>.parquet`; return its report."""
    if drive.problem is not None:  # found by find_drives(skip_broken=True): fails here, as the one drive it is
        raise drive.problem
    profile = profile_of(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    can_src, tables = drive_sources(profile)
    one_file = drive.folder is None and len(profile.sources) <= 1
    log = Path(next(iter(drive.files.values()))[0]) if one_file or drive.folder is None else Path(drive.folder)
    report = LogReport(log=str(log), drive=drive.name)
    report.files = {s: [str(p) for p in ps] for s, ps in drive.files.items()}
    report.ignored_files = [str(p) for p in drive.ignored]
    can_files = [Path(p) for p in drive.of(can_src.name)] if can_src is not None else []
    report.kind = kind_of(log) if one_file else "can"
    if one_file and log.is_file() and log.stat().st_size == 0:  # whatever the suffix: say so, not what the profile lacks
        raise LogFormatError(log, "empty file (0 bytes): no data in it")
    if report.kind == "can":
        if not profile.uses_can:
            raise LogFormatError(
                log, f"is a CAN log, but profile {profile.path} maps only table columns (a CAN log needs a profile with DBC signals)"
            )
        if dbc is None:
            raise LogFormatError(log, f"is a CAN log and profile {profile.path} maps DBC signals, but no DBC was given (--dbc)")
        if not can_files:  # a one-source profile given a CAN log under another source name
            can_files = [log]
        plan = plan_of(dbc, profile_path)
    elif not profile.sources_of("table"):
        raise LogFormatError(log, f"is a table (CSV) log, but profile {profile.path} maps DBC signals (a CSV needs a profile with columns and csv:)")
    chans = profile.output_channels
    out = Path(out_dir) / f"{drive.name}.parquet"
    meta = {"log": str(log), "profile": profile.name, "longitudinal": profile.longitudinal}
    # the rows go to the file as they come, a row group at a time (memory: the chunk, not the drive); a drive that
    # fails leaves no file
    with ingested.LogWriter(out, meta if one_file else {**meta, "drive": drive.name, "files": report.files}) as sink:

        def write(rows: GridRows) -> None:
            sink.write({"t": rows.t, "segment": rows.segment.astype(np.int32), **{c: rows.values[:, j] for j, c in enumerate(chans)}})

        # auto: the arm is fitted on the whole drive, so its rows are held (memory: the drive's rows) until it is known
        held: list[GridRows] = []
        emit = held.append if profile.position_lever_arm == "auto" else write
        if report.kind == "can":
            stats = _grid_drive(log, can_files, profile, plan, tables, drive, backjump, allow_truncated, report, emit)
        else:
            stats = _grid_table(log, profile, backjump, report, emit)
        _check_sources(log, profile, stats, report)
        if profile.position_lever_arm == "auto":
            write(_fit_lever_arm(log, GridRows.concat(held, len(chans)), chans, report))

    report.gaps, report.gap_list, report.segments = stats.gaps, stats.gap_list, stats.segments
    report.grid_points, report.nonfinite, report.yaw_wraps = stats.grid_points, dict(stats.nonfinite), stats.yaw_wraps
    report.coverage = {c: (stats.valid[c] / stats.grid_points if stats.grid_points else 0.0) for c in chans}
    report.rows = sink.rows
    report.output = str(out)
    return report


def _fit_lever_arm(log: Path, rows: GridRows, chans: Sequence[str], report: LogReport) -> GridRows:
    """The drive's rows with x/y moved to the reference point by the arm fitted on them; the fit into the report."""
    v = {c: rows.values[:, j] for j, c in enumerate(chans)}
    try:
        arm = lever_arm.trusted(lever_arm.estimate(rows.segment, v["x"], v["y"], v["yaw"], v["vx"], v["vy"]))
    except lever_arm.Unidentifiable as exc:
        raise LogFormatError(log, f"position_lever_arm auto: {exc}; declare the arm in the profile instead") from None
    report.lever_arm = arm.to_dict()
    x, y = lever_arm.to_reference_point(v["x"], v["y"], v["yaw"], (arm.forward, arm.left))
    # in place: the rows are GridRows.concat's own copy of the held parts (a second copy doubled the drive's memory)
    rows.values[:, list(chans).index("x")], rows.values[:, list(chans).index("y")] = x, y
    return rows


def _fill_read(report: LogReport, files: Sequence[Path], reads: Sequence[ReadStats]) -> None:
    report.lines_skipped = sum(r.lines_skipped for r in reads)
    report.truncated = any(r.truncated for r in reads)
    report.read = reads[0].to_dict() if len(reads) == 1 else {"files": {str(f): r.to_dict() for f, r in zip(files, reads)}}


def _grid_drive(
    log: Path,
    can_files: Sequence[Path],
    profile: VehicleProfile,
    plan: DecodePlan,
    tables: Sequence[SourceSpec],
    drive: Drive,
    backjump: float,
    allow_truncated: bool,
    report: LogReport,
    emit: Callable[[GridRows], None],
) -> GridStats:
    """The CAN logs (the reference clock) and the table sources, each table shifted by its clock offset (given, or
    estimated against its `align.with` signal in a first pass over the CAN logs), gridded together."""
    samples = read_tables(drive, profile, tables, backjump)
    kept: list[FirstPass] = []
    clocks = estimated_clocks(log, can_files, profile, plan, tables, samples, backjump, allow_truncated, kept)
    offsets = {s.name: (clocks[s.name].offset_s if s.name in clocks else float(s.clock_offset or 0.0)) for s in tables}
    feed = {s.name: table_samples(samples[s.name], offsets[s.name]) for s in tables}
    # a drive of one chunk is read and screened once: the offset's pass kept both
    first = kept[0] if kept else None
    cg = CanGridder(profile, plan, backjump, tables=feed or None, screen=first.screen() if first else None)
    reads: list[ReadStats] = first.reads if first else []
    try:
        for chunk in [first.chunk] if first else can_chunks(can_files, allow_truncated, profile.time_zone_name, reads):
            emit(cg.push(chunk))
        emit(cg.finish())
    except (BusConflict, TimeBaseError) as exc:
        raise LogFormatError(log, str(exc)) from None
    _fill_read(report, can_files, reads)
    s = cg.summary()
    report.frames_read, report.frames_decoded = s["frames_read"], s["frames_decoded"]
    report.rejected, report.warnings, report.rejected_by_message = s["rejected"], s["warnings"], s["rejected_by_message"]
    report.rejected_by_signal = s["rejected_by_signal"]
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
            if clocks[src.name].warnings:  # counted where every run's warnings are (totals, the CLI's table)
                report.warnings["clock_drift"] = report.warnings.get("clock_drift", 0) + len(clocks[src.name].warnings)
            report.sources[src.name] = {
                "kind": "table",
                **clocks[src.name].to_dict(),
                "time_base": time_base_of(tbl.t),
                "rows": tbl.rows,
                "rows_kept": len(tbl.t),
                "rejected": tbl.rejected,
                "bad_values": tbl.bad_values,
                "empty_values": tbl.empty_values,
            }
    return cg.grid.stats


# --------------------------------------------------------------------------- the stage


def _total(reports: Sequence[LogReport]) -> dict:
    ok = [r for r in reports if r.error is None]

    def add(dicts: Iterable[Mapping[str, int]]) -> dict:
        out: dict[str, int] = {}
        for d in dicts:
            for k, v in d.items():
                out[k] = out.get(k, 0) + v
        return out

    by_msg: dict[str, dict[str, int]] = {}
    by_sig: dict[str, dict[str, int]] = {}
    for r in ok:
        for m, per in r.rejected_by_message.items():
            by_msg[m] = add([by_msg.get(m, {}), per])
        for m, per in r.rejected_by_signal.items():
            by_sig[m] = add([by_sig.get(m, {}), per])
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
        "rejected_by_signal": dict(sorted(by_sig.items())),
        "warnings": add(r.warnings for r in ok),
        "nonfinite": add(r.nonfinite for r in ok),
        # empty cells per column: of CSV logs, and of table sources as <source>.<column>
        "empty_values": add(
            [r.empty_values for r in ok]
            + [{f"{n}.{c}": v for c, v in s.get("empty_values", {}).items()} for r in ok for n, s in r.sources.items() if s.get("kind") == "table"]
        ),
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
    return process_pool(cfg.workers) if cfg.workers > 1 else None


class _DaskExecutor(Executor):
    """Dask's concurrent.futures executor that also closes its client (and a local cluster) on shutdown."""

    def __init__(self, client: Client) -> None:
        self._client = client
        self._executor = client.get_executor()

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_T]:
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._executor.shutdown(wait=wait)
        self._client.close()


def find_inputs(paths: Sequence[str | Path], profile: VehicleProfile | str | Path, skip_broken: bool = False) -> list[Drive]:
    """The drives under `paths` for a profile: each log file (one source), or each drive folder (several sources);
    `skip_broken`: a folder that is no valid drive comes back carrying its problem (`find_drives`)."""
    if not isinstance(profile, VehicleProfile):
        profile = profile_of(profile)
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
    return find_drives(list(paths), sources, skip_broken)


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
    profile = profile_of(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    drive_sources(profile)
    if profile.uses_can:
        if dbc is None:
            raise ProfileError(profile_path, "maps DBC signals, so ingest needs a DBC (--dbc or params ingest.dbc)")
        plan_of(dbc, profile_path)  # checks the profile against the DBC; in-process logs reuse the plan
        use_dbc: str | None = str(dbc)
    else:
        use_dbc = None  # a table profile: the DBC (a params default) is not used
    out_dir = Path(out_dir)
    drives = [d for d in logs if isinstance(d, Drive)]
    if len(drives) < len(logs):  # paths among them: found as drives (given drives come after, as before)
        drives = find_inputs([p for p in logs if not isinstance(p, Drive)], profile, cfg.on_bad_log == "skip") + drives
    with ingested.writer(out_dir) as w:  # a sealed folder of this run's logs only, renamed into place when done
        report = _ingest_all(drives, use_dbc, profile_path, w.path, cfg, executor, progress)
        for rec in report["logs"]:  # name the files where they will be, not in the temporary folder
            if rec.get("output"):
                rec["output"] = str(out_dir / Path(rec["output"]).name)
        ingested.write_report(w, report)
    return report


def _ingest_all(
    drives: Sequence[Drive],
    use_dbc: str | None,
    profile_path: str | Path,
    out_dir: Path,
    cfg: IngestConfig,
    executor: Executor | None,
    progress: Callable[[LogReport], None] | None,
) -> dict:
    jobs = [(d, use_dbc, str(profile_path), str(out_dir), cfg.backjump_s, cfg.allow_truncated) for d in drives]
    results: dict[int, LogReport] = {}
    own = executor is None
    ex = make_executor(cfg) if own else executor

    def done(i: int, fut_result: Callable[[], LogReport]) -> None:
        try:
            rep = fut_result()
        except (PipelineError, OSError) as exc:  # picklable (pipeline.errors), so it crosses process pools as itself
            if cfg.on_bad_log == "fail":
                raise
            d = jobs[i][0]
            what = str(exc) if isinstance(exc, PipelineError) else f"{exc.filename or d.folder}: {exc.strerror or exc}"
            rep = LogReport(log=str(d.folder or d.files[next(iter(d.files))][0]), drive=d.name, error=what)
        results[i] = rep
        if progress is not None:
            progress(rep)

    try:
        if ex is None:
            for i, job in enumerate(jobs):
                done(i, functools.partial(ingest_drive, *job))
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
    return {"total": _total(reports), "reasons": [*REASONS, *WARNINGS], "logs": [r.to_dict() for r in reports]}
