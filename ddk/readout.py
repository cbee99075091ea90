"""The least-squares read-out of the physical state from a Koopman model's whole latent (DDK-MPC's C_ls)."""

from __future__ import annotations

import numpy as np

from ddk.frames import to_vehicle_frame
from ddk.input_lag import lag
from ddk.mpc import fit_readout, relative_yaw
from ddk.normalise import Normalisation
from ddk.predictor import LatentLinearModel


def training_windows(
    norm: Normalisation, segments: list[tuple[np.ndarray, np.ndarray]], horizon: int, windows: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """`windows` seeded windows of horizon + 1 states and horizon controls from the training segments,
    each in its step-0 vehicle frame (as Alg. 2 moves the reference), normalised: (W, H+1, m), (W, H, n).
    The same windows for the read-out and the input-gain refit (same seed)."""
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
    return norm.normalise_state(np.array(S)), norm.normalise_control(np.array(U))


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
    Sn, Un = training_windows(norm, segments, horizon, windows, seed)
    Un = _model_inputs(model, Un)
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


def fit_input_gain(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, d: np.ndarray, z0: np.ndarray, Un: np.ndarray, Sn: np.ndarray, how: str
) -> tuple[np.ndarray, dict]:
    """The input matrix refitted by least squares over rolled-out windows with A, the read-out (C, d) and z_0 held.

    With z_i = A^i z_0 + sum_{j<i} A^(i-1-j) B u_j the multi-step output y_i = C z_i + d is affine
    in B, so y_i - C A^i z_0 - d = C S_i vec(B), S_{i+1} = A S_i + (u_i^T kron I_K) (column-major vec),
    is one linear least-squares problem over every (window, step i = 1 .. H, output) row.
    how "least_squares": all of B (K n unknowns); "column_gains": one factor g_c per control column,
    B' = B diag(g) (the learned input directions kept, only their size refitted).
    z0: (W, K) encoded step-0 latents, Un: (W, H, n), Sn: (W, H+1, m) normalised.
    Returns (B', report) with the output RMSE over the windows under B and B' and the column gains
    (for least_squares: ||B' e_c|| / ||B e_c||).
    """
    A, B, C, d = (np.asarray(x, dtype=np.float64) for x in (A, B, C, d))
    z0, Un, Sn = (np.asarray(x, dtype=np.float64) for x in (z0, Un, Sn))
    (W, H, n), K = Un.shape, A.shape[0]
    # free response and target: what the inputs must explain
    z, free = z0, []
    for _ in range(H):
        z = z @ A.T
        free.append(z)
    target = Sn[:, 1:] - d - np.stack(free, axis=1) @ C.T  # (W, H, m)
    if how == "least_squares":
        S, rows = np.zeros((W, K, K * n)), []
        eye = np.eye(K)
        for i in range(H):
            S = np.einsum("ij,wjp->wip", A, S) + np.einsum("wc,ij->wicj", Un[:, i], eye).reshape(W, K, K * n)
            rows.append(np.einsum("mk,wkp->wmp", C, S))
        Phi = np.stack(rows, axis=1).reshape(-1, K * n)  # (W H m, K n)
        theta = np.linalg.lstsq(Phi, target.reshape(-1), rcond=None)[0]
        B_new = theta.reshape(n, K).T  # column-major vec
    elif how == "column_gains":
        zc, rows = np.zeros((W, n, K)), []
        for i in range(H):
            zc = zc @ A.T + Un[:, i, :, None] * B.T[None]  # column c's forced response, (W, n, K)
            rows.append(zc @ C.T)  # (W, n, m)
        Phi = np.stack(rows, axis=1).transpose(0, 1, 3, 2).reshape(-1, n)  # (W H m, n)
        g = np.linalg.lstsq(Phi, target.reshape(-1), rcond=None)[0]
        B_new = B * g
    else:
        raise ValueError(f"input gain {how!r}: known are 'column_gains' and 'least_squares'")

    def rmse(Bm: np.ndarray) -> list[float]:
        z, err = z0, []
        for i in range(H):
            z = z @ A.T + Un[:, i] @ Bm.T
            err.append(z @ C.T + d - Sn[:, i + 1])
        return np.sqrt((np.stack(err) ** 2).mean(axis=(0, 1))).round(6).tolist()

    gains = np.linalg.norm(B_new, axis=0) / np.maximum(np.linalg.norm(B, axis=0), 1e-300)
    return B_new, {"how": how, "column_gains": gains.round(6).tolist(), "rmse_learned": rmse(B), "rmse_refit": rmse(B_new)}


def refit_input_gain(
    model: LatentLinearModel,
    norm: Normalisation,
    segments: list[tuple[np.ndarray, np.ndarray]],
    horizon: int,
    windows: int,
    seed: int,
    C: np.ndarray,
    d: np.ndarray,
    how: str,
) -> tuple[np.ndarray, dict]:
    """B refitted for DDK-MPC's linear model (fit_input_gain) on the read-out's own training windows.

    Why: the learned B's steering response is 5-10x the car's too small (docs/2026-12-23-mpc-chatter.md);
    the model file is kept, the refit lives in the tracker like C_ls."""
    Sn, Un = training_windows(norm, segments, horizon, windows, seed)
    Un = _model_inputs(model, Un)
    z0 = np.asarray(model.encode(Sn[:, :1]), dtype=np.float64)
    B_new, report = fit_input_gain(np.asarray(model.A), np.asarray(model.B), C, d, z0, Un, Sn, how)
    report["column_gains"] = dict(zip(norm.control_names, report["column_gains"]))
    for k in ("rmse_learned", "rmse_refit"):
        report[k] = dict(zip(norm.state_names, report[k]))
    return B_new, {"horizon": horizon, "windows": int(windows), **report}


def _model_inputs(model: LatentLinearModel, Un: np.ndarray) -> np.ndarray:
    """What the model's B multiplies for recorded commands Un (W, H, n): the lagged commands where the model
    has an actuator lag (`LatentLinearModel.input_lag`, each window settled at its first), else Un."""
    return Un if model.input_lag is None else lag(Un, model.input_lag)
