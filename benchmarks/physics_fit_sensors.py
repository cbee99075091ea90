"""The fitted bicycle on sensors that disagree (issue 26 items 1 and 5; docs/2026-12-24-physics-fit-sensors.md).

`score`: fit the bicycle (`ddk.baselines.physics.fit`, the car from the vehicle profile) on each episodes folder's
train split and score it on its test windows at 2 / 4 / 10 s with pipeline.evaluate's scorer (as `ddk evaluate`);
with `--old FILE` also a second copy of the physics module (main's, `git show main:ddk/baselines/physics.py > FILE`)
on the same folder, and the paired RMSE ratio branch / old with its interval over the windows. Prints the car each fit makes (Cf, Cr, Iz for the profile's mass, the understeer gradient K),
whether it is plausible, and x / y / yaw / vx / vy / yaw_rate RMSE.

`fixture`: a known bicycle (tests/ddk/test_physics.py's) logged with each sensor error alone and all together
(written out in tests/ddk/test_physics.py, independently of pipeline/synth), and the fitted Cf, Cr, Iz over the truth.

    python benchmarks/physics_fit_sensors.py score /tmp/fresh2/data/episodes --profile P [--old /tmp/main_physics.py]
    python benchmarks/physics_fit_sensors.py fixture [--old /tmp/main_physics.py]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ddk.baselines import physics
from ddk.channels import DT

CHANNELS = ("x", "y", "yaw", "vx", "vy", "yaw_rate")
HORIZONS = (100, 200, 500)  # 2, 4, 10 s


def _module(path: str | None) -> list[tuple[str, ModuleType]]:
    mods: list[tuple[str, ModuleType]] = [("branch", physics)]
    if path:
        spec = importlib.util.spec_from_file_location("physics_old", path)
        assert spec is not None and spec.loader is not None
        old = importlib.util.module_from_spec(spec)
        sys.modules["physics_old"] = old
        spec.loader.exec_module(old)
        mods.insert(0, ("old", old))
    return mods


def _car(model: Any, mass: float, lf: float, lr: float, ratio: float) -> str:
    car = model.params.to_params(mass, lf, lr, ratio)
    g = model.params.groups()
    k = (lr / g["cf_m"] - lf / g["cr_m"]) / (lf + lr) if g["cf_m"] > 0 and g["cr_m"] > 0 else float("inf")
    lag = (model.summary.get("refinement") or {}).get("vy_lag_s")
    lag_s = "" if lag is None else f", vy lag {lag:.3f} s"
    return f"Cf {car.cf:.0f} N/rad, Cr {car.cr:.0f} N/rad, Iz {car.iz:.0f} kg m^2, K {k:.4g} s^2/m, plausible {model.summary['plausibility']['ok']}{lag_s}"


def score(episodes: list[str], profile: str, old: str | None) -> None:
    from pipeline.baselines import car_from_profile, read_train
    from pipeline.evaluate import aggregate, load_windows, score_windows, window_rmse

    car = {k: v for k, v in car_from_profile(profile).items() if v is not None}
    geo = (float(car["mass"]), float(car["lf"]), float(car["lr"]), float(car["steering_ratio"]))
    for ep in episodes:
        data = read_train(Path(ep))
        ws = load_windows(ep, "test", 500, 4)
        errors = []
        for name, mod in _module(old):
            model = mod.fit(data.episodes, mod.PhysicsConfig(**car))
            print(f"{ep} [{name}]: {_car(model, *geo)}; {len(ws.ids)} test windows")
            errors.append(score_windows(ws.true_states, ws.controls, ws.origins, model))
            for key, ch in aggregate(errors[-1], HORIZONS).items():
                print(f"  {key:>3}: " + " / ".join(f"{ch[c]['rmse']:.4g}" for c in CHANNELS))
        if len(errors) == 2:  # branch / old, paired over the same windows: 2.5-97.5 % of 2000 window resamples
            idx = np.random.default_rng(0).integers(0, len(ws.ids), size=(2000, len(ws.ids)))
            for h in HORIZONS:
                ro, rn = window_rmse(errors[0], h), window_rmse(errors[1], h)  # (W, 6)
                lo, hi = np.percentile(rn[idx].mean(1) / ro[idx].mean(1), [2.5, 97.5], axis=0)
                ratio = rn.mean(0) / ro.mean(0)
                print(f"  branch/old {h * DT:g} s: " + " ".join(f"{c} {r:.3f} [{a:.3f}, {b:.3f}]" for c, r, a, b in zip(CHANNELS, ratio, lo, hi)))


def fixture(old: str | None) -> None:
    from tests.ddk.test_physics import TRUE, _episodes

    clean = _episodes()
    effects: dict[str, dict[str, float]] = {
        "none": {},
        "noise (vy 0.045, vx 0.02 m/s, r 2 mrad/s)": {"nvy": 0.045, "nvx": 0.02, "nr": 0.002},
        "vy lag 0.15 s": {"lag": 0.15},
        "vy gain 0.95": {"gain": 0.95},
        "vy bias 0.02 m/s": {"bias": 0.02},
        "yaw-rate bias 3 mrad/s": {"rb": 0.003},
        "vx scale 1.01": {"scale": 1.01},
    }
    effects["all"] = {k: v for e in effects.values() for k, v in e.items()}
    a_lag = np.exp(-DT / 0.15)
    rng = np.random.default_rng(1)
    for name, e in effects.items():
        logged = []
        for s, u in clean:
            m = s.copy()
            vy = s[:, 4].copy()
            if e.get("lag"):
                for k in range(1, len(s)):
                    vy[k] = a_lag * vy[k - 1] + (1 - a_lag) * s[k, 4]
            m[:, 4] = e.get("gain", 1.0) * vy + e.get("bias", 0.0) + rng.normal(0, 1, len(s)) * e.get("nvy", 0.0)
            m[:, 5] = s[:, 5] + e.get("rb", 0.0) + rng.normal(0, 1, len(s)) * e.get("nr", 0.0)
            m[:, 3] = e.get("scale", 1.0) * s[:, 3] + rng.normal(0, 1, len(s)) * e.get("nvx", 0.0)
            logged.append((m, u))
        for label, mod in _module(old):
            for refine in (False, True):
                model = mod.fit(logged, mod.PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"], refine=refine))
                car = model.params.to_params(TRUE["m"], TRUE["lf"], TRUE["lr"], TRUE["ratio"])
                print(
                    f"{name:42s} [{label}{'' if refine else ', linear fit only'}] Cf {car.cf / TRUE['Cf']:.3f} "
                    f"Cr {car.cr / TRUE['Cr']:.3f} Iz {car.iz / TRUE['Iz']:.3f} plausible {model.summary['plausibility']['ok']}"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    sc = sub.add_parser("score")
    sc.add_argument("episodes", nargs="+")
    sc.add_argument("--profile", required=True)
    sc.add_argument("--old")
    fx = sub.add_parser("fixture")
    fx.add_argument("--old")
    args = ap.parse_args()
    if args.what == "score":
        score(args.episodes, args.profile, args.old)
    else:
        fixture(args.old)


if __name__ == "__main__":
    main()
