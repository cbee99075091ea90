"""Bad input names its real culprit (issue 10, misleading errors): through the real CLI, each a clean error or a correct run.

Oracles: the error's file and words; for what must be accepted (a UTF-8 BOM), the rows of the same file without it.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import yaml

from ddk.baselines.constant import ConstantVelocity
from pipeline.artifacts.models import save_model
from tests.helpers import can_logs
from tests.helpers.cli import clean_error, ddk
from tests.helpers.csv_drive import write_csv_drive, write_csv_profile
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log
from tests.helpers.models import tiny_koopman

CAN_FORMATS = ("blf", "asc", "log", "trc")


@pytest.fixture()
def params(tmp_path: Path) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    return p


def ingest(tmp_path: Path, params: Path, logs: Path, *extra: str | Path):
    return ddk("ingest", "--logs", logs, "--out", tmp_path / "out", "--params", params, *extra)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
@pytest.mark.parametrize("fmt", [*CAN_FORMATS, "csv"])
def test_an_empty_log_says_it_is_empty(tmp_path: Path, params: Path, outcome, fmt: str) -> None:
    log = tmp_path / "logs" / f"a.{fmt}"
    log.parent.mkdir()
    log.write_bytes(b"")
    res = ingest(tmp_path, params, log.parent)
    clean_error(res, log, "empty file (0 bytes)")
    outcome("clean error", res)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
@pytest.mark.parametrize("fmt, words", [("asc", ("no CAN frame in it", "ASC")), ("trc", ("line 2",))])
def test_a_text_log_with_no_frame_says_so(tmp_path: Path, params: Path, outcome, fmt: str, words: tuple[str, ...]) -> None:
    log = tmp_path / "logs" / f"a.{fmt}"
    log.parent.mkdir()
    log.write_text("these are\nnot the lines\nof a CAN log\n")
    res = ingest(tmp_path, params, log.parent)
    clean_error(res, log, *words)
    outcome("clean error", res)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
@pytest.mark.parametrize("fmt, words", [("blf", ("corrupt BLF",)), ("log", ("line 1",))])
def test_a_binary_garbage_log_is_corrupt_not_missing_a_signal(tmp_path: Path, params: Path, outcome, fmt: str, words: tuple[str, ...]) -> None:
    log = tmp_path / "logs" / f"a.{fmt}"
    log.parent.mkdir()
    log.write_bytes(bytes(range(256)) * 8)
    res = ingest(tmp_path, params, log.parent)
    clean_error(res, log, *words)
    outcome("clean error", res)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
def test_a_duplicate_frame_id_blames_the_dbc(tmp_path: Path, params: Path, outcome) -> None:
    logs = tmp_path / "logs"
    write_log(logs / "a.blf", make_drive(1.0, seed=1).messages)
    dbc = tmp_path / "dup.dbc"
    dbc.write_text(DBC.read_text() + '\nBO_ 256 Dup_Msg: 8 INS\n SG_ Foo : 0|8@1+ (1,0) [0|255] "" Vector__XXX\n')
    out = ingest(tmp_path, params, logs, "--dbc", dbc)
    clean_error(out, dbc, "0x100", "defined twice", "INS_Position", "Dup_Msg")
    assert not any("Overwriting" in x for x in out.lines)  # cantools' own warning is not repeated
    outcome("clean error", out)


@pytest.mark.corpus("misleading errors: input that must be accepted (a BOM, one number standard and extended)", "run, correct rows")
def test_the_same_number_as_standard_and_extended_is_two_messages(tmp_path: Path, params: Path, outcome) -> None:
    """0x100 standard and 0x100 extended are no duplicate: the standard frames still decode as INS_Position (same rows)."""
    logs = tmp_path / "logs"
    write_log(logs / "a.blf", make_drive(1.0, seed=1).messages)
    dbc = tmp_path / "ext.dbc"  # 0x100 extended: the BO_ id with bit 31 set
    dbc.write_text(DBC.read_text() + f'\nBO_ {0x80000100} Ext_Msg: 8 INS\n SG_ Foo : 0|8@1+ (1,0) [0|255] "" Vector__XXX\n')
    for d, o in ((DBC, "o1"), (dbc, "o2")):
        res = ddk("ingest", "--logs", logs, "--out", tmp_path / o, "--params", params, "--dbc", d)
        assert res.code == 0, res.describe()
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "o1" / "a.parquet"), pd.read_parquet(tmp_path / "o2" / "a.parquet"))
    outcome("run, correct rows", res)


def _csv_params(tmp_path: Path) -> Path:
    p = tmp_path / "csv_params.yaml"
    p.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": None, "profile": str(write_csv_profile(tmp_path / "csv.yaml"))}}))
    return p


@pytest.mark.corpus("misleading errors: input that must be accepted (a BOM, one number standard and extended)", "run, correct rows")
def test_a_utf8_bom_is_accepted_and_changes_nothing(tmp_path: Path, outcome) -> None:
    params = _csv_params(tmp_path)
    plain = write_csv_drive(tmp_path / "plain" / "d.csv")
    bom = write_csv_drive(tmp_path / "bom" / "d.csv", bom=True)
    assert bom.read_bytes()[:3] == b"\xef\xbb\xbf"
    for logs, out in ((plain.parent, "o1"), (bom.parent, "o2")):
        res = ddk("ingest", "--logs", logs, "--out", tmp_path / out, "--params", params)
        assert res.code == 0, res.describe()
    a, b = pd.read_parquet(tmp_path / "o1" / "d.parquet"), pd.read_parquet(tmp_path / "o2" / "d.parquet")
    assert len(a) > 100
    pd.testing.assert_frame_equal(a, b)
    outcome("run, correct rows", res)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
def test_a_header_only_csv_says_it_has_no_rows(tmp_path: Path, outcome) -> None:
    params = _csv_params(tmp_path)
    log = write_csv_drive(tmp_path / "logs" / "d.csv")
    log.write_text(log.read_text().splitlines()[0] + "\n")
    res = ddk("ingest", "--logs", log.parent, "--out", tmp_path / "o", "--params", params)
    clean_error(res, log, "only its header")
    outcome("clean error", res)


@pytest.fixture()
def car(tmp_path: Path) -> tuple[Path, Path, Path]:
    dbc, prof = can_logs.write_files(tmp_path / "car")
    p = tmp_path / "replay_params.yaml"
    p.write_text("replay:\n  horizons: [25, 75]\n  window_stride: 60\n")
    return dbc, prof, p


def replay(car: tuple[Path, Path, Path], log: Path, out: Path, *models: Path):
    dbc, prof, params = car
    args: list[str | Path] = ["replay", log, "--dbc", dbc, "--profile", prof, "--out", out, "--params", params, "--no-live"]
    for m in models:
        args += ["--model", m]
    return ddk(*args)


@pytest.mark.corpus("misleading errors: the real culprit named", "clean error")
@pytest.mark.parametrize("content, words", [(b"", "empty file"), (b"Begin Triggerblock\nnothing\nEnd TriggerBlock\n", "no CAN frame in it")])
def test_replay_of_a_log_without_frames_is_a_clean_error(tmp_path: Path, car, outcome, content: bytes, words: str) -> None:
    log = tmp_path / "empty.asc"
    log.write_bytes(content)
    cv = tmp_path / "cv"
    save_model(ConstantVelocity(), cv, "baseline")
    res = replay(car, log, tmp_path / "s.json", cv)
    clean_error(res, log, words)
    assert not (tmp_path / "s.json").exists()
    outcome("clean error", res)


@pytest.mark.corpus("replay --model lran (a model without a subsystem)", "run, correct rows")
def test_replay_scores_a_subsystem_only_where_the_model_has_one(tmp_path: Path, car, outcome) -> None:
    """lran has no interpretable subsystem (evaluate skips it): replay skips it too, ddk's is scored."""
    import json

    log = can_logs.write_log(tmp_path / "a.log", duration_s=9.0, seed=9)
    lran, ddk_model = tiny_koopman(tmp_path / "lran", "lran"), tiny_koopman(tmp_path / "ddk", "ddk")
    res = replay(car, log, tmp_path / "s.json", lran, ddk_model)
    assert res.code == 0, res.describe()
    by_model = json.loads((tmp_path / "s.json").read_text())["windows"]["by_model"]
    assert set(by_model) == {"lran", "ddk", "ddk-subsystem"}
    assert all(v["scored"] >= 1 for v in by_model.values()), by_model
    outcome("run, correct rows", res)


@pytest.mark.corpus("config: a wrong-length or out-of-range track vector", "clean error")
@pytest.mark.parametrize(
    "values, words",
    [
        ({"mpc": {"q": [1, 1, 1, 1, 1]}}, "track.mpc.q: needs 6 entries"),
        ({"mpc": {"r": [1.0]}}, "track.mpc.r: needs 2 entries"),
        ({"mpc": {"r": [1.0, -1.0]}}, "track.mpc.r.1"),
    ],
)
def test_a_bad_mpc_vector_is_a_config_error_before_anything_runs(tmp_path: Path, outcome, values: dict, words: str) -> None:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump({"track": values}))
    res = ddk("track", "--episodes", tmp_path, "--out", tmp_path / "o", "--params", p)
    clean_error(res, p, words)
    outcome("clean error", res)
