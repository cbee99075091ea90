"""benchmarks/mpc.py's control_step (DDK-MPC's whole step as the track stage runs it, the default controller)
for one tree, best (lowest) median of R repeats per horizon; run it alternately for the old and new trees:
    PYTHONPATH=TREE python step_ab.py TREE R    (from a folder with models, data, params.yaml)
"""

from __future__ import annotations

import sys

sys.path.insert(0, f"{sys.argv[1]}/benchmarks")
import mpc as bench  # noqa: E402  # the tree's own benchmark

for N in (30, 40):
    runs = [bench.control_step("models/ddk", "data/episodes", "params.yaml", N, 400) for _ in range(int(sys.argv[2]))]
    best = min(runs, key=lambda c: c["step_ms"])
    each = ", ".join(f"{c['step_ms']:.2f}" for c in runs)
    print(
        f"{sys.argv[1]} N={N}: step median {best['step_ms']:.3f} ms, QP update + solve {best['solve_ms']:.3f} ms, "
        f"ratio {best['step_ms'] / best['solve_ms']:.1f}x (best of {len(runs)}: {each})"
    )
