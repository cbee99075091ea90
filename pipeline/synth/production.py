"""The production-style recording: what a real drive of a production car logs, on the same simulated SUV.

One drive is a folder (`logs/<drive>/`) holding

- one CAN log with two buses: the powertrain bus (logger channel 0, described
  by `suv_production.dbc`) and the radar bus (channel 1, not described), whose
  messages reuse IDs 304 and 500 of the powertrain's ESC_Dynamics and
  Brake_Status with other content;
- frames the logging ADAS computer transmitted itself (direction Tx): its
  ADAS_Cmd and a pedal interceptor's throttle request on Pedal_Status's ID on
  the powertrain bus, ego motion for the radar on the radar bus. Counted as
  received they would corrupt `pedal`;
- extended-ID traffic numbered like standard IDs the profile reads (0xC2,
  0x1F0 undescribed) and a DBC extended message numbered like ESC_WheelSpeeds;
- counters and checksums (CRC-8 SAE J1850 on SAS_Status, ESC_Dynamics,
  ADAS_Cmd; the additive ID + length + payload sum on Pedal_Status,
  Brake_Status) with a few corrupted frames (one bit flipped, never a counter
  or checksum bit: exactly one `bad_checksum` each) and missed cycles (an ECU
  skips one frame: the next one is exactly one `counter_skip`), all listed in
  recording.json;
- timestamps on a boot clock (seconds since the ECUs woke up, not epoch);
- `<drive>_ins.csv`: the INS is not on CAN but exported as a GNSS/INS CSV
  (OxTS-style columns: lat/lon, heading clockwise from true north wrapped to
  [-180, 180), VelLateral positive to the RIGHT, 2-D speed, AngRateZ about the
  down axis, i.e. clockwise positive) at its own rate on
  its own clock (UTC seconds), starting after and ending before the CAN log.
  recording.json records its clock offset: t_can = t_ins + ins_clock_offset_s.

Deterministic for a seed; the clean recording's random streams are untouched
(this module draws from its own `[seed, episode, 2]` generator).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.channels import DT
from pipeline.profile.geodesy import geodetic_from_local, heading_from_yaw
from pipeline.synth import sensors
from pipeline.synth.encode import crc8_j1850, encode
from pipeline.synth.sensor_errors import SensorErrors, antenna_position, lagged
from pipeline.synth.sensors import JITTER_S, REFERENCE_LAT, REFERENCE_LON, Episode, Frames

BUSES = {"powertrain": 0, "radar": 1}  # bus name -> logger channel (python-can numbering)
CRC8, ADDITIVE = "crc8_sae_j1850", "additive_id_len"
BOOT_MIN_S, BOOT_MAX_S = 30.0, 3600.0  # the first frame's boot-clock time, a whole grid step
INS_LEAD_S = (0.2, 1.5)  # [s] the INS export starts this much after the CAN log and ends this much before it
INS_COLUMNS = (
    "Time (UTC s)",
    "Latitude (deg)",
    "Longitude (deg)",
    "Altitude (m)",
    "Heading (deg)",
    "Pitch (deg)",
    "Roll (deg)",
    "VelForward (m/s)",
    "VelLateral (m/s)",
    "VelDown (m/s)",
    "Speed2D (m/s)",
    "AngRateZ (deg/s)",
    "NavStatus",
)
# A flipped bit per checked message: a high bit of the first signal the profile reads, so a frame
# that got through unchecked would show in the values, never a counter or checksum bit.
FLIP_BIT = {"SAS_Status": (1, 2), "ESC_Dynamics": (1, 5), "Pedal_Status": (1, 1), "Brake_Status": (1, 4)}
FAULT_SPACING = 25  # frames between faults of one message (and from its ends)


def _sas(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    angle = np.rad2deg(ep.command(0, tau)) + rng.normal(0.0, 0.1, tau.size)
    coarse = 1.5 * np.floor(angle / 1.5)
    return {
        "SteeringAngle": coarse,
        "SteeringFraction": angle - coarse,
        "SteeringWheelSpeed": np.rad2deg(ep.command_rate(0, tau)),
        "SAS_Valid": np.ones(tau.size),
    }


def _adas_cmd(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    vx = ep.out("vx", tau)
    return {
        "AccelRequest": 0.8 * ep.out("ax", tau) + 0.3 * np.sin(0.2 * tau),
        "SteerAngleRequest": 0.9 * np.rad2deg(ep.command(0, tau)),
        "ACC_Active": (vx > 8.0).astype(float),
        "LKA_Active": (vx > 15.0).astype(float),
    }


def _interceptor(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    # the interceptor's throttle request: not what the driver's foot does
    return {
        "Throttle": np.clip(60.0 * np.maximum(ep.command(1, tau), 0.0) + 8.0 + 4.0 * np.sin(0.5 * tau), 0.0, 100.0),
        "KickDown": np.zeros(tau.size),
    }


def _coolant(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    warm = 1.0 - np.exp(-tau / 300.0)
    return {
        "CoolantTempIn": 25.0 + 20.0 * warm,
        "CoolantTempOut": 28.0 + 24.0 * warm,
        "PumpDuty": 40.0 + 30.0 * warm,
        "ValvePosition": np.full(tau.size, 50.0),
    }


# name -> (period [s], signals, counter signal or None, checksum algorithm or None)
POWERTRAIN: dict[str, tuple[float, sensors.Signals, str | None, str | None]] = {
    "GW_NM": (1.0, sensors.MESSAGES["GW_NM"][1], None, None),  # phase 0, no jitter: opens every log on a whole grid step
    "SAS_Status": (0.01, _sas, "SAS_Counter", CRC8),
    "ESC_Dynamics": (0.01, sensors.MESSAGES["ESC_Dynamics"][1], "ESC_Counter", CRC8),
    "ESC_WheelSpeeds": (0.02, sensors.MESSAGES["ESC_WheelSpeeds"][1], None, None),
    "TMS_Coolant": (0.1, _coolant, None, None),
    "Pedal_Status": (0.02, sensors.MESSAGES["Pedal_Status"][1], "Pedal_Counter", ADDITIVE),
    "Brake_Status": (0.02, sensors.MESSAGES["Brake_Status"][1], "Brake_Counter", ADDITIVE),
    "Motor_Status": (0.05, sensors.MESSAGES["Motor_Status"][1], None, None),
    "BMS_Status": (0.1, sensors.MESSAGES["BMS_Status"][1], None, None),
    "Body_Lights": (0.1, sensors.MESSAGES["Body_Lights"][1], None, None),
    "HU_Media": (0.2, sensors.MESSAGES["HU_Media"][1], None, None),
}
# What the ADAS computer transmits on the powertrain bus: (DBC message whose layout it uses, period, signals, counter, checksum)
ADAS_TX: dict[str, tuple[str, float, sensors.Signals, str, str]] = {
    "ADAS_Cmd": ("ADAS_Cmd", 0.02, _adas_cmd, "ADAS_Counter", CRC8),
    "Pedal_Interceptor": ("Pedal_Status", 0.02, _interceptor, "Pedal_Counter", ADDITIVE),
}
# Undescribed traffic: (bus, id, extended, period [s], direction rx?)
UNDESCRIBED: tuple[tuple[str, int, bool, float, bool], ...] = (
    ("powertrain", 0x7DF, False, 1.0, True),  # OBD-II request
    ("powertrain", 0x18FEF100, True, 0.5, True),
    ("powertrain", 0x0C2, True, 0.1, True),  # numbered like SAS_Status
    ("powertrain", 0x1F0, True, 0.1, True),  # numbered like Pedal_Status
    ("radar", 0x130, False, 0.02, True),  # the radar's track list, on ESC_Dynamics' ID
    ("radar", 0x1F4, False, 0.05, True),  # the radar's status, on Brake_Status' ID
    ("radar", 0x210, False, 0.05, True),
    ("radar", 0x211, False, 0.05, True),
    ("radar", 0x300, False, 0.02, False),  # ego motion the ADAS computer sends the radar
)


def stream_key(bus: str, name: str, rx: bool) -> str:
    """Manifest key of one stream of frames: bus/name, /tx where the logger transmitted it."""
    return f"{bus}/{name}" + ("" if rx else "/tx")


def hex_name(can_id: int, extended: bool) -> str:
    """0x130 for a standard ID, 0x00000130 (eight digits, as candump) for an extended one."""
    return f"0x{can_id:08X}" if extended else f"0x{can_id:03X}"


@dataclass
class _Stream:
    key: str
    name: str  # DBC message or hex ID
    bus: str
    rx: bool
    can_id: int
    extended: bool
    t: np.ndarray
    data: np.ndarray  # (n, 8)
    faults: list[dict] = field(default_factory=list)


def _times(period: float, duration: float, rng: np.random.Generator, first: bool = False) -> tuple[np.ndarray, np.ndarray]:
    phase = 0.0 if first else rng.uniform(0.001, period - 0.001)
    tau = phase + period * np.arange(int(np.floor((duration - phase) / period)) + 1)
    jitter = np.zeros(tau.size) if first else np.clip(rng.normal(0.0, JITTER_S, tau.size), -5e-4, 5e-4)
    return tau, jitter


def _dbc_stream(
    db: Any,  # a cantools Database (Any as in decode.plan: load_file's type also allows a CDD's)
    key: str,
    name: str,
    bus: str,
    rx: bool,
    ep: Episode,
    t0: float,
    rng: np.random.Generator,
    period: float,
    signals: sensors.Signals,
    counter: str | None,
    checksum: str | None,
    first: bool = False,
) -> _Stream:
    msg = db.get_message_by_name(name)
    tau, jitter = _times(period, ep.duration, rng, first)
    values = signals(ep, tau, rng)
    if counter is not None:
        values[counter] = (int(rng.integers(16)) + np.arange(tau.size)) % 16
    data = np.zeros((tau.size, 8), dtype=np.uint8)
    data[:, : msg.length] = encode(msg, values, tau.size, checksum=checksum or CRC8)
    return _Stream(key, name, bus, rx, msg.frame_id, msg.is_extended_frame, t0 + tau + jitter, data)


def _radar_payload(can_id: int, tau: np.ndarray, ep: Episode, rng: np.random.Generator) -> np.ndarray:
    """Plausible radar-bus bytes: objects ahead, status words, ego motion (little-endian 16-bit words)."""
    n = tau.size
    words = np.zeros((n, 4), dtype=np.int64)
    if can_id == 0x130:  # track: range [0.02 m], closing speed [0.01 m/s], azimuth [0.01 deg], id/quality
        words[:, 0] = np.rint((40.0 + 15.0 * np.sin(0.05 * tau + 1.0)) / 0.02)
        words[:, 1] = np.rint(-0.75 * np.cos(0.05 * tau + 1.0) / 0.01)
        words[:, 2] = np.rint(3.0 * np.sin(0.13 * tau) / 0.01)
        words[:, 3] = 0x2100 + (np.arange(n) % 256)
    elif can_id == 0x1F4:  # status: supply [mV], temperature [0.1 degC], blockage [%], alive counter
        words[:, 0] = 13200 + rng.integers(-40, 40, n)
        words[:, 1] = 412 + (tau // 30).astype(np.int64)
        words[:, 2] = 3
        words[:, 3] = np.arange(n) % 65536
    elif can_id == 0x300:  # ego motion for the radar: speed [0.01 m/s], yaw rate [0.01 deg/s]
        words[:, 0] = np.rint(ep.out("vx", tau) / 0.01)
        words[:, 1] = np.rint(np.rad2deg(ep.out("yaw_rate", tau)) / 0.01)
        words[:, 3] = np.arange(n) % 16
    else:  # further objects
        words[:, 0] = np.rint((60.0 + 30.0 * np.sin(0.02 * tau + can_id)) / 0.02)
        words[:, 1] = np.rint(np.sin(0.07 * tau) / 0.01)
        words[:, 2] = np.rint(-8.0 * np.cos(0.09 * tau) / 0.01)
        words[:, 3] = can_id
    return (words.astype(np.uint16).astype("<u2").view(np.uint8)).reshape(n, 8).copy()


def _undescribed(bus: str, can_id: int, extended: bool, period: float, rx: bool, ep: Episode, t0: float, rng: np.random.Generator) -> _Stream:
    tau, jitter = _times(period, ep.duration, rng)
    if bus == "radar":
        data = _radar_payload(can_id, tau, ep, rng)
    elif can_id == 0x7DF:
        data = np.zeros((tau.size, 8), dtype=np.uint8)
        data[:, :3] = (0x02, 0x01, 0x0D)  # OBD-II "vehicle speed" request
    else:
        data = rng.integers(0, 256, (tau.size, 8), dtype=np.uint8)
    name = hex_name(can_id, extended)
    return _Stream(stream_key(bus, name, rx), name, bus, rx, can_id, extended, t0 + tau + jitter, data)


def _inject_faults(s: _Stream, counter_bits: tuple[int, int], rng: np.random.Generator) -> _Stream:
    """Flip one bit in a few frames and drop a few others (a missed cycle), FAULT_SPACING frames apart."""
    n = s.t.size
    slots = np.arange(FAULT_SPACING, n - FAULT_SPACING, FAULT_SPACING)
    n_flip = min(int(rng.integers(2, 5)), len(slots) // 2)
    n_skip = min(int(rng.integers(1, 4)), len(slots) - n_flip)
    chosen = rng.choice(slots, n_flip + n_skip, replace=False) if n_flip + n_skip else np.zeros(0, np.int64)
    flips, skips = np.sort(chosen[:n_flip]), np.sort(chosen[n_flip:])
    byte, bit = FLIP_BIT[s.name]
    assert byte * 8 + bit not in range(*counter_bits) and byte != 7
    data = s.data.copy()
    data[flips, byte] ^= np.uint8(1 << bit)
    faults: list[dict[str, Any]] = [
        {"message": s.name, "bus": s.bus, "kind": "bit_flip", "t": float(s.t[i]), "byte": byte, "bit": bit} for i in flips
    ]
    # a missed cycle: the frame is never sent; the next one's counter has moved on by two
    faults += [{"message": s.name, "bus": s.bus, "kind": "missed_cycle", "t": float(s.t[i + 1]), "missing_t": float(s.t[i])} for i in skips]
    keep = np.ones(n, bool)
    keep[skips] = False
    faults.sort(key=lambda f: f["t"])
    return _Stream(s.key, s.name, s.bus, s.rx, s.can_id, s.extended, s.t[keep], data[keep], faults)


@dataclass(frozen=True)
class ProductionLog:
    frames: Frames
    streams: list[dict]  # one entry per (bus, message or ID, direction): frames and identity
    faults: list[dict]
    rejects: dict[str, dict[str, int]]  # the oracle of ingest's report: message (or hex ID) -> reason -> frames


def _with_errors(name: str, signals: sensors.Signals, errors: SensorErrors) -> sensors.Signals:
    """A message's signals with the drive's sensor errors: the ESC's yaw-rate bias, the tyre radius on its wheel speeds."""
    bias_deg = float(np.rad2deg(errors.yaw_rate_bias))

    def biased(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        values = signals(ep, tau, rng)
        return {**values, "YawRate": values["YawRate"] + bias_deg}

    def scaled(ep: Episode, tau: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return {k: errors.vx_scale * v for k, v in signals(ep, tau, rng).items()}

    if name == "ESC_Dynamics" and errors.yaw_rate_bias:
        return biased
    if name == "ESC_WheelSpeeds" and errors.vx_scale != 1.0:
        return scaled
    return signals


def production_frames(db: Any, ep: Episode, t0: float, rng: np.random.Generator, errors: SensorErrors = SensorErrors()) -> ProductionLog:
    """Every frame of one drive's CAN log (both buses, both directions), time-sorted, with its fault list."""
    streams: list[_Stream] = []
    for name, (period, signals, counter, checksum) in POWERTRAIN.items():
        signals = _with_errors(name, signals, errors)
        s = _dbc_stream(
            db, stream_key("powertrain", name, True), name, "powertrain", True, ep, t0, rng, period, signals, counter, checksum, name == "GW_NM"
        )
        if name in FLIP_BIT:
            sig = db.get_message_by_name(name).get_signal_by_name(counter)
            s = _inject_faults(s, (sig.start, sig.start + sig.length), rng)
        streams.append(s)
    for layout, period, signals, counter, checksum in ADAS_TX.values():
        streams.append(
            _dbc_stream(db, stream_key("powertrain", layout, False), layout, "powertrain", False, ep, t0, rng, period, signals, counter, checksum)
        )
    for bus, can_id, extended, period, rx in UNDESCRIBED:
        streams.append(_undescribed(bus, can_id, extended, period, rx, ep, t0, rng))

    t = np.concatenate([s.t for s in streams])
    order = np.argsort(t, kind="stable")
    cat = lambda f: np.concatenate([f(s) for s in streams])[order]  # noqa: E731
    frames = Frames(
        t=t[order],
        can_id=cat(lambda s: np.full(s.t.size, s.can_id, np.int64)),
        extended=cat(lambda s: np.full(s.t.size, s.extended)),
        data=cat(lambda s: s.data),
        counts={s.key: int(s.t.size) for s in streams},
        channel=cat(lambda s: np.full(s.t.size, BUSES[s.bus], np.int64)),
        rx=cat(lambda s: np.full(s.t.size, s.rx)),
    )
    faults = sorted((f for s in streams for f in s.faults), key=lambda f: f["t"])
    return ProductionLog(frames, [_info(s) for s in streams], faults, expected_rejects(db, streams, faults))


def expected_rejects(db: Any, streams: list[_Stream], faults: list[dict]) -> dict[str, dict[str, int]]:
    """What the production profile's rules must reject, per message x reason, labelled as ingest's report does.

    A frame counts under the first reason that applies (docs/contracts.md): `unknown_id` (no DBC message
    has its ID and extended flag; labelled by its hex ID), `other_bus` (a DBC message's ID on the radar
    bus), `transmitted` (direction tx), then the checks: each flipped bit one `bad_checksum`, each missed
    cycle one `counter_skip` (the next frame's counter is two on).
    """
    by_key = {(m.frame_id, m.is_extended_frame): m.name for m in db.messages}
    out: dict[str, dict[str, int]] = {}

    def add(label: str, reason: str, n: int) -> None:
        if n:
            out.setdefault(label, {})
            out[label][reason] = out[label].get(reason, 0) + n

    for s in streams:
        name = by_key.get((s.can_id, s.extended))
        if name is None:
            add(f"0x{s.can_id:08X} (extended)" if s.extended else f"0x{s.can_id:03X}", "unknown_id", s.t.size)
        elif s.bus != "powertrain":
            add(name, "other_bus", s.t.size)
        elif not s.rx:
            add(name, "transmitted", s.t.size)
    for f in faults:
        add(f["message"], "bad_checksum" if f["kind"] == "bit_flip" else "counter_skip", 1)
    return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}


def _info(s: _Stream) -> dict:
    return {
        "key": s.key,
        "bus": s.bus,
        "channel": BUSES[s.bus],
        "name": s.name,
        "id": s.can_id,
        "extended": s.extended,
        "direction": "rx" if s.rx else "tx",
        "frames": int(s.t.size),
    }


def check_crc(data: np.ndarray) -> np.ndarray:
    """True where byte 7 is the CRC-8 SAE J1850 of bytes 0-6 (for tests and notes)."""
    return crc8_j1850(data[:, :7]) == data[:, 7]


# --------------------------------------------------------------------------- the INS export


def ins_clock(whole_s: int, rng: np.random.Generator) -> int:
    """[us] the INS clock's reading (UTC) at CAN boot-clock time 0: `whole_s` plus a seeded fraction of a second."""
    return whole_s * 1_000_000 + int(rng.integers(0, 1_000_000))


def boot_start(rng: np.random.Generator) -> int:
    """Grid index k0 of a drive's first frame on the boot clock: t0 = k0 * DT, BOOT_MIN_S to BOOT_MAX_S after boot."""
    return int(rng.integers(int(round(BOOT_MIN_S / DT)), int(round(BOOT_MAX_S / DT))))


def ins_export(
    ep: Episode,
    t0: float,
    clock_us: int,
    rate_hz: float,
    rng: np.random.Generator,
    errors: SensorErrors = SensorErrors(),
    errors_rng: np.random.Generator | None = None,
) -> tuple[str, dict]:
    """The GNSS/INS CSV of one drive and its facts (rows, time range on both clocks), with the drive's sensor
    errors (the lever arm, the vy estimator, the scale on VelForward; the estimator's noise from `errors_rng`)."""
    step_ms = int(round(1000.0 / rate_hz))
    lead = rng.uniform(*INS_LEAD_S, 2) * min(1.0, ep.duration / 12.0)  # a short drive keeps most of its INS
    t0_us = int(round(t0 * 1e6))
    first_ms = -(-(t0_us + int(lead[0] * 1e6) + clock_us) // (1000 * step_ms)) * step_ms
    last_ms = (t0_us + int((ep.duration - lead[1]) * 1e6) + clock_us) // (1000 * step_ms) * step_ms
    ms = np.arange(first_ms, last_ms + 1, step_ms, dtype=np.int64)
    tau = (ms * 1000 - clock_us - t0_us) / 1e6  # [s] since the CAN log's first frame
    n = tau.size
    east, north = antenna_position(ep.out("x", tau), ep.out("y", tau), ep.out("yaw", tau), errors.lever_arm)
    east = east + rng.normal(0.0, 0.02, n)
    north = north + rng.normal(0.0, 0.02, n)
    lat, lon = geodetic_from_local(east, north, REFERENCE_LAT, REFERENCE_LON)
    yaw = ep.out("yaw", tau) + np.deg2rad(rng.normal(0.0, 0.05, n))
    heading = np.round(np.mod(np.rad2deg(heading_from_yaw(yaw, sensors.convergence_at(ep, tau))) + 180.0, 360.0) - 180.0, 3)  # from true north
    heading = np.where(heading >= 180.0, heading - 360.0, heading)  # [-180, 180) after rounding
    vx, vy = ep.out("vx", tau) + rng.normal(0.0, 0.02, n), lagged(ep, "vy", tau, errors.vy_lag_s) + rng.normal(0.0, 0.02, n)
    vx = errors.vx_scale * vx
    if errors.vy_lag_s > 0.0:
        if errors_rng is None:
            raise ValueError("ins_export: a vy estimator needs errors_rng for its noise")
        vy = errors.vy_scale * vy + errors.vy_bias + errors_rng.normal(0.0, errors.vy_noise, n)
    cols = [
        [f"{m // 1000}.{m % 1000:03d}" for m in ms.tolist()],
        [f"{v:.9f}" for v in lat.tolist()],
        [f"{v:.9f}" for v in lon.tolist()],
        [f"{v:.3f}" for v in (215.0 + rng.normal(0.0, 0.05, n)).tolist()],
        [f"{v:.3f}" for v in heading.tolist()],
        [f"{v:.3f}" for v in (-0.3 * ep.out("ax", tau)).tolist()],
        [f"{v:.3f}" for v in (0.4 * ep.out("ay", tau)).tolist()],
        [f"{v:.3f}" for v in vx.tolist()],
        [f"{v:.3f}" for v in (-vy).tolist()],  # OxTS: lateral velocity positive to the right
        [f"{v:.3f}" for v in rng.normal(0.0, 0.01, n).tolist()],
        [f"{v:.3f}" for v in np.hypot(vx, vy).tolist()],  # from the noisy components, as the INS does
        [f"{v:.3f}" for v in (-np.rad2deg(ep.out("yaw_rate", tau)) + rng.normal(0.0, 0.05, n)).tolist()],  # about the down axis: clockwise positive
        ["4"] * n,
    ]
    text = ",".join(INS_COLUMNS) + "\n" + "".join(",".join(row) + "\n" for row in zip(*cols))
    offset = -clock_us / 1e6
    facts = {
        "rate_hz": rate_hz,
        "rows": int(n),
        "clock": "UTC seconds (the INS's own clock)",
        "clock_offset_s": offset,  # t_can = t_ins + clock_offset_s
        "t_first": float(ms[0] / 1000.0),
        "t_last": float(ms[-1] / 1000.0),
        "t_first_can": float(t0 + tau[0]),
        "t_last_can": float(t0 + tau[-1]),
    }
    return text, facts
