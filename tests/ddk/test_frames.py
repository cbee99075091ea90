import numpy as np
import pytest

from ddk.frames import from_vehicle_frame, to_vehicle_frame


def test_hand_computed_quarter_turn():
    # Origin at (1, 2) facing north: a point 3 m further north is 3 m ahead (x'), 0 lateral.
    s = np.array([[1.0, 5.0, np.pi / 2 + 0.1, 4.0, 0.5, 0.2]])
    out = to_vehicle_frame(s, np.array([1.0, 2.0, np.pi / 2]))
    np.testing.assert_allclose(out[0, :3], [3.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_array_equal(out[0, 3:], s[0, 3:])  # body-frame velocities unchanged


def test_point_to_the_left_is_positive_y():
    s = np.array([[0.0, 1.0, 0.0, 0, 0, 0]])
    out = to_vehicle_frame(s, np.array([0.0, 0.0, 0.0]))
    assert out[0, 1] == pytest.approx(1.0)


def test_round_trip_batched():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(4, 7, 6)) * 50
    o = rng.normal(size=(4, 3)) * 10
    back = from_vehicle_frame(to_vehicle_frame(s, o), o)
    np.testing.assert_allclose(back, s, atol=1e-9)


def test_distances_are_preserved():
    rng = np.random.default_rng(1)
    s = rng.normal(size=(20, 6))
    out = to_vehicle_frame(s, np.array([3.0, -2.0, 0.7]))
    d_in = np.linalg.norm(np.diff(s[:, :2], axis=0), axis=1)
    d_out = np.linalg.norm(np.diff(out[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(d_in, d_out, atol=1e-12)
