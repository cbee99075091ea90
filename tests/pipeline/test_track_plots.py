"""The track stage's control plots: a diverged run is found where its P2P error first passes the bound,
and the controls plot is written for every reference beside the path and errors plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import plots
from pipeline.track.references import hand_made_course


def test_a_run_diverges_at_the_first_step_past_the_bound_and_a_bounded_run_never() -> None:
    p2p = np.array([0.1, 0.5, 1.9, 2.1, 50.0, 1.0])  # passes 2 m at step 3 (and later comes back: still diverged there)
    assert plots.diverged_at({"p2p": p2p}) == 3
    assert plots.diverged_at({"p2p": np.full(10, 1.99)}) is None


def test_errors_and_controls_plots_are_written_with_a_diverged_run_among_bounded_ones(tmp_path: Path) -> None:
    T = 200
    states = np.zeros((T, 6))
    calm = {k: np.full(T, 0.05) for k in plots.TRACK_ERRORS}
    wild = {k: np.linspace(0.0, 300.0, T) for k in plots.TRACK_ERRORS}
    plots.track_errors(states, [("ltv 30|30", states, calm), ("ddk_paper 30|30", states, wild)], tmp_path / "e.png")
    u = np.zeros((T - 1, 2))
    plots.track_controls(np.ones((T - 1, 2)), [("ltv 30|30", u, None), ("ddk_paper 30|30", u, 2)], tmp_path / "c.png")
    assert (tmp_path / "e.png").stat().st_size > 0 and (tmp_path / "c.png").stat().st_size > 0


def test_the_hand_made_course_carries_the_controls_it_was_driven_with() -> None:
    ref = hand_made_course()
    assert ref.controls.shape == (len(ref.states) - 1, 2)
    # the script's first segment: straight at pedal 0.15, then full braking -0.9 into the second bend
    assert ref.controls[0, 1] == 0.15 and ref.controls[:, 1].min() == -0.9
