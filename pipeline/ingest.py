"""The ingest stage: logs + DBC + vehicle profile -> one Parquet per log on the 20 ms grid + report.json.

`ingest_log` is a pure per-log function (paths in, a `LogReport` out, one
Parquet file written), picklable and free of globals, so the stage is a map
over logs on any `concurrent.futures.Executor`: a local process pool, or a
Dask cluster's `Client.get_executor()` (params `executor: dask`).

The per-log steps are the pure functions of `decode` (screen, decode) and
`resample` (grid, interpolate/hold, segments), plus `channels_on_grid` here,
which a streaming listener can call on its buffers (see the module docs of
`resample` for when a grid point is final).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline import errors
from pipeline.channels import DT
from pipeline.decode import REASONS, MessageSamples, compile_plan, decode_frames, load_dbc, order_screen, screen_frames
from pipeline.errors import ConfigError, LogFormatError, PipelineError
from pipeline.profile import ChannelSpec, VehicleProfile, check_against_dbc, load_profile
from pipeline.readers import kind_of, read_can_log, read_csv_log
from pipeline.resample import RESAMPLERS, finite_samples, grid_over, segment_starts_unwrapped, segments
from pipeline.transforms import GEODETIC, TRANSFORMS, TWO_PI, TransformContext, apply, unwrap

# The v2 profile features this stage implements; a profile that uses another is refused (never silently ignored).
SUPPORTED_FEATURES: frozenset[str] = frozenset()
MAX_LISTED_GAPS = 20


@dataclass(frozen=True)
class IngestConfig:
    """params.yaml `ingest:` section."""

    logs: str = "data/synth/logs"
    dbc: str = "data/synth/suv.dbc"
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


@dataclass
class LogReport:
    log: str
    output: str | None = None
    kind: str = "can"
    frames_read: int = 0  # CAN frames (or CSV data lines) in the file
    frames_decoded: int = 0  # passed every check (CSV: rows kept)
    rejected: dict[str, int] = field(default_factory=dict)
    lines_skipped: int = 0  # text CAN formats: lines the python-can reader passed over
    bad_values: dict[str, int] = field(default_factory=dict)  # CSV: unparseable cells per column
    truncated: bool = False
    epochs: int = 0  # time bases (a big backwards jump starts another)
    gaps: int = 0  # silences longer than the profile's `gap` in a required message
    gap_list: list[dict] = field(default_factory=list)  # the first few: message, start, duration
    segments: int = 0
    grid_points: int = 0  # grid points inside the active intervals
    rows: int = 0  # rows written (grid points valid for every channel)
    coverage: dict[str, float] = field(default_factory=dict)  # channel -> valid fraction of grid points
    error: str | None = None  # on_bad_log: skip
    read: dict = field(default_factory=dict)  # the reader's ReadStats (which reader, fallbacks, skipped objects, time base)

    def to_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------------- channels


def first_fix(profile: VehicleProfile, samples: Mapping[str, MessageSamples]) -> tuple[float, float] | None:
    """(lat, lon) of the first sample with both finite, of the sources of the first geodetic channel."""
    for spec in profile.channels.values():
        if spec.transform in GEODETIC:
            (g0, s0), (g1, s1) = spec.pairs()
            a, b = samples[g0], samples[g1]
            if g0 != g1:  # different messages: first of each
                la, lo = a.signals[s0][np.isfinite(a.signals[s0])], b.signals[s1][np.isfinite(b.signals[s1])]
                return (float(la[0]), float(lo[0])) if len(la) and len(lo) else None
            ok = np.flatnonzero(np.isfinite(a.signals[s0]) & np.isfinite(a.signals[s1]))
            return (float(a.signals[s0][ok[0]]), float(a.signals[s1][ok[0]])) if len(ok) else None
    return None


def channel_on_grid(
    spec: ChannelSpec, samples: Mapping[str, MessageSamples], tg: np.ndarray, gap: float, ctx: TransformContext
) -> tuple[np.ndarray, np.ndarray]:
    """One channel's (values, valid) at grid times tg from decoded samples (time-sorted).

    Sources from one message (or CSV row) are transformed at the sample times and
    then resampled, so nonlinear transforms (heading unwrap) see raw samples;
    sources from different messages are each resampled, then transformed on the grid.
    """
    resample = RESAMPLERS[spec.kind]
    srcs = list(spec.pairs())
    groups = {g for g, _ in srcs}
    if len(groups) == 1:
        ms = samples[srcs[0][0]]
        inputs = [ms.signals[s] for _, s in srcs]
        ok = np.logical_and.reduce([np.isfinite(x) for x in inputs])
        if not ok.any():
            return np.full(len(tg), np.nan), np.zeros(len(tg), bool)
        v = apply(spec.transform, [x[ok] for x in inputs], spec.params, ctx, spec.scale, spec.offset)
        period = TRANSFORMS[spec.transform].period
        if period is not None and spec.scale != 0:
            v = unwrap(v, period * abs(spec.scale))[0]
        if spec.name == "yaw":  # contract: yaw unwrapped (a wrapped heading without an unwrap transform too)
            v = unwrap(v, TWO_PI)[0]
        return resample(ms.t[ok], v, tg, spec.max_age, gap)
    vals, valid = [], np.ones(len(tg), bool)
    for g, s in srcs:
        ts, vs = finite_samples(samples[g].t, samples[g].signals[s])
        v, ok = resample(ts, vs, tg, spec.max_age, gap)
        vals.append(np.where(ok, v, 0.0))
        valid &= ok
    out = apply(spec.transform, vals, spec.params, ctx, spec.scale, spec.offset)
    return np.where(valid, out, np.nan), valid


def channels_on_grid(
    profile: VehicleProfile, samples: Mapping[str, MessageSamples], tg: np.ndarray, ctx: TransformContext
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Every output channel's (values, valid) at grid times tg."""
    values, valid = {}, {}
    for name in profile.output_channels:
        values[name], valid[name] = channel_on_grid(profile.channels[name], samples, tg, profile.gap, ctx)
    return values, valid


def _check_sources(log: Path, profile: VehicleProfile, samples: Mapping[str, MessageSamples]) -> None:
    """A channel whose source never has a value in this log is an error, not a zero-coverage log."""
    for spec in profile.channels.values():
        for src, (g, s) in zip(spec.inputs, spec.pairs()):
            ms = samples.get(g)
            if ms is None or not np.isfinite(ms.signals[s]).any():
                what = f"column {s!r}" if spec.from_csv else f"signal {src}"
                why = "" if spec.from_csv or (ms is not None and len(ms.t)) else f" (no valid frame of message {g})"
                raise LogFormatError(log, f"{what} has no value in this log{why}; channel {spec.name} needs it")


# --------------------------------------------------------------------------- one log


def _read(
    log: Path, profile: VehicleProfile, plan, backjump: float, allow_truncated: bool, report: LogReport
) -> tuple[dict[str, MessageSamples], np.ndarray]:
    """Decoded samples per message (group) and the epoch of each sample row, filling the report's counts."""
    report.kind = kind_of(log)
    if report.kind == "can":
        if plan is None:
            raise LogFormatError(log, "a CAN log needs a DBC, but the profile maps CSV columns")
        frames, stats = read_can_log(log, allow_truncated=allow_truncated)
        report.lines_skipped, report.truncated = stats.lines_skipped, stats.truncated
        report.read = stats.to_dict()
        scr = screen_frames(frames, plan, backjump)
        report.frames_read = len(frames)
        report.rejected = scr.counts()
        report.frames_decoded = int(scr.accepted.sum())
        return decode_frames(frames, plan, scr.accepted), scr.epoch
    if profile.csv_time_column is None:
        raise LogFormatError(log, "a CSV log needs a profile that maps CSV columns (csv: and channels.*.columns)")
    cols = sorted({c for spec in profile.channels.values() for c in spec.sources})
    table = read_csv_log(log, profile.csv_time_column, profile.csv_time_scale, cols)
    n = len(table.t)
    ooo, ep, _, _ = order_screen(table.t, backjump)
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
    rows = np.flatnonzero(keep)
    ms = MessageSamples(rows, table.t[keep], {c: table.columns[c][keep] for c in cols})
    return {profile.sources_of("table")[0].name: ms}, ep


def _restrict(samples: Mapping[str, MessageSamples], row_epoch: np.ndarray, epoch: int) -> dict[str, MessageSamples]:
    out = {}
    for g, ms in samples.items():
        keep = row_epoch[ms.rows] == epoch if len(ms.rows) else np.zeros(0, bool)
        out[g] = MessageSamples(ms.rows[keep], ms.t[keep], {s: v[keep] for s, v in ms.signals.items()})
    return out


def _gaps(samples: Mapping[str, MessageSamples], groups: Sequence[str], gap: float, report: LogReport) -> None:
    for g in groups:
        t = samples[g].t
        if len(t) < 2:
            continue
        d = np.diff(t)
        for i in np.flatnonzero(d > gap + 1e-9):
            report.gaps += 1
            if len(report.gap_list) < MAX_LISTED_GAPS:
                report.gap_list.append({"message": g, "start": float(t[i]), "duration": float(d[i])})


def log_stem(log: Path) -> str:
    """Output name of a log: its name without the format suffix (and .gz)."""
    return Path(log.stem).stem if log.suffix.lower() == ".gz" else log.stem


def ingest_log(
    log: str | Path,
    dbc: str | Path | None,
    profile_path: str | Path,
    out_dir: str | Path,
    backjump: float = 1.0,
    allow_truncated: bool = False,
) -> LogReport:
    """Ingest one log: read, screen, decode, resample, write `<out_dir>/<stem>.parquet`; return its report."""
    log = Path(log)
    profile = load_profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    plan = None
    if dbc is not None and not any(c.from_csv for c in profile.channels.values()):
        db = load_dbc(dbc)
        check_against_dbc(profile, db)
        plan = compile_plan(db, profile.can_signals())
    report = LogReport(log=str(log))
    samples, row_epoch = _read(log, profile, plan, backjump, allow_truncated, report)
    _check_sources(log, profile, samples)
    ctx = TransformContext(profile.reference or first_fix(profile, samples))

    groups = profile.required_groups()
    chans = profile.output_channels
    n_epochs = int(row_epoch.max()) + 1 if len(row_epoch) else 0
    report.epochs = n_epochs
    cols: dict[str, list[np.ndarray]] = {c: [] for c in ("t", "segment", *chans)}
    valid_counts = {c: 0 for c in chans}
    next_segment = 0
    for e in range(n_epochs):
        es = _restrict(samples, row_epoch, e)
        _gaps(es, groups, profile.gap, report)
        all_t = np.sort(np.concatenate([es[g].t for g in groups]))
        tg = grid_over(all_t, profile.gap)
        if not len(tg):
            continue
        values, valid = channels_on_grid(profile, es, tg, ctx)
        report.grid_points += len(tg)
        for c in chans:
            valid_counts[c] += int(valid[c].sum())
        ok = np.logical_and.reduce([valid[c] for c in chans])
        breaks = np.flatnonzero(np.diff(tg) > 1.5 * DT) + 1
        seg = segments(ok, breaks)
        values["yaw"] = segment_starts_unwrapped(values["yaw"], seg)
        cols["t"].append(tg[ok])
        cols["segment"].append(seg[ok] + next_segment)
        for c in chans:
            cols[c].append(values[c][ok])
        if ok.any():
            next_segment += int(seg.max()) + 1
    report.segments = next_segment
    report.coverage = {c: (valid_counts[c] / report.grid_points if report.grid_points else 0.0) for c in chans}
    table = {c: (np.concatenate(v) if v else np.zeros(0)) for c, v in cols.items()}
    df = pd.DataFrame(table)
    df["t"] = df["t"].astype(np.float64)
    df["segment"] = df["segment"].astype(np.int32)
    for c in chans:
        df[c] = df[c].astype(np.float64)
    report.rows = len(df)
    out = Path(out_dir) / f"{log_stem(log)}.parquet"
    out.parent.mkdir(parents=True, exist_ok=True)
    tbl = pa.Table.from_pandas(df, preserve_index=False)
    meta = {
        **(tbl.schema.metadata or {}),
        b"ddk": json.dumps({"log": str(log), "profile": profile.name, "longitudinal": profile.longitudinal}).encode(),
    }
    pq.write_table(tbl.replace_schema_metadata(meta), out)
    report.output = str(out)
    return report


# --------------------------------------------------------------------------- the stage


def _ingest_safe(args: tuple) -> tuple[LogReport | None, tuple[str, str, str] | None]:
    """ingest_log for a worker: pipeline errors come back as data (their classes do not unpickle)."""
    try:
        return ingest_log(*args), None
    except errors.InputError as exc:
        return None, (type(exc).__name__, exc.path, exc.problem)
    except PipelineError as exc:
        return None, (type(exc).__name__, "", str(exc))


def _raise(err: tuple[str, str, str]) -> None:
    cls = getattr(errors, err[0], errors.InputError)
    if issubclass(cls, errors.InputError):
        raise cls(err[1], err[2])
    raise cls(err[2])


def _total(reports: Sequence[LogReport]) -> dict:
    ok = [r for r in reports if r.error is None]
    rejected: dict[str, int] = {}
    for r in ok:
        for k, v in r.rejected.items():
            rejected[k] = rejected.get(k, 0) + v
    grid_points = sum(r.grid_points for r in ok)
    chans = sorted({c for r in ok for c in r.coverage})
    cov = {c: (sum(r.coverage.get(c, 0.0) * r.grid_points for r in ok) / grid_points if grid_points else 0.0) for c in chans}
    return {
        "logs": len(reports),
        "logs_failed": len(reports) - len(ok),
        "frames_read": sum(r.frames_read for r in ok),
        "frames_decoded": sum(r.frames_decoded for r in ok),
        "rejected": rejected,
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
    profile = load_profile(profile_path)
    profile.refuse_unsupported(SUPPORTED_FEATURES, "ingest")
    if dbc is not None and not any(c.from_csv for c in profile.channels.values()):
        check_against_dbc(profile, load_dbc(dbc))
    out_dir = Path(out_dir)
    seen: dict[str, str] = {}
    for p in logs:
        stem = log_stem(Path(p))
        if stem in seen:
            raise LogFormatError(p, f"same name as {seen[stem]}: both would be written to {stem}.parquet")
        seen[stem] = str(p)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(str(p), None if dbc is None else str(dbc), str(profile_path), str(out_dir), cfg.backjump_s, cfg.allow_truncated) for p in logs]
    results: dict[int, LogReport] = {}
    own = executor is None
    ex = make_executor(cfg) if own else executor

    def done(i: int, rep: LogReport | None, err: tuple | None) -> None:
        if err is not None:
            if cfg.on_bad_log == "fail":
                _raise(err)
            rep = LogReport(log=jobs[i][0], error=f"{err[1]}: {err[2]}" if err[1] else err[2])
        results[i] = rep  # type: ignore[assignment]
        if progress is not None:
            progress(rep)  # type: ignore[arg-type]

    try:
        if ex is None:
            for i, job in enumerate(jobs):
                done(i, *_ingest_safe(job))
        else:
            futures = {ex.submit(_ingest_safe, job): i for i, job in enumerate(jobs)}
            try:
                for fut in as_completed(futures):
                    done(futures[fut], *fut.result())
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
    finally:
        if own and ex is not None:
            ex.shutdown(wait=True, cancel_futures=True)
    reports = [results[i] for i in range(len(jobs))]
    report = {"total": _total(reports), "reasons": list(REASONS), "logs": [r.to_dict() for r in reports]}
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    return report
