"""A car that is not the synthetic SUV, logged the way another team's logger exports CSV.

The stand-in for "your own car" in the README's worked example and its tests: a
compact front-driven car (lighter, shorter, quicker steering, less power than the
synthetic SUV) driven by the synthetic driver on seeded routes, exported as a
foreign logger would write it:

- a `# `-prefixed header line (`# time_s,east_m,...`), 25 Hz;
- heading in rad, wrapped to [-pi, pi) (unwrapped by the profile's transform);
- the road-wheel angle in degrees (no steering wheel: `steer_is: road_wheel`);
- throttle in % and brake pressure in kPa (not a signed pedal);
- yaw rate in deg/s, speeds in m/s, positions in a local east/north frame in m;
- a little white sensor noise.

`truth.json` beside the logs holds the car's real parameters (never read by the
pipeline), so that what was identified can be set beside what is true.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from pipeline.channels import DT
from pipeline.synth.simulate import REC_DT, simulate
from pipeline.synth.vehicle import OUTPUTS, VehicleParams

COMPACT = replace(
    VehicleParams(),
    mass=1350.0,
    iz=1850.0,
    lf=1.02,
    lr=1.58,
    track=1.50,
    h_cg=0.52,
    wheel_radius=0.31,
    steering_ratio=14.0,
    max_road_wheel=0.60,
    max_drive_torque=1900.0,
    max_power=85e3,
    drive_split_front=1.0,
    max_brake_pressure=90.0,
    brake_gain_front=14.0,
    brake_gain_rear=7.0,
    cd_a=0.66,
    front_compliance=0.75,
)
COLUMNS: tuple[str, ...] = (
    "time_s",
    "east_m",
    "north_m",
    "heading_rad",
    "speed_long_mps",
    "speed_lat_mps",
    "yaw_rate_dps",
    "road_wheel_deg",
    "throttle_pct",
    "brake_kpa",
)
NOISE = {"east_m": 0.02, "north_m": 0.02, "heading_rad": 0.002, "speed_long_mps": 0.02, "speed_lat_mps": 0.01, "yaw_rate_dps": 0.1}


def truth(params: VehicleParams = COMPACT) -> dict:
    """The car's real parameters and the bicycle-model groups they imply (for comparison only)."""
    cf, cr = params.axle_cornering_stiffness()
    return {
        "vehicle": asdict(params),
        "wheelbase": params.wheelbase,
        "cornering_stiffness": {"front": cf, "rear": cr},
        "understeer_gradient": params.understeer_gradient(),
        "brake_full_kpa": params.max_brake_pressure * 100.0,
    }


def write_logs(
    out: str | Path, names: Sequence[str] = ("lap_a", "lap_b"), duration_s: float = 300.0, seed: int = 5, rate_hz: float = 25.0
) -> list[Path]:
    """Simulate one drive per name and write `<out>/<name>.csv` and `<out>/truth.json`; returns the CSV paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = simulate(len(names), duration_s, seed, params=COMPACT)
    col = {n: i for i, n in enumerate(OUTPUTS)}
    paths = []
    for e, name in enumerate(names):
        rng = np.random.default_rng([seed, e, 99])
        t = np.arange(0.0, duration_s, 1.0 / rate_hz)
        k = t / REC_DT

        def rec(channel: str, k: np.ndarray = k, e: int = e) -> np.ndarray:
            return np.interp(k, np.arange(sim.rec.shape[1]), sim.rec[e, :, col[channel]])

        pedal_cmd = np.interp(t / DT, np.arange(sim.cmd.shape[1]), sim.cmd[e, :, 1])
        x0, y0 = rec("x")[0], rec("y")[0]
        data = {
            "time_s": t + 1000.0,  # the logger's own clock, seconds since its boot
            "east_m": rec("x") - x0,
            "north_m": rec("y") - y0,
            "heading_rad": rec("yaw"),
            "speed_long_mps": rec("vx"),
            "speed_lat_mps": rec("vy"),
            "yaw_rate_dps": np.degrees(rec("yaw_rate")),
            "road_wheel_deg": np.degrees(rec("delta")),
            "throttle_pct": 100.0 * np.clip(pedal_cmd, 0.0, 1.0),
            "brake_kpa": 100.0 * np.maximum(rec("brake_pressure"), 0.0),
        }
        for c, sd in NOISE.items():
            data[c] = data[c] + rng.normal(0.0, sd, len(t))
        data["heading_rad"] = (data["heading_rad"] + math.pi) % (2 * math.pi) - math.pi  # the logger wraps it
        path = out / f"{name}.csv"
        with open(path, "w") as f:
            f.write("# " + ",".join(COLUMNS) + "\n")
            rows = np.stack([data[c] for c in COLUMNS], axis=1)
            np.savetxt(f, rows, delimiter=",", fmt=["%.3f"] + ["%.4f"] * (len(COLUMNS) - 1))
        paths.append(path)
    (out / "truth.json").write_text(json.dumps(truth(), indent=2) + "\n")
    return paths
