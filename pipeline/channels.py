"""Channel names of the pipeline (DESIGN.md, 'Channels, units, frames'). All SI."""

from __future__ import annotations

STATE: tuple[str, ...] = ("x", "y", "yaw", "vx", "vy", "yaw_rate")
POSE: tuple[str, ...] = ("x", "y", "yaw")
VELOCITY: tuple[str, ...] = ("vx", "vy", "yaw_rate")
STEER = "steer"
LONGITUDINAL = ("pedal", "accel")  # the vehicle profile says which one a car logs

UNITS: dict[str, str] = {
    "x": "m",
    "y": "m",
    "yaw": "rad",
    "vx": "m/s",
    "vy": "m/s",
    "yaw_rate": "rad/s",
    "steer": "rad",
    "pedal": "1",
    "accel": "m/s^2",
}

DT = 0.02  # the pipeline's grid step [s]


def controls_for(longitudinal: str) -> tuple[str, str]:
    """The two control channels for a profile whose longitudinal command is `longitudinal`."""
    if longitudinal not in LONGITUDINAL:
        raise ValueError(f"longitudinal command must be one of {LONGITUDINAL}, not {longitudinal!r}")
    return (STEER, longitudinal)
