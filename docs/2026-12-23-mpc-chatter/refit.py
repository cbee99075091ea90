# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""Refit B (column gains / full) on the read-out's training windows, C_ls held; save for why_gain.py."""

import pickle
import sys

import harness as H

from ddk.readout import refit_input_gain

st, refs = H.setup()
N = int(sys.argv[1]) if len(sys.argv) > 1 else 30
C, d, _ = st.readout(N)
out = []
for how in ("column_gains", "least_squares"):
    Bn, rep = refit_input_gain(st.model, st.normalisation, st.readout_data, N, st.cfg.readout_windows, st.cfg.seed, C, d, how)
    print(rep)
    out.append((how, Bn))
pickle.dump(out, open(f"/tmp/mpcfix_B{N}.pkl", "wb"))
