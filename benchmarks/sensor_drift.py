"""How far the logged velocities, integrated kinematically, drift from the logged pose (issue 26 item 1).

What a kinematic pose read-out (DDK's `model.pose: kinematic`, the fitted bicycle) faces on the production
recording's sensors that disagree (pipeline/synth/sensor_errors.py). For each setting (every effect off, every
effect on, and each effect alone) it writes the production recording through the synth stage, ingests it through
the ingest stage, and in windows of every segment (one starting every `--stride-s`) integrates the logged vx, vy
and yaw rate from the window's first logged pose (`ddk.kinematics.integrate_pose`, as the kinematic read-out does)
and compares with the logged pose at 2 s and 10 s: RMS over the windows of the position error (dp), of its
along- and across-track parts (in the window's first heading) and of the yaw error. The `truth` row does the same
on the simulator's own states (the integration's floor).

    python benchmarks/sensor_drift.py [--episodes 20] [--duration 120] [--seed 7] [--workers 2] [--out DIR]
    python benchmarks/sensor_drift.py --episodes 2 --duration 30     # a quick run that proves it works
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ddk.kinematics import integrate_pose
from pipeline.artifacts.synth import read_synth
from pipeline.channels import DT, STATE
from pipeline.ingest.stage import IngestConfig, run_ingest
from pipeline.synth.sensor_errors import SWITCHED_OFF
from pipeline.synth.stage import SynthConfig, run_synth

HORIZONS_S = (2.0, 10.0)
SETTINGS: dict[str, dict[str, Any]] = {
    "all off": dict(SWITCHED_OFF),
    "all on": {},
    **{f"{k} alone": {**SWITCHED_OFF, k: SynthConfig.__dataclass_fields__[k].default} for k in SWITCHED_OFF},
}


def drift(frames: list[pd.DataFrame], stride: int) -> dict[float, dict[str, float]]:
    """RMS over windows of (integrated - logged) at each horizon: position, along, across [m], yaw [rad]."""
    steps = int(round(max(HORIZONS_S) / DT))
    errs: dict[float, list[np.ndarray]] = {h: [] for h in HORIZONS_S}
    for df in frames:
        s = df[list(STATE)].to_numpy(np.float64)
        starts = np.arange(0, len(s) - steps, stride)
        if not len(starts):
            continue
        win = np.stack([s[i : i + steps + 1] for i in starts])  # (W, T, 6)
        pose = integrate_pose(win)
        for h in HORIZONS_S:
            k = int(round(h / DT))
            d = pose[:, k, :3] - win[:, k, :3]
            c, sn = np.cos(win[:, 0, 2]), np.sin(win[:, 0, 2])
            along, across = c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]
            errs[h].append(np.stack([np.hypot(d[:, 0], d[:, 1]), along, across, d[:, 2]], axis=1))
    out = {}
    for h, e in errs.items():
        a = np.concatenate(e)
        rms = np.sqrt(np.mean(a**2, axis=0))
        out[h] = {"pos": float(rms[0]), "along": float(rms[1]), "across": float(rms[2]), "yaw": float(rms[3]), "windows": float(len(a))}
    return out


def _segments(df: pd.DataFrame) -> list[pd.DataFrame]:
    return [g for _, g in df.groupby("segment", sort=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stride-s", type=float, default=1.0)
    ap.add_argument("--out", type=Path, default=None, help="keep the recordings here (default: a temporary folder)")
    args = ap.parse_args()
    stride = int(round(args.stride_s / DT))
    rows: dict[str, dict[float, dict[str, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        for name, switches in SETTINGS.items():
            d = root / name.replace(" ", "_")
            cfg = SynthConfig(seed=args.seed, episodes=args.episodes, duration_s=args.duration, workers=args.workers, **switches)
            run_synth(cfg, d)
            rep = run_ingest(
                [d / "logs"], d / "suv_production.dbc", d / "suv_production_profile.yaml", d / "ingested", IngestConfig(workers=args.workers)
            )
            frames = [seg for r in rep["logs"] for seg in _segments(pd.read_parquet(r["output"]))]
            rows[name] = drift(frames, stride)
            if name == "all off":
                synth = read_synth(d)
                truth = [synth.truth(e).to_pandas() for e in synth.recording.episodes]
                rows["truth"] = drift(truth, stride)
    print(f"{args.episodes} x {args.duration:g} s, seed {args.seed}, windows every {args.stride_s:g} s; RMS of integrated - logged pose")
    head = " | ".join(f"{h:g} s: dp / along / across [m], yaw [mrad]" for h in HORIZONS_S)
    print(f"| setting | {head} |\n|---|" + "---|" * len(HORIZONS_S))
    for name in ("truth", *SETTINGS):
        r = rows[name]
        cells = " | ".join(f"{r[h]['pos']:.3f} / {r[h]['along']:.3f} / {r[h]['across']:.3f} / {1000 * r[h]['yaw']:.1f}" for h in HORIZONS_S)
        print(f"| {name} | {cells} |")
    print("windows:", {name: int(r[HORIZONS_S[0]]["windows"]) for name, r in rows.items()})


if __name__ == "__main__":
    main()
