"""The actuators' lag (ddk.input_lag) in the Koopman model and in DDK-MPC.

Oracles: the lag's defining recursion written out step by step here, w_k = a w_{k-1} + (1 - a) u_k from
w_{-1} = u_0 (or the applied command, in closed loop), a = exp(-dt / tau); the latent recursion z' = A z +
B w driven by it; and the same network without a lag fed those w.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from ddk.errors import ConfigError
from ddk.export.mpc import fixed_qp
from ddk.input_lag import LagState, augment, coefficients, lag
from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig, variant_config
from ddk.mpc import DdkTracker, LatentModel, MpcConfig, MpcConfigError, in_current_frame
from ddk.registry import load_model
from tests.ddk.test_model import NORM, SMALL, _inputs

DT = 0.02


def _recursion(u: np.ndarray, a: np.ndarray, w_prev: np.ndarray | None = None) -> np.ndarray:
    """w (H, n) of u (H, n), step by step, from w_{-1} = w_prev (default u_0)."""
    w, out = (u[0] if w_prev is None else w_prev).astype(np.float64), []
    for k in range(len(u)):
        w = a * w + (1 - a) * u[k]
        out.append(w)
    return np.array(out)


def test_the_coefficients_are_exp_of_minus_dt_over_tau_and_zero_without_a_lag() -> None:
    np.testing.assert_allclose(coefficients([0.06, 0.0, 0.1], DT), [np.exp(-DT / 0.06), 0.0, np.exp(-DT / 0.1)], rtol=1e-15)
    with pytest.raises(ValueError, match="finite and >= 0"):
        coefficients([-0.01, 0.0])


def test_lag_is_the_first_order_recursion_settled_at_the_first_command() -> None:
    rng = np.random.default_rng(0)
    u = rng.normal(size=(4, 37, 3))
    a = np.array([np.exp(-DT / 0.06), 0.0, np.exp(-DT / 0.1)])
    w = lag(u, a)
    for b in range(4):
        np.testing.assert_allclose(w[b], _recursion(u[b], a), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(w[..., 1], u[..., 1])  # a = 0: the command itself
    np.testing.assert_allclose(w[:, 0], u[:, 0], rtol=1e-15)  # settled: w_0 = u_0
    # unit gain at rest, so physical and normalised controls lag alike
    np.testing.assert_allclose(lag(0.3 + 2.5 * u, a), 0.3 + 2.5 * w, rtol=1e-12, atol=1e-12)


def test_the_augmented_model_is_the_latent_recursion_driven_by_the_lagged_commands() -> None:
    rng = np.random.default_rng(1)
    K, n, H = 5, 2, 20
    A, B = 0.3 * rng.normal(size=(K, K)), rng.normal(size=(K, n))
    a = np.array([np.exp(-DT / 0.06), 0.0])
    A2, B2, L = augment(A, B, a)
    assert A2.shape == (K + 1, K + 1) and B2.shape == (K + 1, n) and L.tolist() == [0]
    z0, w_prev, u = rng.normal(size=K), rng.normal(size=n), rng.normal(size=(H, n))
    x = np.concatenate([z0, w_prev[L]])
    z, w = z0, _recursion(u, a, w_prev)
    for k in range(H):
        x = A2 @ x + B2 @ u[k]
        z = A @ z + B @ w[k]
        np.testing.assert_allclose(x[:K], z, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(x[K:], w[k, L], rtol=1e-12)


def test_a_lagged_model_predicts_as_the_same_network_fed_the_lagged_commands(tmp_path: Path) -> None:
    cfg = dataclasses.replace(SMALL, input_lag_s=(0.06, 0.1))
    torch.manual_seed(0)
    lagged = KoopmanPredictor(KoopmanNet(cfg, "ddk"), NORM, {"note": "untrained"})
    plain = KoopmanPredictor(KoopmanNet(SMALL, "ddk"), NORM, {})
    plain.net.load_state_dict(lagged.net.state_dict())  # the same weights: no tensor of the lag's own
    states, controls = _inputs(SMALL, B=3, H=40)
    a = coefficients([0.06, 0.1])
    assert lagged.input_lag is not None
    np.testing.assert_allclose(lagged.input_lag, a)
    fed = np.stack([_recursion(c, a) for c in controls])
    np.testing.assert_allclose(lagged.predict(states, controls), plain.predict(states, fed), rtol=1e-9, atol=1e-9)
    assert not np.allclose(lagged.predict(states, controls), plain.predict(states, controls), atol=1e-6)
    np.testing.assert_allclose(lagged.predict_subsystem(states, controls), plain.predict_subsystem(states, fed), rtol=1e-9, atol=1e-9)
    # the training forward lags its controls too (float32 batches, as training feeds them)
    sn = torch.as_tensor(NORM.normalise_state(np.concatenate([states, states[:, -1:].repeat(40, axis=1)], axis=1)), dtype=torch.float32)
    un = NORM.normalise_control(controls)
    out_l = lagged.net.float()(sn, torch.as_tensor(un, dtype=torch.float32))
    out_p = plain.net.float()(sn, torch.as_tensor(np.stack([_recursion(c, a) for c in un]), dtype=torch.float32))
    torch.testing.assert_close(out_l["s_pred"], out_p["s_pred"], rtol=1e-5, atol=1e-5)
    # the file keeps it; a file from before has none
    lagged.net.double()
    lagged.save(tmp_path / "m")
    assert json.loads((tmp_path / "m" / "config.json").read_text())["model"]["input_lag_s"] == [0.06, 0.1]
    back = load_model(tmp_path / "m")
    assert isinstance(back, KoopmanPredictor)
    np.testing.assert_array_equal(back.predict(states, controls), lagged.predict(states, controls))
    plain.save(tmp_path / "p")
    assert load_model(tmp_path / "p").input_lag is None  # type: ignore[attr-defined]


def test_the_setting_needs_one_time_constant_per_control_and_the_comparison_variants_drop_it() -> None:
    with pytest.raises(ConfigError, match="model.input_lag_s: one time constant per control"):
        ModelConfig(n=2, input_lag_s=(0.06,))
    cfg = dataclasses.replace(SMALL, input_lag_s=(0.06, 0.1))
    assert variant_config(cfg, "ddk").input_lag_s == (0.06, 0.1)
    assert all(variant_config(cfg, k).input_lag_s == () for k in ("ddk_paper", "wddk", "deepedmd", "lran"))
    assert KoopmanNet(dataclasses.replace(SMALL, input_lag_s=(0.0, 0.0)), "ddk").input_lag is None  # all zero: no lag


def _tracker_model(seed: int = 2) -> tuple[LatentModel, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    K, m = 8, 6
    A = np.eye(K) + 0.02 * rng.normal(size=(K, K))
    B = 0.05 * rng.normal(size=(K, 2))
    E = rng.normal(size=(K - m, m))
    model = LatentModel(A=A, B=B, m=m, encode=lambda s: np.concatenate([s, E @ s]))
    return model, A, B


def test_ddk_mpc_plans_on_the_lag_carried_from_the_commands_it_applied() -> None:
    model, A, B = _tracker_model()
    a = coefficients([0.06, 0.1])
    cfg = MpcConfig(n_p=15, n_c=15, solver="daqp")
    tr = DdkTracker(model, NORM, cfg, input_lag=a)
    rng = np.random.default_rng(3)
    applied = NORM.denormalise_control(rng.uniform(-0.5, 0.5, (4, 2)))  # commands sent before, oldest first
    state = np.array([0.0, 0.0, 0.1, 9.0, 0.1, 0.02])
    ref = np.column_stack([np.arange(1, 16) * 0.2, np.zeros(15), np.zeros(15), np.full(15, 10.0), np.zeros(15), np.zeros(15)])
    for u_prev in applied:
        _, plan = tr.step(state, ref, u_prev)
    # the lag's state after those commands, the first taken as settled, and the planned commands through it
    un = NORM.normalise_control(applied)
    w_prev = _recursion(un, a)[-1]
    w = _recursion(plan.u, a, w_prev)
    s_v, _ = in_current_frame(state, ref)
    assert model.encode is not None
    z = model.encode(NORM.normalise_state(s_v))
    ys = []
    for k in range(cfg.n_p):
        z = A @ z + B @ w[min(k, cfg.n_c - 1)]
        ys.append(z[:6])
    np.testing.assert_allclose(plan.y, np.array(ys), rtol=1e-8, atol=1e-9)


def test_a_lag_with_an_error_profile_is_refused() -> None:
    model, _, _ = _tracker_model()
    with pytest.raises(MpcConfigError, match="error_profile 0 with an input lag"):
        DdkTracker(model, NORM, MpcConfig(n_p=10, n_c=10), error_profile=0.5, input_lag=coefficients([0.06, 0.0]))


def test_the_c_mpc_export_refuses_a_lagged_tracker_rather_than_drop_its_lag() -> None:
    torch.manual_seed(0)
    pr = KoopmanPredictor(KoopmanNet(dataclasses.replace(SMALL, c=1, input_lag_s=(0.06, 0.0)), "ddk"), NORM, {})
    model, _, _ = _tracker_model()
    tracker = DdkTracker(model, NORM, MpcConfig(n_p=10, n_c=10, solver="daqp"), input_lag=pr.input_lag)
    with pytest.raises(ValueError, match="lagged commands"):
        fixed_qp(tracker, pr)  # (the ONNX graph and the FMU carry the lag: tests/ddk/export/, tests/ddk/test_export_fmu.py)


def test_the_lag_state_starts_settled_and_follows_the_commands() -> None:
    a = coefficients([0.06, 0.0, 0.1])
    st = LagState(a)
    u = np.random.default_rng(4).normal(size=(6, 3))
    for row in u:
        st.apply(row)
    assert st.w is not None
    np.testing.assert_allclose(st.w, _recursion(u, a)[-1][[0, 2]], rtol=1e-12)
