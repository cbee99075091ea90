"""The DDK network and its comparison variants, the predictor around it, save and load.

Latent state z_k = [s_k; encoder(s_{k-c+1..k})] (DDK, DeepEDMD) or
z_k = encoder(s_{k-c+1..k}) (WDDK, LRAN); z' = A z + B u; s = read-out(z).
Which of the four the paper compares is one row of `VARIANTS`; nothing else
branches on the variant's name.

One concept a file: the settings and the variants (ModelConfig, VARIANTS, variant_config) are
ddk.model_config, the MLPs and their numpy Jacobians ddk.mlp; both are re-exported here
(`from ddk.model import ModelConfig` keeps working).

Read-outs (`ModelConfig.readout`; docs/tuning.md has the measurements):

- ``paper``: s = decoder(z), eq. (13). Its reconstruction error at step 0
  (where z_0 holds s_0 itself) is a floor under every horizon's error.
- ``residual`` (variants with the state in z, c = 1): s = z[:m] + h(z) - h(pi(z)),
  pi(z) = [z[:m]; encoder(z[:m])] the latent of the state part, h the decoder
  network. The correction vanishes on the encoder's manifold, where z[:m] is the
  state by construction: at step 0 z_0 = pi(z_0), so the prediction is s_0
  exactly, for any weights. Off the manifold (the rolled-out z_k) h reads the
  whole latent, as the paper's decoder does.
- ``modes``: residual plus a linear term, s = z[:m] + C (z - pi(z)) + h(z) - h(pi(z)),
  C a trained (m, K) matrix (Koopman modes, as EDMD reads the state linearly), the
  network a correction on top of it. Exact at step 0 like ``residual``.

Pose (`ModelConfig.pose`): ``kinematic`` (DDK's default) reads only the velocities from the
latent trajectory and integrates the pose from them (`ddk.kinematics.integrate_pose`, from the
current pose): the rotation of body velocities into the frame is a product of states, which no
linear latent model represents, while its integral is exact kinematics, not dynamics to learn.
``latent`` is the paper's, the pose read from z like every state. The training is the same.
``auto`` with the per-step weights training fitted (`ddk.pose_readout`, recorded in the model
file as ``pose_readout``) blends the two per horizon step; ``auto`` without them reads as ``latent``.

Everything inside the network is in normalised units; `KoopmanPredictor` is
the `ddk.predictor.Predictor` that takes and returns physical units.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from ddk import input_lag, modelfile
from ddk.channels import POSE, STATE
from ddk.errors import ModelFileError
from ddk.frames import from_vehicle_frame, to_vehicle_frame
from ddk.kinematics import integrate_pose
from ddk.koopman import CoupledOperator, DenseOperator, EigenOperator, rollout_stepwise, scored_steps
from ddk.mlp import ACTIVATIONS, mlp, mlp_forward, mlp_jacobian, mlp_layers, mlp_slopes, mlp_vjp
from ddk.model_config import (
    POSES,
    READOUTS,
    STATE_DYNAMICS,
    VARIANTS,
    ModelConfig,
    Pose,
    Radius,
    Readout,
    StateDynamics,
    Variant,
    variant_config,
)
from ddk.modelfile import CONFIG, WEIGHTS
from ddk.normalise import Normalisation
from ddk.pose_readout import exported_pose, read_pose
from ddk.predictor import LatentLinearModel, LinearisableReadout, PoseViews, Predictor, Spectral, Subsystem

__all__ = [
    "ACTIVATIONS",
    "CONFIG",
    "FORMAT_VERSION",
    "OPERATORS",
    "POSES",
    "READOUTS",
    "STATE_DYNAMICS",
    "VARIANTS",
    "WEIGHTS",
    "KoopmanNet",
    "KoopmanPredictor",
    "ModelConfig",
    "Pose",
    "Radius",
    "Readout",
    "StateDynamics",
    "Variant",
    "load",
    "mlp",
    "mlp_jacobian",
    "mlp_layers",
    "save",
    "variant_config",
]

FORMAT_VERSION = 1
POSE_READOUT = "pose_readout"  # config.json key of the per-step pose weights (pose auto)


def _radius_range(cfg: ModelConfig) -> tuple[float, float]:
    return cfg.init_radius[0], cfg.init_radius[1]  # (low, high): the config holds exactly 2 (Length(2))


def _eigen(cfg: ModelConfig) -> EigenOperator:
    return EigenOperator(cfg.K, cfg.stable, cfg.max_radius, _radius_range(cfg), cfg.init_angle_max)


def _dense(cfg: ModelConfig) -> DenseOperator:
    # Start from the same ring of slow modes as the eigen-parameterised A, so the
    # variants differ in what they may learn, not in where they start.
    init = EigenOperator(cfg.K, True, max(cfg.max_radius, cfg.init_radius[1] + 1e-6), _radius_range(cfg), cfg.init_angle_max)
    with torch.no_grad():
        A0 = init.matrix()
    return DenseOperator(cfg.K, A0)


OPERATORS: dict[str, Callable[[ModelConfig], EigenOperator | DenseOperator]] = {"eigen": _eigen, "dense": _dense}


def _rows(net: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """An MLP on x (..., d) as one (N, d) matrix: each Linear's output is then a fresh tensor, not a
    view of one, so the in-place ELU after it (ddk.mlp) stays in place under autograd (on a view it
    costs a copy of the whole activation per layer)."""
    return net(x.reshape(-1, x.shape[-1])).reshape(*x.shape[:-1], -1)


class KoopmanNet(nn.Module):
    """Encoder, linear latent operator (A, B), decoder. All tensors normalised."""

    def __init__(self, cfg: ModelConfig, kind: str = "ddk") -> None:
        super().__init__()
        if kind not in VARIANTS:
            raise ValueError(f"unknown Koopman variant {kind!r} (known: {sorted(VARIANTS)})")
        variant = VARIANTS[kind]
        cfg = variant_config(cfg, kind)  # the variant fixes what it fixes; config.json says so
        if cfg.readout != "paper" and not variant.concat_state:
            raise ValueError(f"{kind}: readout {cfg.readout} needs the state in the latent (a variant with concat_state)")
        if cfg.readout != "paper" and cfg.c != 1:
            raise ValueError(f"readout {cfg.readout} reads the state part of z, which holds one frame: it needs c = 1 (got c={cfg.c})")
        self.cfg, self.kind, self.variant = cfg, kind, variant
        n_features = cfg.K - cfg.m if self.variant.concat_state else cfg.K
        if n_features < 1 and not self.variant.concat_state:
            raise ValueError("a variant without state concatenation needs K >= 1 encoder outputs")
        # K == m with concatenation: no learned features (z is the state), used by linear oracles.
        self.encoder = mlp([cfg.m * cfg.c, *cfg.encoder_hidden, n_features], cfg.activation) if n_features > 0 else None
        self.decoder = mlp([cfg.K, *cfg.decoder_hidden, cfg.m], cfg.activation)
        self.operator: CoupledOperator | EigenOperator | DenseOperator
        if cfg.state_dynamics == "coupled":
            if not (variant.concat_state and variant.operator == "eigen") or cfg.K <= cfg.m:
                raise ValueError(f"{kind}: state_dynamics coupled needs the state in the latent, the eigenvalue operator and K > m")
            self.operator = CoupledOperator(
                cfg.K, cfg.m, EigenOperator(cfg.K - cfg.m, cfg.stable, cfg.max_radius, _radius_range(cfg), cfg.init_angle_max)
            )
        else:
            self.operator = OPERATORS[self.variant.operator](cfg)
        self.B = nn.Parameter(cfg.init_b_std * torch.randn(cfg.K, cfg.n))
        if cfg.readout == "modes":  # starts as the plain residual read-out
            self.modes = nn.Parameter(torch.zeros(cfg.m, cfg.K))
        # the actuators' lag (ddk.input_lag): the coefficients a per control, None without one; not a tensor
        # of the weights file (config.json's input_lag_s rebuilds it)
        a = input_lag.coefficients(cfg.input_lag_s) if cfg.input_lag_s else None
        self.input_lag: np.ndarray | None = a if a is not None and np.any(a > 0) else None

    def lagged(self, controls: torch.Tensor) -> torch.Tensor:
        """The model's inputs from normalised commands (B, H, n): the lagged commands w (`ddk.input_lag.lag`,
        started settled at each row's first command), or the commands themselves without a lag."""
        return controls if self.input_lag is None else input_lag.lag_torch(controls, self.input_lag)

    def lift(self, states: torch.Tensor, stride: int = 1) -> torch.Tensor:
        """Latent states of every stride-th step that has c frames: (B, T, m) -> (B, ceil((T - c + 1) / stride), K)."""
        c = self.cfg.c
        hist = states.unfold(1, c, 1).transpose(-1, -2)[:, ::stride]  # (B, ., c, m), oldest frame first
        return self.lift_frames(hist)

    def lift_frames(self, frames: torch.Tensor) -> torch.Tensor:
        """Latents of (..., c, m) frame stacks (oldest first, the current state last) -> (..., K)."""
        parts = [frames[..., -1, :]] if self.variant.concat_state else []
        if self.encoder is not None:
            parts.append(_rows(self.encoder, frames.flatten(-2)))
        return torch.cat(parts, dim=-1)

    def project(self, z: torch.Tensor) -> torch.Tensor:
        """pi(z) = [z[:m]; encoder(z[:m])]: the latent of z's own state part (c = 1, state concatenated)."""
        return self.lift_frames(z[..., None, : self.cfg.m])

    def read(self, z: torch.Tensor) -> torch.Tensor:
        """The state read from latents (..., K) -> (..., m), by the configured read-out."""
        if self.cfg.readout == "paper":
            return _rows(self.decoder, z)
        # residual: z[:m] + h(z) - h(pi(z)); one decoder call on both halves.
        zp = self.project(z)
        h = _rows(self.decoder, torch.cat([z, zp], dim=0))
        out = z[..., : self.cfg.m] + h[: z.shape[0]] - h[z.shape[0] :]
        if self.cfg.readout == "modes":
            out = out + (z - zp) @ self.modes.T
        return out

    def rollout(self, z0: torch.Tensor, controls: torch.Tensor, stepwise: bool = False) -> torch.Tensor:
        """z_0 .. z_H from z0 (B, K) and normalised controls (B, H, n) (the commands: lagged here) -> (B, H + 1, K)."""
        v = self.lagged(controls) @ self.B.T  # (B, H, K)
        return self.operator.rollout_stepwise(z0, v) if stepwise else self.operator.rollout(z0, v)

    def forward(
        self, states: torch.Tensor, controls: torch.Tensor, stepwise: bool = False, stride: int = 1, head: int = 0
    ) -> dict[str, torch.Tensor | int]:
        """states (B, p + c, m), controls (B, p, n) -> the tensors the losses compare.

        z_enc (B, p+1, K): encoded states s_0..s_p; z_roll (B, p+1, K): K^i z_0;
        s_rec: read(z_enc); s_pred: read(z_roll); s_true (B, p+1, m).
        With stride s > 1 (p a multiple of s) only steps 0, s, 2s, .. p are encoded,
        rolled out (exactly, `rollout_strided`) and read out: (B, p/s + 1, .) each;
        with head h (< s) steps 1 .. h as well, one by one (`ddk.koopman.scored_steps`):
        (B, h + p/s + 1, .).

        states may instead be (B, h + p/s + 1, c, m): the c-frame stacks at the scored
        steps only (`WindowSampler.sample_scored`), which is all the losses read;
        that path also reads both halves with one decoder call. The (B, p + c, m)
        path is the one training took before.
        """
        scored = states.ndim == 4
        controls = self.lagged(controls)
        steps = torch.as_tensor(scored_steps(controls.shape[1], stride, head), device=controls.device)
        frames = states if scored else states.unfold(1, self.cfg.c, 1).transpose(-1, -2)[:, steps]
        z_enc = self.lift_frames(frames)  # encoder on all scored states at once
        if stepwise:
            z_roll = self.operator.rollout_stepwise(z_enc[:, 0], controls @ self.B.T)[:, steps]
        else:
            # The two-level real-arithmetic closed form (exact for every stride, stride 1 included); the head's
            # few steps one matrix step at a time.
            z_roll = self.operator.rollout_strided(z_enc[:, 0], controls, self.B, stride)
            if head:
                z_head = self.operator.rollout_stepwise(z_enc[:, 0], controls[:, :head] @ self.B.T)[:, 1:]
                z_roll = torch.cat([z_roll[:, :1], z_head, z_roll[:, 1:]], dim=1)
        s_true = frames[..., -1, :]
        if self.cfg.readout == "paper" and scored:
            dec = _rows(self.decoder, torch.cat([z_enc, z_roll], dim=0))
            s_rec, s_pred = dec[: z_enc.shape[0]], dec[z_enc.shape[0] :]
        elif self.cfg.readout == "paper":
            s_rec, s_pred = _rows(self.decoder, z_enc), _rows(self.decoder, z_roll)
        else:
            # residual: exact on encoded latents (read(z_enc) = s_true), so only the rollout is read,
            # and only from step 1: z_roll[:, 0] is z_enc[:, 0], read exactly as s_true[:, 0] (which no
            # loss scores either): 1 / (p/s + 1) of the read-out's networks saved
            s_rec, s_pred = s_true, torch.cat([s_true[:, :1], self.read(z_roll[:, 1:])], dim=1)
        return {"stride": stride, "head": head, "s_true": s_true, "z_enc": z_enc, "z_roll": z_roll, "s_rec": s_rec, "s_pred": s_pred}

    def start_state_block(self, A: np.ndarray, B: np.ndarray) -> None:
        """Start the coupled state block at s' = A s + B u (normalised units; A (m, m), B (m, n)), the
        features' coupling E left at 0: e.g. the fitted bicycle's linearisation (`ddk.physics_prior`).
        A row of NaN (in A and B) is left where the net started it."""
        op, m = self.operator, self.cfg.m
        if not isinstance(op, CoupledOperator):
            raise ValueError(f"{self.kind}: a state block to start needs state_dynamics coupled")
        if A.shape != (m, m) or B.shape != (m, self.cfg.n):
            raise ValueError(f"state block shapes {A.shape}, {B.shape}, expected ({m}, {m}), ({m}, {self.cfg.n})")
        rows = np.flatnonzero(np.isfinite(A).all(axis=1) & np.isfinite(B).all(axis=1))
        with torch.no_grad():
            op.D[rows] = torch.as_tensor((A - np.eye(m))[rows] / op.rate, dtype=op.D.dtype)
            self.B[rows] = torch.as_tensor(B[rows], dtype=self.B.dtype)

    def subsystem(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(A_m, B_m): the leading m x m block of A and the first m rows of B (paper eq. (12))."""
        m = self.cfg.m
        return self.operator.matrix()[:m, :m], self.B[:m]


@dataclasses.dataclass(frozen=True)
class NumpyWeights:
    """A KoopmanNet's networks as float64 numpy layers (`ddk.mlp.mlp_layers`) and its modes read-out C (m, K) or None."""

    decoder: list[tuple[np.ndarray, np.ndarray, nn.Module | None]]
    encoder: list[tuple[np.ndarray, np.ndarray, nn.Module | None]] | None
    modes: np.ndarray | None


class KoopmanPredictor(Predictor, PoseViews, Subsystem, Spectral, LatentLinearModel, LinearisableReadout):
    """A trained Koopman model as a `ddk.predictor.Predictor`, in physical units, with every capability
    ddk.predictor names (a subsystem only where the variant holds the state in its latent: `has_subsystem`).

    Computes in float64 (weights are stored in float32) so that 10 s rollouts
    are not limited by rounding.
    """

    def __init__(
        self,
        net: KoopmanNet,
        normalisation: Normalisation,
        training: dict | None = None,
        pose_weights: np.ndarray | None = None,
        pose_scale: np.ndarray | None = None,
    ) -> None:
        if normalisation.m != net.cfg.m or normalisation.n != net.cfg.n:
            raise ValueError(f"normalisation has m={normalisation.m}, n={normalisation.n}; model has m={net.cfg.m}, n={net.cfg.n}")
        if net.cfg.canonical_frame and tuple(normalisation.state_names[:3]) != POSE:
            raise ValueError(f"canonical_frame needs the pose {POSE} as the first states, got {tuple(normalisation.state_names[:3])}")
        if net.cfg.pose == "kinematic" and tuple(normalisation.state_names) != STATE:
            raise ValueError(f"pose kinematic needs the states {STATE}, got {tuple(normalisation.state_names)}")
        if pose_weights is not None:
            pose_weights = np.asarray(pose_weights, dtype=np.float64)
            if net.cfg.pose != "auto" or tuple(normalisation.state_names) != STATE:
                raise ValueError(f"per-step pose weights need pose auto and the states {STATE} (pose {net.cfg.pose!r})")
            if pose_weights.ndim != 1 or len(pose_weights) < 2 or not np.all((pose_weights >= 0) & (pose_weights <= 1)):
                raise ValueError(f"pose weights must be a vector of at least 2 values in [0, 1], got shape {pose_weights.shape}")
        if pose_scale is not None:
            pose_scale = np.asarray(pose_scale, dtype=np.float64)
            if tuple(normalisation.state_names) != STATE or pose_scale.shape != (2,) or not np.all(np.isfinite(pose_scale) & (pose_scale > 0)):
                raise ValueError(f"a velocity scale of the kinematic pose needs the states {STATE} and two positive numbers, got {pose_scale!r}")
        # the kinematic pose's weight at each step 0..H (ddk.pose_readout): the read-out of pose "auto"
        self.pose_weights = pose_weights
        self._pose_scale = pose_scale
        self.net = net.double().eval()
        self.kind = net.kind
        self.config = net.cfg
        self.normalisation = normalisation
        self.training = dict(training or {})
        self._weights_cache: tuple[tuple[Slot, ...], list[nn.Parameter], tuple[tuple[int, torch.dtype], ...], NumpyWeights] | None = (
            None  # `_numpy_weights`
        )

    # -- Predictor contract -------------------------------------------------
    @property
    def history(self) -> int:
        return self.config.c

    @property
    def pose(self) -> Pose:
        return self.config.pose

    @property
    def step_pose(self) -> Literal["kinematic", "latent"]:
        """The one pose read-out a one-step map of this model carries (ddk.export): its own, or for
        per-step weights `ddk.pose_readout.exported_pose`; "auto" without weights reads "latent"."""
        if self.config.pose == "kinematic":
            return "kinematic"
        if self.config.pose == "auto" and self.pose_weights is not None:
            return exported_pose(self.pose_weights)
        return "latent"

    def with_pose(self, pose: Pose) -> KoopmanPredictor:
        """The same trained model with the other pose read-out (shares the network): what evaluate
        scores beside a kinematic-pose model as its latent-pose view. ("auto" reads with the per-step
        weights training fitted, `pose_weights`; without them it predicts as "latent".)"""
        if pose not in POSES:
            raise ValueError(f"pose must be one of {POSES}, got {pose!r}")
        view = copy.copy(self)
        view.config = dataclasses.replace(self.config, pose=pose)
        return view

    @property
    def concat_state(self) -> bool:
        return self.net.variant.concat_state

    @property
    def has_subsystem(self) -> bool:
        """Only when the first m latent entries are the physical state is there a subsystem to score."""
        return self.net.variant.concat_state

    def _inputs(self, states: np.ndarray, controls: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        cfg = self.config
        states, controls = np.asarray(states, dtype=np.float64), np.asarray(controls, dtype=np.float64)
        if states.ndim != 3 or states.shape[1:] != (cfg.c, cfg.m):
            raise ValueError(f"states must be (B, {cfg.c}, {cfg.m}), got {states.shape}")
        if controls.ndim != 3 or controls.shape[0] != states.shape[0] or controls.shape[2] != cfg.n:
            raise ValueError(f"controls must be (B, H, {cfg.n}) with B={states.shape[0]}, got {controls.shape}")
        sn = torch.from_numpy(self.normalisation.normalise_state(states))
        un = torch.from_numpy(self.normalisation.normalise_control(controls))
        return sn, un

    def _frame(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """canonical_frame: the states in the vehicle frame of the current (last) state, and that origin."""
        if not self.config.canonical_frame:
            return states, None
        states = np.asarray(states, dtype=np.float64)
        origin = states[:, -1, :3].copy()
        return to_vehicle_frame(states, origin), origin

    @staticmethod
    def _back(pred: np.ndarray, origin: np.ndarray | None) -> np.ndarray:
        return pred if origin is None else from_vehicle_frame(pred, origin)

    @torch.no_grad()
    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """(B, c, m) physical states, (B, H, n) physical controls -> (B, H + 1, m) physical."""
        states, origin = self._frame(states)
        sn, un = self._inputs(states, controls)
        z0 = self.net.lift(sn)[:, 0]
        s = self.normalisation.denormalise_state(self.net.read(self.net.rollout(z0, un)).numpy())
        if self.config.pose == "kinematic":
            s = integrate_pose(s, scale=self.pose_scale)
        elif self.config.pose == "auto" and self.pose_weights is not None:
            s = read_pose(s, self.pose_weights, self.pose_scale)
        return self._back(s, origin)

    @torch.no_grad()
    def predict_subsystem(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The interpretable subsystem s' = A_m s + B_m u rolled out alone, physical units."""
        if not self.concat_state:
            raise ValueError(f"{self.kind}: latent state is not the physical state; no interpretable subsystem")
        states, origin = self._frame(states)
        sn, un = self._inputs(states, controls)
        Am, Bm = self.net.subsystem()
        s = rollout_stepwise(Am, sn[:, -1], self.net.lagged(un) @ Bm.T)
        return self._back(self.normalisation.denormalise_state(s.numpy()), origin)

    # -- what the MPC needs -------------------------------------------------
    @property
    def A(self) -> np.ndarray:
        with torch.no_grad():
            return self.net.operator.matrix().numpy().copy()

    @property
    def B(self) -> np.ndarray:
        return self.net.B.detach().numpy().copy()

    @property
    def pose_scale(self) -> np.ndarray | None:
        """(s_x, s_y) on the body velocities in the kinematic pose's integral (train.pose_scale); None: as they are."""
        return self._pose_scale

    @property
    def input_lag(self) -> np.ndarray | None:
        """The actuators' lag coefficients a (n,) (`ddk.input_lag`): A and B act on the lagged commands; None without one."""
        return None if self.net.input_lag is None else self.net.input_lag.copy()

    @property
    def A_m(self) -> np.ndarray:
        return self.A[: self.config.m, : self.config.m]

    @property
    def B_m(self) -> np.ndarray:
        return self.B[: self.config.m]

    @property
    def eigenvalues(self) -> np.ndarray:
        with torch.no_grad():
            return self.net.operator.eigenvalues().numpy().astype(np.complex128)

    def encode(self, states_norm: np.ndarray) -> np.ndarray:
        """Normalised states (B, c, m) -> latent z (B, K): `KoopmanNet.lift_frames` in numpy
        (DDK-MPC encodes one state every control step; torch's per-call cost was 5x the maths)."""
        s = np.asarray(states_norm, dtype=np.float64)
        cfg, weights = self.config, self._numpy_weights()
        if s.ndim != 3 or s.shape[1:] != (cfg.c, cfg.m):
            raise ValueError(f"states must be (B, {cfg.c}, {cfg.m}), got {s.shape}")
        parts = [s[:, -1]] if self.concat_state else []
        if weights.encoder is not None:
            parts.append(mlp_forward(weights.encoder, s.reshape(len(s), -1)))
        return np.concatenate(parts, axis=1)

    @torch.no_grad()
    def decode(self, z: np.ndarray) -> np.ndarray:
        """Latent z (..., K) -> normalised states (..., m), by the model's read-out."""
        return self.net.read(torch.as_tensor(np.asarray(z, dtype=np.float64))).numpy()

    def read_linearised(self, z: np.ndarray, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """The read-out at latents z (N, K) and its Jacobian: states (N, r) and d state / d z
        (N, r, K) of the state channels `rows` (all m by default), normalised units, float64 (what
        DDK-MPC's linearised output takes; its kinematic pose reads only the velocity rows).

        Through the networks in numpy (`mlp_jacobian`), exact up to rounding; about two orders of
        magnitude cheaper per control step than torch's autograd on a batch this small. The decoder's
        last layer is cut to `rows` first, so the reverse pass carries r adjoints, not m.
        With pi(z) = [z[:m]; enc(z[:m])], J_pi = [[I_m, 0], [J_enc, 0]] and E = [I_m 0]:
            paper:            J = J_h(z)
            residual / modes: J = E + J_h(z) - J_h(pi(z)) J_pi + C (I - J_pi)   (C = 0 for residual)
        """
        z = np.asarray(z, dtype=np.float64)
        cfg = self.config
        if z.ndim != 2 or z.shape[1] != cfg.K:
            raise ValueError(f"latents must be (N, {cfg.K}), got {z.shape}")
        weights = self._numpy_weights()
        W, b, act = weights.decoder[-1]
        dec = [*weights.decoder[:-1], (W[rows], b[rows], act)]
        if cfg.readout == "paper":
            return mlp_jacobian(dec, z)
        N, m = len(z), cfg.m
        zp = z.copy()
        if weights.encoder is not None:
            g, enc_slopes = mlp_slopes(weights.encoder, z[:, :m])
            zp[:, m:] = g
        # one decoder pass over both halves (DDK-MPC linearises its velocities this way every control step)
        hh, JJ = mlp_jacobian(dec, np.vstack([z, zp]))
        h, Jh, hp, Jhp = hh[:N], JJ[:N], hh[N:], JJ[N:]
        s = z[:, :m][:, rows] + h - hp
        J = Jh.copy()
        D = Jhp  # what multiplies J_pi: J_h(pi(z)), plus C for modes
        if weights.modes is not None:  # readout modes
            C = weights.modes[rows]
            s = s + (z - zp) @ C.T
            J += C
            D = Jhp + C
        # D J_pi is nonzero only in the first m columns: D[:, :, :m] + D[:, :, m:] J_enc, the second
        # by reverse mode through the encoder (r adjoints, not m tangents)
        DJ = D[:, :, :m] if weights.encoder is None else D[:, :, :m] + mlp_vjp(weights.encoder, enc_slopes, np.ascontiguousarray(D[:, :, m:]))
        J[:, :, :m] += np.eye(m)[rows] - DJ
        return s, J

    def _numpy_weights(self) -> NumpyWeights:
        """The networks' weights as float64 numpy arrays (`mlp_layers`), converted once and again only
        when a parameter is replaced or changed in place (its autograd version counter moves: an
        optimiser step, load_state_dict, an edit under no_grad) or cast (`.float()`, `.double()` keep the
        parameter and its counter, not its dtype); not after an assignment to `.data`. Why:
        DDK-MPC reads the decoder every control step, and converting its weights from torch cost a
        tenth of the step."""
        cached = self._weights_cache
        if cached is not None:
            slots, params, versions, weights = cached
            for d, k, v in slots:  # a plain loop: 5x cheaper than all() over a generator, called twice a control step
                if d.get(k) is not v:
                    break
            else:
                if versions == tuple([(p._version, p.dtype) for p in params]):
                    return weights
        net = self.net
        weights = NumpyWeights(
            decoder=mlp_layers(net.decoder),
            encoder=mlp_layers(net.encoder) if net.encoder is not None else None,
            modes=net.modes.detach().double().numpy().copy() if self.config.readout == "modes" else None,
        )
        slots = _slots(net)
        params = [v for _, _, v in slots if isinstance(v, nn.Parameter)]
        self._weights_cache = (slots, params, tuple((p._version, p.dtype) for p in params), weights)
        return weights

    # -- files ----------------------------------------------------------------
    def save(self, directory: Path) -> None:
        save(self.net, self.normalisation, Path(directory), self.training, self.pose_weights, self.pose_scale)


Slot = tuple[dict, str, nn.Module | nn.Parameter]


def _slots(module: nn.Module) -> tuple[Slot, ...]:
    """Every (dict, name, value) of a module's submodules and parameters, recursively: where a
    replaced module or parameter would show (`KoopmanPredictor._numpy_weights` checks them each call,
    a plain identity test per entry, 5x cheaper than walking module.parameters())."""
    out: list[Slot] = []
    stack = [module]
    while stack:
        mod = stack.pop()
        out.extend((mod._parameters, k, p) for k, p in mod._parameters.items() if p is not None)
        subs = [(k, m) for k, m in mod._modules.items() if m is not None]
        out.extend((mod._modules, k, m) for k, m in subs)
        stack.extend(m for _, m in subs)
    return tuple(out)


def _describe(net: KoopmanNet, normalisation: Normalisation, training: dict) -> dict:
    with torch.no_grad():
        mu = net.operator.eigenvalues().detach().cpu().to(torch.complex128).numpy()
        Am, Bm = (t.detach().cpu().double().numpy() for t in net.subsystem())
    out = {
        "kind": net.kind,
        "format_version": FORMAT_VERSION,
        "model": net.cfg.to_dict(),
        "normalisation": normalisation.to_dict(),
        "eigenvalues": {"real": mu.real.tolist(), "imag": mu.imag.tolist(), "modulus": np.abs(mu).tolist()},
        "training": training,
    }
    if net.variant.concat_state:
        out["subsystem"] = {"A_m": Am.tolist(), "B_m": Bm.tolist()}
    return out


def save(
    net: KoopmanNet,
    normalisation: Normalisation,
    directory: Path,
    training: dict | None = None,
    pose_weights: np.ndarray | None = None,
    pose_scale: np.ndarray | None = None,
) -> None:
    """Write weights.safetensors (float32, no pickle) and config.json (with the weights' sha256 and, for
    pose auto, the per-step kinematic weights of the pose read-out and its velocity scale if fitted)."""
    from safetensors.torch import save_file

    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().float().contiguous() for k, v in net.state_dict().items()}
    # One metadata key: safetensors writes a multi-key metadata map in hash order, which made the
    # file's bytes (and so DVC's hash of the model) differ between identical runs.
    save_file(tensors, str(directory / WEIGHTS), metadata={"ddk": f"{net.kind} format {FORMAT_VERSION}"})
    desc = _describe(net, normalisation, dict(training or {}))
    if pose_weights is not None:
        desc[POSE_READOUT] = {"kinematic_weight": [float(w) for w in pose_weights]}
    if pose_scale is not None:  # a file without it integrates the velocities as they are
        desc.setdefault(POSE_READOUT, {})["velocity_scale"] = [float(v) for v in pose_scale]
    desc["weights"] = {"file": WEIGHTS, "sha256": modelfile.sha256_file(directory / WEIGHTS)}
    modelfile.write_config(directory, desc)  # last: its checksum covers the config (normalisation included) and the weights


def load(directory: str | Path) -> KoopmanPredictor:
    """Rebuild a saved model; refuse (ModelFileError, one line) anything that does not fit."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    cfg_path, w_path = directory / CONFIG, directory / WEIGHTS
    desc = modelfile.read_config(directory)  # checksum over the config and the weights, or a one-line refusal
    if desc.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(cfg_path, f"format_version {desc.get('format_version')!r}, this code reads {FORMAT_VERSION}")
    kind = desc.get("kind")
    if kind not in VARIANTS:
        raise ModelFileError(cfg_path, f"kind {kind!r} is not a Koopman variant ({sorted(VARIANTS)})")
    try:
        mc = desc["model"]
        if isinstance(mc, dict):
            # files from before read-outs: the paper's decoder; from before coupled dynamics: the paper's A
            # and from before kinematic poses: every state read from z
            # and from before the actuators' lag: the commands as the model's inputs
            mc = {"readout": "paper", "state_dynamics": "diagonal", "pose": "latent", "input_lag_s": (), **mc}
        names = {f.name for f in dataclasses.fields(ModelConfig)}
        if not isinstance(mc, dict) or set(mc) - names:
            raise ValueError(f"unknown model keys {sorted(set(mc) - names) if isinstance(mc, dict) else mc!r}")
        cfg = ModelConfig(**mc)
        normalisation = Normalisation.from_dict(desc["normalisation"])
        expected_sha = desc["weights"]["sha256"]
        # files from before per-step poses have none: their pose is the one choice in `model.pose`
        readout = desc.get(POSE_READOUT) or {}
        pose_weights = np.asarray(readout["kinematic_weight"], dtype=np.float64) if "kinematic_weight" in readout else None
        pose_scale = np.asarray(readout["velocity_scale"], dtype=np.float64) if "velocity_scale" in readout else None
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(cfg_path, f"bad model config ({exc})") from None
    if not w_path.is_file():
        raise ModelFileError(directory, f"{WEIGHTS} missing")
    if modelfile.sha256_file(w_path) != expected_sha:
        raise ModelFileError(w_path, f"checksum differs from {CONFIG} (file modified or from another model)")
    try:
        tensors = load_file(str(w_path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(w_path, f"not a readable safetensors file ({exc})") from None
    try:
        net = KoopmanNet(cfg, kind)
    except ValueError as exc:
        raise ModelFileError(cfg_path, f"{exc}") from None
    own = net.state_dict()
    missing, extra = sorted(set(own) - set(tensors)), sorted(set(tensors) - set(own))
    if missing or extra:
        raise ModelFileError(w_path, f"tensors do not match the config (missing {missing}, unexpected {extra})")
    for k, v in own.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise ModelFileError(w_path, f"tensor {k} has shape {tuple(tensors[k].shape)}, config implies {tuple(v.shape)}")
    net.load_state_dict(tensors)
    try:
        return KoopmanPredictor(net, normalisation, desc.get("training"), pose_weights, pose_scale)
    except ValueError as exc:
        raise ModelFileError(cfg_path, f"{exc}") from None
