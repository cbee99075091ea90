"""End to end per log: known values -> cantools encode -> python-can file -> ingest -> compare."""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.errors import LogFormatError, ProfileError
from pipeline.ingest.stage import IngestConfig, ingest_log, run_ingest
from tests.helpers.drive import DBC, LAT0, LON0, PROFILE, QUANT, T0, make_drive, truth, write_log


@pytest.fixture(scope="module")
def drive():
    return make_drive(3.0)


@pytest.fixture()
def profile(tmp_path):
    raw = yaml.safe_load(PROFILE.read_text())
    raw["reference"] = {"lat": LAT0, "lon": LON0}
    p = tmp_path / "profile.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def _check_truth(df: pd.DataFrame, factor: float = 1.0) -> None:
    tr = truth(df["t"].to_numpy())
    for c, q in QUANT.items():
        err = np.abs(df[c].to_numpy() - tr[c])
        if c == "yaw":  # unwrapped and shifted per segment: compare the angle
            err = np.abs(np.angle(np.exp(1j * (df[c].to_numpy() - tr[c]))))
        assert err.max() <= q * factor, (c, err.max())


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc", ".csv", ".mf4", ".asc.gz"])
def test_round_trip_every_python_can_format(tmp_path, drive, profile, suffix):
    log = write_log(tmp_path / f"drive{suffix}", drive.messages)
    rep = ingest_log(log, DBC, profile, tmp_path / "out")
    assert rep.frames_read == len(drive.messages) == rep.frames_decoded
    assert sum(rep.rejected.values()) == 0
    table = pq.read_table(rep.output)
    meta = json.loads(table.schema.metadata[b"ddk"])
    assert meta == {"log": str(log), "profile": "test-car", "longitudinal": "pedal"}
    df = table.to_pandas()
    assert list(df.columns) == ["t", "segment", "x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"]
    assert df["segment"].dtype == np.int32 and (df["segment"] == 0).all()
    k = df["t"].to_numpy() / 0.02
    assert np.allclose(k, np.round(k), atol=1e-6)  # absolute grid
    assert len(df) >= 3.0 / 0.02 - 3
    assert np.all(np.abs(np.diff(df["yaw"])) < 0.05)  # unwrapped through north
    assert df["yaw"].max() - df["yaw"].min() > 0.5
    _check_truth(df)


def test_first_fix_reference(tmp_path, drive):
    log = write_log(tmp_path / "d.blf", drive.messages)
    rep = ingest_log(log, DBC, PROFILE, tmp_path / "out")
    df = pd.read_parquet(rep.output)
    tr = truth(df["t"].to_numpy())
    first = truth(np.array([drive.messages[0].timestamp]))  # first INS_Position frame comes first
    # x/y are metres from the first fix; against the truth moved to that origin (plus its quantisation)
    assert np.abs(df["x"] - (tr["x"] - first["x"][0])).max() < 0.03
    assert np.abs(df["y"] - (tr["y"] - first["y"][0])).max() < 0.03


def test_partly_bad_log_counts_every_rejected_frame(tmp_path, drive, profile):
    msgs = list(drive.messages)
    rng = np.random.default_rng(5)
    extra = []
    for i in rng.choice(len(msgs), 30, replace=False):
        m = msgs[int(i)]
        extra.append(("unknown_id", can.Message(timestamp=m.timestamp, arbitration_id=0x7AB, data=m.data)))
    bad = []
    for _, m in extra:
        bad.append(m)
    # wrong length, error and remote frames, duplicates, out of order
    out = []
    for i, m in enumerate(msgs):
        out.append(m)
        if i % 97 == 5:
            out.append(
                can.Message(
                    timestamp=m.timestamp,
                    arbitration_id=m.arbitration_id,
                    is_extended_id=False,
                    data=bytes(m.data)[:-1] if len(m.data) > 1 else b"\0" * 9,
                )
            )
        if i % 89 == 7:
            out.append(can.Message(timestamp=m.timestamp, is_error_frame=True, data=b""))
        if i % 101 == 9:
            out.append(
                can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False, is_remote_frame=True, dlc=len(m.data))
            )
        if i % 83 == 11:
            out.append(can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, is_extended_id=False, data=m.data))  # duplicate
        if i % 79 == 13 and i > 20:
            # a stale copy with other data, 15 ms late in the file: must be dropped, not interpolated
            out.append(can.Message(timestamp=m.timestamp - 0.015, arbitration_id=m.arbitration_id, is_extended_id=False, data=bytes(len(m.data))))
    for m in bad:
        out.append(m)
    out.sort(key=lambda m: m.timestamp)  # stable: injected duplicates stay after their originals
    # out-of-order frames must follow the frame that made them late
    log = write_log(tmp_path / "bad.blf", _with_late_frames(out, msgs))
    rep = ingest_log(log, DBC, profile, tmp_path / "out")
    n_late = sum(1 for i in range(len(msgs)) if i % 79 == 13 and i > 20)
    expect = {
        "unknown_id": 30,
        "wrong_length": sum(1 for i in range(len(msgs)) if i % 97 == 5),
        "error_frame": sum(1 for i in range(len(msgs)) if i % 89 == 7),
        "remote_frame": sum(1 for i in range(len(msgs)) if i % 101 == 9),
        "duplicate": sum(1 for i in range(len(msgs)) if i % 83 == 11),
        "out_of_order": n_late,
    }
    assert {k: v for k, v in rep.rejected.items() if v} == expect
    assert rep.frames_decoded == len(msgs)
    assert rep.frames_read == len(msgs) + sum(expect.values())
    _check_truth(pd.read_parquet(rep.output))


def _with_late_frames(sorted_frames, originals):
    """Move each 'late' frame (zeroed payload) to just after the frame whose time it follows in the file."""
    late = [m for m in sorted_frames if _is_late(m)]
    rest = [m for m in sorted_frames if not _is_late(m)]
    out = list(rest)
    for m in late:
        # insert after the last frame with timestamp <= m.timestamp + 0.015 (its origin)
        idx = max(i for i, r in enumerate(out) if r.timestamp <= m.timestamp + 0.015 + 1e-9)
        out.insert(idx + 1, m)
    return out


def _is_late(m):
    return (
        not m.is_error_frame
        and not m.is_remote_frame
        and m.arbitration_id != 0x7AB
        and len(m.data) > 0
        and not any(m.data)
        and m.arbitration_id in (0x100, 0x101, 0x102, 0x200, 0x201, 0x300, 0x301)
    )


def test_gap_and_backwards_jump_split_segments(tmp_path, profile):
    d = make_drive(4.0, skip=((1.0, 1.5),))
    msgs = list(d.messages)
    # a clock reset: the last second is logged again 100 s earlier
    tail = [
        can.Message(timestamp=m.timestamp - 100.0, arbitration_id=m.arbitration_id, is_extended_id=False, data=m.data)
        for m in msgs
        if m.timestamp - T0 >= 3.0
    ]
    # python-can CSV keeps times as given (the BLF/candump writers clamp a jump back)
    log = write_log(tmp_path / "gap.csv", msgs + tail)
    rep = ingest_log(log, DBC, profile, tmp_path / "out")
    df = pd.read_parquet(rep.output)
    assert rep.epochs == 2 and rep.segments == 3
    assert rep.gaps == 7  # every required message saw the half-second silence
    assert rep.rejected["out_of_order"] == 0
    rel = df["t"] - T0
    assert not ((rel > 1.0) & (rel < 1.5)).any()  # nothing invented inside the gap
    first = df[df["segment"] == 0]
    assert (first["t"] - T0).max() < 1.0 and ((df[df["segment"] == 1]["t"] - T0) > 1.5).all()
    assert ((df[df["segment"] == 2]["t"] - T0) < -96.0).all()
    _check_truth(df[df["segment"] < 2])


def test_csv_log_mapped_by_profile(tmp_path):
    t = T0 + np.arange(0, 300) * 0.01
    tr = truth(t)
    cols = {"time_ms": (t - 0) * 1000.0}
    names = {"x": "pos_e", "y": "pos_n", "yaw": "yaw_rad", "vx": "v_long", "vy": "v_lat", "yaw_rate": "r", "steer": "swa", "pedal": "ped"}
    for c, n in names.items():
        cols[n] = tr[c]
    df = pd.DataFrame(cols)
    path = tmp_path / "drive.csv"
    lines = df.to_csv(index=False, float_format="%.9f").splitlines()
    lines.insert(50, "garbage,line")  # wrong number of fields
    lines.insert(80, ",".join(["oops"] * len(cols)))  # time not a number
    parts = lines[120].split(",")
    parts[3] = "n/a"
    lines[120] = ",".join(parts)  # one bad cell: a missing sample of that column
    path.write_text("\n".join(lines) + "\n")
    prof = {
        "name": "csv-car",
        "longitudinal": "pedal",
        "gap": 0.1,
        "channels": {c: {"columns": [n], "max_age": 0.05} for c, n in names.items()},
        "csv": {"time": {"column": "time_ms", "scale": 0.001}},
    }
    pp = tmp_path / "csv_profile.yaml"
    pp.write_text(yaml.safe_dump(prof))
    rep = ingest_log(path, None, pp, tmp_path / "out")
    assert rep.kind == "table" and rep.rejected["garbage_line"] == 2
    assert sum(rep.bad_values.values()) == 1
    out = pd.read_parquet(rep.output)
    got = truth(out["t"].to_numpy())
    for c in names:
        assert np.abs(out[c] - got[c]).max() < 1e-5, c


# ---------------------------------------------------------------- bad input


def test_truncated_blf_is_an_error_naming_the_file(tmp_path, drive, profile):
    log = write_log(tmp_path / "t.blf", drive.messages)
    data = log.read_bytes()
    log.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(LogFormatError) as e:
        ingest_log(log, DBC, profile, tmp_path / "out")
    assert str(log) in str(e.value) and "truncated BLF" in str(e.value)
    rep = ingest_log(log, DBC, profile, tmp_path / "out", allow_truncated=True)
    assert rep.truncated and 0 < rep.frames_read < len(drive.messages)


def test_corrupt_blf(tmp_path, drive, profile):
    log = write_log(tmp_path / "c.blf", drive.messages)
    data = bytearray(log.read_bytes())
    data[200:260] = b"\xff" * 60  # inside the first (compressed) container
    log.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as e:
        ingest_log(log, DBC, profile, tmp_path / "out")
    assert str(e.value).startswith(str(log) + ": ") and "\n" not in str(e.value)
    log.write_bytes(b"not a blf file at all" * 10)
    with pytest.raises(LogFormatError, match="c.blf"):
        ingest_log(log, DBC, profile, tmp_path / "out")


def test_garbage_lines(tmp_path, drive, profile):
    asc = write_log(tmp_path / "g.asc", drive.messages)
    lines = asc.read_text().splitlines()
    clean = ingest_log(asc, DBC, profile, tmp_path / "o1")
    lines.insert(len(lines) // 2, "%%% this is garbage %%%")
    asc.write_text("\n".join(lines) + "\n")
    rep = ingest_log(asc, DBC, profile, tmp_path / "o2")
    assert rep.lines_skipped == clean.lines_skipped + 1  # python-can skips it: counted
    assert rep.frames_decoded == clean.frames_decoded
    cd = write_log(tmp_path / "g.log", drive.messages)
    lines = cd.read_text().splitlines()
    lines.insert(100, "(garbage) can0 XYZ")
    cd.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError) as e:  # python-can's candump reader refuses it
        ingest_log(cd, DBC, profile, tmp_path / "o3")
    assert str(e.value).startswith(f"{cd}: line 101: ")


def test_missing_signal_a_channel_needs(tmp_path, drive, profile):
    msgs = [m for m in drive.messages if m.arbitration_id != 0x201]  # no SAS_Status at all
    log = write_log(tmp_path / "m.blf", msgs)
    with pytest.raises(LogFormatError) as e:
        ingest_log(log, DBC, profile, tmp_path / "out")
    assert "SAS_Status.SteeringWheelAngle" in str(e.value) and "channel steer" in str(e.value)


def test_unknown_format_and_profile_signal_missing(tmp_path, profile):
    f = tmp_path / "x.xyz"
    f.write_text("hello")
    with pytest.raises(LogFormatError, match="unknown log format"):
        ingest_log(f, DBC, profile, tmp_path / "out")
    raw = yaml.safe_load(profile.read_text())
    raw["channels"]["vy"]["signals"] = ["INS_Velocity.Sideways"]
    profile.write_text(yaml.safe_dump(raw))
    with pytest.raises(ProfileError, match="Sideways"):
        run_ingest([f], DBC, profile, tmp_path / "out")


def test_parallel_equals_serial_and_report(tmp_path, profile):
    logs = [write_log(tmp_path / f"l{i}.blf", make_drive(1.5, seed=i).messages) for i in range(3)]
    r1 = run_ingest(logs, DBC, profile, tmp_path / "serial", IngestConfig(workers=1))
    r2 = run_ingest(logs, DBC, profile, tmp_path / "pool", IngestConfig(workers=2))
    for a, b in zip(r1["logs"], r2["logs"]):
        assert pd.read_parquet(a["output"]).equals(pd.read_parquet(b["output"]))
    assert r1["total"] == r2["total"]
    on_disk = json.loads((tmp_path / "pool" / "report.json").read_text())
    assert on_disk["total"]["frames_read"] == sum(x["frames_read"] for x in on_disk["logs"])
    assert set(on_disk["total"]["coverage"]) == {"x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal"}


def test_bad_log_skip_mode_records_error(tmp_path, profile):
    good = write_log(tmp_path / "a.blf", make_drive(1.0).messages)
    bad = tmp_path / "b.blf"
    bad.write_bytes(b"garbage" * 20)
    with pytest.raises(LogFormatError, match="b.blf"):
        run_ingest([good, bad], DBC, profile, tmp_path / "o", IngestConfig(workers=2))
    rep = run_ingest([good, bad], DBC, profile, tmp_path / "o", IngestConfig(on_bad_log="skip"))
    assert rep["total"]["logs_failed"] == 1 and "b.blf" in rep["logs"][1]["error"]


def test_dask_executor_gives_the_same_answer(tmp_path, profile):
    # The same pure per-log function mapped by a real (local) Dask cluster: DESIGN's 'unchanged on Dask'.
    pytest.importorskip("dask.distributed")
    logs = [write_log(tmp_path / f"l{i}.blf", make_drive(1.5, seed=i).messages) for i in range(2)]
    r1 = run_ingest(logs, DBC, profile, tmp_path / "serial", IngestConfig(workers=1))
    r2 = run_ingest(logs, DBC, profile, tmp_path / "dask", IngestConfig(workers=1, executor="dask"))
    for a, b in zip(r1["logs"], r2["logs"]):
        assert pd.read_parquet(a["output"]).equals(pd.read_parquet(b["output"]))
    assert r1["total"] == r2["total"]


def test_profile_and_plan_parsed_once_per_file_version(tmp_path, profile):
    # The per-process caches (h/frames' fleet of small logs): one parse per file version, an edited file read again.
    from pipeline.ingest.sources import plan_of, profile_of

    dbc = tmp_path / "car.dbc"
    dbc.write_bytes(Path(DBC).read_bytes())
    p1, plan1 = profile_of(profile), plan_of(dbc, profile)
    assert profile_of(profile) is p1 and plan_of(dbc, profile) is plan1
    raw = yaml.safe_load(profile.read_text())
    raw["name"] = "renamed_car"
    profile.write_text(yaml.safe_dump(raw))
    p2 = profile_of(profile)
    assert p2 is not p1 and p2.name == "renamed_car" and plan_of(dbc, profile) is not plan1
    plan2 = plan_of(dbc, profile)
    dbc.write_bytes(Path(DBC).read_bytes() + b"\n")  # a DBC edit (size changes) invalidates the plan, not the profile
    assert plan_of(dbc, profile) is not plan2 and profile_of(profile) is p2
