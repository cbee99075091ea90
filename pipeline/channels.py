"""Channel names of the pipeline (DESIGN.md, 'Channels, units, frames'). All SI.

The state (STATE, POSE, VELOCITY) and the grid step DT are ddk's (`ddk.channels`), re-exported here.
"""

from __future__ import annotations

from ddk.channels import DT, POSE, STATE, VELOCITY

STEER = "steer"
LONGITUDINAL = ("pedal", "accel")  # the vehicle profile says which one a car logs
# The channel groups models are ranked on (a group's score: the geometric mean of its channels' RMSE),
# shared by evaluate (their paired ratio intervals) and the report (its findings).
GROUPS: dict[str, tuple[str, ...]] = {"positions": ("x", "y"), "velocities": ("vx", "vy", "yaw_rate")}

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


def controls_for(longitudinal: str) -> tuple[str, str]:
    """The two control channels for a profile whose longitudinal command is `longitudinal`."""
    if longitudinal not in LONGITUDINAL:
        raise ValueError(f"longitudinal command must be one of {LONGITUDINAL}, not {longitudinal!r}")
    return (STEER, longitudinal)


__all__ = ["DT", "LONGITUDINAL", "POSE", "STATE", "STEER", "UNITS", "VELOCITY", "controls_for"]
