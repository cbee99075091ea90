# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
import harness as H
from exp2 import Scaled

from pipeline.track.controllers import Setup, ddk_controller

st0, _ = H.setup()
C30 = st0.readout(30)


def scaled_keep_c(g):
    def b(st, h, r):
        st2 = Setup(st.cfg, st.car, st.normalisation, Scaled(st.model, g), st.readout_data)
        st2._readouts[h] = st0.readout(h)
        return ddk_controller(st2, h, r)

    return b


if __name__ == "__main__":
    for g in (7.0, 3.0):
        H.quick(f"B_steer x{g} keep C_ls", builder=scaled_keep_c(g))
