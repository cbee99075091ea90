"""The car the closed loop drives: its plant and what the controllers know of it.

Two kinds (params `pipeline.track`, the track stage's `--plant`):

- `suv`: the synthetic SUV's true plant (the simulator, pipeline.synth), with its
  nominal parameters for LTV-MPC and Pure Pursuit (what a designer would know); where the
  recording's sensors disagree (the `synth` keys), seen through them (`pipeline.track.sensors`):
  the controllers get, and the errors are scored on, what the car's logger would log;
- `identified`: a user's car, whose true plant is unknown. The plant is the physics
  baseline fitted to the car's training split (ddk.baselines.physics.BicyclePlant),
  the *identified plant*, named as such wherever results appear: a closed loop on it
  says how the controllers do against that model of the car, as far as the model is
  right (its prediction RMSE is the physics row of the evaluation). The car's mass,
  axle distances, steering ratio and actuator ranges come from its vehicle profile;
  LTV-MPC's model is the same fitted bicycle (so it knows the plant exactly: an upper
  bound for a model-based controller, said in the metrics).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ddk.bicycle import BicycleParams
from pipeline.channels import DT
from pipeline.errors import ConfigError, InputError

if TYPE_CHECKING:
    from pipeline.track.references import Reference
    from pipeline.track.sensors import SensorView

PLANTS = ("suv", "identified")


class PlantNotIdentified(InputError):
    """The physics model fitted to the car is not a plant to drive: the training data do not identify the
    car (a stiffness group on its bound, `ddk.baselines.physics`). The track stage records it as skipped."""


class Plant(Protocol):
    def reset(
        self, x: float, y: float, yaw: float, vx: float, vy: float = 0.0, yaw_rate: float = 0.0, *, steer_wheel: float = 0.0, pedal: float = 0.0
    ) -> np.ndarray: ...  # actuators settled at (steer_wheel, pedal) where the plant has them

    def step(self, steer: float, pedal: float, duration: float = DT) -> np.ndarray: ...


@dataclass(frozen=True)
class TrackedCar:
    kind: str  # suv | identified
    name: str  # how results call the plant
    make_plant: Callable[[], Plant]  # a fresh plant per closed-loop run
    bicycle: BicycleParams  # LTV-MPC's model of the car
    wheelbase: float  # [m] (Pure Pursuit)
    steering_ratio: float  # steer channel / road-wheel angle
    steer_range: tuple[float, float]  # [rad] of the steer channel: the actuator range
    pedal_range: tuple[float, float]
    notes: dict[str, Any] = field(default_factory=dict)  # provenance for metrics.json
    sensors: SensorView | None = None  # what the controllers see of the plant; None: its true state

    def seen(self, reference: Reference) -> Reference:
        """A reference driven on the true plant (the hand-made course) as the controllers see the car."""
        return reference if self.sensors is None else self.sensors.measured_reference(reference)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "wheelbase": self.wheelbase,
            "steering_ratio": self.steering_ratio,
            "steer_range": list(self.steer_range),
            "pedal_range": list(self.pedal_range),
            **self.notes,
            **({"sensors": self.sensors.describe()} if self.sensors is not None else {}),
        }


def suv_car(dt_sim: float = 0.002, sensors: SensorView | None = None) -> TrackedCar:
    """The synthetic SUV: true plant, nominal parameters; seen through `sensors` where given."""
    from pipeline.synth.vehicle import SuvPlant, VehicleParams
    from pipeline.track.sensors import MeasuredPlant

    vp = VehicleParams()
    w = vp.max_steering_wheel

    def make_plant() -> Plant:
        plant = SuvPlant(vp, dt=dt_sim)
        return plant if sensors is None else MeasuredPlant(plant, sensors)

    name = "synthetic SUV (true plant: the simulator)"
    if sensors is not None:
        name = "synthetic SUV (true plant: the simulator, seen through the recording's sensors; errors scored on them)"
    return TrackedCar(
        kind="suv",
        name=name,
        make_plant=make_plant,
        bicycle=bicycle_from_vehicle(vp),
        wheelbase=vp.wheelbase,
        steering_ratio=vp.steering_ratio,
        steer_range=(-w, w),
        pedal_range=(-1.0, 1.0),
        notes={"ltv_model": "the SUV's nominal bicycle parameters (not its two-track plant)"},
        sensors=sensors,
    )


def bicycle_from_vehicle(vp: Any) -> BicycleParams:
    """LTV-MPC's model of the synthetic SUV from its nominal parameters (what a designer would know)."""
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


def identified_car(physics_dir: str | Path, profile_path: str | Path) -> TrackedCar:
    """A user's car: the physics baseline as the plant, the car's parameters from its profile."""
    from ddk.baselines.physics import BicycleModel, BicyclePlant
    from ddk.baselines.plausibility import plausibility
    from pipeline.artifacts.models import load_model
    from pipeline.profile.load import load_profile

    model = load_model(Path(physics_dir))
    if not isinstance(model, BicycleModel):
        raise InputError(physics_dir, f"an identified plant is built from a physics model, not {model.kind!r}")
    prof = load_profile(profile_path)
    vehicle = getattr(prof, "vehicle", None)

    def need(key: str) -> Any:
        v = getattr(vehicle, key, None) if vehicle is not None else None
        if v is None:
            raise InputError(profile_path, f"vehicle.{key} missing (tracking against an identified plant needs it)")
        return v

    mass, lf, lr = float(need("mass")), float(need("lf")), float(need("lr"))
    (s_lo, s_hi), (p_lo, p_hi) = need("steer_range"), need("longitudinal_range")  # pairs (the profile schema)
    steer_range, pedal_range = (float(s_lo), float(s_hi)), (float(p_lo), float(p_hi))
    ratio = float(prof.steering_ratio)
    cfg = model.config
    if cfg.steering_ratio is None or abs(cfg.steering_ratio - ratio) > 1e-9:
        raise ConfigError(f"{physics_dir}: the physics model was fitted with steering ratio {cfg.steering_ratio}, the profile says {ratio}")
    plaus = model.summary.get("plausibility") or plausibility(model)
    ident = model.summary.get("identification") or {}
    if ident.get("identified") is False:
        raise PlantNotIdentified(physics_dir, f"no identified plant: {ident.get('why') or 'the fit did not identify the car'}")
    try:
        bicycle = model.params.to_params(mass, lf, lr, ratio, v_min=cfg.v_min)
    except ValueError as exc:  # a model fitted before the bounded fit (ddk.baselines.physics) may be one
        raise PlantNotIdentified(
            physics_dir, f"no identified plant: the fitted physics model is not a car ({exc}); refit it (ddk baseline physics)"
        ) from None
    return TrackedCar(
        kind="identified",
        name="identified plant (the physics baseline fitted to this car's training split)",
        make_plant=lambda: BicyclePlant(model, pedal_range),
        bicycle=bicycle,
        wheelbase=lf + lr,
        steering_ratio=ratio,
        steer_range=steer_range,
        pedal_range=pedal_range,
        notes={
            "model": str(physics_dir),
            "profile": str(profile_path),
            "plausibility": plaus,
            "ltv_model": "the identified plant itself (LTV-MPC knows the plant exactly)",
        },
    )


def tracked_car(
    plant: str, physics_dir: str | Path | None, profile_path: str | Path | None, dt_sim: float, sensors: SensorView | None = None
) -> TrackedCar:
    """The car `plant` names; `sensors` (the recording's, `SensorView.from_synth`) only for the synthetic SUV: an
    identified plant is fitted to the logged data, so it already lives in the sensors' space."""
    if plant == "suv":
        return suv_car(dt_sim, sensors)
    if plant == "identified":
        if physics_dir is None or profile_path is None:
            raise ConfigError("track --plant identified needs --physics (the fitted physics model) and --profile (the car)")
        return identified_car(physics_dir, profile_path)
    raise ConfigError(f"track --plant must be one of {', '.join(PLANTS)}, not {plant!r}")
