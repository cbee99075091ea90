"""Flipped bits and truncations of every CAN log format, through the real `ddk ingest` (issue 10, the corpus).

Each case ends in one of the two outcome classes (tests.helpers.cli):
- a clean error: exit 2, one line naming the damaged file;
- a run that keeps what is good: exit 0, every frame read accounted for (decoded or rejected by reason), and the
  damage local: the rows also in the clean run's output equal it except near the damage (a flipped payload
  bit changes what one frame says; nothing else may move).
The oracle is the same log ingested undamaged. The positions are seeded: every run tries the same cases.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from tests.helpers.cli import clean_error, ddk
from tests.helpers.drive import DBC, PROFILE, make_drive, write_log

FORMATS = ("blf", "asc", "log", "trc")
FLIPS = 4  # seeded bit flips per format
CUTS = (0.05, 0.5, 0.93)  # truncations, as fractions of the file
LOCAL_ROWS = 25  # rows (0.5 s) a damaged frame may change: interpolation reaches one message period either side


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[bytes, pd.DataFrame, Path]]:
    """Per format: the log's bytes, its clean ingest, and the params file."""
    root = tmp_path_factory.mktemp("corpus")
    params = root / "params.yaml"
    params.write_text(yaml.safe_dump({"ingest": {"workers": 1, "dbc": str(DBC), "profile": str(PROFILE)}}))
    messages = make_drive(3.0, seed=5).messages
    out = {}
    for fmt in FORMATS:
        log = write_log(root / fmt / f"drive.{fmt}", messages)
        res = ddk("ingest", "--logs", log, "--out", root / f"out_{fmt}", "--params", params)
        assert res.code == 0, res.describe()
        out[fmt] = (log.read_bytes(), pd.read_parquet(root / f"out_{fmt}" / "drive.parquet"), params)
    return out


def cases() -> list[tuple[str, str, float]]:
    rng = np.random.default_rng(20261216)
    out = [(fmt, "cut", c) for fmt in FORMATS for c in CUTS]
    out += [(fmt, "flip", float(rng.uniform(0.02, 0.98))) for fmt in FORMATS for _ in range(FLIPS)]
    return out


def damaged(data: bytes, how: str, where: float, seed: int) -> bytes:
    pos = int(where * len(data))
    if how == "cut":
        return data[:pos]
    b = bytearray(data)
    b[pos] ^= 1 << (seed % 8)
    return bytes(b)


def _accounted(report: dict) -> None:
    (log,) = report["logs"]
    assert log["frames_read"] == log["frames_decoded"] + sum(log["rejected"].values()), log


def _local(got: pd.DataFrame, want: pd.DataFrame) -> None:
    """Rows at grid times both runs have are equal, except at most LOCAL_ROWS of them."""
    both = got.merge(want, on="t", suffixes=("", "_clean"))
    chans = [c for c in want.columns if c not in ("t", "segment")]
    differ = np.zeros(len(both), bool)
    for c in chans:
        differ |= ~np.isclose(both[c].to_numpy(), both[f"{c}_clean"].to_numpy(), rtol=0, atol=1e-9, equal_nan=True)
    assert int(differ.sum()) <= LOCAL_ROWS, (int(differ.sum()), len(both))


@pytest.mark.corpus("bit flips and truncations of CAN logs (BLF, ASC, candump, TRC) -> ingest")
@pytest.mark.parametrize("fmt, how, where", cases(), ids=lambda v: f"{v:.3f}" if isinstance(v, float) else str(v))
def test_damaged_log_is_a_clean_error_or_keeps_what_is_good(tmp_path: Path, clean, outcome, fmt: str, how: str, where: float) -> None:
    data, want, params = clean[fmt]
    log = tmp_path / "logs" / f"drive.{fmt}"
    log.parent.mkdir()
    log.write_bytes(damaged(data, how, where, seed=int(where * 1e6)))
    res = ddk("ingest", "--logs", log.parent, "--out", tmp_path / "out", "--params", params)
    if res.code != 0:
        clean_error(res, log)
        outcome("clean error", res)
        return
    assert res.exception is None or isinstance(res.exception, SystemExit), res.describe()
    _accounted(json.loads((tmp_path / "out" / "report.json").read_text()))
    _local(pd.read_parquet(tmp_path / "out" / "drive.parquet"), want)
    outcome("run, rejects counted", res)
