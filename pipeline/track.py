"""Closed-loop P2P trajectory tracking on the synthetic SUV (paper Sec. V, Table IX).

The plant is the SUV simulator (`pipeline.synth.vehicle.SuvPlant`) at its fine
integration step; every controller runs every 20 ms from the reference's
initial state. Controllers (registry `CONTROLLERS`):

  ddk           DDK-MPC on a trained Koopman model (ddk.mpc.DdkTracker)
  ltv           LTV-MPC, a dynamic bicycle model linearised each step (ddk.ltv_mpc.LtvMpc)
  pure_pursuit  Pure Pursuit + speed PID; tracks the path, not the time schedule

Both MPCs share the cost, weights and bounds (normalised units, `TrackConfig`).
References: windows of the test split (time-indexed states) plus a hand-made
course driven open loop on the plant itself (so it is feasible for the plant):
two tight bends entered under strong braking.

Metrics per run (mean and max): point-to-point position error, lateral error
(distance to the nearest point of the reference polyline), |yaw|, |vx|, |vy|,
|yaw_rate| errors; controller time per step (median, p99, max); fallbacks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pandas as pd

from ddk.frames import to_vehicle_frame
from ddk.ltv_mpc import BicycleParams, LtvMpc
from ddk.mpc import DdkTracker, LatentModel, MpcConfig, fit_readout, relative_yaw
from ddk.normalise import Normalisation
from ddk.pure_pursuit import PurePursuit, PurePursuitConfig
from pipeline.channels import DT
from pipeline.errors import ConfigError
from pipeline.synth.vehicle import SuvPlant, VehicleParams

STATES = ("x", "y", "yaw", "vx", "vy", "yaw_rate")


@dataclass(frozen=True)
class TrackConfig:
    """The `track:` section of params.yaml."""

    horizons: tuple[int, ...] = (30, 40)
    controllers: tuple[str, ...] = ("ddk", "ltv", "pure_pursuit")
    q: tuple[float, ...] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)
    r: tuple[float, ...] = (1.0, 1.0)
    rho: float = 10.0
    u_min: tuple[float, ...] = (-1.0, -1.0)
    u_max: tuple[float, ...] = (1.0, 1.0)
    du_min: tuple[float, ...] = (-0.5, -0.5)
    du_max: tuple[float, ...] = (0.5, 0.5)
    eps_max: float = 100.0
    osqp_eps: float = 1e-5
    # "actuator": u bounds are the plant's actuator range (steering wheel, pedal -1..1) moved into
    # normalised units; "normalised": u_min/u_max as given, in normalised units (the paper's [-1, 1])
    control_bounds: str = "actuator"
    # DDK-MPC output matrix: "paper" = first m latent entries; "least_squares" = a read-out of
    # the physical state from the whole latent, fitted on rolled-out training windows
    output: str = "least_squares"
    compare_outputs: bool = True  # also run DDK-MPC with the other output, as controller ddk_<output>
    readout_windows: int = 2000  # training windows for the least-squares read-out
    readout_ridge: float = 1e-8
    readout_horizon: int = 0  # steps each read-out window is rolled out over; 0 = the MPC horizon
    anchor: bool = False  # DDK-MPC: offset-free output-disturbance correction (ddk.mpc.DdkTracker)
    references: int = 2  # windows of the test split
    reference_s: float = 30.0  # length of each [s]
    hand_made: bool = True
    dt_sim: float = 0.002
    pp_k_d: float = 0.2
    pp_l_min: float = 2.0
    pp_kp: float = 0.5
    pp_ki: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("horizons", "controllers", "q", "r", "u_min", "u_max", "du_min", "du_max"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        unknown = set(self.controllers) - set(CONTROLLERS)
        if unknown:
            raise ConfigError(f"track.controllers: unknown {sorted(unknown)} (known: {sorted(CONTROLLERS)})")
        if not self.horizons or any(int(h) < 1 for h in self.horizons):
            raise ConfigError(f"track.horizons must be positive integers, got {self.horizons}")
        if self.reference_s <= 0 or self.references < 0:
            raise ConfigError("track.reference_s must be positive and track.references >= 0")
        if self.output not in OUTPUTS:
            raise ConfigError(f"track.output must be one of {OUTPUTS}, got {self.output!r}")
        if self.control_bounds not in ("actuator", "normalised"):
            raise ConfigError(f"track.control_bounds must be actuator or normalised, got {self.control_bounds!r}")
        if self.readout_windows < 1 or not self.readout_ridge >= 0:
            raise ConfigError("track.readout_windows must be >= 1 and track.readout_ridge >= 0")

    def mpc(self, horizon: int, u_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> MpcConfig:
        """MPC settings; u_bounds (normalised) replace u_min/u_max when given (control_bounds: actuator)."""
        lo, hi = (self.u_min, self.u_max) if u_bounds is None else (tuple(u_bounds[0]), tuple(u_bounds[1]))
        return MpcConfig(
            n_p=horizon,
            n_c=horizon,
            q=self.q,
            r=self.r,
            rho=self.rho,
            u_min=lo,
            u_max=hi,
            du_min=self.du_min,
            du_max=self.du_max,
            eps_max=self.eps_max,
            eps_abs=self.osqp_eps,
            eps_rel=self.osqp_eps,
        )


OUTPUTS = ("paper", "least_squares")


@dataclass(frozen=True)
class Reference:
    name: str
    states: np.ndarray  # (T, 6) physical, one 20 ms step apart, in one fixed frame
    # What follows the scored window (the same drive continued), shown to the controllers' horizon
    # near the end but never scored. Without it the horizon past the end held the last point: a
    # position that stops while its speed does not, which made every MPC brake over the last
    # N_p steps and set the max errors of the test references (up to 0.7 m P2P, 2-4 m/s vx).
    preview: np.ndarray = field(default_factory=lambda: np.empty((0, 6)))


class Controller(Protocol):
    """(state, reference horizon, u_prev) -> (control, QP solve time [s] or nan when there is no QP)."""

    def __call__(self, state: np.ndarray, horizon_ref: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float]: ...


@dataclass
class Trace:
    states: np.ndarray  # (T, 6): s_0 .. s_{T-1}, s_0 = the reference's first state
    controls: np.ndarray  # (T - 1, 2)
    step_time_s: np.ndarray  # (T - 1,) controller wall time (frame change, encoding / linearisation, QP)
    fallbacks: dict = field(default_factory=dict)
    solve_time_s: np.ndarray | None = None  # (T - 1,) QP update + solve only (MPCs)


# ----------------------------------------------------------------------------- references


def references_from_episodes(test: pd.DataFrame, count: int, length_s: float, seed: int, preview_steps: int = 0) -> list[Reference]:
    """`count` windows of `length_s` from distinct, long enough test episodes (seeded choice), each with
    up to `preview_steps` following rows of its episode as the unscored preview."""
    steps = int(round(length_s / DT)) + 1
    missing = [c for c in ("episode", *STATES) if c not in test.columns]
    if missing:
        raise ConfigError(f"test split lacks column(s) {missing}")
    groups = [(e, g) for e, g in test.groupby("episode", sort=True) if len(g) >= steps]
    if count and not groups:
        raise ConfigError(f"no test episode is {length_s} s long; lower track.reference_s")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(groups), size=min(count, len(groups)), replace=False) if count else []
    out = []
    for i in sorted(int(c) for c in chosen):
        e, g = groups[i]
        # leave room for the preview where the episode allows it
        start = int(rng.integers(0, max(len(g) - steps - preview_steps, 0) + 1))
        rows = g[list(STATES)].to_numpy(np.float64)
        out.append(Reference(f"test_ep{int(e)}_{start}", rows[start : start + steps], rows[start + steps : start + steps + preview_steps]))
    return out


def hand_made_course(params: VehicleParams | None = None, dt_sim: float = 0.002, preview_steps: int = 0) -> Reference:
    """Straight at 20 m/s, a hard stop-and-turn into a tight left bend, a short straight, then a
    tight right bend entered under full braking (the paper's demanding "second bend").
    Driven open loop on the plant, so the reference is exactly what this vehicle can do."""
    plant = SuvPlant(params, dt=dt_sim)
    s = plant.reset(0.0, 0.0, 0.0, 20.0)
    states = [s]
    # (duration [s], steering wheel [rad] at the end of the segment, pedal): ramps between segments
    script = [
        (3.0, 0.0, 0.15),
        (1.5, 0.0, -0.7),
        (2.5, 4.0, 0.1),
        (1.0, 0.0, 0.4),
        (2.0, 0.0, 0.3),
        (1.2, -1.0, -0.9),
        (2.5, -5.0, 0.05),
        (1.0, 0.0, 0.3),
        (2.0, 0.0, 0.2),
    ]
    steer = 0.0
    for dur, steer_end, pedal in script:
        n = int(round(dur / DT))
        for k in range(n):
            sw = steer + (steer_end - steer) * min(1.0, (k + 1) / max(1, n // 2))
            states.append(plant.step(sw, pedal, DT))
        steer = steer_end
    tail = []  # the preview: the last segment driven on
    for _ in range(preview_steps):
        tail.append(plant.step(steer, script[-1][2], DT))
    return Reference("hand_made_two_bends", np.array(states), np.array(tail).reshape(-1, 6))


# ----------------------------------------------------------------------------- controllers


@dataclass(frozen=True)
class Setup:
    """What every controller builder may use."""

    cfg: TrackConfig
    vehicle: VehicleParams
    normalisation: Normalisation | None
    model: object | None  # a trained Koopman model: A, B, encode((B, c, m) normalised) -> (B, K)
    readout_data: list[tuple[np.ndarray, np.ndarray]] | None = None  # (states, controls) segments for C_ls
    _readouts: dict = field(default_factory=dict, compare=False)

    @property
    def u_phys(self) -> tuple[tuple[float, float], tuple[float, float]]:
        w = self.vehicle.max_steering_wheel
        return (-w, -1.0), (w, 1.0)

    def mpc(self, horizon: int) -> MpcConfig:
        """The shared MPC settings; with control_bounds: actuator the u bounds are the actuator range,
        normalised exactly as the data pipeline normalised the controls."""
        if self.cfg.control_bounds == "normalised" or self.normalisation is None:
            return self.cfg.mpc(horizon)
        lo, hi = self.u_phys
        return self.cfg.mpc(horizon, (self.normalisation.normalise_control(np.array(lo)), self.normalisation.normalise_control(np.array(hi))))

    def readout(self, horizon: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """The least-squares read-out (C, d) for this horizon and its fit report (cached)."""
        if horizon not in self._readouts:
            if not self.readout_data:
                raise ConfigError("track.output least_squares needs training segments to fit the read-out")
            self._readouts[horizon] = fit_latent_readout(
                self.model,
                self.normalisation,
                self.readout_data,
                self.cfg.readout_horizon or horizon,
                self.cfg.readout_windows,
                self.cfg.seed,
                self.cfg.readout_ridge,
            )
        return self._readouts[horizon]


Built = tuple[Controller, Callable[[], dict]]


def _encoder(model: object) -> Callable[[np.ndarray], np.ndarray]:
    return lambda s: np.asarray(model.encode(np.asarray(s)[None, None, :]))[0]


def fit_latent_readout(
    model: object,
    norm: Normalisation,
    segments: list[tuple[np.ndarray, np.ndarray]],
    horizon: int,
    windows: int,
    seed: int,
    ridge: float = 1e-8,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """C_ls, d: the physical state (normalised) read linearly from the whole latent.

    Fitted on latents the controller's own prediction produces: `windows` seeded
    windows of horizon + 1 steps from the training segments, each moved into its
    step-0 vehicle frame (as Alg. 2 does), normalised, encoded at step 0 and
    rolled out with the recorded controls, z_i = A^i z_0 + ...; every (z_i, s_i),
    i = 0 .. horizon, is one least-squares row. (On encoded latents alone the
    fit is degenerate: z = [s; g(s)] holds s exactly, so C = [I 0] would fit.)
    Returns (C, d, report) with the per-output RMSE of both read-outs over the rolled-out windows.
    """
    A, B = np.asarray(model.A, dtype=np.float64), np.asarray(model.B, dtype=np.float64)
    m = norm.m
    long = [(s, u) for s, u in segments if len(s) > horizon]
    if not long:
        raise ConfigError(f"no training segment is longer than {horizon} steps; cannot fit the read-out")
    rng = np.random.default_rng(seed)
    sizes = np.array([len(s) - horizon for s, _ in long], dtype=np.float64)
    which = rng.choice(len(long), size=windows, p=sizes / sizes.sum())
    S, U = [], []
    for i in which:
        s, u = long[int(i)]
        k = int(rng.integers(0, len(s) - horizon))
        w = to_vehicle_frame(s[k : k + horizon + 1], s[k, :3])
        w[:, 2] = relative_yaw(s[k : k + horizon + 1, 2], s[k, 2])
        S.append(w)
        U.append(u[k : k + horizon])
    Sn = norm.normalise_state(np.array(S))  # (W, H+1, m)
    Un = norm.normalise_control(np.array(U))  # (W, H, n)
    z = np.asarray(model.encode(Sn[:, :1]), dtype=np.float64)  # (W, K)
    Z = [z]
    for i in range(horizon):
        z = z @ A.T + Un[:, i] @ B.T
        Z.append(z)
    Z = np.stack(Z, axis=1)  # (W, H+1, K)
    Zf, Yf = Z.reshape(-1, Z.shape[-1]), Sn.reshape(-1, m)
    C, d = fit_readout(Zf, Yf, ridge)
    rmse = lambda P: np.sqrt(((P - Yf) ** 2).mean(0))  # noqa: E731
    report = {
        "horizon": horizon,
        "windows": int(windows),
        "rows": int(len(Zf)),
        "rmse_normalised": {
            "paper": dict(zip(norm.state_names, rmse(Zf[:, :m]).round(6).tolist())),
            "least_squares": dict(zip(norm.state_names, rmse(Zf @ C.T + d).round(6).tolist())),
        },
    }
    return C, d, report


def ddk_controller(setup: Setup, horizon: int, reference: Reference, output: str | None = None) -> Built:
    model, norm = setup.model, setup.normalisation
    if model is None or norm is None:
        raise ConfigError("track: controller 'ddk' needs a model and its normalisation")
    c = int(getattr(getattr(model, "config", None), "c", 1))
    if c != 1:
        raise ConfigError(f"DDK-MPC tracking supports history c = 1 (the paper's); the model has c = {c}")
    output = output or setup.cfg.output
    C = d = None
    if output == "least_squares":
        C, d, _ = setup.readout(horizon)
    latent = LatentModel(A=np.asarray(model.A), B=np.asarray(model.B), m=norm.m, encode=_encoder(model), C=C, d=d)
    lo, hi = setup.u_phys
    tracker = DdkTracker(latent, norm, setup.mpc(horizon), u_phys_min=lo, u_phys_max=hi, anchor=setup.cfg.anchor)

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = tracker.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(tracker.solver.fallbacks))


def ltv_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    if setup.normalisation is None:
        raise ConfigError("track: controller 'ltv' needs the normalisation (it shares DDK-MPC's units and weights)")
    lo, hi = setup.u_phys
    mpc = LtvMpc(bicycle_from_vehicle(setup.vehicle), setup.normalisation, setup.mpc(horizon), dt=DT, u_phys_min=lo, u_phys_max=hi)

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = mpc.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(mpc.solver.fallbacks))


def pure_pursuit_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    cfg, vp = setup.cfg, setup.vehicle
    pp = PurePursuit(
        reference.states,
        PurePursuitConfig(
            k_d=cfg.pp_k_d,
            l_min=cfg.pp_l_min,
            wheelbase=vp.wheelbase,
            steering_ratio=vp.steering_ratio,
            max_steer_wheel=vp.max_steering_wheel,
            kp=cfg.pp_kp,
            ki=cfg.pp_ki,
        ),
    )
    return (lambda s, ref, u: (np.array(pp.step(s, DT)), float("nan"))), dict


# name -> (builder, uses the MPC horizons)
CONTROLLERS: dict[str, tuple[Callable[[Setup, int, Reference], Built], bool]] = {
    "ddk": (ddk_controller, True),
    "ltv": (ltv_controller, True),
    "pure_pursuit": (pure_pursuit_controller, False),
}


def bicycle_from_vehicle(vp: VehicleParams) -> BicycleParams:
    """The LTV-MPC's model from the plant's nominal parameters (what a designer would know)."""
    cf, cr = vp.axle_cornering_stiffness()
    v_ref = 15.0
    wheel_force = min(vp.max_drive_torque, vp.max_power * vp.wheel_radius / v_ref) / vp.wheel_radius
    brake_force = vp.max_brake_pressure * 2 * (vp.brake_gain_front + vp.brake_gain_rear) / vp.wheel_radius
    return BicycleParams(
        mass=vp.mass,
        iz=vp.iz,
        lf=vp.lf,
        lr=vp.lr,
        cf=cf,
        cr=cr,
        mu=vp.mu,
        steering_ratio=vp.steering_ratio,
        a_throttle=wheel_force / vp.mass,
        a_brake=min(brake_force / vp.mass, vp.mu * 9.81),
        drag=0.5 * vp.rho_air * vp.cd_a / vp.mass,
        v_min=vp.v_slip_min,
    )


# ----------------------------------------------------------------------------- closed loop


def run_closed_loop(
    plant: SuvPlant, controller: Controller, reference: Reference, horizon: int, fallbacks: Callable[[], dict] | None = None
) -> Trace:
    ref = reference.states
    T = len(ref)
    s = plant.reset(*ref[0])
    states, controls, times, solves = [s], [], [], []
    u_prev = np.zeros(2)
    # past the end: the reference's preview, then (if that is short) its last point held
    pad = np.vstack([ref, reference.preview, np.repeat(ref[-1:], horizon, axis=0)])
    for k in range(T - 1):
        t0 = time.perf_counter()
        u, t_qp = controller(s, pad[k + 1 : k + 1 + horizon], u_prev)
        times.append(time.perf_counter() - t0)
        u = np.asarray(u, dtype=np.float64)
        solves.append(t_qp)
        s = plant.step(float(u[0]), float(u[1]), DT)
        if not np.all(np.isfinite(s)):
            break
        states.append(s)
        controls.append(u)
        u_prev = u
    solve_s = np.array(solves[: len(controls)])
    return Trace(
        np.array(states),
        np.array(controls),
        np.array(times[: len(controls)]),
        fallbacks() if fallbacks else {},
        solve_s if np.all(np.isfinite(solve_s)) and len(solve_s) else None,
    )


def lateral_errors(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the polyline `path` (M, 2)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-12)
    out = np.empty(len(points))
    for i in range(0, len(points), 256):  # chunks keep the (N, M) temporaries small
        p = points[i : i + 256, None, :]
        t = np.clip(((p - a) * ab).sum(-1) / L2, 0.0, 1.0)
        d = np.hypot(*np.moveaxis(a + t[..., None] * ab - p, -1, 0))
        out[i : i + 256] = d.min(1)
    return out


def tracking_metrics(trace: Trace, reference: Reference) -> tuple[dict, dict[str, np.ndarray]]:
    """(metrics, per-step error series) of one run."""
    ref = reference.states[: len(trace.states)]
    s = trace.states
    yaw_err = np.angle(np.exp(1j * (s[:, 2] - ref[:, 2])))
    errors = {
        "p2p": np.hypot(s[:, 0] - ref[:, 0], s[:, 1] - ref[:, 1]),
        "lateral": lateral_errors(s[:, :2], reference.states[:, :2]),
        "yaw": np.abs(yaw_err),
        "vx": np.abs(s[:, 3] - ref[:, 3]),
        "vy": np.abs(s[:, 4] - ref[:, 4]),
        "yaw_rate": np.abs(s[:, 5] - ref[:, 5]),
    }

    def stats(t: np.ndarray | None) -> dict:
        if t is None or not len(t):
            return {}
        t = t * 1e3
        return {"median": float(np.median(t)), "p99": float(np.percentile(t, 99)), "max": float(t.max())}

    return {
        "mean": {k: float(v.mean()) for k, v in errors.items()},
        "max": {k: float(v.max()) for k, v in errors.items()},
        "step_ms": stats(trace.step_time_s),  # the whole controller call
        "solve_ms": stats(trace.solve_time_s),  # QP update + solve only (MPCs)
        "steps": int(len(trace.controls)),
        "completed": bool(len(trace.states) == len(reference.states)),
        "fallbacks": {str(k): int(v) for k, v in trace.fallbacks.items()},
    }, errors


def run_track(
    references: list[Reference],
    cfg: TrackConfig,
    model: object | None = None,
    normalisation: Normalisation | None = None,
    vehicle: VehicleParams | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    readout_data: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[dict, dict]:
    """Every controller x horizon x reference. Returns (metrics, traces) keyed [controller][Np|Nc][reference].

    progress(done, total, what) is called before each closed-loop run (done runs so far, of total).

    With compare_outputs, "ddk" (output = cfg.output) is followed by "ddk_<other output>".
    readout_data: training (states, controls) segments, physical, for the least-squares read-out.
    """
    setup = Setup(cfg, vehicle or VehicleParams(), normalisation, model, readout_data)
    metrics: dict = {}
    traces: dict = {}
    runs: list[tuple[str, Callable]] = []
    for name in cfg.controllers:
        build, uses_horizon = CONTROLLERS[name]
        runs.append((name, build))
        if name == "ddk" and cfg.compare_outputs:
            other = next(o for o in OUTPUTS if o != cfg.output)
            runs.append((f"ddk_{other}", lambda st, h, r, o=other: ddk_controller(st, h, r, o)))
    plan = [(name, build, name not in CONTROLLERS or CONTROLLERS[name][1]) for name, build in runs]
    total = sum(len(cfg.horizons) if uses else 1 for _, _, uses in plan) * len(references)
    done = 0
    for name, build, uses_horizon in plan:
        for horizon in cfg.horizons if uses_horizon else (1,):
            key_h = f"{horizon}|{horizon}" if uses_horizon else "-"
            for ref in references:
                if progress:
                    progress(done, total, f"{name} {key_h} {ref.name}")
                done += 1
                ctl, fallbacks = build(setup, horizon, ref)
                trace = run_closed_loop(SuvPlant(setup.vehicle, dt=cfg.dt_sim), ctl, ref, horizon, fallbacks)
                m, errs = tracking_metrics(trace, ref)
                metrics.setdefault(name, {}).setdefault(key_h, {})[ref.name] = m
                traces.setdefault(name, {}).setdefault(key_h, {})[ref.name] = (trace, errs)
    metrics = dict(metrics)
    # Non-mapping entries, so that readers iterating controller -> Np|Nc -> reference skip them.
    metrics["aggregate"] = aggregate_rows(metrics)
    if setup._readouts:
        metrics["readout"] = [setup._readouts[h][2] for h in sorted(setup._readouts)]
    return metrics, traces


COLUMNS = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")


def _runs(metrics: dict):
    for name, by_h in metrics.items():
        if isinstance(by_h, dict):
            for h, by_ref in by_h.items():
                yield name, h, list(by_ref.values())


def aggregate_rows(metrics: dict) -> list[dict]:
    """Per controller and Np|Nc over all references (paper Table IX): mean of the runs' means, max of their
    maxes; times: median of the runs' medians, max of their p99 and max; fallbacks summed."""
    out = []
    for name, h, runs in _runs(metrics):
        row = {
            "controller": name,
            "horizon": h,
            "references": len(runs),
            "completed": sum(bool(r["completed"]) for r in runs),
            "mean": {c: float(np.mean([r["mean"][c] for r in runs])) for c in COLUMNS},
            "max": {c: float(np.max([r["max"][c] for r in runs])) for c in COLUMNS},
            "fallbacks": int(sum(sum(r["fallbacks"].values()) for r in runs)),
        }
        for key in ("step_ms", "solve_ms"):
            if all(r.get(key) for r in runs):
                row[key] = {
                    "median": float(np.median([r[key]["median"] for r in runs])),
                    "p99": float(np.max([r[key]["p99"] for r in runs])),
                    "max": float(np.max([r[key]["max"] for r in runs])),
                }
        out.append(row)
    return out


def summary_table(metrics: dict) -> str:
    """Markdown table as the paper's Table IX: mean and max over all references, per controller and horizon."""
    rows = metrics.get("aggregate") if isinstance(metrics.get("aggregate"), list) else aggregate_rows(metrics)
    lines = [
        "| stat | controller | Np|Nc | P2P (m) | Lat (m) | yaw (rad) | vx (m/s) | vy (m/s) | yaw rate (rad/s) "
        "| T_s QP median / p99 / max (ms) | step median / p99 / max (ms) | fallbacks | completed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda t: " / ".join(f"{t[k]:.3f}" for k in ("median", "p99", "max")) if t else "-"  # noqa: E731
    for stat in ("mean", "max"):
        for r in rows:
            lines.append(
                f"| {stat} | {r['controller']} | {r['horizon']} | "
                + " | ".join(f"{r[stat][c]:.3f}" for c in COLUMNS)
                + f" | {fmt(r.get('solve_ms'))} | {fmt(r.get('step_ms'))} | {r['fallbacks']} | {r['completed']}/{r['references']} |"
            )
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- stage edges


def load_test_references(episodes_dir, cfg: TrackConfig) -> tuple[list[Reference], Normalisation]:
    """The test-split references and the episodes' normalisation (read at the stage's edge)."""
    from pathlib import Path

    from pipeline.errors import InputError

    d = Path(episodes_dir)
    test_path, norm_path = d / "test.parquet", d / "normalisation.json"
    if not norm_path.is_file():
        raise InputError(norm_path, "no normalisation.json in the episodes folder")
    try:
        norm = Normalisation.load(norm_path)
    except (ValueError, KeyError) as exc:
        raise InputError(norm_path, f"not a normalisation file ({exc})") from None
    refs: list[Reference] = []
    if cfg.references:
        if not test_path.is_file():
            raise InputError(test_path, "no test split in the episodes folder")
        refs = references_from_episodes(pd.read_parquet(test_path), cfg.references, cfg.reference_s, cfg.seed, preview_steps=max(cfg.horizons))
    return refs, norm


def load_training_segments(episodes_dir) -> list[tuple[np.ndarray, np.ndarray]]:
    """(states (T, 6), controls (T, 2)) physical, per contiguous segment of the training split."""
    from pathlib import Path

    from pipeline.errors import InputError

    path = Path(episodes_dir) / "train.parquet"
    if not path.is_file():
        raise InputError(path, "no training split in the episodes folder (the least-squares read-out is fitted on it)")
    df = pd.read_parquet(path)
    keys = [k for k in ("episode", "segment") if k in df.columns]
    missing = [c for c in (*STATES, "steer", "pedal") if c not in df.columns]
    if missing or not keys:
        raise InputError(path, f"training split lacks column(s) {missing or ['episode']}")
    return [(g[list(STATES)].to_numpy(np.float64), g[["steer", "pedal"]].to_numpy(np.float64)) for _, g in df.groupby(keys, sort=True)]


def _readout_section(metrics: dict) -> str:
    fits = metrics.get("readout")
    if not isinstance(fits, list) or not fits:
        return ""
    names = list(fits[0]["rmse_normalised"]["paper"])
    lines = [
        "\n## DDK-MPC output matrix: paper C = [I 0] vs least-squares read-out C_ls\n",
        "With A block-diagonal the first m latent entries evolve on their own (pairs (x, y), (yaw, vx), "
        "(vy, yaw rate)), so under the paper's C predicted position never integrates velocity. C_ls reads "
        "the state from every latent mode; it is fitted once per horizon on latents rolled out over "
        "training windows. RMSE (normalised units) of each read-out over those rolled-out windows:\n",
        "| N_p | read-out | " + " | ".join(names) + " |",
        "|---|---|" + "---|" * len(names),
    ]
    for f in fits:
        for k in ("paper", "least_squares"):
            lines.append(f"| {f['horizon']} | {k} | " + " | ".join(f"{f['rmse_normalised'][k][n]:.4f}" for n in names) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(out, metrics: dict, traces: dict, references: list[Reference]) -> list[str]:
    """metrics.json (controller -> Np|Nc -> reference -> metrics), report.md (Table IX), plots; returns file names."""
    import json
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    table = summary_table(metrics)
    (out / "report.md").write_text(
        "# Closed-loop P2P tracking on the synthetic SUV\n\n"
        f"References: {', '.join(r.name for r in references)}. Errors are absolute, "
        "mean and max over all references (mean of the runs' means, max of their maxes). T_s QP is the OSQP update + "
        "solve per 20 ms step (median of the runs' medians, max of their p99 / max); step is the whole controller "
        "call (frame change, encoding or linearisation and QP rebuild, solve). `ddk` is DDK-MPC with the configured "
        "output matrix, `ddk_<other>` the same controller with the other one (track.output, track.compare_outputs).\n\n"
        + table
        + _readout_section(metrics)
    )
    written = ["metrics.json", "report.md"]
    names = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
    for ref in references:
        fig, ax = plt.subplots(figsize=(7, 6))
        ax.plot(ref.states[:, 0], ref.states[:, 1], "k-", lw=2, label="reference")
        ax.plot(ref.states[0, 0], ref.states[0, 1], "ko")
        fig_e, axes = plt.subplots(len(names), 1, figsize=(8, 12), sharex=True)
        for ctl, by_h in traces.items():
            for h, by_ref in by_h.items():
                if ref.name not in by_ref:
                    continue
                trace, errs = by_ref[ref.name]
                label = f"{ctl} {h}" if h != "-" else ctl
                ax.plot(trace.states[:, 0], trace.states[:, 1], lw=1, label=label)
                t = np.arange(len(trace.states)) * DT
                for a, n in zip(axes, names):
                    a.plot(t, errs[n], lw=0.8, label=label)
                    a.set_ylabel(n)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(fontsize=7)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        (out / "plots").mkdir(exist_ok=True)
        for f, suffix in ((fig, "path"), (fig_e, "errors")):
            name = f"plots/{ref.name}_{suffix}.png"
            f.tight_layout()
            f.savefig(out / name, dpi=110)
            plt.close(f)
            written.append(name)
    return written
