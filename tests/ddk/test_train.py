"""Training: the exact-linear oracle, stability, determinism, early stopping, window sampling."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from ddk.channels import DT, STATE
from ddk.config import FrameOffsets
from ddk.errors import ConfigError
from ddk.frames import from_vehicle_frame
from ddk.koopman import block_matrix
from ddk.model import ModelConfig, load
from ddk.normalise import Normalisation
from ddk.train import TrainConfig, train
from ddk.windows import WindowSampler


@pytest.fixture(autouse=True)
def _one_thread():
    # The test machine's cores are shared; oversubscribed intra-op threads make these runs 10x slower.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# The loop and initialisation these tests were written for (every step scored, constant learning
# rate, the paper's loss weights, spread-out initial eigenvalues, the paper's decoder), not the
# shipped params.yaml defaults, which are tuned for the synthetic SUV's 10 s horizon.
PAPER_LOOP = dict(
    p=80,
    batch_size=256,
    lr=1e-3,
    lr_schedule="exponential",
    loss_stride=1,
    epochs=60,
    patience=10,
    threads=0,
    max_minutes=0,
    grad_clip=0.0,
    alpha_r=1.0,
    horizon_gamma=0.0,
)
# the configuration these tests were written for: no actuator lag (their oracles are lag-free linear systems)
# and the states in velocities (their oracles are linear in them; the curvature oracle says its coordinates)
SPREAD_INIT = dict(
    init_radius=(0.9, 0.999), init_angle_max=0.2, readout="paper", state_dynamics="diagonal", pose="latent", input_lag_s=(), coordinates="velocities"
)


def train_config(**kw) -> TrainConfig:
    return TrainConfig(**{**PAPER_LOOP, **kw})


def model_config(**kw) -> ModelConfig:
    return ModelConfig(**{**SPREAD_INIT, **kw})


UNIT = Normalisation(tuple("abcdef"), ("u1", "u2"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))


def linear_system(radii, angles, seed: int = 0):
    """A block-diagonal in the model's own basis (pair j: [[C, P], [-P, C]]), known eigenvalues, random B."""
    r, th = np.asarray(radii, float), np.asarray(angles, float)
    C, P = r * np.cos(th), -r * np.sin(th)
    A = block_matrix(torch.tensor(C), torch.tensor(P), torch.zeros(0, dtype=torch.float64)).numpy()
    B = np.random.default_rng(seed).normal(0, 0.05, (6, 2))
    mu = np.concatenate([C + 1j * P, C - 1j * P])
    return A, B, mu


def simulate(A, B, n_eps: int, T: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    eps = []
    for _ in range(n_eps):
        u = np.clip(np.cumsum(rng.normal(0, 0.1, (T, 2)), 0), -1, 1)  # smooth, persistently exciting
        s = np.zeros((T, 6))
        s[0] = rng.normal(0, 0.5, 6)
        for k in range(T - 1):
            s[k + 1] = A @ s[k] + B @ u[k]
        eps.append((s, u))
    return eps


ORACLE_MODEL = model_config(K=6, decoder_hidden=(32,), init_radius=(0.9, 0.99))
ORACLE_TRAIN = train_config(
    seed=0,
    p=30,
    batch_size=64,
    lr=3e-2,
    epochs=100,
    steps_per_epoch=25,
    val_windows=128,
    patience=100,
    max_minutes=0,
    vehicle_frame=False,
)


def test_oracle_linear_system_is_recovered() -> None:
    """Data from an exactly linear system: eigenvalues, B and 10 s predictions come back."""
    A, B, mu = linear_system([0.995, 0.98, 0.96], [0.03, 0.08, 0.15])
    eps = simulate(A, B, 12, 600, seed=1)
    res = train(ORACLE_MODEL, ORACLE_TRAIN, eps[:10], eps[10:], UNIT, "ddk")
    pr = res.predictor
    np.testing.assert_allclose(np.sort_complex(pr.eigenvalues), np.sort_complex(mu), atol=3e-3)
    np.testing.assert_allclose(pr.B_m, B, atol=3e-3)
    s, u = eps[11]
    scale = np.abs(s[:501]).max()
    sub = pr.predict_subsystem(s[None, :1], u[None, :500])[0]  # 500 steps = 10 s at 20 ms
    dec = pr.predict(s[None, :1], u[None, :500])[0]
    assert np.abs(sub - s[:501]).max() < 0.06 * scale
    assert np.abs(dec - s[:501]).max() < 0.08 * scale
    assert res.summary["stopped_by"] == "epochs" and len(res.history) == 100


def test_a_system_linear_in_slip_and_curvature_is_recovered_in_curvature_coordinates_and_not_in_velocities(tmp_path: Path) -> None:
    """The oracle system evolves linearly in (vx, beta, kappa) normalised as in_curvature makes them (the pose channels
    linear states too); the data are its physical image, vy = beta vx and yaw_rate = kappa vx (vx 6.7-13.3 m/s, above
    the floor). DDK with model.coordinates curvature recovers its eigenvalues and 10 s predictions as the plain oracle
    test does; the same DDK in velocities, where the data are not linear, misses them by far; the saved model keeps its
    coordinates and predicts the same after load."""
    from ddk.normalise import in_curvature

    base = Normalisation(STATE, ("steer", "pedal"), np.array([0, 0, 0, 10.0, 0, 0]), np.array([1, 1, 1, 5.0, 1, 1]), np.zeros(2), np.ones(2))
    truth_norm = in_curvature(base, 25.0, 3.0)
    A, B, mu = linear_system([0.995, 0.98, 0.96], [0.03, 0.08, 0.15])
    eps = [(truth_norm.denormalise_state(s), u) for s, u in simulate(A, B, 12, 600, seed=1)]
    assert min(s[:, 3].min() for s, _ in eps) > 1.0  # every sample above the floor: the map is the plain product
    errors = {}
    for coords in ("curvature", "velocities"):
        cfg = dataclasses.replace(ORACLE_MODEL, coordinates=coords, coordinate_speed=25.0, coordinate_vx_weight=3.0)
        pr = train(cfg, ORACLE_TRAIN, eps[:10], eps[10:], base, "ddk").predictor
        s, u = eps[11]
        pred = pr.predict(s[None, :1], u[None, :500])[0]
        errors[coords] = np.abs(pred - s[:501]).max(axis=0) / np.abs(s[:501]).max(axis=0)
        if coords == "curvature":
            assert pr.normalisation.to_dict() == truth_norm.to_dict()
            np.testing.assert_allclose(np.sort_complex(pr.eigenvalues), np.sort_complex(mu), atol=3e-3)
            pr.save(tmp_path / "m")
            np.testing.assert_array_equal(load(tmp_path / "m").predict(s[None, :1], u[None, :500])[0], pred)
        else:
            assert pr.normalisation.affine
    assert errors["curvature"].max() < 0.08
    assert errors["velocities"][4:].max() > 3 * errors["curvature"][4:].max()


def test_stable_parameterisation_stays_inside_unit_circle() -> None:
    """Data with modes on the unit circle (undamped rotations): the stable model stays |mu| < 1, the free one may not."""
    A, B, _ = linear_system([1.0, 1.0, 0.999], [0.02, 0.05, 0.1])
    eps = simulate(A, B, 6, 300, seed=2)
    cfg = train_config(
        seed=0, p=30, batch_size=64, lr=3e-2, epochs=8, steps_per_epoch=25, val_windows=64, patience=100, max_minutes=0, vehicle_frame=False
    )
    res = train(model_config(K=6, decoder_hidden=(16,), init_radius=(0.95, 0.99)), cfg, eps[:5], eps[5:], UNIT, "ddk")
    mod = np.abs(res.predictor.eigenvalues)
    assert np.all(mod < 1.0)
    assert mod.max() > 0.99  # it did learn the slow modes, right up against the bound


TINY = model_config(K=8, c=2, encoder_hidden=(8,), decoder_hidden=(8,))


def _tiny_run(kind: str = "ddk", seed: int = 3, **over):
    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 4, 120, seed=4)
    base = dict(
        seed=seed,
        p=10,
        batch_size=16,
        lr=1e-2,
        epochs=3,
        steps_per_epoch=5,
        val_windows=32,
        patience=100,
        max_minutes=0,
        offsets=FrameOffsets(dx=1.0, dy=1.0, dpsi_deg=10.0),
    )
    base.update(over)
    return train(TINY, train_config(**base), eps[:3], eps[3:], UNIT, kind)


@pytest.mark.parametrize("kind", ["ddk", "lran"])
def test_same_seed_same_weights(kind: str) -> None:
    a, b = _tiny_run(kind), _tiny_run(kind)
    sa, sb = a.predictor.net.state_dict(), b.predictor.net.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert [r["val_loss"] for r in a.history] == [r["val_loss"] for r in b.history]
    c = _tiny_run(kind, seed=4)
    assert not all(torch.equal(sa[k], c.predictor.net.state_dict()[k]) for k in sa)


def test_best_checkpoint_kept_and_patience_stops() -> None:
    res = _tiny_run(epochs=40, patience=2, lr=0.3)  # a large step size that makes validation wander
    vals = [r["val_loss"] for r in res.history]
    best = res.summary["best_epoch"]
    assert vals[best - 1] == min(v for v in vals if math.isfinite(v))
    assert res.summary["stopped_by"] in ("patience", "diverged")
    assert len(vals) < 40
    # The returned model is the best epoch's, not the last one's: its val loss is the best val loss.
    from ddk.train import evaluate, pick_device
    from ddk.windows import WindowSampler as WS

    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 4, 120, seed=4)
    cfg = train_config(seed=3, p=10, val_windows=32, offsets=FrameOffsets(dx=1.0, dy=1.0, dpsi_deg=10.0))
    val = WS(eps[3:], TINY.c, cfg.p, UNIT, cfg.offsets).fixed(32, np.random.default_rng([3, 1]))
    net = res.predictor.net.float()
    loss, _ = evaluate(net, val, cfg.weights, pick_device("cpu"))
    assert loss == pytest.approx(res.summary["best_val_loss"], rel=1e-5)


def test_progress_called_each_epoch_with_curve_rows() -> None:
    rows: list[dict] = []
    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 4, 120, seed=4)
    cfg = train_config(seed=0, p=10, batch_size=16, epochs=2, steps_per_epoch=2, val_windows=16, max_minutes=0)
    train(TINY, cfg, eps[:3], eps[3:], UNIT, "wddk", progress=rows.append)
    assert [r["epoch"] for r in rows] == [1, 2]
    assert {"train_loss", "val_loss", "train_loss_mr", "val_loss_l"} <= set(rows[0])


def test_windows_frame_change_and_offsets() -> None:
    rng = np.random.default_rng(0)
    T = 50
    states = np.column_stack(
        [np.linspace(100, 140, T), np.linspace(-20, 5, T), np.linspace(0.3, 1.2, T), np.full(T, 10.0), np.zeros(T), np.full(T, 0.1)]
    )
    controls = rng.normal(size=(T, 2))
    off = FrameOffsets(dx=2.0, dy=1.0, dpsi_deg=math.degrees(0.2))
    sampler = WindowSampler([(states, controls), (states[:5], controls[:5])], history=3, horizon=10, normalisation=UNIT, offsets=off)
    assert sampler.episodes_short == 1 and sampler.n_windows == T - 13 + 1
    b = sampler.sample(200, rng)
    assert b.states.shape == (200, 13, 6) and b.controls.shape == (200, 10, 2)
    # Step 0 (row c - 1) sits at minus the offset from the frame origin: within the offset box, rotated.
    p0 = b.states[:, 2, :3].astype(float)
    assert np.all(np.hypot(p0[:, 0], p0[:, 1]) <= math.hypot(2.0, 1.0) + 1e-4)
    assert np.all(np.abs(p0[:, 2]) <= 0.2 + 1e-6)
    assert np.abs(p0[:, 2]).max() > 0.1  # offsets are drawn, not zero
    # Velocities are untouched; every window is a rigid motion of a true piece of the episode.
    np.testing.assert_allclose(b.states[:, :, 3:], np.broadcast_to(states[0, 3:], (200, 13, 3)), atol=1e-6)
    zero = WindowSampler([(states, controls)], 1, 10, UNIT, FrameOffsets(dx=0.0, dy=0.0, dpsi_deg=0.0))
    bz = zero.gather(np.array([7]), rng)
    np.testing.assert_allclose(bz.states[0, 0, :3], 0.0, atol=1e-6)
    back = from_vehicle_frame(bz.states[0].astype(float), states[7, :3])
    np.testing.assert_allclose(back, states[7:18], atol=1e-4)
    np.testing.assert_allclose(bz.controls[0], controls[7:17], atol=1e-6)


def test_strided_loss_estimates_the_full_sum() -> None:
    """loss_stride s: L_mr is s x the sum over every s-th step, close to the paper's full sum on smooth errors."""
    from ddk.losses import LossWeights, koopman_loss
    from ddk.model import KoopmanNet

    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 2, 200, seed=5)
    sampler = WindowSampler(eps, 1, 100, UNIT, vehicle_frame=False)
    b = sampler.sample(32, np.random.default_rng(0))
    torch.manual_seed(0)
    net = KoopmanNet(model_config(K=8, encoder_hidden=(8,), decoder_hidden=(8,)), "ddk")
    s, u = torch.from_numpy(b.states), torch.from_numpy(b.controls)
    with torch.no_grad():
        _, full = koopman_loss(net(s, u), net, LossWeights())
        _, strided = koopman_loss(net(s, u, stride=5), net, LossWeights())
    assert strided["loss_mr"] == pytest.approx(full["loss_mr"], rel=0.1)
    assert strided["loss_r"] == pytest.approx(full["loss_r"], rel=0.1)
    with pytest.raises(ValueError, match="loss_stride"):
        train_config(p=80, loss_stride=7)


def test_cosine_schedule_ends_at_lr_final() -> None:
    res = _tiny_run(epochs=4, lr=1e-2, lr_schedule="cosine", lr_final=0.1)
    lrs = [r["lr"] for r in res.history]
    assert lrs == sorted(lrs, reverse=True) and lrs[-1] == pytest.approx(1e-3)


def test_same_seed_same_weights_with_strided_loss_and_cosine() -> None:
    over: dict[str, Any] = dict(loss_stride=5, lr_schedule="cosine")
    a, b = _tiny_run(**over), _tiny_run(**over)
    sa, sb = a.predictor.net.state_dict(), b.predictor.net.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize(
    "head, steps",
    [(0, [0, 10, 20, 30, 40]), (4, [0, 1, 2, 3, 4, 10, 20, 30, 40])],  # the scored steps written out: the oracle
)
def test_scored_sampler_draws_exactly_the_scored_rows_of_the_full_windows(head: int, steps: list[int]) -> None:
    """sample_scored = sample, same generator: the same windows and frames, bit for bit at the scored rows (with a
    head, steps 1 .. head too)."""
    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 3, 200, seed=7)
    for c in (1, 3):
        sampler = WindowSampler(eps, c, 40, UNIT, FrameOffsets(dx=2.0, dy=1.0, dpsi_deg=math.degrees(0.3)))
        full = sampler.sample(50, np.random.default_rng(9))
        scored = sampler.sample_scored(50, np.random.default_rng(9), 10, head)
        assert scored.states.shape == (50, len(steps), c, 6)
        rows = np.array(steps)[:, None] + np.arange(c)[None]  # each step's c frames, oldest first
        np.testing.assert_array_equal(sampler.scored_rows(10, head), rows)
        np.testing.assert_array_equal(scored.states, full.states[:, rows])
        np.testing.assert_array_equal(scored.controls, full.controls)
        np.testing.assert_array_equal(
            sampler.fixed(20, np.random.default_rng(2), 10, head).states, sampler.fixed(20, np.random.default_rng(2)).states[:, rows]
        )
    with pytest.raises(ValueError, match="divide"):
        sampler.scored_rows(7)


def test_residual_readout_trains_on_the_linear_oracle() -> None:
    """On an exactly linear system the residual read-out (no features: z = s) is the subsystem itself."""
    import dataclasses

    A, B, mu = linear_system([0.995, 0.98, 0.96], [0.03, 0.08, 0.15])
    eps = simulate(A, B, 12, 600, seed=1)
    for readout in ("residual", "modes"):
        res = train(dataclasses.replace(ORACLE_MODEL, readout=readout), dataclasses.replace(ORACLE_TRAIN, epochs=60), eps[:10], eps[10:], UNIT)
        pr = res.predictor
        np.testing.assert_allclose(np.sort_complex(pr.eigenvalues), np.sort_complex(mu), atol=3e-3)
        s, u = eps[11]
        np.testing.assert_allclose(pr.predict(s[None, :1], u[None, :500]), pr.predict_subsystem(s[None, :1], u[None, :500]), atol=1e-12)
        assert np.abs(pr.predict(s[None, :1], u[None, :500])[0] - s[:501]).max() < 0.06 * np.abs(s[:501]).max()


def test_min_delta_ends_a_creeping_run_and_rows_carry_progress() -> None:
    rows: list[dict] = []
    res = _tiny_run(epochs=60, patience=6, min_delta=0.5, lr=1e-3)  # only halving the loss counts
    assert res.summary["stopped_by"] == "patience" and res.summary["epochs_run"] < 60
    assert res.summary["late_gain"] is not None and res.summary["late_gain"] >= 0
    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 4, 120, seed=4)
    cfg = train_config(seed=0, p=10, batch_size=16, epochs=3, steps_per_epoch=2, val_windows=16, max_minutes=0, threads=1)
    train(TINY, cfg, eps[:3], eps[3:], UNIT, "ddk", progress=rows.append)
    assert [r["epochs"] for r in rows] == [3, 3, 3] and rows[-1]["eta_s"] == 0.0
    assert rows[0]["eta_s"] >= 0 and math.isfinite(rows[0]["val_loss"])


def _arc(T: int = 101) -> np.ndarray:
    """Physically consistent states: speed and yaw rate vary, the pose is their trapezoidal integral."""
    from ddk.kinematics import integrate_pose

    t = np.arange(T) * 0.02
    s = np.zeros((T, 6))
    s[0, :3] = (1.0, -2.0, 0.3)
    s[:, 3], s[:, 4], s[:, 5] = 12 + np.sin(t), 0.2 * np.cos(t), 0.3 * np.sin(0.5 * t)
    return integrate_pose(s)


def test_pick_pose_takes_the_read_out_that_predicts_the_position_better() -> None:
    """Oracle: exact velocities with a pose 0.5 m off -> kinematic (RMSE 0 against 0.5); the exact
    pose with velocities 10 % off -> latent (RMSE 0)."""
    from ddk.train import pick_pose

    true = np.stack([_arc(), _arc()])
    off = true.copy()
    off[:, 1:, 0] += 0.3
    off[:, 1:, 1] += 0.4
    got = pick_pose(off, true)
    assert got["chosen"] == "per_step" and got["kinematic_weight"] == [1.0] * 101 and "switch_steps" not in got
    assert pick_pose(off, true, "choose")["switch_steps"] == []
    assert got["position_rmse_m"]["latent"] == pytest.approx(0.5, rel=1e-12)
    assert got["position_rmse_m"]["kinematic"] < 1e-12 and got["position_rmse_m"]["per_step"] < 1e-12
    slow = true.copy()
    slow[:, 1:, 3] *= 0.9
    got = pick_pose(slow, true)
    assert got["kinematic_weight"] == [1.0] + [0.0] * 100  # step 0: both poses are the current one
    assert got["position_rmse_m"]["latent"] == got["position_rmse_m"]["per_step"] == 0.0 and got["position_rmse_m"]["kinematic"] > 0.1


def _held_model(A: np.ndarray, B: np.ndarray):
    """A real KoopmanPredictor whose latent is the state itself (deepedmd, K = m, residual read-out: read(z) = z)
    with the dense operator set by hand: z' = A z + B u, unit normalisation."""
    from ddk.koopman import DenseOperator
    from ddk.model import KoopmanNet, KoopmanPredictor

    net = KoopmanNet(model_config(K=6, c=1, encoder_hidden=(), decoder_hidden=(4,), readout="residual"), "deepedmd")
    assert isinstance(net.operator, DenseOperator)
    with torch.no_grad():
        net.operator.A.copy_(torch.as_tensor(A))
        net.B.copy_(torch.as_tensor(B))
    return KoopmanPredictor(net, Normalisation(STATE, ("u1", "u2"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2)))


def test_choose_pose_picks_the_read_out_better_by_construction() -> None:
    """Oracles by construction, the errors in closed form.
    (1) A model that holds the state (A = I, B = 0) on a constant-speed circle (radius R = v / r, drawn
    here, not integrated): its latent pose never leaves the start, an error of the chord 2 R sin(k r dt / 2)
    at step k; its velocities are exact, so the integrated pose is the circle (trapezoidal error < 1 mm).
    (2) On a straight line at 10 m/s, a model whose pose moves exactly 0.2 m a step (x += u, u = 0.2) and
    whose speed is wrong (5 m/s): the latent pose is exact; the kinematic one integrates the wrong speed,
    an error of dt (5 k - 2.5) m at step k (the trapezoid's first step averages 10 and 5).
    The rule "choose" takes the better read-out at every step; "blend" (the default) weighs it ~1."""
    from ddk.train import choose_pose
    from ddk.windows import WindowSampler

    dt, p, T = DT, 50, 120
    still = FrameOffsets(dx=0.0, dy=0.0, dpsi_deg=0.0)
    v, r = 12.0, 0.4
    R, t = v / r, np.arange(T) * dt
    circle = np.stack([R * np.sin(r * t), R * (1 - np.cos(r * t)), r * t, np.full(T, v), np.zeros(T), np.full(T, r)], axis=1)
    sampler = WindowSampler([(circle, np.zeros((T, 2)))], 1, p, _held_model(np.eye(6), np.zeros((6, 2))).normalisation, still, False)
    got = choose_pose(_held_model(np.eye(6), np.zeros((6, 2))), sampler, 20, np.random.default_rng(0), rule="choose")
    k = np.arange(1, p + 1)
    assert got["kinematic_weight"][1:] == [1.0] * p
    assert got["position_rmse_m"]["latent"] == pytest.approx(np.sqrt(np.mean((2 * R * np.sin(k * r * dt / 2)) ** 2)), rel=1e-6)  # windows are float32
    assert got["position_rmse_m"]["kinematic"] < 1e-3

    line = np.zeros((T, 6))
    line[:, 0], line[:, 3] = 10.0 * t, 10.0
    A = np.eye(6)
    A[3, 3] = 0.0  # the speed is forgotten ...
    B = np.zeros((6, 2))
    B[0, 0], B[3, 0] = 1.0, 25.0  # ... x += u (0.2 m, exact), vx = 25 u = 5 m/s (half the truth)
    controls = np.tile([10.0 * dt, 0.0], (T, 1))
    sampler = WindowSampler([(line, controls)], 1, p, _held_model(A, B).normalisation, still, False)
    got = choose_pose(_held_model(A, B), sampler, 20, np.random.default_rng(0), rule="choose")
    # the kinematic error dt (5 k - 2.5) m reaches the latent's rounding (float32 windows) only at step 0
    assert got["kinematic_weight"][1:] == [0.0] * p and got["position_rmse_m"]["latent"] < 1e-5
    assert got["position_rmse_m"]["kinematic"] == pytest.approx(np.sqrt(np.mean((dt * (5 * k - 2.5)) ** 2)), rel=1e-6)
    blend = choose_pose(_held_model(A, B), sampler, 20, np.random.default_rng(0))
    assert blend["rule"] == "blend" and max(blend["kinematic_weight"][1:]) < 1e-3


def test_pose_auto_is_resolved_by_training_and_recorded(tmp_path: Path) -> None:
    """model.pose auto: training fits the per-step pose read-out on validation windows drawn from their own
    stream (the network's weights equal a latent-pose run's), keeps pose auto with the fitted weights (one
    per step 0..p) and records the three errors; the weights survive the model file."""

    names = STATE
    norm = Normalisation(names, ("u1", "u2"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))
    A, B, _ = linear_system([0.99, 0.97, 0.95], [0.05, 0.1, 0.2])
    eps = simulate(A, B, 4, 120, seed=4)
    cfg = train_config(
        seed=3, p=10, batch_size=16, lr=1e-2, epochs=2, steps_per_epoch=5, val_windows=32, patience=100, max_minutes=0, pose_scale=False
    )

    def fit(pose: str, scale: bool = False, norm: Normalisation = norm) -> Any:
        """The same small DDK trained with model.pose `pose`, train.pose_scale `scale`, on the same episodes."""
        return train(
            model_config(K=8, c=1, encoder_hidden=(8,), decoder_hidden=(8,), pose=pose),
            dataclasses.replace(cfg, pose_scale=scale),
            eps[:3],
            eps[3:],
            norm,
            "ddk",
        )

    auto = fit("auto")
    latent = fit("latent")
    sa, sl = auto.predictor.net.state_dict(), latent.predictor.net.state_dict()
    assert all(torch.equal(sa[k], sl[k]) for k in sa)
    choice = auto.summary["pose"]
    assert choice["chosen"] == "per_step" and auto.predictor.pose == "auto" == auto.predictor.net.cfg.pose
    w = auto.predictor.pose_weights
    assert w is not None and len(w) == cfg.p + 1 and np.all((w >= 0) & (w <= 1)) and w[0] == 1.0 and "kinematic_weight" not in choice
    assert set(choice["position_rmse_m"]) == {"latent", "kinematic", "per_step"} and choice["windows"] == cfg.val_windows
    assert choice["position_rmse_m"]["per_step"] <= min(choice["position_rmse_m"]["latent"], choice["position_rmse_m"]["kinematic"]) + 1e-12
    auto.predictor.save(tmp_path / "auto")
    np.testing.assert_array_equal(load(tmp_path / "auto").pose_weights, w)
    assert "pose" not in latent.summary and latent.predictor.pose == "latent"
    # train.pose_scale: the same network, the velocity scale fitted beside the weights (or why not), kept in the file
    scaled = fit("auto", scale=True)
    ss = scaled.predictor.net.state_dict()
    assert all(torch.equal(sa[k], ss[k]) for k in sa)
    s_choice = scaled.summary["pose"]
    assert scaled.predictor.pose_scale is not None and scaled.predictor.pose_scale.shape == (2,)  # (0.49, 2.04): these "poses" are not kinematic
    assert "kinematic_unscaled" in s_choice["position_rmse_m"] and "velocity_scale_not_fitted" not in s_choice
    scaled.predictor.save(tmp_path / "scaled")
    np.testing.assert_array_equal(load(tmp_path / "scaled").pose_scale, scaled.predictor.pose_scale)
    assert "velocity_scale" not in s_choice  # in the model file, not the summary
    with pytest.raises(ConfigError, match=r"train.pose_scale: .*needs model.pose auto, not 'kinematic'"):
        fit("kinematic", scale=True)
    # a latent pose has no integral to scale: the default pose_scale trains it as before, no scale in the file
    lat = fit("latent", scale=True)
    assert lat.predictor.pose_scale is None and "pose" not in lat.summary
    assert all(torch.equal(v, sl[k]) for k, v in lat.predictor.net.state_dict().items())
    # states that are not DESIGN.md's: nothing to integrate
    other = fit("auto", norm=UNIT)
    assert other.predictor.pose == "latent" and "are not" in other.summary["pose"]["reason"]


def test_sampled_controls_are_the_episode_rows_normalised() -> None:
    """The sampler normalises the controls once up front: each window's controls are still its own
    rows u_0 .. u_(p-1) of the episode (from the current state's row on), normalised, as float32."""
    rng = np.random.default_rng(4)
    eps = [(rng.normal(0, 3, (120, 6)), rng.normal(0.5, 2, (120, 2))) for _ in range(2)]
    norm = Normalisation(STATE, ("steer", "pedal"), np.zeros(6), np.ones(6), np.array([0.2, -0.3]), np.array([1.5, 0.7]))
    for c in (1, 3):
        sampler = WindowSampler(eps, c, 40, norm)
        starts = np.array([0, 17, 120 + 5, 120 + 120 - 40 - c])  # row indices: episode 1 begins at row 120
        batch = sampler.gather(starts, np.random.default_rng(0), 10)
        for w, start in enumerate(starts):
            e, row = divmod(int(start), 120)
            u = eps[e][1][row + c - 1 : row + c - 1 + 40]
            want = ((u - np.array([0.2, -0.3])) / np.array([1.5, 0.7])).astype(np.float32)
            np.testing.assert_array_equal(batch.controls[w], want)
        assert batch.controls.dtype == np.float32
