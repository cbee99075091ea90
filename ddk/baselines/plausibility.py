"""Is a fitted physics (bicycle) model a car? The checks behind `training.plausibility` of a physics model
folder and the warnings the baseline CLI and the report show (see `ddk.baselines.physics`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ddk.baselines.physics import BicycleModel

# Understeer gradient K [s^2/m] (rad of road-wheel angle per m/s^2 of lateral acceleration): road cars
# sit at about 0.001-0.006 (1-3.5 deg/g); this range also admits slight oversteer and race set-ups, and
# flags a fit that is nonsense (a wrong steering ratio or geometry shows up here first).
UNDERSTEER_RANGE: tuple[float, float] = (-0.002, 0.02)


def plausibility(model: BicycleModel) -> dict[str, Any]:
    """Is the fitted model a car? {ok, checks: [{name, value, expected, ok}], warnings: [one line each]}.

    Positive cornering stiffnesses (per mass and per inertia), an understeer gradient in
    UNDERSTEER_RANGE (with lf, lr known), the two yaw groups consistent with one yaw inertia
    (within a factor 2), and a stable lateral mode at the median training speed.
    """
    p, cfg = model.params, model.config
    g = p.groups()
    checks: list[dict[str, Any]] = [
        {"name": "front cornering stiffness Cf/m [1/s^2]", "value": g["cf_m"], "expected": "> 0"},
        {"name": "rear cornering stiffness Cr/m [1/s^2]", "value": g["cr_m"], "expected": "> 0"},
        {"name": "front yaw group lf Cf/Iz [1/s^2]", "value": g["lfcf_iz"], "expected": "> 0"},
        {"name": "rear yaw group lr Cr/Iz [1/s^2]", "value": g["lrcr_iz"], "expected": "> 0"},
    ]
    for c in checks:
        c["ok"] = bool(c["value"] > 0)
    if cfg.lf is not None and cfg.lr is not None and g["cf_m"] > 0 and g["cr_m"] > 0:
        k = (cfg.lr / g["cf_m"] - cfg.lf / g["cr_m"]) / (cfg.lf + cfg.lr)
        lo, hi = UNDERSTEER_RANGE
        checks.append({"name": "understeer gradient K [s^2/m]", "value": k, "expected": f"in [{lo}, {hi}]", "ok": bool(lo <= k <= hi)})
        if g["lfcf_iz"] > 0 and g["lrcr_iz"] > 0:
            ratio = (cfg.lf * g["cf_m"] / g["lfcf_iz"]) / (cfg.lr * g["cr_m"] / g["lrcr_iz"])
            checks.append(
                {"name": "yaw inertia from front / from rear group", "value": ratio, "expected": "in [0.5, 2]", "ok": bool(0.5 <= ratio <= 2)}
            )
    v = model.vx_ref
    lat = np.array([[p.a_v / v, p.a_r / v - v], [p.b_v / v, p.b_r / v]])
    re_max = float(np.linalg.eigvals(lat).real.max())
    checks.append({"name": f"lateral mode at {v:.1f} m/s: largest real part [1/s]", "value": re_max, "expected": "< 0", "ok": bool(re_max < 0)})
    for c in checks:
        c["value"] = float(c["value"])
    warnings = [f"physics fit implausible: {c['name']} = {c['value']:.4g}, expected {c['expected']}" for c in checks if not c["ok"]]
    return {"ok": not warnings, "checks": checks, "warnings": warnings}
