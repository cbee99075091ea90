"""Decoded samples -> final 20 ms grid rows, incrementally: the one gridding of batch ingest and streaming.

`Gridder` takes the samples of a log (or drive) in time order, in chunks of any
size, and returns each grid row once it is final; `CanGridder` puts screening
and decoding (`pipeline.decode.messages`) in front of it for CAN frames. Batch ingest
feeds a whole log (or its chunks), a streaming listener feeds what it just
received: the rows are the same whatever the chunking, because every value
depends only on samples near its grid point, and what carries over from one
chunk to the next (unwrap turns, the segment count, the yaw shift of the open
segment, the last sample time) is carried exactly.

Rules (docs/contracts.md):

- grid points are k * DT of the log's time, only inside the intervals that have
  data: between two consecutive sample times (of any required message or table
  source) at most `gap` apart, and within `reach` (the largest `max_age`) of one
  of them, since a point farther from every sample is invalid for every channel.
  Memory is O(samples), whatever `gap` says;
- a channel whose inputs come from one message (or table row) is transformed at
  its sample times, then resampled (`resample`); one with inputs from several
  messages resamples each input, then transforms on the grid;
- a value that is not finite after its transform is invalid;
- a row is written where every channel is valid; consecutive rows (k, k+1) form a
  segment; yaw is unwrapped on its samples and each segment shifted by whole
  turns to start in [-pi, pi);
- a compass heading (`compass_heading_deg`, clockwise from true north) with x/y
  from latitude/longitude becomes map yaw on the grid: the meridian convergence
  at the row's x/y is added (`pipeline.profile.geodesy`), since the heading's and
  the position's messages need not share sample times;
- where the profile declares `position_lever_arm` (x/y measured at a point
  away from the reference point, an INS or GNSS antenna), that arm turned by
  the row's yaw is taken off x/y, on the grid for the same reason.

Samples pushed later must not be earlier than any pushed before (screening
rejects out-of-order frames; a new time base is a new epoch: `new_epoch`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.channels import DT
from pipeline.decode.messages import MessageSamples, decode_frames
from pipeline.decode.plan import DecodePlan
from pipeline.decode.screening import BusConflict, FrameScreen, Screened, ScreenState, StuckClock
from pipeline.grid.lever_arm import to_reference_point
from pipeline.grid.points import GridRows, Series, candidates
from pipeline.grid.resample import RESAMPLERS, Neighbours
from pipeline.profile.geodesy import convergence_at_local
from pipeline.profile.resolved import ChannelSpec, VehicleProfile
from pipeline.profile.transforms import GEODETIC, TRANSFORMS, TWO_PI, TransformContext, UnwrapState, apply, unwrap
from pipeline.readers.frames import FrameBatch

_EPS = 1e-9  # [s] as in pipeline.grid.resample
RULE_FEATURES = frozenset({"buses", "transmitted", "checksum", "counter"})  # profile features the decode plan carries
MAX_LISTED_GAPS = 20

__all__ = ["BusConflict", "CanGridder", "GridRows", "Gridder", "TimeBaseError", "candidates", "channel_at_samples"]


@dataclass
class _Channel:
    spec: ChannelSpec
    on_samples: bool  # inputs from one group: transformed at the samples
    series: list[Series] = field(default_factory=list)  # one (on_samples) or one per input
    unwrap_state: UnwrapState | None = None
    yaw_state: UnwrapState | None = None


@dataclass
class GridStats:
    """What the gridder counted (report.json per log)."""

    grid_points: int = 0
    valid: dict[str, int] = field(default_factory=dict)
    nonfinite: dict[str, int] = field(default_factory=dict)  # channel -> samples (or grid values) not finite after the transform
    yaw_wraps: int = 0  # 2 pi jumps of the yaw samples removed by unwrapping
    gaps: int = 0
    gap_list: list[dict] = field(default_factory=list)
    segments: int = 0
    rows: int = 0
    epochs: int = 0
    samples: dict[str, int] = field(default_factory=dict)  # group -> samples pushed
    finite: dict[str, int] = field(default_factory=dict)  # "group.input" -> samples with a finite value


class Gridder:
    """Samples of the required groups in, final grid rows out (see the module docs)."""

    def __init__(self, profile: VehicleProfile, reference: tuple[float, float] | None = None) -> None:
        self.profile = profile
        self.names = profile.output_channels
        self.groups = profile.required_groups()
        self.gap = float(profile.gap)
        self.reach = max(float(profile.channels[c].max_age) for c in self.names)
        self.keep_s = max(self.reach, self.gap) + 2 * DT
        self.reference = reference if reference is not None else profile.reference
        self.stats = GridStats(valid={c: 0 for c in self.names}, nonfinite={c: 0 for c in self.names})
        self._geo = next((profile.channels[c] for c in self.names if profile.channels[c].transform in GEODETIC), None)
        self._fix: dict[tuple[str, str], float] = {}
        self._iyaw = self.names.index("yaw")
        self._true_north = _true_north_yaw(profile, self.names)
        self._epoch_open = False
        self._segments = 0
        self._reset()

    # -- state of one epoch
    def _reset(self) -> None:
        self._chans = []
        for c in self.names:
            spec = self.profile.channels[c]
            on_samples = len(spec.groups()) == 1
            n_series = 1 if on_samples else len(spec.inputs)
            self._chans.append(_Channel(spec, on_samples, [Series() for _ in range(n_series)]))
        self._t_last: float | None = None  # last sample time of the union of groups
        self._k_done: int | None = None  # last grid index handed on (emitted or invalid)
        self._pending = np.zeros(0, np.int64)  # candidate indices not final yet
        self._prev_ok_k: int | None = None
        self._yaw_turns = 0.0
        self._group_last: dict[str, float] = {}

    def new_epoch(self) -> GridRows:
        """A new time base starts: every pending point is final; the next samples start afresh."""
        rows = self.finish()
        self._reset()
        return rows

    # -- input
    def push(self, samples: Mapping[str, MessageSamples]) -> GridRows:
        """Samples of (some of) the required groups, each time-sorted and not earlier than any pushed before."""
        if not self._epoch_open:
            self._epoch_open = True
            self.stats.epochs += 1
        present = [g for g in self.groups if g in samples and len(samples[g].t)]
        if not present:
            return self._emit(final_all=False)
        self._count(samples, present)
        if self.reference is None:
            self._first_fix(samples)
        ctx = TransformContext(self.reference)
        for ch in self._chans:
            self._add_samples(ch, samples, ctx)
        all_t = np.sort(np.concatenate([samples[g].t for g in present]), kind="stable")  # sorted runs: merged, not sorted anew
        if self._t_last is not None and all_t[0] < self._t_last - _EPS:
            raise ValueError(f"samples at {all_t[0]} pushed after {self._t_last}: push in time order (a new time base is new_epoch)")
        first = self._t_last is None
        times = all_t if self._t_last is None else np.concatenate(([self._t_last], all_t))
        k = candidates(times, first, self.gap, self.reach)
        if self._k_done is not None:
            k = k[k > self._k_done]
        if len(self._pending):
            k = k[k > self._pending[-1]]
            k = np.concatenate((self._pending, k))
        self._pending = k
        self._t_last = float(all_t[-1])
        return self._emit(final_all=False)

    def finish(self) -> GridRows:
        """End of the epoch (or stream): every pending point is final."""
        rows = self._emit(final_all=True)
        self._epoch_open = False
        return rows

    def _count(self, samples: Mapping[str, MessageSamples], present: list[str]) -> None:
        st = self.stats
        for g in present:
            t = samples[g].t
            st.samples[g] = st.samples.get(g, 0) + len(t)
            prev = self._group_last.get(g)
            d = np.diff(t) if prev is None else np.diff(np.concatenate(([prev], t)))
            base = t[:-1] if prev is None else np.concatenate(([prev], t[:-1]))
            for i in np.flatnonzero(d > self.gap + _EPS):
                st.gaps += 1
                if len(st.gap_list) < MAX_LISTED_GAPS:
                    st.gap_list.append({"message": g, "start": float(base[i]), "duration": float(d[i])})
            self._group_last[g] = float(t[-1])
            for name, v in samples[g].signals.items():
                key = f"{g}.{name}"
                st.finite[key] = st.finite.get(key, 0) + int(np.isfinite(v).sum())

    def _first_fix(self, samples: Mapping[str, MessageSamples]) -> None:
        """The reference of the local frame: the first finite latitude/longitude of the first geodetic channel."""
        if self._geo is None:
            return
        (g0, s0), (g1, s1) = self._geo.pairs()[:2]
        if g0 == g1:
            ms = samples.get(g0)
            if ms is not None and len(ms.t):
                ok = np.flatnonzero(np.isfinite(ms.signals[s0]) & np.isfinite(ms.signals[s1]))
                if len(ok):
                    self.reference = (float(ms.signals[s0][ok[0]]), float(ms.signals[s1][ok[0]]))
            return
        for g, s in ((g0, s0), (g1, s1)):
            ms = samples.get(g)
            if (g, s) not in self._fix and ms is not None and len(ms.t):
                v = ms.signals[s][np.isfinite(ms.signals[s])]
                if len(v):
                    self._fix[(g, s)] = float(v[0])
        if (g0, s0) in self._fix and (g1, s1) in self._fix:
            self.reference = (self._fix[(g0, s0)], self._fix[(g1, s1)])

    def _add_samples(self, ch: _Channel, samples: Mapping[str, MessageSamples], ctx: TransformContext) -> None:
        spec = ch.spec
        pairs = spec.pairs()
        if ch.on_samples:
            ms = samples.get(pairs[0][0])
            if ms is None or not len(ms.t):
                return
            inputs = [ms.signals[s] for _, s in pairs]
            ok = np.logical_and.reduce([np.isfinite(x) for x in inputs])
            if not ok.any():
                return
            t = TRANSFORMS[spec.transform]
            v = apply(spec.transform, [x[ok] for x in inputs], spec.params, ctx, spec.scale, spec.offset)
            if t.period is not None and spec.scale != 0:
                v, ch.unwrap_state, _ = unwrap(v, t.period * abs(spec.scale), ch.unwrap_state)
            if spec.name == "yaw":  # contract: yaw unwrapped, whatever its transform
                v, ch.yaw_state, wraps = unwrap(v, TWO_PI, ch.yaw_state)
                self.stats.yaw_wraps += wraps
            self.stats.nonfinite[spec.name] += int((~np.isfinite(v)).sum())
            ch.series[0].add(ms.t[ok], v)
            return
        for series, (g, s) in zip(ch.series, pairs):
            ms = samples.get(g)
            if ms is None or not len(ms.t):
                continue
            keep = np.isfinite(ms.signals[s])
            series.add(ms.t[keep], ms.signals[s][keep])

    # -- output
    def _horizon(self, ch: _Channel, now: float) -> float:
        """Grid times up to which this channel's value and validity are final, given samples up to `now`."""
        out = math.inf
        for series in ch.series:
            last = series.last
            if ch.spec.kind == "continuous":
                h = max(last, now - ch.spec.max_age - 2 * _EPS)
            else:
                h = math.inf if now - last > self.gap + _EPS else last + _EPS
            out = min(out, h)
        return out

    def _emit(self, final_all: bool) -> GridRows:
        k = self._pending
        if not len(k):
            return GridRows.empty(len(self.names))
        if not final_all:
            assert self._t_last is not None
            now = self._t_last
            h = min(min(self._horizon(ch, now) for ch in self._chans), now - 2 * _EPS)
            n = int(np.searchsorted(k.astype(np.float64) * DT, h, side="right"))
            k = k[:n]
        self._pending = self._pending[len(k) :]
        if not len(k):
            return GridRows.empty(len(self.names))
        tg = k.astype(np.float64) * DT
        values = np.empty((len(k), len(self.names)))
        ok = np.ones(len(k), bool)
        ctx = TransformContext(self.reference)
        near = Neighbours(tg)
        for j, ch in enumerate(self._chans):
            v, valid = self._on_grid(ch, tg, ctx, near)
            values[:, j] = v
            ok &= valid
            self.stats.valid[ch.spec.name] += int(valid.sum())
        if self._true_north is not None and ok.any():
            self._to_grid_north(values, ok)
        arm = self.profile.position_lever_arm
        if isinstance(arm, tuple) and ok.any():  # "auto" is fitted on the whole drive, by ingest (pipeline.grid.lever_arm)
            self._to_reference_point(values, ok, arm)
        self.stats.grid_points += len(k)
        self._k_done = int(k[-1])
        self._trim(k)
        return self._rows(k[ok], np.compress(ok, values, axis=0))  # (compress: a quarter of the time of a 2-D boolean index)

    def _on_grid(self, ch: _Channel, tg: np.ndarray, ctx: TransformContext, near: Neighbours) -> tuple[np.ndarray, np.ndarray]:
        spec = ch.spec
        resample = RESAMPLERS[spec.kind]
        with np.errstate(invalid="ignore", over="ignore"):
            if ch.on_samples:
                s = ch.series[0]
                v, valid = resample(s.t, s.v, tg, spec.max_age, self.gap, near)
            else:
                vals, valid = [], np.ones(len(tg), bool)
                for s in ch.series:
                    x, ok = resample(s.t, s.v, tg, spec.max_age, self.gap, near)
                    vals.append(np.where(ok, x, 0.0))
                    valid &= ok
                if spec.transform in GEODETIC and ctx.reference is None:
                    v = np.full(len(tg), np.nan)
                    valid[:] = False
                else:
                    v = apply(spec.transform, vals, spec.params, ctx, spec.scale, spec.offset)
                bad = valid & ~np.isfinite(v)
                self.stats.nonfinite[spec.name] += int(bad.sum())
        valid = valid & np.isfinite(v)
        return np.where(valid, v, np.nan), valid

    def _to_grid_north(self, values: np.ndarray, ok: np.ndarray) -> None:
        """Yaw from true north -> from grid north, in place on the valid rows: + the convergence at their x/y."""
        assert self._true_north is not None and self.reference is not None  # x/y valid: there is a reference
        (ix, x_spec), (iy, y_spec) = self._true_north
        east = (values[ok, ix] - x_spec.offset) / x_spec.scale
        north = (values[ok, iy] - y_spec.offset) / y_spec.scale
        values[ok, self._iyaw] += convergence_at_local(east, north, *self.reference)

    def _to_reference_point(self, values: np.ndarray, ok: np.ndarray, arm: tuple[float, float]) -> None:
        """x/y measured at the lever arm -> the reference point's, in place on the valid rows: - the arm turned by yaw.

        After the yaw is the map's (grid north): x/y are map east/north, so the arm turns with the map yaw."""
        ix, iy = self.names.index("x"), self.names.index("y")
        values[ok, ix], values[ok, iy] = to_reference_point(values[ok, ix], values[ok, iy], values[ok, self._iyaw], arm)

    def _rows(self, k: np.ndarray, values: np.ndarray) -> GridRows:
        """Segments and the per-segment yaw shift of the valid rows (carried across calls)."""
        if not len(k):
            return GridRows.empty(len(self.names))
        prev = np.empty(len(k), np.int64)
        prev[0] = self._prev_ok_k if self._prev_ok_k is not None else k[0] - 2
        prev[1:] = k[:-1]
        new = k != prev + 1
        seg = (self._segments - 1 + np.cumsum(new)).astype(np.int32)
        self._segments += int(new.sum())
        yaw = values[:, self._iyaw]
        start_turns = np.floor((yaw + np.pi) / (2 * np.pi))
        idx = np.where(new, np.arange(len(k)), -1)
        np.maximum.accumulate(idx, out=idx)
        turns = np.where(idx >= 0, start_turns[np.maximum(idx, 0)], self._yaw_turns)
        values[:, self._iyaw] = yaw - 2 * np.pi * turns
        self._yaw_turns = float(turns[-1])
        self._prev_ok_k = int(k[-1])
        self.stats.segments = self._segments
        self.stats.rows += len(k)
        return GridRows(k, seg, values)

    def _trim(self, emitted: np.ndarray) -> None:
        start = float(self._pending[0]) * DT if len(self._pending) else (self._t_last if self._t_last is not None else -math.inf)
        horizon = min(start, float(emitted[-1]) * DT) - self.keep_s
        for ch in self._chans:
            for s in ch.series:
                s.trim(horizon)


def _true_north_yaw(profile: VehicleProfile, names: tuple[str, ...]) -> tuple[tuple[int, ChannelSpec], tuple[int, ChannelSpec]] | None:
    """(index, spec) of x and y when yaw is a compass heading and x/y come from latitude/longitude, else None."""
    ch = profile.channels
    if ch["yaw"].transform != "compass_heading_deg" or ch["x"].transform != "geodetic_east" or ch["y"].transform != "geodetic_north":
        return None
    if ch["x"].scale == 0 or ch["y"].scale == 0:
        return None
    return (names.index("x"), ch["x"]), (names.index("y"), ch["y"])


class TimeBaseError(ValueError):
    """A CAN log with several time bases in a drive with table sources: one clock offset cannot place the table on both."""


class _TableFeed:
    """Table sources' samples (already on the CAN clock, time-sorted), handed to the gridder up to a time."""

    def __init__(self, tables: Mapping[str, MessageSamples]) -> None:
        self.tables = dict(tables)
        self.pos = {name: 0 for name in self.tables}

    def upto(self, t: float) -> dict[str, MessageSamples]:
        """The samples not handed on yet with time <= t (math.inf: all that are left)."""
        out = {}
        for name, ms in self.tables.items():
            a = self.pos[name]
            b = len(ms.t) if t == math.inf else int(np.searchsorted(ms.t, t, side="right"))
            if b > a:
                out[name] = MessageSamples(ms.rows[a:b], ms.t[a:b], {c: v[a:b] for c, v in ms.signals.items()})
                self.pos[name] = b
        return out


class CanGridder:
    """CAN frames in (chunks in arrival order), final grid rows out: screen -> decode -> `Gridder`, per epoch.

    Counts what screening rejected, per reason and per message x reason, across chunks.
    Raises `BusConflict` for a message with no bus named seen on two channels.

    `tables`: the samples of the drive's table sources (a GNSS/INS export), each
    time-sorted and already on the CAN log's clock (its clock offset added). They
    are gridded together with the frames: each push also hands on the table
    samples up to the latest decoded frame time, `finish` the rest, so the rows are
    those of all samples in time order, whatever the chunking (batch = stream).
    A CAN log with a second time base (a big backwards jump) then raises `TimeBaseError`.
    """

    def __init__(
        self,
        profile: VehicleProfile,
        plan: DecodePlan,
        backjump: float = 1.0,
        tables: Mapping[str, MessageSamples] | None = None,
        screen: FrameScreen | None = None,
    ) -> None:
        if plan.rules_from is None and profile.features() & RULE_FEATURES:
            raise ValueError("the decode plan lacks the profile's frame rules: compile_plan(db, profile.can_signals(), profile)")
        self.profile, self.plan, self.backjump = profile, plan, float(backjump)
        self.grid = Gridder(profile)
        self.state: ScreenState | None = None
        self.frames_read = 0
        self.frames_decoded = 0
        self.rejected: dict[str, int] = {}
        self.warnings: dict[str, int] = {}
        self.by_message: dict[str, dict[str, int]] = {}
        self.by_signal: dict[str, dict[str, int]] = {}  # Message.Signal -> not_available / out_of_range -> frames
        self.screen = screen if screen is not None else FrameScreen(plan, self.backjump)  # given: one that already screened these frames
        self.span: tuple[float, float] | None = None  # [s] first and last accepted frame time
        self._epoch: int | None = None
        self._tables = _TableFeed(tables) if tables else None

    @property
    def epochs(self) -> int:
        return 0 if self.state is None or self.frames_read == 0 else self.state.epoch + 1

    def push(self, frames: FrameBatch) -> GridRows:
        self.frames_read += len(frames)
        if not len(frames):
            return GridRows.empty(len(self.grid.names))
        try:
            batch, scr = self.screen.push(frames)
        except StuckClock as exc:
            raise TimeBaseError(str(exc)) from None
        return self._grid(batch, scr)

    def finish(self) -> GridRows:
        batch, scr = self.screen.finish()
        parts = [self._grid(batch, scr)]
        if self._tables is not None:
            rest = self._tables.upto(math.inf)
            if rest:
                parts.append(self.grid.push(rest))
        parts.append(self.grid.finish())
        return GridRows.concat(parts, len(self.grid.names))

    def _grid(self, frames: FrameBatch, scr: Screened) -> GridRows:
        """Count, decode and grid frames screened for good."""
        n_ch = len(self.grid.names)
        self.state = scr.state
        if not len(frames):
            return GridRows.empty(n_ch)
        for r, n in scr.counts().items():
            self.rejected[r] = self.rejected.get(r, 0) + n
        for r, n in scr.warnings().items():
            self.warnings[r] = self.warnings.get(r, 0) + n
        for m, per in scr.by_message(frames, self.plan).items():
            mine = self.by_message.setdefault(m, {})
            for r, n in per.items():
                mine[r] = mine.get(r, 0) + n
        for m, per in scr.by_signal(self.plan).items():
            mine = self.by_signal.setdefault(m, {})
            for r, n in per.items():
                mine[r] = mine.get(r, 0) + n
        acc = scr.accepted
        self.frames_decoded += int(acc.sum())
        if not acc.any():
            return GridRows.empty(n_ch)
        t_acc = frames.timestamp[acc]
        lo, hi = float(t_acc.min()), float(t_acc.max())
        self.span = (lo, hi) if self.span is None else (min(self.span[0], lo), max(self.span[1], hi))
        decoded = decode_frames(frames, self.plan, acc, scr.code)
        out: list[GridRows] = []
        ep = scr.epoch[acc]
        for e in [int(ep[0])] if ep[0] == ep[-1] and (ep == ep[0]).all() else np.unique(ep).tolist():  # one time base: no sort
            if self._epoch is not None and e != self._epoch:
                if self._tables is not None:
                    raise TimeBaseError(
                        f"the CAN log jumps back in time (time base {e + 1} starts after {self.state.running_max if self.state else 0:.3f} s): "
                        "one clock offset cannot place the table sources on several time bases; split the log at the jump"
                    )
                out.append(self.grid.new_epoch())
            self._epoch = e
            part = {}
            for g, ms in decoded.items():
                keep = scr.epoch[ms.rows] == e
                part[g] = MessageSamples(ms.rows[keep], ms.t[keep], {s: v[keep] for s, v in ms.signals.items()}) if not keep.all() else ms
            if self._tables is not None:
                latest = max((float(ms.t[-1]) for ms in part.values() if len(ms.t)), default=None)
                if latest is not None:
                    part.update(self._tables.upto(latest))
            out.append(self.grid.push(part))
        return GridRows.concat(out, n_ch)

    def summary(self) -> dict[str, Any]:
        return {
            "frames_read": self.frames_read,
            "frames_decoded": self.frames_decoded,
            "rejected": dict(self.rejected),
            "warnings": dict(self.warnings),
            "rejected_by_message": {m: dict(v) for m, v in sorted(self.by_message.items())},
            "rejected_by_signal": {m: dict(v) for m, v in sorted(self.by_signal.items())},
        }


def channel_at_samples(
    spec: ChannelSpec, samples: Mapping[str, MessageSamples], reference: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A channel of one message (or table source) evaluated at that group's sample times: (t, value), finite only.

    The reference series of a clock-offset estimate (a source's `align.with`).
    """
    groups = spec.groups()
    if len(groups) != 1:
        raise ValueError(f"channel {spec.name} reads {len(groups)} messages ({', '.join(groups)}); an alignment signal must come from one")
    ms = samples.get(groups[0])
    if ms is None or not len(ms.t):
        return np.zeros(0), np.zeros(0)
    v = apply(spec.transform, [ms.signals[s] for _, s in spec.pairs()], spec.params, TransformContext(reference), spec.scale, spec.offset)
    t = TRANSFORMS[spec.transform]
    if t.period is not None and spec.scale != 0:
        v, _, _ = unwrap(v, t.period * abs(spec.scale))
    ok = np.isfinite(v)
    return ms.t[ok], v[ok]
