"""The DDK-MPC export: the file round-trips, and the C step (DAQP's C library) reproduces the Python
controller's first moves on recorded states to 1e-9 (the oracle: ddk.mpc.DdkTracker.step itself).

DAQP's C sources come from its sdist (MIT): the file named by DDK_DAQP_SDIST, else `pip download`
into a temporary folder; without either (no network) the C test is skipped, saying so.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

from ddk.export.mpc import export_mpc, fixed_qp, read_mpc, write_mpc
from ddk.model import load
from ddk.mpc import DdkTracker, LatentModel, MpcSettings, fit_readout
from ddk.mpc_linearised import KinematicTracker, Nominal
from tests.helpers.models import tiny_koopman

C_SOURCE = Path(__file__).resolve().parents[3] / "ddk" / "export" / "c" / "mpc_step.c"
N_P = 12
U_PHYS = ((-7.0, -1.0), (7.0, 1.0))  # steering wheel [rad], pedal


def _tracker(model, anchor: bool, least_squares: bool) -> DdkTracker:
    encode = lambda s: model.encode(np.asarray(s)[None, None, :])[0]  # noqa: E731 (as pipeline.track.controllers builds it)
    C = d = None
    if least_squares:  # a read-out fitted on latents of random states, as track fits C_ls on rolled-out windows
        rng = np.random.default_rng(4)
        S = rng.normal(size=(400, 6))
        C, d = fit_readout(model.encode(S[:, None, :]), S + 0.1 * rng.normal(size=S.shape))
    latent = LatentModel(A=model.A, B=model.B, m=6, encode=encode, C=C, d=d)
    # weights small enough that the untrained model's moves stay inside the bounds on most steps (bounds active on some)
    cfg = MpcSettings(
        q=(1.0, 1.0, 1.0, 0.1, 0.1, 0.1), r=(30.0, 30.0), u_min=(-3.0, -1.0), u_max=(3.0, 1.0), du_min=(-0.2, -0.2), du_max=(0.2, 0.2)
    ).with_horizon(N_P)
    return DdkTracker(latent, model.normalisation, cfg, u_phys_min=U_PHYS[0], u_phys_max=U_PHYS[1], anchor=anchor)


def _recorded(tracker: DdkTracker, steps: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Lines of (state, reference, u_prev) and the controller's moves: a car on a circle, the
    reference ahead of it, u_prev the move before (the warm-started closed loop's inputs)."""
    rng = np.random.default_rng(9)
    t = np.arange(steps + N_P + 1) * 0.02
    R, v = 30.0, 10.0
    path = np.column_stack(
        [R * np.sin(v * t / R), R * (1 - np.cos(v * t / R)), v * t / R + 3.0, np.full_like(t, v), np.zeros_like(t), np.full_like(t, v / R)]
    )
    lines, moves, u = [], [], np.zeros(2)
    for k in range(steps):
        state = path[k] + rng.normal(0, [0.3, 0.3, 0.05, 0.5, 0.1, 0.02])
        ref = path[k + 1 : k + 1 + N_P]
        lines.append(np.concatenate([state, ref.ravel(), u]))
        u, _ = tracker.step(state, ref, u)
        moves.append(u)
    return np.array(lines), np.array(moves)


def test_the_file_round_trips_and_refuses_damage(tmp_path: Path) -> None:
    model = load(tiny_koopman(tmp_path / "m", input_lag_s=()))
    arrays = fixed_qp(_tracker(model, False, True), model)
    path = write_mpc(arrays, tmp_path / "mpc.bin")
    back = read_mpc(path)
    assert back.keys() == arrays.keys() and all(np.array_equal(back[k], arrays[k]) for k in arrays)
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(ValueError, match="truncated"):
        read_mpc(path)


def test_a_relinearising_tracker_is_refused(tmp_path: Path) -> None:
    model = load(tiny_koopman(tmp_path / "m", input_lag_s=()))
    base = _tracker(model, False, True)
    kin = KinematicTracker(base.model, model.normalisation, base.solver.problem.config, Nominal(), dt=0.02)
    with pytest.raises(ValueError, match="not fixed"):
        fixed_qp(kin, model)


@pytest.fixture(scope="module")
def mpc_step(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("no gcc")
    work = tmp_path_factory.mktemp("daqp")
    sdist = os.environ.get("DDK_DAQP_SDIST")
    if not sdist:
        got = subprocess.run(
            [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary", ":all:", "daqp==0.11.0", "-d", str(work)], capture_output=True
        )
        found = sorted(work.glob("daqp-*.tar.gz"))
        if got.returncode != 0 or not found:
            pytest.skip("DAQP's sdist not available (no network and no DDK_DAQP_SDIST)")
        sdist = str(found[0])
    with tarfile.open(sdist) as tar:
        tar.extractall(work, filter="data")
    csrc = next(work.glob("daqp-*/csrc"))
    exe = work / "mpc_step"
    subprocess.run(
        ["gcc", "-O2", "-I", str(csrc / "include"), str(C_SOURCE), *map(str, sorted((csrc / "src").glob("*.c"))), "-lm", "-o", str(exe)], check=True
    )
    return exe


@pytest.mark.parametrize(("anchor", "least_squares"), [(False, True), (True, True), (False, False)])
def test_the_c_step_reproduces_the_python_first_moves(tmp_path: Path, mpc_step: Path, anchor: bool, least_squares: bool) -> None:
    model = load(tiny_koopman(tmp_path / "m", input_lag_s=()))
    tracker = _tracker(model, anchor, least_squares)
    path = export_mpc(tracker, model, tmp_path / "mpc.bin")
    lines, moves = _recorded(_tracker(model, anchor, least_squares))
    text = "\n".join(" ".join(repr(float(v)) for v in line) for line in lines)
    out = subprocess.run([str(mpc_step), str(path)], input=text, capture_output=True, text=True, check=True).stdout.split("\n")[:-1]
    got = np.array([[float(v) for v in row.split()] for row in out])
    assert got.shape == (len(moves), 3) and np.all(got[:, 2] > 0)  # every step solved
    err = np.abs(got[:, :2] - moves).max()
    print(f"largest |C - Python| first move: {err:.3g}")
    assert err <= 1e-9, err
    assert np.abs(np.diff(moves, axis=0)).max() > 1e-3  # the moves differ from step to step: a test that can fail
