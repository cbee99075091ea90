# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
import harness as H

H.quick("ridge=1e-3", dict(readout_ridge=1e-3))
H.quick("ridge=1e-1", dict(readout_ridge=1e-1))
H.quick("r_steer=300", dict(mpc=dict(r=(300.0, 1.0))))
