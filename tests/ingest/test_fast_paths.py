"""Ingest's shortcuts for the usual case (issue 24) give what the general path gives: each against an oracle
written here from the rule it implements (or the numpy function it stands in for), on usual and unusual input."""

from __future__ import annotations

import warnings

import can
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.artifacts.folder import write_parquet
from pipeline.decode.plan import compile_plan, load_dbc
from pipeline.decode.screening import order_screen
from pipeline.ingest.drive import _pearson
from pipeline.readers.frames import from_messages
from tests.helpers.drive import DBC


def _order_rule(t: list[float], backjump: float, running_max: float, epoch: int) -> tuple[list[bool], list[int], float, int]:
    """The rule of order_screen, one timestamp at a time: earlier than the running maximum is out of order,
    unless more than `backjump` earlier, which starts a new epoch (and a new running maximum)."""
    ooo, ep = [], []
    for x in t:
        if x < running_max - backjump:
            epoch, running_max = epoch + 1, -np.inf
        ooo.append(x < running_max)
        ep.append(epoch)
        running_max = max(running_max, x)
    return ooo, ep, running_max, epoch


@pytest.mark.parametrize(
    "t, running_max, epoch",
    [
        ([1.0, 1.0, 1.5, 2.0, 7.25], -np.inf, 0),  # in order, a repeated time: the shortcut
        ([3.0, 3.5, 4.0], 3.0, 2),  # in order and level with the batch before: the shortcut, epoch carried
        ([3.0, 3.5, 4.0], 3.2, 0),  # the first frame earlier than the batch before: out of order
        ([1.0, 2.0, 1.5, 3.0], -np.inf, 0),  # one frame out of order
        ([10.0, 11.0, 2.0, 3.0, 2.5], -np.inf, 0),  # a jump back: a new epoch, then one out of order in it
        ([], 5.0, 1),
    ],
)
def test_order_screen_follows_the_rule(t, running_max, epoch):
    ooo, ep, rm, last = order_screen(np.array(t, np.float64), 1.0, running_max, epoch)
    want = _order_rule(t, 1.0, running_max, epoch)
    assert (ooo.tolist(), ep.tolist(), rm, last) == want


def test_order_screen_random_streams_follow_the_rule():
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        steps = rng.choice([0.0, 0.01, 0.02, -0.005, -3.0], size=n, p=[0.1, 0.5, 0.3, 0.05, 0.05] if rng.random() < 0.5 else [0.2, 0.5, 0.3, 0, 0])
        t = np.round(100.0 + np.cumsum(steps), 3)
        rm = float(rng.choice([-np.inf, t[0] - 0.5, t[0], t[0] + 0.002]))
        ooo, ep, run_max, last = order_screen(t, 1.0, rm, 3)
        assert (ooo.tolist(), ep.tolist(), run_max, last) == _order_rule(t.tolist(), 1.0, rm, 3)


def test_pearson_is_corrcoef_to_the_bit():
    rng = np.random.default_rng(3)
    for n in (10, 101, 6000):
        for _ in range(50):
            x = rng.normal(size=n) * rng.uniform(0.01, 100)
            y = 0.7 * x + rng.normal(size=n) * rng.uniform(0.01, 10) + rng.uniform(-50, 50)
            assert _pearson(x.copy(), y.copy()) == float(np.corrcoef(x, y)[0, 1])
    x, y = np.full(20, 2.5), rng.normal(size=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # corrcoef's 0 / 0
        assert np.isnan(np.corrcoef(x, y)[0, 1])
    assert np.isnan(_pearson(x, y))  # a constant signal correlates with nothing, as in corrcoef


def test_message_codes_standard_only_and_mixed():
    db = load_dbc(DBC)
    plan = compile_plan(db)
    index = {(m.frame_id, m.extended): k for k, m in enumerate(plan.messages)}
    ids = [m.frame_id for m in db.messages]
    std = [i for i in ids if i < 0x800] + [0x7FF, 0x123, 0]
    ext = [(i, True) for i in ids] + [(0x18FF0000, True)]
    for frames in ([(i, False) for i in std], [(i, False) for i in std] + ext):
        aid = np.array([f[0] for f in frames], np.uint32)
        is_ext = np.array([f[1] for f in frames], bool)
        want = [index.get((int(a), bool(e)), -1) for a, e in zip(aid, is_ext)]
        assert plan.codes(aid, is_ext).tolist() == want


def test_parquet_floats_plain_integers_by_dictionary(tmp_path):
    rng = np.random.default_rng(0)
    table = pa.table({"t": np.arange(5000) * 0.02, "segment": np.repeat(np.arange(5, dtype=np.int32), 1000), "x": rng.normal(size=5000)})
    write_parquet(table, tmp_path / "a.parquet", {"log": "a"})
    f = pq.ParquetFile(tmp_path / "a.parquet")
    enc = {f.metadata.schema.column(j).name: f.metadata.row_group(0).column(j).encodings for j in range(3)}
    assert "RLE_DICTIONARY" not in enc["t"] and "RLE_DICTIONARY" not in enc["x"]
    assert "RLE_DICTIONARY" in enc["segment"]
    back = pq.read_table(tmp_path / "a.parquet", page_checksum_verification=True)
    assert back.select(["t", "segment", "x"]).equals(table)


def test_frame_batch_take_is_numpy_indexing_of_every_column():
    rng = np.random.default_rng(5)
    msgs = [
        can.Message(
            timestamp=10.0 + 0.01 * i, arbitration_id=int(rng.integers(0x7FF)), data=rng.integers(0, 256, 8, dtype=np.uint8).tobytes(), channel=i % 2
        )
        for i in range(50)
    ]
    batch = from_messages(msgs)
    mask = rng.random(50) < 0.4
    rows = np.array([3, 3, 49, 0, 17])
    for index in (mask, rows, slice(5, 20)):
        got = batch.take(index)
        for name, col in batch.columns().items():
            assert np.array_equal(getattr(got, name), col[index]), name
        assert got.channels == batch.channels
    with pytest.raises(IndexError):  # a mask of another batch: refused, as numpy refuses it, not its first rows taken
        batch.take(mask[:30])
