"""Streaming replay vs batch ingest on the same CAN log, in one run.

Prints frames per second of the as-fast-as-possible replay (virtual bus, streaming
decode + resample + scoring) and of batch ingest of the same log (ingest_log),
their ratio, and the streaming per-step latency percentiles.

    python benchmarks/replay.py [--duration 60] [--log path/to/log --dbc ... --profile ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "pipeline"))

from ddk.baselines.constant import ConstantVelocity  # noqa: E402
from pipeline.decode import compile_plan, load_dbc  # noqa: E402
from pipeline.ingest import ingest_log  # noqa: E402
from pipeline.profile import load_profile  # noqa: E402
from pipeline.replay import ReplayConfig, run_replay  # noqa: E402
from pipeline.stream import StreamEvaluator, WindowScorer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of generated drive (without --log)")
    ap.add_argument("--log", type=Path)
    ap.add_argument("--dbc", type=Path)
    ap.add_argument("--profile", type=Path)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if a.log is None:
            from _can_logs import write_files, write_log

            a.dbc, a.profile = write_files(tmp)
            a.log = write_log(tmp / "bench.log", duration_s=a.duration, seed=0)
        t = time.perf_counter()
        rep = ingest_log(a.log, a.dbc, a.profile, tmp / "ingested")
        t_batch = time.perf_counter() - t

        profile = load_profile(a.profile)
        plan = compile_plan(load_dbc(a.dbc), profile.can_signals())
        ev = StreamEvaluator(profile, plan, {"cv": WindowScorer(ConstantVelocity(), (100, 200, 500), 2, None, 250, 4)})
        run = run_replay(a.log, ev, ReplayConfig(speed=0.0))
    lat = ev.latency.summary_ms()
    fps_batch = rep.frames_read / t_batch
    fps_stream = run.frames_received / run.wall_s
    log_s = rep.rows * 0.02
    print(f"log: {a.log.name}, {rep.frames_read} frames, ~{log_s:.0f} s of grid rows")
    print(f"batch ingest   : {t_batch:8.3f} s  {fps_batch:10.0f} frames/s")
    print(f"stream replay  : {run.wall_s:8.3f} s  {fps_stream:10.0f} frames/s  ({log_s / run.wall_s:.1f}x real time), dropped {run.dropped or 0}")
    print(f"ratio stream/batch throughput: {fps_stream / fps_batch:.3f}")
    print(f"per-step latency [ms] over {lat['steps']} steps: p50 {lat['p50']:.3f}  p99 {lat['p99']:.3f}  max {lat['max']:.3f}  (budget 20 ms)")


if __name__ == "__main__":
    main()
