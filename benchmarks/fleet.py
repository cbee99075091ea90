"""Fleet-scale ingest: the same map over many logs on the local process pool and on a local Dask cluster.

Generates --logs small BLF logs (real files, python-can's writer; the fixture DBC's seven messages at 100 Hz,
each log its own drive: start time, seed, length), then runs `run_ingest` on them, unchanged but for
`ingest.executor` / `ingest.workers`:

  local 1 (in process), local 2 (process pool), dask 1, dask 2 (dask.distributed LocalCluster, one thread a worker)

and prints for each: wall time (Dask: with and without starting the cluster), logs/s and frames/s, the speed-up
against `local 1`, the peak resident memory of each worker process (sampled every 20 ms), and whether every
Parquet file and report.json equal those of `local 1` (they must: the map is pure and ordered).

Usage: python benchmarks/fleet.py [--logs 1000] [--seconds 3] [--repeat 1] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from ingest import make_messages, write_log  # noqa: E402  (benchmarks/ingest.py)

from pipeline.ingest import IngestConfig, make_executor, run_ingest  # noqa: E402

FIX = ROOT / "tests" / "fixtures" / "ingest"


def _write_one(args: tuple) -> int:
    path, seconds, seed = args
    msgs = make_messages(FIX / "car.dbc", int(700 * seconds), seed=seed)
    shift = 3600.0 * seed  # every log its own drive
    for m in msgs:
        m.timestamp += shift
    write_log(Path(path), msgs)
    return len(msgs)


def generate(folder: Path, n_logs: int, seconds: float, workers: int) -> int:
    folder.mkdir(parents=True, exist_ok=True)
    jobs = [(str(folder / f"drive_{i:04d}.blf"), seconds * (1 + (i % 3) / 2), i) for i in range(n_logs)]
    todo = [j for j in jobs if not Path(j[0]).exists()]
    if todo:
        with ProcessPoolExecutor(workers) as ex:
            list(ex.map(_write_one, todo, chunksize=16))
    return len(jobs)


class PeakRSS:
    """Peak RSS of this process and of every descendant process, sampled in a thread."""

    def __init__(self, period: float = 0.02) -> None:
        self.period = period
        self.peaks: dict[int, tuple[str, int]] = {}
        self._stop = threading.Event()
        self._me = psutil.Process()

    def _sample(self) -> None:
        while not self._stop.is_set():
            for p in [self._me, *self._me.children(recursive=True)]:
                try:
                    rss = p.memory_info().rss
                    name = " ".join(p.cmdline()[1:3])[-60:] if p.pid != self._me.pid else "main"
                except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                    continue
                old = self.peaks.get(p.pid, (name, 0))
                self.peaks[p.pid] = (old[0], max(old[1], rss))
            self._stop.wait(self.period)

    def __enter__(self) -> PeakRSS:
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def workers(self, kind: str) -> list[int]:
        """Peak RSS [bytes] of the processes that ran ingest_log."""
        if kind == "local-1":
            return [self.peaks[self._me.pid][1]]
        if kind.startswith("local"):
            return [rss for pid, (name, rss) in self.peaks.items() if pid != self._me.pid]
        # dask: the worker processes (the nannies, also children, hold no data and are far smaller)
        return [rss for pid, (name, rss) in self.peaks.items() if pid != self._me.pid and "nanny" not in name.lower()]


def outputs(out: Path) -> tuple[dict, dict[str, pd.DataFrame]]:
    report = json.loads((out / "report.json").read_text())
    for r in report["logs"]:
        r.pop("output", None)
    frames = {p.name: pd.read_parquet(p) for p in sorted(out.glob("*.parquet"))}
    return report, frames


def differences(a: tuple[dict, dict], b: tuple[dict, dict]) -> list[str]:
    out = []
    if a[0] != b[0]:
        out.append("report.json differs")
    if set(a[1]) != set(b[1]):
        out.append(f"different files: {sorted(set(a[1]) ^ set(b[1]))[:3]}")
    for name in sorted(set(a[1]) & set(b[1])):
        if not a[1][name].equals(b[1][name]):
            out.append(f"{name} differs")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=3.0, help="length of the shortest generated log [s] (others 1.5x, 2x)")
    ap.add_argument("--keep", type=Path, help="generate the logs here and keep them (reused when present)")
    ap.add_argument("--runs", default="local:1,local:2,dask:1,dask:2")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="ddk-fleet-"))
    logs_dir = args.keep or tmp / "logs"
    try:
        t = time.perf_counter()
        n = generate(logs_dir, args.logs, args.seconds, workers=2)
        logs = sorted(logs_dir.glob("*.blf"))[:n]
        size = sum(p.stat().st_size for p in logs)
        print(
            f"{len(logs)} BLF logs, {size / 1e6:.1f} MB, generated/found in {time.perf_counter() - t:.0f} s; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}"
        )
        rows, base, base_out = [], None, None
        for spec in args.runs.split(","):
            kind, w = spec.split(":")
            cfg = IngestConfig(logs=str(logs_dir), dbc=str(FIX / "car.dbc"), profile=str(FIX / "profile.yaml"), workers=int(w), executor=kind)
            out = tmp / f"out-{kind}-{w}"
            with PeakRSS() as mem:
                t0 = time.perf_counter()
                ex = make_executor(cfg)  # None for local 1: in process
                t1 = time.perf_counter()
                try:
                    rep = run_ingest(logs, cfg.dbc, cfg.profile, out, cfg, executor=ex)
                finally:
                    t2 = time.perf_counter()
                    if ex is not None:
                        ex.shutdown(wait=True)
            frames = rep["total"]["frames_read"]
            tag = f"{kind}-{w}"
            res = outputs(out)
            if base is None:
                base, base_out = t2 - t1, res
            diff = differences(base_out, res)
            peaks = mem.workers(tag)
            rows.append((tag, t2 - t0, t2 - t1, len(logs) / (t2 - t1), frames / (t2 - t1), base / (t2 - t1), peaks, diff))
            shutil.rmtree(out, ignore_errors=True)  # compared (the first run's outputs are held in memory)
        print(
            f"\n{'executor':10s} {'wall s':>8s} {'map s':>8s} {'logs/s':>8s} {'frames/s':>11s} {'speed-up':>9s}  {'peak RSS per worker [MB]':28s} result vs local-1"
        )
        for tag, wall, mapped, lps, fps, up, peaks, diff in rows:
            mb = ", ".join(f"{p / 2**20:.0f}" for p in sorted(peaks)) or "-"
            print(
                f"{tag:10s} {wall:8.1f} {mapped:8.1f} {lps:8.1f} {fps:11,.0f} {up:8.2f}x  {mb:28s} {'identical' if not diff else '; '.join(diff[:3])}"
            )
        print("\nwall: from creating the executor (Dask: starting the local cluster) to the last result; map: the map alone.")
        print(f"frames per run: {frames:,}; peak RSS of local-1 is the main process (it ran every log).")
        if np.any([r[7] for r in rows]):
            sys.exit(1)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
