"""Closed-loop tracking on the synthetic SUV: every controller completes the demanding course."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from ddk.ltv_mpc import affine_latent_model, linearise
from ddk.normalise import Normalisation
from pipeline.errors import ConfigError
from pipeline.track import (
    STATES,
    TrackConfig,
    bicycle_from_vehicle,
    hand_made_course,
    lateral_errors,
    references_from_episodes,
    run_track,
    write_outputs,
)
from pipeline.synth.vehicle import VehicleParams

NORM = Normalisation(
    state_names=STATES,
    control_names=("steer", "pedal"),
    state_center=np.array([0, 0, 0, 12.0, 0, 0]),
    state_scale=np.array([16.0, 4.0, 0.6, 8.0, 0.5, 0.4]),
    control_center=np.zeros(2),
    control_scale=np.array([8.0, 1.0]),
)


def linear_surrogate() -> SimpleNamespace:
    """A stand-in for a trained DDK model: the bicycle linearised once at 12 m/s, z = [s_n; 1] (LTI)."""
    Ad, Bd, w = linearise(bicycle_from_vehicle(VehicleParams()), np.array([0, 0, 0, 12.0, 0, 0]), np.array([0.0, 0.1]), 0.02)
    lm = affine_latent_model(Ad, Bd, w, NORM)
    return SimpleNamespace(A=lm.A, B=lm.B, config=SimpleNamespace(c=1),
                           encode=lambda s: np.concatenate([s[:, -1], np.ones((len(s), 1))], axis=1))


def test_lateral_error_is_the_distance_to_the_polyline() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([[5.0, 2.0], [12.0, 5.0], [-3.0, 4.0], [11.0, 11.0]])
    np.testing.assert_allclose(lateral_errors(pts, path), [2.0, 2.0, 5.0, np.sqrt(2.0)])


def test_references_from_episodes_are_time_indexed_windows() -> None:
    n = 400
    df = pd.DataFrame({"episode": np.repeat([1, 2], n), **{c: np.tile(np.arange(n, dtype=float), 2) for c in STATES}})
    refs = references_from_episodes(df, 2, 4.0, seed=3)
    assert len(refs) == 2 and all(r.states.shape == (201, 6) for r in refs)
    assert all(np.all(np.diff(r.states[:, 0]) == 1.0) for r in refs)  # contiguous rows
    with pytest.raises(ConfigError):
        references_from_episodes(df, 1, 100.0, seed=0)


def test_all_controllers_complete_the_two_bend_course(tmp_path) -> None:
    ref = hand_made_course()
    assert ref.states[:, 3].max() - ref.states[:, 3].min() > 10.0  # strong braking is in it
    cfg = TrackConfig(horizons=(20,), references=0)
    metrics, traces = run_track([ref], cfg, model=linear_surrogate(), normalisation=NORM)
    for name, key in (("ddk", "20|20"), ("ltv", "20|20"), ("pure_pursuit", "-")):
        m = metrics[name][key][ref.name]
        assert m["completed"] and m["steps"] == len(ref.states) - 1
        trace, errs = traces[name][key][ref.name]
        assert np.all(errs["lateral"] <= errs["p2p"] + 1e-9)  # nearest point is never farther than the matched one
        assert np.all(np.abs(trace.controls[:, 1]) <= 1.0)
        assert np.all(np.abs(trace.controls[:, 0]) <= VehicleParams().max_steering_wheel + 1e-9)
        assert m["step_ms"]["median"] > 0
    assert metrics["ltv"]["20|20"][ref.name]["mean"]["p2p"] < 0.5
    assert metrics["ddk"]["20|20"][ref.name]["mean"]["p2p"] < 2.0  # a single linearisation: worse, but tracks
    assert metrics["pure_pursuit"]["-"][ref.name]["mean"]["lateral"] < 0.3
    files = write_outputs(tmp_path, metrics, traces, [ref])
    assert json.loads((tmp_path / "metrics.json").read_text())["ltv"]["20|20"][ref.name]["completed"]
    assert "| mean | ddk | 20|20 |" in (tmp_path / "report.md").read_text()
    assert all((tmp_path / f).stat().st_size > 0 for f in files)


def test_config_rejects_unknown_controller() -> None:
    with pytest.raises(ConfigError):
        TrackConfig(controllers=("ddk", "lqr"))
