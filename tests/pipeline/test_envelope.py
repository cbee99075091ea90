"""The training envelope (issue 26): pinned splits whose test data lie outside (train slow, test fast), inside, or
partly outside what training saw; the shares, ranges and inside/outside RMSE against the fixtures' construction,
and the report's section and finding."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.artifacts.episodes import EpisodesFolder
from pipeline.artifacts.evaluation import read_evaluation
from pipeline.channels import DT
from pipeline.episodes.envelope import Box, windows_outside
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from pipeline.errors import InputError
from pipeline.evaluate import EvaluateConfig, run_evaluate
from pipeline.report import run_report
from tests.helpers.ingested import CtrvOracle, arc, seal_ingested, write_log

TRAIN_SPEEDS = ((4.0, 0.2), (5.0, -0.2)), ((7.0, 0.2), (8.0, -0.2))  # two train logs of two (vx, yaw rate) segments
ROWS = 240
CFG = EvaluateConfig(horizons=(10, 20, 50), batch_size=16, plot_windows=0, plots=False)
MOSTLY = "lies mostly outside what the model saw in training"


def _segment(vx: float, r: float, rows: int, steer: float, pedal: float, seed: int) -> pd.DataFrame:
    """A CTRV arc whose controls are sinusoids of amplitude steer, pedal (several periods: the box is known)."""
    seg = arc(rows, x0=10.0 * seed, y0=-5.0 * seed, yaw0=0.3 * seed, vx=vx, vy=0.0, r=r)
    t = DT * np.arange(rows)
    seg["steer"] = steer * np.sin(2 * np.pi * t / 1.2 + seed)
    seg["pedal"] = pedal * np.cos(2 * np.pi * t / 1.6 + seed)
    return seg


def _episodes(root: Path, test_logs: dict[str, list[tuple[float, int]]]) -> Path:
    """Train on TRAIN_SPEEDS (controls at full amplitude), test on `test_logs` (log -> [(vx, rows)], straight,
    controls at a third of the training's): the test leaves the training box only where its speed does."""
    folder = root / "in"
    for i, train in enumerate(TRAIN_SPEEDS):
        write_log(folder / f"train_{i}.parquet", [_segment(v, r, ROWS, 0.3, 0.5, 2 * i + k) for k, (v, r) in enumerate(train)], seal=False)
    write_log(folder / "val_0.parquet", [_segment(6.0, 0.1, ROWS, 0.3, 0.5, 9)], seal=False)
    for name, segs in test_logs.items():
        write_log(folder / f"{name}.parquet", [_segment(v, 0.0, n, 0.1, 0.15, 20 + k) for k, (v, n) in enumerate(segs)], seal=False)
    seal_ingested(folder)
    split = {"by": "pinned", "train": ["train_*"], "val": ["val_*"], "test": ["test_*"]}
    cfg = EpisodesConfig(seed=2, min_length_s=1.0, pose_horizon=20, window_steps=50, window_stride=20, history_rows=0, split=split)
    run_episodes(folder, root / "ep", cfg)
    return root / "ep"


class SlowVx(CtrvOracle):
    """Exact but for vx, predicted 10 % low: a window's vx RMSE is 0.1 * its (constant) speed, every other channel 0."""

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        out = super().predict(states, controls)
        out[..., 3] *= 0.9
        return out


def _window_speeds(ep: Path) -> np.ndarray:
    """Each stored test window's speed (its episode's constant vx), in window order."""
    folder = EpisodesFolder(ep)
    vx = folder.split("test").groupby("episode")["vx"].first()
    return vx.loc[folder.windows("test")["episode"]].to_numpy()


def _run(root: Path, test_logs: dict[str, list[tuple[float, int]]]) -> tuple[Path, dict, str]:
    ep = _episodes(root, test_logs)
    run_evaluate(ep, {"slow_vx": SlowVx(), "exact": CtrvOracle()}, root / "ev", CFG)
    md = run_report(root / "ev", None, None, None, root / "rep").read_text()
    return ep, json.loads((root / "ev" / "envelope.json").read_text()), md


def _section(md: str) -> str:
    return md.split("## Training envelope\n", 1)[1].split("\n## ", 1)[0]


def _row(section: str, first: str, second: str) -> list[str]:
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])] if line.startswith("|") else []
        if cells[:2] == [first, second]:
            return cells
    raise AssertionError(f"no row {first!r}, {second!r}")


@pytest.fixture(scope="module")
def fast(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    """Test speeds 12..18 m/s, all above the training's 8 m/s maximum."""
    return _run(tmp_path_factory.mktemp("fast"), {"test_0": [(12.0, ROWS), (14.0, ROWS)], "test_1": [(16.0, ROWS), (18.0, ROWS)]})


def test_fast_test_split_is_wholly_outside(fast: tuple[Path, dict, str]) -> None:
    ep, env, _ = fast
    n = len(EpisodesFolder(ep).windows("test"))
    assert env["windows"]["scored"] == n > 5
    # every test row is faster than any training row: every window has all its rows outside, on speed alone
    assert env["windows"]["outside"] == n and env["windows"]["share_outside"] == 1.0
    assert env["windows"]["outside_by_quantity"] == {"vx": n, "yaw_rate": 0, "lat_accel": 0, "steer": 0, "pedal": 0}
    assert set(env["window_share_outside"].values()) == {1.0}
    # the ranges are the construction's: train speeds 4, 5, 7, 8 (a quarter of the rows each), test 12 .. 18
    assert env["ranges"]["train"]["vx"] == {"min": 4.0, "p1": 4.0, "p99": 8.0, "max": 8.0}
    assert env["ranges"]["test"]["vx"]["min"] == 12.0 and env["ranges"]["test"]["vx"]["max"] == 18.0
    assert env["ranges"]["train"]["yaw_rate"]["min"] == -0.2 and env["ranges"]["train"]["yaw_rate"]["max"] == 0.2
    assert env["ranges"]["train"]["lat_accel"]["min"] == pytest.approx(-1.6) and env["ranges"]["train"]["lat_accel"]["max"] == pytest.approx(1.4)
    assert env["ranges"]["test"]["lat_accel"] == {"min": 0.0, "p1": 0.0, "p99": 0.0, "max": 0.0}
    assert env["quantities"]["lat_accel"]["source"] == "vx * yaw_rate"
    assert env["box"]["lo"]["vx"] == 4.0 and env["box"]["hi"]["vx"] == 8.0
    # the training's own stretches all lie inside (constant speeds and yaw rates, steering and pedal over many periods)
    assert env["windows"]["train_stretches"] > 0 and env["windows"]["train_share_outside"] == 0.0
    # no window inside: the inside subset is empty, the outside one is every window with its interval
    assert env["rmse"]["inside"] == {"windows": 0, "models": {}}
    speeds = _window_speeds(ep)
    cell = env["rmse"]["outside"]["models"]["slow_vx"]["1s"]["vx"]
    assert cell["rmse"] == pytest.approx(0.1 * speeds.mean(), rel=1e-9) and cell["rmse_lo"] < cell["rmse"] < cell["rmse_hi"]


def test_report_shows_the_envelope_and_the_finding(fast: tuple[Path, dict, str]) -> None:
    ep, env, md = fast
    n = env["windows"]["scored"]
    findings = md.split("## Findings\n", 1)[1].split("\n## ", 1)[0]
    assert MOSTLY in findings and f"{n} of {n} windows (100 %)" in findings
    assert "speed up to 18 m/s (training envelope 4 to 8)" in findings
    sec = _section(md)
    assert _row(sec, "speed v<sub>x</sub> [m/s]", "train")[2:] == ["4", "4", "8", "8", "4", "8"]
    assert _row(sec, "", "test")[2] == "12"  # the test row under speed (the first 'test' row)
    assert f"{n} of {n} test windows (**100 %**) lie outside the training envelope (windows that one quantity alone takes outside: speed {n})" in sec
    row = _row(sec, "slow_vx", f"outside ({n})")
    assert float(row[5].split(" ")[0]) == pytest.approx(0.1 * _window_speeds(ep).mean(), rel=1e-3)  # vx column, 4 digits
    assert "inside (" not in sec  # no window inside: no inside rows


def test_test_split_inside_the_training_range_is_not_outside(tmp_path: Path) -> None:
    _, env, md = _run(tmp_path, {"test_0": [(5.0, ROWS), (6.0, ROWS)], "test_1": [(7.0, ROWS), (7.5, ROWS)]})
    n = env["windows"]["scored"]
    assert env["windows"]["outside"] == 0 and env["windows"]["share_outside"] == 0.0
    assert set(env["windows"]["outside_by_quantity"].values()) == {0} and set(env["window_share_outside"].values()) == {0.0}
    assert env["rmse"]["inside"]["windows"] == n and env["rmse"]["outside"]["windows"] == 0
    assert MOSTLY not in md
    assert f"0 of {n} test windows (0 %) lie outside the training envelope." in _section(md)


def test_rmse_inside_and_outside_and_too_few_windows(tmp_path: Path) -> None:
    # two slow test episodes and one short fast one (60 rows: room for few 51-row windows)
    ep, env, md = _run(tmp_path, {"test_0": [(5.0, ROWS), (7.0, ROWS)], "test_1": [(16.0, 60)]})
    speeds = _window_speeds(ep)
    fast = speeds > 8.0  # the construction: faster than any training row
    assert 0 < fast.sum() < 5 and (~fast).sum() >= 5
    assert env["windows"]["outside"] == fast.sum() and env["windows"]["share_outside"] == pytest.approx(fast.mean())
    inside, outside = env["rmse"]["inside"], env["rmse"]["outside"]
    assert inside["windows"] == (~fast).sum() and outside["windows"] == fast.sum()
    for h in ("0.2s", "0.4s", "1s"):
        cin, cout = inside["models"]["slow_vx"][h]["vx"], outside["models"]["slow_vx"][h]["vx"]
        assert cin["rmse"] == pytest.approx(0.1 * speeds[~fast].mean(), rel=1e-9)
        assert cout == {"rmse": pytest.approx(1.6, rel=1e-9)}  # too few windows: no interval
        assert cin["rmse_lo"] <= cin["rmse"] <= cin["rmse_hi"]
        assert inside["models"]["exact"][h]["x"]["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert MOSTLY not in md  # a minority outside: no finding
    sec = _section(md)
    assert f"outside ({fast.sum()}: too few windows for an interval)" in sec
    row = _row(sec, "", f"outside ({fast.sum()}: too few windows for an interval)")
    assert "[" not in row[5] and float(row[5]) == pytest.approx(1.6)


def test_window_share_counts_rows_outside_on_any_quantity() -> None:
    box = Box(("a", "b"), np.array([0.0, -1.0]), np.array([1.0, 1.0]))
    # rows: inside, a above, b below, both out, on the bounds (inside)
    values = np.array([[0.5, 0.0], [1.5, 0.0], [0.5, -2.0], [2.0, 2.0], [1.0, -1.0]])
    got = windows_outside(box, values, np.array([0, 1, 3]), 2)  # windows of rows 0-1, 1-2, 3-4
    assert got.share.tolist() == [0.5, 1.0, 0.5]
    assert got.share_by_quantity.tolist() == [[0.5, 0.0], [0.5, 0.5], [0.5, 0.5]]
    assert got.outside.tolist() == [True, True, True]


def test_an_inconsistent_envelope_file_is_refused_on_read(fast: tuple[Path, dict, str], tmp_path: Path) -> None:
    from tests.helpers.artifacts import seal

    src = fast[0].parent / "ev"
    bad = tmp_path / "ev"
    bad.mkdir()
    for p in src.rglob("*"):
        if p.is_file() and p.name != "manifest.json":
            (bad / p.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
            (bad / p.relative_to(src)).write_bytes(p.read_bytes())
    env = json.loads((bad / "envelope.json").read_text())
    env["windows"]["outside"] -= 1  # no longer the outside subset's windows
    (bad / "envelope.json").write_text(json.dumps(env))
    seal(bad, "evaluate")
    with pytest.raises(InputError, match=r"envelope\.json.*rmse: inside and outside"):
        read_evaluation(bad)
