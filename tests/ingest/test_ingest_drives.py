"""Drives of several sources through ingest: a CAN log and an INS table on its own clock, gridded together.

Oracles: the known drive (tests/helpers/drive.py: every signal a smooth function of
time, the INS columns written from the same truth on a clock shifted by a known
offset), the same drive ingested with its CAN frames split over two files and read
in small chunks (bit for bit the same rows), and the offset given exactly (the same
rows as the estimate, within the estimate's error).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.errors import LogFormatError, ProfileError
from pipeline.ingest import sources
from pipeline.ingest import stage as ing
from pipeline.ingest.stage import IngestConfig, find_inputs, run_ingest
from pipeline.profile.geodesy import geodetic_from_local
from tests.helpers.drive import DBC, LAT0, LON0, QUANT, T0, make_drive, truth, write_log

INS_CLOCK = 100.0  # the INS clock reads 100 s at the drive's T0: its offset onto the CAN clock is T0 - 100
OFFSET = T0 - INS_CLOCK
INS_RATE = 0.02  # [s] 50 Hz
DURATION = 24.0
INS_MESSAGES = ("INS_Position", "INS_Heading", "INS_Velocity")


def _profile(tmp_path, clock_offset="auto", **extra) -> Path:
    raw = {
        "name": "two-source-car",
        "longitudinal": "pedal",
        "steer_is": "steering_wheel",
        "vehicle": {"steering_ratio": 15.0},
        "gap": 0.1,
        "reference": {"lat": LAT0, "lon": LON0},
        "sources": {
            "can": {"kind": "can"},
            "ins": {
                "kind": "table",
                "match": "*_ins.csv",
                "time": {"column": "Time (s)", "scale": 1.0},
                "clock_offset": clock_offset,
                **({"align": {"column": "AngRateZ (deg/s)", "with": "yaw_rate"}} if clock_offset == "auto" else {}),
            },
        },
        "channels": {
            "x": {"source": "ins", "transform": "geodetic_east", "columns": ["Lat", "Lon"], "max_age": 0.1},
            "y": {"source": "ins", "transform": "geodetic_north", "columns": ["Lat", "Lon"], "max_age": 0.1},
            "yaw": {"source": "ins", "transform": "compass_heading_deg", "columns": ["Heading"], "max_age": 0.1},
            "vx": {"source": "ins", "columns": ["VelForward"], "max_age": 0.1},
            "vy": {"source": "ins", "columns": ["VelLateral"], "max_age": 0.1},
            "yaw_rate": {"signals": ["ESC_Dynamics.YawRate"], "scale": 0.017453292519943295, "max_age": 0.05},
            "steer": {"signals": ["SAS_Status.SteeringWheelAngle"], "scale": 0.017453292519943295, "max_age": 0.05},
            "pedal": {
                "transform": "pedal_from_throttle_brake",
                "signals": ["Pedal_Status.Throttle", "Brake_Status.BrakePressure"],
                "params": {"throttle_full": 100.0, "brake_full": 100.0},
                "max_age": 0.05,
            },
        },
        **extra,
    }
    p = tmp_path / f"profile_{clock_offset}.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    return p


def _ins_csv(path, t0: float, duration: float) -> None:
    """The INS export: truth at 50 Hz on the INS clock (CAN time - OFFSET), full precision, odd headers."""
    t = t0 + INS_RATE * np.arange(int(duration / INS_RATE))
    tr = truth(t)
    lat, lon = geodetic_from_local(tr["x"], tr["y"], LAT0, LON0)
    heading = (90.0 - np.rad2deg(tr["yaw"])) % 360.0
    df = pd.DataFrame(
        {
            "Time (s)": t - OFFSET,
            "Lat": lat,
            "Lon": lon,
            "Heading": heading,
            "VelForward": tr["vx"],
            "VelLateral": tr["vy"],
            "AngRateZ (deg/s)": np.rad2deg(tr["yaw_rate"]),
        }
    )
    df.to_csv(path, index=False, float_format="%.12g")


@pytest.fixture(scope="module")
def frames():
    return [m for m in make_drive(DURATION, seed=3).messages]


def _db():
    import cantools

    return cantools.database.load_file(str(DBC))


def _drive(root, name, frames, split=False, ins_start=T0 + 0.5, ins_duration=DURATION - 1.0):
    folder = root / name
    folder.mkdir(parents=True)
    ins_ids = {_db().get_message_by_name(n).frame_id for n in INS_MESSAGES}
    can_frames = [m for m in frames if m.arbitration_id not in ins_ids]
    if split:  # one file per ECU group, as a logger with one file per bus writes them
        chassis = {_db().get_message_by_name(n).frame_id for n in ("ESC_Dynamics", "SAS_Status")}
        write_log(folder / f"{name}_a.blf", [m for m in can_frames if m.arbitration_id in chassis])
        write_log(folder / f"{name}_b.blf", [m for m in can_frames if m.arbitration_id not in chassis])
    else:
        write_log(folder / f"{name}.blf", can_frames)
    _ins_csv(folder / f"{name}_ins.csv", ins_start, ins_duration)
    return folder


def _check_truth(df: pd.DataFrame, pose_tol: float) -> None:
    tr = truth(df["t"].to_numpy())
    for c, q in QUANT.items():
        err = np.abs(df[c].to_numpy() - tr[c])
        if c == "yaw":
            err = np.abs(np.angle(np.exp(1j * (df[c].to_numpy() - tr[c]))))
        tol = q if c in ("yaw_rate", "steer", "pedal") else pose_tol * (12.0 if c in ("x", "y") else 2.0)  # speed 12 m/s at most
        assert err.max() <= tol, (c, err.max(), tol)


def test_two_sources_estimated_offset_match_the_truth(tmp_path, frames):
    folder = _drive(tmp_path / "logs", "d0", frames)
    rep = run_ingest([tmp_path / "logs"], DBC, _profile(tmp_path), tmp_path / "out", IngestConfig())
    (r,) = rep["logs"]
    assert r["drive"] == "d0" and r["log"] == str(folder) and r["output"].endswith("d0.parquet")
    ins = r["sources"]["ins"]
    assert ins["method"] == "estimated" and ins["reference"] == "yaw_rate" and ins["correlation"] > 0.99
    assert abs(ins["offset_s"] - OFFSET) < 0.002, ins["offset_s"] - OFFSET
    assert ins["time_base"] == "boot_clock" and ins["rows"] == ins["rows_kept"] == int((DURATION - 1.0) / INS_RATE)
    assert r["sources"]["can"]["time_base"] == "absolute" and r["sources"]["can"]["method"] == "reference"
    assert json.loads((tmp_path / "out" / "report.json").read_text())["logs"][0]["sources"]["ins"]["offset_s"] == ins["offset_s"]
    df = pd.read_parquet(r["output"])
    # rows only where both sources have data: the INS starts 0.5 s after the CAN log and ends 0.5 s before it
    assert df["t"].min() >= T0 + 0.5 - 1e-6 and df["t"].max() <= T0 + DURATION - 0.5 + 1e-6
    assert len(df) >= (DURATION - 1.2) / 0.02
    _check_truth(df, pose_tol=abs(ins["offset_s"] - OFFSET) + 0.0005)


def test_given_offset_same_rows_and_chunking_and_split_files_change_nothing(tmp_path, frames, monkeypatch):
    _drive(tmp_path / "one", "d0", frames)
    _drive(tmp_path / "two", "d0", frames, split=True)
    prof = _profile(tmp_path, clock_offset=OFFSET)
    ref = run_ingest([tmp_path / "one"], DBC, prof, tmp_path / "o1")["logs"][0]
    assert ref["sources"]["ins"]["method"] == "given" and ref["sources"]["ins"]["offset_s"] == OFFSET
    df = pd.read_parquet(ref["output"])
    _check_truth(df, pose_tol=0.0005)
    split = run_ingest([tmp_path / "two"], DBC, prof, tmp_path / "o2")["logs"][0]
    assert len(split["files"]["can"]) == 2 and split["frames_read"] == ref["frames_read"]
    pd.testing.assert_frame_equal(pd.read_parquet(split["output"]), df)
    monkeypatch.setattr(sources, "CHUNK_FRAMES", 997)
    for root, out in ((tmp_path / "one", "c1"), (tmp_path / "two", "c2")):
        chunked = run_ingest([root], DBC, prof, tmp_path / out)["logs"][0]
        pd.testing.assert_frame_equal(pd.read_parquet(chunked["output"]), df)
    auto = run_ingest([tmp_path / "one"], DBC, _profile(tmp_path), tmp_path / "o3")["logs"][0]
    assert auto["rows"] == ref["rows"]


def test_estimated_offset_drive_of_one_chunk_is_read_once_with_the_rows_of_reading_it_twice(tmp_path, frames, monkeypatch):
    """Oracle: the same drive in chunks smaller than it (the offset's pass and ingest each read and screen it)."""
    _drive(tmp_path / "logs", "d0", frames)
    reads: list[Path] = []
    real = sources.iter_can_log

    def counted(path, *args, **kwargs):
        reads.append(Path(path))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(sources, "iter_can_log", counted)
    one = IngestConfig(workers=1)  # in this process: the reads are counted here
    once = run_ingest([tmp_path / "logs"], DBC, _profile(tmp_path), tmp_path / "o1", one)["logs"][0]
    assert len(reads) == 1  # the offset's pass kept the chunk and its screening
    monkeypatch.setattr(sources, "CHUNK_FRAMES", 997)
    twice = run_ingest([tmp_path / "logs"], DBC, _profile(tmp_path), tmp_path / "o2", one)["logs"][0]
    assert len(reads) == 3
    pd.testing.assert_frame_equal(pd.read_parquet(once["output"]), pd.read_parquet(twice["output"]))
    assert {k: v for k, v in once.items() if k != "output"} == {k: v for k, v in twice.items() if k != "output"}


def test_sources_that_do_not_overlap_are_an_error_naming_both_files(tmp_path, frames):
    _drive(tmp_path / "logs", "d0", frames)
    with pytest.raises(LogFormatError, match=r"d0_ins\.csv.*do not overlap in time.*d0\.blf spans"):
        run_ingest([tmp_path / "logs"], DBC, _profile(tmp_path, clock_offset=OFFSET + 1e5), tmp_path / "out")


def test_several_drives_a_folder_each_and_bad_layouts(tmp_path, frames):
    _drive(tmp_path / "logs", "d0", frames)
    _drive(tmp_path / "logs", "d1", frames)
    prof = _profile(tmp_path, clock_offset=OFFSET)
    drives = find_inputs([tmp_path / "logs"], prof)
    assert [d.name for d in drives] == ["d0", "d1"]
    rep = run_ingest([tmp_path / "logs"], DBC, prof, tmp_path / "out", IngestConfig(workers=2))
    assert [r["drive"] for r in rep["logs"]] == ["d0", "d1"] and rep["total"]["logs_failed"] == 0
    a, b = (pd.read_parquet(r["output"]) for r in rep["logs"])
    pd.testing.assert_frame_equal(a, b)
    with pytest.raises(LogFormatError, match="give a drive folder, not one file"):
        find_inputs([tmp_path / "logs" / "d0" / "d0.blf"], prof)
    (tmp_path / "logs" / "d1" / "d1_ins.csv").unlink()
    with pytest.raises(LogFormatError, match="no file of source ins"):
        find_inputs([tmp_path / "logs"], prof)


def test_what_ingest_cannot_do_is_refused_by_name(tmp_path):
    raw = yaml.safe_load(_profile(tmp_path).read_text())
    raw["sources"]["can2"] = {"kind": "can", "match": "*_radar.blf"}
    raw["sources"]["can"]["match"] = "*_pt.blf"
    raw["channels"]["steer"]["source"] = "can2"
    for ch in ("yaw_rate", "pedal"):
        raw["channels"][ch]["source"] = "can"
    p = tmp_path / "two_can.yaml"
    p.write_text(yaml.safe_dump(raw))
    with pytest.raises(ProfileError, match="clock of one CAN source; this profile has 2"):
        run_ingest([tmp_path], DBC, p, tmp_path / "out")


def test_stream_with_the_table_source_equals_batch(tmp_path, frames):
    # The replay path of a two-source drive: the CAN frames streamed in uneven chunks, the INS samples put on
    # the CAN clock with the offset batch ingest estimated and reported: the same rows, bit for bit.
    from pipeline.readers import read_can_log
    from pipeline.replay.stream import GridStream

    folder = _drive(tmp_path / "logs", "d0", frames)
    prof = _profile(tmp_path)
    (r,) = run_ingest([tmp_path / "logs"], DBC, prof, tmp_path / "out")["logs"]
    batch = pd.read_parquet(r["output"])
    (drive,) = find_inputs([tmp_path / "logs"], prof)
    tables = sources.table_feed(drive, prof, {"ins": r["sources"]["ins"]["offset_s"]})
    with pytest.raises(ProfileError, match="has table sources \\(ins\\): a stream needs their samples"):
        GridStream(sources.profile_of(prof), sources.plan_of(DBC, prof))
    stream = GridStream(sources.profile_of(prof), sources.plan_of(DBC, prof), tables=tables)
    log, _ = read_can_log(folder / "d0.blf")
    rng = np.random.default_rng(0)
    rows, i = [], 0
    while i < len(log):
        n = int(rng.integers(1, 400))
        rows += stream.push_frames(log.take(slice(i, i + n)))
        i += n
    rows += stream.finish_rows()
    got = pd.DataFrame([[k * 0.02, seg, *v] for k, seg, v in rows], columns=batch.columns)
    got["segment"] = got["segment"].astype(np.int32)
    pd.testing.assert_frame_equal(got, batch)


def test_replay_of_a_two_source_drive_scores_as_batch(tmp_path, frames):
    # `ddk replay` on drive folders: each drive's CAN log onto the virtual bus, its INS samples on the CAN clock
    # (the offset estimated as batch ingest estimates it): the metrics of the batch rows, window for window.
    from pipeline.replay import ReplayConfig, replay_logs
    from tests.pipeline.test_replay import FIRST, HORIZONS, STRIDE, Arc, _assert_same_metrics, _batch_metrics

    _drive(tmp_path / "logs", "d0", frames)
    prof = _profile(tmp_path)
    (r,) = run_ingest([tmp_path / "logs"], DBC, prof, tmp_path / "out")["logs"]
    batch = pd.read_parquet(r["output"])
    got = replay_logs([tmp_path / "logs"], DBC, prof, {"m": Arc()}, ReplayConfig(horizons=HORIZONS, window_stride=STRIDE, first_row=FIRST))
    want, n = _batch_metrics(batch, Arc())
    assert n >= 2 and got["windows"]["scored"] == n
    _assert_same_metrics(got["metrics"]["m"], want)


EXAMPLES = Path(__file__).resolve().parents[2] / "docs" / "examples"


def test_documented_two_source_example_ingests_a_drive(tmp_path, frames):
    _drive(tmp_path / "logs", "d0", frames)
    (r,) = run_ingest([tmp_path / "logs"], DBC, EXAMPLES / "profile_can_and_pose_csv.yaml", tmp_path / "out")["logs"]
    assert r["sources"]["ins"]["method"] == "estimated" and abs(r["sources"]["ins"]["offset_s"] - OFFSET) < 0.002
    df = pd.read_parquet(r["output"])
    tr = truth(df["t"].to_numpy())
    assert len(df) >= (DURATION - 1.2) / 0.02
    for c in ("vx", "vy", "yaw_rate", "steer", "pedal"):
        assert np.abs(df[c] - tr[c]).max() < 0.01, c


def test_documented_two_bus_example_gives_the_rows_of_the_clean_log(tmp_path, frames):
    # the INS frames on channel 1, the logger's own Pedal_Status requests (tx, other values) and a radar-bus
    # twin of ESC_Dynamics (channel 1, other values): the rows of the clean one-bus log with the fixture profile
    import can

    from tests.helpers.drive import PROFILE

    db = _db()
    ins_ids = {db.get_message_by_name(n).frame_id for n in INS_MESSAGES}
    pedal, esc = db.get_message_by_name("Pedal_Status"), db.get_message_by_name("ESC_Dynamics")
    busy = []
    for m in frames[: 7 * 600]:
        std = {"arbitration_id": m.arbitration_id, "is_extended_id": False}
        busy.append(can.Message(timestamp=m.timestamp, data=m.data, channel=1 if m.arbitration_id in ins_ids else 0, **std))
        if m.arbitration_id == pedal.frame_id:
            busy.append(can.Message(timestamp=m.timestamp + 1e-4, data=bytes([0xFF, 0x07]), channel=0, is_rx=False, **std))
        if m.arbitration_id == esc.frame_id:
            busy.append(can.Message(timestamp=m.timestamp + 2e-4, data=bytes(8), channel=1, **std))
    clean = write_log(tmp_path / "clean.blf", frames[: 7 * 600])
    two = write_log(tmp_path / "two.blf", busy)
    ref = ing.ingest_log(clean, DBC, PROFILE, tmp_path / "o1")
    got = ing.ingest_log(two, DBC, EXAMPLES / "profile_two_buses.yaml", tmp_path / "o2")
    assert got.rejected_by_message == {"Pedal_Status": {"transmitted": 600}, "ESC_Dynamics": {"other_bus": 600}}
    pd.testing.assert_frame_equal(pd.read_parquet(got.output), pd.read_parquet(ref.output))
