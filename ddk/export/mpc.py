"""DDK-MPC's fixed QP and everything around it in one file, for a controller outside Python.

What is exported is one `ddk.mpc.DdkTracker` with a constant read-out (output paper, or
least_squares with the pose read from the latent): an LTI latent model, so the condensed QP's
Hessian and constraint matrix are fixed and each step changes only q and the bounds. The track
stage's default DDK-MPC (output least_squares, pose kinematic: ddk.mpc_linearised.KinematicTracker)
re-linearises its pose outputs along a nominal plan every step, so its Hessian is new each step
and no fixed QP reproduces its moves; `export_mpc` refuses it (and the linearised output, the
error profile) rather than write a QP that is not the controller's.

File format (docs/contracts.md, "DDK-MPC export"): little-endian, the magic b"DDKMPC1\\0", a
uint32 count, then per array a 32-byte NUL-padded ASCII name, a uint32 ndim (0-2), ndim uint32
dimensions and the float64 values, row-major. Integers are stored as float64 scalars. `ARRAYS`
names every array and its meaning; ddk/export/c/mpc_step.c reads the file and runs one step.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
from torch import nn

from ddk.mlp import mlp_layers
from ddk.model import KoopmanPredictor
from ddk.mpc import DdkTracker
from ddk.mpc_linearised import KinematicTracker, LinearisedTracker
from ddk.mpc_solver import _Daqp

MAGIC = b"DDKMPC1\0"
NAME_BYTES = 32
ACTIVATION_CODES = {nn.ELU: 1, nn.ReLU: 2, nn.Tanh: 3}  # what mpc_step.c implements; 0 = none (a linear layer)

ARRAYS = {
    "K": "latent size",
    "m": "states (x, y, yaw, vx, vy, yaw_rate)",
    "n": "controls",
    "n_p": "prediction horizon [steps]",
    "n_c": "control horizon [steps]",
    "concat_state": "1: z = [s_n; encoder(s_n)], 0: z = encoder(s_n)",
    "anchor": "1: offset-free anchor (r_n -= s_n - (C z0 + d))",
    "iter_limit": "DAQP iteration limit",
    "layers": "encoder layers L (0: no encoder)",
    "act": "(L,) activation after each layer: 0 none, 1 elu (alpha 1), 2 relu, 3 tanh",
    "enc_W<i>, enc_b<i>": "encoder layer i: h = act(W h + b), on the normalised state",
    "state_center, state_scale": "(m,) normalised = (value - center) / scale",
    "control_center, control_scale": "(n,)",
    "u_min_n, u_max_n": "(n,) control bounds, normalised (the fallback's clip)",
    "u_phys_min, u_phys_max": "(n,) actuator range, physical (the final clip)",
    "H": "(nv, nv) the QP's Hessian, nv = N_c n + 1 (x = [dU; eps])",
    "A": "(N_c n * 3, nv) general constraint rows (DAQP: after the nv simple bounds)",
    "blower, bupper": "(nv + rows,) DAQP bounds at u_prev = 0: simple bounds, then the rows",
    "q_phi": "(N_c n, K + n) q[:N_c n] = q_phi [z0; u_prev_n] - q_ref (r_n - offset)",
    "q_ref": "(N_c n, N_p m)",
    "offset": "(N_p, m) the read-out's constant d per step",
    "C, d": "(m, K), (m,) the read-out y = C z + d (anchor)",
}


def fixed_qp(tracker: DdkTracker, model: KoopmanPredictor) -> dict[str, np.ndarray]:
    """The arrays of `ARRAYS` for one tracker built on `model` (refused where its QP is not fixed)."""
    if isinstance(tracker, (KinematicTracker, LinearisedTracker)):
        raise ValueError(
            f"{type(tracker).__name__} re-linearises its outputs every step: its QP is not fixed (export output paper, or least_squares with pose latent)"
        )
    if tracker.lag is not None:
        raise ValueError("the model's inputs are lagged commands (model.input_lag_s): the C step does not carry the lag's state")
    if tracker.error_profile is not None:
        raise ValueError("an error profile makes the reference depend on past states and rollouts: export with track.error_profile 0")
    if model.history != 1:
        raise ValueError(f"DDK-MPC encodes the current state alone (c = 1); the model has c = {model.history}")
    backend = tracker.solver.backend
    if not isinstance(backend, _Daqp):
        raise ValueError("the exported QP is solved by DAQP: build the tracker with mpc.solver daqp")
    pb, qp, norm = tracker.solver.problem, tracker.solver.qp, tracker.norm
    if not norm.affine:
        raise ValueError(f"DDK-MPC in {norm.coordinates} coordinates: the C step normalises by center and scale alone, not that map")
    lo, hi = backend._bounds(qp.l0, qp.u0)
    out: dict[str, np.ndarray] = {
        "K": np.array(pb.K),
        "m": np.array(pb.m),
        "n": np.array(pb.n),
        "n_p": np.array(pb.n_p),
        "n_c": np.array(pb.n_c),
        "concat_state": np.array(int(model.concat_state)),
        "anchor": np.array(int(tracker.anchor)),
        "iter_limit": np.array(pb.config.max_iter),
        "state_center": norm.state_center,
        "state_scale": norm.state_scale,
        "control_center": norm.control_center,
        "control_scale": norm.control_scale,
        "u_min_n": pb.u_min,
        "u_max_n": pb.u_max,
        "u_phys_min": tracker.u_phys_min,
        "u_phys_max": tracker.u_phys_max,
        "H": backend.H,
        "A": backend.A,
        "blower": lo,
        "bupper": hi,
        "q_phi": qp.q_phi,
        "q_ref": qp.q_ref,
        "offset": pb.offset,
        "C": tracker.model.output[0],
        "d": tracker.model.output[1],
    }
    layers = mlp_layers(model.net.encoder) if model.net.encoder is not None else []
    acts = []
    for i, (W, b, act) in enumerate(layers):
        code = 0 if act is None else next((v for k, v in ACTIVATION_CODES.items() if type(act) is k), None)
        if code is None or (isinstance(act, nn.ELU) and act.alpha != 1.0):
            raise ValueError(f"encoder activation {act!r}: the C step implements {sorted(k.__name__ for k in ACTIVATION_CODES)}")
        acts.append(code)
        out[f"enc_W{i}"], out[f"enc_b{i}"] = W, b
    out["layers"], out["act"] = np.array(len(layers)), np.array(acts, dtype=np.float64)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def write_mpc(arrays: dict[str, np.ndarray], out: Path) -> Path:
    """Write arrays in the file format of the module docstring (atomically); returns `out`."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    parts = [MAGIC, struct.pack("<I", len(arrays))]
    for name, value in arrays.items():
        a = np.asarray(value, dtype="<f8")  # not ascontiguousarray: it makes a scalar 1-D; tobytes is row-major anyway
        if a.ndim > 2 or len(name.encode("ascii")) >= NAME_BYTES:
            raise ValueError(f"array {name!r}: at most 2 dimensions and {NAME_BYTES - 1} name bytes")
        parts += [name.encode("ascii").ljust(NAME_BYTES, b"\0"), struct.pack(f"<I{a.ndim}I", a.ndim, *a.shape), a.tobytes()]
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_bytes(b"".join(parts))
    tmp.replace(out)
    return out


def read_mpc(path: Path) -> dict[str, np.ndarray]:
    """The arrays of a file `write_mpc` wrote; ValueError naming the file where it is not one."""
    data = Path(path).read_bytes()
    if data[:8] != MAGIC:
        raise ValueError(f"{path}: not a DDK-MPC export (magic {data[:8]!r})")
    (count,), pos, out = struct.unpack_from("<I", data, 8), 12, {}
    try:
        for _ in range(count):
            name = data[pos : pos + NAME_BYTES].rstrip(b"\0").decode("ascii")
            (ndim,) = struct.unpack_from("<I", data, pos + NAME_BYTES)
            shape = struct.unpack_from(f"<{ndim}I", data, pos + NAME_BYTES + 4)
            pos += NAME_BYTES + 4 + 4 * ndim
            size = int(np.prod(shape)) if ndim else 1
            out[name] = np.frombuffer(data, "<f8", size, pos).reshape(tuple(shape)).copy()
            pos += 8 * size
    except (struct.error, ValueError) as exc:
        raise ValueError(f"{path}: truncated DDK-MPC export ({exc})") from None
    if pos != len(data):
        raise ValueError(f"{path}: {len(data) - pos} bytes after the last array")
    return out


def export_mpc(tracker: DdkTracker, model: KoopmanPredictor, out: Path) -> Path:
    """`fixed_qp` of the tracker written to `out` (`write_mpc`)."""
    return write_mpc(fixed_qp(tracker, model), out)
