"""The train stage end to end on a small episodes folder written per docs/contracts.md."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from ddk.model import KoopmanPredictor
from ddk.normalise import Normalisation, in_curvature
from ddk.registry import load_model
from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.channels import DT, STATE
from pipeline.cli import app
from pipeline.errors import InputError
from pipeline.train import read_episodes
from tests.helpers.artifacts import seal


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def bicycle_episode(T: int, rng: np.random.Generator, x0: float) -> pd.DataFrame:
    """A kinematic bicycle (wheelbase 2.8 m, steering ratio 16) driven by smooth random commands."""
    steer = np.clip(np.cumsum(rng.normal(0, 0.02, T)), -3.0, 3.0)
    pedal = np.clip(np.cumsum(rng.normal(0, 0.02, T)), -1.0, 1.0)
    s = np.zeros((T, 6))
    s[0] = [x0, 5.0, 0.3, 8.0, 0.0, 0.0]
    for k in range(T - 1):
        x, y, yaw, vx = s[k, :4]
        delta = steer[k] / 16.0
        r = vx * np.tan(delta) / 2.8
        vy = 0.3 * r  # a little side slip, proportional to yaw rate
        s[k + 1, 0] = x + DT * (vx * np.cos(yaw) - vy * np.sin(yaw))
        s[k + 1, 1] = y + DT * (vx * np.sin(yaw) + vy * np.cos(yaw))
        s[k + 1, 2] = yaw + DT * r
        s[k + 1, 3] = np.clip(vx + DT * 2.0 * pedal[k], 0.5, 30.0)
        s[k, 4], s[k, 5] = vy, r
    s[-1, 4:] = s[-2, 4:]
    df = pd.DataFrame(s, columns=list(STATE))
    df.insert(0, "t", 1000.0 + DT * np.arange(T))
    df["steer"], df["pedal"] = steer, pedal
    return df


def write_episodes(folder: Path, seed: int = 0) -> Normalisation:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True)
    ep = 0
    frames = {}
    for split, n in (("train", 3), ("val", 1), ("test", 1)):
        parts = []
        for _ in range(n):
            df = bicycle_episode(150, rng, x0=100.0 * ep)
            df.insert(0, "segment", np.int32(0))
            df.insert(0, "log", f"log{ep}")
            df.insert(0, "episode", np.int32(ep))
            parts.append(df)
            ep += 1
        frames[split] = pd.concat(parts, ignore_index=True)
        frames[split].to_parquet(folder / f"{split}.parquet", index=False)
    tr = frames["train"]
    norm = Normalisation(
        STATE,
        ("steer", "pedal"),
        np.array([0, 0, 0, tr.vx.mean(), 0, 0]),
        np.array([10.0, 10.0, 1.0, 3.0, 0.3, 0.3]),
        np.zeros(2),
        np.array([3.0, 1.0]),
    )
    norm.save(folder / "normalisation.json")
    seal(folder, "episodes")
    return norm


PARAMS = """
model: {K: 8, encoder_hidden: [8], decoder_hidden: [8]}
train: {seed: 1, p: 20, batch_size: 16, epochs: 3, steps_per_epoch: 4, val_windows: 32, max_minutes: 0, members: 1}
evaluate: {split: val}  # another stage's section: train ignores it
"""


def test_cli_trains_writes_model_and_curve(tmp_path: Path) -> None:
    norm = write_episodes(tmp_path / "episodes")
    (tmp_path / "params.yaml").write_text(PARAMS)
    out, curve = tmp_path / "models" / "ddk", tmp_path / "results" / "train" / "ddk.csv"
    res = CliRunner().invoke(
        app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(out), "--params", str(tmp_path / "params.yaml"), "--curve", str(curve)]
    )
    assert res.exit_code == 0, res.output
    pr = load_model(out)
    assert isinstance(pr, KoopmanPredictor)
    assert pr.kind == "ddk" and pr.config.K == 8 and pr.config.m == 6 and pr.config.n == 2
    cfg = json.loads((out / "config.json").read_text())
    # model.coordinates auto on these 9 s of training data: curvature, the episodes' normalisation made so (ddk.normalise)
    assert cfg["training"]["coordinates"]["chosen"] == "curvature" and cfg["model"]["coordinates"] == "curvature"
    assert pr.normalisation.to_dict() == in_curvature(norm, 25.0, 2.0).to_dict()
    assert cfg["training"]["episodes"] == {"train": 3, "val": 1} and cfg["training"]["epochs_run"] == 3
    assert cfg["training"]["train_windows"] == 3 * (150 - 21 + 1)
    rows = list(csv.DictReader(curve.open()))
    assert [r["epoch"] for r in rows] == ["1", "2", "3"]
    assert list(rows[0])[:3] == ["epoch", "train_loss", "val_loss"] and "val_loss_mr" in rows[0]
    assert not (out / "training_curve.csv").exists()
    # The trained model predicts in physical units on an episode slice.
    eps = read_episodes(EpisodesFolder(tmp_path / "episodes"), "test")
    s, u = eps[0]
    pred = pr.predict(s[None, :1], u[None, :50])
    assert pred.shape == (1, 51, 6) and np.isfinite(pred).all()


def test_variant_and_default_curve_location(tmp_path: Path) -> None:
    write_episodes(tmp_path / "episodes")
    (tmp_path / "params.yaml").write_text(PARAMS)
    out = tmp_path / "m"
    res = CliRunner().invoke(
        app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(out), "--params", str(tmp_path / "params.yaml"), "--variant", "lran"]
    )
    assert res.exit_code == 0, res.output
    assert load_model(out).kind == "lran" and (out / "training_curve.csv").is_file()


@pytest.mark.parametrize(
    "params, args, message",
    [
        (PARAMS, ["--variant", "koopman9000"], "unknown model variant"),
        (PARAMS.replace("K: 8", "K: 8, bogus: 1"), [], "unknown parameter"),
        (PARAMS.replace("p: 20", "p: 500"), [], "no episode has the 501 steps"),
    ],
)
def test_bad_params_one_line_error(tmp_path: Path, params: str, args: list[str], message: str) -> None:
    write_episodes(tmp_path / "episodes")
    (tmp_path / "params.yaml").write_text(params)
    res = CliRunner().invoke(
        app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(tmp_path / "m"), "--params", str(tmp_path / "params.yaml"), *args]
    )
    assert res.exit_code == 2
    assert message in res.output and "Traceback" not in res.output


def test_bad_episode_files_refused(tmp_path: Path) -> None:
    write_episodes(tmp_path / "episodes")
    ep = tmp_path / "episodes"
    (ep / "normalisation.json").write_text("{}")
    with pytest.raises(InputError, match="normalisation.json: content differs from its sha256"):  # edited after the stage
        _ = EpisodesFolder(ep).normalisation
    seal(ep, "episodes")
    with pytest.raises(InputError, match="normalisation"):
        _ = EpisodesFolder(ep).normalisation
    write_episodes(tmp_path / "e2")
    ep = tmp_path / "e2"
    df = pd.read_parquet(ep / "train.parquet")
    df.loc[10:20, "t"] += 0.5  # a gap inside an episode
    df.to_parquet(ep / "train.parquet", index=False)
    seal(ep, "episodes")
    with pytest.raises(InputError, match="not one 20 ms step"):
        read_episodes(EpisodesFolder(ep), "train")
    write_episodes(tmp_path / "e3")
    ep = tmp_path / "e3"
    df = pd.read_parquet(ep / "val.parquet").rename(columns={"pedal": "accel"})
    df.to_parquet(ep / "val.parquet", index=False)
    seal(ep, "episodes")
    with pytest.raises(InputError, match="differ from normalisation"):
        read_episodes(EpisodesFolder(ep), "val")


def _train_cli(tmp_path: Path, out: Path, seeds: str) -> None:
    params = tmp_path / f"params-{out.name}.yaml"
    params.write_text(
        PARAMS.replace("train: {seed: 1, ", "train: {seeds: " + seeds + ", ").replace(
            "epochs: 3, steps_per_epoch: 4", "epochs: 2, steps_per_epoch: 2"
        )
    )
    res = CliRunner().invoke(app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output


def test_seeds_deterministic_weights_and_layout(tmp_path: Path) -> None:
    """Determinism on one machine, through the real stage: one seed, byte-identical weight files; another seed,
    other weights (so the comparison can fail). train.seeds [3, 4]: <name>/ is seed 3's model, the weights a
    one-seed run writes, and seed 4's is the sealed folder <name>/seeds/4 that evaluate finds; a rerun with one
    seed leaves no older seed behind."""
    from pipeline.artifacts.models import seed_dirs

    write_episodes(tmp_path / "episodes")
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    _train_cli(tmp_path, a, "[3]")
    _train_cli(tmp_path, b, "[3, 4]")
    _train_cli(tmp_path, c, "[4]")
    w = "weights.safetensors"
    assert (b / w).read_bytes() == (a / w).read_bytes()
    assert (b / "seeds" / "4" / w).read_bytes() == (c / w).read_bytes()
    assert (a / w).read_bytes() != (c / w).read_bytes()
    assert json.loads((b / "seeds" / "4" / "config.json").read_text())["training"]["seed"] == 4
    assert (b / "seeds" / "4" / "training_curve.csv").is_file()
    assert seed_dirs(b) == {4: b / "seeds" / "4"} and seed_dirs(a) == {}
    _train_cli(tmp_path, b, "[3]")
    assert seed_dirs(b) == {} and (b / w).read_bytes() == (a / w).read_bytes()


def test_seed_and_seeds_that_disagree_are_refused(tmp_path: Path) -> None:
    write_episodes(tmp_path / "episodes")
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS.replace("train: {seed: 1, ", "train: {seed: 1, seeds: [2, 3], "))
    res = CliRunner().invoke(app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(tmp_path / "m"), "--params", str(params)])
    assert res.exit_code == 2 and "train.seed 1 and train.seeds [2, 3] disagree" in res.output and not (tmp_path / "m").exists()


def test_members_on_little_data_make_one_model_the_mean_of_their_trainings(tmp_path: Path) -> None:
    """train.members 2 below train.members_below_minutes (the default 30; these data hold 9 s): <out>/ is the first
    member, the one training of the seed (byte-identical to a members: 1 run's weights), members/1 the second,
    trained with seed + 1000; the registry loads the two as one model whose prediction is the mean of the two
    folders' own (the oracle: each loaded alone); the comparison variants stay one training; above the threshold one."""
    from ddk.model import load as load_one
    from ddk.seed_mean import SeedMean

    write_episodes(tmp_path / "episodes")
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS.replace("members: 1", "members: 2"))
    one = tmp_path / "one"
    (tmp_path / "params-one.yaml").write_text(PARAMS)
    res = CliRunner().invoke(
        app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(one), "--params", str(tmp_path / "params-one.yaml")]
    )
    assert res.exit_code == 0, res.output
    out = tmp_path / "models" / "ddk"
    res = CliRunner().invoke(app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert "ddk is the mean of 2 trainings (seeds 1, 1001)" in " ".join(res.output.split())
    cfg = json.loads((out / "config.json").read_text())["training"]
    assert cfg["seed"] == 1 and cfg["members"]["seeds"] == [1, 1001] and cfg["members"]["folders"] == ["members/1"]
    assert json.loads((out / "members" / "1" / "config.json").read_text())["training"]["seed"] == 1001
    assert (out / "weights.safetensors").read_bytes() == (one / "weights.safetensors").read_bytes()
    pr = load_model(out)
    assert isinstance(pr, SeedMean) and len(pr.members) == 2
    eps = read_episodes(EpisodesFolder(tmp_path / "episodes"), "test")
    s, u = eps[0]
    want = (load_one(out).predict(s[None, :1], u[None, :50]) + load_one(out / "members" / "1").predict(s[None, :1], u[None, :50])) / 2
    np.testing.assert_allclose(pr.predict(s[None, :1], u[None, :50]), want, rtol=1e-12, atol=1e-12)
    # a lost member: one line naming it, never the first member taken for the model
    import shutil

    shutil.rmtree(out / "members" / "1")
    from ddk.errors import ModelFileError

    with pytest.raises(ModelFileError, match="a member of this mean of trainings is missing"):
        load_model(out)
    res = CliRunner().invoke(
        app, ["train", "--variant", "wddk", "--episodes", str(tmp_path / "episodes"), "--out", str(tmp_path / "wddk"), "--params", str(params)]
    )
    assert res.exit_code == 0, res.output
    assert not (tmp_path / "wddk" / "members").exists() and "members" not in json.loads((tmp_path / "wddk" / "config.json").read_text())["training"]
    params.write_text(PARAMS.replace("members: 1", "members: 2, members_below_minutes: 0.1"))  # 9 s is not below 6 s
    res = CliRunner().invoke(app, ["train", "--episodes", str(tmp_path / "episodes"), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert isinstance(load_model(out), KoopmanPredictor) and not (out / "members").exists()
