"""Physics baseline: a dynamic single-track (bicycle) model with linear tyres.

State (x, y, yaw, vx, vy, yaw_rate) in the window's vehicle frame, controls
(steer, u2): steer is the steering wheel angle, the road-wheel angle is
delta = steer / steering_ratio; u2 is the pedal (or acceleration command).

    x'   = vx cos(yaw) - vy sin(yaw)         y' = vx sin(yaw) + vy cos(yaw)
    yaw' = r
    vx'  =  vy r + k_pos max(u2, 0) + k_neg min(u2, 0) - c_d vx|vx| - c_r
    vy'  = -vx r + a_delta delta + (a_v vy + a_r r) / vx
    r'   =         b_delta delta + (b_v vy + b_r r) / vx

The lateral/yaw lines are the linear-tyre bicycle (small angles, cos(delta) = 1):
with slip angles alpha_f = delta - (vy + lf r)/vx, alpha_r = -(vy - lr r)/vx,
m (vy' + vx r) = Cf alpha_f + Cr alpha_r and Iz r' = lf Cf alpha_f - lr Cr alpha_r,
so a_delta = Cf/m, a_v = -(Cf + Cr)/m, a_r = (lr Cr - lf Cf)/m,
b_delta = lf Cf/Iz, b_v = (lr Cr - lf Cf)/Iz, b_r = -(lf^2 Cf + lr^2 Cr)/Iz.

Fitting is bounded linear least squares on finite-difference accelerations:
the difference quotient (v[k+1] - v[k]) / dt is regressed on the right-hand
side evaluated at the step's midpoint state with the step's (zero-order-held)
control, which is second-order accurate in dt. Two lateral variants:
- lf and lr given (config): the four physical groups Cf/m, Cr/m, lf Cf/Iz,
  lr Cr/Iz are fitted (the steering ratio then matters);
- lf, lr unset: the six coefficients above are fitted freely (identifiable
  groups; no geometry needed, the steering ratio is absorbed in a_delta, b_delta),
  through the same four groups plus a_r and b_r (a linear change of variables).
`refine` then polishes that fit by the simulation error over short segments through the model's own
steps (`_refine`); with lf, lr given it fits one yaw inertia (Cf/m, Cr/m, m/Iz), so the two yaw groups
are one car's.
The four groups are cornering stiffnesses over mass or inertia: each is bounded
below by 0 (and b_r above by 0), so a fitted model is a car by construction
(Cf, Cr, Iz positive). Where the unconstrained optimum is inside the bounds it is
the answer unchanged; where a group ends on its bound of 0, the data (with this
geometry) are best explained by a car without that axle's tyre force or with an
infinite yaw inertia: they do not identify the car, and `summary["identification"]`
says so (`identified: false`, which groups, why); `pipeline.track` then builds no
identified plant from it.

Low speed: the 1/vx terms blow up as vx -> 0. Below `v_min` the lateral state
(vy, r) is set to its quasi-static value, the solution of vy' = r' = 0 for the
current vx and delta, which tends to the kinematic bicycle (r = vx delta / L)
as vx -> 0. The lateral time constants there are far shorter than a step, so the
dynamic state is already close to it when the switch happens. Forward driving
only: vx is clipped at 0 (a braking car stops, it does not reverse).

The car's own parameters (steering ratio, axle distances, mass) come from its
vehicle profile (pipeline.baselines reads it); nothing defaults to another car.
A fitted model is checked for plausibility (`plausibility`: positive cornering
stiffnesses, an understeer gradient in a sane range, a stable lateral mode), and
`BicyclePlant` drives it in closed loop: the *identified plant* of a car whose true
plant is unknown.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ddk.baselines._io import check_inputs, read_config, write_config
from ddk.baselines.plausibility import plausibility
from ddk.bicycle import BicycleParams
from ddk.channels import DT
from ddk.errors import ConfigError, ModelFileError
from ddk.modelfile import CONFIG
from ddk.pose_readout import SCALE_STEPS, fit_velocity_scale, scale_windows
from ddk.predictor import Predictor, Spectral, Summarised

KIND = "physics"
FORMAT_VERSION = 1

PARAMETER_NAMES: tuple[str, ...] = (
    "a_delta",
    "a_v",
    "a_r",
    "b_delta",
    "b_v",
    "b_r",
    "k_pos",
    "k_neg",
    "c_d",
    "c_r",
)


def _whole(v: object) -> bool:
    """An int (not a bool, nor a float such as 10.0, which range() and the segment shapes refuse later with a
    traceback instead of this config's error)."""
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass(frozen=True)
class PhysicsConfig:
    steering_ratio: float | None = None  # steer channel / road-wheel angle (1.0 if steer is road-wheel); from the profile
    lf: float | None = None  # [m] CoG to front axle; with lr: fit the 4 physical groups
    lr: float | None = None  # [m] CoG to rear axle
    mass: float | None = None  # [kg] (plausibility in N/rad and the physical parameters; optional)
    v_min: float = 1.0  # [m/s] below this the lateral state is quasi-static (see module doc)
    fit_min_speed: float = 3.0  # [m/s] samples slower than this are left out of the fit (1/vx noise)
    substeps: int = 4  # RK4 substeps per 20 ms step
    refine: bool = True  # polish the finite-difference fit by simulation error over short segments (see _refine)
    refine_steps: int = 10  # steps per refinement segment (0.2 s; see _refine and docs/2026-12-24-physics-fit-sensors.md)
    refine_max_samples: int = 50_000  # segment steps in all, evenly thinned beyond this, to bound the refinement's cost
    dt: float = DT

    def __post_init__(self) -> None:
        if self.steering_ratio is not None and not self.steering_ratio > 0:
            raise ConfigError(f"steering_ratio must be positive, got {self.steering_ratio}")
        if self.mass is not None and not self.mass > 0:
            raise ConfigError(f"mass must be positive, got {self.mass}")
        if (self.lf is None) != (self.lr is None):
            raise ConfigError("give both lf and lr, or neither")
        if self.lf is not None and self.lr is not None and not (self.lf > 0 and self.lr > 0):
            raise ConfigError(f"lf and lr must be positive, got {self.lf}, {self.lr}")
        if not (self.v_min > 0 and self.fit_min_speed >= self.v_min):
            raise ConfigError(f"need 0 < v_min <= fit_min_speed, got {self.v_min}, {self.fit_min_speed}")
        if not _whole(self.substeps) or self.substeps < 1:
            raise ConfigError(f"substeps must be a positive integer, got {self.substeps}")
        if not self.dt > 0:
            raise ConfigError(f"dt must be positive, got {self.dt}")
        if not _whole(self.refine_steps) or self.refine_steps < 1:
            raise ConfigError(f"refine_steps must be a positive integer, got {self.refine_steps}")
        if not _whole(self.refine_max_samples) or self.refine_max_samples < 100:
            raise ConfigError(f"refine_max_samples must be an integer >= 100, got {self.refine_max_samples}")


@dataclass(frozen=True)
class BicycleCoefficients:
    """The fitted model's coefficients (module doc); `to_params` turns them into the car's physical
    parameters (ddk.bicycle.BicycleParams) given its mass and axle distances."""

    a_delta: float
    a_v: float
    a_r: float
    b_delta: float
    b_v: float
    b_r: float
    k_pos: float  # [m/s^2 per unit u2] traction gain for u2 > 0
    k_neg: float  # [m/s^2 per unit u2] brake gain for u2 < 0
    c_d: float  # [1/m] aerodynamic drag / m
    c_r: float  # [m/s^2] rolling resistance

    @classmethod
    def from_physical(
        cls, cf_m: float, cr_m: float, lfcf_iz: float, lrcr_iz: float, lf: float, lr: float, k_pos: float, k_neg: float, c_d: float, c_r: float
    ) -> BicycleCoefficients:
        """From the physical groups Cf/m, Cr/m, lf Cf/Iz, lr Cr/Iz and the axle distances."""
        return cls(
            a_delta=cf_m,
            a_v=-(cf_m + cr_m),
            a_r=lr * cr_m - lf * cf_m,
            b_delta=lfcf_iz,
            b_v=lrcr_iz - lfcf_iz,
            b_r=-(lf * lfcf_iz + lr * lrcr_iz),
            k_pos=k_pos,
            k_neg=k_neg,
            c_d=c_d,
            c_r=c_r,
        )

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in dataclasses.asdict(self).items()}

    def groups(self) -> dict[str, float]:
        """Cf/m, Cr/m, lf Cf/Iz, lr Cr/Iz read back from the coefficients (exact for a 4-group fit; for the
        free form they hold where the steering ratio is right)."""
        cf_m = self.a_delta
        return {"cf_m": cf_m, "cr_m": -self.a_v - cf_m, "lfcf_iz": self.b_delta, "lrcr_iz": self.b_v + self.b_delta}

    def to_params(self, mass: float, lf: float, lr: float, steering_ratio: float, v_min: float = 1.0) -> BicycleParams:
        """The car's physical parameters: Cf = m Cf/m, Cr = m Cr/m, Iz from the two yaw groups (their
        geometric mean: lf Cf / (lf Cf/Iz) and lr Cr / (lr Cr/Iz) are equal for an exact fit); linear tyres."""
        g = self.groups()
        cf, cr = mass * g["cf_m"], mass * g["cr_m"]
        iz_f, iz_r = lf * cf / g["lfcf_iz"], lr * cr / g["lrcr_iz"]
        iz = float(np.sqrt(iz_f * iz_r)) if iz_f > 0 and iz_r > 0 else float("nan")
        return BicycleParams(
            mass=mass, iz=iz, lf=lf, lr=lr, cf=cf, cr=cr, steering_ratio=steering_ratio,
            a_throttle=self.k_pos, a_brake=self.k_neg, drag=self.c_d, mu=None, rolling=self.c_r, v_min=v_min,
        )  # fmt: skip


def _quasi_static(p: BicycleCoefficients, vx: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vy, r) with vy' = r' = 0 at speed vx and road-wheel angle delta (times vx: no 1/vx)."""
    m11, m12 = p.a_v, p.a_r - vx**2
    m21, m22 = p.b_v, p.b_r
    r1, r2 = -vx * delta * p.a_delta, -vx * delta * p.b_delta
    det = m11 * m22 - m12 * m21
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    vy = np.where(ok, (r1 * m22 - m12 * r2) / det, 0.0)
    r = np.where(ok, (m11 * r2 - r1 * m21) / det, 0.0)
    return vy, r


def _derivative(
    p: BicycleCoefficients, s: np.ndarray, delta: np.ndarray, u2: np.ndarray, v_min: float, scale: np.ndarray | None = None
) -> np.ndarray:
    """ds/dt, s (B, 6); lateral derivatives are zero where |vx| < v_min (held quasi-static there). `scale`
    (s_x, s_y): the body velocities times it in the position's derivative only (the pose's velocity scale)."""
    psi, vx, vy, r = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    slow = np.abs(vx) < v_min
    inv_vx = 1.0 / np.where(slow, v_min, vx)
    c, sn = np.cos(psi), np.sin(psi)
    ax = vy * r + p.k_pos * np.maximum(u2, 0) + p.k_neg * np.minimum(u2, 0) - p.c_d * vx * np.abs(vx) - p.c_r
    # A stopped car is held by its brakes and resistance: they cannot drive it backwards.
    ax = np.where((vx <= 0) & (ax < 0), 0.0, ax)
    vx_fwd = np.maximum(vx, 0.0)  # RK4 stages may overshoot below 0 near a stop
    sx, sy = (1.0, 1.0) if scale is None else (float(scale[0]), float(scale[1]))  # x 1.0: the same floats
    d = np.empty_like(s)
    d[:, 0] = sx * vx_fwd * c - sy * vy * sn
    d[:, 1] = sx * vx_fwd * sn + sy * vy * c
    d[:, 2] = r
    d[:, 3] = ax
    d[:, 4] = np.where(slow, 0.0, -vx * r + p.a_delta * delta + (p.a_v * vy + p.a_r * r) * inv_vx)
    d[:, 5] = np.where(slow, 0.0, p.b_delta * delta + (p.b_v * vy + p.b_r * r) * inv_vx)
    return d


def _settle(p: BicycleCoefficients, s: np.ndarray, delta: np.ndarray, v_min: float) -> None:
    """In place: forward driving only; slow rows get their quasi-static lateral state."""
    s[:, 3] = np.maximum(s[:, 3], 0.0)
    slow = np.abs(s[:, 3]) < v_min
    if slow.any():
        vy, r = _quasi_static(p, s[slow, 3], delta[slow])
        s[slow, 4], s[slow, 5] = vy, r


def _step(
    p: BicycleCoefficients, s: np.ndarray, delta: np.ndarray, u2: np.ndarray, cfg: PhysicsConfig, scale: np.ndarray | None = None
) -> np.ndarray:
    """One dt step (RK4, cfg.substeps substeps) with delta, u2 held; s (B, 6) -> (B, 6); `scale` as `_derivative`'s."""
    h = cfg.dt / cfg.substeps
    s = s.copy()
    _settle(p, s, delta, cfg.v_min)
    for _ in range(cfg.substeps):
        k1 = _derivative(p, s, delta, u2, cfg.v_min, scale)
        k2 = _derivative(p, s + h / 2 * k1, delta, u2, cfg.v_min, scale)
        k3 = _derivative(p, s + h / 2 * k2, delta, u2, cfg.v_min, scale)
        k4 = _derivative(p, s + h * k3, delta, u2, cfg.v_min, scale)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        _settle(p, s, delta, cfg.v_min)
    return s


class BicycleModel(Predictor, Spectral, Summarised):
    kind: str = KIND

    def __init__(
        self, params: BicycleCoefficients, config: PhysicsConfig, vx_ref: float, summary: dict | None = None, pose_scale: np.ndarray | None = None
    ) -> None:
        self.params = params
        self.config = config
        self.vx_ref = float(vx_ref)  # speed of the linearisation behind `eigenvalues`
        self.summary = dict(summary or {})
        # (s_x, s_y) on the body velocities in the pose's integral (`fit(pose_scale=True)`, as DDK's
        # train.pose_scale: the same chance); None: the velocities as they are
        self.pose_scale = None if pose_scale is None else np.asarray(pose_scale, dtype=np.float64).reshape(2)

    @property
    def history(self) -> int:
        return 1

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        s0, controls = check_inputs(states, controls)
        cfg = self.config
        out = np.empty((s0.shape[0], controls.shape[1] + 1, 6))
        out[:, 0] = s0
        s = s0.copy()
        for k in range(controls.shape[1]):
            s = _step(self.params, s, controls[:, k, 0] / cfg.steering_ratio, controls[:, k, 1], cfg, self.pose_scale)
            out[:, k + 1] = s
        return out

    @property
    def eigenvalues(self) -> np.ndarray:
        """Discrete-time (dt) eigenvalues of the linearisation about straight driving at vx_ref.

        Order: x, y, yaw (integrators, 1), vx (drag), then the lateral pair (vy, r).
        """
        p, v = self.params, self.vx_ref
        lat = np.array([[p.a_v / v, p.a_r / v - v], [p.b_v / v, p.b_r / v]])
        cont = np.concatenate([np.zeros(3), [-2 * p.c_d * v], np.linalg.eigvals(lat)]).astype(complex)
        return np.exp(cont * self.config.dt)

    def save(self, directory: Path) -> None:
        eig = self.eigenvalues
        write_config(
            Path(directory),
            {
                "kind": KIND,
                "format_version": FORMAT_VERSION,
                "config": dataclasses.asdict(self.config),
                "parameters": self.params.as_dict(),
                "vx_ref": self.vx_ref,
                "eigenvalues": {"real": eig.real.tolist(), "imag": eig.imag.tolist(), "modulus": np.abs(eig).tolist()},
                "training": self.summary,
                **({"pose_scale": self.pose_scale.tolist()} if self.pose_scale is not None else {}),
            },
        )


GROUPS: tuple[str, ...] = ("cf_m", "cr_m", "lfcf_iz", "lrcr_iz")  # stiffness groups, each >= 0 (module doc)
VY_LAG_START, VY_LAG_MAX = 0.05, 1.0  # [s] the logged vy's lag behind the car's, fitted in the refinement (_refine)
_AT_BOUND = 1e-9  # a group within this fraction of the largest group's size of its bound of 0 is on it


def _bounded_lstsq(X: np.ndarray, y: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """min |X c - y| with lower <= c <= upper (scipy's lsq_linear): (c, rms residual, active bound mask).

    lsq_linear returns the unconstrained least-squares solution itself where it is inside the bounds."""
    from scipy.optimize import lsq_linear

    sol = lsq_linear(X, y, bounds=(lower, upper))
    return sol.x, float(np.sqrt(np.mean(sol.fun**2))), np.asarray(sol.active_mask) != 0


def _lateral_names(free: bool) -> tuple[str, ...]:
    """The lateral parameters the fit and the refinement move: the four groups (+ a_r, b_r for the free form)."""
    return GROUPS + (("a_r", "b_r") if free else ())


def _lateral_bounds(free: bool) -> tuple[np.ndarray, np.ndarray]:
    lower = np.array([0.0, 0.0, 0.0, 0.0] + ([-np.inf, -np.inf] if free else []))
    upper = np.array([np.inf] * 4 + ([np.inf, 0.0] if free else []))  # b_r = -(lf^2 Cf + lr^2 Cr)/Iz <= 0
    return lower, upper


def _coefficients(lat: np.ndarray, lon: np.ndarray, config: PhysicsConfig) -> BicycleCoefficients:
    """Coefficients from the lateral parameters (`_lateral_names`) and (k_pos, k_neg, c_d, c_r)."""
    cf_m, cr_m, lfcf_iz, lrcr_iz = (float(v) for v in lat[:4])
    if config.lf is not None and config.lr is not None:
        return BicycleCoefficients.from_physical(cf_m, cr_m, lfcf_iz, lrcr_iz, config.lf, config.lr, *(float(v) for v in lon))
    a_r, b_r = float(lat[4]), float(lat[5])
    return BicycleCoefficients(cf_m, -(cf_m + cr_m), a_r, lfcf_iz, lrcr_iz - lfcf_iz, b_r, *(float(v) for v in lon))


def _segments(episodes: Sequence[tuple[np.ndarray, np.ndarray]], config: PhysicsConfig) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping runs of refine_steps steps, every row faster than fit_min_speed: states (S, L+1, 6), controls (S, L, 2).

    Evenly thinned to at most refine_max_samples steps in all, to bound the refinement's cost."""
    n = config.refine_steps
    states_out, controls_out = [], []
    for states, controls in episodes:
        states, controls = np.asarray(states, float), np.asarray(controls, float)
        fast = states[:, 3] > config.fit_min_speed
        start = 0
        while start + n < len(states):
            bad = np.flatnonzero(~fast[start : start + n + 1])
            if bad.size:  # restart after the slow row: a segment is simulated from its first row only
                start += int(bad[-1]) + 1
                continue
            states_out.append(states[start : start + n + 1])
            controls_out.append(controls[start : start + n])
            start += n
    if not states_out:
        return np.empty((0, n + 1, 6)), np.empty((0, n, 2))
    s, u = np.stack(states_out), np.stack(controls_out)
    keep = max(1, config.refine_max_samples // n)
    if len(s) > keep:
        idx = np.linspace(0, len(s) - 1, keep).astype(int)
        s, u = s[idx], u[idx]
    return s, u


DIVERGED = 1e6  # [weighted residual] what a diverging simulation scores in the refinement


def _refine(
    lat: np.ndarray, lon: np.ndarray, seg_states: np.ndarray, seg_controls: np.ndarray, config: PhysicsConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict]:
    """Minimise the simulation error of (vx, vy, r) over short segments through the model's own RK4 steps.

    The finite-difference fit carries an O(dt^2) bias (the difference quotient is the step's mean
    acceleration, the regressors are midpoint values), which the near-collinear lateral regressors
    amplify; a fit through the model's own steps has none beyond the integrator's. Three choices make it
    hold on a real car's logs (issue 26, docs/2026-12-24-physics-fit-sensors.md):

    - Segments of refine_steps steps, each simulated from its first measured row, scored at every later
      row. Not one step: a logged vy's noise (0.02 to 0.05 m/s) is larger than its change in 20 ms, so a
      one-step fit gains most by dynamics that cancel the start row's noise within the step (over-damped
      lateral modes). Over several steps the dynamics' share of the error grows and that gain does not.
    - With lf, lr known, one yaw inertia: the parameters are Cf/m, Cr/m and m/Iz, so lf Cf/Iz and lr Cr/Iz
      come from the same Iz and the fit is a car by construction. Four free groups let a lagging vy
      (an estimator's) pull Cf/m to 0 while the yaw rate, measured directly, keeps lf Cf/Iz: two cars in one.
    - The logged vy is compared through a first-order lag whose time constant is fitted with the car (0 to
      VY_LAG_MAX s; `vy_lag_s` in the record): no sensor measures vy, an estimator gives it late, and a fit
      that took the late vy for the state would bend the tyres to explain the delay. The model itself predicts
      the car's vy (its pose integrates that); the lag is the log's, not the car's. Each segment starts both
      the car's and the lagged vy at the logged value, so the fitted lag reads short of the estimator's.

    Bounds as the linear fit's. Returns the lateral groups (`_lateral_names`) and longitudinal
    parameters, the lateral active-bound mask (None where the refinement was not used) and its record.
    """
    from scipy.optimize import least_squares

    if len(seg_states) == 0:
        return lat, lon, None, {"used": False, "message": f"no run of {config.refine_steps} steps above fit_min_speed"}
    s0 = seg_states[:, 0].copy()
    s0[:, :3] = 0.0  # poses do not influence velocities
    target = seg_states[:, 1:, 3:]  # (S, L, 3)
    delta, u2 = seg_controls[:, :, 0] / config.steering_ratio, seg_controls[:, :, 1]
    weight = 1.0 / np.maximum((target - seg_states[:, :1, 3:]).std(axis=(0, 1)), 1e-9)  # per-channel change scale over a segment
    lf, lr = config.lf, config.lr
    if lf is not None and lr is not None:
        # m/Iz from the linear fit's two yaw groups (their geometric mean, or the one that is positive)
        rho = [g / (arm * c) for g, arm, c in ((lat[2], lf, lat[0]), (lat[3], lr, lat[1])) if c > 0 and g > 0]
        xl0 = np.array([lat[0], lat[1], float(np.exp(np.mean(np.log(rho)))) if rho else 1.0])
        lat_lo, lat_hi = np.zeros(3), np.full(3, np.inf)

        def groups(x: np.ndarray) -> np.ndarray:
            return np.array([x[0], x[1], lf * x[0] * x[2], lr * x[1] * x[2]])

        def groups_at_bound(active: np.ndarray) -> np.ndarray:  # Cf/m = 0 puts lf Cf/Iz there too; m/Iz = 0 both yaw groups
            return np.array([active[0], active[1], active[0] | active[2], active[1] | active[2]])
    else:
        xl0 = lat
        lat_lo, lat_hi = _lateral_bounds(True)

        def groups(x: np.ndarray) -> np.ndarray:
            return x

        def groups_at_bound(active: np.ndarray) -> np.ndarray:
            return active

    nx = len(xl0)
    lower, upper = np.concatenate([lat_lo, np.zeros(4), [0.0]]), np.concatenate([lat_hi, np.full(4, np.inf), [VY_LAG_MAX]])

    def simulated(x: np.ndarray) -> np.ndarray:
        p = _coefficients(groups(x[:nx]), x[nx:-1], config)
        a = float(np.exp(-config.dt / x[-1])) if x[-1] > 0 else 0.0  # the logged vy's first-order lag over one step
        s, out = s0, np.empty_like(target)
        w = s0[:, 4]  # the logged vy: the lag's state starts at the logged value
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging candidate is scored, not warned about
            for k in range(target.shape[1]):
                s = _step(p, s, delta[:, k], u2[:, k], config)
                w = a * w + (1.0 - a) * s[:, 4]
                out[:, k, 0], out[:, k, 1], out[:, k, 2] = s[:, 3], w, s[:, 5]  # as logged
            return ((out - target) * weight).ravel()

    def residual(x: np.ndarray) -> np.ndarray:
        # A candidate whose simulation diverges gets a large finite residual, so that the trust region shrinks
        # away from it instead of the solver stopping on a non-finite value.
        return np.clip(np.nan_to_num(simulated(x), nan=DIVERGED, posinf=DIVERGED, neginf=-DIVERGED), -DIVERGED, DIVERGED)

    x0 = np.concatenate([xl0, lon, [VY_LAG_START]])
    first = simulated(x0)
    if not np.all(np.isfinite(first)):
        # the linear fit's own car diverges over a segment (a geometry that is not this car's, say): nothing to polish
        return lat, lon, None, {"used": False, "message": "the linear fit's simulation diverges over a segment"}
    r0 = float(np.sqrt(np.mean(first**2)))
    # x0 is inside the bounds (the linear fit's are the same) and its residuals finite (above): scipy starts from it
    sol = least_squares(residual, x0, x_scale=np.maximum(np.abs(x0), 1e-6), bounds=(lower, upper), method="trf")
    r1 = float(np.sqrt(np.mean(sol.fun**2)))
    if not (sol.success and np.all(np.isfinite(sol.x)) and r1 <= r0):
        return lat, lon, None, {"used": False, "message": str(sol.message), "rms_before": r0}
    # rms_before: the linear fit's parameters, with the lag at VY_LAG_START
    record = {
        "used": True, "segments": int(len(seg_states)), "steps": int(config.refine_steps), "one_yaw_inertia": nx == 3,
        "vy_lag_s": float(sol.x[-1]), "evaluations": int(sol.nfev), "rms_before": r0, "rms_after": r1,
    }  # fmt: skip
    return groups(sol.x[:nx]), sol.x[nx:-1], groups_at_bound(np.asarray(sol.active_mask[:nx]) != 0), record


def identification(lat: np.ndarray, at_bound: np.ndarray, geometry: bool) -> dict[str, Any]:
    """Whether the fit identifies a car: no stiffness group on its bound of 0 (module doc).

    {identified, at_bound: [group names], why: one line ("" when identified)}."""
    scale = float(np.max(np.abs(lat[:4]))) if np.any(lat[:4]) else 1.0
    names = [g for i, g in enumerate(GROUPS) if bool(at_bound[i]) or not lat[i] > _AT_BOUND * scale]
    if not names:
        return {"identified": True, "at_bound": [], "why": ""}
    cause = "too little lateral excitation, or the profile's lf, lr are not this car's" if geometry else "too little lateral excitation"
    return {
        "identified": False,
        "at_bound": names,
        "why": f"the fitted {', '.join(names)} ended on the bound 0 (the data fit best a car without that tyre force or "
        f"yaw inertia): the training data do not identify this car's plant ({cause})",
    }


def fit(episodes: Sequence[tuple[np.ndarray, np.ndarray]], config: PhysicsConfig, pose_scale: bool = False) -> BicycleModel:
    """Fit on training episodes, each (states (T, 6), controls (T, 2)) at step config.dt.

    Control row k is held over step k -> k+1 (the Predictor convention). Frames
    do not matter: only velocities enter the fit. `pose_scale`: then the pose's velocity scale
    (s_x, s_y) on the fitted car's own predictions of the training windows (`_fit_pose_scale`).
    """
    t0 = time.perf_counter()
    if config.steering_ratio is None:
        raise ConfigError("the steering ratio is unknown (the vehicle profile's vehicle.steering_ratio, or steer_is: road_wheel)")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("vx", "vy", "r", "delta", "u2", "dvx", "dvy", "dr")}
    for states, controls in episodes:
        states, controls = np.asarray(states, float), np.asarray(controls, float)
        if len(states) < 2:
            continue
        mid = (states[1:] + states[:-1]) / 2
        diff = np.diff(states, axis=0) / config.dt
        for key, val in (
            ("vx", mid[:, 3]),
            ("vy", mid[:, 4]),
            ("r", mid[:, 5]),
            ("delta", controls[:-1, 0] / config.steering_ratio),
            ("u2", controls[:-1, 1]),
            ("dvx", diff[:, 3]),
            ("dvy", diff[:, 4]),
            ("dr", diff[:, 5]),
        ):
            cols[key].append(val)
    if not cols["vx"]:
        raise ValueError("no episode with at least two samples to fit the physics model on")
    d = {k: np.concatenate(v) for k, v in cols.items()}
    keep = d["vx"] > config.fit_min_speed
    n_fit = int(keep.sum())
    if n_fit < 50:
        raise ValueError(f"only {n_fit} samples faster than fit_min_speed={config.fit_min_speed} m/s; need >= 50")
    d = {k: v[keep] for k, v in d.items()}
    vx, vy, r, delta, u2 = d["vx"], d["vy"], d["r"], d["delta"], d["u2"]

    lon_X = np.stack([np.maximum(u2, 0), np.minimum(u2, 0), -vx * np.abs(vx), -np.ones_like(vx)], axis=1)
    # Gains, drag and rolling resistance are non-negative: a car whose powertrain is not linear in
    # the pedal would otherwise get negative drag (an unstable vx pole) from unconstrained least squares.
    from scipy.optimize import lsq_linear

    lon = lsq_linear(lon_X, d["dvx"] - vy * r, bounds=(0.0, np.inf))  # the unconstrained solution where it is feasible
    k_pos, k_neg, c_d, c_r = lon.x
    lon_rms = float(np.sqrt(np.mean(lon.fun**2)))
    y_lat, y_yaw = d["dvy"] + vx * r, d["dr"]
    geometry = config.lf is not None and config.lr is not None  # both or neither (PhysicsConfig checks)
    if geometry:
        assert config.lf is not None and config.lr is not None
        alpha_f = delta - (vy + config.lf * r) / vx
        alpha_r = -(vy - config.lr * r) / vx
        X_lat, X_yaw = np.stack([alpha_f, alpha_r], axis=1), np.stack([alpha_f, -alpha_r], axis=1)
    else:
        slip = delta - vy / vx
        X_lat = np.stack([slip, -vy / vx, r / vx], axis=1)  # cf_m, cr_m, a_r
        X_yaw = np.stack([slip, vy / vx, r / vx], axis=1)  # lfcf_iz, lrcr_iz, b_r
    lo, hi = _lateral_bounds(not geometry)
    i_lat, i_yaw = [0, 1] + ([4] if not geometry else []), [2, 3] + ([5] if not geometry else [])
    c_lat, lat_rms, act_lat = _bounded_lstsq(X_lat, y_lat, lo[i_lat], hi[i_lat])
    c_yaw, yaw_rms, act_yaw = _bounded_lstsq(X_yaw, y_yaw, lo[i_yaw], hi[i_yaw])
    lat = np.empty(len(lo))
    lat[i_lat], lat[i_yaw] = c_lat, c_yaw
    at_bound = np.zeros(len(lo), dtype=bool)
    at_bound[i_lat], at_bound[i_yaw] = act_lat, act_yaw
    lon_x = np.array([k_pos, k_neg, c_d, c_r])
    if not np.all(np.isfinite(np.concatenate([lat, lon_x]))):
        raise ValueError("physics fit produced non-finite parameters (degenerate training data)")
    linear_groups = {g: float(v) for g, v in zip(GROUPS, lat)}
    refined = None
    if config.refine:
        seg_states, seg_controls = _segments(episodes, config)
        lat, lon_x, refined_bound, refined = _refine(lat, lon_x, seg_states, seg_controls, config)
        if refined_bound is not None:  # the refinement's own optimum decides (it may leave the linear fit's bound)
            at_bound = refined_bound
    params = _coefficients(lat, lon_x, config)
    physical = {g: float(v) for g, v in zip(GROUPS, lat)} if geometry else {}
    model = BicycleModel(params, config, vx_ref=float(np.median(vx)))
    summary = {
        "plausibility": plausibility(model),
        "samples": n_fit,
        "samples_below_fit_min_speed": int((~keep).sum()),
        "residual_rms": {"vx_dot": lon_rms, "vy_dot": lat_rms, "yaw_rate_dot": yaw_rms},
        "physical_groups": physical,
        "linear_fit_groups": linear_groups,
        "identification": identification(lat, at_bound, geometry),
        "refinement": refined,
        "fit_seconds": time.perf_counter() - t0,
    }
    if pose_scale:
        try:
            model.pose_scale, summary["pose_scale"] = _fit_pose_scale(model, episodes)
        except ValueError as exc:  # too short or too straight to tell: the velocities as they are, and why
            summary["pose_scale"] = {"scale": None, "not_fitted": str(exc)}
        summary["fit_seconds"] = time.perf_counter() - t0
    model.summary = summary
    return model


def _fit_pose_scale(model: BicycleModel, episodes: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, dict]:
    """The pose's velocity scale (`ddk.pose_readout.fit_velocity_scale`) on the model's predictions of
    the training episodes' 2 s windows (`ddk.pose_readout.scale_windows`): the predicted velocities'
    kinematic position against the logged one; beside it the position RMSE of the model's own
    predictions (its RK4 pose) without and with the scale."""
    true, ctrl = scale_windows(episodes)
    pred = model.predict(true[:, :1], ctrl)
    scale = fit_velocity_scale(pred, true)
    scaled = BicycleModel(model.params, model.config, model.vx_ref, pose_scale=scale).predict(true[:, :1], ctrl)
    rmse = {
        name: float(np.sqrt(np.mean(np.sum((p[:, 1:, :2] - true[:, 1:, :2]) ** 2, axis=-1)))) for name, p in (("unscaled", pred), ("scaled", scaled))
    }
    return scale, {"scale": scale.tolist(), "windows": len(true), "horizon_steps": SCALE_STEPS, "position_rmse_m": rmse}


class BicyclePlant:
    """A fitted bicycle model as a closed-loop plant (the interface of pipeline.synth's SuvPlant):
    `reset(x, y, yaw, vx, vy, yaw_rate) -> state`, `step(steer, pedal, duration) -> state`.

    It is what a user's car is tracked against when its true plant is unknown: the
    *identified plant*. The pedal is clipped to `pedal_range` (the car's actuator range).
    """

    def __init__(self, model: BicycleModel, pedal_range: tuple[float, float] = (-1.0, 1.0)) -> None:
        if model.config.steering_ratio is None:
            raise ValueError("the physics model has no steering ratio")
        self.model = model
        self.pedal_range = (float(pedal_range[0]), float(pedal_range[1]))
        self._s = np.zeros((1, 6))

    def reset(self, x: float, y: float, yaw: float, vx: float, vy: float = 0.0, yaw_rate: float = 0.0, **_: float) -> np.ndarray:
        self._s = np.array([[x, y, yaw, vx, vy, yaw_rate]], dtype=np.float64)
        return self.state

    def step(self, steer_cmd: float, pedal_cmd: float, duration: float = DT) -> np.ndarray:
        cfg = self.model.config
        n = int(round(duration / cfg.dt))
        if n < 1 or abs(n * cfg.dt - duration) > 1e-9:
            raise ValueError(f"duration {duration} s is not a positive multiple of the model's dt = {cfg.dt} s")
        if not (np.isfinite(steer_cmd) and np.isfinite(pedal_cmd)):
            raise ValueError("commands must be finite")
        delta = np.array([float(steer_cmd) / cfg.steering_ratio])  # type: ignore[operator]
        u2 = np.array([float(np.clip(pedal_cmd, *self.pedal_range))])
        for _ in range(n):
            self._s = _step(self.model.params, self._s, delta, u2, cfg)
        return self.state

    @property
    def state(self) -> np.ndarray:
        return self._s[0].copy()


def load(directory: Path) -> BicycleModel:
    directory = Path(directory)
    cfg = read_config(directory, KIND, FORMAT_VERSION)
    where = directory / CONFIG
    try:
        config = PhysicsConfig(**cfg["config"])
        raw = cfg["parameters"]
        if set(raw) != set(PARAMETER_NAMES):
            raise ValueError(f"parameters {sorted(raw)}, expected {sorted(PARAMETER_NAMES)}")
        values = {k: float(raw[k]) for k in PARAMETER_NAMES}
        if not all(np.isfinite(v) for v in values.values()):
            raise ValueError("non-finite parameter")
        vx_ref = float(cfg["vx_ref"])
        if not vx_ref > 0:
            raise ValueError(f"vx_ref must be positive, got {vx_ref}")
        scale = cfg.get("pose_scale")  # a file without it integrates the velocities as they are
        if scale is not None and not (len(scale) == 2 and all(np.isfinite(v) and v > 0 for v in scale)):
            raise ValueError(f"pose_scale must be two positive numbers, got {scale!r}")
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(where, f"bad physics model ({exc})") from None
    return BicycleModel(BicycleCoefficients(**values), config, vx_ref, cfg.get("training"), scale)
