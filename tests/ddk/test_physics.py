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


def _unconstrained_groups(episodes, lf: float, lr: float) -> np.ndarray:
    """The 4-group fit as plain least squares, written out here (the oracle the bounded fit is held to)."""
    X_lat, X_yaw, y_lat, y_yaw = [], [], [], []
    for s, u in episodes:
        mid, diff = (s[1:] + s[:-1]) / 2, np.diff(s, axis=0) / DT
        keep = mid[:, 3] > 3.0
        vx, vy, r, delta = mid[keep, 3], mid[keep, 4], mid[keep, 5], u[:-1][keep, 0] / TRUE["ratio"]
        af, ar = delta - (vy + lf * r) / vx, -(vy - lr * r) / vx
        X_lat.append(np.stack([af, ar], 1))
        X_yaw.append(np.stack([af, -ar], 1))
        y_lat.append(diff[keep, 4] + vx * r)
        y_yaw.append(diff[keep, 5])
    lat = np.linalg.lstsq(np.concatenate(X_lat), np.concatenate(y_lat), rcond=None)[0]
    yaw = np.linalg.lstsq(np.concatenate(X_yaw), np.concatenate(y_yaw), rcond=None)[0]
    return np.concatenate([lat, yaw])


def test_a_valid_unconstrained_fit_is_the_answer_unchanged(episodes) -> None:
    model = fit(episodes, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"], refine=False))
    want = _unconstrained_groups(episodes, TRUE["lf"], TRUE["lr"])
    assert np.all(want > 0)
    got = [model.summary["physical_groups"][k] for k in ("cf_m", "cr_m", "lfcf_iz", "lrcr_iz")]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    assert model.summary["identification"] == {"identified": True, "at_bound": [], "why": ""}


def _poorly_excited() -> list[tuple[np.ndarray, np.ndarray]]:
    """10 s of nearly straight driving (steer 2 % of the fixture's) measured with noise: the lateral groups are noise."""
    rng = np.random.default_rng(0)
    return [(s + rng.normal(0, 1, s.shape) * np.array([0, 0, 0, 0.01, 0.01, 0.002]), u * np.array([0.02, 1.0])) for s, u in _episodes(n=1, T=500)]


@pytest.mark.parametrize("refine", [False, True])
def test_too_little_excitation_gives_a_car_or_says_it_cannot(refine: bool) -> None:
    # Plain least squares (issue 19: Cr/m = -75.6) gives negative stiffness groups on these data; the bounded
    # fit keeps every group >= 0, and says the car is not identified, naming the groups on their bound.
    eps = _poorly_excited()
    assert _unconstrained_groups(eps, TRUE["lf"], TRUE["lr"]).min() < 0
    model = fit(eps, PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"], refine=refine))
    groups = model.params.groups()
    assert min(groups.values()) >= 0
    ident = model.summary["identification"]
    assert ident["identified"] is False and set(ident["at_bound"]) <= set(groups) and ident["at_bound"]
    assert "do not identify" in ident["why"] and "lf, lr" in ident["why"]
    assert all(groups[g] <= 1e-6 * max(groups.values()) for g in ident["at_bound"] if not refine)


def test_the_free_form_is_bounded_too() -> None:
    # The free fit's groups stay >= 0 and b_r <= 0 whatever the data, and the verdict follows the bound.
    model = fit(_poorly_excited(), PhysicsConfig(steering_ratio=TRUE["ratio"]))
    g = model.params.groups()
    assert min(g.values()) >= 0 and model.params.b_r <= 0
    at_bound = [k for k, v in g.items() if v <= 1e-9 * max(g.values())]
    assert model.summary["identification"]["identified"] is (not at_bound)


def _as_a_real_car_logs_them(episodes, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """The known bicycle's states as a production car logs them (issue 26, pipeline/synth/sensor_errors.py, written
    out independently here): vy from an estimator (first-order lag 0.15 s, gain 0.95, bias 0.02 m/s, noise 0.045
    m/s), a yaw-rate bias of 3 mrad/s, a 1 % wheel-speed scale, and the INS's white noise on vx and r."""
    rng = np.random.default_rng(seed)
    a = np.exp(-DT / 0.15)
    out = []
    for s, u in episodes:
        m = s.copy()
        vy = np.empty(len(s))
        vy[0] = s[0, 4]
        for k in range(1, len(s)):
            vy[k] = a * vy[k - 1] + (1 - a) * s[k, 4]  # the estimator's lag, settled at the start
        m[:, 4] = 0.95 * vy + 0.02 + rng.normal(0, 0.045, len(s))
        m[:, 5] = s[:, 5] + 0.003 + rng.normal(0, 0.002, len(s))
        m[:, 3] = 1.01 * s[:, 3] + rng.normal(0, 0.02, len(s))
        out.append((m, u))
    return out


def test_the_fit_is_the_car_when_the_sensors_disagree(episodes) -> None:
    # Issue 26: on the production recording's sensor errors the one-step refinement in four free groups gave
    # Cf/m = 0 (understeer gradient 9.5e8). The refined fit in one yaw inertia stays this car: its cornering
    # stiffnesses and yaw inertia within 15 % of the truth, plausible, identified.
    model = fit(_as_a_real_car_logs_them(episodes), PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"]))
    car = model.params.to_params(TRUE["m"], TRUE["lf"], TRUE["lr"], TRUE["ratio"])
    assert car.cf == pytest.approx(TRUE["Cf"], rel=0.15) and car.cr == pytest.approx(TRUE["Cr"], rel=0.15)
    assert car.iz == pytest.approx(TRUE["Iz"], rel=0.15)
    assert model.summary["plausibility"]["ok"] and model.summary["identification"]["identified"]
    ratio = next(c for c in model.summary["plausibility"]["checks"] if c["name"].startswith("yaw inertia"))
    assert ratio["value"] == pytest.approx(1.0, abs=1e-9)  # one Iz by construction
    assert model.summary["refinement"]["used"] and model.summary["refinement"]["one_yaw_inertia"]


def test_the_refinement_reads_the_lag_of_a_lagged_vy_and_none_where_there_is_none(episodes) -> None:
    cfg = PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"])
    clean = fit(episodes, cfg).summary["refinement"]["vy_lag_s"]
    lagged = fit(_as_a_real_car_logs_them(episodes), cfg).summary["refinement"]["vy_lag_s"]
    assert clean < 0.005 and 0.03 < lagged <= 0.15  # the estimator's is 0.15 s; the fit reads it short (see _refine)


def test_a_linear_fit_whose_car_diverges_is_kept_not_refined() -> None:
    """The README's poor-fit flow (lf, lr swapped) once stopped the whole stage with scipy's "Residuals are not
    finite in the initial point": the refinement simulates the linear fit's car, and that car blew up. Oracle: a
    traction gain of 1e200 m/s^2 at full pedal takes vx past 1e197 m/s in the first 5 ms substep, where drag
    (c_d vx^2) overflows to inf and inf - inf is nan, so the one outcome is the linear fit returned as it came,
    with the reason recorded."""
    from ddk.baselines.physics import _refine

    cfg = PhysicsConfig(steering_ratio=16.0, lf=1.3, lr=1.5, refine_steps=10)
    segs = np.zeros((4, cfg.refine_steps + 1, 6))
    segs[..., 3], segs[..., 4], segs[..., 5] = 15.0, 0.1, 0.05  # steady driving, a little slip and yaw
    controls = np.tile([1.0, 1.0], (4, cfg.refine_steps, 1))  # steering wheel 1 rad, full pedal
    lat, lon = np.array([90.0, 130.0, 60.0, 80.0]), np.array([1e200, 8.0, 4e-4, 0.1])
    got_lat, got_lon, at_bound, record = _refine(lat, lon, segs, controls, cfg)
    assert got_lat is lat and got_lon is lon and at_bound is None
    assert record == {"used": False, "message": "the linear fit's simulation diverges over a segment"}


@pytest.mark.parametrize("bad", [{"refine_steps": 10.0}, {"substeps": True}, {"refine_max_samples": 500.0}, {"refine_steps": 0}])
def test_a_step_count_that_is_not_a_whole_number_is_a_config_error(bad: dict) -> None:
    """10.0 passed the old int(v) == v test and then broke the segment shapes with a TypeError; a bool is no count."""
    from ddk.errors import ConfigError

    with pytest.raises(ConfigError, match=next(iter(bad))):
        PhysicsConfig(**bad)


def test_the_pose_scale_is_the_factor_the_logged_speed_reads_off_the_pose(tmp_path, episodes) -> None:
    """Oracle: the known bicycle's states with vx logged 1 % high (a tyre radius off) and the pose the truth's: the
    fitted pose scale s_x is 1 / 1.01 and the position the scaled car predicts is nearer the logged pose than
    the unscaled one; the scale survives save and load; without `pose_scale` the fit and file are as before."""
    logged = [(np.column_stack([s[:, :3], 1.01 * s[:, 3], s[:, 4:]]), u) for s, u in episodes]
    cfg = PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"])
    plain, scaled = fit(logged, cfg), fit(logged, cfg, pose_scale=True)
    assert plain.pose_scale is None and "pose_scale" not in plain.summary
    assert scaled.params == plain.params  # the car is fitted as before; the scale is the pose's alone
    assert scaled.pose_scale is not None and scaled.pose_scale[0] == pytest.approx(1 / 1.01, abs=2e-4)
    assert 0.8 < scaled.pose_scale[1] < 1.25  # the bicycle's own vy, nearly the truth's
    rmse = scaled.summary["pose_scale"]["position_rmse_m"]
    assert rmse["scaled"] < 0.5 * rmse["unscaled"]
    s, u = logged[2]
    s0, ctrl = s[None, None, 200], u[None, 200:450]
    p_plain, p_scaled = plain.predict(s0, ctrl), scaled.predict(s0, ctrl)
    np.testing.assert_array_equal(p_plain[..., 2:], p_scaled[..., 2:])  # yaw and velocities: the pose scale moves x, y only
    err = lambda p: np.abs(p[0, -1, :2] - s[450, :2]).max()  # noqa: E731
    assert err(p_scaled) < 0.3 * err(p_plain)
    scaled.save(tmp_path / "scaled")
    plain.save(tmp_path / "plain")
    np.testing.assert_array_equal(load_model(tmp_path / "scaled").predict(s0, ctrl), p_scaled)
    assert "pose_scale" not in json.loads((tmp_path / "plain" / "config.json").read_text())
    cfg_file = json.loads((tmp_path / "scaled" / "config.json").read_text())
    cfg_file["pose_scale"] = [0.99, -1.0]
    write_config(tmp_path / "scaled", cfg_file)
    with pytest.raises(ModelFileError, match="pose_scale"):
        load(tmp_path / "scaled")


def test_episodes_too_short_for_the_pose_scale_keep_the_velocities_as_they_are(episodes) -> None:
    """Episodes of 2 s less a step: no window of the scale's 2 s; the car is fitted, no scale, and the summary says why."""
    short = [(s[a : a + 99], u[a : a + 99]) for s, u in episodes for a in range(0, 1800, 99)]
    model = fit(short, PhysicsConfig(steering_ratio=TRUE["ratio"]), pose_scale=True)
    assert model.pose_scale is None and "longer than 100 steps" in model.summary["pose_scale"]["not_fitted"]
