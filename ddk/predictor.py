"""The contract every prediction model (DDK, its variants, the baselines) fulfils.

Evaluation, replay and reports only see this: physical SI units in the
window's vehicle frame in, physical predictions out. Each model carries its
own normalisation and applies it inside.

What a model can do beyond predicting is a Protocol here too, one per capability
(PoseViews, Subsystem, Spectral, LatentLinearModel, LinearisableReadout, Summarised).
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


# -- What a model can do beyond predicting ----------------------------------
# Each capability is one Protocol; a consumer asks with `isinstance(model, Capability)` (or, where
# the answer also depends on the trained model, `subsystem_of`), never with getattr/hasattr. The
# models name the ones they fulfil as base classes, so their class line says what they can do.


@runtime_checkable
class PoseViews(Protocol):
    """A model whose pose read-out can be switched (ddk.model.KoopmanPredictor): `pose` is
    "kinematic" or "latent", and `with_pose` the same trained model with the other one."""

    @property
    def pose(self) -> str: ...

    def with_pose(self, pose: Literal["latent", "kinematic"]) -> Predictor: ...


@runtime_checkable
class Subsystem(Protocol):
    """A model whose latent may hold the physical state, so that its leading block (A_m, B_m) is an
    interpretable linear model of its own (paper eq. (12); ddk.model.KoopmanPredictor). Whether this
    trained model has one is `has_subsystem` (a variant without the state in its latent has none):
    ask `subsystem_of`, which reads both."""

    @property
    def has_subsystem(self) -> bool: ...

    def predict_subsystem(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """`Predictor.predict` by s' = A_m s + B_m u alone: (B, c, m), (B, H, n) -> (B, H + 1, m), physical."""
        ...


def subsystem_of(model: object) -> Subsystem | None:
    """The model's interpretable subsystem (the model itself, seen as a `Subsystem`), or None where it has none."""
    return model if isinstance(model, Subsystem) and model.has_subsystem else None


@runtime_checkable
class Spectral(Protocol):
    """A model with a linear one-step operator whose eigenvalues it reports (discrete time, one step):
    the Koopman models, EDMDc, the physics model (linearised about straight driving)."""

    @property
    def eigenvalues(self) -> np.ndarray: ...  # (K,) complex


@runtime_checkable
class LatentLinearModel(Protocol):
    """What DDK-MPC needs of a Koopman model (ddk.model.KoopmanPredictor is one): z' = A z + B u,
    z_0 = encode(s), all normalised."""

    @property
    def history(self) -> int: ...  # c: the frames encode reads

    @property
    def A(self) -> np.ndarray: ...  # (K, K)

    @property
    def B(self) -> np.ndarray: ...  # (K, n)

    def encode(self, states_norm: np.ndarray) -> np.ndarray: ...  # (W, c, m) -> (W, K)

    # the coefficients a (n,) of the actuators' first-order lag that B acts through (ddk.input_lag: B multiplies
    # the lagged commands, not the commands); None where B multiplies the commands themselves
    @property
    def input_lag(self) -> np.ndarray | None: ...

    # (s_x, s_y) on the body velocities in the kinematic pose's integral (ddk.pose_readout.fit_velocity_scale);
    # None where the velocities integrate as they are
    @property
    def pose_scale(self) -> np.ndarray | None: ...


@runtime_checkable
class LinearisableReadout(Protocol):
    """A latent model whose read-out can be linearised at any latent (what DDK-MPC's `output: linearised` takes)."""

    def read_linearised(
        self, z: np.ndarray, rows: slice = ...
    ) -> tuple[np.ndarray, np.ndarray]: ...  # (N, K) -> (N, r), (N, r, K) of the state rows (all m by default), normalised


@runtime_checkable
class Summarised(Protocol):
    """A fitted baseline that carries its fit's report (EDMDc, physics), saved as config.json's "training"."""

    summary: dict
