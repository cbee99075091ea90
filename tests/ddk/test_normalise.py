import numpy as np
import pytest

from ddk.channels import STATE
from ddk.normalise import Normalisation, fit_normalisation


def _fit(rng):
    vel = np.column_stack([rng.uniform(0, 27, 500), rng.uniform(-1.4, 1.7, 500), rng.uniform(-1.1, 1.1, 500)])
    poses = rng.normal(size=(500, 3)) * [30, 5, 0.3]
    ctl = np.column_stack([rng.uniform(-7.85, 7.85, 500), rng.uniform(-1, 1, 500)])
    return fit_normalisation(STATE, ("steer", "pedal"), vel, poses, ctl), vel, poses, ctl


def test_ranges_match_the_paper():
    norm, vel, poses, ctl = _fit(np.random.default_rng(0))
    v = norm.normalise_state(np.column_stack([poses, vel]))
    assert v[:, 3:].min(axis=0) == pytest.approx([-2, -2, -2])
    assert v[:, 3:].max(axis=0) == pytest.approx([2, 2, 2])
    assert np.abs(v[:, :3]).max(axis=0) == pytest.approx([2, 2, 2])
    u = norm.normalise_control(ctl)
    assert u.min(axis=0) == pytest.approx([-1, -1]) and u.max(axis=0) == pytest.approx([1, 1])
    # Poses keep their origin: the vehicle-frame origin normalises to zero.
    np.testing.assert_array_equal(norm.normalise_state(np.zeros(6))[:3], 0.0)


def test_round_trip_and_json(tmp_path):
    norm, vel, poses, ctl = _fit(np.random.default_rng(1))
    s = np.column_stack([poses, vel])
    np.testing.assert_allclose(norm.denormalise_state(norm.normalise_state(s)), s, atol=1e-12)
    norm.save(tmp_path / "n.json")
    back = Normalisation.load(tmp_path / "n.json")
    np.testing.assert_array_equal(back.state_scale, norm.state_scale)
    assert back.control_names == ("steer", "pedal")


def test_refuses_bad_scale():
    norm, *_ = _fit(np.random.default_rng(2))
    d = norm.to_dict()
    d["state"]["vx"]["scale"] = 0.0
    with pytest.raises(ValueError, match="scales"):
        Normalisation.from_dict(d)


def test_zero_centred_channels_keep_straight_driving_at_the_origin_and_the_others_are_the_papers():
    rng = np.random.default_rng(3)
    vel = np.column_stack([rng.uniform(0, 27, 500), rng.uniform(-0.4, 0.9, 500), rng.uniform(-0.3, 0.6, 500)])
    poses = rng.normal(size=(500, 3)) * [30, 5, 0.3]
    ctl = np.column_stack([rng.uniform(-5.0, 8.0, 500), rng.uniform(-0.4, 0.7, 500)])
    paper = fit_normalisation(STATE, ("steer", "pedal"), vel, poses, ctl)
    odd = fit_normalisation(STATE, ("steer", "pedal"), vel, poses, ctl, zero_centred=("vy", "yaw_rate", "steer"))
    straight = np.array([0.0, 0.0, 0.0, 15.0, 0.0, 0.0])
    assert odd.normalise_state(straight)[4:] == pytest.approx([0.0, 0.0], abs=0) and odd.normalise_control(np.array([0.0, 0.3]))[0] == 0.0
    assert abs(paper.normalise_control(np.array([0.0, 0.3]))[0]) > 0.1  # the midpoint of [-5, 8]: straight wheels sit off zero
    # every value still inside the bounds, and the largest |value| on them
    v, u = odd.normalise_state(np.column_stack([poses, vel])), odd.normalise_control(ctl)
    assert np.abs(v[:, 4:]).max(axis=0) == pytest.approx([2, 2]) and np.abs(u[:, 0]).max() == pytest.approx(1)
    # the other channels are the paper's, to the bit
    np.testing.assert_array_equal(odd.state_center[[0, 1, 2, 3]], paper.state_center[[0, 1, 2, 3]])
    np.testing.assert_array_equal(odd.state_scale[:4], paper.state_scale[:4])
    assert odd.control_center[1] == paper.control_center[1] and odd.control_scale[1] == paper.control_scale[1]
    with pytest.raises(ValueError, match=r"zero_centred names \['x'\]"):
        fit_normalisation(STATE, ("steer", "pedal"), vel, poses, ctl, zero_centred=("x",))
