"""The car's sensors between the synthetic SUV and the controllers: what the production recording's logger would log.

DDK was trained on the logged states and the test references are logged windows, so both live in the space of
the car's sensors (pipeline/synth/sensor_errors.py, switched by the `synth` keys). A real car's controller gets
those same sensors; the simulator's true state is what no controller on a real car sees. With any of the keys
on (and `synth.recording: production`, the only recording that carries them), `--plant suv` drives the
simulator through this view:

- position: the INS's point, the lever arm (forward, left) turned by the true yaw and added to x/y; where the
  production profile states the arm (`synth.lever_arm_declared`, the default), the car's pipeline moves that point
  back to the reference point with it (as ingest does with the logged data), so the controllers get the reference
  point's position (the INS's heading being unbiased, exactly);
- yaw: as is (the INS's heading is unbiased);
- vx: times `1 + vx_scale_error` (the tyre radius);
- yaw rate: plus the gyro's bias;
- vy: the estimator's, `gain * lag(vy) + bias`, its first-order lag (`sensor_errors.VY_LAG_S`) a filter state
  of its own stepped every 20 ms, exact for a vy that is linear between the steps (first-order hold). No white
  noise: the closed loop has no sensor noise elsewhere either.

The per-drive draws of the recording (the estimator's gain in `VY_SCALE`, its bias in `[-VY_BIAS, VY_BIAS]`, the
gyro bias of seeded sign) belong to drives the track stage does not know; the view takes their expected values:
gain the middle of `VY_SCALE`, vy bias 0, yaw-rate bias 0 (its sign is as likely + as -, so 0 is the bias a car
drawn from the recording has on average; a fixed sign would favour one turning direction). What is left of a
reference's own drive draws (a few mrad/s of yaw rate, a few cm/s of vy) stays in the reference, as it stayed in
the data the model was trained on.

A run starts from a reference's first (measured) state: the static maps inverted give the plant's true state,
the estimator settled on its vy. The errors are scored in the measured space, against the reference: what a
test on the real car can score. With every key off there is no view (`from_synth` gives None): the closed loop
is the simulator's true state, as before the view.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.channels import DT
from pipeline.synth.sensor_errors import VY_LAG_S, VY_SCALE, antenna_position
from pipeline.synth.stage import SynthConfig, declares_lever_arm
from pipeline.track.references import Reference

SCORED = "in the measured space: the car's sensors (this view) against the logged reference, as a test on the real car scores"


@dataclass(frozen=True)
class SensorView:
    """The static maps and the vy estimator's settings; `VyEstimator` holds the estimator's filter state."""

    lever_arm: tuple[float, float] = (0.0, 0.0)  # [m] the INS's point from the reference point, body frame (forward, left)
    declared_lever_arm: tuple[float, float] = (0.0, 0.0)  # [m] the arm the profile states, taken back off the position
    vx_scale: float = 1.0
    yaw_rate_bias: float = 0.0  # [rad/s]
    vy_lag_s: float = 0.0  # [s] 0: no estimator (vy as is)
    vy_scale: float = 1.0
    vy_bias: float = 0.0  # [m/s]

    def __post_init__(self) -> None:
        if not (self.vx_scale > 0.0 and self.vy_scale > 0.0 and self.vy_lag_s >= 0.0):
            raise ValueError(f"a sensor view needs positive scales and a non-negative lag, not {self}")

    @classmethod
    def from_synth(cls, cfg: SynthConfig) -> SensorView | None:
        """The view of the recording `cfg` writes, per-drive draws at their expected values; None where it logs the truth."""
        arm = (float(cfg.ins_lever_arm[0]), float(cfg.ins_lever_arm[1]))
        declared = arm if declares_lever_arm(cfg) else (0.0, 0.0)
        off = arm == declared and not cfg.vy_estimator and cfg.vx_scale_error == 0.0 and cfg.yaw_rate_bias == 0.0
        if cfg.recording != "production" or off:
            return None
        return cls(
            lever_arm=arm,
            declared_lever_arm=declared,
            vx_scale=1.0 + float(cfg.vx_scale_error),
            yaw_rate_bias=0.0,  # the recording's bias has a seeded sign per drive: expected 0
            vy_lag_s=VY_LAG_S if cfg.vy_estimator else 0.0,
            vy_scale=float(np.mean(VY_SCALE)) if cfg.vy_estimator else 1.0,
            vy_bias=0.0,  # drawn per drive in [-VY_BIAS, VY_BIAS]: expected 0
        )

    @property
    def _arm(self) -> tuple[float, float]:
        """The arm left in the position the controllers get: the INS's less the one the profile states."""
        return (self.lever_arm[0] - self.declared_lever_arm[0], self.lever_arm[1] - self.declared_lever_arm[1])

    def measured(self, true: np.ndarray, vy_lagged: np.ndarray | float) -> np.ndarray:
        """Measured states (..., 6) of true states (..., 6) and the estimator's lagged vy (...)."""
        x, y, yaw, vx, _, r = np.moveaxis(np.asarray(true, np.float64), -1, 0)
        xm, ym = antenna_position(x, y, yaw, self._arm)  # where the recording puts the INS's point, less the arm stated
        vy = self.vy_scale * np.asarray(vy_lagged, np.float64) + self.vy_bias
        return np.stack([xm, ym, yaw, self.vx_scale * vx, vy, r + self.yaw_rate_bias], axis=-1)

    def true_state(self, measured: np.ndarray) -> np.ndarray:
        """The true state (6,) whose measurement is `measured` (6,), the estimator settled (its lagged vy = the true vy)."""
        x, y, yaw, vx, vy, r = np.asarray(measured, np.float64)[:, None]
        ax, ay = antenna_position(np.zeros(1), np.zeros(1), yaw, self._arm)  # the arm turned by the yaw (not changed by it)
        true = [x - ax, y - ay, yaw, vx / self.vx_scale, (vy - self.vy_bias) / self.vy_scale, r - self.yaw_rate_bias]
        return np.concatenate(true)

    def measured_states(self, true: np.ndarray) -> np.ndarray:
        """Measured (T, 6) of a true trajectory (T, 6), one 20 ms step apart, the estimator settled at its start."""
        est = VyEstimator(self.vy_lag_s, float(true[0, 4]))
        lagged = [est.y] + [est.step(float(v)) for v in true[1:, 4]]
        return self.measured(true, np.array(lagged))

    def measured_reference(self, ref: Reference) -> Reference:
        """A reference driven on the true plant (the hand-made course) as the car's sensors log it: its states and
        preview through one estimator, as one drive."""
        both = self.measured_states(np.vstack([ref.states, ref.preview]))
        n = len(ref.states)
        return Reference(ref.name, both[:n], both[n:], ref.controls)

    def describe(self) -> dict[str, Any]:
        """The plant entry's `sensors` (metrics.json): the maps, the choice for the per-drive draws, where it is scored."""
        return {
            "lever_arm_m": list(self.lever_arm),
            "declared_lever_arm_m": list(self.declared_lever_arm),
            "vx_scale": self.vx_scale,
            "yaw_rate_bias": self.yaw_rate_bias,
            "vy_estimator": {"lag_s": self.vy_lag_s, "scale": self.vy_scale, "bias": self.vy_bias} if self.vy_lag_s > 0.0 else None,
            "per_drive": "expected values: vy gain the middle of the recording's range, vy bias 0, yaw-rate bias 0 (seeded sign per drive)",
            "scored": SCORED,
        }


class VyEstimator:
    """The estimator's first-order lag `tau y' = u - y` on the 20 ms grid, exact where `u` is linear between steps."""

    def __init__(self, lag_s: float, settled_at: float) -> None:
        self.lag_s = float(lag_s)
        self.y = self._u = float(settled_at)
        if self.lag_s > 0.0:
            a = float(np.exp(-DT / self.lag_s))
            g = self.lag_s / DT * (1.0 - a)
            # y_k = a y_{k-1} + (1 - g) u_k + (g - a) u_{k-1}: the first-order hold's discretisation (gains sum to 1 - a)
            self._a, self._b0, self._b1 = a, 1.0 - g, g - a

    def step(self, u: float) -> float:
        """The lagged value one 20 ms step on, the input having moved linearly to `u`."""
        if self.lag_s <= 0.0:
            self.y = float(u)
        else:
            self.y = self._a * self.y + self._b0 * float(u) + self._b1 * self._u
        self._u = float(u)
        return self.y


class MeasuredPlant:
    """A plant seen through a `SensorView`: reset from a measured state, every state it returns measured."""

    def __init__(self, plant: Any, view: SensorView) -> None:
        self.plant, self.view = plant, view
        self._est = VyEstimator(view.vy_lag_s, 0.0)

    def reset(
        self, x: float, y: float, yaw: float, vx: float, vy: float = 0.0, yaw_rate: float = 0.0, *, steer_wheel: float = 0.0, pedal: float = 0.0
    ) -> np.ndarray:
        true = self.plant.reset(*self.view.true_state(np.array([x, y, yaw, vx, vy, yaw_rate])), steer_wheel=steer_wheel, pedal=pedal)
        self._est = VyEstimator(self.view.vy_lag_s, float(true[4]))
        return self.view.measured(true, self._est.y)

    def step(self, steer: float, pedal: float, duration: float = DT) -> np.ndarray:
        if abs(duration - DT) > 1e-12:  # the estimator's discretisation is the 20 ms grid's
            raise ValueError(f"a plant seen through its sensors steps {DT} s at a time, not {duration}")
        true = self.plant.step(steer, pedal, duration)
        lagged = self._est.step(float(true[4])) if np.isfinite(true[4]) else float("nan")
        return self.view.measured(true, lagged)
