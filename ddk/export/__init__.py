"""Exports of a trained model for use outside Python: what leaves this package, and in which format.

    ddk.export.onnx  the one-step map of a Koopman model (encode, linear step, read-out, kinematic
                     pose) as an ONNX graph in SI units, normalisation inside (`export_onnx`)
    ddk.export.fmu   the model as an FMI co-simulation FMU built from generated C (`export_fmu`)
    ddk.export.mpc   DDK-MPC's fixed condensed QP, its weights, bounds, normalisation and encoder in
                     one documented binary file (`export_mpc`, `read_mpc`), run in C by
                     ddk/export/c/mpc_step.c with DAQP

Like the rest of ddk, nothing here imports pipeline: the CLI (`ddk export`) and the optional dvc
stage call these functions with paths. Each export is checked against the Python model it came
from by tests (tests/ddk/export/).
"""
