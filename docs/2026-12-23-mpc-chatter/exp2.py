# ruff: noqa: E402, B007  (scratch experiment script of docs/2026-12-23-mpc-chatter.md, kept as run)
import harness as H
import numpy as np

from pipeline.track.controllers import Setup, ddk_controller


class Scaled:
    def __init__(self, net, g):
        self._n, self._g = net, g

    def __getattr__(self, k):
        return getattr(self._n, k)

    @property
    def B(self):
        B = np.array(np.asarray(self._n.B), dtype=float)
        B[:, 0] *= self._g
        return B


def scaled(g):
    def b(st, h, r):
        st2 = Setup(st.cfg, st.car, st.normalisation, Scaled(st.model, g), st.readout_data)
        return ddk_controller(st2, h, r)

    return b


if __name__ == "__main__":
    for g in (3.0, 7.0):
        H.quick(f"B_steer x{g}", builder=scaled(g))
