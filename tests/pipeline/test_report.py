"""Report stage: the tables hold the metrics.json numbers; best marked; unstable eigenvalues flagged."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import save_file
from typer.testing import CliRunner

from pipeline.episodes import EpisodesConfig, run_episodes
from pipeline.errors import InputError
from pipeline.evaluate import EvaluateConfig, run_evaluate
from pipeline.report import run_report

sys.path.insert(0, str(Path(__file__).parent))  # the shared synthetic-log helper beside this file
from _synthetic_logs import CtrvOracle, CtrvWithSubsystem, make_logs  # noqa: E402

STATE = ("x", "y", "yaw", "vx", "vy", "yaw_rate")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("rep")
    make_logs(root / "in", n_logs=5, rows=200)
    run_episodes(root / "in", root / "ep", EpisodesConfig(seed=1, min_length_s=2.0, pose_horizon=20, window_steps=50,
                                                         window_stride=25, history_rows=0))
    rng = np.random.default_rng(0)
    models = {
        "ddk": CtrvWithSubsystem(bias=rng.uniform(0.01, 1, 6), subsystem_bias=rng.uniform(0.01, 1, 6),
                                 eigenvalues=np.array([0.99 + 0.05j, 0.99 - 0.05j, 1.003, 0.7])),
        "edmdc": CtrvOracle(bias=rng.uniform(0.01, 1, 6), eigenvalues=np.array([0.95, 0.9 + 0.1j, 0.9 - 0.1j])),
    }
    run_evaluate(root / "ep", models, root / "ev", EvaluateConfig(horizons=(10, 20, 50), plot_windows=1))
    mdir = root / "models" / "ddk"
    mdir.mkdir(parents=True)
    (mdir / "config.json").write_text(json.dumps({"kind": "ddk", "format_version": 1,
                                                   "training": {"epochs": 12, "wall_s": 81.5, "best_val_loss": 0.0123}}))
    save_file({"A": np.zeros((4, 4)), "B": np.zeros((4, 2)), "enc.w": np.zeros((3, 5))}, str(mdir / "weights.safetensors"))
    ingest = root / "ingest_report.json"
    ingest.write_text(json.dumps({"total": {"frames_read": 1000, "decoded": 990, "rejected": {"crc": 4, "unknown_id": 6}},
                                  "logs": {"a.blf": {"frames_read": 600, "gaps": 1}, "b.blf": {"frames_read": 400, "gaps": 0}}}))
    params = root / "params.yaml"
    params.write_text("episodes:\n  seed: 1\nevaluate:\n  horizons: [10, 20, 50]\n")
    replay = root / "replay.json"
    replay.write_text(json.dumps({"frames": 5000, "max_abs_diff_vs_offline": 0.0, "rate_hz": 812.5}))
    return {"root": root, "ev": root / "ev", "models": root / "models", "ingest": ingest, "params": params, "replay": replay}


def _table_after(md: str, heading: str, skip: int = 0) -> list[list[str]]:
    """Rows (cells) of the `skip`-th Markdown table after the line `heading`."""
    lines = md.splitlines()
    i = lines.index(heading)
    tables, cur = [], []
    for line in lines[i + 1 :]:
        if line.startswith("#") and tables:
            break
        if line.startswith("|"):
            cur.append([c.strip() for c in line.strip("|").split("|")])
        elif cur:
            tables.append(cur)
            cur = []
    if cur:
        tables.append(cur)
    t = tables[skip]
    return [t[0]] + t[2:]  # header, rows (no separator)


def _num(cell: str) -> float:
    return float(cell.strip("*"))


@pytest.fixture(scope="module")
def report(inputs: dict[str, Path]) -> str:
    path = run_report(inputs["ev"], inputs["ingest"], inputs["models"], inputs["params"], inputs["root"] / "out",
                      extras={"Replay": inputs["replay"], "Tracking": inputs["root"] / "absent.json"})
    return path.read_text()


def test_rmse_tables_equal_metrics(inputs: dict[str, Path], report: str) -> None:
    metrics = json.loads((inputs["ev"] / "metrics.json").read_text())
    assert set(metrics) == {"ddk", "ddk-subsystem", "edmdc"}
    for name, m in metrics.items():
        rows = _table_after(report, f"### {name}")
        assert rows[0][0] == "steps (20 ms)" and rows[0][1] == "x [m]" and rows[0][6] == "ψ̇ [rad/s]"
        assert [r[0] for r in rows[1:]] == ["10 (0.2 s)", "20 (0.4 s)", "50 (1 s)"]
        for r, key in zip(rows[1:], ("0.2s", "0.4s", "1s")):
            for cell, ch in zip(r[1:], STATE):
                assert _num(cell) == pytest.approx(m[key][ch]["rmse"], rel=5e-4)
        maxes = _table_after(report, f"### {name}", skip=1)
        assert _num(maxes[3][1]) == pytest.approx(m["1s"]["x"]["max_abs"], rel=5e-4)


def test_comparison_marks_the_best(inputs: dict[str, Path], report: str) -> None:
    metrics = json.loads((inputs["ev"] / "metrics.json").read_text())
    rows = _table_after(report, "### 50 (1 s)")
    names = [r[0] for r in rows[1:]]
    assert names == list(metrics)
    for j, ch in enumerate(STATE, start=1):
        best = min(metrics, key=lambda n: metrics[n]["1s"][ch]["rmse"])
        bold = [r[0] for r in rows[1:] if r[j].startswith("**")]
        assert bold == [best]


def test_eigenvalues_flagged_models_ingest_extras_provenance(inputs: dict[str, Path], report: str) -> None:
    rows = _table_after(report, "## Eigenvalues of the linear latent model")
    by = {r[0]: r for r in rows[1:]}
    assert by["ddk"][4] == "**1 unstable**" and by["edmdc"][4] == "0 (stable)"
    assert float(by["ddk"][2]) == pytest.approx(1.003)
    assert "**1.0030 (unstable)**" in report
    models = _table_after(report, "## Models")
    assert models[0][:2] == ["model", "kind"]
    row = dict(zip(models[0], models[1]))
    assert row["parameters"] == str(16 + 8 + 15) and row["training.epochs"] == "12" and row["training.wall_s"] == "81.5"
    ingest = dict((r[0], r[1]) for r in _table_after(report, "## Ingest quality")[1:])
    assert ingest["rejected.crc"] == "4" and ingest["frames_read"] == "1000"
    assert "## Replay" in report and "## Tracking" not in report
    assert "812.5" in report
    sha = hashlib.sha256(inputs["params"].read_bytes()).hexdigest()[:16]
    assert sha in report and "horizons: [10, 20, 50]" in report


def test_plots_copied_and_linked(inputs: dict[str, Path], report: str) -> None:
    out = inputs["root"] / "out"
    links = [line[line.index("](") + 2 : -1] for line in report.splitlines() if line.startswith("![")]
    assert "plots/rmse_vs_horizon.png" in links and "plots/eigenvalues.png" in links
    assert all((out / link).is_file() for link in links)


def test_missing_metrics_is_an_input_error(tmp_path: Path, inputs: dict[str, Path]) -> None:
    with pytest.raises(InputError, match="metrics.json: evaluation metrics not found"):
        run_report(tmp_path, None, None, inputs["params"], tmp_path / "out")


def test_cli(inputs: dict[str, Path], tmp_path: Path) -> None:
    from pipeline.cli import app

    res = CliRunner().invoke(app, ["report", "--evaluate", str(inputs["ev"]), "--models", str(inputs["models"]),
                                   "--params", str(inputs["params"]), "--out", str(tmp_path / "r"),
                                   "--replay", str(tmp_path / "none.json")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r" / "report.md").is_file()
