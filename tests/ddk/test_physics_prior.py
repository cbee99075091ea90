"""The fitted bicycle's linearisation as DDK's starting state block: oracle = finite differences of the
bicycle's own one-step prediction (BicycleModel.predict, RK4), not the Jacobians under test."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ddk.baselines.physics import BicycleCoefficients, BicycleModel, PhysicsConfig
from ddk.channels import STATE
from ddk.errors import ModelFileError
from ddk.koopman import CoupledOperator
from ddk.model import KoopmanNet, ModelConfig
from ddk.normalise import Normalisation
from ddk.physics_prior import discrete_linearisation, state_block, trim_pedal, velocity_rows

V = 12.0  # [m/s] the linearisation speed


def _bicycle() -> BicycleModel:
    coef = BicycleCoefficients.from_physical(
        cf_m=40.0, cr_m=47.5, lfcf_iz=28.9, lrcr_iz=42.2, lf=1.3, lr=1.6, k_pos=3.0, k_neg=8.0, c_d=4e-4, c_r=0.15
    )
    return BicycleModel(coef, PhysicsConfig(steering_ratio=16.0, lf=1.3, lr=1.6, mass=2000.0), vx_ref=V)


def _one_step(model: BicycleModel, s: np.ndarray, u: np.ndarray) -> np.ndarray:
    return model.predict(s[None, None], u[None, None])[0, 1]


def _fd(f, x0: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    """Central-difference Jacobian of f at x0: (len(f(x0)), len(x0))."""
    return np.stack([(f(x0 + eps * e) - f(x0 - eps * e)) / (2 * eps) for e in np.eye(len(x0))], axis=1)


def _norm() -> Normalisation:
    return Normalisation(
        tuple(STATE), ("steer", "pedal"), np.array([0, 0, 0, 9.0, 0.1, 0.05]), np.array([12.0, 6.0, 0.6, 3.0, 0.4, 0.3]),
        np.array([0.03, 0.05]), np.array([0.27, 0.4]),
    )  # fmt: skip


def test_trim_pedal_holds_the_reference_speed() -> None:
    model = _bicycle()
    s0 = np.array([0, 0, 0, V, 0, 0.0])
    after = model.predict(s0[None, None], np.tile([0.0, trim_pedal(model)], (1, 50, 1)))[0, -1]
    assert trim_pedal(model) > 0
    assert abs(after[3] - V) < 1e-9  # 1 s on a straight at the trim pedal: the speed stays
    assert np.allclose(after[4:], 0.0)


def test_discrete_linearisation_is_the_bicycles_one_step_derivative() -> None:
    model = _bicycle()
    s0, u0 = np.array([0, 0, 0, V, 0, 0.0]), np.array([0.0, trim_pedal(model)])
    A_fd = _fd(lambda s: _one_step(model, s, u0), s0)
    B_fd = _fd(lambda u: _one_step(model, s0, u), u0)
    A, B = discrete_linearisation(model)
    assert np.abs(A - A_fd).max() < 1e-6
    assert np.abs(B - B_fd).max() < 1e-6
    assert abs(A[4, 4] - 1) > 0.05 and abs(B[5, 0]) > 1e-3  # the lateral dynamics are in it, not only integrators


def test_state_block_is_the_linearisation_in_normalised_units() -> None:
    model, norm = _bicycle(), _norm()
    s0, u0 = np.array([0, 0, 0, V, 0, 0.0]), np.array([0.0, trim_pedal(model)])
    sn0, un0 = norm.normalise_state(s0), norm.normalise_control(u0)

    def step_n(sn: np.ndarray, un: np.ndarray) -> np.ndarray:
        return norm.normalise_state(_one_step(model, norm.denormalise_state(sn), norm.denormalise_control(un)))

    block = state_block(model, norm)
    assert np.abs(block.A - _fd(lambda sn: step_n(sn, un0), sn0)).max() < 1e-5
    assert np.abs(block.B - _fd(lambda un: step_n(sn0, un), un0)).max() < 1e-5


def test_started_state_block_is_what_the_net_rolls_the_state_with() -> None:
    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), m=6, n=2, input_lag_s=()), "ddk")
    block = state_block(_bicycle(), _norm())
    net.start_state_block(block.A, block.B)
    A_m, B_m = net.subsystem()
    assert np.allclose(A_m.detach().numpy(), block.A, atol=1e-6) and np.allclose(B_m.detach().numpy(), block.B, atol=1e-6)
    # The coupling E starts at 0: the state part of the rollout is the linear map alone, whatever the features.
    rng = np.random.default_rng(1)
    z0, u = rng.normal(size=(3, 8)), rng.normal(size=(3, 20, 2))
    with torch.no_grad():
        z = net.rollout(torch.tensor(z0, dtype=torch.float32), torch.tensor(u, dtype=torch.float32)).numpy()
    s = z0[:, :6]
    for k in range(20):
        s = s @ block.A.T + u[:, k] @ block.B.T
    assert np.allclose(z[:, -1, :6], s, atol=1e-4)


def test_a_net_without_a_coupled_state_block_refuses_one() -> None:
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), m=6, n=2, state_dynamics="diagonal"), "ddk")
    with pytest.raises(ValueError, match="state_dynamics coupled"):
        net.start_state_block(np.eye(6), np.zeros((6, 2)))


def _episodes(minutes: float) -> list[tuple[np.ndarray, np.ndarray]]:
    T = int(minutes * 60 / 0.02)
    return [(np.zeros((T, 6)), np.zeros((T, 2)))]


@pytest.mark.parametrize(
    ("minutes", "variant", "used", "why"),
    [(2.0, "ddk", True, ""), (20.0, "ddk", False, "enough training data"), (2.0, "wddk", False, "no coupled state block")],
)
def test_the_rule_starts_from_the_bicycle_only_on_little_data(tmp_path: Path, minutes: float, variant: str, used: bool, why: str) -> None:
    from ddk.train import TrainConfig
    from pipeline.train import physics_start

    _bicycle().save(tmp_path)
    cfg = TrainConfig(physics_start_minutes=10.0)
    velocities = ModelConfig(m=6, n=2, coordinates="velocities")  # the bicycle's block is in velocities (the test below)
    start, record, bicycle = physics_start(_episodes(minutes), velocities, cfg, variant, tmp_path, _norm())
    assert record["used"] is used and why in record.get("why", "")
    assert (bicycle is not None) is used  # the model it read, handed on (not read again for the simulated episodes)
    assert record["train_minutes"] == pytest.approx(minutes, abs=1e-3)
    if used:
        assert start is not None
        block = state_block(_bicycle(), _norm())
        # the velocity rows are the bicycle's; the pose rows are free (NaN: a fresh net's start, not pulled)
        assert np.array_equal(start[0][3:], block.A[3:]) and np.array_equal(start[1][3:], block.B[3:])
        assert np.isnan(start[0][:3]).all() and np.isnan(start[1][:3]).all()
    else:
        assert start is None


def test_a_model_in_curvature_coordinates_takes_no_bicycle_start_and_says_why(tmp_path: Path) -> None:
    """The bicycle's linearisation is a block in velocities; a DDK in curvature coordinates would start from the
    wrong map: not used, on the little data where a DDK in velocities starts from it (the test above); the
    comparison variants stay in velocities whatever model.coordinates says."""
    from ddk.model_config import variant_config
    from ddk.train import TrainConfig
    from pipeline.train import physics_start

    _bicycle().save(tmp_path)
    curv = ModelConfig(m=6, n=2, coordinates="curvature")
    start, record, bicycle = physics_start(_episodes(2.0), curv, TrainConfig(physics_start_minutes=10.0), "ddk", tmp_path, _norm())
    assert start is None and bicycle is None and record["used"] is False and "curvature coordinates" in record["why"]
    # model.coordinates auto (the default) is curvature on these 2 minutes: no start either
    start, record, _ = physics_start(_episodes(2.0), ModelConfig(m=6, n=2), TrainConfig(physics_start_minutes=10.0), "ddk", tmp_path, _norm())
    assert start is None and "curvature coordinates" in record["why"]
    assert variant_config(curv, "ddk").coordinates == "curvature"
    assert {variant_config(curv, k).coordinates for k in ("ddk_paper", "wddk", "deepedmd", "lran")} == {"velocities"}


def test_the_rule_off_says_off(tmp_path: Path) -> None:
    """physics_start_minutes 0 is the default "never": the record says so, not "enough training data"."""
    from ddk.train import TrainConfig
    from pipeline.train import physics_start

    start, record, bicycle = physics_start(_episodes(2.0), ModelConfig(m=6, n=2), TrainConfig(physics_start_minutes=0.0), "ddk", tmp_path, _norm())
    assert start is None and bicycle is None and record["used"] is False and record["why"].startswith("off")


def test_a_bad_physics_model_file_is_named(tmp_path: Path) -> None:
    from ddk.train import TrainConfig
    from pipeline.train import physics_start

    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ModelFileError, match=str(tmp_path)):
        physics_start(
            _episodes(2.0), ModelConfig(m=6, n=2, coordinates="velocities"), TrainConfig(physics_start_minutes=10.0), "ddk", tmp_path, _norm()
        )


def test_the_pull_is_the_squared_distance_of_the_state_block_from_its_start() -> None:
    from ddk.train import state_pull

    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), m=6, n=2, input_lag_s=()), "ddk")
    block = state_block(_bicycle(), _norm())
    net.start_state_block(block.A, block.B)
    pull = state_pull(net, (block.A, block.B), 3.0)
    assert float(pull().detach()) < 1e-9
    op = net.operator
    assert isinstance(op, CoupledOperator)
    with torch.no_grad():
        op.D[4, 5] += 2.0  # A_m[4, 5] moves by rate x 2
        net.B[5, 0] -= 0.1
    assert float(pull().detach()) == pytest.approx(3.0 * ((op.rate * 2.0) ** 2 + 0.1**2), rel=1e-4)


def test_free_rows_keep_the_fresh_nets_start_and_are_not_pulled() -> None:
    from ddk.train import state_pull

    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), m=6, n=2, input_lag_s=()), "ddk")
    fresh_A, fresh_B = (t.detach().numpy().copy() for t in net.subsystem())
    start = velocity_rows(state_block(_bicycle(), _norm()))
    net.start_state_block(*start)
    A_m, B_m = (t.detach().numpy() for t in net.subsystem())
    assert np.array_equal(A_m[:3], fresh_A[:3]) and np.array_equal(B_m[:3], fresh_B[:3])
    assert np.allclose(A_m[3:], start[0][3:], atol=1e-6) and np.allclose(B_m[3:], start[1][3:], atol=1e-6)
    pull = state_pull(net, start, 1.0)
    with torch.no_grad():
        net.B[0, 0] += 5.0  # a pose row: free
    assert float(pull().detach()) < 1e-9


def test_simulated_pieces_are_the_bicycle_restarted_at_each_real_state() -> None:
    from ddk.physics_prior import simulated_episodes

    model = _bicycle()
    rng = np.random.default_rng(3)
    T = 1200
    u = np.stack([0.05 * np.sin(np.arange(T) * 0.01) + 0.01 * rng.normal(size=T), 0.1 * np.ones(T)], axis=1)
    s = model.predict(np.array([[[0, 0, 0.3, 9.0, 0, 0]]]), u[None, :-1])[0]  # the bicycle's own episode: (T, 6)
    same = simulated_episodes(model, [(s, u)], 1.0, 500)
    assert len(same) == 2  # 1200 rows: two whole pieces of 500, the remainder dropped
    for k, (ps, pu) in enumerate(same):
        assert np.allclose(ps, s[500 * k : 500 * (k + 1)], atol=1e-9) and np.array_equal(pu, u[500 * k : 500 * (k + 1)])
    wide = simulated_episodes(model, [(s, u)], 2.0, 500)
    assert np.array_equal(wide[1][1][:, 0], 2.0 * u[500:1000, 0]) and np.array_equal(wide[1][1][:, 1], u[500:1000, 1])
    assert np.array_equal(wide[1][0][0], s[500]) and np.abs(wide[1][0][:, 5]).max() > 1.5 * np.abs(s[500:1000, 5]).max()
