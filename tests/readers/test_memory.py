"""Bounded memory: a log far larger than the chunk is read chunk by chunk in bounded memory, with the frames of the
whole read; the whole read of the same file, measured the same way, needs many times more (so the bound is seen,
not assumed).

Peak RSS is measured in a fresh subprocess (VmHWM, the kernel's high-water mark of its address space), as growth over the same
process's high-water mark after a warm-up read of a tiny log (imports, lazy tables, the inflate library). The fast
readers' parse blocks are set small (TEXT_BLOCK / BLF_BLOCK) so that a CI-sized log is many blocks long; the oracle
is what the writer wrote (frame count, ID and byte sums, first and last timestamp). No wall-clock assert.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.readers import concat, iter_can_log, read_can_log
from pipeline.readers.frames import frame_differences
from tests.helpers.reader_fixtures import big_blf, big_candump, mixed_messages, write

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import json, re, sys
import numpy as np

def hwm():  # this process's peak RSS [bytes] (VmHWM: per address space; ru_maxrss would carry the parent's across exec)
    return int(re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1)) * 1024

from pipeline.readers import ReadStats, iter_can_log, read_can_log
from pipeline.readers.fast import blf, candump
path, tiny, chunk, block, whole = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5] == "whole"
candump.TEXT_BLOCK = blf.BLF_BLOCK = block
read_can_log(tiny)  # warm-up: imports, tables, libdeflate
base = hwm()
out = {"frames": 0, "id_sum": 0, "byte_sum": 0, "first": None, "last": None, "chunks": 0, "max_chunk": 0}
if whole:
    frames, stats = read_can_log(path)
    batches = [frames]
    del frames
else:
    stats = ReadStats()
    batches = iter_can_log(path, chunk_frames=chunk, stats=stats)
for b in batches:
    out["frames"] += len(b); out["chunks"] += 1; out["max_chunk"] = max(out["max_chunk"], len(b))
    out["id_sum"] += int(b.arbitration_id.sum(dtype=np.int64))
    out["byte_sum"] += int(b.data[:, :8].sum(dtype=np.int64))
    out["first"] = float(b.timestamp[0]) if out["first"] is None else out["first"]
    out["last"] = float(b.timestamp[-1])
    del b
out.update(growth=hwm() - base, reader=stats.reader, fallback=stats.fallback)
print(json.dumps(out))
"""

N_FRAMES = 600_000
CHUNK = 10_000
BLOCK = 256 * 1024


def measure(path: Path, tiny: Path, whole: bool) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(path), str(tiny), str(CHUNK), str(BLOCK), "whole" if whole else "chunks"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"},
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module", params=["blf", "log"])
def big_log(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp("big")
    path = folder / f"big.{request.param}"
    oracle = (big_blf if request.param == "blf" else big_candump)(path, N_FRAMES, seed=1)
    tiny = write(mixed_messages(20, seed=2), folder / f"tiny.{request.param}")
    return path, tiny, oracle


def test_chunked_read_is_bounded_and_whole_is_not(big_log):
    path, tiny, want = big_log
    chunked, whole = measure(path, tiny, whole=False), measure(path, tiny, whole=True)
    print(
        f"{path.name}: {want['file_bytes'] / 2**20:.1f} MiB, {want['frames']:,} frames; peak RSS growth chunked {chunked['growth'] / 2**20:.1f} MiB, whole {whole['growth'] / 2**20:.1f} MiB"
    )
    for got in (chunked, whole):
        assert got["reader"] == "fast" and got["fallback"] is None
        assert (got["frames"], got["id_sum"], got["byte_sum"]) == (want["frames"], want["id_sum"], want["byte_sum"])
        assert got["first"] == pytest.approx(want["first"], abs=1e-6) and got["last"] == pytest.approx(want["last"], abs=1e-6)
    assert chunked["chunks"] == N_FRAMES // CHUNK and chunked["max_chunk"] == CHUNK
    # the frames themselves: >= 8 B time + 4 B ID + 8 B payload each, 12 MB for 600k; the whole read holds them all
    frames_bytes = N_FRAMES * 20
    assert whole["growth"] > frames_bytes, whole
    # chunked: a few chunks of 10k frames and parse blocks of 256 KiB, whatever the file's length
    assert chunked["growth"] < 8 * 2**20, chunked
    assert chunked["growth"] < whole["growth"] / 3, (chunked, whole)


def test_chunked_read_equals_whole_read_on_the_big_log(big_log, monkeypatch):
    from pipeline.readers.fast import blf, candump

    path, _, want = big_log
    monkeypatch.setattr(candump, "TEXT_BLOCK", BLOCK)
    monkeypatch.setattr(blf, "BLF_BLOCK", BLOCK)
    whole, stats = read_can_log(path)
    assert len(whole) == want["frames"] and stats.reader == "fast"
    chunks = list(iter_can_log(path, chunk_frames=CHUNK * 7 + 3))
    assert all(len(c) == CHUNK * 7 + 3 for c in chunks[:-1])
    assert frame_differences(concat(chunks), whole) == []
    assert np.all(np.diff(whole.timestamp) > 0)
