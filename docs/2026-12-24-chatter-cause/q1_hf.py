# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Where the remaining steering HF lies: steering power per band [rad^2 per 30 s run] and as a fraction, DDK-MPC with
output linearised (the package's tracker, this tree) against LTV-MPC, N = 30, every reference; observer on and off."""

import harness as H
import numpy as np
from scipy.signal import detrend

from pipeline.track.controllers import ddk_controller, ltv_controller
from pipeline.track.loop import run_closed_loop

BANDS = [(0.0, 0.5), (0.5, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, 25.0)]


def bands(u):
    x = detrend(np.asarray(u, float))
    P = np.abs(np.fft.rfft(x)) ** 2 / len(x)
    f = np.fft.rfftfreq(len(x), 0.02)
    tot = P[1:].sum()
    return [P[(f >= a) & (f < b) & (f > 0)].sum() for a, b in BANDS], tot


st0, refs = H.setup()
print("| controller | reference | " + " | ".join(f"{a}-{b} Hz" for a, b in BANDS) + " | HF fraction |")
print("|---|---|" + "---|" * (len(BANDS) + 1))
for name, cfg_over, builder in (
    ("ltv", {}, ltv_controller),
    ("ddk linearised", {"output": "linearised"}, ddk_controller),
    ("ddk linearised, observer 0", {"output": "linearised", "observer": 0.0}, ddk_controller),
):
    st, _ = H.setup(dict(cfg_over))
    for ref in refs:
        ctl, fb = builder(st, 30, ref)
        tr = run_closed_loop(st.car.make_plant(), ctl, ref, 30, fb)
        b, tot = bands(tr.controls[:, 0])
        print(f"| {name} | {ref.name} | " + " | ".join(f"{v:.2e}" for v in b) + f" | {sum(b[2:]) / tot:.3f} |", flush=True)
