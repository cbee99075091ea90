# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
"""Does any subset/horizon of the training windows identify a larger steering gain (A, C_ls held)?"""

import harness as H
import numpy as np

from ddk.readout import fit_input_gain, training_windows

st, refs = H.setup()
net, norm = st.model, st.normalisation
A, B = np.asarray(net.A, float), np.asarray(net.B, float)
C, d, _ = st.readout(30)
for h in (30, 60, 120):
    Sn, Un = training_windows(norm, st.readout_data, h, 2000, 0)
    z0 = np.asarray(net.encode(Sn[:, :1]), float)
    U = norm.denormalise_control(Un)
    change = np.abs(U[:, :, 0] - U[:, :1, 0]).max(1)
    for name, sel in (
        ("all", np.ones(len(Un), bool)),
        ("steer change > p80", change > np.percentile(change, 80)),
        ("steer change > p95", change > np.percentile(change, 95)),
    ):
        Bn, rep = fit_input_gain(A, B, C, d, z0[sel], Un[sel], Sn[sel], "column_gains")
        print(
            f"H={h:3d} {name:20s} windows={sel.sum():4d} gains={rep['column_gains']} rmse r {rep['rmse_learned'][5]:.4f}->{rep['rmse_refit'][5]:.4f}",
            flush=True,
        )
