"""The synthetic SUV: a nonlinear two-track vehicle simulator with a driver, sensors and CAN logs.

Stands in for a real research SUV (and for CarSim) so that the whole pipeline
runs with no car: `run_synth` writes real CAN logs (python-can), the SUV's DBC
(cantools) and vehicle profile, and ground truth beside them; `SuvPlant` is
the same vehicle for closed-loop control.
"""

from pipeline.synth.stage import DBC_PATH, PROFILE_PATH, SynthConfig, run_synth
from pipeline.synth.vehicle import SuvPlant, VehicleParams

__all__ = ["DBC_PATH", "PROFILE_PATH", "SuvPlant", "SynthConfig", "VehicleParams", "run_synth"]
