"""Distributed data parallel training: 2 real gloo ranks under torchrun take the steps 1 process takes.

Oracle: the single-process run on the same seed. Every rank draws the same full
batch and trains on its half; DDP averages the half-batch gradients, which is the
full-batch gradient (the losses are batch means), so the weights agree up to
float summation order.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests.ddk.test_train import _tiny_run

ROOT = Path(__file__).resolve().parents[2]  # the rank script imports the same helper (tests.ddk.test_train) from here

RANK_SCRIPT = """
import os, torch
from tests.ddk.test_train import _tiny_run
torch.set_num_threads(1)
res = _tiny_run("ddk", epochs=2, batch_size=16)
rank = int(os.environ["RANK"])
assert res.summary["world_size"] == int(os.environ["WORLD_SIZE"])
assert res.summary["batch_per_rank"] == 16 // int(os.environ["WORLD_SIZE"])  # the work is split, not repeated
torch.save(res.predictor.net.state_dict(), {out!r} + f"/rank{{rank}}.pt")
torch.save([r["train_loss"] for r in res.history], {out!r} + f"/curve{{rank}}.pt")
"""


@pytest.mark.skipif(not torch.distributed.is_available() or not torch.distributed.is_gloo_available(), reason="no gloo")
def test_two_ranks_under_torchrun_equal_one_process(tmp_path, monkeypatch):
    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(k, raising=False)
    torch.set_num_threads(1)
    single = _tiny_run("ddk", epochs=2, batch_size=16)
    script = tmp_path / "rank.py"
    script.write_text(RANK_SCRIPT.format(out=str(tmp_path)))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0, r1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    ref = single.predictor.net.state_dict()
    for k in ref:
        torch.testing.assert_close(r0[k], r1[k], rtol=0, atol=0)  # DDP keeps the ranks identical
        torch.testing.assert_close(r0[k], ref[k], rtol=1e-4, atol=1e-5)
    assert torch.load(tmp_path / "curve0.pt") == pytest.approx([r["train_loss"] for r in single.history], rel=1e-4)
