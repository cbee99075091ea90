"""Per drive of a simulation (no logs written): how hard it brakes and corners, and whether the driver keeps its route.
python simchk.py LIMIT EPISODES DURATION_S      (seed 7, the default recording's)
"""

import sys

import numpy as np

from pipeline.synth.simulate import simulate
from pipeline.synth.vehicle import OUTPUTS

limit, n, dur = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
sim = simulate(n, dur, 7, limit=limit)
i = {k: j for j, k in enumerate(OUTPUTS)}
for e in range(n):
    r, c, route = sim.rec[e], sim.cmd[e], sim.routes[e]
    vy, vx, ax, ay, yr = (r[:, i[k]] for k in ("vy", "vx", "ax", "ay", "yaw_rate"))
    xy = r[::50, :2]
    d = np.min(np.hypot(xy[:, None, 0] - route.x[None, ::4], xy[:, None, 1] - route.y[None, ::4]), axis=1)
    print(
        e,
        f"max|vy| {np.abs(vy).max():.2f} min ax {ax.min():.2f} max|ay| {np.abs(ay).max():.2f}",
        f"p99|vx r| {np.quantile(np.abs(vx * yr), 0.99):.2f} max|vx r| {np.abs(vx * yr).max():.2f}",
        f"pedal min {c[:, 1].min():.2f} share<-0.5 {np.mean(c[:, 1] < -0.5):.4f} max|sw| {np.abs(c[:, 0]).max():.2f}",
        f"off route max {d.max():.2f} m",
    )
