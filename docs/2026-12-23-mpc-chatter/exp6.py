# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
import harness as H
from exp4 import scaled_keep_c

H.run("B_steer x3 keep C", builder=scaled_keep_c(3.0))
