"""Streaming replay vs batch ingest on the same CAN log, in one run.

Prints, for the same log:
  1. batch ingest (`ingest_log`: read, screen, decode, resample, Parquet);
  2. streaming evaluation fed directly (the log read, its frames as python-can messages
     handed to `StreamEvaluator` in one call: the stream's own cost, no bus);
  3. streaming replay as fast as possible over python-can's virtual bus (`run_replay`:
     read, send, receive, stream, score);
each as frames/s and processing time per 20 ms grid step (wall time / grid steps; for
the streams also the percentiles of chunk time / steps in the chunk), with the ratio
stream/batch (the streams also score the windows: with the default constant-velocity
model that costs next to nothing; --model adds real ones). With --realtime-s N it also replays the first N s at real time and prints
the per-step latency (meaningful only there: as fast as possible, frames queue by design).

    python benchmarks/replay.py [--duration 60] [--log path/to/log --dbc ... --profile ...]
        [--model models/physics] [--realtime-s 5]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "pipeline"))

from ddk.baselines.constant import ConstantVelocity  # noqa: E402
from pipeline.channels import DT  # noqa: E402
from pipeline.decode.plan import compile_plan, load_dbc  # noqa: E402
from pipeline.ingest.stage import ingest_log  # noqa: E402
from pipeline.profile.load import load_profile  # noqa: E402
from pipeline.readers.registry import read_can_log  # noqa: E402
from pipeline.replay import ReplayConfig, messages_from_batch, run_replay  # noqa: E402
from pipeline.replay.stream import StreamEvaluator, WindowScorer  # noqa: E402

HORIZONS = (100, 200, 500)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of generated drive (without --log)")
    ap.add_argument("--log", type=Path)
    ap.add_argument("--dbc", type=Path)
    ap.add_argument("--profile", type=Path)
    ap.add_argument("--model", type=Path, action="append", default=[], help="model directory to score (default: constant velocity)")
    ap.add_argument("--realtime-s", type=float, default=0.0, help="also replay this many seconds at real time (latency)")
    a = ap.parse_args()
    if a.model:
        from ddk.registry import load_model

        models = {d.name: load_model(d) for d in a.model}
    else:
        models = {"cv": ConstantVelocity()}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if a.log is None:
            from _can_logs import write_files, write_log

            a.dbc, a.profile = write_files(tmp)
            a.log = write_log(tmp / "bench.log", duration_s=a.duration, seed=0)
        t = time.perf_counter()
        rep = ingest_log(a.log, a.dbc, a.profile, tmp / "ingested")
        t_batch = time.perf_counter() - t

        profile = load_profile(a.profile)
        plan = compile_plan(load_dbc(a.dbc), profile.can_signals())
        n_controls = len(profile.output_channels) - 6

        def evaluator() -> StreamEvaluator:
            return StreamEvaluator(profile, plan, {n: WindowScorer(m, HORIZONS, n_controls) for n, m in models.items()})

        direct = evaluator()
        t = time.perf_counter()  # read + python-can messages + stream: ingest's read + decode + resample, streamed
        direct.feed_batch(list(messages_from_batch(read_can_log(a.log)[0])))
        direct.finish()
        t_direct = time.perf_counter() - t

        ev = evaluator()
        run = run_replay(a.log, ev, ReplayConfig(speed=0.0))

        rt = None
        if a.realtime_s > 0:
            rt = evaluator()
            stop = threading.Event()
            timer = threading.Timer(a.realtime_s, stop.set)
            timer.start()
            run_rt = run_replay(a.log, rt, ReplayConfig(speed=1.0), stop=stop)
            timer.cancel()

    steps = direct.grid.grid_points  # 20 ms grid steps of the log (batch and stream have the same)
    assert ev.grid.grid_points == steps and direct.rows == ev.rows == rep.rows, "stream and batch grids differ"
    n = rep.frames_read

    def line(name: str, wall: float, frames: int, st: dict | None) -> None:
        pct = f"   chunk/steps p50 {st['p50']:.4f}  p99 {st['p99']:.4f} ms ({st['steps']} steps in {st['chunks']} chunks)" if st else ""
        print(f"{name:<32}: {wall:8.3f} s  {frames / wall:10.0f} frames/s  {wall / steps * 1e3:8.4f} ms/step{pct}")

    print(f"log: {a.log.name}, {n} frames, {steps} grid steps ({steps * DT:.0f} s), {rep.rows} rows; models: {', '.join(models)}")
    line("batch ingest", t_batch, n, None)
    line("stream, fed directly (no bus)", t_direct, n, direct.latency.step_time_ms())
    line("stream replay, virtual bus, asap", run.wall_s, run.frames_received, ev.latency.step_time_ms())
    print(
        f"ratio stream/batch frames/s: fed directly {t_batch / t_direct:.3f}, over the bus {t_batch / run.wall_s:.3f}"
        f"  (bus replay {steps * DT / run.wall_s:.1f}x real time; dropped {run.dropped or 0}; "
        f"largest receive batch {run.largest_batch} frames)"
    )
    if rt is not None:
        lat = rt.latency.latency_ms()
        print(
            f"real time, first {a.realtime_s:g} s: per-step latency p50 {lat['p50']:.3f}  p99 {lat['p99']:.3f}  "
            f"max {lat['max']:.3f} ms over {lat['steps']} steps (budget 20 ms); "
            f"{lat['merged_chunks']} chunk(s) held > 1 step; frames {run_rt.frames_received}"
        )


if __name__ == "__main__":
    main()
