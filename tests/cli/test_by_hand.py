"""Stages typed by hand inside a project: the params file's `pipeline:` section (what `dvc repro` runs) does not
stop a command given explicit paths; under DVC (DVC_STAGE set, as DVC sets it for every stage command) a real
contradiction is still the one-line error.

Oracle: the commands' own outputs exist and are read back by the next command (the episodes stage reads what the
hand-run ingest wrote); the refusals are the plan's one-line errors naming params.yaml.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from tests.helpers.cli import clean_error, ddk

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A project whose params.yaml is the shipped one (its pipeline: the synthetic SUV's), synth made small."""
    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    params["synth"].update({"episodes": 2, "duration_s": 20.0, "workers": 1})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DVC_STAGE", raising=False)
    return tmp_path


def test_synth_by_hand_writes_elsewhere(project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = ddk("synth", "--out", "elsewhere")
    assert out.code == 0, out.describe()
    assert len(list((project / "elsewhere/logs").iterdir())) == 2
    shutil.rmtree(project / "elsewhere")
    monkeypatch.setenv("DVC_STAGE", "synth@suv")  # the same command as dvc.yaml's stage would be a contradiction
    clean_error(ddk("synth", "--out", "elsewhere"), "params.yaml", "pipeline.synth is [suv]", "not the synthetic SUV's")
    assert not (project / "elsewhere").exists()


def test_csv_ingest_and_episodes_by_hand(project: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    made = ddk("demo-car", "--out", "mycar", "--log", "a", "--log", "b", "--log", "c", "--duration", "40")
    assert made.code == 0, made.describe()
    drafted = ddk("profile", "init", "--csv", "mycar/a.csv", "--out", "mycar/profile.yaml")
    assert drafted.code == 0, drafted.describe()
    ingested = ddk("ingest", "--logs", "mycar", "--profile", "mycar/profile.yaml", "--out", "ing")
    assert ingested.code == 0, ingested.describe()
    assert sorted(p.name for p in (project / "ing").glob("*.parquet")) == ["a.parquet", "b.parquet", "c.parquet"]
    episodes = ddk("episodes", "--ingested", "ing", "--out", "eps")
    assert episodes.code == 0, episodes.describe()
    assert {"train.parquet", "val.parquet", "test.parquet"} <= {p.name for p in (project / "eps").iterdir()}

    monkeypatch.setenv("DVC_STAGE", "ingest@can")  # inside `dvc repro` the default plan contradicts CSV logs
    clean_error(
        ddk("ingest", "--logs", "mycar", "--profile", "mycar/profile.yaml", "--out", "ing2", "--params", "params.yaml"),
        "params.yaml",
        "ingest.logs are CSV tables but pipeline.can is [can]",
    )
    assert not (project / "ing2").exists()
