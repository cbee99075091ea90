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

from pipeline.decode import REASONS, WARNINGS, BusConflict, MessageSamples, compile_plan, load_dbc, order_screen
from pipeline.errors import ConfigError, LogFormatError, PipelineError, ProfileError
from pipeline.gridding import CanGridder, Gridder, GridRows, GridStats
from pipeline.profile import VehicleProfile, check_against_dbc, load_profile
from pipeline.readers import DEFAULT_CHUNK_FRAMES, FrameBatch, ReadStats, find_logs, iter_can_log, kind_of, read_csv_log

CHUNK_FRAMES = DEFAULT_CHUNK_FRAMES  # frames read, screened, decoded and gridded at a time


# The v2 profile features this stage implements; a profile that uses another is refused (never silently ignored).
SUPPORTED_FEATURES: frozenset[str] = frozenset({"buses", "transmitted", "checksum", "counter", "time_zone"})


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

    def to_dict(self) -> dict:
        return asdict(self)


def log_stem(log: str | Path) -> str:
    """Output name of a log: its name without the format suffix and a .gz (a.b.blf.gz -> a.b)."""
    name = Path(log).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    return Path(name).stem


# --------------------------------------------------------------------------- reading in chunks


def _chunks(log: Path, allow_truncated: bool, time_zone: str, report: LogReport) -> Iterator[FrameBatch]:
    """The log's frames in chunks of at most CHUNK_FRAMES (bounded memory), filling the report's read statistics at the end."""
    stats = ReadStats()
    yield from iter_can_log(log, CHUNK_FRAMES, allow_truncated=allow_truncated, time_zone=time_zone, stats=stats)
    report.lines_skipped, report.truncated = stats.lines_skipped, stats.truncated
    report.read = stats.to_dict()


def _grid_can(log: Path, profile: VehicleProfile, plan, backjump: float, allow_truncated: bool, report: LogReport) -> tuple[GridRows, GridStats]:
    cg = CanGridder(profile, plan, backjump)
    parts: list[GridRows] = []
    try:
        for chunk in _chunks(log, allow_truncated, profile.time_zone_name, report):
            parts.append(cg.push(chunk))
        parts.append(cg.finish())
    except BusConflict as exc:
        raise LogFormatError(log, str(exc)) from None
    s = cg.summary()
    report.frames_read, report.frames_decoded = s["frames_read"], s["frames_decoded"]
    report.rejected, report.warnings, report.rejected_by_message = s["rejected"], s["warnings"], s["rejected_by_message"]
    report.epochs = cg.epochs
    return GridRows.concat(parts, len(profile.output_channels)), cg.grid.stats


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
    """Ingest one log: read, screen, decode, grid, write `<out_dir>/<stem>.parquet`; return its report."""
    log = Path(log)
    profile = _profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    report = LogReport(log=str(log))
    report.kind = kind_of(log)
    if report.kind == "can":
        if not profile.uses_can:
            raise LogFormatError(
                log, f"is a CAN log, but profile {profile.path} maps only table columns (a CAN log needs a profile with DBC signals)"
            )
        if dbc is None:
            raise LogFormatError(log, f"is a CAN log and profile {profile.path} maps DBC signals, but no DBC was given (--dbc)")
        plan = _plan(dbc, profile_path)
        rows, stats = _grid_can(log, profile, plan, backjump, allow_truncated, report)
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
    out = Path(out_dir) / f"{log_stem(log)}.parquet"
    _write_parquet(df, out, {"log": str(log), "profile": profile.name, "longitudinal": profile.longitudinal})
    report.output = str(out)
    return report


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


def find_all_logs(paths: Sequence[str | Path]) -> list[Path]:
    """Every log under each path (a file, or a folder searched recursively), in order, each once."""
    out: dict[Path, None] = {}
    for p in paths:
        for log in find_logs(p):
            out.setdefault(log, None)
    return list(out)


def run_ingest(
    logs: Sequence[str | Path],
    dbc: str | Path | None,
    profile_path: str | Path,
    out_dir: str | Path,
    cfg: IngestConfig = IngestConfig(),
    executor: Executor | None = None,
    progress: Callable[[LogReport], None] | None = None,
) -> dict:
    """Ingest every log; write report.json into out_dir and return it.

    The DBC and profile are checked once up front, so a bad one fails before any
    work. `executor`: any concurrent.futures executor (default from `cfg`).
    """
    profile = _profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    if profile.uses_can:
        if dbc is None:
            raise ProfileError(profile_path, "maps DBC signals, so ingest needs a DBC (--dbc or params ingest.dbc)")
        _plan(dbc, profile_path)  # checks the profile against the DBC; in-process logs reuse the plan
        use_dbc: str | None = str(dbc)
    else:
        use_dbc = None  # a table profile: the DBC (a params default) is not used
    out_dir = Path(out_dir)
    seen: dict[str, str] = {}
    for p in logs:
        stem = log_stem(p)
        if stem in seen:
            raise LogFormatError(p, f"same name as {seen[stem]}: both would be written to {stem}.parquet")
        seen[stem] = str(p)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(str(p), use_dbc, str(profile_path), str(out_dir), cfg.backjump_s, cfg.allow_truncated) for p in logs]
    results: dict[int, LogReport] = {}
    own = executor is None
    ex = make_executor(cfg) if own else executor

    def done(i: int, fut_result: Callable[[], LogReport]) -> None:
        try:
            rep = fut_result()
        except PipelineError as exc:  # picklable (pipeline.errors), so it crosses process pools as itself
            if cfg.on_bad_log == "fail":
                raise
            rep = LogReport(log=jobs[i][0], error=str(exc))
        results[i] = rep
        if progress is not None:
            progress(rep)

    try:
        if ex is None:
            for i, job in enumerate(jobs):
                done(i, lambda job=job: ingest_log(*job))
        else:
            futures = {ex.submit(ingest_log, *job): i for i, job in enumerate(jobs)}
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
