"""Two trainings at a time on one torch thread each, against one after the other on two threads.

`make repro` trains the five networks in two lanes (two `dvc repro` side by side, `train.threads: 1`).
This measures why: the same `ddk train` commands over the same episodes and a reduced budget, run
(a) one after the other with `train.threads: 2` and (b) at the same time with `train.threads: 1`,
each run's own training-loop seconds read from its curve (the `seconds` column at its last epoch,
so that start-up and imports do not count) and the wall time of each arrangement.
Printed: each training's loop seconds in both, and the throughput ratio (a) / (b) of the loop time
and of the wall time. Absolute times on a shared machine are noise; the ratio is the figure.

    python benchmarks/lanes.py [--episodes data/episodes] [--params params.yaml]
        [--variants ddk ddk_paper] [--epochs 4] [--steps-per-epoch 25]

The episodes come from `dvc repro episodes` (data/episodes).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml


def params_with(src: Path, out: Path, threads: int, epochs: int, steps: int) -> Path:
    p = yaml.safe_load(src.read_text())
    p["train"].update(threads=threads, epochs=epochs, steps_per_epoch=steps)
    for over in (p["train"].get("variants") or {}).values():
        over.pop("epochs", None)  # every variant at the same reduced budget
    out.write_text(yaml.safe_dump(p, sort_keys=False))
    return out


def command(variant: str, episodes: Path, params: Path, out: Path) -> list[str]:
    return [
        sys.executable, "-m", "pipeline", "train", "--variant", variant, "--episodes", str(episodes),
        "--out", str(out / variant), "--curve", str(out / f"{variant}.csv"), "--params", str(params),
    ]  # fmt: skip


def loop_seconds(curve: Path) -> float:
    with curve.open() as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["seconds"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=Path, default=Path("data/episodes"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--variants", nargs=2, default=["ddk", "ddk_paper"])
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--steps-per-epoch", type=int, default=25)
    a = ap.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory(prefix="ddk-lanes-") as tmp:
        work = Path(tmp)
        seq, par = work / "sequential", work / "parallel"
        seq.mkdir()
        par.mkdir()
        p2 = params_with(a.params, work / "p2.yaml", 2, a.epochs, a.steps_per_epoch)
        p1 = params_with(a.params, work / "p1.yaml", 1, a.epochs, a.steps_per_epoch)
        t = time.monotonic()
        for v in a.variants:
            run = subprocess.run(command(v, a.episodes, p2, seq), env={**os.environ}, capture_output=True, text=True)
            if run.returncode:
                raise SystemExit(f"ddk train --variant {v} exited {run.returncode}: {run.stderr.strip().splitlines()[-1:]}")
        wall_seq = time.monotonic() - t
        t = time.monotonic()
        logs = {v: (work / f"{v}.log").open("w") for v in a.variants}
        procs = {v: subprocess.Popen(command(v, a.episodes, p1, par), env=env, stdout=logs[v], stderr=logs[v]) for v in a.variants}
        for v, p in procs.items():
            if p.wait():
                raise SystemExit(f"ddk train --variant {v} exited {p.returncode}: {(work / f'{v}.log').read_text().strip().splitlines()[-1:]}")
        wall_par = time.monotonic() - t
        for f in logs.values():
            f.close()
        s = {v: loop_seconds(seq / f"{v}.csv") for v in a.variants}
        q = {v: loop_seconds(par / f"{v}.csv") for v in a.variants}
    print(f"{a.epochs} epochs x {a.steps_per_epoch} steps each, episodes {a.episodes}")
    for v in a.variants:
        print(f"  {v}: loop {s[v]:.1f} s alone on 2 threads, {q[v]:.1f} s beside the other on 1 thread")
    print(f"  loop throughput, two at a time on 1 thread / one after the other on 2: {sum(s.values()) / max(q.values()):.2f}x")
    print(f"  wall (start-up included): {wall_seq:.1f} s one after the other, {wall_par:.1f} s side by side: {wall_seq / wall_par:.2f}x")


if __name__ == "__main__":
    main()
