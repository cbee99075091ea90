"""Ingest of recordings as they come: several buses, transmitted frames, bad timestamps, huge gaps, wrapped CSV headings.

Oracles: the known drive of _drive (truth), ingest of the clean log (the same rows),
cantools for every decoded value (test_screen_rules), exact reject counts.
"""

from __future__ import annotations

import json
import tracemalloc
from typing import Any

import can
import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.errors import LogFormatError, ProfileError
from pipeline.ingest.stage import IngestConfig, ingest_log, log_stem, run_ingest
from tests.helpers.drive import DBC, LAT0, LON0, PROFILE, T0, make_drive, truth, write_log


@pytest.fixture(scope="module")
def drive():
    return make_drive(3.0)


def _profile(tmp_path, name="profile.yaml", **extra):
    raw = yaml.safe_load(PROFILE.read_text())
    raw["reference"] = {"lat": LAT0, "lon": LON0}
    raw.update(extra)
    p = tmp_path / name
    p.write_text(yaml.safe_dump(raw))
    return p


def _copy(m: can.Message, **kw) -> can.Message:
    a: dict[str, Any] = {
        "timestamp": m.timestamp,
        "arbitration_id": m.arbitration_id,
        "is_extended_id": m.is_extended_id,
        "data": bytes(m.data),
        "channel": m.channel,
        "is_rx": m.is_rx,
    }
    a.update(kw)
    return can.Message(**a)


def _multibus(msgs: list[can.Message], seed: int = 0) -> tuple[list[can.Message], dict[str, int]]:
    """The drive on channel 0, plus a radar bus (channel 1) reusing its IDs with other data, tx frames, extended twins."""
    rng = np.random.default_rng(seed)
    out: list[can.Message] = []
    n = {"other_bus": 0, "transmitted": 0, "unknown_id": 0}
    for i, m in enumerate(msgs):
        out.append(m)
        if i % 3 == 0:  # the radar bus: same IDs, garbage payloads
            out.append(_copy(m, channel=1, data=rng.integers(0, 256, len(m.data), dtype=np.uint8).tobytes()))
            n["other_bus"] += 1
        if i % 7 == 0:  # the ADAS computer's frames on the powertrain bus
            out.append(_copy(m, is_rx=False, data=bytes(len(m.data))))
            n["transmitted"] += 1
        if i % 11 == 0:  # an extended ID with the same number
            out.append(_copy(m, is_extended_id=True, data=bytes(len(m.data))))
            n["unknown_id"] += 1
    return out, n


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc"])
def test_two_buses_tx_and_extended_twins_give_the_clean_rows(tmp_path, drive, suffix):
    clean = ingest_log(write_log(tmp_path / f"clean{suffix}", drive.messages), DBC, _profile(tmp_path), tmp_path / "a")
    msgs, n = _multibus(drive.messages)
    log = write_log(tmp_path / f"multi{suffix}", msgs)
    buses = {"powertrain": [0, "can0"], "radar": [1, "can1"]}
    rep = ingest_log(log, DBC, _profile(tmp_path, "bus.yaml", buses=buses, default_bus="powertrain"), tmp_path / "b")
    assert {k: v for k, v in rep.rejected.items() if v} == n
    assert rep.frames_decoded == clean.frames_decoded == len(drive.messages)
    assert pd.read_parquet(rep.output).equals(pd.read_parquet(clean.output))
    per_msg = rep.rejected_by_message
    assert sum(v.get("other_bus", 0) for v in per_msg.values()) == n["other_bus"] and "INS_Position" in per_msg
    # without buses: the radar frames would be merged; ingest refuses instead, naming the message and both channels
    with pytest.raises(LogFormatError, match=r"message \w+ is on channels .*: name its bus in the profile"):
        ingest_log(log, DBC, _profile(tmp_path, "nobus.yaml"), tmp_path / "c")
    # counting transmitted frames (the ADAS zeros, each at the time of a received INS_Position with other data): two
    # payloads of one message at one time, so every INS_Position frame is a conflicting_duplicate and x has no value:
    # the transmitted rule is what keeps them out
    with pytest.raises(LogFormatError, match=r"signal INS_Position\.\w+ has no value .*\d+ conflicting_duplicate"):
        ingest_log(log, DBC, _profile(tmp_path, "tx.yaml", buses=buses, default_bus="powertrain", transmitted=True), tmp_path / "d")


def test_all_frames_on_another_bus_names_the_real_culprit(tmp_path, drive):
    log = write_log(tmp_path / "radar_only.blf", [_copy(m, channel=1) for m in drive.messages])
    p = _profile(tmp_path, buses={"powertrain": 0, "radar": 1}, default_bus="powertrain")
    with pytest.raises(LogFormatError, match=r"no valid frame of message \w+: \d+ other_bus; the profile takes \w+ from bus powertrain = \[0\]"):
        ingest_log(log, DBC, p, tmp_path / "o")


def _candump(path, msgs, stamps):
    lines = []
    for m, t in zip(msgs, stamps):
        lines.append(f"({t}) can0 {m.arbitration_id:03X}#{bytes(m.data).hex().upper()}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("bad", ["nan", "inf", "1e308", "-12.5"])
def test_bad_timestamps_are_rejects_not_an_empty_log_or_a_traceback(tmp_path, drive, bad):
    msgs = drive.messages
    stamps = [f"{m.timestamp:.6f}" for m in msgs]
    hit = list(range(100, len(msgs), len(msgs) // 10))[:10]
    for i in hit:
        stamps[i] = bad
    rep = ingest_log(_candump(tmp_path / "bad.log", msgs, stamps), DBC, _profile(tmp_path), tmp_path / "o")
    clean = ingest_log(_candump(tmp_path / "clean.log", msgs, [f"{m.timestamp:.6f}" for m in msgs]), DBC, _profile(tmp_path), tmp_path / "c")
    assert rep.rejected["bad_timestamp"] == 10 and sum(rep.rejected.values()) == 10
    assert rep.rows > 0.95 * clean.rows and rep.segments >= 1


def test_huge_gap_keeps_memory_bounded(tmp_path):
    d1 = make_drive(2.0).messages
    d2 = [_copy(m, timestamp=m.timestamp + 1e6) for m in make_drive(2.0, seed=1).messages]
    log = write_log(tmp_path / "jump.blf", d1 + d2)
    p = _profile(tmp_path, gap=1e7)
    tracemalloc.start()
    rep = ingest_log(log, DBC, p, tmp_path / "o")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # the span is 5e7 grid points (x 8 channels x 8 bytes = 3.2 GB); the data is 200
    assert rep.grid_points < 220 and rep.segments == 2 and rep.rows > 180
    assert peak < 150e6, peak


def test_overflowing_scale_never_writes_inf(tmp_path, drive):
    raw = yaml.safe_load(PROFILE.read_text())
    raw["reference"] = {"lat": LAT0, "lon": LON0}
    raw["channels"]["vx"]["scale"] = 1.6e307  # vx 8..12 m/s: above 11.24 the value overflows
    p = tmp_path / "over.yaml"
    p.write_text(yaml.safe_dump(raw))
    rep = ingest_log(write_log(tmp_path / "d.blf", drive.messages), DBC, p, tmp_path / "o")
    df = pd.read_parquet(rep.output)
    assert np.isfinite(df.drop(columns=["segment"]).to_numpy()).all()
    assert rep.nonfinite["vx"] > 0 and rep.rows > 0
    assert (truth(df["t"].to_numpy())["vx"] < np.finfo(np.float64).max / 1.6e307 + 0.01).all()


def test_wrapped_csv_heading_is_unwrapped(tmp_path):
    t = T0 + np.arange(0, 30, 0.01)
    tr = truth(t)
    wrapped = (tr["yaw"] + np.pi) % (2 * np.pi) - np.pi
    cols = {"t": t, "yaw": wrapped, **{c: tr[c] for c in ("x", "y", "vx", "vy", "yaw_rate", "steer", "pedal")}}
    csv = tmp_path / "export.csv"
    pd.DataFrame(cols).to_csv(csv, index=False)
    raw = yaml.safe_load(PROFILE.read_text())
    raw["channels"] = {c: {"columns": [c]} for c in raw["channels"]}
    raw["csv"] = {"time": {"column": "t"}}
    p = tmp_path / "csv.yaml"
    p.write_text(yaml.safe_dump(raw))
    rep = ingest_log(csv, None, p, tmp_path / "o")
    df = pd.read_parquet(rep.output)
    assert rep.yaw_wraps >= 1 and np.abs(np.diff(df["yaw"])).max() < 0.05
    assert np.abs(np.angle(np.exp(1j * (df["yaw"] - truth(df["t"].to_numpy())["yaw"])))).max() < 1e-6


def test_errors_name_the_real_culprit(tmp_path, drive):
    raw = yaml.safe_load(PROFILE.read_text())
    raw["channels"] = {c: {"columns": [c]} for c in raw["channels"]}
    raw["csv"] = {"time": {"column": "t"}}
    csv_prof = tmp_path / "csv.yaml"
    csv_prof.write_text(yaml.safe_dump(raw))
    log = write_log(tmp_path / "d.blf", drive.messages)
    with pytest.raises(LogFormatError) as e:
        ingest_log(log, DBC, csv_prof, tmp_path / "o")  # a DBC was given: the profile is the culprit
    assert "needs a DBC" not in str(e.value) and str(csv_prof) in str(e.value) and "maps only table columns" in str(e.value)
    with pytest.raises(LogFormatError, match="no DBC was given"):
        ingest_log(log, None, _profile(tmp_path), tmp_path / "o")
    with pytest.raises(ProfileError, match="needs a DBC"):
        run_ingest([log], None, _profile(tmp_path), tmp_path / "o")
    # a table profile ignores the params' default DBC instead of failing on it
    assert log_stem("a.b.blf.gz") == "a.b" and log_stem("x.asc") == "x"


def test_cli_takes_several_logs(tmp_path, drive):
    a = write_log(tmp_path / "a" / "one.blf", make_drive(1.0, seed=1).messages)
    b = write_log(tmp_path / "b" / "two.asc", make_drive(1.0, seed=2).messages)
    c = write_log(tmp_path / "b" / "three.log", make_drive(1.0, seed=3).messages)
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["ingest", "--logs", str(a), "--logs", str(b.parent), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    rep = json.loads((out / "report.json").read_text())
    assert sorted(r["log"] for r in rep["logs"]) == sorted(str(p) for p in (a, b, c))
    assert IngestConfig(logs=[str(a), str(b)]).log_paths == [str(a), str(b)]
