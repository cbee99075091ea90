"""The state's channel names and the grid step, spelled once for both packages (DESIGN.md, 'Channels, units, frames').

The state is the pose (x, y, yaw) in a fixed frame and the velocities (vx, vy, yaw_rate) in the
body frame, in this order; every model, MPC and stage reads it so. `pipeline.channels` re-exports
these beside the pipeline's own channel names (controls, units).
"""

from __future__ import annotations

POSE: tuple[str, ...] = ("x", "y", "yaw")  # the states canonical_frame moves and integrate_pose integrates
VELOCITY: tuple[str, ...] = ("vx", "vy", "yaw_rate")
STATE: tuple[str, ...] = POSE + VELOCITY

DT = 0.02  # [s] the grid step every log is resampled onto, and the step of every model and controller

__all__ = ["DT", "POSE", "STATE", "VELOCITY"]
