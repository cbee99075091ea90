"""One rule for --params in every stage command (pipeline.config.resolve_params), tested per command.

- `--params FILE` given: FILE must exist and parse, else one line naming FILE (exit 2);
- no `--params`: ./params.yaml if it exists (a typo in it is then the error), else the built-in
  defaults, said in one line.

Oracle: the error line names the params file the rule picked (or "built-in defaults"); each command
is given inputs that do not exist, so nothing runs past reading its params.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.cli import clean_error, ddk

DEFAULTS_LINE = "no --params and no ./params.yaml: using the built-in defaults"


def commands(tmp: Path) -> dict[str, list[str | Path]]:
    """Each stage command with inputs that do not exist (the params are read first)."""
    missing, out = tmp / "nothing_here", tmp / "out"
    return {
        "synth": ["synth", "--out", out, "--format", "mp3"],  # mp3: stops before simulating, whichever params
        "ingest": ["ingest", "--logs", missing, "--out", out],
        "episodes": ["episodes", "--ingested", missing, "--out", out],
        "train": ["train", "--episodes", missing, "--out", out],
        "baseline": ["baseline", "edmdc", "--episodes", missing, "--out", out],
        "evaluate": ["evaluate", "--episodes", missing, "--model", missing, "--out", out],
        "replay": ["replay", missing, "--dbc", missing, "--profile", missing, "--model", missing, "--out", out],
        "track": ["track", "--episodes", missing, "--out", out],
        "report": ["report", "--evaluate", missing, "--out", out],
    }


STAGES = list(commands(Path(".")))


@pytest.mark.parametrize("stage", STAGES)
def test_a_given_params_file_must_exist(stage: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text("{}\n")  # present, but --params names another file
    given = tmp_path / "missing.yaml"
    clean_error(ddk(*commands(tmp_path)[stage], "--params", given), given, "params file not found")


@pytest.mark.parametrize("stage", STAGES)
def test_a_given_params_file_is_read_and_checked(stage: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    given = tmp_path / "mine.yaml"
    given.write_text("evalaute: {}\n")
    clean_error(ddk(*commands(tmp_path)[stage], "--params", given), given, "unknown section(s) evalaute")


@pytest.mark.parametrize("stage", STAGES)
def test_without_params_the_working_folder_params_yaml_is_read(stage: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text("evalaute: {}\n")
    out = ddk(*commands(tmp_path)[stage])
    clean_error(out, "params.yaml", "unknown section(s) evalaute")
    assert not any(DEFAULTS_LINE in x for x in out.lines), out.describe()


@pytest.mark.parametrize("stage", STAGES)
def test_without_params_and_params_yaml_the_defaults_are_used_and_said(stage: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = ddk(*commands(tmp_path)[stage])
    assert out.code == 2, out.describe()  # the inputs do not exist
    assert any(DEFAULTS_LINE in x for x in out.lines), out.describe()
    assert out.last.startswith("error: ") and "params file" not in out.last and "unknown section" not in out.last, out.describe()  # about the inputs
