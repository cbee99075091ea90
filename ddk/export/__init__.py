"""The exports of a trained model: the formats it leaves Python in (ONNX, an FMI co-simulation FMU, DDK-MPC's data)."""
