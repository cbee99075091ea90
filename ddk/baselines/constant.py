"""The trivial floor: constant body velocities and yaw rate from the initial state.

With vx, vy, yaw_rate held, the vehicle drives a circular arc (a straight
line when yaw_rate = 0). The arc is integrated exactly:

    yaw(t) = yaw0 + r t
    [x, y](t) = [x0, y0] + t sinc(r t / 2) R(yaw0 + r t / 2) [vx, vy]

(the chord of the arc, in the direction of the mean heading), which has no
1/r and so no special case at r = 0. Controls are ignored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddk.baselines._io import check_inputs, read_config, write_config
from ddk.channels import DT
from ddk.predictor import Predictor

KIND = "constant_velocity"
FORMAT_VERSION = 1


class ConstantVelocity(Predictor):  # predicts, nothing more
    kind: str = KIND

    def __init__(self, dt: float = DT) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.dt = float(dt)

    @property
    def history(self) -> int:
        return 1

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        s0, controls = check_inputs(states, controls)  # (B, 6), (B, H, 2)
        horizon = controls.shape[1]
        t = self.dt * np.arange(horizon + 1)[None, :]  # (1, H+1)
        x0, y0, psi0, vx, vy, r = (s0[:, i, None] for i in range(6))
        half = r * t / 2
        chord = t * np.sinc(half / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
        psi_mid = psi0 + half
        c, s = np.cos(psi_mid), np.sin(psi_mid)
        out = np.empty((s0.shape[0], horizon + 1, 6))
        out[..., 0] = x0 + chord * (c * vx - s * vy)
        out[..., 1] = y0 + chord * (s * vx + c * vy)
        out[..., 2] = psi0 + r * t
        out[..., 3:] = s0[:, None, 3:]
        return out

    def save(self, directory: Path) -> None:
        write_config(Path(directory), {"kind": KIND, "format_version": FORMAT_VERSION, "config": {"dt": self.dt}})


def fit(dt: float = DT) -> ConstantVelocity:
    """Nothing to fit; kept so that every baseline has the same entry shape."""
    return ConstantVelocity(dt=dt)


def load(directory: Path) -> ConstantVelocity:
    cfg = read_config(Path(directory), KIND, FORMAT_VERSION)
    try:
        return ConstantVelocity(dt=float(cfg["config"]["dt"]))
    except (KeyError, TypeError, ValueError) as exc:
        from ddk.errors import ModelFileError
        from ddk.modelfile import CONFIG

        raise ModelFileError(Path(directory) / CONFIG, f"bad config ({exc})") from None
