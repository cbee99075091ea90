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


def test_curvature_coordinates_are_slip_and_curvature_over_the_floored_speed_and_invert_exactly():
    """Oracle: beta = vy / max(vx, 1), kappa = yaw_rate / max(vx, 1) by hand, normalised as the vy and yaw rate they
    make at the weighting speed (25 m/s), vx's scale a third; the pose channels untouched."""
    from ddk.normalise import in_curvature

    norm, vel, poses, _ = _fit(np.random.default_rng(4))
    curv = in_curvature(norm, 25.0, 3.0)
    s = np.column_stack([poses, vel])
    s[:5, 3] = [0.0, 0.5, 1.0, -0.3, 2.0]  # standstill, creeping and reversing: the floor holds the division
    speed = np.maximum(s[:, 3], 1.0)
    beta, kappa = s[:, 4] / speed, s[:, 5] / speed
    n = curv.normalise_state(s)
    np.testing.assert_allclose(n[:, 4], (25 * beta - norm.state_center[4]) / norm.state_scale[4], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(n[:, 5], (25 * kappa - norm.state_center[5]) / norm.state_scale[5], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(n[:, 3], 3 * (s[:, 3] - norm.state_center[3]) / norm.state_scale[3], rtol=1e-12)
    np.testing.assert_array_equal(n[:, :3], norm.normalise_state(s)[:, :3])
    np.testing.assert_allclose(curv.denormalise_state(n), s, atol=1e-12)
    # the file: the coordinates kept; a file without them (every one before) reads as velocities
    back = Normalisation.from_dict(curv.to_dict())
    assert (back.coordinates, back.floor) == ("curvature", 1.0) and back.to_dict() == curv.to_dict()
    assert "coordinates" not in norm.to_dict() and Normalisation.from_dict(norm.to_dict()).affine


def test_the_state_jacobian_is_the_derivative_of_denormalising():
    """Central differences of denormalise_state (the oracle) against state_jacobian, above and below the floor."""
    from ddk.normalise import in_curvature

    norm, vel, poses, _ = _fit(np.random.default_rng(5))
    curv = in_curvature(norm, 13.6, 2.0)
    s = np.column_stack([poses, vel])[:20]
    s[:3, 3] = [0.2, 0.6, 4.0]
    for nz in (norm, curv):
        x = nz.normalise_state(s)
        h = 1e-6
        fd = np.stack([(nz.denormalise_state(x + h * e) - nz.denormalise_state(x - h * e)) / (2 * h) for e in np.eye(6)], axis=-1)
        np.testing.assert_allclose(nz.state_jacobian(x), fd, rtol=1e-6, atol=1e-7)
    assert np.abs(curv.state_jacobian(curv.normalise_state(s))[5:, 4, 3]).max() > 0  # the product's cross term is there


def test_curvature_coordinates_refuse_what_they_cannot_map():
    from ddk.normalise import in_curvature

    norm, *_ = _fit(np.random.default_rng(6))
    with pytest.raises(ValueError, match="positive speed"):
        in_curvature(norm, 0.0)
    with pytest.raises(ValueError, match="in velocities"):
        in_curvature(in_curvature(norm, 25.0), 25.0)
    d = in_curvature(norm, 25.0).to_dict()
    d["coordinates"]["kind"] = "polar"
    with pytest.raises(ValueError, match="coordinates must be one of"):
        Normalisation.from_dict(d)
    d["coordinates"] = {"kind": "curvature"}  # a hand-edited file without its floor: one line, not a KeyError
    with pytest.raises(ValueError, match=r"must be \{kind, floor_m_s\}"):
        Normalisation.from_dict(d)
    d["coordinates"] = {"kind": "curvature", "floor_m_s": 0.0}
    with pytest.raises(ValueError, match="floor must be a positive speed"):
        Normalisation.from_dict(d)
    with pytest.raises(ValueError, match=r"\['yaw_rate'\] missing"):
        Normalisation(("x", "vx", "vy"), ("steer",), np.zeros(3), np.ones(3), np.zeros(1), np.ones(1), coordinates="curvature")


@pytest.mark.parametrize(("minutes", "chosen"), [(2.4, "curvature"), (29.9, "curvature"), (30.0, "velocities"), (60.0, "velocities")])
def test_auto_coordinates_are_curvature_on_little_data_and_velocities_on_much(minutes: float, chosen: str):
    """model.coordinates auto: curvature below model.curvature_below_minutes (30) of training data; a set value as it is."""
    from ddk.model_config import ModelConfig, resolve_coordinates

    cfg, rec = resolve_coordinates(ModelConfig(), minutes)
    assert cfg.coordinates == chosen and rec["chosen"] == chosen and rec["setting"] == "auto" and rec["train_minutes"] == minutes
    fixed, rec = resolve_coordinates(ModelConfig(coordinates="velocities"), 2.4)
    assert fixed.coordinates == "velocities" and rec == {"setting": "velocities", "train_minutes": 2.4, "chosen": "velocities"}
