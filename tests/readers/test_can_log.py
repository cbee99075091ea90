"""The CAN log reader API on real files written by python-can: columns per format, chunks, time zones, time bases."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import ConfigError, LogFormatError
from pipeline.readers import classify_time_base, iter_can_log, read_can_log
from pipeline.readers.frames import concat, frame_differences, from_messages
from tests.helpers.reader_fixtures import T0, log_reader_batch, mixed_messages, write, write_in_tz

FORMATS = ("blf", "asc", "log", "trc", "csv")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    msgs = mixed_messages(700, seed=11)
    return msgs, {fmt: write(msgs, d / f"mixed.{fmt}") for fmt in FORMATS}


def _trc_shift(batch):
    from pipeline.readers.frames import FrameBatch

    return FrameBatch(**batch.columns(), channels=tuple(c - 1 for c in batch.channels))


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("fast", [False, True])
def test_reader_gives_log_readers_frames(logs, fmt, fast):
    path = logs[1][fmt]
    got, stats = read_can_log(path, fast=fast)
    want = log_reader_batch(path, **({"relative_timestamp": False} if fmt == "asc" else {}))
    if fmt == "trc":
        want = _trc_shift(want)  # TRC buses 0-based like BLF/ASC (python-can reports the file's 1-based number)
    assert frame_differences(got, want) == []
    assert stats.frames == len(got) > 0 and stats.format == f".{fmt}"


def test_blf_keeps_every_column_of_the_written_messages(logs):
    msgs, paths = logs
    got, _ = read_can_log(paths["blf"])
    assert frame_differences(got, from_messages(msgs)) == []
    assert set(got.channels) == {0, 1} and (~got.is_rx).any() and got.is_fd.any() and got.is_error.any() and got.is_remote.any()


def test_bus_and_direction_per_format(logs):
    msgs, paths = logs
    ok = [m for m in msgs if not (m.is_error_frame or m.is_remote_frame or m.is_fd)]  # what every format holds
    for fmt in FORMATS:
        got, _ = read_can_log(paths[fmt])
        if fmt == "csv":  # python-can's CSV has neither channel, direction nor an FD flag
            assert got.is_rx.all() and set(got.channels) == {None} and not got.is_fd.any()
            continue
        keep = ~(got.is_error | got.is_remote | got.is_fd)
        sub = got.take(keep)
        assert len(sub) == len(ok), fmt
        assert np.array_equal(sub.arbitration_id, [m.arbitration_id for m in ok]), fmt
        assert np.array_equal(sub.is_extended, [m.is_extended_id for m in ok]), fmt
        assert np.array_equal(sub.is_rx, [m.is_rx for m in ok]), fmt
        names = {"log": lambda c: f"can{c}"}.get(fmt, lambda c: c)
        assert list(sub.channel_values()) == [names(m.channel) for m in ok], fmt


@pytest.mark.parametrize("fmt", FORMATS)
def test_chunks_join_to_the_whole_read(logs, fmt):
    path = logs[1][fmt]
    whole, _ = read_can_log(path)
    chunks = list(iter_can_log(path, chunk_frames=61))
    assert all(0 < len(c) <= 61 for c in chunks)
    assert len(chunks) == -(-len(whole) // 61)
    assert frame_differences(concat(chunks), whole) == []


def test_chunked_read_fills_stats_once_exhausted(logs):
    from pipeline.readers import ReadStats

    stats = ReadStats()
    n = sum(len(c) for c in iter_can_log(logs[1]["asc"], chunk_frames=100, stats=stats))
    assert stats.frames == n and stats.time_base == "absolute" and stats.lines_skipped > 0


def test_asc_dates_read_in_the_named_zone_never_the_machines(tmp_path, monkeypatch):
    msgs = mixed_messages(80, seed=5, fd=False)
    want = from_messages(msgs).timestamp
    utc_file = write_in_tz(msgs, tmp_path / "utc.asc", "UTC")
    tokyo_file = write_in_tz(msgs, tmp_path / "tokyo.asc", "Asia/Tokyo")  # python-can writes local dates
    import time

    monkeypatch.setenv("TZ", "Asia/Tokyo")
    time.tzset()
    try:
        got_utc, stats = read_can_log(utc_file)  # default UTC, whatever the machine says
        got_tokyo, _ = read_can_log(tokyo_file, time_zone="Asia/Tokyo")
        got_tokyo_as_utc, _ = read_can_log(tokyo_file)
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()
    # python-can's ASC writer stamps its start truncated to the ms and counts from the exact first frame
    for got in (got_utc, got_tokyo):
        d = got.timestamp - want
        assert np.all((d <= 1e-6) & (d > -1e-3 - 1e-6)), (d.min(), d.max())
        assert np.ptp(d) < 2e-6  # one constant offset: the start's sub-ms part
    np.testing.assert_allclose(got_tokyo_as_utc.timestamp - got_tokyo.timestamp, 9 * 3600.0, atol=1e-6)
    assert stats.time_base == "absolute" and "UTC" in stats.time_origin and stats.header_start is not None


def test_unknown_time_zone_is_a_config_error(logs):
    with pytest.raises(ConfigError, match="Mars/Olympus"):
        read_can_log(logs[1]["asc"], time_zone="Mars/Olympus")


@pytest.mark.parametrize(
    "first,base", [(0.0, "relative"), (0.0004, "relative"), (5000.123, "boot_clock"), (T0, "absolute"), (None, "unknown"), (float("nan"), "unknown")]
)
def test_classify_time_base(first, base):
    assert classify_time_base(first) == base


@pytest.mark.parametrize("fmt", ["log", "trc", "asc"])
def test_boot_clock_and_relative_logs_are_classified(tmp_path, fmt):
    for t0, base in ((5000.123456, "boot_clock"), (0.0, "relative")):
        p = write_in_tz(mixed_messages(50, seed=6, t0=t0, fd=False), tmp_path / f"b{t0}.{fmt}", "UTC")
        _, stats = read_can_log(p)
        assert stats.time_base == base, (fmt, t0, stats)


def test_blf_of_a_boot_clock_reads_relative_and_says_so(tmp_path):
    msgs = mixed_messages(50, seed=6, t0=5000.123456)
    got, stats = read_can_log(write(msgs, tmp_path / "boot.blf"))
    assert stats.time_base == "relative" and stats.header_start is None
    assert any("before 1990" in n for n in stats.notes)
    # python-can's writer counts from the first frame truncated to the ms: the whole ms are lost
    t = from_messages(msgs).timestamp
    np.testing.assert_allclose(got.timestamp, t - int(t[0] * 1000) / 1000, atol=1e-6)


def test_missing_and_unknown_files_are_one_line_errors(tmp_path):
    with pytest.raises(LogFormatError, match="not found"):
        read_can_log(tmp_path / "nope.blf")
    (tmp_path / "x.xyz").write_text("hi")
    with pytest.raises(LogFormatError, match="unknown log format"):
        read_can_log(tmp_path / "x.xyz")
