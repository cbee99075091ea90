"""The artifacts layer's guarantees on real files and real processes.

Oracles: a writer killed with SIGKILL mid-write leaves no folder a consumer accepts;
a flipped bit in a Parquet or model file is refused (by the manifest's sha256, and
by Parquet's page checksums when the manifest was rewritten to match); of two
concurrent writers into one folder the second fails cleanly; a stale output folder
is replaced wholesale.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.artifacts.folder import MANIFEST, FolderWriter, StageFolder, lock_path, write_parquet
from pipeline.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


def _table(n: int = 5000, seed: int = 0) -> pa.Table:
    rng = np.random.default_rng(seed)
    return pa.table({"t": np.arange(n) * 0.02, "x": rng.normal(size=n), "segment": np.zeros(n, np.int32)})


def _write(out: Path, files: dict[str, pa.Table | str], stage: str = "episodes") -> None:
    with FolderWriter(out, stage) as w:
        for name, content in files.items():
            if isinstance(content, str):
                w.write_text(name, content)
            else:
                w.write_parquet(name, content, {"what": name})


def _flip_bit(path: Path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x10
    path.write_bytes(bytes(data))


def _holder(out: Path, stage: str, files: int, tmp: Path) -> subprocess.Popen:
    """A real writer in another process: opens the folder, writes `files` Parquet files, then waits to be killed."""
    ready = tmp / "ready"
    code = textwrap.dedent(
        f"""
        import time, numpy as np, pyarrow as pa
        from pathlib import Path
        from pipeline.artifacts.folder import FolderWriter
        with FolderWriter(Path({str(out)!r}), {stage!r}) as w:
            for i in range({files}):
                w.write_parquet(f"part{{i}}.parquet", pa.table({{"x": np.arange(1000.0)}}))
            Path({str(ready)!r}).write_text("ok")
            time.sleep(600)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    for _ in range(600):
        if ready.exists() or proc.poll() is not None:
            break
        time.sleep(0.05)
    assert ready.exists(), "the writer process did not start"
    return proc


def test_a_sealed_folder_round_trips_and_lists_sha256_and_rows(tmp_path: Path) -> None:
    out = tmp_path / "episodes"
    table = _table()
    _write(out, {"train.parquet": table, "report.json": '{"a": 1}\n'})
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["stage"] == "episodes"
    assert manifest["files"]["train.parquet"]["rows"] == len(table)
    assert manifest["files"]["train.parquet"]["sha256"] == hashlib.sha256((out / "train.parquet").read_bytes()).hexdigest()
    assert manifest["files"]["report.json"]["rows"] is None
    folder = StageFolder(out, "episodes")
    assert folder.read_parquet("train.parquet").equals(pq.read_table(out / "train.parquet"))
    assert folder.read_json("report.json") == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == [".episodes.lock", "episodes"]  # no temporary folder left


def test_a_folder_without_manifest_is_refused_naming_the_stage_to_rerun(tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    out.mkdir()
    pq.write_table(_table(), out / "log.parquet")
    with pytest.raises(InputError, match=r"no manifest.json.*rerun the ingest stage \(ddk ingest\)"):
        StageFolder(out, "ingest")
    with pytest.raises(InputError, match="not found; rerun the episodes stage"):
        StageFolder(tmp_path / "nothing", "episodes")


def test_a_folder_of_another_stage_is_refused(tmp_path: Path) -> None:
    _write(tmp_path / "e", {"a.json": "{}"}, stage="evaluate")
    with pytest.raises(InputError, match="written by the evaluate stage, not episodes"):
        StageFolder(tmp_path / "e", "episodes")


def test_only_listed_files_are_read(tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    _write(out, {"a.parquet": _table()}, stage="ingest")
    pq.write_table(_table(), out / "stray.parquet")  # copied in afterwards
    folder = StageFolder(out, "ingest")
    assert folder.names(".parquet") == ["a.parquet"]
    with pytest.raises(InputError, match="not listed in manifest.json"):
        folder.read_parquet("stray.parquet")


def test_a_flipped_bit_in_a_parquet_file_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "episodes"
    _write(out, {"train.parquet": _table()})
    path = out / "train.parquet"
    _flip_bit(path, path.stat().st_size // 3)  # inside the data pages
    with pytest.raises(InputError, match="content differs from its sha256 in manifest.json"):
        StageFolder(out, "episodes").read_parquet("train.parquet")
    # The second line of defence: with the manifest rewritten to match the damaged file,
    # Parquet's own page checksums still refuse it.
    m = json.loads((out / MANIFEST).read_text())
    m["files"]["train.parquet"]["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    (out / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(InputError, match="not a readable Parquet file"):
        StageFolder(out, "episodes").read_parquet("train.parquet")


def test_parquet_is_written_with_page_checksums(tmp_path: Path) -> None:
    # Oracle: pyarrow itself, reading a file with one flipped data byte: a file written without
    # checksums is silently wrong, ours is refused.
    table = _table()
    plain, ours = tmp_path / "plain.parquet", tmp_path / "ours.parquet"
    pq.write_table(table, plain, row_group_size=65536)
    write_parquet(table, ours)
    for p in (plain, ours):
        _flip_bit(p, p.stat().st_size // 3)
    assert not pq.read_table(plain, page_checksum_verification=True).equals(table)
    with pytest.raises(OSError):
        pq.read_table(ours, page_checksum_verification=True)


def test_a_stale_output_folder_is_replaced_wholesale(tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    _write(out, {f"log{i}.parquet": _table(100, i) for i in range(4)}, stage="ingest")
    _write(out, {f"log{i}.parquet": _table(100, i) for i in range(3)}, stage="ingest")
    assert sorted(p.name for p in out.iterdir()) == ["log0.parquet", "log1.parquet", "log2.parquet", MANIFEST]
    assert StageFolder(out, "ingest").names(".parquet") == ["log0.parquet", "log1.parquet", "log2.parquet"]


def test_an_exception_inside_the_writer_keeps_the_old_output(tmp_path: Path) -> None:
    out = tmp_path / "episodes"
    _write(out, {"train.parquet": _table(10)})
    before = (out / MANIFEST).read_text()
    with pytest.raises(RuntimeError), FolderWriter(out, "episodes") as w:
        w.write_text("half.json", "{")
        raise RuntimeError("the stage failed")
    assert (out / MANIFEST).read_text() == before and not (out / "half.json").exists()
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_a_killed_writer_leaves_no_folder_a_consumer_accepts(tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    proc = _holder(out, "ingest", files=3, tmp=tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    temps = [p for p in tmp_path.iterdir() if p.name.startswith(".ingested.tmp-")]
    assert len(temps) == 1 and len(list(temps[0].glob("*.parquet"))) == 3  # it had written its files
    with pytest.raises(InputError, match="not found; rerun the ingest stage"):
        StageFolder(out, "ingest")
    # the next run takes over the lock (released with the dead process) and clears the leftovers
    _write(out, {"a.parquet": _table(10)}, stage="ingest")
    assert StageFolder(out, "ingest").names() == ["a.parquet"]
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_a_killed_writer_over_an_old_output_leaves_the_old_output_whole(tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    _write(out, {"old.parquet": _table(10)}, stage="ingest")
    proc = _holder(out, "ingest", files=2, tmp=tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    folder = StageFolder(out, "ingest")  # the complete earlier output, not a mix
    assert folder.names() == ["old.parquet"] and not (out / "part0.parquet").exists()
    folder.read_parquet("old.parquet")


def test_two_concurrent_writers_the_second_fails_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "episodes"
    proc = _holder(out, "episodes", files=1, tmp=tmp_path)
    try:
        with pytest.raises(InputError, match=r"another episodes run is writing this folder \(lock .*\.episodes\.lock\)"):
            with FolderWriter(out, "episodes"):
                pass
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert lock_path(out).exists()
    _write(out, {"a.json": "{}"})  # the lock died with its holder


def test_bad_output_places_are_one_line_errors(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match="exists and is not a folder"):
        FolderWriter(f, "ingest").__enter__()
    with pytest.raises(InputError, match="is not a folder, so the output cannot go under it"):
        FolderWriter(f / "out", "ingest").__enter__()


def test_a_vcs_gitignore_in_the_output_is_carried_over_and_not_listed(tmp_path: Path) -> None:
    out = tmp_path / "evaluate"
    _write(out, {"a.json": "{}"}, stage="evaluate")
    (out / ".gitignore").write_text("/plots\n")
    _write(out, {"b.json": "{}"}, stage="evaluate")
    assert (out / ".gitignore").read_text() == "/plots\n"
    assert StageFolder(out, "evaluate").names() == ["b.json"]


def test_a_sealed_output_of_another_stage_nested_inside_is_kept(tmp_path: Path) -> None:
    # results/evaluate/replay (the replay stage's sealed folder) survives a rewrite of results/evaluate
    ev = tmp_path / "evaluate"
    _write(ev, {"metrics.json": "{}"}, stage="evaluate")
    _write(ev / "replay", {"summary.json": '{"a": 1}'}, stage="replay")
    (ev / "stray").mkdir()  # not sealed: not another stage's output, dropped with the old folder
    _write(ev, {"metrics.json": '{"b": 2}'}, stage="evaluate")
    assert StageFolder(ev / "replay", "replay").read_json("summary.json") == {"a": 1}
    assert StageFolder(ev, "evaluate").names() == ["metrics.json"] and not (ev / "stray").exists()


def test_log_writer_in_pieces_writes_the_file_write_log_writes_and_nothing_when_it_fails(tmp_path) -> None:
    """Oracle: write_log of the whole table (pyarrow's write_table), byte for byte; pieces that straddle row groups."""
    import pandas as pd

    from pipeline.artifacts.folder import PARQUET_ROW_GROUP
    from pipeline.artifacts.ingested import LogWriter, write_log

    n = 2 * PARQUET_ROW_GROUP + 1234
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(n) * 0.02, "segment": (np.arange(n) // 7000).astype(np.int32), "x": rng.normal(size=n), "y": rng.normal(size=n)}
    meta = {"log": "a.blf", "profile": "p", "longitudinal": "pedal"}
    write_log(pd.DataFrame(cols), meta, tmp_path / "whole.parquet")
    for cuts, name in (([0, 1, 50_000, 70_000, 140_000, n], "pieces"), ([0, n], "one"), ([0, 1000, 1000, 3000], "short")):
        with LogWriter(tmp_path / f"{name}.parquet", meta) as w:
            for a, b in zip(cuts[:-1], cuts[1:]):
                w.write({c: v[a:b] for c, v in cols.items()})
        assert w.rows == cuts[-1]
        if name == "short":  # under one row group: the table write_log writes of those rows
            write_log(pd.DataFrame({c: v[:3000] for c, v in cols.items()}), meta, tmp_path / "short_whole.parquet")
            assert (tmp_path / "short.parquet").read_bytes() == (tmp_path / "short_whole.parquet").read_bytes()
        else:
            assert (tmp_path / f"{name}.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes(), name
    with pytest.raises(RuntimeError, match="drive failed"):
        with LogWriter(tmp_path / "failed.parquet", meta) as w:
            w.write({c: v[: PARQUET_ROW_GROUP + 5] for c, v in cols.items()})  # one group already in the file
            raise RuntimeError("drive failed")
    assert not (tmp_path / "failed.parquet").exists()
