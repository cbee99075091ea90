"""Oracle on the production recording: synthetic SUV -> two buses with colliding IDs, tx frames, extended twins,
checksums and counters with counted faults, a boot clock, and the INS as a CSV on its own clock, in every format
(and a BLF with a relative start) -> ingest recovers the simulator's truth.

Oracles: the simulator's truth (bounds from the sensor models: noise sigma, quantisation,
timestamp jitter, linear interpolation, and what the estimated INS clock offset moves the
INS channels: |estimated - true offset| x the channel's largest rate); the manifest's
rejects per message x reason and its INS clock offset; and frame for frame, python-can's
own reader + cantools + the manifest's list of injected faults (which frame of which
message on which bus was corrupted) for which frames are accepted and what they decode to.
(Drafted by h/synth against this API; finished by h/drive.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, cast

import can
import cantools
import numpy as np
import pandas as pd
import pytest

from pipeline.decode.messages import decode_frames
from pipeline.decode.screening import screen_frames
from pipeline.ingest.sources import plan_of, profile_of
from pipeline.ingest.stage import IngestConfig, run_ingest
from pipeline.readers import read_can_log
from pipeline.synth.sensor_errors import SWITCHED_OFF
from pipeline.synth.stage import SynthConfig, run_synth

DEG = np.pi / 180
FORMATS: tuple[Literal["blf", "asc", "log", "trc"], ...] = ("blf", "asc", "log", "trc")
OFFSET_TOL_S = 0.002  # the estimated INS clock offset (measured 0.0-1.5 ms on 40-120 s drives: benchmarks/clock_offset.py)
INS = ("x", "y", "yaw", "vx", "vy")  # channels from the INS export (50 Hz, no timestamp jitter)
# channel: (noise sigma in SI, quantisation step in SI)
SENSOR = {
    "x": (0.02, 0.0002),  # 2 cm; latitude/longitude written with 1e-9 deg
    "y": (0.02, 0.0002),
    "yaw": (0.05 * DEG, 0.001 * DEG),
    "vx": (0.02, 0.001),
    "vy": (0.02, 0.001),
    "yaw_rate": (0.1 * DEG, 0.01 * DEG),
    "steer": (0.1 * DEG, 0.1 * DEG),  # 1.5 deg coarse + 0.1 deg fraction
    "pedal": (0.2 / 100.0, 0.001),
}
# python-can's channel of each bus, per format (BLF/ASC 0-based, candump the interface, TRC 1-based)
BUS_CHANNEL = {"blf": (0, 1), "asc": (0, 1), "log": ("can0", "can1"), "trc": (1, 2)}
USED = ("SAS_Status", "ESC_Dynamics", "Pedal_Status", "Brake_Status")  # the messages the profile's channels read


def _relative_blf(src, dst) -> None:
    """The same frames written by python-can's BLFWriter as is: it stores no start before 1990, so the boot
    clock reads back relative (first frame at 0)."""
    with can.BLFWriter(str(dst)) as w:
        for m in can.LogReader(str(src)):
            w.on_message_received(m)


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    out: dict[str, tuple[Path, dict, dict]] = {}
    for fmt in FORMATS:
        d = tmp_path_factory.mktemp(f"prod_{fmt}")
        # the sensors that disagree switched off: the truth within the noise (tests/ingest/test_synth_sensor_errors.py has them on)
        cfg = SynthConfig(seed=5, episodes=1, duration_s=40.0, format=fmt, workers=1, recording="production", **SWITCHED_OFF)
        manifest = run_synth(cfg, d)
        report = run_ingest([d / "logs"], d / "suv_production.dbc", d / "suv_production_profile.yaml", d / "out", IngestConfig(workers=1))
        out[fmt] = (d, manifest, report)
        if fmt == "blf":
            d2 = tmp_path_factory.mktemp("prod_blf_relative")
            ep = manifest["episodes"][0]
            (d2 / "logs" / ep["name"]).mkdir(parents=True)
            _relative_blf(d / ep["log"], d2 / ep["log"])
            (d2 / ep["ins"]).write_bytes((d / ep["ins"]).read_bytes())
            rel = run_ingest([d2 / "logs"], d / "suv_production.dbc", d / "suv_production_profile.yaml", d2 / "out", IngestConfig(workers=1))
            out["blf_relative"] = (d2, manifest, rel)
    return out


def _rep(report: dict) -> dict:
    (r,) = report["logs"]
    return r


@pytest.mark.parametrize("fmt", FORMATS)
def test_ingest_recovers_truth_on_the_production_recording(ingested, fmt):
    d, manifest, report = ingested[fmt]
    ep = manifest["episodes"][0]
    rep = _rep(report)
    assert rep["drive"] == ep["name"] and rep["read"]["time_base"] == "boot_clock" and rep["sources"]["can"]["time_base"] == "boot_clock"
    df = pd.read_parquet(rep["output"])
    truth = pd.read_parquet(d / ep["truth"])
    j = df.assign(k=np.round(df["t"] / 0.02).astype(int)).merge(
        truth.assign(k=np.round(truth["t"] / 0.02).astype(int)), on="k", suffixes=("", "_true")
    )
    # the rows: the CAN clock's grid where the INS export (shorter than the log) has samples on both sides
    ins = ep["ins_export"]
    inside = truth[(truth.t > ins["t_first_can"] + 0.02) & (truth.t < ins["t_last_can"] - 0.02)]
    # a fault costs one frame: a 50 Hz message then has a hole longer than its max_age, which ends a segment
    assert len(j) == len(df) and len(j) >= len(inside) - 3 * len(ep["faults"]) and rep["gaps"] == 0
    assert 1 <= rep["segments"] <= 1 + len(ep["faults"])
    clock = rep["sources"]["ins"]
    offset_err = abs(clock["offset_s"] - ep["ins_clock_offset_s"])
    assert clock["method"] == "estimated" and offset_err < OFFSET_TOL_S, clock
    assert clock["time_base"] == "absolute" and clock["rows"] == clock["rows_kept"] == ins["rows"]
    for ch, (sigma, quant) in SENSOR.items():
        err = (j[ch] - j[ch + "_true"]).to_numpy()
        if ch == "yaw":
            err = np.angle(np.exp(1j * err))
        f = j[ch + "_true"].to_numpy()
        rate = np.abs(np.diff(f)).max() / 0.02
        # timestamps: CAN frames carry up to 0.5 ms of jitter, the INS rows none but the offset's error; linear
        # interpolation of samples at most 20 ms apart errs by at most the truth's 2nd difference / 8
        shift = offset_err if ch in INS else 0.5e-3
        interp = rate * shift + np.abs(np.diff(f, 2)).max() / 8
        assert np.abs(err).max() < 6 * sigma + quant + interp, (fmt, ch, np.abs(err).max(), 6 * sigma + quant + interp)
        assert np.sqrt(np.mean(err**2)) < 1.2 * sigma + quant + rate * offset_err * (ch in INS), (fmt, ch, np.sqrt(np.mean(err**2)))


@pytest.mark.parametrize("fmt", [*FORMATS, "blf_relative"])
def test_rejects_per_message_and_reason_are_the_manifests(ingested, fmt):
    _, manifest, report = ingested[fmt]
    ep = manifest["episodes"][0]
    rep = _rep(report)
    got = {k: {r: n for r, n in v.items() if n} for k, v in rep["rejected_by_message"].items()}
    assert got == ep["rejects"]
    assert rep["frames_read"] == ep["frames_total"]
    assert rep["frames_read"] == rep["frames_decoded"] + sum(rep["rejected"].values())


def test_every_format_and_a_relative_start_give_the_same_rows(ingested):
    ep = ingested["blf"][1]["episodes"][0]
    frames = {fmt: pd.read_parquet(_rep(rep)["output"]) for fmt, (_, _, rep) in ingested.items()}
    rel = _rep(ingested["blf_relative"][2])
    assert rel["read"]["time_base"] == "relative"
    base = frames["blf"]
    for fmt, df in frames.items():
        shift = ep["t_start"] if fmt == "blf_relative" else 0.0  # the relative clock counts from the first frame
        assert len(df) == len(base), fmt
        np.testing.assert_allclose(df["t"] + shift, base["t"], atol=1e-6)
        assert (df["segment"] == base["segment"]).all()
        np.testing.assert_allclose(df[["yaw_rate", "steer", "pedal"]], base[["yaw_rate", "steer", "pedal"]], atol=1e-4, err_msg=fmt)
        # the INS channels move with the offset each format's estimate found (the same frames: the same estimate)
        np.testing.assert_allclose(df[["x", "y", "vx", "vy"]], base[["x", "y", "vx", "vy"]], atol=2e-3, err_msg=fmt)
        np.testing.assert_allclose(np.angle(np.exp(1j * (df["yaw"] - base["yaw"]))), 0.0, atol=2e-4, err_msg=fmt)
    # the relative start: the same INS offset up to the boot time of the first frame
    off = {f: _rep(r)["sources"]["ins"]["offset_s"] for f, (_, _, r) in ingested.items()}
    assert abs(off["blf_relative"] + ep["t_start"] - off["blf"]) < 1e-3


@pytest.mark.parametrize("fmt", FORMATS)
def test_decoding_frame_for_frame_against_python_can_cantools_and_the_fault_list(ingested, fmt):
    """Which frames of the profile's messages count and what they decode to, from python-can's reader, the DBC
    through cantools (matched on ID and extended flag), the bus and direction of each frame, and the faults the
    simulator injected; against ingest's screening and decoding of the same file."""
    d, manifest, _ = ingested[fmt]
    ep = manifest["episodes"][0]
    db = cantools.database.load_file(str(d / "suv_production.dbc"))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    by_key = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
    powertrain = BUS_CHANNEL[fmt][0]
    faults = {m: np.array([f["t"] for f in ep["faults"] if f["message"] == m and f["bus"] == "powertrain"]) for m in USED}
    expect: dict[str, list[tuple[float, dict]]] = {m: [] for m in USED}
    candidates = {m: 0 for m in USED}
    msgs = list(can.LogReader(str(d / ep["log"])))
    # python-can's ASC and TRC readers count from the first frame; the manifest gives its boot time
    shift = ep["t_start"] - msgs[0].timestamp
    for msg in msgs:
        dm = by_key.get((msg.arbitration_id, msg.is_extended_id))
        if dm is None or dm.name not in USED or msg.channel != powertrain or not msg.is_rx:
            continue
        candidates[dm.name] += 1
        t = msg.timestamp + shift
        if len(faults[dm.name]) and np.abs(faults[dm.name] - t).min() < 1e-4:
            continue  # the corrupted frame (a flipped bit) or the first after a missed cycle (a counter skip)
        expect[dm.name].append((t, cast(dict, dm.decode(bytes(msg.data), decode_choices=False))))
    prof = d / "suv_production_profile.yaml"
    plan = plan_of(d / "suv_production.dbc", prof)
    frames, _ = read_can_log(d / ep["log"], time_zone=profile_of(prof).time_zone_name)
    scr = screen_frames(frames, plan, 1.0)
    got = decode_frames(frames, plan, scr.accepted, scr.code)
    for name in USED:
        ms = got[name]
        exp_t = np.array([t for t, _ in expect[name]])
        assert candidates[name] - len(exp_t) == len(faults[name]) > 0, name  # every fault matched one frame
        assert len(ms.t) == len(exp_t), (name, len(ms.t), len(exp_t))
        np.testing.assert_allclose(ms.t, exp_t, rtol=0, atol=1e-6)
        for sig, v in ms.signals.items():
            want = np.array([vals[sig] for _, vals in expect[name]], np.float64)
            np.testing.assert_allclose(v, want, rtol=1e-12, atol=1e-9, err_msg=f"{fmt} {name}.{sig}")
