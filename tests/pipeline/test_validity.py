"""One validity rule for episodes and windows, the same in every consumer (issue 10 item 5).

Episodes folders that are sealed (their sha256 match: not bit rot, a writer that got it wrong) but break the rule:
a 100-row hole inside an episode, a NaN in a state, a window on an episode its split does not hold, a NaN window
origin. Every stage that reads the broken split refuses it with the rule's own one line, naming the file, the
episode or window and the rows; none scores, fits or tracks across it. Consumers of the test split: evaluate,
replay (its window reader) and track (episodes only: its references are not the stored windows); of the train split: train, baselines and track's read-out data.

Oracle: the message is computed here from the corruption itself (which episode, which rows), independently of
the code under test, and must be the same line in every consumer.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.errors import InputError
from tests.helpers.artifacts import seal
from tests.helpers.ingested import make_logs

PARAMS = (
    "episodes:\n  seed: 3\n  min_length_s: 2.0\n  pose_horizon: 20\n  window_steps: 50\n  window_stride: 20\n  history_rows: 0\ntrain:\n  epochs: 1\n"
)


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("validity")
    make_logs(d / "in", n_logs=6, rows=400)
    (d / "params.yaml").write_text(PARAMS)
    res = CliRunner().invoke(app, ["episodes", "--ingested", str(d / "in"), "--out", str(d / "ep"), "--params", str(d / "params.yaml")])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["baseline", "constant_velocity", "--episodes", str(d / "ep"), "--out", str(d / "cv")])
    assert res.exit_code == 0, res.output
    return {"dir": d, "ep": d / "ep", "cv": d / "cv", "params": d / "params.yaml"}


def _broken(base: dict[str, Path], tmp_path: Path, split: str, how: str) -> tuple[Path, str]:
    """A sealed copy of the episodes folder with one rule broken in `split`; returns it and the expected message."""
    ep = tmp_path / "ep"
    shutil.copytree(base["ep"], ep)
    path = ep / f"{split}.parquet"
    df = pd.read_parquet(path)
    first = df["episode"].iloc[0]
    rows = np.flatnonzero(df["episode"].to_numpy() == first)
    assert len(rows) > 150, "the fixture's episodes must be long enough to hold a 100-row hole"
    a = int(rows[20])
    if how == "hole":
        df = df.drop(index=df.index[a + 1 : a + 101]).reset_index(drop=True)
        want = f"{path}: episode {first}: rows {a} and {a + 1} are 2020 ms apart, not one 20 ms step (a hole in the data, or rows out of order)"
    elif how == "nan":
        df.loc[df.index[a], "vx"] = np.nan
        want = f"{path}: episode {first}: non-finite vx at row {a} (episodes hold finite values only)"
    if how in ("hole", "nan"):
        df.to_parquet(path, index=False)
    else:
        wpath = ep / "windows.parquet"
        win = pd.read_parquet(wpath)
        i = int(np.flatnonzero(win["split"].to_numpy() == split)[0])
        wid = int(win["window"].iloc[i])
        if how == "window_episode":
            win.loc[win.index[i], "episode"] = 999
            want = f"{wpath}: window {wid}: episode 999 is not in {split}.parquet"
        else:
            win.loc[win.index[i], "yo"] = np.nan
            want = f"{wpath}: window {wid}: non-finite origin"
        win.to_parquet(wpath, index=False)
    seal(ep, "episodes")
    return ep, want


def _cli(args: list[str]) -> str:
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, res.output
    return errors[0].removeprefix("error: ")


@pytest.mark.parametrize("how", ["hole", "nan", "window_episode", "nan_origin"])
def test_every_consumer_of_the_test_split_refuses_it_with_the_same_line(base: dict[str, Path], tmp_path: Path, how: str) -> None:
    from pipeline.replay.stream import windows_from_episodes
    from pipeline.track import TrackConfig, load_test_references

    ep, want = _broken(base, tmp_path, "test", how)
    said = _cli(["evaluate", "--episodes", str(ep), "--model", str(base["cv"]), "--out", str(tmp_path / "ev"), "--params", str(base["params"])])
    assert said == want
    log = str(pd.read_parquet(base["ep"] / "test.parquet")["log"].iloc[0])
    with pytest.raises(InputError) as replay_err:
        windows_from_episodes(ep, "test", log)  # what replay scores on the stream
    assert str(replay_err.value) == want
    if how in ("hole", "nan"):  # track draws its references from the episodes, not from the stored windows
        with pytest.raises(InputError) as track_err:
            load_test_references(ep, TrackConfig(references=1, reference_s=2.0, horizons=(10,)))
        assert str(track_err.value) == want


@pytest.mark.parametrize("how", ["hole", "nan"])
def test_every_consumer_of_the_train_split_refuses_it_with_the_same_line(base: dict[str, Path], tmp_path: Path, how: str) -> None:
    from pipeline.track import load_training_segments

    ep, want = _broken(base, tmp_path, "train", how)
    assert _cli(["baseline", "constant_velocity", "--episodes", str(ep), "--out", str(tmp_path / "cv")]) == want
    assert _cli(["baseline", "physics", "--episodes", str(ep), "--out", str(tmp_path / "ph")]) == want
    assert _cli(["train", "--variant", "ddk", "--episodes", str(ep), "--out", str(tmp_path / "m"), "--params", str(base["params"])]) == want
    with pytest.raises(InputError) as err:
        load_training_segments(ep)
    assert str(err.value) == want
