"""The one gridding of batch and stream: chunked == whole, bounded grid, values that are never made up.

Oracles: the rows of the whole log pushed at once (for any chunking), the
resample functions on the full sample arrays, exact angles for the unwrap.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from pipeline.channels import DT
from pipeline.decode.messages import MessageSamples
from pipeline.grid.gridding import Gridder, GridRows, candidates
from pipeline.grid.resample import grid
from pipeline.profile.load import profile_from_dict
from tests.helpers.drive import PROFILE


def _table_profile(**over):
    """Every channel a column of one table source `table` (a CSV export)."""
    raw = yaml.safe_load(PROFILE.read_text())
    raw["channels"] = {c: {"columns": [c], "max_age": 0.1} for c in raw["channels"]}
    raw["csv"] = {"time": {"column": "t"}}
    for k, v in over.items():
        if k == "channels":
            for c, spec in v.items():
                raw["channels"][c] = spec
        else:
            raw[k] = copy.deepcopy(v)
    return profile_from_dict(raw, "table.yaml")


def _drive(seed: int = 0, n: int = 3000):
    rng = np.random.default_rng(seed)
    dt = rng.uniform(0.004, 0.016, n)
    dt[[400, 1200, 2100]] = [0.5, 3.0, 0.07]  # gaps: two long, one short
    t = 1000.0 + np.cumsum(dt)
    cols = {c: np.sin(0.3 * t + i) for i, c in enumerate(["x", "y", "vx", "vy", "yaw_rate", "steer", "pedal"])}
    cols["yaw"] = (0.8 * (t - t[0]) + np.pi) % (2 * np.pi) - np.pi  # a wrapped heading [rad], about 4 turns
    cols["vx"][[700, 701]] = np.nan  # no sample
    return t, cols


def _push(prof, t, cols, cuts) -> tuple[GridRows, Gridder]:
    g = Gridder(prof)
    parts = []
    for a, b in zip([0, *cuts], [*cuts, len(t)]):
        parts.append(g.push({"table": MessageSamples(np.arange(a, b), t[a:b], {c: v[a:b] for c, v in cols.items()})}))
    parts.append(g.finish())
    return GridRows.concat(parts, len(prof.output_channels)), g


@pytest.mark.parametrize("seed", [0, 1])
def test_chunked_equals_whole_bit_for_bit(seed):
    prof = _table_profile(channels={"pedal": {"columns": ["pedal"], "kind": "discrete", "max_age": 0.05}})
    t, cols = _drive(seed)
    whole, gw = _push(prof, t, cols, [])
    rng = np.random.default_rng(seed + 10)
    for cuts in ([1, 2, 3], sorted(rng.choice(len(t), 60, replace=False).tolist()), list(range(1, len(t)))):
        part, gp = _push(prof, t, cols, cuts)
        assert np.array_equal(part.k, whole.k) and np.array_equal(part.segment, whole.segment)
        assert np.array_equal(part.values, whole.values)  # bit for bit: nothing depends on the chunking
        assert gp.stats.grid_points == gw.stats.grid_points and gp.stats.valid == gw.stats.valid and gp.stats.gaps == gw.stats.gaps
    assert whole.segment.max() >= 3  # the gaps and the missing vx samples split it


def test_rows_equal_the_resample_functions_on_the_whole_arrays():
    """Each channel's value at each written row is what the resample rule gives on all samples; rows are where all are valid."""
    from pipeline.grid.resample import resample_continuous

    prof = _table_profile()
    t, cols = _drive(3)
    rows, _ = _push(prof, t, cols, [500, 1700])
    tg = rows.t
    for j, c in enumerate(prof.output_channels):
        if c == "yaw":
            continue
        ok = np.isfinite(cols[c])
        v, valid = resample_continuous(t[ok], cols[c][ok], tg, 0.1, prof.gap)
        assert valid.all() and np.array_equal(rows.values[:, j], v), c
    # and every grid point of the data where all channels are valid is a row
    full = grid(t[0], t[-1])
    okall = np.ones(len(full), bool)
    for c in prof.output_channels:
        ok = np.isfinite(cols[c])
        okall &= resample_continuous(t[ok], cols[c][ok], full, 0.1, prof.gap)[1]
    assert np.array_equal(np.rint(full[okall] / DT).astype(np.int64), rows.k)


def test_wrapped_heading_is_unwrapped_within_segments():
    prof = _table_profile()  # yaw is a plain column: no unwrap transform
    t, cols = _drive(4)
    rows, g = _push(prof, t, cols, [900])
    yaw = rows.values[:, prof.output_channels.index("yaw")]
    for s in np.unique(rows.segment):
        y = yaw[rows.segment == s]
        assert -np.pi <= y[0] < np.pi and np.all(np.abs(np.diff(y)) < 0.1), s  # no 2 pi jumps
    true = 0.8 * (rows.t - t[0])  # the heading, unwrapped; the log has it wrapped to [-pi, pi)
    assert np.abs(np.angle(np.exp(1j * (yaw - true)))).max() < 0.01
    assert g.stats.yaw_wraps >= 3


def test_non_finite_after_a_transform_is_invalid_and_never_written():
    prof = _table_profile(channels={"vx": {"columns": ["vx"], "scale": 1.0e308}})
    t, cols = _drive(5)
    cols["vx"] = np.where(np.arange(len(t)) % 300 < 150, 0.5, 2.5)  # 2.5e308 overflows
    rows, g = _push(prof, t, cols, [])
    j = prof.output_channels.index("vx")
    assert np.isfinite(rows.values).all() and len(rows) > 0
    assert np.all(rows.values[:, j] == 0.5e308)
    assert g.stats.nonfinite["vx"] == int(np.sum(cols["vx"] == 2.5))
    assert rows.segment.max() >= 8  # each overflowing stretch splits the segment


def test_grid_covers_only_where_data_is_whatever_the_gap():
    t = np.concatenate([1000.0 + np.arange(0, 3, 0.01), 1000.0 + 1e6 + np.arange(0, 3, 0.01)])
    k = candidates(t, True, gap=1e7, reach=0.1)
    assert 300 < len(k) < 320  # not 5e7 points over the jump
    prof = _table_profile(gap=1e7)
    cols = {c: np.ones(len(t)) for c in prof.output_channels}
    rows, g = _push(prof, t, cols, [100])
    assert g.stats.grid_points < 320 and len(rows) > 250 and rows.segment.max() == 1


def _candidates_by_rule(t: np.ndarray, first: bool, gap: float, reach: float) -> np.ndarray:
    """candidates' rule point by point: a pair at most gap apart opens the k in [a, b] within reach of an end,
    a pair further apart only b's own point; the first time its own point."""
    tol = 1e-6
    out: set[int] = set()

    def own(x: float) -> None:
        out.update(range(int(np.ceil(x / DT - tol)), int(np.floor(x / DT + tol)) + 1))

    if first and len(t):
        own(t[0])
    for a, b in zip(t[:-1], t[1:]):
        if b - a > gap + 1e-9:
            own(b)
            continue
        for k in range(int(np.ceil(a / DT - tol)), int(np.floor(b / DT + tol)) + 1):
            if b - a <= 2 * reach + 1e-9 or k <= np.floor((a + reach) / DT + tol) or k >= np.ceil((b - reach) / DT - tol):
                out.add(k)
    return np.array(sorted(out), np.int64)


@pytest.mark.parametrize("hole", [0.0, 3.0, 1e5])  # none, one the range covers, one too long for it (the sort)
def test_candidates_follow_the_rule_point_by_point(hole):
    rng = np.random.default_rng(11)
    for first in (True, False):
        for gap, reach in ((0.1, 0.05), (0.5, 0.1), (0.03, 0.3)):
            t = 20.0 + np.cumsum(rng.uniform(0.0, 0.08, 300))
            t[150:] += hole
            t[40:43] = t[40]  # equal times
            k = candidates(t, first, gap, reach)
            assert k.dtype == np.int64
            assert np.array_equal(k, _candidates_by_rule(t, first, gap, reach)), (first, gap, reach)


def test_candidates_equal_the_grid_of_each_run_when_samples_are_dense():
    rng = np.random.default_rng(7)
    t = 50.0 + np.cumsum(rng.uniform(0.001, 0.03, 2000))
    t[1000:] += 5.0  # a gap
    k = candidates(t, True, gap=0.1, reach=0.1)
    runs = np.split(t, [1000])
    expect = np.concatenate([np.rint(grid(r[0], r[-1]) / DT).astype(np.int64) for r in runs])
    assert np.array_equal(k, expect)
    # continued in pieces (each piece starts from the previous last time): the same points
    pieces = [candidates(t[:700], True, 0.1, 0.1)] + [candidates(t[a - 1 : b], False, 0.1, 0.1) for a, b in ((700, 1300), (1300, 2000))]
    assert np.array_equal(np.unique(np.concatenate(pieces)), k)


def test_pushing_back_in_time_is_refused():
    prof = _table_profile()
    g = Gridder(prof)
    cols = {c: np.ones(3) for c in prof.output_channels}
    g.push({"table": MessageSamples(np.arange(3), np.array([10.0, 10.01, 10.02]), cols)})
    with pytest.raises(ValueError, match="push in time order"):
        g.push({"table": MessageSamples(np.arange(3), np.array([9.0, 9.01, 9.02]), cols)})


def test_a_true_heading_far_from_the_reference_is_the_direction_of_travel_on_the_grid():
    """30 km east of the reference (48 deg N) grid north is 0.3 deg off true north; the INS heading is true.

    Oracle: the ellipsoid's geodesic (pyproj.Geod) gives the drive and its true heading; the
    direction of travel is that of the gridded x/y. Heading and position come in different
    messages, 3 ms apart, as on a CAN bus.
    """
    from pyproj import Geod

    raw = yaml.safe_load(PROFILE.read_text())
    raw["reference"] = {"lat": 48.137, "lon": 11.575}
    prof = profile_from_dict(raw, "profile.yaml")
    geod = Geod(ellps="WGS84")
    lon_a, lat_a, _ = geod.fwd(11.575, 48.137, 90.0, 30_000.0)
    t = 100.0 + 0.01 * np.arange(2000)  # 20 s at 20 m/s along the geodesic at azimuth 20 deg from A
    samples = {}
    for name, dt in (("INS_Position", 0.0), ("INS_Heading", 0.003)):
        lon, lat, back = geod.fwd(np.full(t.size, lon_a), np.full(t.size, lat_a), np.full(t.size, 20.0), 20.0 * (t + dt - t[0]))
        sig = {"Latitude": lat, "Longitude": lon} if name == "INS_Position" else {"Heading": (np.asarray(back) + 180.0) % 360.0}
        samples[name] = MessageSamples(np.arange(t.size), t + dt, sig)
    const = {
        "INS_Velocity": {"VelForward": 20.0, "VelLateral": 0.0},
        "ESC_Dynamics": {"YawRate": 0.0},
        "SAS_Status": {"SteeringWheelAngle": 0.0},
        "Pedal_Status": {"Throttle": 20.0},
        "Brake_Status": {"BrakePressure": 0.0},
    }
    for name, sig in const.items():
        samples[name] = MessageSamples(np.arange(t.size), t + 0.005, {s: np.full(t.size, v) for s, v in sig.items()})
    g = Gridder(prof)
    rows = GridRows.concat([g.push(samples), g.finish()], len(prof.output_channels))
    names = prof.output_channels
    x, y, yaw = (rows.values[:, names.index(c)] for c in ("x", "y", "yaw"))
    assert len(x) > 990 and x.min() > 29_000.0 and rows.segment.max() == 0  # 20 s on the 20 ms grid
    travel = np.arctan2(np.diff(y), np.diff(x))
    err = np.angle(np.exp(1j * (0.5 * (yaw[1:] + yaw[:-1]) - travel)))
    assert np.abs(err).max() < 1e-4
    # the heading taken as grid north is off by the convergence there, 0.3 deg
    naive = np.pi / 2 - np.deg2rad(samples["INS_Heading"].signals["Heading"])
    assert np.abs(np.angle(np.exp(1j * (np.interp(rows.t[1:], t + 0.003, naive) - travel)))).min() > 4e-3
