"""Evaluate stage against oracle predictors: exact models, known biases, frame changes, history."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ddk import registry
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.artifacts.models import save_model
from pipeline.channels import STATE
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from pipeline.errors import ConfigError
from pipeline.evaluate import EvaluateConfig, aggregate, horizon_key, run_evaluate, score_window
from tests.helpers.ingested import (
    CtrvOracle,
    CtrvWithSubsystem,
    FiniteDifferenceOracle,
    ZeroPredictor,
    make_logs,
)

EP_CFG = EpisodesConfig(
    seed=3,
    min_length_s=2.0,
    pose_horizon=20,
    window_steps=50,
    window_stride=20,
    history_rows=2,
    offsets={"dx": 2.0, "dy": 2.0, "dpsi_deg": 20.0},  # type: ignore[arg-type]  # the config validates a mapping into FrameOffsets
)
CFG = EvaluateConfig(horizons=(10, 20, 50), batch_size=4, plot_windows=2)


def _episodes(tmp_path: Path, straight: bool = False, cfg: EpisodesConfig = EP_CFG) -> Path:
    make_logs(tmp_path / "in", n_logs=6, rows=240, straight=straight)
    run_episodes(tmp_path / "in", tmp_path / "ep", cfg)
    return tmp_path / "ep"


@pytest.fixture(scope="module")
def arcs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _episodes(tmp_path_factory.mktemp("arcs"))


def _test_windows(ep: Path):
    """Independent reading of the stored test windows: (true abs (W, 51, 6), controls, origins, history)."""
    df = EpisodesFolder(ep).split("test")
    eps = {e: g.reset_index(drop=True) for e, g in df.groupby("episode")}
    out = []
    for r in EpisodesFolder(ep).windows().query("split == 'test'").sort_values("window").itertuples():
        g = eps[r.episode]
        s = g[list(STATE)].to_numpy()
        out.append(
            (s[r.start : r.start + 51], g[["steer", "pedal"]].to_numpy()[r.start : r.start + 50], np.array([r.xo, r.yo, r.psio]), s[: r.start])
        )
    return out


def test_exact_model_scores_zero(arcs: Path, tmp_path: Path) -> None:
    m = run_evaluate(arcs, {"oracle": CtrvOracle()}, tmp_path / "ev", CFG)
    assert set(m) == {"oracle"} and set(m["oracle"]) == {"0.2s", "0.4s", "1s"}
    for h in m["oracle"].values():
        for ch in STATE:
            assert h[ch]["rmse"] < 1e-9 and h[ch]["max_abs"] < 1e-9 and h[ch]["rmse_pooled"] < 1e-9


def test_known_bias_gives_that_rmse(arcs: Path, tmp_path: Path) -> None:
    bias = np.array([0.5, -0.25, 0.01, 1.5, -0.1, 0.002])
    sub = np.array([1.0, 2.0, 0.1, 0.2, 0.3, 0.04])
    m = run_evaluate(arcs, {"biased": CtrvWithSubsystem(bias=bias, subsystem_bias=sub)}, tmp_path / "ev", CFG)
    assert set(m) == {"biased", "biased-subsystem"}
    for key in m["biased"]:
        for j, ch in enumerate(STATE):
            for stat in ("rmse", "rmse_pooled", "max_abs"):
                assert m["biased"][key][ch][stat] == pytest.approx(abs(bias[j]), rel=1e-7)
                assert m["biased-subsystem"][key][ch][stat] == pytest.approx(abs(sub[j]), rel=1e-7)
    on_disk = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert on_disk == m
    # per-step curves: the bias at every step (step 0 included: the reconstruction)
    rows = list(csv.DictReader((tmp_path / "ev" / "curves" / "biased.csv").open()))
    assert len(rows) == 51 and rows[0]["step"] == "0" and rows[-1]["t"] == "1.00"
    assert all(float(r["x"]) == pytest.approx(0.5, rel=1e-7) for r in rows)
    long = list(csv.DictReader((tmp_path / "ev" / "horizon_rmse.csv").open()))
    assert len(long) == 2 * 3 * 6
    assert {(r["model"], r["horizon_s"], r["channel"]) for r in long} >= {("biased", "1", "vx")}


def test_errors_are_in_the_vehicle_frame_of_the_stored_origin(arcs: Path, tmp_path: Path) -> None:
    """A predictor of zeros has error = -(true state in the vehicle frame): compare with a hand-made frame change."""
    m = run_evaluate(arcs, {"zero": ZeroPredictor()}, tmp_path / "ev", CFG)
    per_window = []
    for true, _, (xo, yo, po), _ in _test_windows(arcs):
        xl = np.cos(po) * (true[:, 0] - xo) + np.sin(po) * (true[:, 1] - yo)
        yl = -np.sin(po) * (true[:, 0] - xo) + np.cos(po) * (true[:, 1] - yo)
        local = np.column_stack([xl, yl, true[:, 2] - po, true[:, 3:]])
        per_window.append(np.sqrt(np.mean(local[1:21] ** 2, axis=0)))
    expected = np.mean(per_window, axis=0)
    got = np.array([m["zero"]["0.4s"][ch]["rmse"] for ch in STATE])
    assert np.allclose(got, expected, rtol=1e-12)
    assert got[0] > 1.0 and got[2] > 0.01  # the frame change matters: positions and yaw are not trivially 0


def test_history_frames_and_skips(tmp_path: Path) -> None:
    cfg0 = EpisodesConfig(**{**EP_CFG.__dict__, "history_rows": 0})
    ep = _episodes(tmp_path, straight=True, cfg=cfg0)
    m = run_evaluate(ep, {"fd": FiniteDifferenceOracle()}, tmp_path / "ev", CFG)
    for ch in STATE:
        assert m["fd"]["1s"][ch]["max_abs"] < 1e-8
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    win = EpisodesFolder(ep).windows().query("split == 'test'")
    assert summary["windows"]["skipped"]["insufficient_history"] == int((win["start"] < 2).sum()) > 0
    assert summary["windows"]["scored"] == int((win["start"] >= 2).sum())

    # with a wrong frame for the history (none moved), the same oracle is far off: the test can fail
    class Unmoved(FiniteDifferenceOracle):
        def predict(self, states, controls):
            states = states.copy()
            states[:, :-1, :2] += 1.0  # history in another frame
            return super().predict(states, controls)

    m2 = run_evaluate(ep, {"fd": Unmoved()}, tmp_path / "ev2", CFG)
    assert m2["fd"]["1s"]["x"]["rmse"] > 1.0


def test_streaming_scorer_gives_identical_numbers(arcs: Path, tmp_path: Path) -> None:
    model = CtrvOracle(bias=np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]))
    cfg1 = EvaluateConfig(horizons=(10, 20, 50), batch_size=1, plots=False)
    batch = run_evaluate(arcs, {"m": model}, tmp_path / "ev", cfg1)
    # per window, as a replay would: the same numbers bit for bit
    errs = np.stack([score_window(t, u, o, model, h) for t, u, o, h in _test_windows(arcs)])
    stats = ("rmse", "rmse_pooled", "max_abs")  # the scorer's numbers; the intervals are the batch's alone
    assert aggregate(errs, (10, 20, 50)) == {h: {ch: {k: v[k] for k in stats} for ch, v in by.items()} for h, by in batch["m"].items()}
    # and batching changes nothing beyond rounding
    big = run_evaluate(arcs, {"m": model}, tmp_path / "ev2", EvaluateConfig(horizons=(10, 20, 50), batch_size=5, plots=False))
    for k in big["m"]:
        for ch in STATE:
            assert big["m"][k][ch]["rmse"] == pytest.approx(batch["m"][k][ch]["rmse"], rel=1e-12, abs=1e-15)


def test_outputs_plots_and_eigenvalues(arcs: Path, tmp_path: Path) -> None:
    eig = np.array([0.9 + 0.2j, 0.9 - 0.2j, 1.02, 0.5])
    run_evaluate(arcs, {"a": CtrvOracle(eigenvalues=eig), "b": ZeroPredictor()}, tmp_path / "ev", CFG)
    out = tmp_path / "ev"
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert "rmse_vs_horizon.png" in pngs and "eigenvalues.png" in pngs and "step_error.png" in pngs
    assert sum(n.startswith("window_") for n in pngs) == 2
    assert all((out / "plots" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in pngs)
    stored = json.loads((out / "eigenvalues.json").read_text())
    assert set(stored) == {"a"}
    assert np.allclose(np.array(stored["a"]["real"]) + 1j * np.array(stored["a"]["imag"]), eig)
    rows = list(csv.DictReader((out / "windows.csv").open()))
    n_test = len(EpisodesFolder(arcs).windows().query("split == 'test'"))
    assert len(rows) == 2 * 3 * n_test


def test_non_finite_predictions_are_null_and_counted(arcs: Path, tmp_path: Path) -> None:
    class Diverging(CtrvOracle):
        def predict(self, states, controls):
            out = super().predict(states, controls)
            out[0, -1, 3] = np.inf  # one window blows up at the last step
            return out

    m = run_evaluate(arcs, {"d": Diverging()}, tmp_path / "ev", EvaluateConfig(horizons=(10, 50), batch_size=1000, plots=False))
    assert m["d"]["1s"]["vx"]["rmse"] is None and m["d"]["1s"]["x"]["rmse"] < 1e-9
    assert m["d"]["0.2s"]["vx"]["rmse"] < 1e-9
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["models"]["d"]["non_finite_windows"] == 1
    assert "Infinity" not in (tmp_path / "ev" / "metrics.json").read_text()


def test_bad_config(arcs: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="exceed the stored windows"):
        run_evaluate(arcs, {"o": CtrvOracle()}, tmp_path / "ev", EvaluateConfig(horizons=(10, 60)))
    with pytest.raises(ConfigError, match="no models"):
        run_evaluate(arcs, {}, tmp_path / "ev", CFG)


def test_cli_loads_models_through_the_registry(arcs: Path, tmp_path: Path) -> None:
    from pipeline.cli import app

    registry.register("test_ctrv", "tests.helpers.ingested:load_oracle")
    save_model(CtrvOracle(bias=np.full(6, 0.125)), tmp_path / "models" / "ctrv", "baseline")
    params = tmp_path / "params.yaml"
    params.write_text("evaluate:\n  horizons: [10, 50]\n  plots: false\n")
    res = CliRunner().invoke(
        app,
        ["evaluate", "--episodes", str(arcs), "--model", str(tmp_path / "models" / "ctrv"), "--out", str(tmp_path / "ev"), "--params", str(params)],
    )
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert m["ctrv"][horizon_key(50)]["yaw"]["rmse"] == pytest.approx(0.125, rel=1e-9)
    res = CliRunner().invoke(
        app, ["evaluate", "--episodes", str(arcs), "--model", str(tmp_path / "nomodel"), "--out", str(tmp_path / "ev"), "--params", str(params)]
    )
    assert res.exit_code == 2 and "nomodel: not found; rerun the model stage" in res.output


def test_a_kinematic_pose_model_is_scored_with_its_latent_pose_beside_it(arcs: Path, tmp_path: Path) -> None:
    """A DDK model with pose kinematic (the default) gets a `-latent_pose` row: the same network
    with the paper's pose read from z. Its velocity errors are the model's own, to the bit; the
    pose rows differ. evaluate.latent_pose false, or a latent-pose model, scores no such row."""
    import dataclasses

    from ddk.model import KoopmanPredictor
    from tests.helpers.models import tiny_koopman

    pr = registry.load_model(tiny_koopman(tmp_path / "ddk"))
    assert isinstance(pr, KoopmanPredictor)
    assert pr.pose == "kinematic"
    m = run_evaluate(arcs, {"ddk": pr}, tmp_path / "ev", CFG)
    assert list(m) == ["ddk", "ddk-latent_pose", "ddk-subsystem"]
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["models"]["ddk-latent_pose"]["kind"] == "ddk" and not summary["models"]["ddk-latent_pose"]["subsystem"]
    for key in m["ddk"]:
        for ch in ("vx", "vy", "yaw_rate"):
            assert m["ddk-latent_pose"][key][ch] == m["ddk"][key][ch]
        assert m["ddk-latent_pose"][key]["x"] != m["ddk"][key]["x"]
    off = run_evaluate(arcs, {"ddk": pr}, tmp_path / "ev2", dataclasses.replace(CFG, latent_pose=False))
    assert list(off) == ["ddk", "ddk-subsystem"]
    paper = registry.load_model(tiny_koopman(tmp_path / "ddk_paper", kind="ddk_paper"))
    assert list(run_evaluate(arcs, {"ddk_paper": paper}, tmp_path / "ev3", CFG)) == ["ddk_paper", "ddk_paper-subsystem"]
    # a pose read-out chosen per step (model.pose auto) gets the latent row too; at weight 0 everywhere it is that row
    w = np.r_[1.0, np.zeros(600)]
    per_step = registry.load_model(tiny_koopman(tmp_path / "ddk_auto", pose_weights=w))
    auto = run_evaluate(arcs, {"ddk": per_step}, tmp_path / "ev4", CFG)
    assert list(auto) == ["ddk", "ddk-latent_pose", "ddk-subsystem"] and auto["ddk"] == auto["ddk-latent_pose"]


def test_scored_models_add_a_subsystem_only_where_the_model_has_one() -> None:
    """DDK holds the state in its latent, LRAN does not (its predict_subsystem refuses), constant velocity has no latent."""
    import torch

    from ddk.baselines.constant import ConstantVelocity
    from ddk.model import KoopmanNet, KoopmanPredictor, ModelConfig
    from ddk.normalise import Normalisation
    from pipeline.evaluate import _scored_models

    norm = Normalisation(STATE, ("steer", "pedal"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))
    cfg = ModelConfig(K=8, c=1, encoder_hidden=(4,), decoder_hidden=(4,), readout="paper", state_dynamics="diagonal", pose="latent")
    torch.manual_seed(0)
    models = {
        "ddk": KoopmanPredictor(KoopmanNet(cfg, "ddk"), norm),
        "lran": KoopmanPredictor(KoopmanNet(cfg, "lran"), norm),
        "cv": ConstantVelocity(),
    }
    scored = _scored_models(models, subsystem=True)
    assert [(n, sub) for n, _, sub in scored] == [("ddk", False), ("ddk-subsystem", True), ("lran", False), ("cv", False)]
    assert [n for n, _, _ in _scored_models(models, subsystem=False)] == ["ddk", "lran", "cv"]


def test_intervals_and_seed_spread_in_metrics_and_ratios(arcs: Path, tmp_path: Path) -> None:
    """A constant bias b gives every window RMSE |b|: the interval over windows is [b, b], the paired ratio of two
    biases is their quotient exactly, and the seeds' models (biases 0.3, 0.5, 0.7) spread as those numbers do."""
    x = lambda b: CtrvOracle(bias=np.array([b, 0.0, 0.0, 0.0, 0.0, 0.0]))  # noqa: E731
    cfg = EvaluateConfig(horizons=(10, 50), batch_size=8, plots=False, subsystem=False)
    m = run_evaluate(arcs, {"m": x(0.3), "z": x(0.6)}, tmp_path / "ev", cfg, seeds={"m": {1: x(0.5), 2: x(0.7)}})
    cell = m["m"]["1s"]["x"]
    assert cell["rmse_lo"] == pytest.approx(0.3) and cell["rmse_hi"] == pytest.approx(0.3)
    assert cell["rmse_seed_mean"] == pytest.approx(0.5) and cell["rmse_seed_std"] == pytest.approx(0.2)
    assert (cell["rmse_seed_min"], cell["rmse_seed_max"]) == pytest.approx((0.3, 0.7))
    assert "rmse_seed_mean" not in m["z"]["1s"]["x"]  # one seed: no spread
    on_disk = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert on_disk["m"]["1s"]["x"] == cell and list(on_disk["z"]["1s"]["x"])[:3] == ["rmse", "rmse_pooled", "max_abs"]
    ratios = json.loads((tmp_path / "ev" / "ratios.json").read_text())
    assert ratios["resamples"] == 2000 and ratios["level"] == 0.95
    r = ratios["ratios"]["1s"]["x"]["z"]["m"]
    assert (r["ratio"], r["lo"], r["hi"]) == pytest.approx((2.0, 2.0, 2.0))
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["models"]["m"]["seed_models"] == 3 and "seed_models" not in summary["models"]["z"]
    assert summary["bootstrap"] == {"resamples": 2000, "level": 0.95, "seed": 0, "unit": "window"}
