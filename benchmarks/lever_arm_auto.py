"""`position_lever_arm: auto` on a finished synth run: the fitted arms against the truth (issue 26 item 1).

Ingests SYNTH (a synth stage's output: logs, DBC, profile, truth) with its production profile plus
`position_lever_arm: auto` (`on_bad_log: skip`, so a drive that cannot tell its arm is listed, not fatal) into
OUT, then prints: the per-drive arms (mean, spread, range) against `--arm`, the fit's residual, windows and
standard error, the vx scale and vy offset fitted beside the arm; the per-drive RMS of x/y against the truth
(the reference point's) before (BEFORE: the same logs ingested without `auto`) and after; and the
`sensor_drift` check (benchmarks/sensor_drift.py `drift`: the logged velocities integrated from each window's
first logged pose against the logged pose at 2 s and 10 s, a window every 1 s) before and after; and, on
BEFORE's rows, the arm fitted alone (`lever_arm.estimate(drift=False)`: no vx scale, no vy offset beside it).

    python benchmarks/lever_arm_auto.py SYNTH BEFORE OUT [--arm FORWARD LEFT]
    python benchmarks/lever_arm_auto.py /tmp/son/data/synth /tmp/son/data/ingested /tmp/arm/son --arm -1.4 0.3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from sensor_drift import _segments, drift  # benchmarks/ is first on sys.path when run as a script

from pipeline.grid import lever_arm
from pipeline.ingest.stage import IngestConfig, run_ingest


def _joined(rows: Path, truth: Path) -> pd.DataFrame:
    key = lambda f: f.assign(k=np.round(f["t"] / 0.02).astype(int))  # noqa: E731
    return key(pd.read_parquet(rows)).merge(key(pd.read_parquet(truth)), on="k", suffixes=("", "_true"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("synth", type=Path)
    ap.add_argument("before", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--arm", type=float, nargs=2, default=(0.0, 0.0), metavar=("FORWARD", "LEFT"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    prof = args.out / "auto.yaml"
    prof.write_text((args.synth / "suv_production_profile.yaml").read_text() + "position_lever_arm: auto\n")
    dbc = args.synth / "suv_production.dbc"
    rep = run_ingest([args.synth / "logs"], dbc, prof, args.out / "ingested", IngestConfig(workers=1, on_bad_log="skip"))
    ok = [r for r in rep["logs"] if r["error"] is None]
    for r in rep["logs"]:
        if r["error"]:
            print("refused:", r["error"])
    fits = [r["lever_arm"] for r in ok]
    a = np.array([f["arm_m"] for f in fits])
    print(f"drives fitted {len(ok)}/{len(rep['logs'])}; the truth ({args.arm[0]:g}, {args.arm[1]:g})")
    for j, name in enumerate(("forward", "left")):
        col = a[:, j]
        print(
            f"  {name}: mean {col.mean():+.4f} (error {col.mean() - args.arm[j]:+.4f}), sd {col.std(ddof=1):.4f}, "
            f"range [{col.min():+.3f}, {col.max():+.3f}]"
        )
    get = lambda k: np.array([f[k] for f in fits])  # noqa: E731
    res, win, se = get("residual_m"), get("windows"), get("standard_error_m")
    print(
        f"  residual_m median {np.median(res):.4f} [{res.min():.4f}, {res.max():.4f}]; windows median {np.median(win):.0f} "
        f"[{win.min()}, {win.max()}]; standard_error_m median {np.median(se):.4f}"
    )
    vs, vo = get("vx_scale"), get("vy_offset_m_s")
    print(f"  vx_scale mean {vs.mean():+.5f} sd {vs.std(ddof=1):.5f}; vy_offset mean {vo.mean():+.4f} sd {vo.std(ddof=1):.4f} m/s")
    names = [Path(r["output"]).stem for r in ok]
    err = []
    for n in names:
        for folder in (args.before, args.out / "ingested"):
            j = _joined(folder / f"{n}.parquet", args.synth / "truth" / f"{n}.parquet")
            err.append(float(np.sqrt(np.mean((j["x"] - j["x_true"]) ** 2 + (j["y"] - j["y_true"]) ** 2))))
    e = np.array(err).reshape(-1, 2)
    print(f"  |x/y - truth| RMS per drive, median: before {np.median(e[:, 0]):.4f} m, after {np.median(e[:, 1]):.4f} m (max {e[:, 1].max():.4f})")
    for label, folder in (("before", args.before), ("after", args.out / "ingested")):
        d = drift([s for n in names for s in _segments(pd.read_parquet(folder / f"{n}.parquet"))], 50)
        cells = " | ".join(
            f"{h:g} s dp/along/across {v['pos']:.3f}/{v['along']:.3f}/{v['across']:.3f} m, yaw {1000 * v['yaw']:.1f} mrad" for h, v in d.items()
        )
        print(f"  drift {label} ({int(d[2.0]['windows'])} windows): {cells}")
    alone = []
    for n in names:
        f = pd.read_parquet(args.before / f"{n}.parquet")
        seg, x, y, yaw, vx, vy = (f[c].to_numpy() for c in ("segment", "x", "y", "yaw", "vx", "vy"))
        e1 = lever_arm.estimate(seg, x, y, yaw, vx, vy, drift=False)
        alone.append((e1.forward, e1.left, e1.residual_m))
    b = np.array(alone)
    print(
        f"  the arm alone: forward mean {b[:, 0].mean():+.4f} sd {b[:, 0].std(ddof=1):.4f}, left mean {b[:, 1].mean():+.4f} "
        f"sd {b[:, 1].std(ddof=1):.4f} range [{b[:, 1].min():+.3f}, {b[:, 1].max():+.3f}], residual_m median {np.median(b[:, 2]):.4f}"
    )


if __name__ == "__main__":
    main()
