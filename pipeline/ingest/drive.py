"""Drives made of several sources: which files form one drive, and one time base for all of them.

A drive is one recording, ingested into one Parquet file. With a profile of one
source (v1, or a single CAN source) every log file is a drive. With several
sources (say the CAN log and a GNSS/INS export) a drive is a folder
(docs/contracts.md, "Drives"):

- every folder under `ingest.logs` (itself included) that directly holds a
  file of a source is one drive, named after the folder;
- a table source's file is the one file in the folder whose name matches its
  `match` glob (none or two: a one-line error naming the folder and the glob);
- a CAN source's files are those matching its `match` (default: every CAN log
  in the folder that no table source claims); several files (one per bus, or
  a log split in parts) are one drive;
- files no source claims are listed in the drive's report, never read.

Each table source has its own clock: `clock_offset` seconds are added to its
time column (times its `scale`) to put it on the reference clock, the CAN
log's. `clock_offset: auto` estimates the offset by cross-correlating a column
the table carries (the INS's speed) with a signal of the reference (the mean
wheel speed): the normalised (Pearson) correlation over every lag at which the
two overlap by at least `min_overlap_s`, by FFT on a 10 ms grid, then refined
on the raw samples to a fraction of a millisecond. Clocks of different kinds
are fine (a boot-clock CAN log against a UTC-epoch INS: a lag of 1.7e9 s). The
estimate, its correlation, its residual (whole and worst stretch) and the
offsets of the source's two halves go into report.json; a weak peak, a stretch
where the aligned signals disagree (MAX_RESIDUAL), a table clock that jumps back
(`read_table`) or sources that do not overlap in time after their offsets are
one-line errors naming the files; halves whose offsets differ by more than the
grid step are a warning.
"""

from __future__ import annotations

import fnmatch
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.fft import next_fast_len
from scipy.optimize import minimize_scalar

from pipeline.errors import LogFormatError

if TYPE_CHECKING:
    from pipeline.profile.resolved import SourceSpec

GRID_S = 0.01  # [s] step of the coarse correlation grid
MAX_SAMPLE_GAP_S = 0.5  # [s] samples further apart are a hole in the signal, not interpolated across
MIN_OVERLAP_S = 10.0  # [s] an offset is estimated only from lags with at least this much common signal
MIN_CORRELATION = 0.9  # a weaker peak is no estimate (the signals do not match)
SMOOTH_S = 0.2  # [s] box filter of the fine search (well above both sample periods, below the driving)
# The aligned signals must agree in every stretch of MIN_OVERLAP_S (the signal one estimate needs), as well as the
# whole must: a stretch's RMS residual from the linear fit of the source on the reference, over the source's spread,
# at most what MIN_CORRELATION allows the whole (sqrt(1 - 0.9^2) = 0.44). A clock that jumped, or a stretch of other
# data, gives ~1 there while the whole still correlates at 0.97.
MAX_RESIDUAL = float(np.sqrt(1.0 - MIN_CORRELATION**2))
DRIFT_WARN_S = 0.02  # [s] the ingest grid step: offsets of a drive's two halves further apart misplace samples by a step


def _smooth(v: np.ndarray, w: np.ndarray, h: float) -> np.ndarray:
    """Box-filtered values (NaN where the window holds less than half valid points)."""
    k = max(int(round(SMOOTH_S / h)), 1)
    kernel = np.ones(k)
    num = np.convolve(v * w, kernel, mode="same")
    # a signal without holes (the usual case): the window's count of points is known, a convolution fewer
    den = _window_counts(len(w), k) if len(w) >= k and w.all() else np.convolve(w, kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den >= 0.5 * k, num / den, np.nan)


def _window_counts(n: int, k: int) -> np.ndarray:
    """np.convolve(np.ones(n), np.ones(k), mode="same") for n >= k, exactly (whole numbers): how many of the n
    points the window of k centred at each lies over."""
    i = np.arange((k - 1) // 2, (k - 1) // 2 + n)
    return np.minimum(np.minimum(i + 1, k), n + k - 1 - i).astype(np.float64)


# --------------------------------------------------------------------------- grouping files into drives


@dataclass(frozen=True)
class Drive:
    """The files of one recording: per source, the paths that feed it."""

    name: str
    folder: Path | None  # None: a single-file drive (one-source profile)
    files: Mapping[str, tuple[Path, ...]]  # source name -> its files (a table source has exactly one)
    ignored: tuple[Path, ...] = ()  # files in the folder no source claims
    problem: LogFormatError | None = None  # a folder that is no valid drive (find_drives(skip_broken=True)); ingesting it raises this

    def of(self, source: str) -> tuple[Path, ...]:
        return self.files.get(source, ())

    def describe(self) -> dict:
        return {
            "name": self.name,
            "folder": None if self.folder is None else str(self.folder),
            "files": {s: [str(p) for p in ps] for s, ps in self.files.items()},
            "ignored": [str(p) for p in self.ignored],
            **({"problem": str(self.problem)} if self.problem is not None else {}),
        }


def _kind(path: Path) -> str | None:
    from pipeline.readers import kind_of

    try:
        return kind_of(path)
    except LogFormatError:
        return None


def _is_table(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith((".csv", ".csv.gz", ".parquet", ".pq"))


def _drive_in(folder: Path, sources: Sequence, name: str) -> Drive | None:
    """The drive a folder holds, or None when it holds no file of any source."""
    entries = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    claimed: dict[Path, str] = {}
    files: dict[str, tuple[Path, ...]] = {}
    for src in sources:
        if src.kind != "table":
            continue
        if src.match is None:
            raise LogFormatError(folder, f"table source {src.name} needs a match: glob to find its file in a drive folder")
        hits = [p for p in entries if fnmatch.fnmatch(p.name, src.match) and _is_table(p)]
        if len(hits) > 1:
            raise LogFormatError(
                folder, f"{len(hits)} files match sources.{src.name}.match {src.match!r} ({', '.join(p.name for p in hits)}); a drive has one"
            )
        files[src.name] = tuple(hits)
        claimed.update({p: src.name for p in hits})
    for src in sources:
        if src.kind != "can":
            continue
        hits = [p for p in entries if p not in claimed and _kind(p) == "can" and (src.match is None or fnmatch.fnmatch(p.name, src.match))]
        files[src.name] = tuple(hits)
        claimed.update({p: src.name for p in hits})
    if not any(files.values()):
        return None
    for src in sources:
        if not files.get(src.name):
            what = f"match {src.match!r}" if src.match else "a CAN log"
            raise LogFormatError(
                folder, f"drive {name}: no file of source {src.name} ({what}); a drive folder holds one file per table source and its CAN logs"
            )
    ignored = tuple(p for p in entries if p not in claimed)
    return Drive(name, folder, files, ignored)


def find_drives(logs: str | Path | Sequence[str | Path], sources: Sequence, skip_broken: bool = False) -> list[Drive]:
    """The drives under `logs` (a folder, a file, or several of either) for a profile's `sources`
    (`pipeline.profile.dbc.SourceSpec`s: name, kind, match).

    One source: every log file is a drive (its stem). Several: every folder holding a
    source's file is a drive (see the module docs). Names must be unique (each is a Parquet file).
    A folder that is no valid drive (a source's file missing, two files for one table source) is an
    error, or with `skip_broken` (`ingest.on_bad_log: skip`) a Drive carrying its `problem`, so that
    the run records it and goes on with the others.
    """
    paths = [Path(p) for p in ([logs] if isinstance(logs, (str, Path)) else logs)]
    sources = list(sources)
    drives: list[Drive] = []
    if len(sources) <= 1:
        from pipeline.readers import find_logs, log_stem

        name = sources[0].name if sources else "can"
        for p in paths:
            for log in find_logs(p):
                drives.append(Drive(log_stem(log), None, {name: (log,)}))
    else:
        for p in paths:
            if p.is_file():
                raise LogFormatError(
                    p, f"the profile has {len(sources)} sources ({', '.join(s.name for s in sources)}): give a drive folder, not one file"
                )
            if not p.is_dir():
                raise LogFormatError(p, "no such log folder")
            found = []
            for folder in [p, *sorted(d for d in p.rglob("*") if d.is_dir() and not d.name.startswith("."))]:
                try:
                    drive = _drive_in(folder, sources, folder.name)
                except LogFormatError as exc:
                    if not skip_broken:
                        raise
                    drive = Drive(folder.name, folder, {}, problem=exc)
                if drive is not None:
                    found.append(drive)
            if not found:
                raise LogFormatError(p, f"no drive folder found: none holds a file of every source ({', '.join(_wanted(s) for s in sources)})")
            drives.extend(found)
    seen: dict[str, Drive] = {}
    for d in drives:
        if d.name in seen:
            a, b = seen[d.name], d
            where = (
                (a.folder, b.folder)
                if a.folder is not None and b.folder is not None
                else (a.of(next(iter(a.files)))[0], b.of(next(iter(b.files)))[0])
            )
            raise LogFormatError(where[1], f"same drive name as {where[0]}: both would be written to {d.name}.parquet")
        seen[d.name] = d
    return drives


def _wanted(src: SourceSpec) -> str:
    return f"{src.name}: {src.match}" if src.match else f"{src.name}: CAN logs"


# --------------------------------------------------------------------------- table sources


@dataclass
class TableSamples:
    """One table source's samples, time-sorted, on its OWN clock (before its offset)."""

    path: Path
    t: np.ndarray  # [s] time column * scale
    columns: dict[str, np.ndarray]  # NaN where a cell held no number
    rows: int  # data rows in the file
    rejected: dict[str, int] = field(default_factory=dict)  # rows dropped, by reason
    bad_values: dict[str, int] = field(default_factory=dict)  # cells that were not numbers, per column
    empty_values: dict[str, int] = field(default_factory=dict)  # empty cells (Parquet: nulls), per column


TABLE_REASONS = ("garbage_line", "bad_timestamp", "out_of_order", "duplicate", "conflicting_duplicate")


def same_time_screen(t: np.ndarray, values: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Rows (in time order) that share their time with another row -> (duplicate, conflicting), boolean masks.

    One time, one value: when every row of a time holds the same values (NaN equal to NaN) the first is kept
    and the others are `duplicate`; when any two differ (a number against a number, or against an empty
    cell) nothing says which is right, so every row of that time is `conflicting_duplicate`."""
    n = len(t)
    if n < 2:
        return np.zeros(n, bool), np.zeros(n, bool)
    tied = np.concatenate(([False], t[1:] == t[:-1]))
    same = tied.copy()
    for v in values.values():
        same[1:] &= (v[1:] == v[:-1]) | (np.isnan(v[1:]) & np.isnan(v[:-1]))
    group = np.cumsum(~tied) - 1  # one id per distinct time
    conflicting = (np.bincount(group, weights=(tied & ~same).astype(np.float64)) > 0)[group]
    return tied & ~conflicting, conflicting


def check_advances(path: Path, t: np.ndarray, time_column: str) -> None:
    """A time column that never advances (every row at one time: a constant, or a column of the wrong unit)
    is no recording of a signal over time: an error naming the file, not one row kept."""
    if len(t) >= 2 and float(t.max()) == float(t.min()):
        raise LogFormatError(path, f"time column {time_column!r} does not advance: all {len(t)} rows are at {float(t[0]):.3f} s")


def read_table(path: str | Path, time_column: str, time_scale: float, columns: Sequence[str], backjump: float = 1.0) -> TableSamples:
    """A table source's file (CSV, or Parquet) -> its rows, screened: rows whose time is not a finite number
    are `bad_timestamp` (CSV: unparseable lines `garbage_line`), rows earlier than the latest kept one
    `out_of_order`, rows at one time `duplicate` / `conflicting_duplicate` (`same_time_screen`).

    A time column that does not advance, or that jumps back by more than `backjump` seconds (a clock reset:
    a second time base), is an error naming the file and the line: one clock offset cannot put both parts
    on the reference clock, and the part after the jump would be gridded at the wrong times."""
    path = Path(path)
    cols = list(dict.fromkeys(columns))
    if path.name.lower().endswith((".parquet", ".pq")):
        t, values, garbage, bad, empty = _read_parquet(path, time_column, cols)
        where, line = "row", np.arange(1, len(t) + 1)
    else:
        from pipeline.readers import read_csv_log

        table = read_csv_log(path, time_column, 1.0, cols)
        t, values, garbage, bad, empty = table.t, table.columns, table.garbage_lines, table.bad_values, table.empty_values
        where, line = "line", table.line
    t = np.asarray(t, np.float64) * float(time_scale)
    finite = np.isfinite(t) & (np.abs(t) < 1e12)
    rows = len(t) + garbage
    t, values, line = t[finite], {c: v[finite] for c, v in values.items()}, np.asarray(line)[finite]
    check_advances(path, t, time_column)
    latest = np.maximum.accumulate(np.concatenate(([-np.inf], t)))[:-1]
    keep_order = t >= latest
    back = latest - t
    if len(t) and np.nanmax(np.where(np.isfinite(back), back, 0.0)) > backjump:
        i = int(np.argmax(np.where(np.isfinite(back), back, 0.0)))
        raise LogFormatError(
            path,
            f"time column {time_column!r} jumps back {back[i]:.3f} s at {where} {int(line[i])} ({latest[i]:.3f} -> {t[i]:.3f} s): "
            "a clock reset; one clock offset cannot put both parts on the reference clock (split the file at the jump)",
        )
    kept = np.flatnonzero(keep_order)
    dup_k, conflict_k = same_time_screen(t[kept], {c: v[kept] for c, v in values.items()})
    dup, conflict = np.zeros(len(t), bool), np.zeros(len(t), bool)
    dup[kept[dup_k]], conflict[kept[conflict_k]] = True, True
    keep = keep_order & ~dup & ~conflict
    rejected = {
        "garbage_line": int(garbage),
        "bad_timestamp": int((~finite).sum()),
        "out_of_order": int((~keep_order).sum()),
        "duplicate": int(dup.sum()),
        "conflicting_duplicate": int(conflict.sum()),
    }
    return TableSamples(path, t[keep], {c: v[keep] for c, v in values.items()}, rows, rejected, dict(bad), dict(empty))


def _read_parquet(path: Path, time_column: str, cols: list[str]) -> tuple[np.ndarray, dict[str, np.ndarray], int, dict[str, int], dict[str, int]]:
    import pyarrow.parquet as pq

    if not path.is_file():
        raise LogFormatError(path, "table file not found")
    try:
        schema = pq.read_schema(path)
        missing = [c for c in [time_column, *cols] if c not in schema.names]
        if missing:
            raise LogFormatError(path, f"column(s) {', '.join(missing)} missing (the profile maps them)")
        table = pq.read_table(path, columns=[time_column, *[c for c in cols if c != time_column]])
    except LogFormatError:
        raise
    except Exception as exc:  # noqa: BLE001 - pyarrow raises several types on a damaged file
        raise LogFormatError(path, f"not a readable Parquet file ({str(exc).splitlines()[0][:200]})") from None
    out: dict[str, np.ndarray] = {}
    bad: dict[str, int] = {}
    empty: dict[str, int] = {}
    for c in [time_column, *cols]:
        col = table.column(c)
        try:
            out[c] = col.to_numpy(zero_copy_only=False).astype(np.float64)
        except (TypeError, ValueError):
            raise LogFormatError(path, f"column {c!r} is not numeric ({col.type})") from None
        empty[c] = int(col.null_count)  # a null is an empty cell; a stored NaN is a value that is not a number
        bad[c] = int(np.isnan(out[c]).sum()) - empty[c]
    t = out.pop(time_column)
    bad.pop(time_column)
    empty.pop(time_column)
    return t, out, 0, bad, empty


# --------------------------------------------------------------------------- clock offsets


@dataclass(frozen=True)
class OffsetEstimate:
    offset_s: float  # add to the source's time to get the reference clock
    correlation: float  # Pearson correlation of the two signals at that offset
    overlap_s: float  # common time of the two signals at that offset
    lags_tried: int
    residual: float = 0.0  # RMS residual of the source's signal from its linear fit on the reference, over the source's spread
    worst_residual: float = 0.0  # the same in the worst stretch of min_overlap_s
    worst_at: tuple[float, float] = (0.0, 0.0)  # [s] that stretch, on the reference clock
    halves: tuple[float, float] | None = None  # offsets estimated on the first and the second half alone (None: too short)

    @property
    def drift_s(self) -> float | None:
        return None if self.halves is None else self.halves[1] - self.halves[0]


def _uniform(t: np.ndarray, v: np.ndarray, h: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Samples (sorted, finite) -> (t0, values, valid) on a grid of step h over their span; holes longer
    than MAX_SAMPLE_GAP_S are invalid."""
    grid = _Grid.of(t, h)
    return grid.t0, grid.values(v), grid.valid


@dataclass(frozen=True)
class _Grid:
    """The step-h grid over sorted sample times and which of its points lie in a hole: what `_uniform` needs
    of the times alone, so that one signal's values with another centring reuse it."""

    t: np.ndarray
    t0: float
    tg: np.ndarray
    ok: np.ndarray  # bool: grid points within MAX_SAMPLE_GAP_S samples
    valid: np.ndarray  # ok as 0/1 floats (the FFT weights)

    @classmethod
    def of(cls, t: np.ndarray, h: float) -> _Grid:
        t0 = float(t[0])
        n = int(np.floor((t[-1] - t0) / h)) + 1
        tg = t0 + h * np.arange(n)
        nxt = np.clip(np.searchsorted(t, tg, side="left"), 0, len(t) - 1)
        prv = np.clip(nxt - 1, 0, len(t) - 1)
        span = np.where(t[nxt] == tg, 0.0, t[nxt] - t[prv])
        ok = span <= MAX_SAMPLE_GAP_S
        return cls(t, t0, tg, ok, ok.astype(np.float64))

    def values(self, v: np.ndarray) -> np.ndarray:
        return np.where(self.ok, np.interp(self.tg, self.t, v), 0.0)


def _series(t: np.ndarray, v: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    t, v = np.asarray(t, np.float64), np.asarray(v, np.float64)
    ok = np.isfinite(t) & np.isfinite(v)
    t, v = t[ok], v[ok]
    if np.any(t[1:] < t[:-1]):  # in time order already (the usual case), a stable sort would move nothing
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
    if len(t) < 10:
        raise ValueError(f"{what} has {len(t)} finite samples; an offset needs a signal")
    return t, v


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    """np.corrcoef(x, y)[0, 1], the same operations in the same order (so the same bits) without its generality,
    which costs more than the arithmetic on the fine search's few thousand points."""
    m = np.empty((2, len(x)))
    m[0], m[1] = x, y
    m -= m.mean(axis=1)[:, None]
    c = np.dot(m, m.T.conj())  # (as corrcoef: a @ a.T, the BLAS call whose rounding the result carries)
    c *= np.true_divide(1, m.shape[1] - 1)
    # corrcoef divides the matrix by the deviations row-wise, then column-wise: for c[0, 1] that is these two
    # float64 divisions; and a Python clip (np.clip on one number costs more than the rest of this function)
    s0, s1 = math.sqrt(float(c[0, 0])), math.sqrt(float(c[1, 1]))
    if s0 == 0.0 or s1 == 0.0:  # a constant signal: 0 / 0 in corrcoef
        return math.nan
    r = float(c[0, 1]) / s0 / s1
    return min(max(r, -1.0), 1.0)


def _prefix(x: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(x)))


def _sliding(c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """sum(x[lo[k] : hi[k]]) for every k, from x's prefix sums c = _prefix(x) (lo <= hi)."""
    return c[hi] - c[lo]


class _Reference:
    """The reference signal of `estimate_offset`, shared by the whole source and its two halves: its grid, and its
    transforms for the coarse search (by FFT size; the Pearson correlation does not depend on either signal's
    centring, so the halves' coarse search uses the whole's)."""

    def __init__(self, rt: np.ndarray, rv: np.ndarray, h: float) -> None:
        self.rt, self.rv, self.grid = rt, rv, _Grid.of(rt, h)
        self.a: np.ndarray | None = None  # the values as the whole drive's estimate centred them
        self.size = 0  # the whole drive's FFT size
        self._fft: dict[tuple[str, int], np.ndarray] = {}
        self._prefix: dict[str, np.ndarray] = {}

    def transform(self, what: str, size: int) -> np.ndarray:
        """rfft at `size` of the valid weights (w), the values (1) or their squares (2) (the values of the first
        estimate), each taken once and only where a sum needs it."""
        if (what, size) not in self._fft:
            assert self.a is not None
            x = {"w": self.grid.valid, "1": self.a, "2": self.a * self.a}[what]
            self._fft[what, size] = np.fft.rfft(x, size)
        return self._fft[what, size]

    def prefix(self, what: str) -> np.ndarray:
        """_prefix of the valid weights (w), the values (1) or their squares (2), as `transform`."""
        if what not in self._prefix:
            assert self.a is not None
            self._prefix[what] = _prefix({"w": self.grid.valid, "1": self.a, "2": self.a * self.a}[what])
        return self._prefix[what]


def _coarse(ref: _Reference, a: np.ndarray, b: np.ndarray, wb: np.ndarray, h: float, min_overlap_s: float) -> tuple[int, int]:
    """(k, lags with enough overlap): the lag index of the largest Pearson correlation of a (the reference's values)
    and b over every lag with min_overlap_s of common signal. The six sums c[k] = sum_i x[i] y[i - L],
    L = k - (len(b) - 1), each over the common valid points: by FFT where both signals weigh in (sum a b, and any
    sum against a signal with holes), as a prefix-sum difference over the overlap where the other side has none
    (the usual case, no holes: five of the six)."""
    na, nb = len(a), len(b)
    n = na + nb - 1
    if ref.a is None:  # the first (whole drive's) estimate: its values, and a transform size the halves' fit in
        ref.a, ref.size = a, next_fast_len(n, real=True)
    size = ref.size if ref.size >= n else next_fast_len(n, real=True)
    full_a, full_b = bool(ref.grid.ok.all()), bool(wb.all())
    fb: dict[str, np.ndarray] = {}

    def fft_b(name: str, y: np.ndarray) -> np.ndarray:
        if name not in fb:
            fb[name] = np.fft.rfft(y[::-1], size)
        return fb[name]

    def xc(fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        return np.fft.irfft(fx * fy, size)[:n]

    lag = np.arange(n) - (nb - 1)
    lo_a, hi_a = np.maximum(lag, 0), np.minimum(na, nb + lag)  # the overlap [lo, hi) in a's indices
    lo_b, hi_b = lo_a - lag, hi_a - lag  # ... and in b's
    n_ = (
        (hi_a - lo_a).astype(np.float64)
        if full_a and full_b
        else _sliding(ref.prefix("w"), lo_a, hi_a)
        if full_b
        else _sliding(_prefix(wb), lo_b, hi_b)
        if full_a
        else np.rint(xc(ref.transform("w", size), fft_b("w", wb)))
    )
    sa = _sliding(ref.prefix("1"), lo_a, hi_a) if full_b else xc(ref.transform("1", size), fft_b("w", wb))
    saa = _sliding(ref.prefix("2"), lo_a, hi_a) if full_b else xc(ref.transform("2", size), fft_b("w", wb))
    sb = _sliding(_prefix(b), lo_b, hi_b) if full_a else xc(ref.transform("w", size), fft_b("1", b))
    sbb = _sliding(_prefix(b * b), lo_b, hi_b) if full_a else xc(ref.transform("w", size), fft_b("2", b * b))
    sab = xc(ref.transform("1", size), fft_b("1", b))
    enough = n_ * h >= min_overlap_s
    if not enough.any():
        return -1, 0
    with np.errstate(invalid="ignore", divide="ignore"):
        var = (n_ * saa - sa * sa) * (n_ * sbb - sb * sb)
        r = np.where(enough & (var > 0), (n_ * sab - sa * sb) / np.sqrt(np.where(var > 0, var, 1.0)), -np.inf)
    return int(np.argmax(r)), int(enough.sum())


def estimate_offset(
    ref_t: np.ndarray,
    ref_v: np.ndarray,
    src_t: np.ndarray,
    src_v: np.ndarray,
    *,
    min_overlap_s: float = MIN_OVERLAP_S,
    min_correlation: float = MIN_CORRELATION,
    step_s: float = GRID_S,
    halve: bool = True,
) -> OffsetEstimate:
    """The offset d (src time + d = ref time) that best lines up two samplings of one quantity.

    Coarse: the Pearson correlation at every lag of a `step_s` grid with at least `min_overlap_s`
    of common signal (FFT, O(n log n) whatever the clocks' distance). Fine: the correlation of the
    raw source samples against the linearly interpolated reference, maximised within one step of
    the coarse peak. Raises ValueError (the caller names the files) when no lag overlaps enough or
    the best correlation is below `min_correlation`. Also measured (`align_source` judges them): the
    residual after alignment, as a whole and in its worst stretch, and (`halve`) the offsets of the
    source's first and second half estimated alone, whose difference is the clocks' drift.
    """
    rt, rv = _series(ref_t, ref_v, "the reference signal")
    st, sv = _series(src_t, src_v, "the source's signal")
    return _estimate(_Reference(rt, rv, float(step_s)), st, sv, min_overlap_s, min_correlation, float(step_s), halve)


def _estimate(ref: _Reference, st: np.ndarray, sv: np.ndarray, min_overlap_s: float, min_correlation: float, h: float, halve: bool) -> OffsetEstimate:
    rt, rv = ref.rt, ref.rv
    mean = 0.5 * (rv.mean() + sv.mean())  # centring keeps the FFT sums well conditioned
    ta, a, wa = ref.grid.t0, ref.grid.values(rv - mean), ref.grid.valid
    tb, b, wb = _uniform(st, sv - mean, h)
    k, lags_tried = _coarse(ref, a, b, wb, h, min_overlap_s)
    if k < 0:
        span_a, span_b = rt[-1] - rt[0], st[-1] - st[0]
        raise ValueError(f"the signals never overlap by {min_overlap_s:g} s at any offset (spans {span_a:.1f} s and {span_b:.1f} s)")
    coarse = (k - (len(b) - 1)) * h + ta - tb

    # Fine: both signals low-passed (a box of SMOOTH_S) before the sub-step search. On raw samples the
    # peak is biased towards lags that put one signal's samples midway between the other's, where
    # linear interpolation averages the noise of two samples (measured: 3-5 ms on the 10 ms grid).
    fa, fb = _smooth(a, wa, h), _smooth(b, wb, h)
    ga = ref.grid.tg
    gb = tb + h * np.arange(len(b))

    finite_a = np.isfinite(fa)
    gaps_a = np.concatenate(([0], np.cumsum(~finite_a)))  # non-finite points of fa before each index
    finite_b = bool(np.isfinite(fb).all())
    seen: dict[float, tuple[float, float]] = {}  # the search's last point is its best, asked for again below

    def corr(d: float) -> tuple[float, float]:
        d = float(d)
        if d not in seen:
            seen[d] = corr_at(d)
        return seen[d]

    def corr_at(d: float) -> tuple[float, float]:
        lo, hi = max(ga[0], gb[0] + d), min(ga[-1], gb[-1] + d)
        i, j = int(ga.searchsorted(lo, "left")), int(ga.searchsorted(hi, "right"))  # ga increases: [lo, hi] is a slice
        if gaps_a[j] == gaps_a[i]:  # all finite (the usual case): the slice itself, the same values as picked out
            if j - i < 10:
                return -1.0, 0.0
            x, y = fa[i:j], np.interp(ga[i:j] - d, gb, fb)
        else:
            inside = finite_a[i:j]
            if inside.sum() < 10:
                return -1.0, 0.0
            x = fa[i:j][inside]
            y = np.interp(ga[i:j][inside] - d, gb, fb)
        if not finite_b:
            ok = np.isfinite(y)
            if ok.sum() < 10:
                return -1.0, 0.0
            x, y = x[ok], y[ok]
        c = _pearson(x, y)
        return (float(c) if np.isfinite(c) else -1.0), float(len(y) * h)

    # searched as a step from the coarse offset: the bounded search's tolerance grows with |x| (~25 s at 1.7e9 s)
    fine = minimize_scalar(lambda e: -corr(coarse + e)[0], bounds=(-1.5 * h, 1.5 * h), method="bounded", options={"xatol": 1e-6})
    d = coarse + float(fine.x)
    c, overlap = corr(d)
    if c < min_correlation:
        raise ValueError(f"best correlation {c:.3f} at offset {d:.3f} s is below {min_correlation:g}: the signals do not match")
    if not halve:  # a half's estimate: only its offset is kept
        return OffsetEstimate(d, c, overlap, lags_tried)
    residual, worst, worst_at = _residuals(ga, fa, gb, fb, d, min_overlap_s)
    halves = None
    if st[-1] - st[0] >= 2 * min_overlap_s:
        mid = 0.5 * (st[0] + st[-1])
        parts = []
        for part in (st <= mid, st > mid):
            try:
                if part.sum() < 10:  # as _series would refuse it
                    raise ValueError("too few samples")
                parts.append(_estimate(ref, st[part], sv[part], min_overlap_s, 0.0, h, False))
            except ValueError:
                break
        if len(parts) == 2:
            halves = (parts[0].offset_s, parts[1].offset_s)
    return OffsetEstimate(d, c, overlap, lags_tried, residual, worst, worst_at, halves)


def _residuals(ga: np.ndarray, fa: np.ndarray, gb: np.ndarray, fb: np.ndarray, d: float, window_s: float) -> tuple[float, float, tuple[float, float]]:
    """At offset d: the source's (low-passed) signal against its least-squares linear fit on the reference's (the two
    may differ in unit and sign: deg/s against rad/s): the RMS residual over the source's spread, as a whole and in
    the worst stretch of `window_s` (its span on the reference clock)."""
    y = np.interp(ga - d, gb, fb, left=np.nan, right=np.nan)
    ok = np.isfinite(fa) & np.isfinite(y)
    x, y, tg = fa[ok], y[ok], ga[ok]
    if len(x) < 10 or np.std(y) == 0:
        return 0.0, 0.0, (0.0, 0.0)
    gain, bias = np.polyfit(x, y, 1)
    r2 = (y - (gain * x + bias)) ** 2
    spread = float(np.std(y))
    k = np.floor((tg - tg[0]) / window_s).astype(np.int64)
    # the last, partial stretch joins the one before it (a stretch of a few samples says little)
    if len(k) and k[-1] > 0 and tg[-1] - (tg[0] + k[-1] * window_s) < 0.5 * window_s:
        k[k == k[-1]] = k[-1] - 1
    per = np.sqrt(np.bincount(k, weights=r2) / np.maximum(np.bincount(k), 1)) / spread
    w = int(np.argmax(per))
    inside = tg[k == w]
    return float(np.sqrt(r2.mean()) / spread), float(per[w]), (float(inside[0]), float(inside[-1]))


# --------------------------------------------------------------------------- one time base


@dataclass(frozen=True)
class SourceClock:
    """How one source was put on the reference clock (a report.json entry)."""

    source: str
    files: tuple[str, ...]
    offset_s: float
    method: str  # given | estimated
    reference: str | None = None  # what it was aligned with (estimated)
    correlation: float | None = None
    span: tuple[float, float] = (0.0, 0.0)  # [s] its samples' first and last time, on the reference clock
    overlap: tuple[float, float] = (0.0, 0.0)  # [s] the part of it the reference covers
    residual: float | None = None  # estimated: RMS residual after alignment over the signal's spread (whole drive)
    worst_residual: float | None = None  # ... in its worst stretch of min_overlap_s (refused above MAX_RESIDUAL)
    halves: tuple[float, float] | None = None  # estimated: the offsets of the first and second half alone
    warnings: tuple[str, ...] = ()  # e.g. the offset moved by more than a grid step between the halves

    def to_dict(self) -> dict:
        return asdict(self)


def align_source(
    source: str,
    files: Sequence[str | Path],
    t: np.ndarray,
    offset: float | None,
    reference_files: Sequence[str | Path],
    reference_span: tuple[float, float],
    *,
    align: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    reference_name: str | None = None,
    min_overlap_s: float = MIN_OVERLAP_S,
    min_correlation: float = MIN_CORRELATION,
) -> SourceClock:
    """Put one source on the reference clock: its given `offset` [s], or (None) the one `estimate_offset`
    finds from `align` = (ref_t, ref_v, src_t, src_v). A one-line LogFormatError naming the files when the
    estimate fails or when, after the offset, the source and the reference do not overlap in time."""
    names = ", ".join(Path(f).name for f in files)
    ref_names = ", ".join(Path(f).name for f in reference_files)
    method, corr = "given", None
    warnings: list[str] = []
    fit: dict = {}
    if offset is None:
        if align is None:
            raise LogFormatError(files[0], f"source {source}: clock_offset auto needs align (a column to cross-correlate with the reference)")
        try:
            est = estimate_offset(*align, min_overlap_s=min_overlap_s, min_correlation=min_correlation)
        except ValueError as exc:
            raise LogFormatError(files[0], f"cannot estimate the clock offset of source {source} ({names}) against {ref_names}: {exc}") from None
        offset, method, corr = est.offset_s, "estimated", est.correlation
        if est.worst_residual > MAX_RESIDUAL:
            a, b = est.worst_at
            raise LogFormatError(
                files[0],
                f"source {source} ({names}) against {ref_names}: after the estimated clock offset {offset:.3f} s (correlation {corr:.3f}) "
                f"the signals disagree in [{a:.1f}, {b:.1f}] s: residual {est.worst_residual:.2f} of the signal's spread, above {MAX_RESIDUAL:.2f} "
                "(a clock that jumps or drifts, or other data there); give clock_offset or fix the file",
            )
        if est.halves is not None and abs(est.halves[1] - est.halves[0]) > DRIFT_WARN_S:
            h0, h1 = est.halves
            warnings.append(
                f"clock offset moves by {(h1 - h0) * 1000:.0f} ms between the halves of the drive ({h0:.3f} -> {h1:.3f} s), "
                f"more than the {DRIFT_WARN_S * 1000:.0f} ms grid step: the clocks drift"
            )
        fit = {"residual": est.residual, "worst_residual": est.worst_residual, "halves": est.halves}
    t = np.asarray(t, np.float64)
    t = t[np.isfinite(t)]
    if not len(t):
        raise LogFormatError(files[0], f"source {source} has no sample with a valid time")
    span = (float(t.min()) + offset, float(t.max()) + offset)
    lo, hi = max(span[0], reference_span[0]), min(span[1], reference_span[1])
    if not hi > lo:
        raise LogFormatError(
            files[0],
            f"sources do not overlap in time: {names} spans [{span[0]:.3f}, {span[1]:.3f}] s after its clock offset {offset:.6f} s ({method}), "
            f"{ref_names} spans [{reference_span[0]:.3f}, {reference_span[1]:.3f}] s",
        )
    return SourceClock(
        source,
        tuple(str(f) for f in files),
        float(offset),
        method,
        reference_name if method == "estimated" else None,
        corr,
        span,
        (lo, hi),
        **fit,
        warnings=tuple(warnings),
    )
