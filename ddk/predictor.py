"""The contract every prediction model (DDK, its variants, the baselines) fulfils.

Evaluation, replay and reports only see this: physical SI units in the
window's vehicle frame in, physical predictions out. Each model carries its
own normalisation and applies it inside.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Predictor(Protocol):
    kind: str  # registry key, stored as "kind" in the model's config.json

    @property
    def history(self) -> int:
        """c: how many past frames (including the current one) the model reads."""
        ...

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Multi-step open-loop prediction.

        states:   (B, c, m) the last c states, physical, in the window's vehicle frame;
                  states[:, -1] is the state at step 0.
        controls: (B, H, n) physical controls u_0 .. u_{H-1}.
        returns:  (B, H + 1, m) physical predicted states s_0 .. s_H (s_0 = reconstruction).
        """
        ...

    def save(self, directory: Path) -> None:
        """Write config.json (with "kind") and weights (no pickle) into `directory`."""
        ...


@runtime_checkable
class PoseViews(Protocol):
    """A model whose pose read-out can be switched (ddk.model.KoopmanPredictor): `pose` is
    "kinematic" or "latent", and `with_pose` the same trained model with the other one."""

    @property
    def pose(self) -> str: ...

    def with_pose(self, pose: Literal["latent", "kinematic"]) -> Predictor: ...
