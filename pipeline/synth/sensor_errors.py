"""The production car's sensors that disagree with each other: what a real car's logged states carry.

On a real car the logged velocities do not integrate to the logged pose, nor the yaw rate to the
heading, and a model that integrates its velocities kinematically meets that. Four effects, each
switched by its own `synth` key and drawn per drive from the drive's own `[seed, episode, 3]`
generator (so the production recording's other random streams are untouched, and every effect
switched off gives back the recording as it was before them, byte for byte):

- **INS lever arm** (`ins_lever_arm`, body frame forward/left from the reference point): the INS
  reports the position of its own measurement point, so the logged position is the reference
  point's plus the arm rotated by the true yaw. Heading and velocities stay the reference point's.
- **Lateral velocity from an estimator** (`vy_estimator`): no sensor measures vy; the car's
  estimator gives the truth through a first-order lag (`VY_LAG_S`), scaled (an estimator's tyre
  model under-reads slip), biased and noisier than the INS's other channels.
- **Wheel-speed scale error** (`vx_scale_error`): the tyre radius the ECUs assume is off, so the
  ESC's wheel speeds read `1 + error` times the truth; the production profile's vx is the INS's
  forward velocity, which on this car is wheel-odometer aided and so carries the same scale.
- **Yaw-rate bias** (`yaw_rate_bias`): the ESC's gyro has a zero-point offset, constant over a drive
  and drawn per drive (seeded sign, magnitude between half and all of the key's value). The INS's
  own rate (AngRateZ, its bias estimated by its filter) stays unbiased.

The truth (truth/<episode>.parquet) stays the reference point's states; recording.json lists each
drive's values (`sensor_errors`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.signal import lfilter

from pipeline.synth.sensors import Episode
from pipeline.synth.simulate import REC_DT
from pipeline.synth.vehicle import OUTPUTS

# The `synth` keys that switch every effect off: the production recording as it was before them, byte for byte.
SWITCHED_OFF: dict[str, Any] = {"ins_lever_arm": (0.0, 0.0), "vy_estimator": False, "vx_scale_error": 0.0, "yaw_rate_bias": 0.0}
# What a real SUV would have (docs/2026-12-23-sensor-errors.md), the `synth` keys that switch all four on: the default
# since the episodes stage fits each drive's biases (episodes.sensor_biases) and DDK's modes start fast enough for the
# tyres (model.init_radius), docs/2026-12-24-sensor-biases.md.
A_REAL_CAR: dict[str, Any] = {"ins_lever_arm": (-1.4, 0.3), "vy_estimator": True, "vx_scale_error": 0.01, "yaw_rate_bias": 0.003}
VY_LAG_S = 0.15  # [s] the estimator's time constant: a vehicle-state observer's lag of tens to a few hundred ms
VY_NOISE = 0.04  # [m/s] white noise the estimator adds to the INS's own 0.02 m/s
VY_SCALE = (0.93, 0.97)  # the estimator's gain, drawn per drive: a tyre model a little too stiff under-reads slip
VY_BIAS = 0.03  # [m/s] its offset, drawn per drive in [-VY_BIAS, VY_BIAS] (a mounting angle, a road camber)


@dataclass(frozen=True)
class SensorErrors:
    """One drive's drawn sensor errors; the identity (no error) where an effect is switched off."""

    lever_arm: tuple[float, float] = (0.0, 0.0)  # [m] the INS's point from the reference point, body frame (forward, left)
    vy_lag_s: float = 0.0  # [s] 0: no estimator (vy is the INS's, with its 0.02 m/s noise only)
    vy_scale: float = 1.0
    vy_bias: float = 0.0  # [m/s]
    vy_noise: float = 0.0  # [m/s] added to the INS's own noise
    vx_scale: float = 1.0  # wheel speeds and the INS's forward velocity read this times the truth
    yaw_rate_bias: float = 0.0  # [rad/s] added to the ESC's yaw rate

    def as_dict(self) -> dict[str, float | list[float]]:
        out: dict[str, float | list[float]] = {k: v for k, v in asdict(self).items() if k != "lever_arm"}
        return {"lever_arm_m": list(self.lever_arm), **out}


def draw(lever_arm: tuple[float, ...], vy_estimator: bool, vx_scale_error: float, yaw_rate_bias: float, rng: np.random.Generator) -> SensorErrors:
    """One drive's errors for the `synth` keys; every draw is made whatever is switched on, so that switching one
    effect off leaves the others' values as they were."""
    scale, bias = rng.uniform(*VY_SCALE), rng.uniform(-VY_BIAS, VY_BIAS)
    sign, share = rng.choice((-1.0, 1.0)), rng.uniform(0.5, 1.0)
    return SensorErrors(
        lever_arm=(float(lever_arm[0]), float(lever_arm[1])),
        vy_lag_s=VY_LAG_S if vy_estimator else 0.0,
        vy_scale=float(scale) if vy_estimator else 1.0,
        vy_bias=float(bias) if vy_estimator else 0.0,
        vy_noise=VY_NOISE if vy_estimator else 0.0,
        vx_scale=1.0 + float(vx_scale_error),
        yaw_rate_bias=float(sign * share * yaw_rate_bias),
    )


def antenna_position(east: np.ndarray, north: np.ndarray, yaw: np.ndarray, arm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The INS's point from the reference point's east/north and the true yaw (CCW from east)."""
    fwd, left = arm
    c, s = np.cos(yaw), np.sin(yaw)
    return east + c * fwd - s * left, north + s * fwd + c * left


def lagged(ep: Episode, name: str, tau: np.ndarray, lag_s: float) -> np.ndarray:
    """The simulator's output `name` through a first-order lag of time constant `lag_s`, sampled at `tau`.

    Filtered on the simulator's 10 ms recording (finer than any sensor's period) with the trapezoidal
    rule: the recording is linear between its samples, where the rule errs by O(dt^2), not a half step's
    delay. Starts settled (the estimator ran before the log started)."""
    if lag_s <= 0.0:
        return ep.out(name, tau)
    u = ep.rec[:, OUTPUTS.index(name)]
    a = float(np.exp(-REC_DT / lag_s))
    b = [(1.0 - a) / 2.0, (1.0 - a) / 2.0]
    y, _ = lfilter(b, [1.0, -a], u, zi=[(b[1] + a) * u[0]])  # the settled state: y = u = u[0]
    return np.interp(tau / REC_DT, np.arange(u.size), y)
