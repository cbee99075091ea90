"""The CLI's top level: every DdkError and every OSError on a stage's files is one line and exit 2; Ctrl-C is exit 130."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest
import typer
import yaml
from typer.testing import CliRunner

from ddk.errors import ConfigError as DdkConfigError
from ddk.errors import DdkError, ModelFileError
from pipeline.cli._common import reported_errors
from pipeline.errors import ConfigError, InputError, LogFormatError, PipelineError
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log


def outcome(exc: BaseException, capsys) -> tuple[int, list[str]]:
    with pytest.raises(typer.Exit) as info:
        with reported_errors():
            raise exc
    return info.value.exit_code, capsys.readouterr().err.splitlines()


def test_one_base_for_both_packages() -> None:
    assert ConfigError is DdkConfigError and issubclass(PipelineError, DdkError) and issubclass(InputError, DdkError)
    assert issubclass(ConfigError, ValueError)  # callers that caught ValueError from a config still do
    from ddk.mpc import MpcConfigError

    assert issubclass(MpcConfigError, ConfigError)


@pytest.mark.parametrize(
    "exc, code, line",
    [
        (LogFormatError("a.blf", "truncated after 12 frames"), 2, "error: a.blf: truncated after 12 frames"),
        (ModelFileError("models/ddk/config.json", "checksum differs"), 2, "error: models/ddk/config.json: checksum differs"),
        (ConfigError("params.yaml: track.mpc.q: needs 6 entries\n(got 5)"), 2, "error: params.yaml: track.mpc.q: needs 6 entries; (got 5)"),
        (FileExistsError(errno.EEXIST, "File exists", "data/out"), 2, "error: data/out: File exists"),
        (OSError(errno.ENOSPC, "No space left on device", "data/out/a.parquet"), 2, "error: data/out/a.parquet: No space left on device"),
        (PermissionError(errno.EACCES, "Permission denied", "a", None, "b"), 2, "error: a -> b: Permission denied"),
        (OSError("pyarrow: could not write /x/y.parquet"), 2, "error: pyarrow: could not write /x/y.parquet"),
        (KeyboardInterrupt(), 130, "interrupted"),
    ],
)
def test_errors_become_one_line(exc: BaseException, code: int, line: str, capsys) -> None:
    assert outcome(exc, capsys) == (code, [line])


def test_a_bug_is_not_hidden(capsys) -> None:
    with pytest.raises(ZeroDivisionError), reported_errors():
        raise ZeroDivisionError  # not bad input: a traceback is what a developer needs


@pytest.fixture()
def params(tmp_path: Path) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    return p


@pytest.mark.parametrize("where", ["file", "under_file"])
def test_ingest_out_that_cannot_be_a_folder_is_one_line(tmp_path: Path, params: Path, where: str) -> None:
    from pipeline.cli import app

    logs = tmp_path / "logs"
    logs.mkdir()
    write_log(logs / "a.blf", make_drive(1.0, seed=1).messages)
    blocker = tmp_path / "taken"
    blocker.write_text("not a folder")
    out = blocker if where == "file" else blocker / "sub"
    res = CliRunner().invoke(app, ["ingest", "--logs", str(logs), "--out", str(out), "--params", str(params)])
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert lines[-1].startswith("error: ") and str(blocker) in lines[-1]
