"""A known drive -> cantools encode -> python-can log file: the oracle for ingest tests.

Every signal is a smooth function of time, so after decoding and resampling the
ingested values must match the functions at the grid times to within the DBC
quantisation (plus a tiny linear-interpolation error).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import numpy as np

from pipeline.profile.geodesy import geodetic_from_local

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "ingest"
DBC = FIXTURES / "car.dbc"
PROFILE = FIXTURES / "profile.yaml"
LAT0, LON0 = 48.137, 11.575
T0 = 1_700_000_000.120  # whole milliseconds: ASC headers keep only ms (python-can ASCWriter)
RATE = 0.01  # [s] every message at 100 Hz
RADIUS = 40.0  # [m] the car drives a circle, so the heading wraps through north


def truth(t: np.ndarray) -> dict[str, np.ndarray]:
    """True channel values (SI, pipeline conventions) at absolute times t."""
    tau = np.asarray(t, dtype=np.float64) - T0
    omega = 0.25  # [rad/s] slow circle
    ang = omega * tau
    x = RADIUS * np.cos(ang)
    y = RADIUS * np.sin(ang)
    yaw = ang + np.pi / 2  # tangent direction, CCW from east
    return {
        "x": x,
        "y": y,
        "yaw": yaw,
        "vx": 10.0 + 2.0 * np.sin(0.5 * tau),
        "vy": 0.3 * np.cos(0.8 * tau),
        "yaw_rate": np.deg2rad(20.0 * np.sin(0.4 * tau)),
        "steer": np.deg2rad(90.0 * np.sin(0.3 * tau)),
        "pedal": (40.0 + 30.0 * np.sin(0.7 * tau)) / 100.0 - (10.0 + 5.0 * np.cos(0.3 * tau)) / 100.0,
    }


def signals_at(t: float) -> dict[str, dict[str, float]]:
    """DBC signal values (physical units of the DBC) per message at time t."""
    tau = t - T0
    tr = {k: float(v[0]) for k, v in truth(np.array([t])).items()}
    lat, lon = geodetic_from_local(np.array([tr["x"]]), np.array([tr["y"]]), LAT0, LON0)
    heading = (90.0 - np.rad2deg(tr["yaw"])) % 360.0  # clockwise from north
    return {
        "INS_Position": {"Latitude": float(lat[0]), "Longitude": float(lon[0])},
        "INS_Heading": {"Heading": heading, "Pitch": 1.5},
        "INS_Velocity": {"VelForward": tr["vx"], "VelLateral": tr["vy"], "VelDown": 0.0},
        "ESC_Dynamics": {"YawRate": np.rad2deg(tr["yaw_rate"]), "LatAccel": 0.5, "ESC_Counter": int(round(tau / RATE)) % 16, "WheelSpeedFL": 36.0},
        "SAS_Status": {"SteeringWheelAngle": np.rad2deg(tr["steer"]), "SteeringRate": 10},
        "Pedal_Status": {"Throttle": 40.0 + 30.0 * np.sin(0.7 * tau), "Gear": 3},
        "Brake_Status": {"BrakePressure": 10.0 + 5.0 * np.cos(0.3 * tau), "BrakeSwitch": 0},
    }


@dataclass
class Drive:
    messages: list[can.Message]
    db: cantools.database.Database


def make_drive(duration: float = 4.0, seed: int = 0, jitter: float = 0.0005, skip: tuple[tuple[float, float], ...] = ()) -> Drive:
    """All frames of a drive of `duration` seconds, in time order.

    Each message has its own phase within the 10 ms cycle and a seeded jitter;
    `skip` lists (start, stop) windows (relative seconds) with no frames at all.
    """
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_file's type also allows a CDD)
    rng = np.random.default_rng(seed)
    names = ["INS_Position", "INS_Heading", "INS_Velocity", "ESC_Dynamics", "SAS_Status", "Pedal_Status", "Brake_Status"]
    out: list[can.Message] = []
    n = int(round(duration / RATE))
    for k in range(n):
        for j, name in enumerate(names):
            t = T0 + k * RATE + j * 0.001 + float(rng.uniform(-jitter, jitter))
            tau = t - T0
            if any(a <= tau < b for a, b in skip):
                continue
            msg = db.get_message_by_name(name)
            data = msg.encode(signals_at(t)[name])
            out.append(can.Message(timestamp=round(t, 6), arbitration_id=msg.frame_id, is_extended_id=msg.is_extended_frame, data=data, channel=0))
    out.sort(key=lambda m: m.timestamp)
    return Drive(out, db)


def write_log(path: Path, messages: list[can.Message]) -> Path:
    """Write frames with python-can's writer for the path's suffix."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with can.Logger(str(path)) as writer:
        for m in messages:
            writer.on_message_received(m)
    return path


# quantisation of each channel in SI, from the DBC scales (half a step each way)
QUANT = {
    "x": 0.02,  # 1e-7 deg ~ 1.1 cm, two of them
    "y": 0.02,
    "yaw": np.deg2rad(0.01),
    "vx": 0.001,
    "vy": 0.001,
    "yaw_rate": np.deg2rad(0.01),
    "steer": np.deg2rad(0.1),
    "pedal": 0.005 + 0.001,
}
