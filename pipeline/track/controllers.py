"""The controllers of the tracking stage (registry `CONTROLLERS`) and the settings they share.

  ddk           DDK-MPC on a trained Koopman model: ddk.mpc.DdkTracker (output paper, or least_squares
                with pose latent), ddk.mpc_linearised.KinematicTracker (least_squares or linearised, pose
                kinematic), ddk.mpc_linearised.LinearisedTracker (linearised, pose latent)
  ltv           LTV-MPC, a dynamic bicycle model linearised each step (ddk.ltv_mpc.LtvMpc)
  pure_pursuit  Pure Pursuit + speed PID; tracks the path, not the time schedule

Both MPCs share the cost, weights and bounds (normalised units, `TrackConfig`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Annotated, Literal, Protocol

import numpy as np
from pydantic import Field, Strict, field_validator

from ddk.config import Bool, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt, Str, config
from ddk.ltv_mpc import LtvMpc, fit_pose_scale
from ddk.mpc import DdkTracker, LatentModel, MpcConfig, MpcSettings
from ddk.mpc_linearised import KinematicTracker, LinearisedTracker, Nominal
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel, LinearisableReadout
from ddk.pure_pursuit import PurePursuit, PurePursuitCar, PurePursuitConfig
from ddk.readout import fit_latent_readout, refit_input_gain
from pipeline.channels import DT, STATE
from pipeline.errors import ConfigError
from pipeline.track.car import TrackedCar, bicycle_from_vehicle  # noqa: F401 (bicycle_from_vehicle: re-exported)
from pipeline.track.references import Reference

OUTPUTS = ("paper", "least_squares", "linearised")
Output = Literal["paper", "least_squares", "linearised"]

# the MPC weights params.yaml ships (docs/tuning.md); MpcSettings' own defaults are the paper's Table III
TRACK_MPC = MpcSettings(q=(1000.0, 1000.0, 100.0, 10.0, 1.0, 1.0), r=(3.0, 1.0))
STATES, CONTROLS = len(STATE), 2  # q: one weight per state (STATE); r and the bounds: one per control (steer, pedal)


@config(section="track")
class TrackConfig:
    """The `track:` section of params.yaml: the closed-loop runs, DDK-MPC's output, the shared MPC (`mpc`) and Pure Pursuit (`pure_pursuit`)."""

    horizons: Annotated[tuple[PositiveInt, ...], Field(min_length=1)] = (30, 40)  # N_p = N_c of each MPC run
    controllers: tuple[Str, ...] = ("ddk", "ltv", "pure_pursuit")  # CONTROLLERS
    # DDK-MPC output matrix: "paper" = first m latent entries; "least_squares" = a read-out of
    # the physical state from the whole latent, fitted on rolled-out training windows;
    # "linearised" = the model's own read-out linearised along the predicted latent trajectory
    # each step (one output matrix per prediction step). linearised is the default: C_ls reads back
    # a fraction of the model's steering response and DDK-MPC on it chattered (docs/2026-12-24-chatter-cause.md)
    output: Output = "linearised"
    # DDK-MPC's pose outputs with output least_squares or linearised: "kinematic" = integrated from the
    # predicted velocities and linearised each step along the nominal plan (ddk.mpc_linearised.KinematicTracker,
    # as a model with pose kinematic predicts); "latent" = read from z like the other states
    pose: Literal["kinematic", "latent"] = "kinematic"
    # also run DDK-MPC with each other output, as controller ddk_<output>, and with pose kinematic the
    # latent pose as ddk_latent_pose
    compare_outputs: Bool = True
    readout_iterations: PositiveInt = 1  # linearised, kinematic: linearise-and-solve passes per control step
    readout_nominal: Literal["hold", "plan"] = "hold"  # linearised, kinematic: along u_prev held ("hold") or the last plan shifted ("plan")
    # DDK-MPC: weight of the newest measured open-loop error profile in its running average (0 = off;
    # ddk.mpc.ErrorProfile): the model's recent i-step errors added to its i-step predictions
    error_profile: Annotated[float, Strict(), Field(ge=0, le=1)] = 0.0
    readout_windows: PositiveInt = 2000  # training windows for the least-squares read-out
    readout_ridge: NonNegativeFloat = 1e-8
    readout_horizon: NonNegativeInt = 0  # steps each read-out window is rolled out over; 0 = the MPC horizon
    # DDK-MPC's input matrix with output least_squares: "learned" = the model's B; "column_gains" / "least_squares" =
    # one factor per control column / all of B refitted on the read-out's windows with A and C_ls held
    # (ddk.readout.fit_input_gain; the model file is kept). The data give the learned gain back
    # (docs/2026-12-23-mpc-chatter.md), so learned is the default
    input_gain: Literal["learned", "column_gains", "least_squares"] = "learned"
    anchor: Bool = False  # DDK-MPC: offset-free output-disturbance correction (ddk.mpc.DdkTracker)
    # DDK-MPC with pose kinematic: offset-free velocities, the gain of the velocity-drift observer
    # (ddk.mpc_linearised.VelocityObserver; 0 = off, then `anchor` as for the other outputs)
    observer: Annotated[float, Strict(), Field(ge=0, le=1)] = 0.03
    # "actuator": u bounds are the plant's actuator range (steering wheel, pedal -1..1) moved into
    # normalised units; "normalised": mpc.u_min/u_max as given, in normalised units (the paper's [-1, 1])
    control_bounds: Literal["actuator", "normalised"] = "actuator"
    # both MPCs' cost, weights, bounds and QP solver, normalised units; N_p and N_c come from `horizons`
    mpc: MpcSettings = TRACK_MPC
    references: NonNegativeInt = 2  # windows of the test split
    reference_s: PositiveFloat = 30.0  # length of each [s]
    # the test windows as the controllers get them and are scored against: the logged states through a cubic
    # Savitzky-Golay fit over this many seconds (pipeline.track.noise.smooth), the log's measurement noise
    # removed as a planner's trajectory has none; 0 = the logged states as they are. The hand-made course,
    # driven on the plant, has no noise and is never smoothed
    reference_smoothing_s: NonNegativeFloat = 0.5
    hand_made: Bool = True
    dt_sim: PositiveFloat = 0.002
    pure_pursuit: PurePursuitConfig = PurePursuitConfig()
    seed: NonNegativeInt = 0
    workers: PositiveInt = 2  # processes running the closed loops (1 = in-process); changes timings, not trajectories

    @field_validator("mpc", mode="before")
    @classmethod
    def _over_the_shipped_mpc(cls, value: object) -> object:
        """A `track.mpc` mapping changes the keys it names; the others keep track's values (TRACK_MPC), not MpcSettings' paper defaults."""
        if isinstance(value, Mapping):
            given = sorted({"n_p", "n_c"} & set(value))  # MpcConfig's horizons: say where they come from, not just "unknown"
            if given:
                raise ValueError(f"{' and '.join(given)} {'is' if len(given) == 1 else 'are'} set by track.horizons (N_p = N_c = each horizon)")
            return {**dataclasses.asdict(TRACK_MPC), **value}
        return value

    def __post_init__(self) -> None:
        unknown = set(self.controllers) - set(CONTROLLERS)
        if unknown:
            raise ConfigError(f"track.controllers: unknown {sorted(unknown)} (known: {sorted(CONTROLLERS)})")
        # the MPC's vectors: one weight per state (q) and one entry per control (the rest), checked here, not mid-run
        mpc = self.mpc
        for name, need in (("q", STATES), ("r", CONTROLS), ("u_min", CONTROLS), ("u_max", CONTROLS), ("du_min", CONTROLS), ("du_max", CONTROLS)):
            if len(getattr(mpc, name)) != need:
                what = "state" if name == "q" else "control"
                raise ConfigError(f"track.mpc.{name}: needs {need} entries (one per {what}), got {len(getattr(mpc, name))}")
        for lo, hi in (("u_min", "u_max"), ("du_min", "du_max")):
            if any(a > b for a, b in zip(getattr(mpc, lo), getattr(mpc, hi), strict=True)):
                raise ConfigError(f"track.mpc.{lo}: exceeds track.mpc.{hi} ({list(getattr(mpc, lo))} > {list(getattr(mpc, hi))})")

    def mpc_for(self, horizon: int, u_bounds: tuple[np.ndarray, np.ndarray] | None = None) -> MpcConfig:
        """The MPC settings of one run: N_p = N_c = horizon; u_bounds (normalised) replace u_min/u_max when given (control_bounds: actuator)."""
        mpc = self.mpc.with_horizon(horizon)
        if u_bounds is None:
            return mpc
        return dataclasses.replace(mpc, u_min=tuple(float(v) for v in u_bounds[0]), u_max=tuple(float(v) for v in u_bounds[1]))


class Controller(Protocol):
    """(state, reference horizon, u_prev) -> (control, QP solve time [s] or nan when there is no QP)."""

    def __call__(self, state: np.ndarray, horizon_ref: np.ndarray, u_prev: np.ndarray, /) -> tuple[np.ndarray, float]: ...  # positional


@dataclass(frozen=True)
class Setup:
    """What every controller builder may use."""

    cfg: TrackConfig
    car: TrackedCar  # the plant and what the controllers know of the car
    normalisation: Normalisation | None
    model: LatentLinearModel | None  # a trained Koopman model: A, B, encode((B, c, m) normalised) -> (B, K)
    readout_data: list[tuple[np.ndarray, np.ndarray]] | None = None  # (states, controls) segments for C_ls
    # the training segments LTV-MPC's pose scale is fitted on where DDK's model has one (`ltv_pose_scale`)
    train_segments: list[tuple[np.ndarray, np.ndarray]] | None = None
    # LTV-MPC's units, where they are not `normalisation`: the episodes' (in velocities) beside a DDK model in
    # curvature coordinates, whose own normalisation DDK-MPC then plans in (model.coordinates); None: `normalisation`
    ltv_normalisation: Normalisation | None = None
    _readouts: dict = field(default_factory=dict, compare=False)
    _input_gains: dict = field(default_factory=dict, compare=False)

    @property
    def u_phys(self) -> tuple[tuple[float, float], tuple[float, float]]:
        (s_lo, s_hi), (p_lo, p_hi) = self.car.steer_range, self.car.pedal_range
        return (s_lo, p_lo), (s_hi, p_hi)

    def mpc(self, horizon: int) -> MpcConfig:
        """The shared MPC settings; with control_bounds: actuator the u bounds are the actuator range,
        normalised exactly as the data pipeline normalised the controls."""
        if self.cfg.control_bounds == "normalised" or self.normalisation is None:
            return self.cfg.mpc_for(horizon)
        lo, hi = self.u_phys
        return self.cfg.mpc_for(horizon, (self.normalisation.normalise_control(np.array(lo)), self.normalisation.normalise_control(np.array(hi))))

    def readout(self, horizon: int) -> tuple[np.ndarray, np.ndarray, dict]:
        """The least-squares read-out (C, d) for this horizon and its fit report (cached)."""
        if horizon not in self._readouts:
            if not self.readout_data:
                raise ConfigError("track.output least_squares needs training segments to fit the read-out")
            if self.model is None or self.normalisation is None:
                raise ConfigError("track.output least_squares needs a model and its normalisation")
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

    @functools.cached_property
    def ltv_pose_scale(self) -> np.ndarray | None:
        """LTV-MPC's pose scale: where DDK's model integrates its pose with a fitted velocity scale (train.pose_scale),
        the car's own bicycle gets one fitted the same way on the training segments (ddk.ltv_mpc.fit_pose_scale);
        None otherwise, or where the segments cannot tell it (metrics.json says which: `pose_scale.ltv`)."""
        if self.model is None or self.model.pose_scale is None or not self.train_segments:
            return None
        try:
            return fit_pose_scale(self.car.bicycle, self.train_segments)
        except ValueError:  # too short or too straight: the velocities as they are
            return None

    def input_matrix(self, horizon: int) -> np.ndarray:
        """DDK-MPC's B for this horizon: the model's, or with track.input_gain refitted with A and C_ls held (cached)."""
        if self.model is None or self.normalisation is None:
            raise ConfigError("track: DDK-MPC needs a model and its normalisation")
        if self.cfg.input_gain == "learned":
            return np.asarray(self.model.B)
        if horizon not in self._input_gains:
            C, d, _ = self.readout(horizon)
            self._input_gains[horizon] = refit_input_gain(
                self.model,
                self.normalisation,
                self.readout_data or [],
                self.cfg.readout_horizon or horizon,
                self.cfg.readout_windows,
                self.cfg.seed,
                C,
                d,
                self.cfg.input_gain,
            )
        return self._input_gains[horizon][0]

    def fitted_readouts(self) -> list[dict]:
        """The fit report of every read-out fitted so far, by horizon (what the track metrics record), with its input-gain refit when there is one."""
        return [
            {**self._readouts[h][2], **({"input_gain": self._input_gains[h][1]} if h in self._input_gains else {})} for h in sorted(self._readouts)
        ]


Built = tuple[Controller, Callable[[], dict]]


def _encoder(model: LatentLinearModel) -> Callable[[np.ndarray], np.ndarray]:
    return lambda s: np.asarray(model.encode(np.asarray(s)[None, None, :]))[0]


def ddk_controller(setup: Setup, horizon: int, reference: Reference, output: str | None = None, pose: str | None = None) -> Built:
    tracker = ddk_tracker(setup, horizon, output, pose)

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = tracker.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(tracker.solver.fallbacks))


def ddk_tracker(setup: Setup, horizon: int, output: str | None = None, pose: str | None = None) -> DdkTracker:
    """The DDK-MPC tracker the track stage runs (output and pose default to track's): also what `ddk export mpc` exports."""
    model, norm = setup.model, setup.normalisation
    if model is None or norm is None:
        raise ConfigError("track: controller 'ddk' needs a model and its normalisation")
    c = int(model.history)
    if c != 1:
        raise ConfigError(f"DDK-MPC tracking supports history c = 1 (the paper's); the model has c = {c}")
    output = output or setup.cfg.output
    kinematic = output in ("least_squares", "linearised") and (pose or setup.cfg.pose) == "kinematic"  # paper reads the pose from z
    C = d = linearise = None
    B = np.asarray(model.B)
    if output == "least_squares":
        C, d, _ = setup.readout(horizon)
        B = setup.input_matrix(horizon)  # the refit needs C_ls: with the other outputs B stays the model's
    if output == "linearised":  # with pose kinematic its velocities; with pose latent every state
        if not isinstance(model, LinearisableReadout):
            raise ConfigError("track.output linearised needs a model whose read-out can be linearised (a Koopman model)")
        linearise = model.read_linearised
    latent = LatentModel(A=np.asarray(model.A), B=B, m=norm.m, encode=_encoder(model), C=C, d=d, linearise=linearise)
    cfg, (lo, hi), mpc = setup.cfg, setup.u_phys, setup.mpc(horizon)
    nominal = Nominal(along=cfg.readout_nominal, iterations=cfg.readout_iterations)
    lag = model.input_lag  # the actuators' lag the model was trained with (model.input_lag_s)
    tracker: DdkTracker
    if output == "linearised" and not kinematic:
        tracker = LinearisedTracker(
            latent, norm, mpc, nominal, u_phys_min=lo, u_phys_max=hi, anchor=cfg.anchor, error_profile=cfg.error_profile, input_lag=lag
        )
    elif kinematic:
        tracker = KinematicTracker(
            latent,
            norm,
            mpc,
            nominal,
            observer=cfg.observer,
            dt=DT,
            u_phys_min=lo,
            u_phys_max=hi,
            anchor=cfg.anchor,
            error_profile=cfg.error_profile,
            linearise_velocities=output == "linearised",
            input_lag=lag,
            pose_scale=model.pose_scale,  # the kinematic pose the model's own read-out integrates (train.pose_scale)
        )
    else:  # the paper's C, or C_ls with the pose read from z
        tracker = DdkTracker(latent, norm, mpc, u_phys_min=lo, u_phys_max=hi, anchor=cfg.anchor, error_profile=cfg.error_profile, input_lag=lag)
    return tracker


def ltv_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    norm = setup.ltv_normalisation or setup.normalisation
    if norm is None:
        raise ConfigError("track: controller 'ltv' needs the normalisation (it shares DDK-MPC's units and weights)")
    lo, hi = setup.u_phys
    mpc = LtvMpc(setup.car.bicycle, norm, setup.mpc(horizon), dt=DT, u_phys_min=lo, u_phys_max=hi, pose_scale=setup.ltv_pose_scale)

    def ctl(s: np.ndarray, ref: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, float]:
        out, plan = mpc.step(s, ref, u)
        return out, plan.solve_time_s

    return ctl, (lambda: dict(mpc.solver.fallbacks))


def pure_pursuit_controller(setup: Setup, horizon: int, reference: Reference) -> Built:
    cfg, car = setup.cfg, setup.car
    pp = PurePursuit(
        reference.states,
        PurePursuitCar(
            wheelbase=car.wheelbase,
            steering_ratio=car.steering_ratio,
            max_steer_wheel=max(abs(car.steer_range[0]), abs(car.steer_range[1])),
        ),
        cfg.pure_pursuit,
    )
    return (lambda s, ref, u: (np.array(pp.step(s, DT)), float("nan"))), dict


# name -> (builder, uses the MPC horizons)
CONTROLLERS: dict[str, tuple[Callable[[Setup, int, Reference], Built], bool]] = {
    "ddk": (ddk_controller, True),
    "ltv": (ltv_controller, True),
    "pure_pursuit": (pure_pursuit_controller, False),
}
