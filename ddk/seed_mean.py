"""DDK as the mean of several trainings (train.members): one linear model, the members side by side.

On little data one training's test error depends on its seed as much as on the model: on the README's worked
example (143 s of one lap) four seeds of DDK lost 1, 0, 1 and 5 of the 18 cells to the fitted bicycle, and the
mean of their four predictions lost none (docs/2026-12-25-seed-mean.md). The mean of k Koopman models is itself
one: its latent is the members' latents stacked, z = [z_1; ...; z_k], its operator blkdiag(A_1, ..., A_k), its
input matrix [B_1; ...; B_k], and its read-out the mean of the members' read-outs, so that DDK-MPC plans over it
as over one model (the members' pose scales averaged: its kinematic pose integrates the mean of the members'
velocities, where each member integrates its own; on the worked example the members' lateral scales were 0.967-1.009).

The folder of a mean is the first member's model folder (what a reader that knows nothing of members loads as one
model) with the others in `members/<j>/`, each a sealed model folder of its own; the first's config.json lists
them (`training.members`). `load` (the registry's loader for kind "ddk") returns the mean where the list is there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from scipy.linalg import block_diag

from ddk.errors import ModelFileError
from ddk.model import KoopmanPredictor
from ddk.model import load as load_one
from ddk.model_config import Pose
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel, LinearisableReadout, PoseViews, Predictor, Spectral, Subsystem

MEMBERS = "members"  # the folder, inside the first member's, of the others


MEMBER_STRIDE = 1000  # member j of a seed's mean trains with seed + MEMBER_STRIDE * j


def member_seeds(seed: int, members: int) -> tuple[int, ...]:
    """The seeds of a mean's members for the stage's seed `seed`: the seed itself, then seed + 1000 j (so the
    first member is the one training of that seed, and the means of train.seeds' seeds below 1000 share none)."""
    return tuple(seed + MEMBER_STRIDE * j for j in range(members))


def _shape(p: KoopmanPredictor) -> tuple:
    """What members of one mean must share besides their normalisation and lag: kind, history, sizes, pose read-out, frame."""
    return (p.kind, p.config.c, p.config.m, p.config.n, p.config.pose, p.config.canonical_frame)


def _lag(p: KoopmanPredictor) -> tuple[float, ...] | None:
    return None if p.input_lag is None else tuple(float(a) for a in p.input_lag)


class SeedMean(Predictor, PoseViews, Subsystem, Spectral, LatentLinearModel, LinearisableReadout):
    """The mean of `members`' predictions, with every capability of one Koopman model (the module docstring)."""

    def __init__(self, members: list[KoopmanPredictor]) -> None:
        if len(members) < 2:
            raise ValueError(f"a mean needs at least two members, got {len(members)}")
        first = members[0]
        for j, p in enumerate(members[1:], start=1):
            if p.normalisation.to_dict() != first.normalisation.to_dict():
                raise ValueError(f"member {j}'s normalisation differs from the first's: the members must be trained on the same data")
            if _shape(p) != _shape(first):
                raise ValueError(f"member {j}'s model settings differ from the first's (kind, history, sizes, pose, frame)")
            if _lag(p) != _lag(first):
                raise ValueError(f"member {j}'s input lag differs from the first's")
        self.members = list(members)
        self.kind = first.kind
        self.config = first.config
        self.normalisation: Normalisation = first.normalisation
        self.training = dict(first.training)
        self._sizes = [p.config.K for p in members]

    # -- Predictor --------------------------------------------------------------
    @property
    def history(self) -> int:
        return self.config.c

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return np.mean([p.predict(states, controls) for p in self.members], axis=0)

    def save(self, directory: Path) -> None:
        raise TypeError("a mean of trainings is written member by member (pipeline.train.run_train), not as one file")

    # -- PoseViews, Subsystem, Spectral --------------------------------------------
    @property
    def pose(self) -> Pose:
        return self.config.pose

    def with_pose(self, pose: Literal["latent", "kinematic"]) -> SeedMean:
        return SeedMean([p.with_pose(pose) for p in self.members])

    @property
    def has_subsystem(self) -> bool:
        return all(p.has_subsystem for p in self.members)

    def predict_subsystem(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The mean of the members' subsystems rolled out alone (each an interpretable (A_m, B_m) of its own)."""
        return np.mean([p.predict_subsystem(states, controls) for p in self.members], axis=0)

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.concatenate([p.eigenvalues for p in self.members])

    # -- what DDK-MPC needs: the stacked linear model ------------------------------
    @property
    def A(self) -> np.ndarray:
        return block_diag(*(p.A for p in self.members))

    @property
    def B(self) -> np.ndarray:
        return np.vstack([p.B for p in self.members])

    @property
    def input_lag(self) -> np.ndarray | None:
        return self.members[0].input_lag

    @property
    def pose_scale(self) -> np.ndarray | None:
        scales = [p.pose_scale for p in self.members]
        if all(s is None for s in scales):
            return None
        return np.mean([np.ones(2) if s is None else s for s in scales], axis=0)

    def encode(self, states_norm: np.ndarray) -> np.ndarray:
        return np.concatenate([p.encode(states_norm) for p in self.members], axis=1)

    def read_linearised(self, z: np.ndarray, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """The mean of the members' read-outs at their blocks of z (N, sum K_j) and its Jacobian (N, r, sum K_j):
        each member's block of columns its own Jacobian over k."""
        z = np.asarray(z, dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != sum(self._sizes):
            raise ValueError(f"latents must be (N, {sum(self._sizes)}), got {z.shape}")
        k = len(self.members)
        parts = [p.read_linearised(block, rows) for p, block in zip(self.members, np.split(z, np.cumsum(self._sizes)[:-1], axis=1))]
        return np.sum([s for s, _ in parts], axis=0) / k, np.concatenate([J for _, J in parts], axis=2) / k


def load(directory: str | Path) -> Predictor:
    """A DDK model folder: one trained model, or where its config lists members (`training.members`) their mean."""
    directory = Path(directory)
    first = load_one(directory)
    listed = first.training.get(MEMBERS)
    if listed is None:
        return first
    if not isinstance(listed, dict) or not isinstance(listed.get("folders"), list) or not listed["folders"]:
        raise ModelFileError(directory / "config.json", f"training.members must list the other members' folders, got {listed!r}")
    folders = [str(rel) for rel in listed["folders"]]
    seeds = listed.get("seeds")
    if isinstance(seeds, list) and len(seeds) != len(folders) + 1:
        raise ModelFileError(
            directory / "config.json", f"training.members lists {len(seeds)} seeds but {len(folders) + 1} members (this folder and {folders})"
        )
    others = []
    for rel in folders:
        where = directory / rel
        if not where.resolve().is_relative_to(directory.resolve()) or where.resolve() == directory.resolve():
            raise ModelFileError(directory / "config.json", f"training.members: a member folder must lie inside the model's, got {rel!r}")
        if not (where / "config.json").is_file():
            raise ModelFileError(where, "a member of this mean of trainings is missing (training.members lists it)")
        others.append(load_one(where))
    try:
        return SeedMean([first, *others])
    except ValueError as exc:
        raise ModelFileError(directory, str(exc)) from None
