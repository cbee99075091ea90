"""A Koopman model's one-step map as an ONNX graph, in SI units with the normalisation inside.

A DDK prediction is not a map of the state alone: the model encodes the start once and then rolls
its latent z forward linearly (z' = A z + B u), reading the state out of each z. An exported
rollout equals `KoopmanPredictor.predict` only if it carries z as `predict` does, so the graph
carries it too. One graph, four inputs, four outputs (B any batch size, float64 throughout, the
precision `KoopmanPredictor` computes in):

    inputs   history  (B, c, 6)  the c states the rollout starts from, oldest first [SI]
             latent   (B, K)     z_k (normalised units; start with latent_0)
             state    (B, 6)     s_k [SI] (start with state_0)
             control  (B, n)     u_k [SI]
    outputs  latent_0 (B, K)     z_0 = encode(history)
             state_0  (B, 6)     s_0, the read-out of z_0 [SI]
             latent_next (B, K)  z_{k+1} = A z_k + B u_k
             state_next  (B, 6)  s_{k+1}: the read-out of z_{k+1}; with pose kinematic its velocities,
                                 the pose integrated from s_k (trapezoidal, ddk.kinematics)

A model trained on the actuators' lag (`model.input_lag_s`, ddk.input_lag) carries the lag's state in the
latent too: `latent` is then (B, K + n), [z; w] with w the lagged commands (normalised), latent_0 = [z_0; u]
with u the `control` of that call (the actuators settled at it: pass the first command, as `predict` starts),
latent_next = [A z_k + B w_{k+1}; w_{k+1}], w_{k+1} = a w_k + (1 - a) u_k (metadata ddk.input_lag: a).

A model whose pose read-out is chosen per horizon step (model.pose auto, ddk.pose_readout) is exported
with one read-out, `ddk.pose_readout.exported_pose` (metadata ddk.pose names it): a step map feeds its
own pose back and cannot carry the per-step blend.

A rollout: one call for (latent_0, state_0), then H calls feeding (latent_next, state_next) back
with the same history (with canonical_frame the latent lives in the frame of history's last
pose; without, history only feeds latent_0 and state_0). States are (x, y, yaw, vx, vy,
yaw_rate) in one fixed frame, controls in the model's control channels (metadata_props name
both).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ddk.channels import DT
from ddk.model import KoopmanPredictor

INPUTS = ("history", "latent", "state", "control")
OUTPUTS = ("latent_0", "state_0", "latent_next", "state_next")
OPSET = 18


class OneStep(nn.Module):
    """The graph's computation in torch (float64), from a loaded `KoopmanPredictor`'s network."""

    # buffers (register_buffer), typed for mypy
    At: torch.Tensor
    Bt: torch.Tensor
    s_center: torch.Tensor
    s_scale: torch.Tensor
    u_center: torch.Tensor
    u_scale: torch.Tensor
    half_dt: torch.Tensor
    lag: torch.Tensor
    pose_scale: torch.Tensor  # only where the model has one (`scaled`)

    def __init__(self, model: KoopmanPredictor, dt: float = DT) -> None:
        super().__init__()
        self.net = model.net
        cfg, norm = model.config, model.normalisation
        self.canonical, self.kinematic = bool(cfg.canonical_frame), model.step_pose == "kinematic"
        # a float64 tensor, not a Python float: the exporter writes Python scalars as float32 constants
        # (0.01 in float32 moved the pose by 5e-10 a step)
        self.register_buffer("half_dt", torch.tensor(0.5 * dt, dtype=torch.float64))
        # the kinematic pose's velocity scale (train.pose_scale); None: no multiply in the graph at all
        self.scaled = model.pose_scale is not None and self.kinematic
        if self.scaled:
            self.register_buffer("pose_scale", torch.as_tensor(model.pose_scale, dtype=torch.float64).reshape(1, 2))
        with torch.no_grad():
            A = model.net.operator.matrix().double()
        self.register_buffer("At", A.T.contiguous())
        self.register_buffer("Bt", model.net.B.detach().double().T.contiguous())
        # the actuators' lag a per control (ddk.input_lag); None: the latent is z alone
        self.lagged = model.input_lag is not None
        self.register_buffer("lag", torch.as_tensor(model.input_lag if model.input_lag is not None else np.zeros(cfg.n), dtype=torch.float64))
        self.K = cfg.K
        for name, value in (
            ("s_center", norm.state_center),
            ("s_scale", norm.state_scale),
            ("u_center", norm.control_center),
            ("u_scale", norm.control_scale),
        ):
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float64))

    def _read(self, z: torch.Tensor) -> torch.Tensor:
        """The physical state read from z, in the latent's frame (canonical: that of the origin)."""
        return self.net.read(z) * self.s_scale + self.s_center

    @staticmethod
    def _from_frame(s: torch.Tensor, origin: torch.Tensor) -> torch.Tensor:
        c, sn = torch.cos(origin[:, 2:3]), torch.sin(origin[:, 2:3])
        x, y = s[:, 0:1], s[:, 1:2]
        return torch.cat([c * x - sn * y + origin[:, 0:1], sn * x + c * y + origin[:, 1:2], s[:, 2:3] + origin[:, 2:3], s[:, 3:]], dim=1)

    @staticmethod
    def _to_frame(h: torch.Tensor, origin: torch.Tensor) -> torch.Tensor:
        o = origin[:, None, :]
        c, sn = torch.cos(o[..., 2:3]), torch.sin(o[..., 2:3])
        dx, dy = h[..., 0:1] - o[..., 0:1], h[..., 1:2] - o[..., 1:2]
        return torch.cat([c * dx + sn * dy, -sn * dx + c * dy, h[..., 2:3] - o[..., 2:3], h[..., 3:]], dim=-1)

    def forward(
        self, history: torch.Tensor, latent: torch.Tensor, state: torch.Tensor, control: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        origin = history[:, -1, :3]  # (B, 3): the frame of a canonical_frame latent
        frames = self._to_frame(history, origin) if self.canonical else history
        z0 = self.net.lift_frames((frames - self.s_center) / self.s_scale)  # (B, K)
        s0 = self._read(z0)
        u = (control - self.u_center) / self.u_scale
        z, w1 = latent, u
        if self.lagged:  # latent = [z; w]: the lag's state rides along (module docstring)
            z, w1 = latent[:, : self.K], self.lag * latent[:, self.K :] + (1.0 - self.lag) * u
        z1 = z @ self.At + w1 @ self.Bt
        s1 = self._read(z1)
        if self.lagged:
            z0, z1 = torch.cat([z0, u], dim=1), torch.cat([z1, w1], dim=1)
        if self.canonical:
            s0, s1 = self._from_frame(s0, origin), self._from_frame(s1, origin)
        if self.kinematic:
            # the pose integrated from s_k by the trapezoidal rule (ddk.kinematics.integrate_pose,
            # one step); velocities are body-frame, so this holds in any fixed frame
            yaw0, vx0, vy0, r0 = state[:, 2:3], state[:, 3:4], state[:, 4:5], state[:, 5:6]
            vx1, vy1, r1 = s1[:, 3:4], s1[:, 4:5], s1[:, 5:6]
            if self.scaled:  # the body velocities times (s_x, s_y) in the position's integral only
                vx0, vy0 = vx0 * self.pose_scale[:, 0:1], vy0 * self.pose_scale[:, 1:2]
                vx1, vy1 = vx1 * self.pose_scale[:, 0:1], vy1 * self.pose_scale[:, 1:2]
            yaw1 = yaw0 + self.half_dt * (r0 + r1)
            c0, sn0, c1, sn1 = torch.cos(yaw0), torch.sin(yaw0), torch.cos(yaw1), torch.sin(yaw1)
            x1 = state[:, 0:1] + self.half_dt * ((vx0 * c0 - vy0 * sn0) + (vx1 * c1 - vy1 * sn1))
            y1 = state[:, 1:2] + self.half_dt * ((vx0 * sn0 + vy0 * c0) + (vx1 * sn1 + vy1 * c1))
            s1 = torch.cat([x1, y1, yaw1, s1[:, 3:]], dim=1)
        else:
            s1 = s1 + 0.0 * state  # keeps `state` a graph input for every model (one signature)
        return z0, s0, z1, s1


def export_onnx(model: KoopmanPredictor, out: Path, dt: float = DT) -> Path:
    """Write the model's one-step map (module docstring) to `out` as ONNX (opset 18); returns `out`."""
    import onnx

    if not model.normalisation.affine:
        raise ValueError(f"a model in {model.normalisation.coordinates} coordinates: the graph carries center and scale alone, not that map")
    step = OneStep(model, dt).double().eval()
    cfg = model.config
    B = 2
    latent = cfg.K + (cfg.n if step.lagged else 0)
    example = (
        torch.zeros(B, cfg.c, cfg.m, dtype=torch.float64),
        torch.zeros(B, latent, dtype=torch.float64),
        torch.zeros(B, cfg.m, dtype=torch.float64),
        torch.zeros(B, cfg.n, dtype=torch.float64),
    )
    batch = torch.export.Dim("batch")
    shapes = {name: {0: batch} for name in INPUTS}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with torch.no_grad():
        program = torch.onnx.export(
            step,
            example,
            input_names=list(INPUTS),
            output_names=list(OUTPUTS),
            dynamic_shapes=shapes,
            opset_version=OPSET,
            dynamo=True,
            verbose=False,
        )
    assert program is not None
    proto = program.model_proto
    norm = model.normalisation
    meta = {
        "ddk.kind": model.kind,
        "ddk.states": json.dumps(list(norm.state_names)),
        "ddk.controls": json.dumps(list(norm.control_names)),
        "ddk.dt": repr(float(dt)),
        "ddk.history": str(cfg.c),
        "ddk.latent": str(latent),
        "ddk.pose": model.step_pose,
        "ddk.canonical_frame": json.dumps(bool(cfg.canonical_frame)),
    }
    if step.lagged:
        meta["ddk.input_lag"] = json.dumps([float(a) for a in step.lag])
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    proto.doc_string = (__doc__ or "").strip()
    onnx.checker.check_model(proto)
    onnx.save_model(proto, str(tmp))  # weights inside the one file (a default DDK is well under 2 GiB)
    tmp.replace(out)
    return out
