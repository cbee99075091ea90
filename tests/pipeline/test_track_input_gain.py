"""track.input_gain: DDK-MPC's B refitted on the read-out's training windows (ddk.readout.refit_input_gain), on a linear surrogate that generated its own data."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ddk.readout import refit_input_gain
from pipeline.track import TrackConfig
from pipeline.track.car import suv_car
from pipeline.track.controllers import Setup, ddk_tracker
from tests.pipeline.test_track import NORM, linear_surrogate, surrogate_segments


def _exact_readout() -> tuple[np.ndarray, np.ndarray]:
    """z = [s_n; 1]: the state is the first six latents exactly (the oracle's read-out)."""
    return np.hstack([np.eye(6), np.zeros((6, 1))]), np.zeros(6)


def test_refit_on_training_windows_restores_a_steering_gain_cut_by_five() -> None:
    true = linear_surrogate()
    segs = surrogate_segments(true, count=40, steps=16)
    small = true.B.copy()
    small[:, 0] /= 5.0
    weak = SimpleNamespace(A=true.A, B=small, history=1, input_lag=None, encode=true.encode)
    C, d = _exact_readout()
    B, report = refit_input_gain(weak, NORM, segs, horizon=15, windows=80, seed=1, C=C, d=d, how="column_gains")
    np.testing.assert_allclose([report["column_gains"]["steer"], report["column_gains"]["pedal"]], [5.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(B, true.B, atol=1e-9)
    B_full, _ = refit_input_gain(weak, NORM, segs, horizon=15, windows=80, seed=1, C=C, d=d, how="least_squares")
    # rows of B the outputs never see (the constant latent's) are left at the minimum-norm 0, as the true B has them
    np.testing.assert_allclose(B_full, true.B, atol=1e-8)


def test_setup_uses_the_learned_B_by_default_and_records_a_refit() -> None:
    model = linear_surrogate()
    segs = surrogate_segments(model, count=40, steps=31)
    learned = Setup(TrackConfig(output="least_squares"), suv_car(), NORM, model, segs)  # the refit reads with C_ls
    np.testing.assert_array_equal(ddk_tracker(learned, 30).model.B, model.B)
    assert "input_gain" not in learned.fitted_readouts()[0]
    refit = Setup(TrackConfig(output="least_squares", input_gain="column_gains", readout_windows=60), suv_car(), NORM, model, segs)
    tracker = ddk_tracker(refit, 30)
    # the surrogate generated the data: its own B is the least-squares answer (gains 1)
    np.testing.assert_allclose(tracker.model.B, model.B, atol=1e-6)
    report = refit.fitted_readouts()[0]["input_gain"]
    np.testing.assert_allclose(list(report["column_gains"].values()), [1.0, 1.0], atol=1e-6)
