"""`ddk ingest`: a run on generated logs, and bad input ending in one line and a non-zero exit."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log


@pytest.fixture()
def logs(tmp_path):
    d = tmp_path / "logs"
    write_log(d / "a.blf", make_drive(1.0, seed=1).messages)
    write_log(d / "b.asc", make_drive(1.0, seed=2).messages)
    return d


def test_cli_ingest_writes_parquet_and_report(tmp_path, logs):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["ingest", "--logs", str(logs), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    assert (out / "a.parquet").exists() and (out / "b.parquet").exists()
    rep = json.loads((out / "report.json").read_text())
    assert rep["total"]["logs"] == 2 and rep["total"]["rows"] > 0
    assert "total" in res.output


def test_cli_bad_dbc_one_line_nonzero(tmp_path, logs):
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ nonsense\n SG_ ???\n")
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1}}))
    res = CliRunner().invoke(
        app,
        [
            "ingest",
            "--logs",
            str(logs),
            "--dbc",
            str(bad),
            "--profile",
            str(PROFILE),
            "--out",
            str(tmp_path / "o"),
            "--params",
            str(params),
        ],
    )
    assert res.exit_code == 2
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert lines[-1].startswith(f"error: {bad}: ") and "Traceback" not in res.output


def test_cli_unknown_param_is_config_error(tmp_path, logs):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"wrokers": 3}}))
    res = CliRunner().invoke(app, ["ingest", "--logs", str(logs), "--params", str(params)])
    assert res.exit_code != 0 and "wrokers" in res.output and "Traceback" not in res.output


def test_cli_missing_params_file_is_one_line_error(tmp_path, logs):
    """The one rule of every stage: a --params that does not exist is refused, never replaced by defaults."""
    missing = tmp_path / "missing.yaml"
    res = CliRunner().invoke(app, ["ingest", "--logs", str(logs), "--out", str(tmp_path / "o"), "--params", str(missing)])
    assert res.exit_code == 2
    assert [x for x in res.output.splitlines() if x.strip()] == [f"error: {missing}: params file not found"]
    assert not (tmp_path / "o").exists()
