"""The CI budget of the tests that run a real `dvc repro`: the smallest training and tracking that still
exercise every stage, and the params merge they apply it with."""

from __future__ import annotations

from typing import Any

CI_BUDGET: dict[str, Any] = {
    "train": {
        "p": 20,
        "batch_size": 32,
        "epochs": 2,
        "steps_per_epoch": 3,
        "val_windows": 32,
        "members": 2,  # the data are little: ddk the mean of two trainings, every stage past train sees one (ddk.seed_mean)
        "variants": {"wddk": {"epochs": 1}, "deepedmd": {"epochs": 1}, "lran": {"epochs": 1}},
    },
    "track": {"horizons": [10], "references": 1, "reference_s": 4.0, "hand_made": False},
    "evaluate": {"plot_windows": 1},
}


def merge(base: dict, over: dict) -> dict:
    """`base` with `over` laid on it, nested mappings merged key by key (the rest replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(base.get(k, {}), v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out
