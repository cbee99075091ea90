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


def test_a_cut_reject_table_says_how_much_is_left_out_and_where(tmp_path):
    """40 IDs the DBC does not know, message i sent i + 1 times: the terminal table shows the 30 with most rejects
    and says the other 10 (1 + ... + 10 = 55 frames) are in report.json, which holds all 40."""
    import can

    drive = make_drive(1.0, seed=1).messages
    t0 = drive[0].timestamp
    extra = [
        can.Message(timestamp=t0 + 0.001 * k, arbitration_id=0x600 + i, is_extended_id=False, data=b"\0" * 8) for i in range(40) for k in range(i + 1)
    ]
    write_log(tmp_path / "logs/a.blf", sorted(drive + extra, key=lambda m: m.timestamp))
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["ingest", "--logs", str(tmp_path / "logs"), "--out", str(out), "--params", str(params)])
    assert res.exit_code == 0, res.output
    by_msg = json.loads((out / "report.json").read_text())["total"]["rejected_by_message"]
    assert len(by_msg) == 40 and sum(sum(v.values()) for v in by_msg.values()) == sum(range(1, 41))
    line = f"(the 30 of 40 messages with the most rejects; 10 more, 55 frames, in {out / 'report.json'} under total.rejected_by_message)"
    assert line in " ".join(res.output.split())
    assert "0x627" in res.output and "0x609" not in res.output  # the most rejected shown, the least left out
