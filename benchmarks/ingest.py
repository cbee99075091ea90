"""Ingest throughput against python-can + cantools, on the same log, in the same run.

Prints frames/s of
  1. python-can LogReader alone (iterating the file),
  2. LogReader + cantools decode_message per frame (the usual loop),
  3. our ingest end to end (read, screen, vectorised decode, resample, Parquet),
and, separately, decoding alone: decode_message per frame vs our screen + decode
on the same frames already in memory (the issue's >= 20x target is on this).

Usage: python benchmarks/ingest.py [--log PATH --dbc PATH --profile PATH] [--frames 200000]
Without --log it writes a BLF of --frames frames from the test fixture DBC.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import can
import cantools
import numpy as np

from pipeline.decode import compile_plan, decode_frames, load_dbc, screen_frames
from pipeline.ingest import ingest_log
from pipeline.profile import load_profile
from pipeline.readers.frames import from_messages

ROOT = Path(__file__).resolve().parents[1]
FIX = ROOT / "tests" / "fixtures" / "ingest"


def make_log(path: Path, dbc: Path, n_frames: int, seed: int = 0) -> Path:
    """A BLF of smooth signals at 100 Hz per message: all 7 messages the fixture profile uses."""
    db = cantools.database.load_file(str(dbc))
    names = ["INS_Position", "INS_Heading", "INS_Velocity", "ESC_Dynamics", "SAS_Status", "Pedal_Status", "Brake_Status"]
    msgs = [db.get_message_by_name(n) for n in names]
    rng = np.random.default_rng(seed)
    t0 = 1_700_000_000.0
    with can.Logger(str(path)) as w:
        for k in range(n_frames // len(names) + 1):
            t = t0 + 0.01 * k
            s = np.sin(0.1 * k * 0.01)
            vals = {
                "INS_Position": {"Latitude": 48.1 + 1e-4 * s, "Longitude": 11.5 + 1e-4 * np.cos(0.1 * k * 0.01)},
                "INS_Heading": {"Heading": (k * 0.05) % 360, "Pitch": 0.0},
                "INS_Velocity": {"VelForward": 10 + s, "VelLateral": 0.1 * s, "VelDown": 0.0},
                "ESC_Dynamics": {"YawRate": 5 * s, "LatAccel": 0.1, "ESC_Counter": k % 16, "WheelSpeedFL": 36.0},
                "SAS_Status": {"SteeringWheelAngle": 30 * s, "SteeringRate": 1},
                "Pedal_Status": {"Throttle": 50 + 20 * s, "Gear": 3},
                "Brake_Status": {"BrakePressure": 5 + 2 * s, "BrakeSwitch": 0},
            }
            for j, m in enumerate(msgs):
                ts = t + 0.001 * j + float(rng.uniform(-2e-4, 2e-4))
                w.on_message_received(can.Message(timestamp=ts, arbitration_id=m.frame_id, data=m.encode(vals[m.name]), is_extended_id=False))
    return path


def rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("inf")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path)
    ap.add_argument("--dbc", type=Path, default=FIX / "car.dbc")
    ap.add_argument("--profile", type=Path, default=FIX / "profile.yaml")
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=2, help="best of N for each timing")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="ddk-bench-"))
    log = args.log or make_log(tmp / "bench.blf", args.dbc, args.frames)
    db = load_dbc(args.dbc)
    profile = load_profile(args.profile)

    def best(fn):
        out, times = None, []
        for _ in range(args.repeat):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        return out, min(times)

    def read_only():
        n = 0
        for _ in can.LogReader(str(log)):
            n += 1
        return n

    def read_decode():
        n = 0
        for m in can.LogReader(str(log)):
            try:
                db.decode_message(m.arbitration_id, m.data, decode_choices=False)
            except (KeyError, cantools.database.DecodeError):
                pass
            n += 1
        return n

    n, t_read = best(read_only)
    _, t_read_dec = best(read_decode)
    rep, t_ingest = best(lambda: ingest_log(log, args.dbc, args.profile, tmp / "out"))
    assert rep.frames_read == n

    msgs = list(can.LogReader(str(log)))
    plan = compile_plan(db, profile.can_signals())  # the signals ingest needs
    plan_all = compile_plan(db)  # every signal, as decode_message does

    def per_frame():
        for m in msgs:
            db.decode_message(m.arbitration_id, m.data, decode_choices=False)

    _, t_pf = best(per_frame)
    frames = from_messages(msgs)
    _, t_vec = best(lambda: decode_frames(frames, plan, screen_frames(frames, plan, 1.0).accepted))
    _, t_vec_all = best(lambda: decode_frames(frames, plan_all, screen_frames(frames, plan_all, 1.0).accepted))
    _, t_collect = best(lambda: from_messages(msgs))

    print(f"log: {log} ({n} frames, {Path(log).suffix})")
    print(f"{'pipeline':58s} {'frames/s':>12s}  {'vs 2':>7s}")
    rows = [
        ("1 python-can LogReader alone", rate(n, t_read)),
        ("2 LogReader + cantools decode_message per frame", rate(n, t_read_dec)),
        ("3 ddk ingest end to end (read+screen+decode+resample+parquet)", rate(n, t_ingest)),
    ]
    base = rate(n, t_read_dec)
    for name, r in rows:
        print(f"{name:58s} {r:12,.0f}  {r / base:6.2f}x")
    print()
    print("decoding only, frames already in memory:")
    base = rate(n, t_pf)
    for name, r in [
        ("cantools decode_message per frame (all signals)", rate(n, t_pf)),
        ("ddk screen + vectorised decode (all signals)", rate(n, t_vec_all)),
        ("ddk screen + vectorised decode (profile's signals)", rate(n, t_vec)),
        ("Message objects -> FrameBatch arrays (from_messages)", rate(n, t_collect)),
    ]:
        print(f"{name:58s} {r:12,.0f}  {r / base:6.2f}x")


if __name__ == "__main__":
    main()
