# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Median control step [ms] of DDK-MPC, output least_squares against linearised, interleaved in one process (same
load), test_ep72's first 400 steps, N = 30 and 40."""

import harness as H

for h in (30, 40):
    for _ in range(2):
        for out in ("least_squares", "linearised"):
            H.quick(out, h=h, overrides={"output": out})
