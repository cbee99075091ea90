"""Physics baseline: oracle recovery of bicycle parameters from data of a known bicycle."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ddk.baselines.physics import BicycleCoefficients, BicycleModel, PhysicsConfig, fit, load
from ddk.channels import DT
from ddk.errors import ModelFileError
from ddk.modelfile import write_config
from ddk.predictor import Predictor
from ddk.registry import load_model

TRUE = dict(m=2000.0, Iz=3600.0, lf=1.3, lr=1.6, Cf=80_000.0, Cr=95_000.0, k_pos=3.0, k_neg=8.0, c_d=4e-4, c_r=0.15, ratio=16.0)


def _truth_rhs(s: np.ndarray, steer: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """An independent writing of the linear-tyre bicycle in physical parameters (forces, masses)."""
    p = TRUE
    psi, vx, vy, r = s[:, 2], s[:, 3], s[:, 4], s[:, 5]
    delta = steer / p["ratio"]
    Fyf = p["Cf"] * (delta - (vy + p["lf"] * r) / vx)
    Fyr = p["Cr"] * (-(vy - p["lr"] * r) / vx)
    Fx = p["m"] * (p["k_pos"] * np.maximum(u2, 0) + p["k_neg"] * np.minimum(u2, 0) - p["c_d"] * vx**2 - p["c_r"])
    return np.stack(
        [
            vx * np.cos(psi) - vy * np.sin(psi),
            vx * np.sin(psi) + vy * np.cos(psi),
            r,
            Fx / p["m"] + vy * r,
            (Fyf + Fyr) / p["m"] - vx * r,
            (p["lf"] * Fyf - p["lr"] * Fyr) / p["Iz"],
        ],
        axis=1,
    )


def _simulate(s0: np.ndarray, controls: np.ndarray, sub: int = 20) -> np.ndarray:
    """Fine RK4 (dt/sub), controls held over each 20 ms step. s0 (B, 6), controls (B, T, 2)."""
    s, h = s0.copy(), DT / sub
    out = [s.copy()]
    for k in range(controls.shape[1]):
        st, u2 = controls[:, k, 0], controls[:, k, 1]
        for _ in range(sub):
            k1 = _truth_rhs(s, st, u2)
            k2 = _truth_rhs(s + h / 2 * k1, st, u2)
            k3 = _truth_rhs(s + h / 2 * k2, st, u2)
            k4 = _truth_rhs(s + h * k3, st, u2)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(s.copy())
    return np.stack(out, axis=1)


def _episodes(n: int = 4, T: int = 2000, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    t = DT * np.arange(T)
    controls = np.empty((n, T, 2))
    for i in range(n):
        f, ph = rng.uniform(0.1, 0.6, 3), rng.uniform(0, 2 * np.pi, 3)
        controls[i, :, 0] = 1.0 * np.sin(2 * np.pi * f[0] * t + ph[0]) + 0.5 * np.sin(2 * np.pi * f[1] * t + ph[1])
        controls[i, :, 1] = 0.12 + 0.3 * np.sin(2 * np.pi * 0.5 * f[2] * t + ph[2])
    s0 = np.zeros((n, 6))
    s0[:, 3] = rng.uniform(12, 20, n)
    states = _simulate(s0, controls[:, :-1])
    assert states[:, :, 3].min() > 3.0 and np.abs(controls[:, :, 0] / TRUE["ratio"]).max() < 0.1
    return [(states[i], controls[i]) for i in range(n)]


@pytest.fixture(scope="module")
def episodes() -> list[tuple[np.ndarray, np.ndarray]]:
    return _episodes()


def _physical_truth() -> dict[str, float]:
    p = TRUE
    return {"cf_m": p["Cf"] / p["m"], "cr_m": p["Cr"] / p["m"], "lfcf_iz": p["lf"] * p["Cf"] / p["Iz"], "lrcr_iz": p["lr"] * p["Cr"] / p["Iz"]}


def test_fit_with_geometry_recovers_physical_groups(episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    got = model.summary["physical_groups"]
    for key, want in _physical_truth().items():
        assert got[key] == pytest.approx(want, rel=0.01), key
    for key in ("k_pos", "k_neg", "c_d", "c_r"):
        assert getattr(model.params, key) == pytest.approx(TRUE[key], rel=0.01), key


def test_free_fit_recovers_identifiable_coefficients(episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"]))
    want = BicycleCoefficients.from_physical(
        **_physical_truth(), lf=TRUE["lf"], lr=TRUE["lr"], k_pos=TRUE["k_pos"], k_neg=TRUE["k_neg"], c_d=TRUE["c_d"], c_r=TRUE["c_r"]
    )
    for key, value in want.as_dict().items():
        assert getattr(model.params, key) == pytest.approx(value, rel=0.01), key


def test_prediction_follows_the_true_system(episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    states, controls = episodes[0]
    starts = np.arange(0, 1500, 300)
    s0 = states[starts]
    # Move each window into its own vehicle frame: pose at the origin.
    s0 = s0.copy()
    s0[:, :3] = 0.0
    u = np.stack([controls[k : k + 200] for k in starts])
    truth = _simulate(s0, u)
    pred = model.predict(s0[:, None], u)
    assert pred.shape == (len(starts), 201, 6)
    assert np.abs(pred[:, :, :2] - truth[:, :, :2]).max() < 0.05  # metres after 4 s
    assert np.abs(pred[:, :, 5] - truth[:, :, 5]).max() < 2e-3


def test_low_speed_is_finite_and_kinematic() -> None:
    p = BicycleCoefficients.from_physical(**_physical_truth(), lf=TRUE["lf"], lr=TRUE["lr"], k_pos=3.0, k_neg=8.0, c_d=4e-4, c_r=0.15)
    from ddk.baselines.physics import BicycleModel

    model = BicycleModel(p, PhysicsConfig(steering_ratio=16.0), vx_ref=10.0)
    s0 = np.array([[[0, 0, 0, 0.0, 0, 0], [0, 0, 0, 0.5, 0.2, -0.3], [0, 0, 0, 2.0, 0, 0]]])[0][:, None]
    steer = 1.6  # delta = 0.1 rad
    u = np.broadcast_to(np.array([steer, 0.1]), (3, 100, 2))
    out = model.predict(s0, u)
    assert np.all(np.isfinite(out))
    assert np.all(np.diff(out[:, :, 3], axis=1) >= -1e-12)  # pulling away, never reversing
    # Slow car: yaw rate is the kinematic bicycle's vx * delta / L (understeer negligible).
    k = 1
    slow = out[1, k, 3] < 1.0
    assert slow
    assert out[1, k, 5] == pytest.approx(out[1, k, 3] * 0.1 / (TRUE["lf"] + TRUE["lr"]), rel=0.02)
    # Braking to a standstill stops, with no sideways creep.
    stop = model.predict(np.array([[[0, 0, 0, 1.5, 0, 0]]]), np.tile([0.0, -1.0], (1, 50, 1)))
    assert stop[0, -1, 3] == 0.0 and np.all(np.abs(np.diff(stop[0, -10:, :2], axis=0)) < 1e-12)


def test_save_load_round_trip_and_bad_files(tmp_path, episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"]))
    assert isinstance(model, Predictor)
    model.save(tmp_path / "phys")
    again = load_model(tmp_path / "phys")
    states, controls = episodes[1]
    s0 = states[None, None, 100]
    np.testing.assert_array_equal(again.predict(s0, controls[None, 100:150]), model.predict(s0, controls[None, 100:150]))
    eig = model.eigenvalues
    assert eig.shape == (6,) and np.all(np.abs(eig) <= 1.0 + 1e-12)
    cfg = json.loads((tmp_path / "phys" / "config.json").read_text())
    del cfg["parameters"]["c_d"]
    write_config(tmp_path / "phys", cfg)
    with pytest.raises(ModelFileError, match="parameters"):
        load(tmp_path / "phys")


def test_too_little_data_is_an_error() -> None:
    with pytest.raises(ValueError, match="fit_min_speed"):
        fit([(np.zeros((30, 6)), np.zeros((30, 2)))], PhysicsConfig(steering_ratio=16.0))


def test_plausibility_of_the_true_car_and_of_a_wrong_steering_ratio(episodes) -> None:
    good = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    plaus = good.summary["plausibility"]
    assert plaus["ok"] and not plaus["warnings"]
    k_true = TRUE["m"] * (TRUE["lr"] / TRUE["Cf"] - TRUE["lf"] / TRUE["Cr"]) / (TRUE["lf"] + TRUE["lr"])
    k = next(c for c in plaus["checks"] if c["name"].startswith("understeer"))
    assert k["value"] == pytest.approx(k_true, rel=0.02)
    # a car whose front stiffness is negative (what a wrong steering ratio fitted in issue 12) is flagged
    bad = BicycleModel(
        BicycleCoefficients.from_physical(-5.0, 40.0, 20.0, 30.0, TRUE["lf"], TRUE["lr"], 3.0, 8.0, 4e-4, 0.1),
        PhysicsConfig(steering_ratio=1.0, lf=TRUE["lf"], lr=TRUE["lr"]),
        vx_ref=15.0,
    )
    from ddk.baselines.plausibility import plausibility

    p = plausibility(bad)
    assert not p["ok"] and any("front cornering stiffness" in w for w in p["warnings"])


def test_to_params_returns_the_physical_car(episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    car = model.params.to_params(TRUE["m"], TRUE["lf"], TRUE["lr"], TRUE["ratio"])
    assert car.cf == pytest.approx(TRUE["Cf"], rel=0.02) and car.cr == pytest.approx(TRUE["Cr"], rel=0.02)
    assert car.iz == pytest.approx(TRUE["Iz"], rel=0.03)
    assert car.a_throttle == pytest.approx(TRUE["k_pos"], rel=0.02) and car.mu is None


def test_the_plant_steps_as_the_model_predicts(episodes) -> None:
    from ddk.baselines.physics import BicyclePlant

    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    states, controls = episodes[0]
    pred = model.predict(states[None, :1], controls[None, :200])[0]
    plant = BicyclePlant(model)
    s = [plant.reset(*states[0])]
    for k in range(200):
        s.append(plant.step(controls[k, 0], controls[k, 1], DT))
    np.testing.assert_allclose(np.array(s), pred, atol=1e-9)


def test_no_steering_ratio_is_an_error_not_a_default(episodes) -> None:
    with pytest.raises(ValueError, match="steering ratio is unknown"):
        fit(episodes, PhysicsConfig())
