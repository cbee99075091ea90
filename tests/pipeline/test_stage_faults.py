"""Fault cases of issue 10 through the real CLI on real CAN logs: kill -9 mid-ingest then rerun, two
concurrent runs into one folder, a stale folder from an earlier run, a flipped bit in an ingested Parquet.

Oracles: the next stage refuses what a killed run left (one line naming the stage to rerun) and accepts the
rerun; the second of two concurrent runs exits 2 while the first completes; an output folder holds exactly
the logs of its last run; a flipped bit is refused naming the file.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from tests.helpers.can_logs import write_files, write_log

ROOT = Path(__file__).resolve().parents[2]
EPISODES_PARAMS = "episodes:\n  seed: 1\n  min_length_s: 2.0\n  pose_horizon: 20\n  window_steps: 50\n  window_stride: 25\n"


@pytest.fixture(scope="module")
def car(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("car")
    dbc, prof = write_files(d / "car")
    logs = d / "logs"
    for i in range(8):
        write_log(logs / f"drive{i}.log", duration_s=40.0, seed=40 + i)
    (d / "params.yaml").write_text(EPISODES_PARAMS)
    return {"dir": d, "dbc": dbc, "profile": prof, "logs": logs, "params": d / "params.yaml"}


def _ingest_args(car: dict[str, Path], logs: Path, out: Path, workers: int = 1) -> list[str]:
    return ["ingest", "--logs", str(logs), "--dbc", str(car["dbc"]), "--profile", str(car["profile"]), "--out", str(out), "--workers", str(workers)]


def _spawn_ingest(car: dict[str, Path], logs: Path, out: Path, workers: int = 1) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "pipeline", *_ingest_args(car, logs, out, workers)]
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)


def _children(pid: int) -> set[int]:
    """The live child processes of `pid` (Linux /proc)."""
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has ended (only its exit status is left for its parent)


def _wait_for(pred, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert proc.poll() is None, f"ingest ended first: {proc.stderr.read() if proc.stderr else ''}"
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.01)


def _episodes(car: dict[str, Path], ingested: Path, out: Path):
    return CliRunner().invoke(app, ["episodes", "--ingested", str(ingested), "--out", str(out), "--params", str(car["params"])])


def test_kill_9_mid_ingest_leaves_nothing_episodes_accepts_and_a_rerun_recovers(car: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    proc = _spawn_ingest(car, car["logs"], out)
    _wait_for(lambda: any(tmp_path.glob(".ingested.tmp-*/*.parquet")), proc)  # mid-run: logs already written
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists()
    res = _episodes(car, out, tmp_path / "ep")
    assert res.exit_code == 2 and "ingested: not found; rerun the ingest stage (ddk ingest)" in res.output
    assert [line for line in res.output.splitlines() if line.startswith("error:")] == [res.output.strip().splitlines()[-1]]  # one line
    res = CliRunner().invoke(app, _ingest_args(car, car["logs"], out))
    assert res.exit_code == 0, res.output
    assert not list(tmp_path.glob(".ingested.tmp-*"))  # the killed run's leftovers are gone
    res = _episodes(car, out, tmp_path / "ep")
    assert res.exit_code == 0, res.output


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to see the workers")
def test_kill_9_of_the_parent_kills_its_pool_workers_and_a_rerun_works(car: dict[str, Path], tmp_path: Path) -> None:
    """Oracle: the kernel's process table. Once the stage is killed no worker of its pool is left running (an
    orphaned worker would block on its task queue for ever, or go on writing into the temporary folder)."""
    out = tmp_path / "ingested"
    proc = _spawn_ingest(car, car["logs"], out, workers=2)
    workers: set[int] = set()

    def busy() -> bool:
        workers.update(_children(proc.pid))
        return len(workers) >= 2 and any(tmp_path.glob(".ingested.tmp-*/*.parquet"))

    _wait_for(busy, proc)  # two workers exist and logs are being written
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    survivors = [w for w in workers if _alive(w)]
    for w in survivors:
        os.kill(w, signal.SIGKILL)  # never leave them running, even when the test fails
    assert not survivors, f"pool workers {survivors} outlived the killed stage"
    assert not out.exists()
    res = CliRunner().invoke(app, _ingest_args(car, car["logs"], out, workers=2))
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.glob("*.parquet")) == [f"drive{i}.parquet" for i in range(8)]
    assert _episodes(car, out, tmp_path / "ep").exit_code == 0


def test_two_concurrent_ingests_into_one_folder_the_second_fails_cleanly(car: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    first = _spawn_ingest(car, car["logs"], out)
    _wait_for(lambda: any(tmp_path.glob(".ingested.tmp-*")), first)  # it holds the lock
    # Stopped, it keeps the lock for as long as the second run takes, however loaded the machine
    # (it used to finish first now and then under load, and the second run then rightly succeeded).
    first.send_signal(signal.SIGSTOP)
    try:
        assert first.poll() is None and any(tmp_path.glob(".ingested.tmp-*")), "the first ingest finished before it could be paused"
        res = CliRunner().invoke(app, _ingest_args(car, car["logs"], out))
    finally:
        first.send_signal(signal.SIGCONT)
    assert res.exit_code == 2 and "another ingest run is writing this folder" in res.output
    assert first.wait(timeout=600) == 0
    assert sorted(p.name for p in out.glob("*.parquet")) == [f"drive{i}.parquet" for i in range(8)]
    assert _episodes(car, out, tmp_path / "ep").exit_code == 0


def test_a_stale_output_is_replaced_wholesale(car: dict[str, Path], tmp_path: Path) -> None:
    out, fewer = tmp_path / "ingested", tmp_path / "fewer"
    fewer.mkdir()
    for i in range(3):
        (fewer / f"drive{i}.log").write_bytes((car["logs"] / f"drive{i}.log").read_bytes())
    assert CliRunner().invoke(app, _ingest_args(car, car["logs"], out)).exit_code == 0
    assert CliRunner().invoke(app, _ingest_args(car, fewer, out)).exit_code == 0
    assert sorted(p.name for p in out.glob("*.parquet")) == ["drive0.parquet", "drive1.parquet", "drive2.parquet"]
    res = _episodes(car, out, tmp_path / "ep")
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "ep" / "report.json").read_text())["logs_read"] == 3


def test_a_flipped_bit_in_an_ingested_parquet_is_refused(car: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "ingested"
    assert CliRunner().invoke(app, _ingest_args(car, car["logs"], out)).exit_code == 0
    p = out / "drive3.parquet"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x08
    p.write_bytes(bytes(data))
    res = _episodes(car, out, tmp_path / "ep")
    assert res.exit_code == 2 and "drive3.parquet: content differs from its sha256 in manifest.json" in res.output


@pytest.fixture(scope="module")
def cv_model(car: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("cv")
    assert CliRunner().invoke(app, _ingest_args(car, car["logs"], d / "ingested")).exit_code == 0
    assert _episodes(car, d / "ingested", d / "ep").exit_code == 0
    res = CliRunner().invoke(app, ["baseline", "constant_velocity", "--episodes", str(d / "ep"), "--out", str(d / "cv")])
    assert res.exit_code == 0, res.output
    return d / "cv"


def _default_sigint() -> None:
    """SIGINT's default disposition in a child: a suite run as a background job ignores SIGINT, and children inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _sigint_once(cmd: list[str], cwd: Path, ready: Callable[[str], bool], what: str, wait_s: float = 0.0) -> str:
    """Run `cmd` (python -m pipeline ...) with plain progress, send one real SIGINT `wait_s` after the first stderr
    line that `ready` accepts, and return the rest of its stderr once it exited 130 (any other exit fails)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "DDK_PROGRESS": "plain"}
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            if ready(line):
                break
        else:
            raise AssertionError(f"{what} (exit {proc.wait()})")
        time.sleep(wait_s)
        proc.send_signal(signal.SIGINT)
        rest = proc.stderr.read()
        assert proc.wait(timeout=300) == 130, rest[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return rest


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child")
@pytest.mark.parametrize("wait_s", [0.0, 2.0])
def test_sigint_in_replay_after_it_started_writes_its_summary(car: dict[str, Path], cv_model: Path, tmp_path: Path, wait_s: float) -> None:
    """A real SIGINT once the replay has started (its first progress line; then 2 s into real-time sending):
    exit 130, the last line says so (after the summary's own lines), and a sealed summary of what was replayed until then, marked interrupted."""
    from pipeline.artifacts.replay import read_replay

    out = tmp_path / "replay"
    log = car["logs"] / "drive0.log"
    cmd = [sys.executable, "-m", "pipeline", "replay", str(log), "--dbc", str(car["dbc"]), "--profile", str(car["profile"])]
    cmd += ["--model", str(cv_model), "--speed", "1", "--no-live", "--out", str(out)]
    rest = _sigint_once(cmd, tmp_path, lambda line: line.startswith("replay:"), "replay ended before it started", wait_s)
    lines = [x for x in rest.splitlines() if x.strip()]
    assert "Traceback" not in rest and lines[-1] == f"interrupted: {out} covers what was replayed until then", rest[-2000:]
    result = read_replay(out)  # sealed: manifest and sha256 checked
    s = result.summary
    assert s.interrupted and (not s.logs or s.frames.sent < s.frames.read)
    assert s.frames.received <= s.frames.sent


TRAIN_PARAMS = "model:\n  K: 8\n  encoder_hidden: [8]\n  decoder_hidden: [8]\ntrain:\n  epochs: {epochs}\n  max_minutes: 30.0\n"


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a child")
def test_sigint_in_train_is_one_line_exit_130_and_leaves_the_previous_model_as_it_was(cv_model: Path, tmp_path: Path) -> None:
    """A real SIGINT deep in `ddk train` (after its first epochs: a plain progress line that reports a train loss)
    retraining into the folder of an earlier model. Oracle: exit 130, the last line `interrupted`, no traceback;
    the earlier model folder byte for byte as it was and still loads (sealed, checksums intact); no temporary
    folder left; the separate --curve file not written (nothing half-written anywhere)."""
    from pipeline.artifacts.models import load_model

    episodes, out, curve = cv_model.parent / "ep", tmp_path / "model", tmp_path / "curve.csv"
    (tmp_path / "one.yaml").write_text(TRAIN_PARAMS.format(epochs=1))
    (tmp_path / "long.yaml").write_text(TRAIN_PARAMS.format(epochs=100000))
    res = CliRunner().invoke(app, ["train", "--episodes", str(episodes), "--out", str(out), "--params", str(tmp_path / "one.yaml")])
    assert res.exit_code == 0, res.output
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    cmd = [sys.executable, "-m", "pipeline", "train", "--episodes", str(episodes), "--out", str(out), "--params", str(tmp_path / "long.yaml")]
    cmd += ["--curve", str(curve)]

    def trained_a_while(line: str) -> bool:
        return line.startswith("train ddk:") and "train loss" in line

    rest = _sigint_once(cmd, tmp_path, trained_a_while, "train ended before its first epochs were reported")
    lines = [x for x in rest.splitlines() if x.strip()]
    assert "Traceback" not in rest and lines[-1] == "interrupted", rest[-2000:]
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    load_model(out)
    assert not list(tmp_path.glob(".model.tmp-*")) and not curve.exists()
