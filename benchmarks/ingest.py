"""Reading and ingest throughput against python-can (+ cantools), on the same logs, in the same run.

For each log (by default a generated BLF and the same frames as a candump .log) it prints frames/s of

  1  python-can LogReader alone (iterating the file)                      <- the baseline of every ratio
  2  LogReader + cantools decode_message per frame (the usual loop; frames outside the DBC skipped)
  3  the fast reader (pipeline.readers, numpy over the file's bytes)
  4  python-can's reader behind the same API (DDK_FAST_READERS=0: what ingest read with before)
  5  ddk ingest end to end (read, screen, decode, resample, Parquet)
  6  ddk ingest end to end with python-can's readers ("today's ingest", before the fast readers)

and the ratios 3/1 (goal >= 10) and 5/6 (goal >= 5, issue 14). Each figure is the best of --repeat runs,
the contenders alternating so that the shared machine's load hits them alike, in CPU seconds of this one
process (every contender runs in it, single-threaded; --wall for wall seconds).

With --production it also runs the production synthetic recording (two buses, tx frames, extended IDs,
counters/checksums, boot clock, the INS as a CSV on its own clock; pipeline.synth, synth.recording: production),
with --clean the clean one (one bus, every channel on CAN), and prints ingest end to end against python-can
LogReader + cantools decode_message of the profile's messages and against LogReader alone (goals >= 5x
production, >= 8x clean, issue 24), the CPU share of each step of one ingest (cProfile), and the CPU seconds a
fresh `ddk ingest` spends on imports before its first frame (not in the ratio: a map over drives pays it once
per worker).

Usage:
  python benchmarks/ingest.py [--frames 300000] [--repeat 5]
  python benchmarks/ingest.py --log PATH [--dbc PATH --profile PATH]     (any log python-can reads)
  python benchmarks/ingest.py --production [--clean] [--duration 120]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import cast

import can
import cantools
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.decode.plan import load_dbc  # noqa: E402
from pipeline.errors import PipelineError  # noqa: E402
from pipeline.ingest.stage import ingest_log  # noqa: E402
from pipeline.readers import read_can_log  # noqa: E402

FIX = ROOT / "tests" / "fixtures" / "ingest"
NAMES = ["INS_Position", "INS_Heading", "INS_Velocity", "ESC_Dynamics", "SAS_Status", "Pedal_Status", "Brake_Status"]


def signal_values(k: int) -> dict[str, dict[str, float]]:
    """The benchmark drive's signal values at 10 ms cycle k, per message (also used by benchmarks/memory.py)."""
    s = np.sin(0.001 * k)
    return {
        "INS_Position": {"Latitude": 48.1 + 1e-4 * s, "Longitude": 11.5 + 1e-4 * np.cos(0.001 * k)},
        "INS_Heading": {"Heading": (k * 0.05) % 360, "Pitch": 0.0},
        "INS_Velocity": {"VelForward": 10 + s, "VelLateral": 0.1 * s, "VelDown": 0.0},
        "ESC_Dynamics": {"YawRate": 5 * s, "LatAccel": 0.1, "ESC_Counter": k % 16, "WheelSpeedFL": 36.0},
        "SAS_Status": {"SteeringWheelAngle": 30 * s, "SteeringRate": 1},
        "Pedal_Status": {"Throttle": 50 + 20 * s, "Gear": 3},
        "Brake_Status": {"BrakePressure": 5 + 2 * s, "BrakeSwitch": 0},
    }


def make_messages(dbc: Path, n_frames: int, seed: int = 0) -> list[can.Message]:
    """Smooth signals at 100 Hz per message: all 7 messages the fixture profile uses, as python-can messages."""
    db = cast(cantools.database.can.Database, cantools.database.load_file(str(dbc)))  # a DBC, not a CDD
    msgs = [db.get_message_by_name(n) for n in NAMES]
    rng = np.random.default_rng(seed)
    t0 = 1_700_000_000.0
    out = []
    for k in range(n_frames // len(NAMES) + 1):
        t = t0 + 0.01 * k
        vals = signal_values(k)
        for j, m in enumerate(msgs):
            ts = t + 0.001 * j + float(rng.uniform(-2e-4, 2e-4))
            out.append(can.Message(timestamp=ts, arbitration_id=m.frame_id, data=m.encode(vals[m.name]), is_extended_id=False, channel=0))
    return out[:n_frames]


def write_log(path: Path, messages: list[can.Message]) -> Path:
    with can.Logger(str(path)) as w:
        for m in messages:
            w.on_message_received(m)
    return path


@contextmanager
def python_can_readers():
    """Ingest as it read before the fast readers (the readers' own switch)."""
    old = os.environ.get("DDK_FAST_READERS")
    os.environ["DDK_FAST_READERS"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("DDK_FAST_READERS", None)
        else:
            os.environ["DDK_FAST_READERS"] = old


CLOCK = time.process_time  # CPU seconds of this process (all contenders run in it, one thread each): the
# shared machine's load changes wall times by 2x from minute to minute, CPU time far less. --wall for wall time.


def best_of(contenders: dict[str, Callable[[], object]], repeat: int) -> tuple[dict[str, float], dict[str, object]]:
    """Best time of each contender over `repeat` rounds, the contenders taking turns within a round."""
    times: dict[str, list[float]] = {k: [] for k in contenders}
    results: dict[str, object] = {}
    for _ in range(repeat):
        for name, fn in contenders.items():
            t = CLOCK()
            results[name] = fn()
            times[name].append(CLOCK() - t)
    return {k: min(v) for k, v in times.items()}, results


def log_reader_count(log: Path) -> int:
    n = 0
    with can.LogReader(str(log)) as r:
        for _ in r:
            n += 1
    return n


def log_reader_decode(log: Path, db, only: set[tuple[int, bool]] | None = None) -> int:
    """The usual loop: decode_message per frame; frames outside the DBC (or outside `only`) skipped, not a KeyError."""
    n = 0
    with can.LogReader(str(log)) as r:
        for m in r:
            n += 1
            if only is not None and (m.arbitration_id, m.is_extended_id) not in only:
                continue
            try:
                db.decode_message(m.arbitration_id, m.data, decode_choices=False)
            except (KeyError, ValueError, cantools.database.DecodeError):
                pass
    return n


def bench_log(log: Path, dbc: Path, profile: Path, repeat: int, out: Path) -> list[tuple]:
    db = load_dbc(dbc)
    n = log_reader_count(log)
    contenders: dict[str, Callable[[], object]] = {
        "reader": lambda: len(read_can_log(log)[0]),
        "logreader": lambda: log_reader_count(log),
        "python-can path": lambda: len(read_can_log(log, fast=False)[0]),
        "decode": lambda: log_reader_decode(log, db),
    }

    def ingest(tag: str):
        try:
            return ingest_log(log, dbc, profile, out / tag)
        except PipelineError as exc:  # a log the profile does not fit: reading is still measured
            return exc

    def ingest_today():
        with python_can_readers():
            return ingest("today")

    contenders["ingest"] = lambda: ingest("now")
    contenders["ingest today"] = ingest_today
    t, res = best_of(contenders, repeat)
    assert res["reader"] == res["python-can path"] == n, (res["reader"], res["python-can path"], n)
    rate = {k: n / v for k, v in t.items()}
    rows = [
        ("1 python-can LogReader alone", rate["logreader"], 1.0),
        ("2 LogReader + cantools decode_message per frame", rate["decode"], rate["decode"] / rate["logreader"]),
        ("3 fast reader (pipeline.readers)", rate["reader"], rate["reader"] / rate["logreader"]),
        ("4 python-can reader behind the same API", rate["python-can path"], rate["python-can path"] / rate["logreader"]),
    ]
    failed = isinstance(res["ingest"], PipelineError)
    if failed:
        rows.append((f"5 ingest: {res['ingest']}", float("nan"), float("nan")))
    else:
        rows.append(("5 ddk ingest end to end", rate["ingest"], rate["ingest"] / rate["logreader"]))
        rows.append(("6 ddk ingest end to end, python-can readers (today's)", rate["ingest today"], rate["ingest today"] / rate["logreader"]))
        rows.append(("  ingest now / today's", float("nan"), rate["ingest"] / rate["ingest today"]))
    return [(log, n)] + rows


def print_table(block: list[tuple]) -> None:
    (log, n), rows = block[0], block[1:]
    print(f"\nlog: {log.name} ({n:,} frames, {log.stat().st_size / 1e6:.1f} MB)")
    print(f"  {'':60s} {'frames/s':>12s}  {'ratio':>8s}")
    for name, r, ratio in rows:
        fr = f"{r:12,.0f}" if np.isfinite(r) else f"{'':12s}"
        print(f"  {name:60s} {fr}  {ratio:7.2f}x")


def steps_of_ingest() -> dict[str, list[Callable]]:
    """The steps of ingest_drive, each the functions whose time (cumulative, every call) it is; the rest is `other`."""
    from pipeline.artifacts import ingested
    from pipeline.decode.messages import decode_frames
    from pipeline.decode.screening import FrameScreen, Screened
    from pipeline.grid.gridding import Gridder
    from pipeline.ingest import drive, sources
    from pipeline.readers import iter_can_log

    return {
        "read the CAN log (fast reader; every pass)": [iter_can_log],
        "screen frames (FrameScreen)": [FrameScreen.push, FrameScreen.finish],
        "count rejects per message/signal": [Screened.by_message, Screened.by_signal, Screened.counts],
        "decode signals (decode_frames)": [decode_frames],
        "grid (Gridder: resample, transforms)": [Gridder.push, Gridder.finish, Gridder.new_epoch],
        "table sources (read_tables: INS CSV + screening)": [sources.read_tables],
        "clock offset: cross-correlation (align_source)": [drive.align_source],
        # (LogWriter: the rows a row group at a time; trees before it wrote them with write_log)
        "write Parquet (artifacts.ingested)": [
            ingested.write_log,
            *[getattr(ingested.LogWriter, m) for m in ("write", "close") if hasattr(ingested, "LogWriter")],
        ],
    }


def step_shares(fn: Callable[[], object], steps: dict[str, list[Callable]]) -> tuple[float, dict[str, float]]:
    """CPU seconds of one call of fn and of each step in it (cProfile on the process clock; the steps do not nest)."""
    import cProfile
    import pstats

    prof = cProfile.Profile(time.process_time)
    prof.enable()
    fn()
    prof.disable()
    stats = cast(dict, pstats.Stats(prof).stats)  # type: ignore[attr-defined]  # (file, line, name) -> (cc, nc, tt, ct, callers)
    total = sum(v[2] for v in stats.values())
    out: dict[str, float] = {}
    for label, fns in steps.items():
        keys = {(f.__code__.co_filename, f.__code__.co_firstlineno, f.__code__.co_name) for f in fns}
        out[label] = sum(v[3] for k, v in stats.items() if k in keys)
    out["other (drive bookkeeping, first-pass loop, ...)"] = max(total - sum(out.values()), 0.0)
    return total, out


def import_seconds() -> float:
    """CPU seconds a fresh `ddk ingest` process spends importing what ingest runs, before its first frame (cantools
    included: a DBC's ingest loads it, and python-can with it, on reading the DBC)."""
    code = "import time; t = time.process_time(); import pipeline.cli.ingest, pipeline.ingest.stage, cantools; print(time.process_time() - t)"
    import subprocess

    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True)
    return float(res.stdout.strip().splitlines()[-1])


GOALS = {"production": 5.0, "clean": 8.0}  # ingest end to end / LogReader alone (issue 24)


def recording(kind: str, duration: float, repeat: int, tmp: Path) -> None:
    """The synthetic recording `kind` (production: two buses, tx frames, INS CSV with an estimated clock offset;
    clean: one bus, every signal on CAN): ingest end to end against python-can, and the share of each step."""
    from pipeline.synth.stage import SynthConfig, run_synth

    if "recording" not in {f.name for f in fields(SynthConfig)}:
        print(f"\n{kind} recording: not available in this tree (SynthConfig has no `recording`)")
        return
    d = tmp / kind
    run_synth(SynthConfig(seed=3, episodes=1, duration_s=duration, recording=kind, workers=1), d)  # type: ignore[arg-type]
    logs = sorted(p for p in (d / "logs").rglob("*") if p.suffix in (".blf", ".log", ".asc", ".trc"))
    log = logs[0]
    stem = "suv_production" if kind == "production" else "suv"
    dbc, profile = d / f"{stem}.dbc", d / f"{stem}_profile.yaml"
    from pipeline.ingest.stage import find_inputs, ingest_drive
    from pipeline.profile.load import load_profile

    db = load_dbc(dbc)
    prof = load_profile(profile)
    wanted = {(db.get_message_by_name(m).frame_id, db.get_message_by_name(m).is_extended_frame) for m in prof.can_signals()}
    (drive,) = find_inputs([d / "logs"], profile)  # production: the drive folder (the CAN log and the INS export, estimated clock offset)
    n = log_reader_count(log)

    def ingest():
        return ingest_drive(drive, dbc, profile, tmp / f"{kind}-out")

    t, res = best_of({"logreader": lambda: log_reader_count(log), "decode": lambda: log_reader_decode(log, db, wanted), "ingest": ingest}, repeat)
    rate = {k: n / v for k, v in t.items()}
    what = "CAN log + INS CSV, offset estimated" if kind == "production" else "CAN log"
    print(f"\n{kind} recording: {log.name} ({n:,} frames, {duration:.0f} s, {len(wanted)} profile messages)")
    print(f"  {'1 python-can LogReader alone':60s} {rate['logreader']:12,.0f}")
    print(f"  {'2 LogReader + cantools decode_message (profile messages)':60s} {rate['decode']:12,.0f}")
    print(f"  {f'3 ddk ingest end to end ({what})':60s} {rate['ingest']:12,.0f}")
    print(f"  ingest / (LogReader + cantools): {rate['ingest'] / rate['decode']:.2f}x")
    print(f"  ingest / LogReader alone:        {rate['ingest'] / rate['logreader']:.2f}x (goal >= {GOALS[kind]:g}, issue 24)")
    total, shares = step_shares(ingest, steps_of_ingest())
    print(f"  steps of one ingest ({total:.3f} s CPU under cProfile):")
    for label, sec in shares.items():
        print(f"    {label:58s} {sec:7.3f} s  {100 * sec / total:5.1f} %")
    print(f"  (not in the ratio) imports of a fresh `ddk ingest` before its first frame: {import_seconds():.2f} s CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path, help="benchmark this log instead of the generated ones")
    ap.add_argument("--dbc", type=Path, default=FIX / "car.dbc")
    ap.add_argument("--profile", type=Path, default=FIX / "profile.yaml")
    ap.add_argument("--frames", type=int, default=300_000, help="frames of the generated logs")
    # best of 5: on the shared 2-core machine a round of three left a contender 20-40 % slow in some runs (the
    # recordings' ingest takes 60 ms, a scheduler's slice of another job is as long)
    ap.add_argument("--repeat", type=int, default=5, help="best of N for each timing (every contender alike)")
    ap.add_argument("--production", action="store_true", help="also the production synthetic recording")
    ap.add_argument("--clean", action="store_true", help="also the clean synthetic recording")
    ap.add_argument("--duration", type=float, default=120.0, help="seconds of the production recording")
    ap.add_argument("--wall", action="store_true", help="time in wall seconds instead of CPU seconds")
    args = ap.parse_args()
    global CLOCK
    if args.wall:
        CLOCK = time.perf_counter
    tmp = Path(tempfile.mkdtemp(prefix="ddk-bench-"))
    try:
        if args.log:
            logs = [args.log]
        else:
            msgs = make_messages(args.dbc, args.frames)
            logs = [write_log(tmp / "bench.blf", msgs), write_log(tmp / "bench.log", msgs)]
        clock = "wall" if args.wall else "CPU"
        print(f"{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.1f}; {clock} time, best of {args.repeat}; ratios against row 1 of each log")
        for log in logs:
            print_table(bench_log(log, args.dbc, args.profile, args.repeat, tmp / "out"))
        if args.production:
            recording("production", args.duration, args.repeat, tmp)
        if args.clean:
            recording("clean", args.duration, args.repeat, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
