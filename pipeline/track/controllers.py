"""The controllers of the tracking stage (registry `CONTROLLERS`) and the settings they share.

  ddk           DDK-MPC on a trained Koopman model (ddk.mpc.DdkTracker)
  ltv           LTV-MPC, a dynamic bicycle model linearised each step (ddk.ltv_mpc.LtvMpc)
  pure_pursuit  Pure Pursuit + speed PID; tracks the path, not the time schedule

Both MPCs share the cost, weights and bounds (normalised units, `TrackConfig`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ddk.ltv_mpc import LtvMpc
from ddk.mpc import NOMINALS, SOLVERS, DdkTracker, LatentModel, MpcConfig
from ddk.normalise import Normalisation
from ddk.pure_pursuit import PurePursuit, PurePursuitConfig
from ddk.readout import fit_latent_readout
from pipeline.car import TrackedCar, bicycle_from_vehicle  # noqa: F401 (bicycle_from_vehicle: re-exported)
from pipeline.channels import DT
from pipeline.errors import ConfigError
from pipeline.track.references import Reference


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
    solver: str = "daqp"  # QP solver of both MPCs (ddk.mpc.SOLVERS)
    # "actuator": u bounds are the plant's actuator range (steering wheel, pedal -1..1) moved into
    # normalised units; "normalised": u_min/u_max as given, in normalised units (the paper's [-1, 1])
    control_bounds: str = "actuator"
    # DDK-MPC output matrix: "paper" = first m latent entries; "least_squares" = a read-out of
    # the physical state from the whole latent, fitted on rolled-out training windows;
    # "linearised" = the model's own read-out linearised along the predicted latent trajectory
    # each step (one output matrix per prediction step)
    output: str = "least_squares"
    compare_outputs: bool = True  # also run DDK-MPC with each other output, as controller ddk_<output>
    readout_iterations: int = 1  # linearised: linearise-and-solve passes per control step
    readout_nominal: str = "hold"  # linearised: along u_prev held ("hold") or the last plan shifted ("plan")
    # DDK-MPC: weight of the newest measured open-loop error profile in its running average (0 = off;
    # ddk.mpc.DdkTracker): the model's recent i-step errors added to its i-step predictions
    error_profile: float = 0.0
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
        if self.readout_nominal not in NOMINALS:
            raise ConfigError(f"track.readout_nominal must be one of {list(NOMINALS)}, got {self.readout_nominal!r}")
        if not 0.0 <= self.error_profile <= 1.0:
            raise ConfigError(f"track.error_profile must lie in [0, 1], got {self.error_profile}")
        if self.readout_iterations < 1:
            raise ConfigError(f"track.readout_iterations must be >= 1, got {self.readout_iterations}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"track.solver must be one of {list(SOLVERS)}, got {self.solver!r}")
        # the MPC's vectors: one weight per state (q) and one entry per control (the rest), checked here, not mid-run
        for name, need in (("q", 6), ("r", 2), ("u_min", 2), ("u_max", 2), ("du_min", 2), ("du_max", 2)):
            if len(getattr(self, name)) != need:
                raise ConfigError(
                    f"track.{name}: needs {need} entries (one per {'state' if name == 'q' else 'control'}), got {len(getattr(self, name))}"
                )
        try:
            self.mpc(int(max(self.horizons)))
        except ConfigError as exc:  # MpcConfig's ranges (weights >= 0, bounds ordered), named as track's keys
            raise ConfigError(f"track.{str(exc).removeprefix('mpc.')}") from None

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
            solver=self.solver,
        )


OUTPUTS = ("paper", "least_squares", "linearised")


class Controller(Protocol):
    """(state, reference horizon, u_prev) -> (control, QP solve time [s] or nan when there is no QP)."""

    def __call__(self, state: np.ndarray, horizon_ref: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float]: ...


@dataclass(frozen=True)
class Setup:
    """What every controller builder may use."""

    cfg: TrackConfig
    car: TrackedCar  # the plant and what the controllers know of the car
    normalisation: Normalisation | None
    model: object | None  # a trained Koopman model: A, B, encode((B, c, m) normalised) -> (B, K)
    readout_data: list[tuple[np.ndarray, np.ndarray]] | None = None  # (states, controls) segments for C_ls
    _readouts: dict = field(default_factory=dict, compare=False)

    @property
    def u_phys(self) -> tuple[tuple[float, float], tuple[float, float]]:
        (s_lo, s_hi), (p_lo, p_hi) = self.car.steer_range, self.car.pedal_range
        return (s_lo, p_lo), (s_hi, p_hi)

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
            try:
                self._readouts[horizon] = fit_latent_readout(
                    self.model,
                    self.normalisation,
                    self.readout_data,
                    self.cfg.readout_horizon or horizon,
                    self.cfg.readout_windows,
                    self.cfg.seed,
                    self.cfg.readout_ridge,
                )
            except ValueError as exc:
                raise ConfigError(f"track: {exc}") from None
        return self._readouts[horizon]


Built = tuple[Controller, Callable[[], dict]]


def _encoder(model: object) -> Callable[[np.ndarray], np.ndarray]:
    return lambda s: np.asarray(model.encode(np.asarray(s)[None, None, :]))[0]


def ddk_controller(setup: Setup, horizon: int, reference: Reference, output: str | None = None) -> Built:
    model, norm = setup.model, setup.normalisation
    if model is None or norm is None:
        raise ConfigError("track: controller 'ddk' needs a model and its normalisation")
    c = int(getattr(getattr(model, "config", None), "c", 1))
    if c != 1:
        raise ConfigError(f"DDK-MPC tracking supports history c = 1 (the paper's); the model has c = {c}")
    output = output or setup.cfg.output
    C = d = linearise = None
    if output == "least_squares":
        C, d, _ = setup.readout(horizon)
    if output == "linearised":
        linearise = getattr(model, "read_linearised", None)
        if linearise is None:
            raise ConfigError("track.output linearised needs a model whose read-out can be linearised (a Koopman model)")
    latent = LatentModel(A=np.asarray(model.A), B=np.asarray(model.B), m=norm.m, encode=_encoder(model), C=C, d=d, linearise=linearise)
    lo, hi = setup.u_phys
    tracker = DdkTracker(
        latent,
        norm,
        setup.mpc(horizon),
        u_phys_min=lo,
        u_phys_max=hi,
        anchor=setup.cfg.anchor,
        linearised=output == "linearised",
        iterations=setup.cfg.readout_iterations,
        nominal=setup.cfg.readout_nominal,
        error_profile=setup.cfg.error_profile,
    )

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = tracker.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(tracker.solver.fallbacks))


def ltv_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    if setup.normalisation is None:
        raise ConfigError("track: controller 'ltv' needs the normalisation (it shares DDK-MPC's units and weights)")
    lo, hi = setup.u_phys
    mpc = LtvMpc(setup.car.bicycle, setup.normalisation, setup.mpc(horizon), dt=DT, u_phys_min=lo, u_phys_max=hi)

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = mpc.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(mpc.solver.fallbacks))


def pure_pursuit_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    cfg, car = setup.cfg, setup.car
    pp = PurePursuit(
        reference.states,
        PurePursuitConfig(
            k_d=cfg.pp_k_d,
            l_min=cfg.pp_l_min,
            wheelbase=car.wheelbase,
            steering_ratio=car.steering_ratio,
            max_steer_wheel=max(abs(car.steer_range[0]), abs(car.steer_range[1])),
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
