"""The mean of several DDK trainings' predictions scored as one model against the fitted bicycle (2026-12-25).

    python docs/2026-12-25-seed-mean/seed_mean.py /tmp/eff /tmp/seed_mean cb0w2 cb1w2 cb2w2 cb3w2

EFF: a folder of benchmarks/data_efficiency.py (`prepare`, then one `try` per member); OUT: evaluate's folder for the
mean (no plots); then the tries' names. Scored by evaluate itself (`run_evaluate`, the project's bootstrap settings),
the members' predictions averaged in physical units at every step (`ddk.seed_mean.SeedMean`, what train.members
makes of them); prints each cell's paired ratio mean / bicycle
with its interval and the verdict of data_efficiency.py (win, tie, LOSS), and the geometric mean of the 18 ratios.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from ddk.seed_mean import SeedMean  # noqa: E402
from pipeline.artifacts.models import load_model  # noqa: E402
from pipeline.config import build_section  # noqa: E402
from pipeline.evaluate import EvaluateConfig, run_evaluate  # noqa: E402


def main(eff: Path, out: Path, tries: list[str]) -> None:
    cfg = build_section(EvaluateConfig, eff / "params.yaml", "evaluate")
    cfg = dataclasses.replace(cfg, plots=False, subsystem=False, latent_pose=False)
    members = [load_model(eff / "tries" / t / "models/ddk") for t in tries]
    # the pipeline's own mean (ddk.seed_mean.SeedMean); one try alone is scored as itself
    models = {"ddk": SeedMean(members) if len(members) > 1 else members[0], "physics": load_model(eff / "models/physics")}
    run_evaluate(eff / "data/episodes", models, out, cfg)
    ratios = json.loads((out / "ratios.json").read_text())["ratios"]
    lost, logs = 0, []
    for h, by_channel in ratios.items():
        row = []
        for ch in ("x", "y", "yaw", "vx", "vy", "yaw_rate"):
            r = by_channel[ch]["ddk"]["physics"]
            verdict = "win" if r["ratio"] <= 1 else ("tie" if r["lo"] <= 1 else "LOSS")
            lost += verdict == "LOSS"
            logs.append(np.log(r["ratio"]))
            row.append(f"{ch} {r['ratio']:.2f} [{r['lo']:.2f}, {r['hi']:.2f}] {verdict}")
        print(f"{h}: " + "; ".join(row))
    print(f"cells lost {lost}; geometric mean of the 18 ratios {np.exp(np.mean(logs)):.3f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:])
