"""Small real CAN logs (candump .log via python-can, payloads encoded with cantools) of a known drive.

The drive is a smooth kinematic trajectory (speed, turn rate and side slip varying
slowly); each message is sent at its own rate with a little seeded jitter, like an
ECU does. Options add what real buses do: a silent stretch, unknown IDs, error
frames, frames out of order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import numpy as np

from pipeline.profile.geodesy import geodetic_from_local

DBC = """VERSION ""

NS_ :

BS_:

BU_: INS ESC SAS PCM

BO_ 256 INS_Position: 8 INS
 SG_ Latitude : 0|32@1- (1e-07,0) [-90|90] "deg" Vector__XXX
 SG_ Longitude : 32|32@1- (1e-07,0) [-180|180] "deg" Vector__XXX

BO_ 257 INS_Heading: 4 INS
 SG_ Heading : 7|16@0+ (0.01,0) [0|360] "deg" Vector__XXX

BO_ 258 INS_Velocity: 8 INS
 SG_ VelForward : 7|16@0- (0.001,0) [-32|32] "m/s" Vector__XXX
 SG_ VelLateral : 23|16@0- (0.001,0) [-32|32] "m/s" Vector__XXX

BO_ 512 ESC_Dynamics: 8 ESC
 SG_ YawRate : 0|16@1- (0.01,0) [-327|327] "deg/s" Vector__XXX

BO_ 513 SAS_Status: 4 SAS
 SG_ SteeringWheelAngle : 7|16@0- (0.1,0) [-3276|3276] "deg" Vector__XXX

BO_ 768 Pedal_Status: 2 PCM
 SG_ Throttle : 0|8@1+ (0.5,0) [0|100] "%" Vector__XXX

BO_ 769 Brake_Status: 3 ESC
 SG_ BrakePressure : 0|12@1+ (0.1,0) [0|409] "bar" Vector__XXX
"""

PROFILE = """name: replay-test-car
longitudinal: pedal
steer_is: steering_wheel
steering_ratio: 15.0
gap: 0.1
reference: first_fix
channels:
  x:   {transform: geodetic_east,  signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  y:   {transform: geodetic_north, signals: [INS_Position.Latitude, INS_Position.Longitude], max_age: 0.1}
  yaw: {transform: compass_heading_deg, signals: [INS_Heading.Heading], max_age: 0.1}
  vx:  {signals: [INS_Velocity.VelForward], max_age: 0.1}
  vy:  {signals: [INS_Velocity.VelLateral], max_age: 0.1}
  yaw_rate: {signals: [ESC_Dynamics.YawRate], scale: 0.017453292519943295, max_age: 0.05}
  steer: {signals: [SAS_Status.SteeringWheelAngle], scale: 0.017453292519943295, max_age: 0.05}
  pedal: {transform: pedal_from_throttle_brake, signals: [Pedal_Status.Throttle, Brake_Status.BrakePressure],
          params: {throttle_full: 100.0, brake_full: 100.0}, max_age: 0.05}
"""

# message -> rate [Hz]
RATES = {
    "INS_Position": 50.0,
    "INS_Heading": 50.0,
    "INS_Velocity": 50.0,
    "ESC_Dynamics": 100.0,
    "SAS_Status": 100.0,
    "Pedal_Status": 50.0,
    "Brake_Status": 50.0,
}
T0 = 1_700_000_000.0  # absolute start epoch, as a real logger writes
LAT0, LON0 = 48.1, 11.5


@dataclass(frozen=True)
class Faults:
    silent: tuple[float, float] | None = None  # (from, to) [s after start]: no frame at all
    unknown_ids: int = 0  # frames of an ID the DBC lacks
    error_frames: int = 0
    out_of_order: int = 0  # frames re-sent late, after newer ones (screening rejects them)


def write_files(folder: Path) -> tuple[Path, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    dbc, prof = folder / "car.dbc", folder / "car.yaml"
    dbc.write_text(DBC)
    prof.write_text(PROFILE)
    return dbc, prof


def _drive(t: np.ndarray) -> dict[str, np.ndarray]:
    """Kinematic drive sampled at t [s from start] on a fine 1 ms integration grid."""
    fine = np.arange(0.0, t.max() + 0.01, 0.001)
    vx = 12.0 + 3.0 * np.sin(0.21 * fine)
    vy = 0.2 * np.sin(0.47 * fine)
    r = 0.12 * np.sin(0.13 * fine) + 0.04 * np.sin(0.9 * fine)
    yaw = 0.4 + np.concatenate(([0.0], np.cumsum((r[1:] + r[:-1]) / 2 * 0.001)))
    xd = vx * np.cos(yaw) - vy * np.sin(yaw)
    yd = vx * np.sin(yaw) + vy * np.cos(yaw)
    x = np.concatenate(([0.0], np.cumsum((xd[1:] + xd[:-1]) / 2 * 0.001)))
    y = np.concatenate(([0.0], np.cumsum((yd[1:] + yd[:-1]) / 2 * 0.001)))
    steer = 1.2 * r / np.maximum(vx, 1.0) * 60.0
    pedal = 0.6 * np.cos(0.21 * fine)
    out = {k: np.interp(t, fine, v) for k, v in dict(vx=vx, vy=vy, r=r, yaw=yaw, x=x, y=y, steer=steer, pedal=pedal).items()}
    return out


def write_log(path: Path, duration_s: float = 30.0, seed: int = 0, faults: Faults = Faults()) -> Path:
    """A candump .log of the drive; returns its path."""
    rng = np.random.default_rng(seed)
    db = cantools.database.load_string(DBC, database_format="dbc")
    assert isinstance(db, cantools.database.can.Database)  # a DBC (load_string's type also allows a CDD)
    frames: list[can.Message] = []
    for name, rate in RATES.items():
        msg = db.get_message_by_name(name)
        period = 1.0 / rate
        t = rng.uniform(0, period) + np.arange(0.0, duration_s, period)
        t = t + rng.uniform(-0.0008, 0.0008, size=t.shape)
        if faults.silent is not None:
            a, b = faults.silent
            t = t[(t < a) | (t >= b)]
        d = _drive(t)
        lat, lon = geodetic_from_local(d["x"], d["y"], LAT0, LON0)
        heading = np.mod(90.0 - np.rad2deg(d["yaw"]), 360.0)
        for i, ti in enumerate(t):
            values = {
                "INS_Position": {"Latitude": lat[i], "Longitude": lon[i]},
                "INS_Heading": {"Heading": min(heading[i], 359.99)},
                "INS_Velocity": {"VelForward": d["vx"][i], "VelLateral": d["vy"][i]},
                "ESC_Dynamics": {"YawRate": np.rad2deg(d["r"][i])},
                "SAS_Status": {"SteeringWheelAngle": np.rad2deg(d["steer"][i])},
                "Pedal_Status": {"Throttle": max(0.0, d["pedal"][i]) * 100.0},
                "Brake_Status": {"BrakePressure": max(0.0, -d["pedal"][i]) * 100.0},
            }[name]
            data = msg.encode(values, scaling=True, strict=False)
            frames.append(can.Message(timestamp=T0 + ti, arbitration_id=msg.frame_id, data=data, is_extended_id=False))
    frames.sort(key=lambda m: m.timestamp)
    for _ in range(faults.unknown_ids):
        ti = T0 + rng.uniform(0, duration_s)
        frames.append(can.Message(timestamp=ti, arbitration_id=0x7A1, data=bytes(8), is_extended_id=False))
    for _ in range(faults.error_frames):
        frames.append(can.Message(timestamp=T0 + rng.uniform(0, duration_s), is_error_frame=True, arbitration_id=0, data=b""))
    frames.sort(key=lambda m: m.timestamp)
    for _ in range(faults.out_of_order):
        # a copy of an older frame delivered ~5 ms late: newer frames already went past
        j = int(rng.integers(10, len(frames) - 10))
        old = frames[j]
        late = can.Message(timestamp=old.timestamp, arbitration_id=old.arbitration_id, data=bytes(old.data), is_extended_id=False)
        late.data = bytearray(b ^ 0x01 for b in late.data)  # a different payload, so it is not a duplicate
        frames.insert(j + 6, late)
    path.parent.mkdir(parents=True, exist_ok=True)
    with can.Logger(str(path)) as w:
        for m in frames:
            w.on_message_received(m)
    return path
