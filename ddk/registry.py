"""Registry of model kinds: name -> class with `load(directory)` and `fit`/training entry.

Each model module registers itself with `register`; `load_model` reads a model
directory's config.json and dispatches on its "kind".
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path

from ddk.errors import ModelFileError
from ddk.predictor import Predictor

# kind -> "module:attribute" of a loader `load(directory: Path) -> Predictor`.
# Lazy so that importing the registry does not import torch for numpy-only models.
LOADERS: dict[str, str] = {}


def register(kind: str, loader: str) -> None:
    LOADERS[kind] = loader


def load_model(directory: str | Path) -> Predictor:
    from ddk.modelfile import CONFIG, read_config

    directory = Path(directory)
    cfg_path = directory / CONFIG
    kind = read_config(directory).get("kind")  # every kind: the config's checksum (normalisation, weights) is checked first
    _import_builtin()
    if kind not in LOADERS:
        raise ModelFileError(cfg_path, f"unknown model kind {kind!r} (known: {sorted(LOADERS)})")
    module, attr = LOADERS[kind].split(":")
    loader: Callable[[Path], Predictor] = getattr(importlib.import_module(module), attr)
    return loader(directory)


def _import_builtin() -> None:
    """Built-in model kinds; each line names where a kind's loader lives."""
    for kind, loader in {
        "ddk": "ddk.seed_mean:load",  # one trained model, or the mean of train.members trainings
        "ddk_paper": "ddk.model:load",
        "wddk": "ddk.model:load",
        "deepedmd": "ddk.model:load",
        "lran": "ddk.model:load",
        "edmdc": "ddk.baselines.edmdc:load",
        "physics": "ddk.baselines.physics:load",
        "constant_velocity": "ddk.baselines.constant:load",
    }.items():
        LOADERS.setdefault(kind, loader)
