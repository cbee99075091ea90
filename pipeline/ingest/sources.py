"""The sources of a drive, as ingest and streaming read them: the CAN logs in chunks (several files of one drive
merged in time order), the table sources (an INS export) screened, each table's clock offset given or estimated
against a CAN signal, and the per-process caches of the profile and of the DBC's decode plan.

`pipeline.ingest.stage` grids what this reads; `drive_tables` hands a replay the same table samples on the CAN clock.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.decode.messages import MessageSamples, decode_frames
from pipeline.decode.plan import DecodePlan, compile_plan, load_dbc
from pipeline.decode.screening import BusConflict, FrameScreen, Screened, StuckClock, bad_timestamps
from pipeline.errors import ConfigError, LogFormatError, ProfileError
from pipeline.grid.gridding import TimeBaseError, channel_at_samples
from pipeline.ingest.drive import Drive, SourceClock, TableSamples, align_source, read_table
from pipeline.profile.dbc import check_against_dbc
from pipeline.profile.load import load_profile
from pipeline.profile.resolved import SourceSpec, VehicleProfile
from pipeline.readers import DEFAULT_CHUNK_FRAMES, FrameBatch, ReadStats, classify_time_base, concat, empty_log_problem, iter_can_log

CHUNK_FRAMES = DEFAULT_CHUNK_FRAMES  # frames read, screened, decoded and gridded at a time


def drive_sources(profile: VehicleProfile) -> tuple[SourceSpec | None, list[SourceSpec]]:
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


def time_base_of(t: np.ndarray) -> str:
    ok = t[np.isfinite(t)]
    return classify_time_base(float(ok[0]) if len(ok) else None)


def read_tables(drive: Drive, profile: VehicleProfile, tables: Sequence[SourceSpec], backjump: float = 1.0) -> dict[str, TableSamples]:
    out: dict[str, TableSamples] = {}
    for src in tables:
        files = drive.of(src.name)
        if len(files) != 1:
            raise LogFormatError(drive.folder or Path(drive.name), f"source {src.name} needs one file, the drive has {len(files)}")
        cols = sorted({c for spec in profile.channels.values() if spec.from_table and spec.source == src.name for c in spec.inputs})
        if src.align_column is not None:
            cols = sorted({*cols, src.align_column})
        assert src.time_column is not None  # the profile requires time: of a table source
        out[src.name] = read_table(files[0], src.time_column, src.time_scale, cols, backjump)
    return out


def table_feed(drive: Drive, profile: VehicleProfile | str | Path, offsets: Mapping[str, float]) -> dict[str, MessageSamples]:
    """A drive's table sources read and screened as batch ingest reads them, each shifted by its clock offset
    onto the CAN clock (`offsets`: source -> seconds, e.g. report.json's `sources.<name>.offset_s`): the
    `tables` a stream (`pipeline.replay.stream.GridStream`) grids with the frames of a replay."""
    if not isinstance(profile, VehicleProfile):
        profile = profile_of(profile)
    _, tables = drive_sources(profile)
    samples = read_tables(drive, profile, tables)
    missing = [s.name for s in tables if s.name not in offsets]
    if missing:
        raise ConfigError(f"no clock offset for source(s) {', '.join(missing)} of drive {drive.name} (ingest's report.json has them)")
    return {s.name: table_samples(samples[s.name], float(offsets[s.name])) for s in tables}


def table_samples(tbl: TableSamples, offset: float) -> MessageSamples:
    return MessageSamples(np.arange(len(tbl.t)), tbl.t + offset, dict(tbl.columns))


class _Clock:
    """Whether a CAN file's (valid) timestamps ever advance: a log whose frames all carry one time has no clock."""

    def __init__(self) -> None:
        self.n, self.lo, self.hi = 0, np.inf, -np.inf

    def see(self, t: np.ndarray) -> None:
        ok = t[~bad_timestamps(t)]
        if len(ok):
            self.n += len(ok)
            self.lo, self.hi = min(self.lo, float(ok.min())), max(self.hi, float(ok.max()))

    def check(self, path: Path) -> None:
        if self.n > 1 and self.lo == self.hi:
            raise LogFormatError(path, f"timestamps do not advance: all {self.n} frames carry t = {self.lo:g} s (the logger wrote no clock)")


def can_chunks(files: Sequence[Path], allow_truncated: bool, time_zone: str, reads: list[ReadStats]) -> Iterator[FrameBatch]:
    """The CAN frames of a drive in chunks: one file read in chunks (bounded memory); several files (one per bus,
    or parts) merged in time order, each file's own order kept (its out-of-order frames stay out of order)."""
    if len(files) == 1:
        stats = ReadStats()
        reads.append(stats)
        clock = _Clock()
        for chunk in iter_can_log(files[0], CHUNK_FRAMES, allow_truncated=allow_truncated, time_zone=time_zone, stats=stats):
            clock.see(chunk.timestamp)
            yield chunk
        if not stats.frames:  # say so, rather than blame the first signal the profile needs
            raise LogFormatError(files[0], empty_log_problem(files[0], stats))
        clock.check(files[0])
        return
    parts, keys = [], []
    for f in files:
        stats = ReadStats()
        reads.append(stats)
        batch = concat(list(iter_can_log(f, CHUNK_FRAMES, allow_truncated=allow_truncated, time_zone=time_zone, stats=stats)))
        if not stats.frames:
            raise LogFormatError(f, empty_log_problem(f, stats))
        clock = _Clock()
        clock.see(batch.timestamp)
        clock.check(f)
        t = np.where(np.isfinite(batch.timestamp), batch.timestamp, -np.inf)
        parts.append(batch)
        keys.append(np.maximum.accumulate(t) if len(t) else t)
    merged = concat(parts)
    order = np.argsort(np.concatenate(keys), kind="stable")  # running maxima: each file's order is kept
    merged = merged.take(order)
    for i in range(0, len(merged), CHUNK_FRAMES):
        yield merged.take(slice(i, i + CHUNK_FRAMES))


@dataclass
class FirstPass:
    """A drive's CAN frames as the first pass read and screened them, kept when they were one chunk (memory: that
    chunk): ingest grids them from here instead of reading and screening the logs again."""

    chunk: FrameBatch  # the one chunk the logs gave
    reads: list[ReadStats]  # what reading them found
    screened: list[tuple[FrameBatch, Screened]]  # FrameScreen's push(chunk), then its finish()

    def screen(self) -> _Screened:
        return _Screened(self)


class _Screened(FrameScreen):
    """A FrameScreen that hands out the first pass's answers for its one chunk (the same frames, screened once)."""

    def __init__(self, first: FirstPass) -> None:
        self._answers = list(first.screened)
        self._chunk = first.chunk

    def push(self, frames: FrameBatch) -> tuple[FrameBatch, Screened]:
        assert frames is self._chunk and len(self._answers) == 2, "a FirstPass screens the one chunk it kept"
        return self._answers.pop(0)

    def finish(self) -> tuple[FrameBatch, Screened]:
        return self._answers.pop(0)


def align_series(
    log: Path,
    files: Sequence[Path],
    profile: VehicleProfile,
    plan: DecodePlan,
    backjump: float,
    allow_truncated: bool,
    autos: Sequence[SourceSpec],
    keep: list[FirstPass] | None = None,
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], tuple[float, float]]:
    """First pass over the CAN logs for `clock_offset: auto`: each alignment channel at its message's accepted
    sample times (after bus, direction, checksum and counter screening), and the accepted frames' time span.
    `keep`: gets the frames and their screening (a `FirstPass`) when the logs were one chunk."""
    reads: list[ReadStats] = []
    screen = FrameScreen(plan, backjump)
    series: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {s.name: ([], []) for s in autos}
    span: tuple[float, float] | None = None
    first: list[FrameBatch] = []  # the chunk read and its screening, while there is one chunk
    screened: list[tuple[FrameBatch, Screened]] = []
    n_chunks = 0

    def read() -> Iterator[FrameBatch]:
        nonlocal n_chunks
        for chunk in can_chunks(files, allow_truncated, profile.time_zone_name, reads):
            n_chunks += 1
            if n_chunks == 1 and keep is not None:
                first.append(chunk)
            else:  # more than a chunk: ingest reads the logs again (memory bounded by the chunk)
                first.clear()
                screened.clear()
            yield chunk

    groups = {g for s in autos if s.align_channel is not None for g in s.align_channel.groups()}
    align_codes = np.array([k for k, mp in enumerate(plan.messages) if mp.name in groups], np.int64)
    try:
        for chunk, scr in screen.run(read()):
            if first:
                screened.append((chunk, scr))
            acc = scr.accepted
            if not acc.any():
                continue
            if (scr.epoch[acc] != 0).any():
                raise TimeBaseError(
                    "the CAN log jumps back in time (a second time base): one clock offset cannot place the table sources on both; split the log at the jump"
                )
            t = chunk.timestamp[acc]
            span = (float(t.min()), float(t.max())) if span is None else (min(span[0], float(t.min())), max(span[1], float(t.max())))
            decoded = decode_frames(chunk, plan, acc & np.isin(scr.code, align_codes), scr.code)  # the alignment messages only
            for s in autos:
                assert s.align_channel is not None
                ts, vs = channel_at_samples(s.align_channel, decoded, profile.reference)
                series[s.name][0].append(ts)
                series[s.name][1].append(vs)
    except (BusConflict, TimeBaseError, StuckClock) as exc:
        raise LogFormatError(log, str(exc)) from None
    if span is None:
        raise LogFormatError(log, "no CAN frame passed screening: no reference clock for the table sources")
    out = {n: (np.concatenate(ts) if ts else np.zeros(0), np.concatenate(vs) if vs else np.zeros(0)) for n, (ts, vs) in series.items()}
    if keep is not None and n_chunks == 1 and first and len(first[0]) and len(screened) == 2:
        keep.append(FirstPass(first[0], reads, screened))
    return out, span


def estimated_clocks(
    log: Path,
    can_files: Sequence[Path],
    profile: VehicleProfile,
    plan: DecodePlan,
    tables: Sequence[SourceSpec],
    samples: Mapping[str, TableSamples],
    backjump: float,
    allow_truncated: bool,
    keep: list[FirstPass] | None = None,
) -> dict[str, SourceClock]:
    """The clocks of the tables with `clock_offset: auto`, estimated against their `align.with` signal (a first pass over
    the CAN logs; `keep`: gets that pass's frames and screening when the logs were one chunk, `align_series`)."""
    clocks: dict[str, SourceClock] = {}
    autos = [s for s in tables if s.clock_offset is None]
    if not autos:
        return clocks
    ref, span = align_series(log, can_files, profile, plan, backjump, allow_truncated, autos, keep)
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
    profile = profile_of(profile_path)
    can_src, tables = drive_sources(profile)
    if not tables or can_src is None:
        return {}, {}
    plan = plan_of(dbc, profile_path)
    can_files = [Path(p) for p in drive.of(can_src.name)]
    log = Path(drive.folder) if drive.folder is not None else can_files[0]
    samples = read_tables(drive, profile, tables, backjump)
    clocks = estimated_clocks(log, can_files, profile, plan, tables, samples, backjump, allow_truncated)
    offsets = {s.name: (clocks[s.name].offset_s if s.name in clocks else float(s.clock_offset or 0.0)) for s in tables}
    return {s.name: table_samples(samples[s.name], offsets[s.name]) for s in tables}, offsets


def file_key(path: str | Path) -> tuple[str, int, int]:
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
def _plan_cached(dbc_key: tuple[str, int, int], profile_key: tuple[str, int, int], dbc: str, profile_path: str) -> DecodePlan:
    profile = _profile_cached(profile_key, profile_path)
    db = load_dbc(dbc)
    check_against_dbc(profile, db)
    return compile_plan(db, profile.can_signals(), profile)


def profile_of(path: str | Path) -> VehicleProfile:
    """load_profile, once per process and file version (a map over 1,000 logs parses it once per worker)."""
    return _profile_cached(file_key(path), str(path))


def plan_of(dbc: str | Path, profile_path: str | Path) -> DecodePlan:
    """The checked decode plan of a DBC and profile, once per process and file versions (cantools' parse is slow)."""
    return _plan_cached(file_key(dbc), file_key(profile_path), str(dbc), str(profile_path))
