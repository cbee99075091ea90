"""Flipped bits and truncations of stage outputs: Parquet (an ingested log, the episodes' splits and windows) and
model files (a DDK model's config.json and weights, the EDMDc and constant-velocity baselines' files), each through
the real CLI of the stage that reads it (issue 10, the corpus; issue 20: one outcome per kind of damage).

Two moments of damage:
- `after`: the folder was sealed, then its file changed on disk (bit rot, a bad copy, an edit). The manifest's
  sha256 must refuse it: a clean error naming the file and `sha256`, wherever the damage lies.
- `before`: the file was damaged before its folder was sealed (the writer's temporary folder; a file copied in by
  hand and sealed again). The manifest then agrees with the damaged bytes, so the second line of defence must
  hold, and what it is depends on where the damage lies, so each kind is placed where it does one thing:
  - a flip in a data page's values: the page checksum (every Parquet is written with them): clean error;
  - a cut: no footer where one must be: clean error;
  - a flip in a row group's row count in the footer (no page checksum covers the footer; it reads back as a
    shorter table): the manifest's row count, from the file-level count, an independent footer field: clean error;
  - a flip in the writer's name in the footer (`created_by`), which no reader uses: the data read equals the clean
    file's and the stage runs, its output equal to the clean run's;
  - for models, any flip, cut or normalisation edit: ddk's own checksum over config.json and the files beside it:
    clean error.
Never a traceback, never a run on different data. The positions are seeded: every run tries the same cases.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.artifacts.ingested import IngestedFolder
from tests.helpers.artifacts import seal
from tests.helpers.can_logs import write_files, write_log
from tests.helpers.cli import Outcome, clean_error, ddk
from tests.helpers.models import tiny_koopman

PARAMS = "episodes:\n  seed: 1\n  min_length_s: 2.0\n  pose_horizon: 20\n  window_steps: 50\n  window_stride: 25\nevaluate:\n  horizons: [25, 50]\n  plots: false\n"

# (folder, file): the stage output and one of its files
PARQUET = [("ingested", "drive0.parquet"), ("episodes", "train.parquet"), ("episodes", "test.parquet"), ("episodes", "windows.parquet")]
MODELS = [("ddk", "config.json"), ("ddk", "weights.safetensors"), ("edmdc", "config.json"), ("edmdc", "weights.safetensors"), ("cv", "config.json")]
STAGE = {"ingested": "ingest", "episodes": "episodes", "ddk": "train", "edmdc": "baseline", "cv": "baseline"}


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Real stage outputs: 6 candump logs ingested, their episodes, a tiny DDK model, the EDMDc and constant-velocity baselines."""
    d = tmp_path_factory.mktemp("stage_files")
    dbc, prof = write_files(d / "car")
    for i in range(6):
        write_log(d / "logs" / f"drive{i}.log", duration_s=20.0, seed=40 + i)
    (d / "params.yaml").write_text(PARAMS)
    w = {"dir": d, "params": d / "params.yaml", "ingested": d / "ingested", "episodes": d / "episodes"}
    cwd = os.getcwd()
    os.chdir(d)  # relative log paths: the ingested Parquet's metadata, so its footer and the seeded positions, never vary
    try:
        res = ddk("ingest", "--logs", "logs", "--dbc", dbc, "--profile", prof, "--out", w["ingested"], "--workers", "1")
    finally:
        os.chdir(cwd)
    assert res.code == 0, res.describe()
    for args in (
        ["episodes", "--ingested", w["ingested"], "--out", w["episodes"], "--params", w["params"]],
        ["baseline", "constant_velocity", "--episodes", w["episodes"], "--out", d / "cv"],
        ["baseline", "edmdc", "--episodes", w["episodes"], "--out", d / "edmdc", "--params", w["params"]],
        ["evaluate", "--episodes", w["episodes"], "--model", d / "cv", "--out", d / "evaluate", "--params", w["params"]],
    ):
        res = ddk(*cast("list[str | Path]", args))
        assert res.code == 0, res.describe()
    w |= {"cv": d / "cv", "edmdc": d / "edmdc", "ddk": tiny_koopman(d / "ddk"), "evaluate": d / "evaluate"}
    return w


def footer_span(data: bytes) -> tuple[int, int]:
    """Byte range of a Parquet file's footer (its Thrift FileMetaData), from the length before the closing magic."""
    (n,) = struct.unpack("<i", data[-8:-4])
    return len(data) - 8 - n, len(data) - 8


P_AFTER = "Parquet (ingested, episodes) sealed, then a bit flipped or the file cut -> the stage reading it"
P_BEFORE = "Parquet damaged before sealing: a flip in a page, a cut, a row group's row count -> the stage reading it"
P_UNREAD = "Parquet damaged before sealing: a flip in the footer's writer name (created_by) -> the stage reading it"
M_AFTER = "model files (DDK, baselines) sealed, then a flip, a cut or a normalisation edit -> the stage reading them"
M_BEFORE = "model files (DDK, baselines) damaged before sealing: a flip, a cut, a normalisation edit -> the stage reading them"
OUTCOME = {P_AFTER: "clean error", P_BEFORE: "clean error", P_UNREAD: "run, same data", M_AFTER: "clean error", M_BEFORE: "clean error"}


def cases() -> list[tuple[str, str, str, str, float, str]]:
    """(folder, file, when, how, where, class): `where` is a fraction of the file (of a column chunk for 'flip_page')."""
    rng = np.random.default_rng(20261217)
    out = []
    for folder, name in PARQUET:
        out += [(folder, name, "after", "flip", float(rng.uniform(0.01, 0.99)), P_AFTER) for _ in range(2)] + [
            (folder, name, "after", "cut", 0.5, P_AFTER)
        ]
        out += [(folder, name, "before", "flip_page", float(rng.uniform(0.0, 1.0)), P_BEFORE) for _ in range(3)]
        out += [(folder, name, "before", "cut", c, P_BEFORE) for c in (0.1, 0.999)]
        out += [(folder, name, "before", "flip_rows", 0.0, P_BEFORE), (folder, name, "before", "flip_created_by", 0.0, P_UNREAD)]
    for folder, name in MODELS:
        for when, cls in (("after", M_AFTER), ("before", M_BEFORE)):
            out += [(folder, name, when, "flip", float(rng.uniform(0.01, 0.99)), cls) for _ in range(2)] + [(folder, name, when, "cut", 0.7, cls)]
            if name == "config.json" and folder != "cv":  # issue 10: an edited normalisation went unnoticed (vx RMSE 3.08 -> 11.02)
                out += [(folder, name, when, "edit_normalisation", 0.0, cls)]
    return out


def edit_normalisation(data: bytes) -> bytes:
    """config.json still valid JSON, only vx's normalisation scale doubled (a hand edit, not bit rot)."""
    desc = json.loads(data)
    desc["normalisation"]["state"]["vx"]["scale"] *= 2.0
    return (json.dumps(desc, indent=2) + "\n").encode()


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        out.append((n & 0x7F) | (0x80 if n > 0x7F else 0))
        n >>= 7
        if not out[-1] & 0x80:
            return bytes(out)


def flip_row_count(data: bytes) -> bytes:
    """The one flip no page checksum sees: a bit of a row group's num_rows in the footer (one row fewer reads back)."""
    rows = pq.read_metadata(pa.BufferReader(data)).num_rows
    lo, hi = footer_span(data)
    code = varint(2 * rows)  # Thrift compact protocol: zigzag varint
    at = data.find(code, lo, hi)
    while at >= 0:
        for bit in range(1, 7):  # a set bit of the first byte: zigzag 2n -> 2n - 2^bit, fewer rows
            if not data[at] >> bit & 1:
                continue
            b = bytearray(data)
            b[at] ^= 1 << bit
            try:
                if pq.read_table(pa.BufferReader(bytes(b))).num_rows < rows:
                    return bytes(b)
            except (pa.ArrowException, OSError):
                pass
        at = data.find(code, at + 1, hi)
    raise AssertionError("no row count found in the footer")


def flip_page(data: bytes, where: float) -> bytes:
    """A bit, chosen by `where`, of the last byte of a column chunk chosen by `where`: its last data page's values, which
    the page checksum covers. Only the last byte is sure to be values: the page header before them is Thrift that no
    checksum covers, and a tiny page's values are shorter than 8 bytes (one window's dictionary indices: pyarrow 27 wrote
    that page so that the 8th byte from the chunk's end lay in its header, whose flipped bit changed nothing read)."""
    meta = pq.read_metadata(pa.BufferReader(data))
    chunks = [meta.row_group(g).column(c) for g in range(meta.num_row_groups) for c in range(meta.num_columns)]
    col = chunks[min(int(where * len(chunks)), len(chunks) - 1)]
    start = col.dictionary_page_offset if col.has_dictionary_page else col.data_page_offset
    pos = start + col.total_compressed_size - 1
    b = bytearray(data)
    b[pos] ^= 1 << (int(where * 1e6) % 8)
    return bytes(b)


def flip_created_by(data: bytes) -> bytes:
    """A letter of the footer's writer name (`parquet-cpp-arrow version ...`) in the other case: nothing reads it."""
    lo, hi = footer_span(data)
    at = data.find(b"parquet-cpp-arrow", lo, hi)
    assert at >= 0, "no created_by in the footer"
    b = bytearray(data)
    b[at] ^= 0x20  # 'p' -> 'P'
    return bytes(b)


def damage(data: bytes, how: str, where: float) -> bytes:
    if how == "flip_rows":
        return flip_row_count(data)
    if how == "flip_page":
        return flip_page(data, where)
    if how == "flip_created_by":
        return flip_created_by(data)
    if how == "edit_normalisation":
        return edit_normalisation(data)
    if how == "cut":
        return data[: int(where * len(data))]
    pos = min(int(where * len(data)), len(data) - 1)
    b = bytearray(data)
    b[pos] ^= 1 << (int(where * 1e6) % 8)
    return bytes(b)


def consumer(w: dict[str, Path], folder: Path, name: str, out: Path) -> Outcome:
    """The real CLI of the stage that reads `name` of a copy of a stage output in `folder`."""
    params = ("--params", w["params"])
    if name.endswith(".parquet") and folder.name == "ingested":
        return ddk("episodes", "--ingested", folder, "--out", out, *params)
    if name == "train.parquet":
        return ddk("baseline", "constant_velocity", "--episodes", folder, "--out", out)
    if name.endswith(".parquet"):
        return ddk("evaluate", "--episodes", folder, "--model", w["cv"], "--out", out, *params)
    return ddk("evaluate", "--episodes", w["episodes"], "--model", folder, "--out", out, *params)


def read_back(folder: Path, name: str) -> pd.DataFrame:
    """What the stage reads of `name`: through the artifacts layer, as the stage does."""
    if folder.name == "ingested":
        return IngestedFolder(folder).read_log(name.removesuffix(".parquet"))[0]
    if name == "windows.parquet":
        return EpisodesFolder(folder).windows()
    return EpisodesFolder(folder).split(name.removesuffix(".parquet"))


def _id(v: object) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


@pytest.mark.parametrize(
    "folder, name, when, how, where",
    [pytest.param(*c[:5], marks=pytest.mark.corpus(c[5], OUTCOME[c[5]]), id="-".join(map(_id, c[:5]))) for c in cases()],
)
def test_a_damaged_stage_file_has_the_one_outcome_its_damage_calls_for(
    world, tmp_path: Path, outcome, declared: str, folder: str, name: str, when: str, how: str, where: float
) -> None:
    copy = tmp_path / folder
    shutil.copytree(world[folder], copy)
    target = copy / name
    clean = target.read_bytes()
    bad = damage(clean, how, where)
    assert bad != clean
    target.write_bytes(bad)
    if when == "before":
        seal(copy, STAGE[folder])  # the manifest agrees with the damaged bytes
    res = consumer(world, copy, name, tmp_path / "out")
    if declared == "clean error":
        clean_error(res, target, *(("sha256",) if when == "after" else ()))
        return outcome("clean error", res)
    # A damage that changes nothing read runs: the data the stage read is the clean file's, and so is its output.
    assert res.code == 0, res.describe()
    assert res.exception is None or isinstance(res.exception, SystemExit), res.describe()
    pd.testing.assert_frame_equal(read_back(copy, name), read_back(world[folder], name))
    assert pq.read_table(pa.BufferReader(bad)).equals(pq.read_table(pa.BufferReader(clean)))
    same_output(world, folder, name, tmp_path / "out")
    return outcome("run, same data", res)


def same_output(w: dict[str, Path], folder: str, name: str, out: Path) -> None:
    """The stage's output equals its output from the clean file (constant velocity reads train.parquet but fits nothing)."""
    if folder == "ingested":
        for split in ("train.parquet", "val.parquet", "test.parquet", "windows.parquet"):
            pd.testing.assert_frame_equal(read_back(out, split), read_back(w["episodes"], split))
    elif name != "train.parquet":
        assert (out / "metrics.json").read_text() == (w["evaluate"] / "metrics.json").read_text()
