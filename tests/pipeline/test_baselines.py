"""The baselines stage end to end: Parquet episodes in, a loadable model folder out, by name."""

from __future__ import annotations

import json
from typing import cast

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from ddk.baselines.physics import BicycleCoefficients, BicycleModel, PhysicsConfig
from ddk.frames import to_vehicle_frame
from ddk.normalise import fit_normalisation
from ddk.registry import load_model
from pipeline.baselines import FITTERS, run_baseline
from pipeline.channels import STATE
from pipeline.errors import ConfigError, InputError
from tests.helpers.artifacts import seal

# One car: the two yaw groups share one Iz (Iz/m = lf Cf/m / (lf Cf/Iz)), as the fit's refinement requires.
GROUPS = {"cf_m": 42.0, "cr_m": 47.0, "lfcf_iz": 30.0, "lrcr_iz": 1.6 * 47.0 / (1.3 * 42.0 / 30.0)}
TRUE = BicycleCoefficients.from_physical(**GROUPS, lf=1.3, lr=1.6, k_pos=3.0, k_neg=7.0, c_d=4e-4, c_r=0.12)


@pytest.fixture(scope="module")
def episodes_dir(tmp_path_factory):
    """train.parquet + normalisation.json in the episodes contract, from a known bicycle."""
    rng = np.random.default_rng(0)
    sim = BicycleModel(TRUE, PhysicsConfig(steering_ratio=16.0, substeps=8), vx_ref=15.0)
    rows, T = [], 1500
    t = 0.02 * np.arange(T)
    all_s, all_u = [], []
    for ep in range(3):
        f, ph = rng.uniform(0.1, 0.6, 3), rng.uniform(0, 2 * np.pi, 3)
        u = np.stack(
            [
                np.sin(2 * np.pi * f[0] * t + ph[0]) + 0.4 * np.sin(2 * np.pi * f[1] * t + ph[1]),
                0.1 + 0.3 * np.sin(2 * np.pi * 0.4 * f[2] * t + ph[2]),
            ],
            axis=1,
        )
        s0 = np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3, 3), rng.uniform(12, 18), 0, 0])
        s = sim.predict(s0[None, None], u[None, :-1])[0]
        all_s.append(s)
        all_u.append(u)
        rows.append(
            pd.DataFrame(
                {
                    "episode": np.int32(ep),
                    "log": f"log{ep}.blf",
                    "segment": np.int32(0),
                    "t": 1000.0 + t,
                    **{c: s[:, i] for i, c in enumerate(STATE)},
                    "steer": u[:, 0],
                    "pedal": u[:, 1],
                }
            )
        )
    out = tmp_path_factory.mktemp("episodes")
    df = pd.concat(rows, ignore_index=True)
    df["episode"] = df["episode"].astype("int32")
    df["segment"] = df["segment"].astype("int32")
    df.to_parquet(out / "train.parquet", index=False)
    S, U = np.concatenate(all_s), np.concatenate(all_u)
    poses = np.concatenate([to_vehicle_frame(s[k : k + 81], s[k, :3])[:, :3] for s in all_s for k in range(0, 1400, 40)])
    fit_normalisation(STATE, ("steer", "pedal"), S[:, 3:], poses, U).save(out / "normalisation.json")
    return seal(out, "episodes")


def test_physics_by_name_recovers_parameters(episodes_dir, tmp_path) -> None:
    model = run_baseline("physics", episodes_dir, tmp_path / "physics", {"steering_ratio": 16.0, "lf": 1.3, "lr": 1.6})
    assert isinstance(model, BicycleModel)
    for key in ("cf_m", "cr_m", "lfcf_iz", "lrcr_iz"):
        assert model.summary["physical_groups"][key] == pytest.approx(GROUPS[key], rel=0.01)
    for key in ("k_pos", "k_neg", "c_d", "c_r"):
        assert getattr(model.params, key) == pytest.approx(getattr(TRUE, key), rel=0.01)
    assert cast(BicycleModel, load_model(tmp_path / "physics")).params == model.params


def test_edmdc_and_constant_by_name_round_trip(episodes_dir, tmp_path) -> None:
    s0 = np.array([[[0.0, 0.0, 0.0, 15.0, 0.1, 0.05]]])
    u = np.tile([0.3, 0.1], (1, 100, 1))
    for name, cfg in (
        ("edmdc", {"order": 2, "window_steps": 40}),
        ("edmdc_rbf", {"kind": "edmdc", "lift": "rbf", "n_centers": 10, "window_steps": 40}),
        ("constant_velocity", {}),
    ):
        model = run_baseline(name, episodes_dir, tmp_path / name, cfg)
        again = load_model(tmp_path / name)
        np.testing.assert_array_equal(again.predict(s0, u), model.predict(s0, u))
    cfg = json.loads((tmp_path / "edmdc" / "config.json").read_text())
    assert cfg["training"]["windows"] > 0 and cfg["normalisation"]["format_version"] == 1
    # One step ahead, the fitted EDMDc tracks the data it was fitted on (smooth, in-range dynamics).
    assert max(cfg["training"]["one_step_rmse_normalised"].values()) < 0.05


def test_bad_names_params_and_inputs(episodes_dir, tmp_path) -> None:
    assert set(FITTERS) == {"edmdc", "physics", "constant_velocity"}
    with pytest.raises(ConfigError, match="unknown baseline kind"):
        run_baseline("koopmania", episodes_dir, tmp_path / "x", {})
    with pytest.raises(ConfigError, match="unknown parameter"):
        run_baseline("edmdc", episodes_dir, tmp_path / "x", {"degree": 3})
    with pytest.raises(ConfigError, match="lift"):
        run_baseline("edmdc", episodes_dir, tmp_path / "x", {"lift": "fourier"})
    (tmp_path / "ep").mkdir()
    (tmp_path / "ep" / "train.parquet").write_bytes((episodes_dir / "train.parquet").read_bytes())  # no normalisation.json
    seal(tmp_path / "ep", "episodes")
    with pytest.raises(InputError, match="normalisation.json: not listed in manifest.json"):
        run_baseline("physics", tmp_path / "ep", tmp_path / "x", {})
    with pytest.raises(InputError, match="fit_min_speed"):
        run_baseline("physics", episodes_dir, tmp_path / "x", {"fit_min_speed": 100.0, "steering_ratio": 16.0})


def test_cli(episodes_dir, tmp_path) -> None:
    import pipeline.cli.baselines  # noqa: F401  registers `baseline` (until pipeline.cli imports it)
    from pipeline.cli._common import app

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"baselines": {"physics": {"steering_ratio": 16.0}}}))
    res = CliRunner().invoke(app, ["baseline", "physics", "--episodes", str(episodes_dir), "--out", str(tmp_path / "m"), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "m" / "config.json").is_file()
    params.write_text(yaml.safe_dump({"baselines": {"physics": {"steering_ratio": -1.0}}}))
    res = CliRunner().invoke(app, ["baseline", "physics", "--episodes", str(episodes_dir), "--out", str(tmp_path / "m2"), "--params", str(params)])
    assert res.exit_code == 2 and "steering_ratio" in res.output
