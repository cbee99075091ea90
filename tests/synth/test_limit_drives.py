"""Drives near the limits in the synthetic recording, read back from the recorded CAN logs (python-can + cantools):
the limited drive brakes and corners as a normal driver never does, inside the tyres' friction, and stays on its
route; the other drives are the same bytes as without them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.synth import SynthConfig
from pipeline.synth.simulate import simulate
from pipeline.synth.vehicle import G, VehicleParams
from tests.helpers.synth_logs import decoded, synth_runs

RUN: dict[str, Any] = dict(seed=3, episodes=4, duration_s=90.0, workers=1, recording="clean")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[float, tuple[Path, dict]]:
    return synth_runs(tmp_path_factory, RUN, "limit_drives", (0.0, 8.0))


def _accelerations(folder: Path, episode: str) -> tuple[np.ndarray, np.ndarray]:
    """(longitudinal, lateral) acceleration [m/s^2] as the ESC put them on the bus."""
    _, ax, ay = decoded(folder, episode, "ESC_Dynamics", ["LongAccel", "LatAccel"]).T
    return ax, ay


def test_only_the_limited_drive_changes(runs) -> None:
    (off, m_off), (on, m_on) = runs[0.0], runs[8.0]
    # recording.json names the limited drives; with none it is what it was before they existed
    assert "limit_drives" not in m_off and "limit_drives" not in m_off["config"] and m_on["limit_drives"] == ["suv_003"]
    assert m_on["config"]["limit_drives"] == 8.0
    for e in ("suv_000", "suv_001", "suv_002"):
        assert (off / f"logs/{e}.blf").read_bytes() == (on / f"logs/{e}.blf").read_bytes(), e
    assert (off / "logs/suv_003.blf").read_bytes() != (on / "logs/suv_003.blf").read_bytes()


def test_the_limited_drive_brakes_and_corners_harder_inside_the_tyres(runs) -> None:
    (off, _), (on, _) = runs[0.0], runs[8.0]
    ax0, ay0 = _accelerations(off, "suv_003")
    ax1, ay1 = _accelerations(on, "suv_003")
    # A normal driver brakes at about 2-3 m/s^2 (the route's plan and its comfort limits); this one near the
    # tyres' limit (the same route, seeded alike: 3.3 against 8.3 m/s^2 on the truth).
    assert ax0.min() > -4.0 and ax1.min() < -7.0, (ax0.min(), ax1.min())
    assert np.abs(ay1).max() > 1.8 * np.abs(ay0).max(), (np.abs(ay0).max(), np.abs(ay1).max())
    # Combined, the body's acceleration stays within the friction ellipse's peak (mu g, the sensor's noise aside).
    mu_g = VehicleParams().mu * G
    assert np.quantile(np.hypot(ax1, ay1), 0.999) < mu_g, np.quantile(np.hypot(ax1, ay1), 0.999)


def test_the_limited_driver_stays_on_its_route_without_spinning() -> None:
    sim = simulate(n_episodes=8, duration_s=260.0, seed=7, limit=8.0)
    for e in (3, 7):
        rec, route = sim.rec[e], sim.routes[e]
        assert np.abs(rec[:, 4]).max() < 1.5  # vy [m/s]: the body slides a little, never spins
        xs, ys = rec[::100, 0], rec[::100, 1]
        d = np.sqrt((xs[:, None] - route.x[None, ::2]) ** 2 + (ys[:, None] - route.y[None, ::2]) ** 2).min(axis=1)
        assert d.max() < 2.0  # within lane width


def test_bad_limit_is_rejected(tmp_path: Path) -> None:
    from pipeline.cli import app

    with pytest.raises(ValueError, match="limit_drives"):
        SynthConfig(limit_drives=9.5)
    params = tmp_path / "params.yaml"
    params.write_text("synth:\n  episodes: 1\n  duration_s: 3\n  workers: 1\n  limit_drives: -1\n")
    res = CliRunner().invoke(app, ["synth", "--params", str(params), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "limit_drives" in res.output
