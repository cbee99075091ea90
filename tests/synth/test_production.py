"""The production-style recording (pipeline/synth/production.py), checked without the ingest stage.

Oracles: python-can's LogReader and cantools read the files back; checksums and
counters are recomputed here from their definitions (not with the generator's
code); recording.json's fault list, streams and clock offset must match what the
files hold exactly; the INS export decodes onto the simulator's truth within its
sensor noise.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal, cast

import can
import cantools
import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.channels import DT
from pipeline.profile.geodesy import convergence, local_from_geodetic, yaw_from_heading
from pipeline.synth import SynthConfig, run_synth
from pipeline.synth.sensor_errors import SWITCHED_OFF
from pipeline.synth.sensors import REFERENCE_LAT, REFERENCE_LON
from pipeline.synth.stage import PRODUCTION_DBC_PATH, PRODUCTION_PROFILE_PATH, PROFILE_PATH
from pipeline.synth.vehicle import VehicleParams

Format = Literal["blf", "asc", "log", "trc"]
FORMATS: tuple[Format, ...] = ("blf", "asc", "log", "trc")
# the sensors that disagree switched off: the INS export on the truth within its noise (tests/ingest/test_synth_sensor_errors.py has them on)
SMALL: dict[str, Any] = dict(seed=4, episodes=1, duration_s=16.0, workers=1, recording="production", **SWITCHED_OFF)
CHECKED = {"SAS_Status": "crc", "ESC_Dynamics": "crc", "Pedal_Status": "add", "Brake_Status": "add", "ADAS_Cmd": "crc"}
DB = cast(cantools.database.can.Database, cantools.database.load_file(str(PRODUCTION_DBC_PATH)))  # a DBC (load_file's type also allows a CDD)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    out: dict[str, tuple[Path, dict]] = {}
    for fmt in FORMATS:
        d = tmp_path_factory.mktemp(f"prod_{fmt}")
        out[fmt] = (d, run_synth(SynthConfig(**SMALL, format=fmt), d))
    return out


def _frames(path: Path) -> list[can.Message]:
    kw = {"relative_timestamp": False} if path.suffix == ".asc" else {}
    msgs = list(can.LogReader(str(path), **kw))
    for m in msgs:  # python-can: candump gives "can0", TRC its 1-based bus, BLF/ASC 0-based ints
        if isinstance(m.channel, str):
            m.channel = int(m.channel.removeprefix("can"))
        elif path.suffix == ".trc":
            assert isinstance(m.channel, int)
            m.channel -= 1
    return msgs


def _crc8(payload: bytes) -> int:  # SAE J1850, bit by bit
    crc = 0xFF
    for byte in payload:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def _additive(can_id: int, data: bytes) -> int:  # opendbc's toyota_checksum
    s, a = len(data), can_id
    while a:
        s, a = s + (a & 0xFF), a >> 8
    return (s + sum(data[:-1])) & 0xFF


def _name(m: can.Message) -> str:
    if m.channel == 0:
        for msg in DB.messages:
            if msg.frame_id == m.arbitration_id and msg.is_extended_frame == m.is_extended_id:
                return msg.name
    return f"0x{m.arbitration_id:08X}" if m.is_extended_id else f"0x{m.arbitration_id:03X}"


def test_every_format_reads_back_the_same_frames_on_a_boot_clock(runs) -> None:
    rows = {}
    for fmt, (d, m) in runs.items():
        ep = m["episodes"][0]
        msgs = _frames(d / ep["log"])
        rows[fmt] = msgs
        assert len(msgs) == ep["frames_total"]
        # boot clock: seconds since the ECUs woke up, a whole grid step, read back as such in every format
        assert msgs[0].timestamp == pytest.approx(ep["t_start"], abs=1e-6) and 30.0 <= ep["t_start"] <= 3600.0
        assert ep["t_start"] / DT == pytest.approx(round(ep["t_start"] / DT), abs=1e-6) and ep["clock"] == "boot"
    base = rows["blf"]
    for fmt, msgs in rows.items():
        assert [m.channel for m in msgs] == [m.channel for m in base], fmt
        assert [m.is_rx for m in msgs] == [m.is_rx for m in base], fmt
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in msgs] == [
            (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in base
        ], fmt
        np.testing.assert_allclose([m.timestamp for m in msgs], [m.timestamp for m in base], rtol=0, atol=1.5e-6, err_msg=fmt)


def test_streams_buses_and_directions_match_the_manifest(runs) -> None:
    d, m = runs["blf"]
    ep = m["episodes"][0]
    counts: dict[str, int] = {}
    for msg in _frames(d / ep["log"]):
        assert isinstance(msg.channel, int)  # _frames gives every bus as an int
        bus = {0: "powertrain", 1: "radar"}[msg.channel]
        key = f"{bus}/{_name(msg)}" + ("" if msg.is_rx else "/tx")
        counts[key] = counts.get(key, 0) + 1
    assert counts == ep["frames"]
    # the traps a real recording sets: the same IDs on both buses, tx frames on a profile message's ID,
    # extended frames numbered like standard ones, and a DBC extended message numbered like a standard one
    assert {"powertrain/ESC_Dynamics", "radar/0x130", "powertrain/Brake_Status", "radar/0x1F4"} <= set(counts)
    assert counts["powertrain/Pedal_Status/tx"] > 0 and counts["powertrain/ADAS_Cmd/tx"] > 0 and counts["radar/0x300/tx"] > 0
    assert {"powertrain/0x000000C2", "powertrain/0x000001F0", "powertrain/TMS_Coolant"} <= set(counts)
    tms, ws = DB.get_message_by_name("TMS_Coolant"), DB.get_message_by_name("ESC_WheelSpeeds")
    assert tms.frame_id == ws.frame_id and tms.is_extended_frame and not ws.is_extended_frame
    assert sum(e["frames"] for e in ep["streams"]) == ep["frames_total"]


def test_checksums_and_counters_fail_exactly_where_the_manifest_says(runs) -> None:
    d, m = runs["log"]
    ep = m["episodes"][0]
    by: dict[tuple[str, bool], list[can.Message]] = {}
    for msg in _frames(d / ep["log"]):
        name = _name(msg)
        if msg.channel == 0 and name in CHECKED:
            by.setdefault((name, msg.is_rx), []).append(msg)
    flips = {(f["message"], round(f["t"], 6)) for f in ep["faults"] if f["kind"] == "bit_flip"}
    skips = {(f["message"], round(f["t"], 6)) for f in ep["faults"] if f["kind"] == "missed_cycle"}
    bad, jumps = set(), set()
    expected: dict[str, dict[str, int]] = {}
    for (name, rx), msgs in by.items():
        counter_sig = next(s for s in DB.get_message_by_name(name).signals if s.name.endswith("_Counter"))
        prev = None
        for msg in msgs:
            data = bytes(msg.data)
            ok = data[7] == (_crc8(data[:7]) if CHECKED[name] == "crc" else _additive(msg.arbitration_id, data))
            c = cast("dict[str, float]", DB.get_message_by_name(name).decode(data, decode_choices=False))[counter_sig.name]
            if rx and not ok:
                bad.add((name, round(msg.timestamp, 6)))
            if rx and prev is not None and c != (prev + 1) % 16:
                jumps.add((name, round(msg.timestamp, 6)))
            if not rx:  # what the ADAS transmits is valid, so only its direction tells it apart
                assert ok and (prev is None or c == (prev + 1) % 16), (name, msg.timestamp)
            prev = c
        if rx:
            expected[name] = {"bad_checksum": sum(1 for f in flips if f[0] == name), "counter_skip": sum(1 for f in skips if f[0] == name)}
    assert bad == flips and jumps == skips
    assert len(flips) >= 4 and len(skips) >= 4  # every checked message has faults, each kind on some
    checks = {k: {r: n for r, n in v.items() if r in ("bad_checksum", "counter_skip")} for k, v in ep["rejects"].items()}
    assert {k: v for k, v in checks.items() if v} == {k: {r: n for r, n in v.items() if n} for k, v in expected.items() if any(v.values())}
    assert {k for k, v in checks.items() if v} == set(FLIP_MESSAGES)
    tx = by[("Pedal_Status", False)]
    rx_msgs = by[("Pedal_Status", True)]
    thr_tx = np.array([cast("dict[str, float]", DB.get_message_by_name("Pedal_Status").decode(bytes(m.data)))["Throttle"] for m in tx])
    thr_rx = np.array([cast("dict[str, float]", DB.get_message_by_name("Pedal_Status").decode(bytes(m.data)))["Throttle"] for m in rx_msgs])
    assert abs(np.median(thr_tx) - np.median(thr_rx)) > 5.0  # counted as received, tx frames would corrupt `pedal`


FLIP_MESSAGES = ("SAS_Status", "ESC_Dynamics", "Pedal_Status", "Brake_Status")


def test_radar_frames_on_powertrain_ids_are_not_powertrain_data(runs) -> None:
    d, m = runs["blf"]
    ep = m["episodes"][0]
    truth = pd.read_parquet(d / ep["truth"])
    esc = DB.get_message_by_name("ESC_Dynamics")
    t: dict[int, list[float]] = {0: [], 1: []}
    yr: dict[int, list[float]] = {0: [], 1: []}
    for msg in _frames(d / ep["log"]):
        if msg.arbitration_id == esc.frame_id and not msg.is_extended_id and msg.is_rx:
            assert isinstance(msg.channel, int)  # _frames gives every bus as an int
            t[msg.channel].append(msg.timestamp)
            yr[msg.channel].append(np.deg2rad(cast("dict[str, float]", esc.decode(bytes(msg.data), decode_choices=False))["YawRate"]))
    err = {ch: np.interp(t[ch], truth.t, truth.yaw_rate) - np.array(yr[ch]) for ch in (0, 1)}
    assert np.median(np.abs(err[0])) < 0.01  # the ESC's own frames: noise 0.1 deg/s (plus a few flipped frames)
    assert np.median(np.abs(err[1])) > 0.2  # the radar's frames, misread as ESC_Dynamics, are far off


def test_ins_export_is_a_gnss_ins_csv_on_its_own_clock(runs) -> None:
    d, m = runs["asc"]
    ep = m["episodes"][0]
    ins = pd.read_csv(d / ep["ins"])
    truth = pd.read_parquet(d / ep["truth"])
    assert list(ins.columns)[:5] == ["Time (UTC s)", "Latitude (deg)", "Longitude (deg)", "Altitude (m)", "Heading (deg)"]
    t_own = ins["Time (UTC s)"].to_numpy()
    assert np.allclose(np.diff(t_own), 1.0 / m["config"]["ins_rate_hz"], atol=1e-6) and t_own[0] > 1.6e9  # UTC epoch seconds
    assert ins["Heading (deg)"].between(-180.0, 180.0, inclusive="left").all()
    t = t_own + ep["ins_clock_offset_s"]  # onto the CAN clock
    assert ep["t_start"] < t[0] < t[-1] < ep["t_start"] + ep["duration_s"]  # starts after the CAN log, ends before it
    east, north = local_from_geodetic(ins["Latitude (deg)"].to_numpy(), ins["Longitude (deg)"].to_numpy(), REFERENCE_LAT, REFERENCE_LON)
    inner = slice(2, -2)
    for got, col, sigma in ((east, "x", 0.02), (north, "y", 0.02), (ins["VelForward (m/s)"], "vx", 0.02), (-ins["VelLateral (m/s)"], "vy", 0.02)):
        err = (np.asarray(got) - np.interp(t, truth.t, truth[col]))[inner]
        assert np.abs(err).max() < 6 * sigma + 0.001 + 0.005 and np.sqrt(np.mean(err**2)) < 1.3 * sigma + 0.001, col
    gamma = convergence(ins["Latitude (deg)"].to_numpy(), ins["Longitude (deg)"].to_numpy(), REFERENCE_LAT, REFERENCE_LON)
    yaw = yaw_from_heading(np.deg2rad(ins["Heading (deg)"].to_numpy()), gamma)  # a true heading
    dyaw = np.angle(np.exp(1j * (yaw - np.interp(t, truth.t, truth.yaw))))[inner]
    assert np.abs(dyaw).max() < np.deg2rad(6 * 0.05 + 0.001) + 0.002
    rate = -np.deg2rad(ins["AngRateZ (deg/s)"].to_numpy()) - np.interp(t, truth.t, truth.yaw_rate)
    assert np.sqrt(np.mean(rate[inner] ** 2)) < np.deg2rad(0.05 * 1.3 + 0.001)
    assert ep["ins_export"]["rows"] == len(ins)


def test_truth_is_on_the_can_clock(runs) -> None:
    d, m = runs["trc"]
    ep = m["episodes"][0]
    truth = pd.read_parquet(d / ep["truth"])
    assert truth.t.iloc[0] == pytest.approx(ep["t_start"], abs=1e-9)
    assert np.allclose(np.diff(truth.t), DT) and len(truth) == round(ep["duration_s"] / DT) + 1


def test_production_is_deterministic_and_the_pool_changes_no_byte(runs, tmp_path: Path) -> None:
    d, _ = runs["blf"]
    run_synth(SynthConfig(**{**SMALL, "workers": 2}, format="blf"), tmp_path)
    files = sorted(p.relative_to(d) for p in d.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    for rel in files:
        assert (d / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel
    assert {p.name for p in d.iterdir()} == {"logs", "truth", "recording.json", "manifest.json", "suv_production.dbc", "suv_production_profile.yaml"}
    assert sorted(p.name for p in (d / "logs" / "suv_000").iterdir()) == ["suv_000.blf", "suv_000_ins.csv"]


def test_production_profile_names_the_dbc_and_the_car() -> None:
    profile = yaml.safe_load(PRODUCTION_PROFILE_PATH.read_text())
    for ch in profile["channels"].values():
        for ref in ch.get("signals", []):
            msg, sig = ref.split(".")
            assert sig in {s.name for s in DB.get_message_by_name(msg).signals}, ref
    for name, rule in profile["messages"].items():
        sigs = {s.name for s in DB.get_message_by_name(name).signals}
        assert rule["checksum"]["signal"] in sigs and rule["counter"]["signal"] in sigs
        assert rule["checksum"]["algorithm"] == {"crc": "crc8_sae_j1850", "add": "additive_id_len"}[CHECKED[name]]
    p = VehicleParams()
    for car in (profile["vehicle"], yaml.safe_load(PROFILE_PATH.read_text())["vehicle"]):  # production and clean
        for key in ("mass", "lf", "lr", "iz", "h_cg", "track", "steering_ratio"):
            assert car[key] == getattr(p, key), key
        assert car["steer_range"] == pytest.approx([-p.max_steering_wheel, p.max_steering_wheel])
        assert car["longitudinal_range"] == [-1.0, 1.0]
    assert profile["buses"] == {"powertrain": [0, "can0"], "radar": [1, "can1"]} and profile["default_bus"] == "powertrain"


# The clean recording is byte-identical to what it was before the production one existed (python-can 4.6.1),
# but for INS_Position and INS_Heading since positions are projected by pyproj and headings are true (issue 20).
# Regenerate after a deliberate change: run_synth(SynthConfig(seed=5, episodes=1, duration_s=4.0, format=F,
# workers=1, recording="clean"), d) and print hashlib.sha256 of each file.
CLEAN_SHA256 = {
    "blf": ("905885eb743d188f89fbf4bcc98ed11fd069a0fb314a4ce39b49ff11d651bd9c", "640fd8ea8297e90bcd5a694cfcb21e4143b3248dc52f70b15ffb21d1185b3979"),
    "asc": ("8d33625d7d4499f3e642952e332f2b245ba438e3cadfd14a9134bc3136fb41c6", "b538fca679efcacb6e1d70f25c2d0769ae143db1e90cde5af9f14632f82bb76d"),
    "log": ("76d07b95f4d015e655e11224ea224f54d6bbb53ddb6bb0da7d709ced6756b428", "22631ff0f4e1721d526b33f9f41136cab0d85b4bd569b020ad71f2ea372c1280"),
    "trc": ("39678bfe1c6228319ca3b008648a4a56da0593dff301b8e5a58dfecfd8b8c939", "1fe254fe6901f80065b400178c1ecf6ce59d9729f0dd9809c8583fa52aa38d7e"),
}


@pytest.mark.parametrize("fmt", FORMATS)
def test_clean_recording_is_unchanged(tmp_path: Path, fmt: Format) -> None:
    m = run_synth(SynthConfig(seed=5, episodes=1, duration_s=4.0, format=fmt, workers=1, recording="clean"), tmp_path)
    log_sha, recording_sha = CLEAN_SHA256[fmt]
    assert hashlib.sha256((tmp_path / f"logs/suv_000.{fmt}").read_bytes()).hexdigest() == log_sha
    # recording.json holds, byte for byte, what manifest.json held before the folder was sealed by the layer
    assert hashlib.sha256((tmp_path / "recording.json").read_bytes()).hexdigest() == recording_sha
    assert json.loads((tmp_path / "recording.json").read_text()) == m and "recording" not in m["config"]


def test_a_production_run_replaces_a_clean_one(tmp_path: Path) -> None:
    run_synth(SynthConfig(seed=1, episodes=1, duration_s=2.0, format="log", workers=1, recording="clean"), tmp_path)
    run_synth(SynthConfig(seed=1, episodes=1, duration_s=2.0, format="log", workers=1, recording="production"), tmp_path)
    assert not (tmp_path / "suv.dbc").exists() and not (tmp_path / "logs" / "suv_000.log").exists()
    assert (tmp_path / "logs" / "suv_000" / "suv_000.log").is_file()


@pytest.mark.parametrize(
    "bad",
    [
        {"recording": "dirty"},
        {"ins_rate_hz": 33.0},
        {"ins_rate_hz": 0},
        {"ins_lever_arm": (1.0, 0.0, 0.5)},
        {"vy_estimator": "yes"},
        {"vx_scale_error": 0.5},
        {"yaw_rate_bias": -0.001},
    ],
)
def test_config_rejects(bad: dict) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        SynthConfig(**bad)


def test_cli_writes_a_production_recording(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pipeline.cli import app

    params = tmp_path / "params.yaml"
    params.write_text("synth:\n  seed: 1\n  episodes: 1\n  duration_s: 3\n  workers: 1\n  recording: clean\n")
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o"), "--format", "trc", "--recording", "production"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "o/logs/suv_000/suv_000.trc").is_file() and (tmp_path / "o/logs/suv_000/suv_000_ins.csv").is_file()
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o"), "--recording", "raw"])
    assert res.exit_code == 2 and "recording" in res.output


def test_production_profile_loads_and_checks_against_its_dbc() -> None:
    from pipeline.decode.plan import load_dbc
    from pipeline.profile.dbc import check_against_dbc
    from pipeline.profile.load import load_profile

    profile = load_profile(PRODUCTION_PROFILE_PATH)
    check_against_dbc(profile, load_dbc(PRODUCTION_DBC_PATH))
    assert {"buses", "checksum", "counter", "several_sources", "clock_offset"} <= profile.features()
    ins = profile.sources["ins"]
    assert ins.align_channel is not None
    assert ins.kind == "table" and ins.clock_offset is None and ins.align_channel.inputs == ("ESC_Dynamics.YawRate",)
    assert profile.buses == {"powertrain": (0, "can0"), "radar": (1, "can1")} and profile.bus_of("ESC_Dynamics") == "powertrain"
    assert profile.channels["x"].source == "ins" and profile.channels["steer"].transform == "sum"
