"""Closed-loop P2P trajectory tracking on the synthetic SUV (paper Sec. V, Table IX).

The plant is the SUV simulator (`pipeline.synth.vehicle.SuvPlant`) at its fine
integration step; every controller runs every 20 ms from the reference's
initial state. Controllers (registry `CONTROLLERS`):

  ddk           DDK-MPC on a trained Koopman model (ddk.mpc.DdkTracker and the variants of ddk.mpc_linearised)
  ltv           LTV-MPC, a dynamic bicycle model linearised each step (ddk.ltv_mpc.LtvMpc)
  pure_pursuit  Pure Pursuit + speed PID; tracks the path, not the time schedule

Both MPCs share the cost, weights and bounds (normalised units, `TrackConfig`).
References: windows of the test split (time-indexed states) plus a hand-made
course driven open loop on the plant itself (so it is feasible for the plant):
two tight bends entered under strong braking.

The car (`car`): the plant and the geometry a controller drives, the synthetic SUV's own or the
physics model identified for the user's car (`TrackedCar`, `tracked_car`); the SUV seen through the
sensors its recording logged where the `synth` sensor keys are on (`sensors`: the controllers get, and
the errors are scored on, what the car's logger would log). Metrics per run (mean and max): point-to-point position error, lateral error
(distance to the nearest point of the reference polyline), |yaw|, |vx|, |vy|,
|yaw_rate| errors; controller time per step (median, p99, max); fallbacks.
"""

from pipeline.track.controllers import CONTROLLERS, OUTPUTS, Setup, TrackConfig, bicycle_from_vehicle, ddk_controller
from pipeline.track.loop import Trace, lateral_errors, run_closed_loop, run_track, tracking_metrics
from pipeline.track.references import Reference, hand_made_course, references_from_episodes
from pipeline.track.stage import load_test_references, load_training_segments, summary_table, write_outputs, write_skipped

__all__ = [
    "CONTROLLERS",
    "OUTPUTS",
    "Reference",
    "Setup",
    "Trace",
    "TrackConfig",
    "bicycle_from_vehicle",
    "ddk_controller",
    "hand_made_course",
    "lateral_errors",
    "load_test_references",
    "load_training_segments",
    "references_from_episodes",
    "run_closed_loop",
    "run_track",
    "summary_table",
    "tracking_metrics",
    "write_outputs",
    "write_skipped",
]
