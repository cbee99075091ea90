"""The synthetic SUV's driver: seeded routes of real manoeuvres and a human-like controller.

A route is a curvature profile over arc length (straights, curves, left/right
turns at junctions, U-turns, roundabouts, lane changes) with a speed limit per
piece and stop points (stop-and-go). The driver tracks it with pure pursuit
plus understeer feed-forward and a speed controller with feed-forward of the
resistances, updating its commands every 20 ms, with a reaction lag, rate
limits and band-limited dither on both commands so that the data excite the
dynamics enough for identification.

Some drives also carry steering excitation, as vehicle-dynamics test drives record it: an
amplitude-modulated random step sequence (APRBS: steps held 0.3-2.5 s, ISO 7401-style step
steers among them) added to the driver's steering. The driver still steers the route around
it, but the excitation does not answer the state, so the data identify the steering's own
effect and not only the driver's closed loop (docs/2026-12-23-excitation.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.channels import DT
from pipeline.synth.vehicle import G, VehicleParams

DS = 0.5  # [m] route sampling step
_SMOOTH_M = 6.0  # [m] curvature smoothing window: clothoid-like transitions
# Excitation: the lateral acceleration the excitation and the route may ask for together stays
# inside the tyres' linear range (peak mu 0.9, about 8.8 m/s^2; linear to about 0.4 g).
EXCITE_LINEAR_ACCEL = 4.0  # [m/s^2]
EXCITE_MAX_WHEEL = 1.5  # [rad] steering wheel: bounds the step at low speed, well inside the 8.3 rad rack
EXCITE_HOLD_S = (0.3, 2.5)  # [s] step hold times: 0.06-1.7 Hz, around the yaw mode
EXCITE_V_ON = (4.0, 6.0)  # [m/s] faded in over this speed band: no excitation when manoeuvring slowly
EXCITE_ZERO_SHARE = 0.3  # share of holds at zero: steps out of straight-ahead as well as between levels
# A normal driver: bends at up to 3.5 m/s^2, braking ahead of them at 2 m/s^2, the speed reference falling at 3 m/s^2.
NORMAL_LATERAL, NORMAL_BRAKE, NORMAL_REF_FALL = 3.5, 2.0, 3.0  # [m/s^2]


@dataclass(frozen=True)
class Route:
    """One episode's route on a DS grid: path, curvature, speed limit, stops, manoeuvre labels."""

    x: np.ndarray  # (S,)
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    v_limit: np.ndarray  # [m/s], before braking/acceleration planning
    v_plan: np.ndarray  # [m/s], v_limit with braking ahead of slow pieces (no stops)
    stops: np.ndarray  # (n_stops,) route indices where the driver stops
    dwell: np.ndarray  # (n_stops,) [s]
    manoeuvres: tuple[str, ...]


def _arc(radius: float, angle: float, sign: float) -> np.ndarray:
    n = max(int(round(abs(angle) * radius / DS)), 1)
    return np.full(n, sign / radius)


def make_route(
    rng: np.random.Generator,
    length_m: float,
    x0: float,
    y0: float,
    heading0: float,
    lateral_accel: float = NORMAL_LATERAL,
    brake_accel: float = NORMAL_BRAKE,
) -> Route:
    """A random route at least `length_m` long starting at (x0, y0) with heading `heading0`, its bends taken at up to
    `lateral_accel` [m/s^2] (their speeds drawn as for a normal driver, scaled to it) and braked for ahead at
    `brake_accel` [m/s^2]. The defaults are a normal driver's; the draws from `rng` are the same whatever they are."""
    g = lateral_accel / NORMAL_LATERAL  # 1.0 for a normal driver: its speeds bit for bit
    kappa: list[np.ndarray] = []
    vlim: list[np.ndarray] = []
    stop_at: list[int] = []
    dwell: list[float] = []
    labels: list[str] = []
    n = 0

    def add(k: np.ndarray, v: float, label: str | None = None) -> None:
        nonlocal n
        kappa.append(k)
        vlim.append(np.full(k.size, v))
        n += k.size
        if label:
            labels.append(label)

    def straight(length: float, v: float) -> None:
        add(np.zeros(max(int(length / DS), 1)), v, "straight")

    cruise = float(rng.uniform(12.0, 16.0))
    add(np.zeros(40), 0.0)  # start from standstill at the first point
    stop_at.append(2)
    dwell.append(float(rng.uniform(1.0, 3.0)))
    kinds = ("straight", "curve", "turn", "uturn", "roundabout", "lane_change", "stop", "road")
    weights = np.array([1.0, 1.2, 1.4, 0.35, 0.6, 0.9, 0.7, 0.6])
    while n * DS < length_m:
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        side = float(rng.choice([-1.0, 1.0]))
        if kind == "road":  # a change of road class: urban, rural or motorway speeds
            cruise = float(rng.choice([rng.uniform(11.0, 15.0), rng.uniform(18.0, 23.0), rng.uniform(24.0, 27.0)]))
            straight(rng.uniform(150.0, 400.0), cruise)
        elif kind == "straight":
            straight(rng.uniform(80.0, 400.0), cruise * rng.uniform(0.8, 1.0))
        elif kind == "curve":
            radius = rng.uniform(60.0, 400.0)
            v = min(cruise, np.sqrt(g * rng.uniform(1.5, 3.5) * radius))
            add(_arc(radius, np.deg2rad(rng.uniform(20.0, 100.0)), side), v, "curve_left" if side > 0 else "curve_right")
            straight(rng.uniform(30.0, 120.0), cruise)
        elif kind == "turn":
            straight(rng.uniform(40.0, 120.0), cruise)
            radius = rng.uniform(8.0, 16.0)
            v = np.sqrt(g * rng.uniform(2.0, 3.5) * radius)
            if rng.random() < 0.3:  # stop line before the junction
                stop_at.append(n - 4)
                dwell.append(float(rng.uniform(1.0, 6.0)))
            add(_arc(radius, np.pi / 2, side), v, "turn_left" if side > 0 else "turn_right")
            straight(rng.uniform(60.0, 200.0), cruise)
        elif kind == "uturn":
            straight(rng.uniform(40.0, 80.0), cruise)
            radius = rng.uniform(6.5, 9.0)
            add(_arc(radius, np.pi, 1.0), np.sqrt(g * rng.uniform(1.5, 2.5) * radius), "uturn")
            straight(rng.uniform(60.0, 200.0), cruise)
        elif kind == "roundabout":
            straight(rng.uniform(40.0, 100.0), cruise)
            radius = rng.uniform(12.0, 22.0)
            v = np.sqrt(g * rng.uniform(2.0, 3.0) * radius)
            exit_angle = np.deg2rad(float(rng.choice([90.0, 180.0, 270.0])))
            deflect = np.deg2rad(30.0)
            add(_arc(20.0, deflect, -1.0), v)  # right-hand traffic: enter right, circle left
            add(_arc(radius, exit_angle + 2 * deflect, 1.0), v)
            add(_arc(20.0, deflect, -1.0), v, "roundabout")
            straight(rng.uniform(60.0, 200.0), cruise)
        elif kind == "lane_change":
            length = float(np.clip(cruise * rng.uniform(2.5, 4.5), 30.0, 110.0))
            m = max(int(length / DS), 4)
            s = np.arange(m) * DS
            amp = side * 2 * np.pi * 3.5 / length**2
            add(amp * np.sin(2 * np.pi * s / length), cruise, "lane_change_left" if side > 0 else "lane_change_right")
            straight(rng.uniform(40.0, 150.0), cruise)
        elif kind == "stop":
            straight(rng.uniform(60.0, 150.0), cruise)
            stop_at.append(n - 1)
            dwell.append(float(rng.uniform(2.0, 10.0)))
            labels.append("stop")
            straight(rng.uniform(40.0, 150.0), cruise * rng.uniform(0.6, 1.0))
    straight(400.0, cruise)  # run-out so that no driver runs off the end

    k = np.concatenate(kappa)
    w = int(_SMOOTH_M / DS)
    k = np.convolve(k, np.ones(w) / w, mode="same")  # keeps total heading change, ramps curvature
    v_limit = np.maximum(np.concatenate(vlim), 0.0)
    heading = heading0 + np.concatenate([[0.0], np.cumsum(k[:-1] * DS)])
    x = x0 + np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * DS)])
    y = y0 + np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * DS)])
    v_lat = np.sqrt(lateral_accel / np.maximum(np.abs(k), 1e-6))  # never more than lateral_accel
    v_limit = np.minimum(v_limit, v_lat)
    v_plan = v_limit.copy()
    for i in range(v_plan.size - 2, -1, -1):  # brake ahead of slow pieces
        v_plan[i] = min(v_plan[i], np.sqrt(v_plan[i + 1] ** 2 + 2 * brake_accel * DS))
    v_plan = np.maximum(v_plan, 2.0)  # the start "stop" is handled by the stop list
    return Route(x, y, heading, k, v_limit, v_plan, np.array(stop_at, dtype=np.int64), np.array(dwell), tuple(labels))


def excitation_schedule(rng: np.random.Generator, steps: int, dt: float = DT) -> np.ndarray:
    """(steps,) excitation levels in [-1, 1], one per driver update: piecewise constant, held
    EXCITE_HOLD_S, a share EXCITE_ZERO_SHARE at zero, the others uniform (an APRBS)."""
    out = np.empty(steps)
    k = 0
    while k < steps:
        n = max(int(round(rng.uniform(*EXCITE_HOLD_S) / dt)), 1)
        level = 0.0 if rng.random() < EXCITE_ZERO_SHARE else float(rng.uniform(-1.0, 1.0))
        out[k : k + n] = level
        k += n
    return out


def excitation_wheel(level: np.ndarray, accel: float, v: np.ndarray, route_accel: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Steering-wheel offset [rad] of an excitation `level` in [-1, 1] sized to `accel` [m/s^2] of steady-state
    lateral acceleration at speed v (the linear bicycle: a_y = v^2 delta / (L + K v^2)), less what the route
    already asks (route_accel), faded in over EXCITE_V_ON and bounded by EXCITE_MAX_WHEEL."""
    room = np.clip(EXCITE_LINEAR_ACCEL - route_accel, 0.0, accel)
    vv = np.maximum(v, 1.0)
    wheel = params.steering_ratio * room * (params.wheelbase + params.understeer_gradient() * vv**2) / vv**2
    fade = np.clip((v - EXCITE_V_ON[0]) / (EXCITE_V_ON[1] - EXCITE_V_ON[0]), 0.0, 1.0)
    return level * fade * np.minimum(wheel, EXCITE_MAX_WHEEL)


@dataclass
class DriverState:
    """What the vectorised driver carries from one 20 ms update to the next (arrays over episodes)."""

    idx: np.ndarray  # route index of the nearest path point
    stop_ptr: np.ndarray  # next stop in each route's stop list
    stop_timer: np.ndarray  # [s] time spent standing at that stop
    v_ref: np.ndarray  # [m/s] rate-limited speed reference
    integ: np.ndarray  # speed-error integral
    sw: np.ndarray  # [rad] last steering-wheel command
    pedal: np.ndarray  # last pedal command
    t: float


class Driver:
    """A vectorised human-like driver for many episodes, each on its own `Route`."""

    def __init__(
        self,
        routes: list[Route],
        params: VehicleParams,
        rng: np.random.Generator,
        dt: float = DT,
        excitation: np.ndarray | None = None,
        excitation_accel: float = 0.0,
        brake_accel: np.ndarray | None = None,
    ) -> None:
        """`excitation`: (episodes, steps) levels in [-1, 1] (`excitation_schedule`, zeros for a drive without),
        sized to `excitation_accel` [m/s^2]; None or 0 = none. `brake_accel`: (episodes,) [m/s^2] how hard each
        driver lets its speed reference fall, with that fall fed forward into the pedal and the stops braked for
        as much harder than a normal driver; 0 (or None) = a normal driver, bit for bit."""
        self.p = params
        self.dt = dt
        n = len(routes)
        length = max(r.x.size for r in routes)

        def pad(name: str) -> np.ndarray:
            out = np.empty((n, length))
            for i, r in enumerate(routes):
                a = getattr(r, name)
                out[i, : a.size] = a
                out[i, a.size :] = a[-1]
            return out

        self.px, self.py, self.pv, self.pk = pad("x"), pad("y"), pad("v_plan"), pad("curvature")
        self.excitation = excitation if excitation is not None and excitation_accel > 0.0 else None
        self.excitation_accel = excitation_accel
        self._k = 0  # driver updates so far: the excitation's index
        self.length = np.array([r.x.size for r in routes])
        n_stops = max(r.stops.size for r in routes)
        self.stops = np.full((n, n_stops + 1), 10**9, dtype=np.int64)
        self.dwell = np.zeros((n, n_stops + 1))
        for i, r in enumerate(routes):
            self.stops[i, : r.stops.size] = r.stops
            self.dwell[i, : r.dwell.size] = r.dwell
        # Per-driver style: how hard they accelerate/brake and look ahead.
        self.a_acc = rng.uniform(1.0, 2.2, n)
        self.a_dec = rng.uniform(1.5, 2.5, n)
        hard = np.zeros(n) if brake_accel is None else np.asarray(brake_accel, dtype=np.float64)
        self.hard = hard > 0.0
        self.ref_fall = np.where(self.hard, hard, NORMAL_REF_FALL)
        self.a_dec = np.where(self.hard, self.a_dec * hard / NORMAL_REF_FALL, self.a_dec)
        self.preview = rng.uniform(0.55, 0.85, n)
        # Band-limited dither: sums of random sines (0.1-2 Hz), steering [rad] and pedal.
        self._f = rng.uniform(0.1, 2.0, (n, 2, 6))
        self._ph = rng.uniform(0.0, 2 * np.pi, (n, 2, 6))
        self._amp = np.stack([rng.uniform(0.01, 0.03, (n, 6)), rng.uniform(0.008, 0.02, (n, 6))], axis=1)
        z = np.zeros(n)
        self.state = DriverState(np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), 0.0)

    def update(self, s: np.ndarray) -> np.ndarray:
        """Commands (steering wheel [rad], pedal) the driver targets one step ahead, from states s (N, >=6)."""
        p, st, dt = self.p, self.state, self.dt
        n = s.shape[0]
        rows = np.arange(n)
        x, y, yaw, vx = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
        # Progress: nearest route point in a window ahead of the last one.
        win = st.idx[:, None] + np.arange(-4, 80)[None, :]
        win = np.clip(win, 0, self.px.shape[1] - 1)
        d2 = (self.px[rows[:, None], win] - x[:, None]) ** 2 + (self.py[rows[:, None], win] - y[:, None]) ** 2
        st.idx = win[rows, np.argmin(d2, axis=1)]

        # Lateral: pure pursuit on a look-ahead point, with understeer feed-forward.
        v = np.maximum(vx, 0.0)
        ld = np.clip(3.0 + self.preview * v, 4.0, 25.0)
        tgt = np.clip(st.idx + (ld / DS).astype(np.int64), 0, self.px.shape[1] - 1)
        dx = self.px[rows, tgt] - x
        dy = self.py[rows, tgt] - y
        alpha = np.arctan2(dy, dx) - yaw
        kappa = 2.0 * np.sin(alpha) / np.hypot(dx, dy).clip(1.0)
        delta = np.arctan(kappa * (p.wheelbase + p.understeer_gradient() * v**2))
        sw = p.steering_ratio * delta
        t = st.t + dt
        dith = np.sum(self._amp * np.sin(2 * np.pi * self._f * t + self._ph), axis=2)  # (N, 2)
        sw = sw + dith[:, 0] * np.clip(v / 5.0, 0.0, 1.0) * p.steering_ratio * 0.1
        if self.excitation is not None:
            level = self.excitation[:, min(self._k, self.excitation.shape[1] - 1)]
            sw = sw + excitation_wheel(level, self.excitation_accel, v, v**2 * np.abs(self.pk[rows, st.idx]), p)
        self._k += 1
        sw_max = p.max_steering_wheel * 0.98
        sw = st.sw + 0.5 * (sw - st.sw)  # smooth hands (first order, tau ~ 20 ms)
        rate = 12.0 * dt  # [rad/s] hand speed limit (~700 deg/s)
        sw = np.clip(st.sw + np.clip(sw - st.sw, -rate, rate), -sw_max, sw_max)

        # Longitudinal: speed reference from the plan, stop points and comfort limits.
        look = np.clip(st.idx + ((2.0 + 0.5 * v) / DS).astype(np.int64), 0, self.pv.shape[1] - 1)
        target = self.pv[rows, look]
        nxt = self.stops[rows, st.stop_ptr]
        dist = (nxt - st.idx) * DS
        v_stop = np.sqrt(2.0 * self.a_dec * np.maximum(dist - 1.0, 0.0))
        target = np.minimum(target, v_stop)
        standing = (dist < 8.0) & (v < 0.3)
        st.stop_timer = np.where(standing, st.stop_timer + dt, 0.0)
        released = standing & (st.stop_timer > self.dwell[rows, st.stop_ptr])
        st.stop_ptr = st.stop_ptr + released
        st.stop_timer[released] = 0.0
        hold = standing & ~released
        up = np.minimum(target, st.v_ref + self.a_acc * dt)
        v_ref = np.where(target > st.v_ref, up, np.maximum(target, st.v_ref - self.ref_fall * dt))
        # A driver who brakes hard anticipates: the reference's fall goes straight to the pedal (+ 0.0 for the others:
        # their pedal bit for bit).
        a_ff = np.where(self.hard, np.minimum(v_ref - st.v_ref, 0.0) / dt, 0.0)
        st.v_ref = v_ref
        err = st.v_ref - v
        st.integ = np.clip(st.integ + err * dt, -3.0, 3.0)
        a_des = 0.8 * err + 0.15 * st.integ + a_ff
        resist = 0.5 * p.rho_air * p.cd_a * v**2 + p.c_rr * p.mass * G
        force = p.mass * a_des + resist
        f_drive = p.max_drive_torque / p.wheel_radius
        f_brake = 2 * (p.brake_gain_front + p.brake_gain_rear) * p.max_brake_pressure / p.wheel_radius
        pedal = np.where(force >= 0.0, force / f_drive, force / f_brake)
        pedal = np.where((pedal < 0.0) & (pedal > -0.04), 0.0, pedal)  # coast instead of dabbing the brake
        pedal = pedal + dith[:, 1] * (v > 2.0)
        pedal = np.where(hold, -0.3, pedal)
        st.integ[hold] = 0.0
        rate_p = 2.5 * dt
        pedal = np.clip(st.pedal + np.clip(pedal - st.pedal, -rate_p, rate_p), -1.0, 1.0)
        st.sw, st.pedal, st.t = sw, pedal, t
        return np.stack([sw, pedal], axis=1)
