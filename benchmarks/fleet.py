"""Fleet-scale ingest: the same map over many logs on the local process pool and on Dask clusters.

Generates --logs small BLF logs (real files, python-can's writer; the fixture DBC's seven messages at 100 Hz,
each log its own drive: start time, seed, length), then runs `run_ingest` on them, unchanged but for
`ingest.executor` / `ingest.workers` / `ingest.dask_address`:

  local:1    in process (ingest.workers: 1)
  local:2    the process pool (ingest.workers: 2; forkserver start, so that a worker's RSS is its own)
  dask:1     ingest.executor: dask, a local cluster (dask.distributed LocalCluster) of 1 worker, one thread each
  dask:2     the same with 2 workers
  cluster:2  ingest.executor: dask with ingest.dask_address: a scheduler and 2 workers started with the command
             line (`dask scheduler`, `dask worker ADDRESS --nworkers 2 --nthreads 1`), as on a real cluster

and prints for each: wall time (with and without creating the executor / starting the local cluster), logs/s
and frames/s, the speed-up against the first run, the CPU time per log and the peak resident memory of each process that ran ingest_log
(sampled every 20 ms; the worker PIDs are asked from the executor), and whether every Parquet file and
report.json (less its output paths) equal those of the first run (they must: the map is pure and ordered).

Usage: python benchmarks/fleet.py [--logs 1000] [--seconds 3] [--keep DIR] [--runs local:1,local:2,dask:1,dask:2,cluster:2]
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Literal, cast

import numpy as np
import pandas as pd
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from ingest import make_messages, write_log  # noqa: E402  (benchmarks/ingest.py)

from pipeline.ingest.stage import IngestConfig, make_executor, run_ingest  # noqa: E402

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
        self.peaks: dict[int, int] = {}
        self.cpu: dict[int, tuple[float, float]] = {}  # pid -> (CPU seconds when first seen, latest)
        self._stop = threading.Event()
        self._me = psutil.Process()

    def _sample(self) -> None:
        while not self._stop.is_set():
            for p in [self._me, *self._me.children(recursive=True)]:
                try:
                    rss = p.memory_info().rss
                    ct = p.cpu_times()
                except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
                    continue
                self.peaks[p.pid] = max(self.peaks.get(p.pid, 0), rss)
                cpu = ct.user + ct.system
                self.cpu[p.pid] = (self.cpu.get(p.pid, (cpu, cpu))[0], cpu)
            self._stop.wait(self.period)

    def __enter__(self) -> PeakRSS:  # noqa: PYI034
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def cpu_of(self, pids: list[int]) -> float:
        """CPU seconds these processes spent while sampled (a process's start-up before its first sample excluded)."""
        return sum(self.cpu[p][1] - self.cpu[p][0] for p in pids if p in self.cpu)

    def of(self, pids: list[int]) -> list[int]:
        """Peak RSS [bytes] of these processes (those that ran ingest_log)."""
        return [self.peaks[p] for p in pids if p in self.peaks]


def worker_pids(ex) -> list[int]:
    """The PIDs of the processes that ran the executor's jobs (no executor: this process)."""
    if ex is None:
        return [os.getpid()]
    if isinstance(ex, ProcessPoolExecutor):
        return list(ex._processes or {})  # the pool keeps its live processes here
    return sorted(ex._client.run(os.getpid).values())  # pipeline.ingest.stage's Dask executor holds its Client


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def cli_cluster(n_workers: int, cwd: Path) -> Iterator[str]:
    """A scheduler and n workers started with the `dask` command line, as on a real cluster; yields its address.

    The workers run in `cwd` (not the repository): like a remote host's workers, they see the absolute paths only.
    """
    from dask.distributed import Client

    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    quiet = open(os.devnull, "w")  # noqa: SIM115 - closed in the finally
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], stdout=quiet, stderr=quiet)]
    try:
        worker = [dask, "worker", addr, "--nworkers", str(n_workers), "--nthreads", "1", "--no-dashboard"]
        procs.append(subprocess.Popen(worker, stdout=quiet, stderr=quiet, cwd=cwd))
        deadline = time.monotonic() + 300
        while True:  # the scheduler takes a moment to listen, the workers to register
            try:
                with Client(addr, timeout=10) as c:
                    c.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))
                break
            except OSError:
                if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                    raise
                time.sleep(1)
        yield addr
        if any(p.poll() is not None for p in procs):  # ingest closed its client; a cluster it did not start lives on
            raise RuntimeError("the command-line Dask cluster stopped when the ingest's client closed")
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        quiet.close()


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
    ap.add_argument("--runs", default="local:1,local:2,dask:1,dask:2,cluster:2")
    args = ap.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)  # a local cluster's shutdown chatter
    multiprocessing.set_start_method("forkserver")  # pool workers start fresh: their RSS is their own, not the parent's pages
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
        rows: list[tuple] = []
        base: float | None = None
        base_out: tuple[dict, dict[str, pd.DataFrame]] | None = None
        frames = 0
        for spec in args.runs.split(","):
            kind, w = spec.split(":")
            tag = f"{kind}-{w}"
            out = tmp / f"out-{tag}"
            with cli_cluster(int(w), cwd=tmp) if kind == "cluster" else nullcontext() as address:
                executor = cast(Literal["local", "dask"], "dask" if kind == "cluster" else kind)  # IngestConfig checks it
                cfg = IngestConfig(
                    logs=str(logs_dir),
                    dbc=str(FIX / "car.dbc"),
                    profile=str(FIX / "profile.yaml"),
                    workers=int(w),
                    executor=executor,
                    dask_address=address,
                )
                with PeakRSS() as mem:
                    t0 = time.perf_counter()
                    ex = make_executor(cfg)  # None for local 1: in process
                    t1 = time.perf_counter()
                    try:
                        rep = run_ingest(logs, cfg.dbc, cfg.profile, out, cfg, executor=ex)
                        t2 = time.perf_counter()
                        pids = worker_pids(ex)
                        time.sleep(3 * mem.period)  # a last sample of the workers' CPU times
                    finally:
                        if ex is not None:
                            ex.shutdown(wait=True)
            frames = rep["total"]["frames_read"]
            res = outputs(out)
            if base is None:
                base, base_out = t2 - t1, res
            assert base_out is not None
            diff = differences(base_out, res)
            rows.append(
                (tag, t2 - t0, t2 - t1, len(logs) / (t2 - t1), frames / (t2 - t1), base / (t2 - t1), mem.of(pids), mem.cpu_of(pids) / len(logs), diff)
            )
            shutil.rmtree(out, ignore_errors=True)  # compared (the first run's outputs are held in memory)
            print(f"  {tag}: map {t2 - t1:.1f} s, {'identical' if not diff else 'DIFFERENT'}", flush=True)
        print(
            f"\n{'executor':10s} {'wall s':>8s} {'map s':>8s} {'logs/s':>8s} {'frames/s':>11s} {'speed-up':>9s} {'CPU ms/log':>10s}  {'peak RSS per worker [MiB]':26s} result vs {rows[0][0]}"
        )
        for tag, wall, mapped, lps, fps, up, peaks, cpu, diff in rows:
            mb = ", ".join(f"{p / 2**20:.0f}" for p in sorted(peaks)) or "-"
            print(
                f"{tag:10s} {wall:8.1f} {mapped:8.1f} {lps:8.1f} {fps:11,.0f} {up:8.2f}x {1000 * cpu:10.0f}  {mb:26s} {'identical' if not diff else '; '.join(diff[:3])}"
            )
        print(
            "\nwall: from creating the executor (dask: starting the local cluster; cluster: connecting to it) to the last result; map: the map alone."
        )
        print(f"frames per run: {frames:,}; local-1's peak RSS is the main process (it ran every log); load now {os.getloadavg()[0]:.1f}.")
        print(
            "CPU ms/log: CPU time (user + system) of the processes that ran ingest_log, sampled every 20 ms, per log: the map's cost whatever the load."
        )
        if np.any([r[-1] for r in rows]):
            sys.exit(1)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
