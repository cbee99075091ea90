"""The baselines stage: read the training episodes, fit a comparison model by name, save it.

`FITTERS` maps a baseline kind to its fit function (a registry, no if-chain).
Each params.yaml `baselines:` entry is one model, named by its key; the entry's
optional `kind` picks the fitter (default: the name), so that e.g.
`edmdc_rbf: {kind: edmdc, lift: rbf}` sits beside `edmdc:`.

Only the train split is read. EDMDc trains on windows of the train episodes
moved into vehicle frames (origin = the window's first pose plus seeded
uniform offsets, as for the DDK), since poses are frame dependent; the
physics model reads velocities and controls only, which are frame free.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from ddk.baselines import constant, edmdc, physics
from ddk.frames import to_vehicle_frame
from ddk.normalise import Normalisation
from ddk.predictor import Predictor, Summarised
from pipeline.artifacts import models
from pipeline.artifacts.episodes import EpisodesFolder, split_file
from pipeline.channels import DT
from pipeline.errors import ConfigError, InputError

Progress = Callable[[str, float], None]  # (what is happening, fraction done in [0, 1])
_T = TypeVar("_T")


@dataclass(frozen=True)
class TrainEpisodes:
    episodes: list[tuple[np.ndarray, np.ndarray]]  # per episode: states (T, 6), controls (T, 2), local frame
    controls: tuple[str, str]
    normalisation: Normalisation
    source: Path  # train.parquet, for messages


@dataclass(frozen=True)
class WindowConfig:
    """How EDMDc's training pairs are cut from the episodes."""

    window_steps: int = 80  # steps per window (= the DDK's train horizon and the pose-normalisation horizon)
    window_stride: int = 40  # rows between window starts; the first start is seeded per episode
    frames_per_window: int = 2  # independent random frames drawn for every window
    offsets: Mapping[str, float] = field(default_factory=lambda: {"dx": 2.0, "dy": 2.0, "dpsi_deg": 20.0})
    window_seed: int = 13

    def __post_init__(self) -> None:
        for name in ("window_steps", "window_stride", "frames_per_window"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {getattr(self, name)}")
        if set(self.offsets) != {"dx", "dy", "dpsi_deg"} or min(self.offsets.values()) < 0:
            raise ConfigError(f"offsets needs non-negative dx, dy, dpsi_deg, got {dict(self.offsets)}")


def read_train(episodes_dir: Path) -> TrainEpisodes:
    """The train split and normalisation of an episodes folder (checked by the artifacts layer)."""
    ep = EpisodesFolder(episodes_dir)
    episodes = [(e.states, e.controls) for e in ep.episodes("train")]
    path = ep.path / split_file("train")
    if not episodes:
        raise InputError(path, "no training episodes")
    return TrainEpisodes(episodes, ep.controls("train"), ep.normalisation, path)


def training_windows(episodes: list[tuple[np.ndarray, np.ndarray]], wc: WindowConfig) -> tuple[np.ndarray, np.ndarray, int]:
    """(states (W, L+1, 6) in vehicle frames, controls (W, L, 2), episodes too short to hold a window)."""
    rng = np.random.default_rng(wc.window_seed)
    L = wc.window_steps
    bound = np.array([wc.offsets["dx"], wc.offsets["dy"], math.radians(wc.offsets["dpsi_deg"])])
    S, U, short = [], [], 0
    for s, u in episodes:
        if len(s) < L + 1:
            short += 1  # counted in the summary, never silently lost
            continue
        first = int(rng.integers(0, min(wc.window_stride, len(s) - L)))
        starts = np.arange(first, len(s) - L, wc.window_stride)
        idx = starts[:, None] + np.arange(L + 1)[None]  # (w, L+1)
        for _ in range(wc.frames_per_window):
            win = s[idx]
            origin = win[:, 0, :3] + rng.uniform(-1.0, 1.0, size=(len(starts), 3)) * bound
            S.append(to_vehicle_frame(win, origin))
            U.append(u[idx[:, :-1]])
    if not S:
        raise ValueError(f"no training episode holds a window of {L} steps")
    return np.concatenate(S), np.concatenate(U), short


def _build(cls: type[_T], kw: dict) -> _T:
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def _split_keys(mapping: dict, *classes: type) -> list[dict]:
    """Distribute a params mapping over config dataclasses; unknown keys are an error."""
    names = [{f.name for f in dataclasses.fields(c)} for c in classes]
    unknown = sorted(set(mapping) - set().union(*names))
    if unknown:
        raise ConfigError(f"unknown parameter(s) {', '.join(unknown)} (known: {', '.join(sorted(set().union(*names)))})")
    return [{k: v for k, v in mapping.items() if k in n} for n in names]


def _fit_edmdc(data: TrainEpisodes, params: dict, progress: Progress, profile: str | Path | None = None) -> Predictor:
    model_kw, window_kw = _split_keys(params, edmdc.EdmdcConfig, WindowConfig)
    cfg, wc = _build(edmdc.EdmdcConfig, model_kw), _build(WindowConfig, window_kw)
    progress("cutting training windows", 0.1)
    states, controls, short = training_windows(data.episodes, wc)
    progress(f"fitting EDMDc on {states.shape[0]} windows", 0.3)
    model = edmdc.fit(states, controls, data.normalisation, cfg)
    model.summary.update({"episodes": len(data.episodes), "episodes_too_short": short, "windows_config": dataclasses.asdict(wc)})
    return model


CAR_KEYS = ("steering_ratio", "lf", "lr", "mass")  # the car's own parameters: from its vehicle profile


def car_from_profile(path: str | Path) -> dict[str, float | None]:
    """steering_ratio, lf, lr, mass of the car (the profile's vehicle block); a missing one is None."""
    from pipeline.profile.load import load_profile

    prof = load_profile(path)
    vehicle = getattr(prof, "vehicle", None)
    try:
        ratio: float | None = float(prof.steering_ratio)
    except InputError:  # steer_is: steering_wheel without a ratio: fitting needs it (said at the fit)
        ratio = None
    return {"steering_ratio": ratio, **{k: getattr(vehicle, k, None) for k in ("lf", "lr", "mass")}}


def _physics_config(params: dict, profile: str | Path | None) -> physics.PhysicsConfig:
    """The physics baseline's settings: the car from the vehicle profile, the fit's own knobs from params.

    `geometry: false` fits the free 6-coefficient form even where the profile gives lf and lr.
    """
    params = dict(params)
    if "profile" in params:
        raise ConfigError("profile: the vehicle profile is ingest.profile (ddk baseline --profile), not a baselines key")
    geometry = params.pop("geometry", True)
    if not isinstance(geometry, bool):
        raise ConfigError(f"geometry must be true or false, not {geometry!r}")
    (kw,) = _split_keys(params, physics.PhysicsConfig)
    if profile is not None:
        given = [k for k in CAR_KEYS if k in kw]
        if given:
            raise ConfigError(
                f"{', '.join(given)}: the car's parameters come from its vehicle profile ({profile}, vehicle: block), "
                "not from params.yaml; give them in one place"
            )
        car = car_from_profile(profile)
        kw.update({k: v for k, v in car.items() if v is not None})
        if not geometry or car["lf"] is None or car["lr"] is None:
            kw.pop("lf", None), kw.pop("lr", None)
    return _build(physics.PhysicsConfig, kw)


def _fit_physics(data: TrainEpisodes, params: dict, progress: Progress, profile: str | Path | None = None) -> Predictor:
    params = dict(params)
    # `pose_scale: true`: the pose's velocity scale fitted on the car's own predictions, the chance train.pose_scale gives DDK
    pose_scale = params.pop("pose_scale", True)  # = train.pose_scale's default
    cfg = _physics_config(params, profile)
    if not isinstance(pose_scale, bool):
        raise ConfigError(f"pose_scale must be true or false, not {pose_scale!r}")
    progress(f"fitting the bicycle model on {len(data.episodes)} episodes", 0.2)
    model = physics.fit(data.episodes, cfg, pose_scale=pose_scale)
    model.summary["episodes"] = len(data.episodes)
    model.summary["car"] = {"profile": None if profile is None else str(profile), **{k: getattr(cfg, k) for k in CAR_KEYS}}
    return model


def _fit_constant(data: TrainEpisodes, params: dict, progress: Progress, profile: str | Path | None = None) -> Predictor:
    _split_keys(params)  # takes no parameters
    return constant.fit(DT)


# (episodes, params entry, progress, vehicle profile or None) -> model
FITTERS: dict[str, Callable[..., Predictor]] = {
    "edmdc": _fit_edmdc,
    "physics": _fit_physics,
    "constant_velocity": _fit_constant,
}


def run_baseline(
    name: str, episodes_dir: Path, out_dir: Path, cfg: dict, progress: Progress | None = None, profile: str | Path | None = None
) -> Predictor:
    """Fit baseline `name` with its params entry `cfg` (may hold `kind`), save it to `out_dir`, return it.

    profile: the car's vehicle profile, where the physics baseline reads the car's parameters."""
    progress = progress or (lambda what, frac: None)
    params = dict(cfg or {})
    kind = params.pop("kind", name)
    if kind not in FITTERS:
        raise ConfigError(f"baselines.{name}: unknown baseline kind {kind!r} (known: {', '.join(sorted(FITTERS))})")
    progress("reading training episodes", 0.0)
    data = read_train(Path(episodes_dir))
    t0 = time.perf_counter()
    try:
        model = FITTERS[kind](data, params, progress, profile)
    except ConfigError as exc:
        raise ConfigError(f"baselines.{name}: {exc}") from None
    except ValueError as exc:
        # Configs are checked above (ConfigError): what remains is training data the fit cannot use.
        raise InputError(data.source, f"cannot fit baseline {name!r}: {exc}") from None
    if isinstance(model, Summarised):
        model.summary["fit_seconds_total"] = time.perf_counter() - t0
    progress("saving", 0.95)
    models.save_model(model, out_dir, "baseline")
    progress("done", 1.0)
    return model
