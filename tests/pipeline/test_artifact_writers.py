"""Each artifact module's writers: a well-formed file reads back through its reader; a malformed one is refused on
write, with one line naming the file, and nothing is sealed.

Oracles: the values written (read back by the module's reader, or by csv/json directly), and the folder left as it
was before the refused write (no manifest, so no consumer takes it).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from pipeline.artifacts import evaluation, replay, synth
from pipeline.artifacts.folder import MANIFEST, FolderWriter, StageFolder
from pipeline.errors import InputError

STATE = ("x", "y", "yaw", "vx", "vy", "yaw_rate")


def _stat(v: float | None) -> dict[str, float | None]:
    return {"rmse": v, "rmse_pooled": v, "max_abs": v}


# ---------------------------------------------------------------- evaluation


def test_a_curve_reads_back_as_written(tmp_path: Path) -> None:
    curve = np.arange(18, dtype=np.float64).reshape(3, 6) / 7.0
    with evaluation.writer(tmp_path / "ev") as w:
        evaluation.write_curve(w, "m", curve)
    folder = StageFolder(tmp_path / "ev", "evaluate")
    np.testing.assert_allclose(evaluation.read_curve(folder, "curves/m.csv"), curve, rtol=1e-8)
    rows = list(csv.reader((tmp_path / "ev" / "curves" / "m.csv").open()))
    assert [r[:2] for r in rows[1:]] == [["0", "0.00"], ["1", "0.02"], ["2", "0.04"]]


@pytest.mark.parametrize("shape", [(3, 5), (0, 6), (6,)])
def test_a_curve_of_the_wrong_shape_is_refused_naming_the_file(tmp_path: Path, shape: tuple[int, ...]) -> None:
    with pytest.raises(InputError, match=r"curves/m\.csv: a curve of \(steps, 6\) values expected"):
        with evaluation.writer(tmp_path / "ev") as w:
            evaluation.write_curve(w, "m", np.zeros(shape))
    assert not (tmp_path / "ev").exists()


def test_horizon_rmse_is_refused_without_every_horizon_or_channel(tmp_path: Path) -> None:
    metrics = {"m": {"0.2s": {ch: _stat(0.5) for ch in STATE}}}
    with pytest.raises(InputError, match=r"horizon_rmse\.csv: m: no metrics at horizon 1s"):
        with evaluation.writer(tmp_path / "ev") as w:
            evaluation.write_horizon_rmse(w, metrics, {"0.2s": 10, "1s": 50})
    no_yaw = {"m": {"0.2s": {ch: _stat(0.5) for ch in STATE if ch != "yaw"}}}
    with pytest.raises(InputError, match=r"horizon_rmse\.csv: m\.0\.2s: the channels"):
        with evaluation.writer(tmp_path / "ev") as w:
            evaluation.write_horizon_rmse(w, no_yaw, {"0.2s": 10})
    assert not (tmp_path / "ev").exists()


def test_horizon_rmse_rows_are_the_metrics(tmp_path: Path) -> None:
    metrics = {"m": {"0.2s": {ch: _stat(None if ch == "vy" else 0.25) for ch in STATE}}}
    with evaluation.writer(tmp_path / "ev") as w:
        evaluation.write_horizon_rmse(w, metrics, {"0.2s": 10})
    rows = list(csv.DictReader((tmp_path / "ev" / "horizon_rmse.csv").open()))
    assert [(r["model"], r["horizon_s"], r["steps"], r["channel"], r["rmse"]) for r in rows] == [
        ("m", "0.2", "10", ch, "" if ch == "vy" else "0.25") for ch in STATE
    ]


def test_windows_of_mismatched_lengths_are_refused_naming_the_file(tmp_path: Path) -> None:
    ids, eps, starts = np.arange(3), np.zeros(3, int), np.arange(3) * 20
    with pytest.raises(InputError, match=r"windows\.csv: m at 10 steps: \(3, 6\) values expected, got shape \(2, 6\)"):
        with evaluation.writer(tmp_path / "ev") as w:
            evaluation.write_windows(w, ids, eps, starts, {"m": {10: np.ones((2, 6))}})
    with pytest.raises(InputError, match=r"windows\.csv: 3 window ids but 2 episodes"):
        with evaluation.writer(tmp_path / "ev") as w:
            evaluation.write_windows(w, ids, eps[:2], starts, {"m": {10: np.ones((3, 6))}})
    assert not (tmp_path / "ev").exists()


# ---------------------------------------------------------------- replay


def _summary() -> dict:
    return {
        "metrics": {"m": {"1s": {ch: _stat(0.125) for ch in STATE}}},
        "timing": {"mode": "fast", "speed": 0.0, "wall_s": np.float64(1.5), "step_time_ms": {"p50": np.float32(0.5)}},
        "frames": {"read": np.int64(7), "received": 7},
        "windows": {"scored": np.int32(2)},
        "settings": {"interface": "virtual", "speed": 0.0, "clock": "log", "horizons": [50]},
        "logs": [{"log": "a.blf", "rows": np.arange(3)}],
    }


def test_a_replay_summary_with_numpy_values_reads_back(tmp_path: Path) -> None:
    path = replay.write_summary(tmp_path / "r", _summary())
    assert path == tmp_path / "r" / "summary.json"
    got = replay.read_replay(tmp_path / "r")
    assert got.summary.frames.read == 7 and got.summary.windows.scored == 2 and got.summary.timing.wall_s == 1.5
    assert got.metrics["m"]["1s"]["vx"].rmse == 0.125 and got.summary.logs == [{"log": "a.blf", "rows": [0, 1, 2]}]
    export = replay.write_summary(tmp_path / "x.json", _summary())
    assert json.loads(export.read_text()) == json.loads(path.read_text())


def test_a_replay_summary_missing_a_part_is_refused_naming_the_file(tmp_path: Path) -> None:
    bad = _summary()
    bad.pop("timing")
    with pytest.raises(InputError, match=r"r/summary\.json: timing: Field required"):
        replay.write_summary(tmp_path / "r", bad)
    with pytest.raises(InputError, match=r"x\.json: timing: Field required"):
        replay.write_summary(tmp_path / "x.json", bad)
    assert not (tmp_path / "r").exists() and not (tmp_path / "x.json").exists()


# ---------------------------------------------------------------- synth


def _truth(n: int = 4) -> pa.Table:
    return pa.table({c: np.linspace(0.0, 1.0, n) for c in synth.TRUTH_COLUMNS})


def _recording(**episode: object) -> dict:
    ep = {"name": "e", "log": "logs/e.log", "truth": "truth/e.parquet", "t_start": 0.0, "duration_s": 0.06, "km": 0.0, "v_max": 1.0}
    ep |= {"frames": {"M": 3}, "frames_total": 3, **episode}
    return {
        "config": {"seed": 1},
        "vehicle": {"mass": 2000.0},
        "dbc": "x.dbc",
        "profile": "x.yaml",
        "format": "log",
        "seed": 1,
        "episodes": [ep],
        "total_km": 0.0,
        "total_duration_s": 0.06,
        "frames": {"M": 3},
    }


def _files(w: FolderWriter, *names: str) -> None:
    for n in names:
        w.write_text(n, "")


def test_a_recording_reads_back_with_its_truth(tmp_path: Path) -> None:
    with synth.writer(tmp_path / "s") as w:
        _files(w, "x.dbc", "x.yaml", "logs/e.log")
        synth.write_truth(_truth(), w.file("truth/e.parquet"))
        synth.write_recording(w, _recording())
    got = synth.read_synth(tmp_path / "s")
    assert got.recording.episodes[0].name == "e" and got.recording.episodes[0].ins is None
    assert json.loads((tmp_path / "s" / "recording.json").read_text()) == _recording()
    assert got.truth(got.recording.episodes[0]).equals(_truth())
    assert json.loads((tmp_path / "s" / MANIFEST).read_text())["stage"] == "synth"


def test_a_recording_naming_a_file_not_written_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"recording\.json: names files that were not written: truth/e\.parquet, logs/e_ins\.csv"):
        with synth.writer(tmp_path / "s") as w:
            _files(w, "x.dbc", "x.yaml", "logs/e.log")
            synth.write_recording(w, _recording(ins="logs/e_ins.csv"))
    with pytest.raises(InputError, match=r"recording\.json: episodes\.0\.frames_total: Field required"):
        with synth.writer(tmp_path / "s") as w:
            rec = _recording()
            del rec["episodes"][0]["frames_total"]
            synth.write_recording(w, rec)
    assert not (tmp_path / "s").exists()


def test_truth_with_other_columns_is_refused_naming_the_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"truth/e\.parquet: truth columns t, x, .* expected, got t, x$"):
        with synth.writer(tmp_path / "s") as w:
            synth.write_truth(pa.table({"t": [0.0], "x": [1.0]}), w.file("truth/e.parquet"))
    ints = _truth().set_column(1, "x", pa.array([0, 1, 2, 3], pa.int64()))
    with pytest.raises(InputError, match=r"truth/e\.parquet: truth columns must be float64: x"):
        with synth.writer(tmp_path / "s") as w:
            synth.write_truth(ints, w.file("truth/e.parquet"))
    assert not (tmp_path / "s").exists()


def test_the_training_curve_round_trips_and_refuses_a_curve_that_would_plot_wrong(tmp_path: Path) -> None:
    from pipeline.artifacts.models import write_training_curve

    rows = [{"epoch": 1, "train_loss": 2.5, "val_loss": 3.0, "lr": 0.003}, {"epoch": 2, "train_loss": 1.25, "val_loss": float("nan"), "lr": 0.001}]
    path = tmp_path / "curve.csv"
    write_training_curve(rows, path)
    with path.open() as f:
        back = list(csv.DictReader(f))
    assert [list(r) for r in back] == [["epoch", "train_loss", "val_loss", "lr"]] * 2
    assert [float(r["train_loss"]) for r in back] == [2.5, 1.25] and back[1]["val_loss"] == "nan"
    with pytest.raises(InputError, match="curve.csv: epoch row 1 lacks val_loss"):
        write_training_curve([{"epoch": 1, "train_loss": 1.0}], tmp_path / "curve.csv")
    with pytest.raises(InputError, match="row 2 is epoch 3"):
        write_training_curve([rows[0], {**rows[1], "epoch": 3}], tmp_path / "curve.csv")
