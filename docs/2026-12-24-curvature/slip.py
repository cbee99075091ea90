"""The 10 s v_y cell of the worked example: DDK's v_y error against the car's speed-dependent slip (docs/2026-12-24-curvature.md).

    python docs/2026-12-24-curvature/slip.py /tmp/eff /tmp/eff/tries/base

On the test windows but the three low-speed tight turns (26, 52, 71): DDK's and the bicycle's mean and RMS v_y error at
steps 50 .. 500, and at steps 200 and 400 the correlation (over windows) of DDK's v_y error with the true v_x, yaw rate
r, v_x r and v_y, and the least squares of the true v_y on (v_x r, r, 1): the steady slip of a car whose slip gain
changes with speed.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from curvature import HARD, errors  # this log's scoring of the worked example's test windows

from ddk.frames import to_vehicle_frame


def main(src: Path, try_dir: Path) -> None:
    ws, errs = errors(src, [try_dir])
    ed, eb = errs[try_dir.name], errs["physics"]
    ids = list(ws.ids)
    easy = np.setdiff1d(np.arange(len(ids)), [ids.index(i) for i in HARD])
    steps = [50, 100, 200, 300, 400, 500]
    for name, e in (("ddk", ed), ("bicycle", eb)):
        v = e[easy][:, steps, 4]
        print(f"{name}: v_y error at steps {steps}: mean {np.round(v.mean(0), 4)}, rms {np.round(np.sqrt((v**2).mean(0)), 4)}")
    local = to_vehicle_frame(ws.true_states, ws.origins)[easy]
    for s in (200, 400):
        x, err = local[:, s], ed[easy][:, s, 4]
        vx, vy, r = x[:, 3], x[:, 4], x[:, 5]
        corr = [np.corrcoef(err, q)[0, 1] for q in (vx, r, vx * r, vy)]
        fit = np.linalg.lstsq(np.c_[vx * r, r, np.ones(len(x))], vy, rcond=None)[0]
        print(f"step {s}: corr(ddk v_y error; v_x, r, v_x r, v_y) {np.round(corr, 2)}; true v_y = {fit[0]:.4f} v_x r + {fit[1]:.3f} r + {fit[2]:.4f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
