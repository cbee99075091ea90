"""The car as a dynamic single-track (bicycle) model: one set of physical parameters.

`BicycleParams` is what the controllers' model of a car needs (LTV-MPC); it has no
defaults for the car itself, so nothing of one car (the synthetic SUV) can stand in
for another unsaid. Where the parameters come from is the caller's business: the
synthetic SUV's nominal values (pipeline.track), or the physics baseline fitted to
a user's car together with the mass and axle distances of its vehicle profile
(`ddk.baselines.physics.BicycleCoefficients.to_params`).

Controls: steer [rad] (steering wheel angle; road-wheel angle / steering_ratio = 1),
longitudinal pedal [-1, 1] (throttle +, brake -).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ddk.channels import DT
from ddk.errors import ConfigError

G = 9.81


class BicycleParamsError(ConfigError):
    """A bicycle parameter out of range (a ConfigError: the car a profile or a fit describes)."""


@dataclass(frozen=True)
class BicycleParams:
    mass: float  # [kg]
    iz: float  # yaw inertia [kg m^2]
    lf: float  # CoG to front axle [m]
    lr: float  # CoG to rear axle [m]
    cf: float  # front axle cornering stiffness [N/rad]
    cr: float  # rear axle cornering stiffness [N/rad]
    steering_ratio: float  # steer channel / road-wheel angle (1 when steer is the road-wheel angle)
    a_throttle: float  # [m/s^2] at pedal = +1
    a_brake: float  # [m/s^2] at pedal = -1
    drag: float  # [1/m]: a_drag = drag vx |vx|
    mu: float | None = 1.0  # road friction: axle force saturates at mu Fz; None = linear tyres
    rolling: float = 0.0  # [m/s^2] rolling resistance (while moving)
    v_min: float = 1.0  # [m/s] slip angles use max(vx, v_min) (the model is singular at standstill)

    def __post_init__(self) -> None:
        for name in ("mass", "iz", "lf", "lr", "cf", "cr", "steering_ratio", "v_min"):
            if not getattr(self, name) > 0:
                raise BicycleParamsError(f"bicycle parameter {name} must be positive, got {getattr(self, name)}")
        if self.mu is not None and not self.mu > 0:
            raise BicycleParamsError(f"bicycle parameter mu must be positive or None (linear tyres), got {self.mu}")
        for name in ("a_throttle", "a_brake", "drag", "rolling"):
            if not getattr(self, name) >= 0:
                raise BicycleParamsError(f"bicycle parameter {name} must be >= 0, got {getattr(self, name)}")

    @property
    def wheelbase(self) -> float:
        return self.lf + self.lr

    def understeer_gradient(self) -> float:
        """K [s^2/m] (rad per m/s^2): yaw-rate gain r/delta = v / (L + K v^2)."""
        return self.mass * (self.lr / self.cf - self.lf / self.cr) / self.wheelbase


def bicycle_derivative(p: BicycleParams, s: np.ndarray, u: np.ndarray, pose_scale: np.ndarray | None = None) -> np.ndarray:
    """ds/dt for states s (..., 6) = (x, y, yaw, vx, vy, yaw_rate) and controls u (..., 2); `pose_scale` (s_x, s_y):
    the body velocities times it in the position's rows only (a kinematic pose's velocity scale, ddk.pose_readout;
    None: 1, 1, the same floats)."""
    x_, y_, yaw, vx, vy, r = np.moveaxis(s, -1, 0)
    sx, sy = (1.0, 1.0) if pose_scale is None else (float(pose_scale[0]), float(pose_scale[1]))
    steer, pedal = np.moveaxis(u, -1, 0)
    delta = steer / p.steering_ratio
    ve = np.maximum(vx, p.v_min)
    alpha_f = delta - np.arctan2(vy + p.lf * r, ve)
    alpha_r = -np.arctan2(vy - p.lr * r, ve)
    if p.mu is None:
        fyf, fyr = p.cf * alpha_f, p.cr * alpha_r
    else:
        L = p.wheelbase
        fzf, fzr = p.mass * G * p.lr / L, p.mass * G * p.lf / L
        fyf = p.mu * fzf * np.tanh(p.cf * alpha_f / (p.mu * fzf))
        fyr = p.mu * fzr * np.tanh(p.cr * alpha_r / (p.mu * fzr))
    ax = p.a_throttle * np.maximum(pedal, 0.0) + p.a_brake * np.minimum(pedal, 0.0) - p.drag * vx * np.abs(vx) - p.rolling * np.tanh(vx / 0.1)
    c, s_ = np.cos(yaw), np.sin(yaw)
    return np.stack(
        [
            sx * vx * c - sy * vy * s_,
            sx * vx * s_ + sy * vy * c,
            r,
            ax + r * vy - fyf * np.sin(delta) / p.mass,
            (fyf * np.cos(delta) + fyr) / p.mass - r * vx,
            (p.lf * fyf * np.cos(delta) - p.lr * fyr) / p.iz,
        ],
        axis=-1,
    )


def bicycle_step(p: BicycleParams, s: np.ndarray, u: np.ndarray, dt: float = DT, substeps: int = 10) -> np.ndarray:
    """Integrate the nonlinear model over dt with u held (RK4): the model's own plant, for tests and checks."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = bicycle_derivative(p, s, u)
        k2 = bicycle_derivative(p, s + h / 2 * k1, u)
        k3 = bicycle_derivative(p, s + h / 2 * k2, u)
        k4 = bicycle_derivative(p, s + h * k3, u)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s
