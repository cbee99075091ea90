"""The synthetic SUV's plant: a nonlinear two-track vehicle model.

Two-track (four-wheel) planar model with quasi-static longitudinal and lateral
load transfer (through first-order filtered accelerations, standing in for
pitch and roll dynamics), Pacejka Magic Formula lateral tyre forces with
load-sensitive cornering stiffness and friction, a friction ellipse that caps
combined forces at mu*Fz, a lagged steering actuator (steering wheel ->
road-wheel angle through the steering ratio), a lagged, power-limited electric
powertrain (throttle -> wheel torque), lagged brake hydraulics (pedal ->
pressure -> torque), aerodynamic drag and rolling resistance. Integrated with
classic RK4 at a fixed small step. The kernels are numba-compiled scalar loops
over episodes because a numpy expression per wheel per RK4 stage costs ~100
microseconds of interpreter overhead per step: 20 episodes x 130,000 steps
would take minutes.

State vector (`N_STATE` = 11), per episode:
    x, y [m], yaw [rad, CCW from east], vx, vy [m/s, body], yaw_rate [rad/s],
    delta [rad, road-wheel angle], drive_torque [N m, at the wheels, total],
    brake_pressure [bar, wheel cylinders], ax_f, ay_f [m/s^2, filtered body
    accelerations that set the load transfer].
Commands: steering-wheel angle [rad] and signed pedal in [-1, 1]
(throttle +, brake -).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numba
import numpy as np

from pipeline.channels import DT

N_STATE = 11
# Outputs recorded by `simulate_interval`: the 6 states, then body accelerations,
# the four wheel speeds [rad/s], drive torque, brake pressure and road-wheel angle.
OUTPUTS: tuple[str, ...] = (
    "x",
    "y",
    "yaw",
    "vx",
    "vy",
    "yaw_rate",
    "ax",
    "ay",
    "omega_fl",
    "omega_fr",
    "omega_rl",
    "omega_rr",
    "drive_torque",
    "brake_pressure",
    "delta",
)
N_OUT = len(OUTPUTS)
G = 9.81


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the synthetic electric SUV (about a Hongqi E-HS3 / mid-size e-SUV)."""

    mass: float = 2100.0  # [kg] with driver and instrumentation
    iz: float = 3900.0  # [kg m^2] yaw inertia
    lf: float = 1.35  # [m] CG to front axle
    lr: float = 1.55  # [m] CG to rear axle
    track: float = 1.62  # [m]
    h_cg: float = 0.68  # [m] CG height
    roll_split_front: float = 0.55  # share of lateral load transfer on the front axle
    tau_load: float = 0.08  # [s] pitch/roll lag of the load transfer
    wheel_radius: float = 0.36  # [m]
    steering_ratio: float = 16.0
    max_road_wheel: float = 0.52  # [rad] (~30 deg); steering wheel max = ratio * this
    tau_steer: float = 0.06  # [s] column/rack actuator lag
    max_drive_torque: float = 3000.0  # [N m] at the wheels (motor torque x gear ratio)
    max_power: float = 160e3  # [W]
    drive_split_front: float = 0.4  # dual-motor torque split
    tau_drive: float = 0.12  # [s] powertrain lag
    max_brake_pressure: float = 100.0  # [bar] at pedal -1
    brake_gain_front: float = 22.0  # [N m / bar] per front wheel
    brake_gain_rear: float = 12.0  # [N m / bar] per rear wheel
    tau_brake: float = 0.08  # [s] hydraulic lag
    mu: float = 0.9  # peak friction at nominal load
    mu_load_sens: float = 0.08  # relative friction loss per unit relative load increase
    c_alpha0: float = 18.0  # cornering stiffness per load [1/rad] at zero load ...
    c_alpha1: float = 3.5  # ... minus this times Fz/Fz_nom (load sensitivity)
    front_compliance: float = 0.65  # front cornering stiffness factor (steering compliance): sets the understeer
    fz_nominal: float = 5000.0  # [N]
    pac_c: float = 1.4  # Magic Formula shape factor
    pac_e: float = -0.2  # Magic Formula curvature factor
    c_kappa: float = 15.0  # longitudinal slip stiffness per load (wheel-speed sensor slip only)
    c_rr: float = 0.012  # rolling resistance coefficient
    cd_a: float = 0.95  # [m^2] drag coefficient x frontal area
    rho_air: float = 1.2  # [kg/m^3]
    v_slip_min: float = 1.0  # [m/s] slip-angle denominator floor (low-speed regularisation)
    v_stick: float = 0.05  # [m/s] speed below which brake/rolling forces fade (standstill hold)

    @property
    def wheelbase(self) -> float:
        return self.lf + self.lr

    @property
    def max_steering_wheel(self) -> float:
        """Largest steering-wheel angle [rad] that still moves the road wheels."""
        return self.steering_ratio * self.max_road_wheel

    def static_loads(self) -> tuple[float, float]:
        """Static vertical load per front and per rear wheel [N]."""
        w = self.mass * G
        return w * self.lr / (2 * self.wheelbase), w * self.lf / (2 * self.wheelbase)

    def cornering_stiffness(self, fz: float) -> float:
        """Tyre cornering stiffness [N/rad] at vertical load fz."""
        return fz * (self.c_alpha0 - self.c_alpha1 * fz / self.fz_nominal)

    def axle_cornering_stiffness(self) -> tuple[float, float]:
        """Front and rear axle cornering stiffness [N/rad] at static load."""
        ff, fr = self.static_loads()
        return 2 * self.front_compliance * self.cornering_stiffness(ff), 2 * self.cornering_stiffness(fr)

    def understeer_gradient(self) -> float:
        """K [s^2/m] of the linear bicycle model: yaw-rate gain r/delta = v / (L + K v^2)."""
        cf, cr = self.axle_cornering_stiffness()
        return self.mass * (self.lr / cf - self.lf / cr) / self.wheelbase

    def as_array(self) -> np.ndarray:
        """Flat float64 vector in field order, as the numba kernels read it."""
        return np.array([float(getattr(self, f.name)) for f in dataclasses.fields(self)], dtype=np.float64)


_P = {f.name: i for i, f in enumerate(dataclasses.fields(VehicleParams))}
# Indices as module constants so numba folds them.
P_M, P_IZ, P_LF, P_LR, P_TW, P_H, P_ROLLF, P_TAUL = (_P[k] for k in ("mass", "iz", "lf", "lr", "track", "h_cg", "roll_split_front", "tau_load"))
P_RW, P_RATIO, P_DMAX, P_TAUS = (_P[k] for k in ("wheel_radius", "steering_ratio", "max_road_wheel", "tau_steer"))
P_TMAX, P_PMAX, P_SPLIT, P_TAUD = (_P[k] for k in ("max_drive_torque", "max_power", "drive_split_front", "tau_drive"))
P_BMAX, P_KBF, P_KBR, P_TAUB = (_P[k] for k in ("max_brake_pressure", "brake_gain_front", "brake_gain_rear", "tau_brake"))
P_MU, P_MUL, P_CA0, P_CA1, P_FZN, P_PC, P_PE, P_CK = (
    _P[k] for k in ("mu", "mu_load_sens", "c_alpha0", "c_alpha1", "fz_nominal", "pac_c", "pac_e", "c_kappa")
)
P_CFC = _P["front_compliance"]
P_CRR, P_CDA, P_RHO, P_VMIN, P_VSTICK = (_P[k] for k in ("c_rr", "cd_a", "rho_air", "v_slip_min", "v_stick"))


@numba.njit(cache=True, fastmath=False)
def _deriv(s: np.ndarray, sw: float, pedal: float, p: np.ndarray, ds: np.ndarray, out: np.ndarray) -> None:
    """ds <- d(state)/dt; out <- (ax, ay, wheel long. speeds x4, wheel Fx x4, Fz x4)."""
    vx = s[3]
    vy = s[4]
    r = s[5]
    delta = s[6]
    td = s[7]
    pb = s[8]
    axf = s[9]
    ayf = s[10]
    m = p[P_M]
    lf = p[P_LF]
    lr = p[P_LR]
    half_tw = 0.5 * p[P_TW]
    wb = lf + lr
    rw = p[P_RW]

    # Actuators: first-order lags towards the (clipped) demands.
    dmax = p[P_DMAX]
    d_cmd = min(max(sw / p[P_RATIO], -dmax), dmax)
    thr = max(pedal, 0.0)
    brk = max(-pedal, 0.0)
    t_avail = min(p[P_TMAX], p[P_PMAX] * rw / max(abs(vx), 1.0))
    ds[6] = (d_cmd - delta) / p[P_TAUS]
    ds[7] = (thr * t_avail - td) / p[P_TAUD]
    ds[8] = (brk * p[P_BMAX] - pb) / p[P_TAUB]

    # Vertical loads: static plus quasi-static transfer.
    w = m * 9.81
    fzf0 = 0.5 * w * lr / wb
    fzr0 = 0.5 * w * lf / wb
    dlong = 0.5 * m * axf * p[P_H] / wb
    dlat = m * ayf * p[P_H] / p[P_TW]
    dlat_f = dlat * p[P_ROLLF]
    dlat_r = dlat - dlat_f

    fx_sum = 0.0
    fy_sum = 0.0
    mz = 0.0
    cd = math.cos(delta)
    sd = math.sin(delta)
    for i in range(4):
        front = i < 2
        left = (i % 2) == 0
        xi = lf if front else -lr
        yi = half_tw if left else -half_tw
        if front:
            fz = fzf0 - dlong - dlat_f if left else fzf0 - dlong + dlat_f
            c = cd
            sn = sd
            split = p[P_SPLIT]
            kb = p[P_KBF]
            comp = p[P_CFC]
        else:
            fz = fzr0 + dlong - dlat_r if left else fzr0 + dlong + dlat_r
            c = 1.0
            sn = 0.0
            split = 1.0 - p[P_SPLIT]
            kb = p[P_KBR]
            comp = 1.0
        fz = max(fz, 0.0)
        vxw = vx - r * yi
        vyw = vy + r * xi
        vl = c * vxw + sn * vyw
        vt = -sn * vxw + c * vyw
        alpha = math.atan(vt / max(abs(vl), p[P_VMIN]))
        # Longitudinal: drive, and brake/rolling resistance that fade to zero at standstill.
        stick = min(max(vl / p[P_VSTICK], -1.0), 1.0)
        fx = 0.5 * split * td / rw - (kb * pb / rw + p[P_CRR] * fz) * stick
        mu = p[P_MU] * (1.0 - p[P_MUL] * (fz - p[P_FZN]) / p[P_FZN])
        fmax = mu * fz
        lim = 0.98 * fmax  # a little lateral grip survives full braking (ABS stand-in)
        fx = min(max(fx, -lim), lim)
        dy = math.sqrt(max(fmax * fmax - fx * fx, 0.0))
        calpha = comp * fz * (p[P_CA0] - p[P_CA1] * fz / p[P_FZN])
        fy = 0.0
        if fmax > 1e-6:
            b = calpha / (p[P_PC] * fmax)
            ba = b * alpha
            fy = -dy * math.sin(p[P_PC] * math.atan(ba - p[P_PE] * (ba - math.atan(ba))))
        fxb = c * fx - sn * fy
        fyb = sn * fx + c * fy
        fx_sum += fxb
        fy_sum += fyb
        mz += xi * fyb - yi * fxb
        out[2 + i] = vl
        out[6 + i] = fx
        out[10 + i] = fz

    f_aero = 0.5 * p[P_RHO] * p[P_CDA] * vx * abs(vx)
    ax = (fx_sum - f_aero) / m
    ay = fy_sum / m
    cy = math.cos(s[2])
    sy = math.sin(s[2])
    ds[0] = vx * cy - vy * sy
    ds[1] = vx * sy + vy * cy
    ds[2] = r
    ds[3] = ax + r * vy
    ds[4] = ay - r * vx
    ds[5] = mz / p[P_IZ]
    ds[9] = (ax - axf) / p[P_TAUL]
    ds[10] = (ay - ayf) / p[P_TAUL]
    out[0] = ax
    out[1] = ay


@numba.njit(cache=True)
def _record(s: np.ndarray, sw: float, pedal: float, p: np.ndarray, rec_row: np.ndarray, ds: np.ndarray, aux: np.ndarray) -> None:
    _deriv(s, sw, pedal, p, ds, aux)
    for j in range(6):
        rec_row[j] = s[j]
    rec_row[6] = aux[0]
    rec_row[7] = aux[1]
    rw = p[P_RW]
    for i in range(4):
        fz = aux[10 + i]
        kappa = aux[6 + i] / (p[P_CK] * fz) if fz > 1.0 else 0.0
        rec_row[8 + i] = max(aux[2 + i] * (1.0 + kappa) / rw, 0.0)
    rec_row[12] = s[7]
    rec_row[13] = s[8]
    rec_row[14] = s[6]


@numba.njit(cache=True)
def simulate_interval(
    states: np.ndarray, cmd0: np.ndarray, cmd1: np.ndarray, dt: float, n_sub: int, rec_every: int, p: np.ndarray, rec: np.ndarray, rec_start: int
) -> None:
    """Advance every episode's state by n_sub RK4 steps of dt, in place.

    Commands (columns: steering wheel [rad], pedal) ramp linearly from cmd0 at the
    interval's start to cmd1 at its end (pass cmd0 == cmd1 for a zero-order hold).
    Every `rec_every` steps the outputs (`OUTPUTS`) are written to
    rec[:, rec_start + k]; rec_every <= 0 records nothing.
    """
    n_ep = states.shape[0]
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    aux = np.empty(14)
    for e in range(n_ep):
        s = states[e]
        k_rec = rec_start
        for j in range(n_sub):
            f0 = j / n_sub
            fh = (j + 0.5) / n_sub
            f1 = (j + 1.0) / n_sub
            sw0 = cmd0[e, 0] + (cmd1[e, 0] - cmd0[e, 0]) * f0
            pd0 = cmd0[e, 1] + (cmd1[e, 1] - cmd0[e, 1]) * f0
            swh = cmd0[e, 0] + (cmd1[e, 0] - cmd0[e, 0]) * fh
            pdh = cmd0[e, 1] + (cmd1[e, 1] - cmd0[e, 1]) * fh
            sw1 = cmd0[e, 0] + (cmd1[e, 0] - cmd0[e, 0]) * f1
            pd1 = cmd0[e, 1] + (cmd1[e, 1] - cmd0[e, 1]) * f1
            _deriv(s, sw0, pd0, p, k1, aux)
            for i in range(N_STATE):
                tmp[i] = s[i] + 0.5 * dt * k1[i]
            _deriv(tmp, swh, pdh, p, k2, aux)
            for i in range(N_STATE):
                tmp[i] = s[i] + 0.5 * dt * k2[i]
            _deriv(tmp, swh, pdh, p, k3, aux)
            for i in range(N_STATE):
                tmp[i] = s[i] + dt * k3[i]
            _deriv(tmp, sw1, pd1, p, k4, aux)
            for i in range(N_STATE):
                s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            if rec_every > 0 and (j + 1) % rec_every == 0:
                _record(s, sw1, pd1, p, rec[e, k_rec], k1, aux)
                k_rec += 1


@numba.njit(cache=True)
def record_now(states: np.ndarray, cmd: np.ndarray, p: np.ndarray, rec: np.ndarray, rec_index: int) -> None:
    """Write the outputs of the current states (at commands `cmd`) to rec[:, rec_index]."""
    ds = np.empty(N_STATE)
    aux = np.empty(14)
    for e in range(states.shape[0]):
        _record(states[e], cmd[e, 0], cmd[e, 1], p, rec[e, rec_index], ds, aux)


def initial_state(
    x: float,
    y: float,
    yaw: float,
    vx: float,
    vy: float = 0.0,
    yaw_rate: float = 0.0,
    params: VehicleParams | None = None,
    steer_wheel: float = 0.0,
    pedal: float = 0.0,
) -> np.ndarray:
    """A full state vector with the actuators settled at the given commands."""
    p = params or VehicleParams()
    s = np.zeros(N_STATE)
    s[:6] = (x, y, yaw, vx, vy, yaw_rate)
    s[6] = float(np.clip(steer_wheel / p.steering_ratio, -p.max_road_wheel, p.max_road_wheel))
    s[7] = max(pedal, 0.0) * min(p.max_drive_torque, p.max_power * p.wheel_radius / max(abs(vx), 1.0))
    s[8] = max(-pedal, 0.0) * p.max_brake_pressure
    return s


class SuvPlant:
    """One synthetic SUV for closed-loop use (DDK-MPC tracking).

    `step` holds the commands constant (zero-order hold) over `duration`, integrating
    with RK4 at `dt`; `duration` must be a whole number of `dt` steps. Example::

        plant = SuvPlant()
        plant.reset(0.0, 0.0, 0.0, vx=10.0)
        s = plant.step(steer_wheel_cmd=0.5, pedal_cmd=0.1)   # (x, y, yaw, vx, vy, yaw_rate)
    """

    def __init__(self, params: VehicleParams | None = None, dt: float = 0.002) -> None:
        if not (0.0 < dt <= 0.01):
            raise ValueError(f"integration step dt must be in (0, 0.01] s, not {dt}")
        self.params = params or VehicleParams()
        self.dt = float(dt)
        self._p = self.params.as_array()
        self._s = initial_state(0.0, 0.0, 0.0, 0.0, params=self.params)[None, :]
        self._rec = np.zeros((1, 1, N_OUT))
        self.t = 0.0

    def reset(
        self, x: float, y: float, yaw: float, vx: float, vy: float = 0.0, yaw_rate: float = 0.0, *, steer_wheel: float = 0.0, pedal: float = 0.0
    ) -> np.ndarray:
        """Place the vehicle; actuators start settled at `steer_wheel` [rad] and `pedal`."""
        self._s = initial_state(x, y, yaw, vx, vy, yaw_rate, self.params, steer_wheel, pedal)[None, :]
        self.t = 0.0
        return self.state

    def step(self, steer_wheel_cmd: float, pedal_cmd: float, duration: float = DT) -> np.ndarray:
        """Apply (steering-wheel angle [rad], pedal in [-1, 1]) for `duration` s; the new 6-state."""
        n_sub = int(round(duration / self.dt))
        if n_sub < 1 or abs(n_sub * self.dt - duration) > 1e-9:
            raise ValueError(f"duration {duration} s is not a positive multiple of dt = {self.dt} s")
        if not (np.isfinite(steer_wheel_cmd) and np.isfinite(pedal_cmd)):
            raise ValueError("commands must be finite")
        cmd = np.array([[float(steer_wheel_cmd), float(np.clip(pedal_cmd, -1.0, 1.0))]])
        simulate_interval(self._s, cmd, cmd, self.dt, n_sub, 0, self._p, self._rec, 0)
        self.t += n_sub * self.dt
        return self.state

    def outputs(self, steer_wheel_cmd: float = 0.0, pedal_cmd: float = 0.0) -> dict[str, float]:
        """Sensor-level outputs (`OUTPUTS`: accelerations, wheel speeds, ...) at the current state."""
        cmd = np.array([[float(steer_wheel_cmd), float(pedal_cmd)]])
        record_now(self._s, cmd, self._p, self._rec, 0)
        return dict(zip(OUTPUTS, self._rec[0, 0].tolist()))

    @property
    def state(self) -> np.ndarray:
        """(x, y, yaw, vx, vy, yaw_rate), a copy."""
        return self._s[0, :6].copy()

    @property
    def full_state(self) -> np.ndarray:
        """All `N_STATE` internal states (actuators and load-transfer filters included), a copy."""
        return self._s[0].copy()
