"""`ddk init` checks its flags with the config the stages build (EpisodesConfig) before it writes anything:
each bad flag is one line, exit 2, and params.yaml stays byte for byte as it was."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.cli import ddk

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def car(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("car")
    assert ddk("demo-car", "--out", d / "logs", "--log", "lap_a", "--log", "lap_b", "--duration", "20").code == 0
    assert ddk("profile", "init", "--csv", d / "logs/lap_a.csv", "--out", d / "profile.yaml").code == 0
    return d


@pytest.mark.parametrize(
    ("flags", "words"),
    [
        (["--split", "random"], "episodes.split.by: must be one of log, time, pinned, got 'random'"),
        (["--block-s", "-5"], "episodes.split.block_s: must be > 0"),
        (["--min-speed", "nan"], "episodes.min_speed: Input should be a finite number"),
        (
            ["--split", "pinned", "--train", "nosuch", "--val", "lap_a", "--test", "lap_b"],
            "--train nosuch: names none of the logs found (lap_a, lap_b)",
        ),
    ],
)
def test_a_bad_flag_is_one_line_and_writes_nothing(car: Path, tmp_path: Path, flags: list[str], words: str) -> None:
    params = tmp_path / "params.yaml"
    params.write_bytes((ROOT / "params.yaml").read_bytes())
    res = ddk("init", "--logs", car / "logs", "--profile", car / "profile.yaml", "--params", params, *flags)
    assert res.code == 2 and res.last.startswith("error: ") and words in res.last, res.describe()
    assert params.read_bytes() == (ROOT / "params.yaml").read_bytes()


def test_good_flags_are_written(car: Path, tmp_path: Path) -> None:
    import yaml

    params = tmp_path / "params.yaml"
    params.write_bytes((ROOT / "params.yaml").read_bytes())
    flags = ["--split", "pinned", "--train", "lap_*", "--val", "lap_a", "--test", "lap_b", "--min-speed", "0.5"]
    res = ddk("init", "--logs", car / "logs", "--profile", car / "profile.yaml", "--params", params, *flags)
    assert res.code == 0, res.describe()
    ep = yaml.safe_load(params.read_text())["episodes"]
    assert ep["split"]["by"] == "pinned" and ep["split"]["train"] == ["lap_*"] and ep["min_speed"] == 0.5
