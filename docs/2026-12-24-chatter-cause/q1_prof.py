# ruff: noqa: E402  (scratch experiment script of docs/2026-12-24-chatter-cause.md, kept as run)
"""Where DDK-MPC's step time goes with output linearised (cProfile over the 400-step window, N = 40), and the same
window's median step with output least_squares beside it (same process, same load)."""

import cProfile
import pstats

import harness as H

H.quick("least_squares", h=40, overrides={"output": "least_squares"})
cProfile.run('H.quick("linearised", h=40, overrides={"output": "linearised"})', "/tmp/ch/prof.out")
pstats.Stats("/tmp/ch/prof.out").sort_stats("tottime").print_stats(14)
