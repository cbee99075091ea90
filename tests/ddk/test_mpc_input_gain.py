"""ddk.readout.fit_input_gain against a synthetic linear latent system whose B is known (the oracle)."""

from __future__ import annotations

import numpy as np
import pytest

from ddk.readout import fit_input_gain

K, M, N_U, H, W = 5, 3, 2, 12, 60


def _system(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(K, K)))[0]
    A = Q @ np.diag(rng.uniform(0.6, 0.98, K)) @ Q.T  # stable, like a trained A
    return A, rng.normal(size=(K, N_U)), rng.normal(size=(M, K)), rng.normal(size=M)


def _windows(A: np.ndarray, B: np.ndarray, C: np.ndarray, d: np.ndarray, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free windows of the true system: z0 (W, K), u (W, H, n), y_i = C z_i + d (W, H+1, m), written out step by step."""
    rng = np.random.default_rng(seed)
    z0, U = rng.normal(size=(W, K)), rng.normal(size=(W, H, N_U))
    Y = np.zeros((W, H + 1, M))
    for w in range(W):
        z = z0[w]
        Y[w, 0] = C @ z + d
        for i in range(H):
            z = A @ z + B @ U[w, i]
            Y[w, i + 1] = C @ z + d
    return z0, U, Y


def test_least_squares_recovers_the_true_B_from_any_start() -> None:
    A, B, C, d = _system()
    z0, U, Y = _windows(A, B, C, d)
    start = np.random.default_rng(5).normal(size=B.shape)  # a wrong B: the refit must not depend on it
    B_fit, report = fit_input_gain(A, start, C, d, z0, U, Y, "least_squares")
    np.testing.assert_allclose(B_fit, B, rtol=1e-8, atol=1e-10)
    assert max(report["rmse_refit"]) < 1e-9


def test_column_gains_restore_a_steering_column_scaled_down_by_five() -> None:
    A, B, C, d = _system(2)
    z0, U, Y = _windows(A, B, C, d, seed=3)
    small = B.copy()
    small[:, 0] /= 5.0  # the learned model's too-small steering authority
    B_fit, report = fit_input_gain(A, small, C, d, z0, U, Y, "column_gains")
    np.testing.assert_allclose(report["column_gains"], [5.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(B_fit, B, rtol=1e-8, atol=1e-10)
    assert max(report["rmse_learned"]) > 1e-2 > 1e-9 > max(report["rmse_refit"])


def test_the_true_B_is_a_fixed_point() -> None:
    A, B, C, d = _system(4)
    z0, U, Y = _windows(A, B, C, d, seed=6)
    for how in ("column_gains", "least_squares"):
        B_fit, _ = fit_input_gain(A, B, C, d, z0, U, Y, how)
        np.testing.assert_allclose(B_fit, B, rtol=1e-8, atol=1e-10)


def test_unknown_refit_is_refused() -> None:
    A, B, C, d = _system()
    z0, U, Y = _windows(A, B, C, d)
    with pytest.raises(ValueError, match="input gain 'ridge'"):
        fit_input_gain(A, B, C, d, z0, U, Y, "ridge")
