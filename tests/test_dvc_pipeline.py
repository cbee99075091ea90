"""The whole pipeline through the real `dvc repro`, on a small synthetic SUV.

Runs in a copy of the repository (a fresh git repo) with params shrunk so it
takes about a minute. Oracles: every stage's output exists and follows the
contracts; a second `dvc repro` runs nothing; re-running every stage with
--force reproduces the same data and model weights byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.helpers.dvc_budget import CI_BUDGET, merge

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

SMALL = merge(CI_BUDGET, {"synth": {"episodes": 5, "duration_s": 40, "workers": 1}, "ingest": {"workers": 1}})


def _run(args: list[str], cwd: Path, env: dict) -> str:
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr


def _md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def _tree_md5(root: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """md5 of every file under root, except under the sub-folders `skip`."""
    return {str(p.relative_to(root)): _md5(p) for p in sorted(root.rglob("*")) if p.is_file() and not str(p.relative_to(root)).startswith(skip)}


@pytest.fixture(scope="module")
def repo(tmp_path_factory) -> tuple[Path, dict]:
    work = tmp_path_factory.mktemp("repo")
    for item in ("pipeline", "ddk", "dvc.yaml", ".dvcignore", ".dvc/config", ".dvc/.gitignore"):
        src = ROOT / item
        dst = work / item
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    params = merge(yaml.safe_load((ROOT / "params.yaml").read_text()), SMALL)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    _run(["git", "init", "-q"], work, env)
    _run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "add", "-A"], work, env)
    _run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "init"], work, env)
    _run(["dvc", "repro"], work, env)
    return work, env


def test_every_stage_writes_its_contract(repo):
    work, _ = repo
    assert len(list((work / "data/synth/logs").rglob("*.blf"))) == 5  # clean: logs/<episode>.blf; production: logs/<drive>/<drive>.blf
    assert len(list((work / "data/ingested").glob("*.parquet"))) == 5
    for split in ("train", "val", "test"):
        assert (work / f"data/episodes/{split}.parquet").is_file()
    metrics = json.loads((work / "results/evaluate/metrics.json").read_text())
    for name in ("ddk", "wddk", "deepedmd", "lran", "edmdc", "physics", "constant_velocity"):
        assert (work / f"models/{name}/config.json").is_file()
        assert set(metrics[name]) == {"2s", "4s", "10s"}
        assert set(metrics[name]["2s"]) == {"x", "y", "yaw", "vx", "vy", "yaw_rate"}
    report = (work / "results/report/report.md").read_text()
    assert "### ddk" in report and "| 500 (10 s) |" in report
    assert json.loads((work / "results/evaluate/replay/summary.json").read_text())
    track = json.loads((work / "results/evaluate/track/metrics.json").read_text())
    assert track["plant"]["kind"] == "suv"
    # the stages that follow the data: all of them for the synthetic SUV's CAN logs
    lock = yaml.safe_load((work / "dvc.lock").read_text())["stages"]
    assert {"synth@suv", "ingest@can", "replay@can", "track@suv", "report"} <= set(lock)
    assert "ingest_csv@csv" not in lock


def test_second_repro_changes_nothing(repo):
    work, env = repo
    lock = (work / "dvc.lock").read_text()
    out = _run(["dvc", "repro"], work, env)
    assert "Running stage" not in out, out
    assert (work / "dvc.lock").read_text() == lock
    status = _run(["dvc", "status"], work, env)
    assert "up to date" in status.lower(), status


def test_forced_rerun_reproduces_data_and_weights(repo):
    work, env = repo
    # replay/ and track/ inside results/evaluate hold wall-clock latencies and solve times: not compared
    skip = ("replay/", "track/")
    before = {d: _tree_md5(work / d, skip) for d in ("data", "results/evaluate")}
    weights = {p.parent.name: _md5(p) for p in (work / "models").glob("*/weights.safetensors")}
    _run(["dvc", "repro", "--force"], work, env)
    after = {d: _tree_md5(work / d, skip) for d in ("data", "results/evaluate")}
    assert after == before
    assert {p.parent.name: _md5(p) for p in (work / "models").glob("*/weights.safetensors")} == weights
