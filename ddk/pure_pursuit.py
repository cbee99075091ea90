"""Pure Pursuit with a speed PID: the path-tracking comparator (paper Sec. V, ref. [snider2009automatic]).

It tracks the path, not the time schedule: each step it finds the reference
point nearest the vehicle (searching forward from the last one, so a path that
crosses itself is not short-cut), looks ahead by L_d = max(l_min, k_d vx) of arc
length, and steers the rear axle onto a circle through that point:

    delta = atan(2 L sin(alpha) / L_d),  alpha = bearing of the target in the vehicle frame

(steering wheel = steering_ratio * delta). The speed PID tracks the reference's
vx at the nearest point (or a constant `cruise_speed` as in the paper), output
a signed pedal in [-1, 1], with integrator clamping against wind-up. The speed
target is the reference's vx at the look-ahead point, not at the nearest one: a
reference that stops and drives on again would otherwise hold the vehicle at the
stop forever (the nearest point's speed stays 0 while the vehicle does not move).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddk.config import NonNegativeFloat, PositiveFloat, PositiveInt, config
from ddk.mpc import MpcConfigError


@dataclass(frozen=True)
class PurePursuitCar:
    """What Pure Pursuit knows of the car (its vehicle profile: lf + lr, steering_ratio, steer_range); no defaults, no other car's values."""

    wheelbase: float  # [m]
    steering_ratio: float  # steer channel / road-wheel angle (1 when steer is the road-wheel angle)
    max_steer_wheel: float  # [rad] largest |steer| command, in the steer channel's units

    def __post_init__(self) -> None:
        for name in ("wheelbase", "steering_ratio", "max_steer_wheel"):
            if not getattr(self, name) > 0:
                raise MpcConfigError(f"pure pursuit {name} must be positive, got {getattr(self, name)}")


@config(section="pure_pursuit", error=MpcConfigError)
class PurePursuitConfig:
    """Pure Pursuit's gains (params.yaml `track.pure_pursuit`; defaults: the paper's where it gives one)."""

    k_d: PositiveFloat = 0.2  # preview gain [s] (paper: 0.2)
    l_min: NonNegativeFloat = 2.0  # [m] shortest look-ahead
    kp: NonNegativeFloat = 0.5  # [1/(m/s)] pedal per speed error
    ki: NonNegativeFloat = 0.1  # [1/m]
    kd: NonNegativeFloat = 0.0  # [s/m]
    integral_limit: NonNegativeFloat = 10.0  # [m] clamp of the integrated speed error
    cruise_speed: NonNegativeFloat | None = None  # [m/s] constant target speed; None = the reference's vx
    search_window: PositiveInt = 200  # reference points searched ahead of the last nearest one
    min_spacing: NonNegativeFloat = 0.1  # [m] path points closer than this to the last kept one are dropped


class PurePursuit:
    """Stateful controller over one reference path: `step(state, dt) -> (steer_wheel, pedal)`."""

    def __init__(self, reference: np.ndarray, car: PurePursuitCar, config: PurePursuitConfig | None = None) -> None:
        """reference: (T, 6) states (x, y, yaw, vx, vy, yaw_rate) along the path, T >= 2; config None = the defaults."""
        config = PurePursuitConfig() if config is None else config
        ref = np.asarray(reference, dtype=np.float64)
        if ref.ndim != 2 or ref.shape[0] < 2 or ref.shape[1] < 4 or not np.all(np.isfinite(ref[:, :4])):
            raise MpcConfigError(f"pure pursuit needs a finite (T >= 2, 6) reference, got shape {ref.shape}")
        # Thin the path by distance: at standstill the recorded positions jitter (sensor noise),
        # and summing that jitter would add metres of arc length where the vehicle does not move,
        # so the look-ahead would land on the stop and the speed target stay 0 (a stall).
        keep = [0]
        for i in range(1, len(ref)):
            if np.hypot(*(ref[i, :2] - ref[keep[-1], :2])) >= config.min_spacing:
                keep.append(i)
        if len(keep) < 2:
            keep.append(len(ref) - 1)
        ref = ref[keep]
        self.ref, self.cfg, self.car = ref, config, car
        seg = np.hypot(np.diff(ref[:, 0]), np.diff(ref[:, 1]))
        self.s = np.concatenate([[0.0], np.cumsum(seg)])  # arc length at each point
        self.nearest = 0
        self._integral = 0.0
        self._prev_err: float | None = None

    def reset(self) -> None:
        self.nearest, self._integral, self._prev_err = 0, 0.0, None

    def _find_nearest(self, x: float, y: float) -> int:
        lo = self.nearest
        hi = min(len(self.ref), lo + self.cfg.search_window)
        d = np.hypot(self.ref[lo:hi, 0] - x, self.ref[lo:hi, 1] - y)
        self.nearest = lo + int(np.argmin(d))
        return self.nearest

    def target_point(self, x: float, y: float, vx: float) -> tuple[np.ndarray, float]:
        """The look-ahead point (2,) on the path (interpolated in arc length) and L_d."""
        i = self._find_nearest(x, y)
        ld = max(self.cfg.l_min, self.cfg.k_d * max(vx, 0.0))
        s_t = self.s[i] + ld
        if s_t >= self.s[-1]:  # past the end: aim along the last segment's extension
            d = self.ref[-1, :2] - self.ref[-2, :2]
            d = d / max(np.hypot(*d), 1e-9)
            return self.ref[-1, :2] + d * (s_t - self.s[-1]), ld
        return np.array([np.interp(s_t, self.s, self.ref[:, 0]), np.interp(s_t, self.s, self.ref[:, 1])]), ld

    def step(self, state: np.ndarray, dt: float) -> tuple[float, float]:
        x, y, yaw, vx = (float(v) for v in np.asarray(state, dtype=np.float64)[:4])
        cfg = self.cfg
        target, ld = self.target_point(x, y, vx)
        dx, dy = target[0] - x, target[1] - y
        # bearing of the target in the vehicle frame; the actual distance is the chord of the arc
        alpha = np.arctan2(dy, dx) - yaw
        alpha = (alpha + np.pi) % (2 * np.pi) - np.pi
        dist = max(np.hypot(dx, dy), 1e-6)
        delta = np.arctan2(2.0 * self.car.wheelbase * np.sin(alpha), dist)
        steer = float(np.clip(self.car.steering_ratio * delta, -self.car.max_steer_wheel, self.car.max_steer_wheel))

        v_ref = cfg.cruise_speed if cfg.cruise_speed is not None else float(np.interp(self.s[self.nearest] + ld, self.s, self.ref[:, 3]))
        err = v_ref - vx
        deriv = 0.0 if self._prev_err is None or dt <= 0 else (err - self._prev_err) / dt
        self._prev_err = err
        integral = float(np.clip(self._integral + err * dt, -cfg.integral_limit, cfg.integral_limit))
        raw = cfg.kp * err + cfg.ki * integral + cfg.kd * deriv
        pedal = float(np.clip(raw, -1.0, 1.0))
        if pedal == raw or np.sign(err) != np.sign(raw):  # clamp: do not integrate into saturation
            self._integral = integral
        return steer, pedal
