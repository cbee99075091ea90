"""The least-squares read-out of the physical state from a Koopman model's whole latent (DDK-MPC's C_ls)."""

from __future__ import annotations

import numpy as np

from ddk.frames import to_vehicle_frame
from ddk.mpc import fit_readout, relative_yaw
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel


def fit_latent_readout(
    model: LatentLinearModel,
    norm: Normalisation,
    segments: list[tuple[np.ndarray, np.ndarray]],
    horizon: int,
    windows: int,
    seed: int,
    ridge: float = 1e-8,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """C_ls, d: the physical state (normalised) read linearly from the whole latent.

    Fitted on latents the controller's own prediction produces: `windows` seeded
    windows of horizon + 1 steps from the training segments, each moved into its
    step-0 vehicle frame (as Alg. 2 does), normalised, encoded at step 0 and
    rolled out with the recorded controls, z_i = A^i z_0 + ...; every (z_i, s_i),
    i = 0 .. horizon, is one least-squares row. (On encoded latents alone the
    fit is degenerate: z = [s; g(s)] holds s exactly, so C = [I 0] would fit.)
    Returns (C, d, report) with the per-output RMSE of both read-outs over the rolled-out windows.
    """
    A, B = np.asarray(model.A, dtype=np.float64), np.asarray(model.B, dtype=np.float64)
    m = norm.m
    long = [(s, u) for s, u in segments if len(s) > horizon]
    if not long:
        raise ValueError(f"no training segment is longer than {horizon} steps; cannot fit the read-out")
    rng = np.random.default_rng(seed)
    sizes = np.array([len(s) - horizon for s, _ in long], dtype=np.float64)
    which = rng.choice(len(long), size=windows, p=sizes / sizes.sum())
    S, U = [], []
    for i in which:
        s, u = long[int(i)]
        k = int(rng.integers(0, len(s) - horizon))
        w = to_vehicle_frame(s[k : k + horizon + 1], s[k, :3])
        w[:, 2] = relative_yaw(s[k : k + horizon + 1, 2], s[k, 2])
        S.append(w)
        U.append(u[k : k + horizon])
    Sn = norm.normalise_state(np.array(S))  # (W, H+1, m)
    Un = norm.normalise_control(np.array(U))  # (W, H, n)
    z = np.asarray(model.encode(Sn[:, :1]), dtype=np.float64)  # (W, K)
    Z = [z]
    for i in range(horizon):
        z = z @ A.T + Un[:, i] @ B.T
        Z.append(z)
    Zs = np.stack(Z, axis=1)  # (W, H+1, K)
    Zf, Yf = Zs.reshape(-1, Zs.shape[-1]), Sn.reshape(-1, m)
    C, d = fit_readout(Zf, Yf, ridge)
    rmse = lambda P: np.sqrt(((P - Yf) ** 2).mean(0))  # noqa: E731
    report = {
        "horizon": horizon,
        "windows": int(windows),
        "rows": int(len(Zf)),
        "rmse_normalised": {
            "paper": dict(zip(norm.state_names, rmse(Zf[:, :m]).round(6).tolist())),
            "least_squares": dict(zip(norm.state_names, rmse(Zf @ C.T + d).round(6).tolist())),
        },
    }
    return C, d, report
