"""Time across formats: the same frames in .blf, .asc, candump .log and .trc read back with the same timestamps,
channels, directions and IDs, for absolute, relative and boot-clock starts; implausible timestamps come through."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.readers import read_can_log
from tests.helpers.reader_fixtures import T0, mixed_messages, write, write_same_clock

FORMATS = ("blf", "asc", "log", "trc")


@pytest.mark.parametrize("t0,base", [(T0, "absolute"), (0.0, "relative"), (5000.123456, "boot_clock"), (37.25, "boot_clock")])
def test_every_format_gives_the_same_frames(tmp_path, t0, base):
    # classic frames only: TRC holds no error, remote or FD frames
    msgs = mixed_messages(400, seed=21, t0=t0, fd=False)
    msgs = [m for m in msgs if not (m.is_error_frame or m.is_remote_frame)]
    got = {fmt: read_can_log(write_same_clock(msgs, tmp_path / f"same.{fmt}")) for fmt in FORMATS}
    ref, _ = got["blf"]
    want = np.array([m.timestamp for m in msgs])
    for fmt, (frames, stats) in got.items():
        assert stats.time_base == base, (fmt, stats.time_base, stats.time_origin)
        assert len(frames) == len(msgs), fmt
        # ASC and TRC store microseconds (TRC: ms with 3 decimals), BLF nanoseconds, candump microseconds
        np.testing.assert_allclose(frames.timestamp, want, rtol=0, atol=1.01e-6, err_msg=fmt)
        assert np.array_equal(frames.arbitration_id, ref.arbitration_id) and np.array_equal(frames.is_extended, ref.is_extended), fmt
        assert np.array_equal(frames.is_rx, ref.is_rx), fmt
        names = [f"can{c}" for c in ref.channel_values()] if fmt == "log" else list(ref.channel_values())
        assert list(frames.channel_values()) == names, fmt


def test_python_can_writers_alone_lose_what_the_docs_say(tmp_path):
    """Without the writer-side compensation: ASC up to 1 ms early (issue 9's 0.93 ms), a boot-clock BLF relative."""
    msgs = mixed_messages(200, seed=22, t0=T0 + 0.00093, fd=False)
    want = np.array([m.timestamp for m in msgs])
    asc, stats = read_can_log(write(msgs, tmp_path / "plain.asc"))  # python-can dates in the machine's zone (UTC here)
    early = want - asc.timestamp
    assert 0 < early.min() and early.max() < 1e-3 and np.ptp(early) < 2e-6
    assert any("1 ms early" in n for n in stats.notes)
    boot = mixed_messages(50, seed=23, t0=4000.5)
    blf, stats = read_can_log(write(boot, tmp_path / "boot.blf"))
    assert stats.time_base == "relative" and blf.timestamp[0] < 1e-3


@pytest.mark.parametrize("fmt", ["log", "trc"])
def test_nan_inf_and_absurd_timestamps_come_through(tmp_path, fmt):
    msgs = mixed_messages(30, seed=24, fd=False)
    msgs = [m for m in msgs if not (m.is_error_frame or m.is_remote_frame)]
    bad = {5: float("nan"), 6: float("inf"), 7: 1e308, 8: -1.0}
    path = write(msgs, tmp_path / f"b.{fmt}")
    if fmt == "log":  # python-can's writer clamps back-jumps: write the stamps into the text
        lines = path.read_text().splitlines()
        for i, v in bad.items():
            lines[i] = f"({v!r})" + lines[i][lines[i].index(")") + 1 :]
        path.write_text("\n".join(lines) + "\n")
    else:
        lines = path.read_text().splitlines()
        body = [i for i, x in enumerate(lines) if x and not x.startswith(";")]
        for k, v in bad.items():
            i = body[k]
            cols = lines[i].split()
            cols[1] = {-1.0: "-2e12"}.get(v, repr(v))  # TRC offsets are ms after the start: -2e12 ms is before 1970
            lines[i] = " ".join(cols)
        path.write_text("\r\n".join(lines) + "\r\n")
    frames, stats = read_can_log(path)
    assert len(frames) == len(msgs)
    t = frames.timestamp
    assert np.isnan(t[5]) and np.isinf(t[6]) and t[7] > 1e300 and stats.bad_timestamps == 4
    assert stats.time_base == "absolute"  # classified on the plausible stamps


def test_asc_relative_file_without_date(tmp_path):
    path = tmp_path / "r.asc"
    path.write_text(
        "base hex  timestamps absolute\nno internal events logged\n   0.001000 1  123             Rx   d 2 01 02\n   0.002000 2  7FFx            Tx   d 1 05\n"
    )
    frames, stats = read_can_log(path)
    assert list(frames.timestamp) == [0.001, 0.002] and stats.time_base == "relative" and list(frames.channel_values()) == [0, 1]
    assert list(frames.is_rx) == [True, False] and list(frames.is_extended) == [False, True]


def test_asc_date_parsing():
    from pipeline.readers.can_log import asc_date_to_timestamp, zone

    utc, berlin = zone("UTC"), zone("Europe/Berlin")
    assert asc_date_to_timestamp("Jan 01 00:00:00.2 1970", utc) == pytest.approx(0.002)  # python-can's unpadded ms
    assert asc_date_to_timestamp("Jan 01 00:00:00.200 1970", utc) == pytest.approx(0.2)
    assert asc_date_to_timestamp("Jan 01 00:00:00.123456 1970", utc) == pytest.approx(0.123456)
    summer = asc_date_to_timestamp("Jul 01 12:00:00.000 2024", berlin)
    assert summer == asc_date_to_timestamp("Jul 01 10:00:00.000 2024", utc)  # CEST = UTC+2
    assert asc_date_to_timestamp("Mär 09 10:47:21.123 2023", berlin) == asc_date_to_timestamp("Mar 09 09:47:21.123 2023", utc)
    assert asc_date_to_timestamp("Mar 09 10:47:21 pm 2023", utc) == asc_date_to_timestamp("Mar 09 22:47:21 2023", utc)
    with pytest.raises(ValueError, match="Incompatible"):
        asc_date_to_timestamp("not a date", utc)
