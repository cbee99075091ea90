"""Sensor and bus models: one simulated episode -> timestamped CAN frames per message.

Each message has its ECU's period, a random phase (ECUs boot at different
times), timestamp jitter of a fraction of a millisecond, white sensor noise
(levels in the DBC comments), DBC quantisation, rolling counters and CRC8
checksums. Values are sampled at the nominal send time; the frame's timestamp
adds the jitter, as a logger's receive timestamp would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.channels import DT
from pipeline.profile.geodesy import convergence_at_local, geodetic_from_local, heading_from_yaw
from pipeline.synth.encode import encode
from pipeline.synth.simulate import REC_DT
from pipeline.synth.vehicle import OUTPUTS, VehicleParams

REFERENCE_LAT = 43.8171  # [deg] the simulator's local origin (Changchun)
REFERENCE_LON = 125.3235
GEAR_RATIO = 9.7  # motor to wheel
JITTER_S = 0.15e-3  # [s] rms timestamp jitter, clipped to +-0.5 ms

_I = {name: i for i, name in enumerate(OUTPUTS)}


@dataclass(frozen=True)
class Frames:
    """All frames of one log, time-ordered."""

    t: np.ndarray  # (n,) float64 absolute [s]
    can_id: np.ndarray  # (n,) int64
    extended: np.ndarray  # (n,) bool
    data: np.ndarray  # (n, 8) uint8
    counts: dict[str, int]  # frames per message name (unknown IDs by hex id)
    channel: np.ndarray | None = None  # (n,) int64 logger channel (python-can numbering, from 0); None: all 0
    rx: np.ndarray | None = None  # (n,) bool, False where the logger itself transmitted; None: all received


@dataclass(frozen=True)
class Episode:
    """The samplers over one episode's recorded outputs and command knots (relative time tau)."""

    rec: np.ndarray  # (K_rec, N_OUT) at tau = k * REC_DT
    cmd: np.ndarray  # (steps + 1, 2) at tau = k * DT
    params: VehicleParams

    @property
    def duration(self) -> float:
        return (self.cmd.shape[0] - 1) * DT

    def out(self, name: str, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau / REC_DT, np.arange(self.rec.shape[0]), self.rec[:, _I[name]])

    def command(self, j: int, tau: np.ndarray) -> np.ndarray:
        return np.interp(tau / DT, np.arange(self.cmd.shape[0]), self.cmd[:, j])

    def command_rate(self, j: int, tau: np.ndarray) -> np.ndarray:
        k = np.clip((tau / DT).astype(np.int64), 0, self.cmd.shape[0] - 2)
        return (self.cmd[k + 1, j] - self.cmd[k, j]) / DT


Signals = Callable[[Episode, np.ndarray, np.random.Generator], dict[str, np.ndarray]]


def _sas(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "SteeringWheelAngle": np.rad2deg(ep.command(0, tau)) + rng.normal(0.0, 0.1, tau.size),
        "SteeringWheelSpeed": np.rad2deg(ep.command_rate(0, tau)),
        "SAS_Valid": np.ones(tau.size),
    }


def _esc(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "YawRate": np.rad2deg(ep.out("yaw_rate", tau)) + rng.normal(0.0, 0.1, tau.size),
        "LatAccel": ep.out("ay", tau) + rng.normal(0.0, 0.05, tau.size),
        "LongAccel": ep.out("ax", tau) + rng.normal(0.0, 0.05, tau.size),
    }


def _wheels(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    out = {}
    for corner in ("FL", "FR", "RL", "RR"):
        kmh = ep.out(f"omega_{corner.lower()}", tau) * ep.params.wheel_radius * 3.6
        out[f"WheelSpeed{corner}"] = np.maximum(kmh + rng.normal(0.0, 0.05, tau.size) * (kmh > 0.1), 0.0)
    return out


def _pedal(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    thr = 100.0 * np.maximum(ep.command(1, tau), 0.0)
    return {"Throttle": thr, "KickDown": (thr > 95.0).astype(float)}


def _brake(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    bar = ep.params.max_brake_pressure * np.maximum(-ep.command(1, tau), 0.0)
    bar = np.maximum(bar + rng.normal(0.0, 0.2, tau.size) * (bar > 0.5), 0.0)  # a zeroed sensor reads 0 at rest
    return {"BrakePressure": bar, "BrakePedalPressed": (bar > 0.5).astype(float)}


def _ins_position(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    east = ep.out("x", tau) + rng.normal(0.0, 0.02, tau.size)
    north = ep.out("y", tau) + rng.normal(0.0, 0.02, tau.size)
    lat, lon = geodetic_from_local(east, north, REFERENCE_LAT, REFERENCE_LON)
    return {"Latitude": lat, "Longitude": lon}


def convergence_at(ep: Episode, tau: np.ndarray) -> np.ndarray:
    """[rad] the meridian convergence at the car's true position: map yaw -> true heading."""
    return convergence_at_local(ep.out("x", tau), ep.out("y", tau), REFERENCE_LAT, REFERENCE_LON)


def _ins_heading(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    yaw = ep.out("yaw", tau) + np.deg2rad(rng.normal(0.0, 0.05, tau.size))
    heading = np.mod(np.rad2deg(heading_from_yaw(yaw, convergence_at(ep, tau))), 360.0)  # from true north, as an INS writes it
    heading = np.where(heading >= 359.995, heading - 360.0, heading)  # stays in [0, 360) after 0.01 deg rounding
    return {
        "Heading": heading,
        "Pitch": -0.3 * ep.out("ax", tau),  # quasi-static pitch of the body on its suspension
        "Roll": 0.4 * ep.out("ay", tau),
    }


def _ins_velocity(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "VelForward": ep.out("vx", tau) + rng.normal(0.0, 0.02, tau.size),
        "VelLateral": ep.out("vy", tau) + rng.normal(0.0, 0.02, tau.size),
        "VelDown": rng.normal(0.0, 0.01, tau.size),
    }


def _motor(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    omega = 0.5 * (ep.out("omega_rl", tau) + ep.out("omega_rr", tau))
    return {
        "MotorTorque": ep.out("drive_torque", tau) / GEAR_RATIO,
        "MotorSpeed": omega * GEAR_RATIO * 60.0 / (2 * np.pi),
        "InverterTemp": 45.0 + 5.0 * tau / max(ep.duration, 1.0),
    }


def _bms(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    power = ep.out("drive_torque", tau) * ep.out("vx", tau) / ep.params.wheel_radius / 0.92
    volts = 395.0 - 0.0004 * power
    return {"PackVoltage": volts, "PackCurrent": power / volts, "SOC": 80.0 - 10.0 * tau / max(ep.duration, 1.0)}


def _body(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    sw = ep.command(0, tau)
    blink = (np.floor(tau * 3.0) % 2 == 0).astype(float)  # 1.5 Hz indicator
    return {"TurnLeft": (sw > 1.5) * blink, "TurnRight": (sw < -1.5) * blink, "LowBeam": np.ones(tau.size), "OutsideTemp": np.full(tau.size, 18.0)}


def _media(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"Volume": np.full(tau.size, 12.0), "TrackNumber": 3.0 + np.floor(tau / 210.0), "MediaSource": np.full(tau.size, 2.0)}


def _nm(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"NM_Alive": np.arange(tau.size) % 256, "NM_Node": np.full(tau.size, 16.0)}


# name -> (period [s], signals, counter signal or None, jitter?)
MESSAGES: dict[str, tuple[float, Signals, str | None]] = {
    "GW_NM": (1.0, _nm, None),  # phase 0 and no jitter: opens every log on a whole millisecond
    "SAS_Status": (0.01, _sas, "SAS_Counter"),
    "ESC_Dynamics": (0.01, _esc, "ESC_Counter"),
    "ESC_WheelSpeeds": (0.02, _wheels, None),
    "Pedal_Status": (0.02, _pedal, "Pedal_Counter"),
    "Brake_Status": (0.02, _brake, "Brake_Counter"),
    "INS_Position": (0.01, _ins_position, None),
    "INS_Heading": (0.01, _ins_heading, None),
    "INS_Velocity": (0.01, _ins_velocity, None),
    "Motor_Status": (0.05, _motor, None),
    "BMS_Status": (0.1, _bms, None),
    "Body_Lights": (0.1, _body, None),
    "HU_Media": (0.2, _media, None),
}
# Traffic the DBC does not describe (ingest must skip it): id -> (period, extended).
UNKNOWN: dict[int, tuple[float, bool]] = {0x7DF: (1.0, False), 0x18FEF100: (0.5, True)}


def bus_frames(db: Any, ep: Episode, t_start: float, rng: np.random.Generator) -> Frames:
    """Every frame of one episode's log, sorted by timestamp (ties keep message order)."""
    ts: list[np.ndarray] = []
    ids: list[np.ndarray] = []
    ext: list[np.ndarray] = []
    datas: list[np.ndarray] = []
    counts: dict[str, int] = {}
    for name, (period, signals, counter) in MESSAGES.items():
        msg = db.get_message_by_name(name)
        first = name == "GW_NM"
        phase = 0.0 if first else rng.uniform(0.001, period - 0.001)
        tau = phase + period * np.arange(int(np.floor((ep.duration - phase) / period)) + 1)
        values = signals(ep, tau, rng)
        if counter is not None:
            values[counter] = (int(rng.integers(16)) + np.arange(tau.size)) % 16
        jitter = np.zeros(tau.size) if first else np.clip(rng.normal(0.0, JITTER_S, tau.size), -5e-4, 5e-4)
        data = np.zeros((tau.size, 8), dtype=np.uint8)
        data[:, : msg.length] = encode(msg, values, tau.size)
        ts.append(t_start + tau + jitter)
        ids.append(np.full(tau.size, msg.frame_id))
        ext.append(np.full(tau.size, msg.is_extended_frame))
        datas.append(data)
        counts[name] = int(tau.size)
    for can_id, (period, extended) in UNKNOWN.items():
        tau = rng.uniform(0.001, period - 0.001) + period * np.arange(int(ep.duration / period))
        data = np.zeros((tau.size, 8), dtype=np.uint8)
        if can_id == 0x7DF:
            data[:, :3] = (0x02, 0x01, 0x0D)  # OBD-II "vehicle speed" request
        else:
            data[:] = rng.integers(0, 256, (tau.size, 8), dtype=np.uint8)
        ts.append(t_start + tau + np.clip(rng.normal(0.0, JITTER_S, tau.size), -5e-4, 5e-4))
        ids.append(np.full(tau.size, can_id))
        ext.append(np.full(tau.size, extended))
        datas.append(data)
        counts[f"0x{can_id:X}"] = int(tau.size)
    t = np.concatenate(ts)
    order = np.argsort(t, kind="stable")
    return Frames(t[order], np.concatenate(ids)[order], np.concatenate(ext)[order], np.concatenate(datas)[order], counts)
