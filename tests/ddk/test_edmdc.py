"""EDMDc: pykoop's fit against plain least squares, and oracle recovery of exactly linear systems."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ddk.baselines.edmdc import Dictionary, EdmdcConfig, fit, load, make_lifting
from ddk.channels import STATE
from ddk.errors import ModelFileError
from ddk.modelfile import write_config
from ddk.normalise import Normalisation
from ddk.predictor import Predictor
from ddk.registry import load_model

CONTROL = ("steer", "pedal")


def _identity_norm() -> Normalisation:
    return Normalisation(STATE, CONTROL, np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))


def _shifted_norm() -> Normalisation:
    return Normalisation(
        STATE, CONTROL, np.array([0, 0, 0, 15.0, 0.1, -0.05]), np.array([20, 3, 0.3, 5, 0.4, 0.2]), np.array([0.1, -0.2]), np.array([2.0, 0.8])
    )


def _stable_system(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    A = Q @ np.diag(rng.uniform(0.6, 0.99, 6)) @ Q.T + 0.05 * rng.normal(size=(6, 6))
    A *= 0.98 / max(1.0, np.abs(np.linalg.eigvals(A)).max())
    return A, rng.normal(size=(6, 2))


def _simulate(step, W: int = 40, L: int = 30, seed: int = 1, scale: float = 1.0, u_scale: float = 1.0):
    rng = np.random.default_rng(seed)
    s = np.empty((W, L + 1, 6))
    u = u_scale * rng.normal(size=(W, L, 2))
    s[:, 0] = scale * rng.normal(size=(W, 6))
    for k in range(L):
        s[:, k + 1] = step(s[:, k], u[:, k])
    return s, u


def test_linear_oracle_recovers_A_and_B() -> None:
    A, B = _stable_system()
    s, u = _simulate(lambda x, v: x @ A.T + v @ B.T)
    model = fit(s, u, _identity_norm(), EdmdcConfig(lift="state", constant=False, alpha=0.0))
    np.testing.assert_allclose(model.A, A, atol=1e-8)
    np.testing.assert_allclose(model.B, B, atol=1e-8)
    np.testing.assert_allclose(np.sort_complex(model.eigenvalues), np.sort_complex(np.linalg.eigvals(A)), atol=1e-8)
    # Multi-step rollout equals the exact linear simulation.
    s_test, u_test = _simulate(lambda x, v: x @ A.T + v @ B.T, W=5, L=100, seed=9)
    pred = model.predict(s_test[:, :1], u_test)
    np.testing.assert_allclose(pred, s_test, atol=1e-7)


def test_linear_oracle_through_a_normalisation() -> None:
    # A physical linear system is affine in normalised units: the constant lift absorbs the offset.
    A, B = _stable_system(3)
    nz = _shifted_norm()
    s, u = _simulate(lambda x, v: x @ A.T + v @ B.T, seed=4, scale=3.0)
    model = fit(s, u, nz, EdmdcConfig(lift="state", constant=True, alpha=0.0))
    s_test, u_test = _simulate(lambda x, v: x @ A.T + v @ B.T, W=4, L=60, seed=5, scale=3.0)
    np.testing.assert_allclose(model.predict(s_test[:, :1], u_test), s_test, atol=1e-6)


def test_polynomial_oracle_recovers_state_rows() -> None:
    # x' = A x + C phi2(x) + B u: the state rows lie in the span of the degree-2 dictionary.
    A, B = _stable_system(5)
    dic = Dictionary("polynomial", 6, _powers_order2(), np.zeros((0, 6)), "gaussian", 1.0, False)
    C = 0.02 * np.random.default_rng(6).normal(size=(6, len(dic.powers)))

    def step(x, v):
        return x @ A.T + dic(x)[:, 6:] @ C.T + v @ B.T

    s, u = _simulate(step, W=60, L=10, seed=7, scale=0.5, u_scale=0.2)
    assert np.all(np.isfinite(s)) and np.abs(s).max() < 5
    model = fit(s, u, _identity_norm(), EdmdcConfig(lift="polynomial", order=2, constant=False, alpha=0.0))
    np.testing.assert_array_equal(model.dictionary.powers, dic.powers)
    np.testing.assert_allclose(model.A[:6], np.hstack([A, C]), atol=1e-8)
    np.testing.assert_allclose(model.B[:6], B, atol=1e-8)


def _powers_order2() -> np.ndarray:
    rows = [np.eye(6)[i] + np.eye(6)[j] for i in range(6) for j in range(i, 6)]
    return np.array(rows)


@pytest.mark.parametrize("lift", ["polynomial", "rbf"])
def test_pykoop_matches_plain_ridge_least_squares(lift: str) -> None:
    rng = np.random.default_rng(2)
    s, u = _simulate(lambda x, v: np.tanh(x @ _stable_system(8)[0].T) + 0.1 * v @ rng.normal(size=(2, 6)), W=30, L=25, seed=3)
    nz = _shifted_norm()
    cfg = EdmdcConfig(lift=lift, order=2, n_centers=8, shape=0.7, constant=True, alpha=0.5)
    model = fit(s, u, nz, cfg)
    s_n, u_n = nz.normalise_state(s), nz.normalise_control(u)
    # Our numpy dictionary equals pykoop's transform on the same data.
    flat = np.concatenate([s_n[:, :-1], u_n], axis=2).reshape(-1, 8)
    lifted = make_lifting(cfg).fit(flat, n_inputs=2).transform(flat)[:, : model.dictionary.size]
    np.testing.assert_allclose(model.dictionary(s_n[:, :-1].reshape(-1, 6)), lifted, atol=1e-12)
    # Plain ridge least squares on the same lifted pairs.
    Psi = np.concatenate([model.dictionary(s_n[:, :-1]).reshape(-1, model.dictionary.size), u_n.reshape(-1, 2)], 1)
    Theta = model.dictionary(s_n[:, 1:]).reshape(-1, model.dictionary.size)
    p = Psi.shape[1]
    coef, *_ = np.linalg.lstsq(np.vstack([Psi, np.sqrt(cfg.alpha) * np.eye(p)]), np.vstack([Theta, np.zeros((p, Theta.shape[1]))]), rcond=None)
    np.testing.assert_allclose(np.hstack([model.A, model.B]), coef.T, atol=1e-8)


def test_save_load_round_trip_and_tampering(tmp_path) -> None:
    A, B = _stable_system()
    s, u = _simulate(lambda x, v: np.tanh(x @ A.T) + v @ B.T)
    model = fit(s, u, _shifted_norm(), EdmdcConfig(lift="rbf", n_centers=5))
    assert isinstance(model, Predictor) and model.history == 1
    model.save(tmp_path / "m")
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    assert cfg["kind"] == "edmdc" and len(cfg["eigenvalues"]["modulus"]) == model.dictionary.size
    again = load_model(tmp_path / "m")
    np.testing.assert_array_equal(again.predict(s[:3, :1], u[:3]), model.predict(s[:3, :1], u[:3]))
    cfg["dictionary_size"] += 1
    write_config(tmp_path / "m", cfg)
    with pytest.raises(ModelFileError, match="dictionary_size"):
        load(tmp_path / "m")
    cfg["dictionary_size"] -= 1
    cfg["n_centers"] += 1
    cfg["dictionary_size"] += 1
    write_config(tmp_path / "m", cfg)
    with pytest.raises(ModelFileError, match="shape"):
        load(tmp_path / "m")
    (tmp_path / "m" / "weights.safetensors").write_bytes(b"not a tensor file")
    with pytest.raises(ModelFileError, match="safetensors"):
        load(tmp_path / "m")


def test_bad_config_and_shapes() -> None:
    with pytest.raises(ValueError, match="lift"):
        EdmdcConfig(lift="fourier")
    with pytest.raises(ValueError, match="need states"):
        fit(np.zeros((3, 5, 6)), np.zeros((3, 5, 2)), _identity_norm(), EdmdcConfig())
