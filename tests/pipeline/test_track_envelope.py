"""The tracking references against the training envelope (pipeline.track.envelope).

Oracles: training rows built here with known ranges, so the box's bounds are their percentiles written out;
references whose share of steps outside is set by construction; the hand-made course's own script (pedal -0.9).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.artifacts.results import validate
from pipeline.artifacts.tracking import COLUMNS, Tracking, tracking_dict
from pipeline.report.sections import track_section
from pipeline.track.envelope import reference_envelope, training_box
from pipeline.track.references import Reference, hand_made_course

N = 1001  # training rows: linspace, so the 0.1th / 99.9th percentiles are the 2nd and the 1000th values


def _training() -> list[tuple[np.ndarray, np.ndarray]]:
    ramp = np.linspace(0.0, 1.0, N)
    states = np.zeros((N, 6))
    states[:, 3] = 10.0 + 10.0 * ramp  # vx 10..20
    states[:, 5] = -0.2 + 0.4 * ramp  # yaw rate -0.2..0.2
    controls = np.column_stack([-2.0 + 4.0 * ramp, -0.3 + 0.6 * ramp])  # steer -2..2, pedal -0.3..0.3
    return [(states[:500], controls[:500]), (states[500:], controls[500:])]


def _reference(name: str, pedal: np.ndarray) -> Reference:
    T = len(pedal) + 1
    s = np.zeros((T, 6))
    s[:, 3] = 15.0
    return Reference(name, s, controls=np.column_stack([np.zeros(len(pedal)), pedal]))


def test_the_box_is_the_training_rows_percentiles_and_a_reference_leaves_it_by_the_share_it_was_built_with() -> None:
    box = training_box(_training(), "pedal")
    step = 1.0 / (N - 1)
    assert box.names == ("vx", "yaw_rate", "lat_accel", "steer", "pedal")
    # the 0.1th percentile of N = 1001 evenly spaced values is the 2nd of them (numpy's linear rule: rank 1.0)
    np.testing.assert_allclose([box.lo[0], box.hi[0]], [10.0 + 10.0 * step, 20.0 - 10.0 * step], rtol=1e-12)
    np.testing.assert_allclose([box.lo[4], box.hi[4]], [-0.3 + 0.6 * step, 0.3 - 0.6 * step], rtol=1e-12)

    inside = _reference("inside", np.full(100, 0.1))
    braking = _reference("braking", np.r_[np.full(80, 0.1), np.full(20, -0.9)])  # 20 of its 100 steps
    spike = _reference("spike", np.r_[np.full(97, 0.1), np.full(3, -0.9)])  # 3 %: under the 5 % rule
    bare = Reference("bare", np.zeros((10, 6)))  # no logged controls: no rows to place
    env = reference_envelope(box, [inside, braking, spike, bare])
    assert set(env["references"]) == {"inside", "braking", "spike"}
    assert env["references"]["inside"]["share_outside"] == 0.0 and not env["references"]["inside"]["outside"]
    b = env["references"]["braking"]
    assert b["share_outside"] == pytest.approx(0.2) and b["outside"]
    assert b["share_by_quantity"]["pedal"] == pytest.approx(0.2) and b["share_by_quantity"]["vx"] == 0.0
    assert b["range"]["pedal"] == [-0.9, 0.1]
    assert env["references"]["spike"]["share_outside"] == pytest.approx(0.03) and not env["references"]["spike"]["outside"]
    with pytest.raises(ValueError, match="no training rows"):
        training_box([(np.zeros((0, 6)), np.zeros((0, 2)))], "pedal")


def test_the_report_names_a_reference_outside_the_envelope_and_says_nothing_without_one() -> None:
    course = hand_made_course()
    env = reference_envelope(training_box(_training(), "pedal"), [course, _reference("inside", np.full(100, 0.1))])
    assert env["references"][course.name]["range"]["pedal"][0] == -0.9  # the course's script brakes at -0.9
    run = {"mean": dict.fromkeys(COLUMNS, 0.02), "max": dict.fromkeys(COLUMNS, 0.1), "steps": 10, "completed": True, "fallbacks": {}}
    runs = {"ltv": {"30|30": {course.name: run, "inside": run}}}
    text = track_section(validate(Tracking, tracking_dict([course.name, "inside"], runs, [], envelope=env), "metrics.json"))
    assert f"**{course.name} asks the controllers for what the training data never held**" in text
    assert "| inside | 0.0% | inside | - |" in text
    assert "training envelope" not in track_section(validate(Tracking, tracking_dict([course.name], runs, []), "metrics.json"))
