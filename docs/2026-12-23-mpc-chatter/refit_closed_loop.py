# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""DDK-MPC with track.input_gain column_gains on every reference at N = 30 and 40."""

import harness as H

H.run("ddk column_gains", overrides={"input_gain": "column_gains"})
