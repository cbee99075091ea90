"""Reading and writing the model directories of the baselines (docs/contracts.md, 'Models').

config.json holds kind, format_version, the model's config and (where used)
the normalisation; arrays go into weights.safetensors. Every check failure is a
one-line `ModelFileError` naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ddk import modelfile
from ddk.errors import ModelFileError
from ddk.modelfile import CONFIG, WEIGHTS
from ddk.normalise import Normalisation


def write_config(directory: Path, config: dict) -> None:
    """config.json, written last (after the weights): `ddk.modelfile` seals it with a checksum over it and them."""
    modelfile.write_config(directory, config)


def read_config(directory: Path, kind: str, format_version: int) -> dict:
    """config.json of `directory`, checksum-checked (`ddk.modelfile`), of `kind` and `format_version`."""
    path = Path(directory) / CONFIG
    cfg = modelfile.read_config(directory)
    if cfg.get("kind") != kind:
        got = cfg.get("kind") if isinstance(cfg, dict) else None
        raise ModelFileError(path, f"kind {got!r}, expected {kind!r}")
    if cfg.get("format_version") != format_version:
        raise ModelFileError(path, f"format_version {cfg.get('format_version')!r}, this code reads {format_version}")
    return cfg


def read_normalisation(directory: Path, cfg: dict) -> Normalisation:
    try:
        return Normalisation.from_dict(cfg["normalisation"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(Path(directory) / CONFIG, f"bad normalisation ({exc})") from None


def write_weights(directory: Path, arrays: dict[str, np.ndarray]) -> None:
    from safetensors.numpy import save_file

    Path(directory).mkdir(parents=True, exist_ok=True)
    save_file({k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}, str(Path(directory) / WEIGHTS))


def read_weights(directory: Path, shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The arrays of weights.safetensors, each checked against its expected shape."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    path = Path(directory) / WEIGHTS
    if not path.is_file():
        raise ModelFileError(path, "missing")
    try:
        arrays = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(path, f"not a safetensors file ({exc})") from None
    for name, shape in shapes.items():
        if name not in arrays:
            raise ModelFileError(path, f"no tensor {name!r}")
        if tuple(arrays[name].shape) != tuple(shape):
            raise ModelFileError(path, f"tensor {name!r} has shape {tuple(arrays[name].shape)}, expected {tuple(shape)}")
        if not np.all(np.isfinite(arrays[name])):
            raise ModelFileError(path, f"tensor {name!r} holds non-finite values")
    return {name: arrays[name].astype(np.float64) for name in shapes}


def check_inputs(states: np.ndarray, controls: np.ndarray, m: int = 6, n: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Validate predict() inputs; returns the current states (B, m) and controls (B, H, n)."""
    states = np.asarray(states, dtype=np.float64)
    controls = np.asarray(controls, dtype=np.float64)
    if states.ndim != 3 or states.shape[1] < 1 or states.shape[2] != m:
        raise ValueError(f"states must have shape (B, c>=1, {m}), got {states.shape}")
    if controls.ndim != 3 or controls.shape[0] != states.shape[0] or controls.shape[2] != n:
        raise ValueError(f"controls must have shape ({states.shape[0]}, H, {n}), got {controls.shape}")
    return states[:, -1], controls
