"""The Koopman models' settings: the `model:` section (ModelConfig) and the paper's variants (VARIANTS).

Which of the four methods the paper compares is one row of `VARIANTS` (ddk.model builds the
network from it); nothing else branches on the variant's name. `variant_config` is the
settings a variant trains with.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Annotated, Any, Literal, get_args

from pydantic import Field, Strict

from ddk.config import Bool, Length, NonNegativeFloat, PositiveFloat, PositiveInt, Str, config
from ddk.errors import ConfigError
from ddk.mlp import ACTIVATIONS


@dataclass(frozen=True)
class Variant:
    concat_state: bool  # z = [s; encoder(.)] (the first m latent entries are the physical state)
    operator: str  # key of OPERATORS
    readout: Readout | None = None  # a fixed read-out; None: ModelConfig.readout
    # True: the paper's latent dynamics whatever ModelConfig says (state_dynamics diagonal, the frame
    # as given): the comparison variants stay the paper's methods, only DDK takes our departures
    paper_dynamics: bool = False


Readout = Literal["paper", "residual", "modes"]
READOUTS: tuple[str, ...] = get_args(Readout)
StateDynamics = Literal["diagonal", "coupled"]
STATE_DYNAMICS: tuple[str, ...] = get_args(StateDynamics)
Pose = Literal["latent", "kinematic", "auto"]
POSES: tuple[str, ...] = get_args(Pose)
Coordinates = Literal["velocities", "curvature", "auto"]

# The paper's comparison (Sec. IV): DDK and its weak version, and the dense-matrix methods; plus
# DDK with the paper's pure decoder, scored beside DDK's read-out. Without the state in z there is
# no state part to read residually from: the weak variants keep the paper's decoder. Only `ddk`
# follows model.state_dynamics, model.canonical_frame, model.pose, model.input_lag_s and model.coordinates; ddk_paper is the paper's DDK throughout.
VARIANTS: dict[str, Variant] = {
    "ddk": Variant(concat_state=True, operator="eigen"),
    "ddk_paper": Variant(concat_state=True, operator="eigen", readout="paper", paper_dynamics=True),
    "wddk": Variant(concat_state=False, operator="eigen", readout="paper", paper_dynamics=True),
    "deepedmd": Variant(concat_state=True, operator="dense", paper_dynamics=True),
    "lran": Variant(concat_state=False, operator="dense", readout="paper", paper_dynamics=True),
}


Radius = Annotated[float, Strict(), Field(gt=0, le=1)]  # (0, 1]


@config(section="model")
class ModelConfig:
    """The `model:` section of params.yaml (plus m, n, which the data fix)."""

    K: PositiveInt = 16  # latent size (paper: 16 for the real SUV)
    c: PositiveInt = 1  # past frames stacked as the encoder's input
    m: PositiveInt = 6
    n: PositiveInt = 2
    encoder_hidden: tuple[PositiveInt, ...] = (64, 128)  # paper: [mc, 64, 128, K - m]
    decoder_hidden: tuple[PositiveInt, ...] = (128, 64, 64)  # paper: [K, 128, 64, 64, m]
    activation: Str = "elu"  # a key of ACTIVATIONS
    stable: Bool = True  # eigenvalues r e^{i theta} with r < max_radius; False: the paper's free (C, P, R)
    max_radius: Radius = 0.99999
    init_radius: Annotated[tuple[Radius, ...], Length(2)] = (0.85, 0.9999)  # [low, high] of the initial eigenvalue moduli
    init_angle_max: NonNegativeFloat = 0.02  # [rad per step]
    init_b_std: NonNegativeFloat = 0.01
    # A model file written before read-outs existed has no `readout` key: `load` reads it as "paper".
    readout: Readout = "modes"
    # "diagonal": the paper's block-diagonal A over the whole latent (eq. (8)); "coupled": the
    # features keep it, the state evolves by a learned block (koopman.CoupledOperator).
    state_dynamics: StateDynamics = "coupled"  # a model file without the key is the paper's: `load` reads it as "diagonal"
    # True: the predictor moves each prediction into the vehicle frame of its current state (pose
    # 0), predicts there and moves the result back (vehicle dynamics are invariant to where the car
    # stands and which way it points), and training draws its windows in that frame (no offsets).
    # DDK-MPC always asks in that frame (Alg. 2). False: the paper's, the frame as given.
    canonical_frame: Bool = False
    # "kinematic": a prediction's pose (x, y, yaw) is the planar kinematics of its own predicted
    # velocities from the current pose (ddk.kinematics.integrate_pose), the velocities the latent
    # model's read-out; "latent": the paper's, every state read from z; "auto": per prediction step a
    # blend of the two whose weight is fitted on the validation windows (ddk.train.choose_pose,
    # ddk.pose_readout), which the model file records (pose_readout): the kinematic pose where the
    # velocities integrate to the logged pose, the latent where they do not. Training is the same for
    # all (the latent pose is trained as before); a model file without the key is "latent".
    pose: Pose = "auto"
    # [s] per control (steering wheel, pedal), the time constant of a first-order lag between the logged
    # command and what the car's actuator does (ddk.input_lag): the model's input is the lagged command.
    # The default is the synthetic SUV's (steering 60 ms; drive 120 ms and brake 80 ms, one pedal lag
    # between them): without it DDK-MPC's steering chattered (docs/2026-12-24-actuator-lag.md). () or 0:
    # the command as is. Only `ddk` takes it (the comparison variants stay the paper's); a model file
    # without the key has none.
    input_lag_s: tuple[NonNegativeFloat, ...] = (0.06, 0.1)
    # "velocities": the states as the data hold them; "curvature": the model's lateral states are the slip beta =
    # vy / max(vx, 1 m/s) and the curvature kappa = yaw_rate / max(vx, 1 m/s) (ddk.normalise), in which the kinematic
    # car's steering gain is the same at every speed; the predictor maps to them and back, every consumer sees the
    # states. "auto": curvature where the training split holds less than `curvature_below_minutes` of data (on the
    # README's worked example, 2.4 min, it lost 1 of 18 cells to the fitted bicycle where velocities lost 10; on a few
    # minutes of the SUV it was not measured against velocities; with an hour of the SUV DDK-MPC on it left the
    # hand-made course's braked bend), velocities otherwise (`resolve_coordinates`; the model file's training.coordinates records the choice).
    # `coordinate_speed` [m/s]: beta, kappa normalised as the vy, yaw_rate they make at that speed (their errors weigh
    # in the loss as those), `coordinate_vx_weight`: vx's normalised scale divided by it (its errors weigh its
    # square). docs/2026-12-24-curvature.md. Only `ddk` takes it; a model file without it is in velocities.
    coordinates: Coordinates = "auto"
    curvature_below_minutes: NonNegativeFloat = 30.0
    coordinate_speed: PositiveFloat = 25.0
    coordinate_vx_weight: PositiveFloat = 2.0

    def __post_init__(self) -> None:
        if self.input_lag_s and len(self.input_lag_s) != self.n:
            raise ConfigError(f"model.input_lag_s: one time constant per control ({self.n}), got {list(self.input_lag_s)}")
        if self.K < self.m:
            raise ConfigError(f"model.K: must be at least m={self.m}, got {self.K}")
        if self.activation not in ACTIVATIONS:
            raise ConfigError(f"model.activation: {self.activation!r} not one of {sorted(ACTIVATIONS)}")
        if not self.init_radius[0] <= self.init_radius[1]:
            raise ConfigError(f"model.init_radius: [low, high] needs low <= high, got {list(self.init_radius)}")

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


def variant_config(cfg: ModelConfig, kind: str) -> ModelConfig:
    """The model settings a variant trains with: its fixed read-out, and the paper's dynamics for the
    comparison variants (`Variant.paper_dynamics`), whatever the model section says."""
    if kind not in VARIANTS:
        raise ValueError(f"unknown Koopman variant {kind!r} (known: {sorted(VARIANTS)})")
    variant = VARIANTS[kind]
    if variant.readout is not None and cfg.readout != variant.readout:
        cfg = dataclasses.replace(cfg, readout=variant.readout)
    paper = ("diagonal", False, "latent", (), "velocities")
    if variant.paper_dynamics and (cfg.state_dynamics, cfg.canonical_frame, cfg.pose, cfg.input_lag_s, cfg.coordinates) != paper:
        cfg = dataclasses.replace(cfg, state_dynamics="diagonal", canonical_frame=False, pose="latent", input_lag_s=(), coordinates="velocities")
    return cfg


def resolve_coordinates(cfg: ModelConfig, train_minutes: float) -> tuple[ModelConfig, dict[str, Any]]:
    """model.coordinates "auto" made a choice for `train_minutes` of training data (curvature below
    cfg.curvature_below_minutes), and the record of it (the model file's training.coordinates); another value as is."""
    rec: dict[str, Any] = {"setting": cfg.coordinates, "train_minutes": round(float(train_minutes), 3)}
    if cfg.coordinates != "auto":
        return cfg, rec | {"chosen": cfg.coordinates}
    chosen: Coordinates = "curvature" if train_minutes < cfg.curvature_below_minutes else "velocities"
    why = f"{'less' if chosen == 'curvature' else 'not less'} than model.curvature_below_minutes {cfg.curvature_below_minutes:g} of training data"
    return dataclasses.replace(cfg, coordinates=chosen), rec | {"chosen": chosen, "why": why}
