"""The network, its variants, the predictor contract, and save -> load."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from ddk.channels import STATE
from ddk.errors import ModelFileError
from ddk.koopman import CoupledOperator
from ddk.model import VARIANTS, KoopmanNet, KoopmanPredictor, ModelConfig, load
from ddk.model_config import Readout, StateDynamics
from ddk.modelfile import write_config
from ddk.normalise import Normalisation
from ddk.predictor import Predictor
from ddk.registry import load_model

NORM = Normalisation(
    state_names=STATE,
    control_names=("steer", "pedal"),
    state_center=np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0]),
    state_scale=np.array([5.0, 2.0, 0.3, 4.0, 0.5, 0.2]),
    control_center=np.array([0.0, 0.1]),
    control_scale=np.array([3.0, 0.9]),
)
# The initialisation and decoder these tests were written for (not the shipped params.yaml's).
SPREAD_INIT: dict[str, Any] = dict(
    init_radius=(0.9, 0.999), init_angle_max=0.2, readout="paper", state_dynamics="diagonal", pose="latent", input_lag_s=()
)
SMALL = ModelConfig(K=10, c=2, encoder_hidden=(16,), decoder_hidden=(16, 16), **SPREAD_INIT)


def _predictor(kind: str, cfg: ModelConfig = SMALL, seed: int = 0) -> KoopmanPredictor:
    torch.manual_seed(seed)
    return KoopmanPredictor(KoopmanNet(cfg, kind), NORM, {"note": "untrained"})


def _inputs(cfg: ModelConfig, B: int = 3, H: int = 25, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    states = NORM.denormalise_state(rng.uniform(-1, 1, (B, cfg.c, cfg.m)))
    controls = NORM.denormalise_control(rng.uniform(-1, 1, (B, H, cfg.n)))
    return states, controls


@pytest.mark.parametrize("kind", sorted(VARIANTS))
def test_predict_is_the_linear_latent_rollout(kind: str) -> None:
    """predict == decoder(A^k z0 + sum A^(k-1-i) B u_i), with A, B, encode taken from the accessors."""
    pr = _predictor(kind)
    assert isinstance(pr, Predictor) and pr.kind == kind and pr.history == SMALL.c
    states, controls = _inputs(SMALL)
    out = pr.predict(states, controls)
    assert out.shape == (3, 26, 6)
    z = pr.encode(NORM.normalise_state(states))
    assert z.shape == (3, SMALL.K)
    A, B = pr.A, pr.B
    un = NORM.normalise_control(controls)
    zs = [z]
    for k in range(controls.shape[1]):
        zs.append(zs[-1] @ A.T + un[:, k] @ B.T)
    want = NORM.denormalise_state(pr.decode(np.stack(zs, 1)))
    np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.sort_complex(pr.eigenvalues), np.sort_complex(np.linalg.eigvals(A)), atol=1e-6)


def test_concatenated_latent_starts_with_the_state() -> None:
    pr = _predictor("ddk")
    states, _ = _inputs(SMALL)
    sn = NORM.normalise_state(states)
    np.testing.assert_allclose(pr.encode(sn)[:, :6], sn[:, -1], atol=1e-12)
    assert pr.concat_state and not _predictor("wddk").concat_state


def test_subsystem_is_the_leading_block_and_decoupled() -> None:
    """Block-diagonal A with even m: the subsystem alone evolves like the first m latent entries."""
    pr = _predictor("ddk")
    states, controls = _inputs(SMALL)
    sub = pr.predict_subsystem(states, controls)
    z = pr.encode(NORM.normalise_state(states))
    un = NORM.normalise_control(controls)
    for k in range(controls.shape[1]):
        z = z @ pr.A.T + un[:, k] @ pr.B.T
    np.testing.assert_allclose(NORM.normalise_state(sub[:, -1]), z[:, :6], atol=1e-9)
    np.testing.assert_allclose(pr.A_m, pr.A[:6, :6])
    assert np.all(pr.A[:6, 6:] == 0) and np.all(pr.A[6:, :6] == 0)
    with pytest.raises(ValueError, match="interpretable"):
        _predictor("lran").predict_subsystem(states, controls)


def test_dense_variants_have_dense_trainable_matrix() -> None:
    net = KoopmanNet(SMALL, "deepedmd")
    names = dict(net.named_parameters())
    assert names["operator.A"].shape == (10, 10)
    assert "operator.nu" not in names
    assert "operator.nu" in dict(KoopmanNet(SMALL, "wddk").named_parameters())


def test_bad_input_shapes_are_refused() -> None:
    pr = _predictor("ddk")
    states, controls = _inputs(SMALL)
    with pytest.raises(ValueError, match="states must be"):
        pr.predict(states[:, -1:], controls)
    with pytest.raises(ValueError, match="controls must be"):
        pr.predict(states, controls[..., :1])


@pytest.mark.parametrize("kind", ["ddk", "deepedmd"])
def test_save_load_identical_predictions(tmp_path: Path, kind: str) -> None:
    pr = _predictor(kind)
    states, controls = _inputs(SMALL)
    pr.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")  # through the registry, as evaluation does
    assert isinstance(loaded, KoopmanPredictor) and loaded.kind == kind
    np.testing.assert_array_equal(loaded.predict(states, controls), pr.predict(states, controls))
    cfg = json.loads((tmp_path / "m" / "config.json").read_text())
    assert cfg["kind"] == kind and cfg["model"]["K"] == 10
    assert cfg["normalisation"] == NORM.to_dict()
    mu = np.array(cfg["eigenvalues"]["real"]) + 1j * np.array(cfg["eigenvalues"]["imag"])
    np.testing.assert_allclose(np.sort_complex(mu), np.sort_complex(pr.eigenvalues), atol=1e-6)
    np.testing.assert_allclose(np.array(cfg["subsystem"]["A_m"]), pr.A_m, atol=1e-7)
    assert cfg["training"] == {"note": "untrained"}


def test_tampered_weights_refused(tmp_path: Path) -> None:
    _predictor("ddk").save(tmp_path)
    w = tmp_path / "weights.safetensors"
    data = bytearray(w.read_bytes())
    data[-3] ^= 0x01  # one flipped bit in a weight
    w.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="checksum"):
        load(tmp_path)


def test_weights_of_another_model_refused(tmp_path: Path) -> None:
    _predictor("ddk").save(tmp_path / "a")
    _predictor("ddk", ModelConfig(K=12, c=2, encoder_hidden=(16,), decoder_hidden=(16, 16), **SPREAD_INIT)).save(tmp_path / "b")
    cfg_a = json.loads((tmp_path / "a" / "config.json").read_text())
    cfg_b = json.loads((tmp_path / "b" / "config.json").read_text())
    # A config that claims K=12 with a's weights (and a's checksum, so only the shapes disagree).
    cfg_a["model"] = cfg_b["model"]
    write_config(tmp_path / "a", cfg_a)
    with pytest.raises(ModelFileError, match="shape|missing"):
        load(tmp_path / "a")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d.update(kind="edmdc_typo"), "kind"),
        (lambda d: d["model"].update(bogus=1), "unknown model keys"),
        (lambda d: d["normalisation"].update(format_version=0), "normalisation"),
    ],
)
def test_mismatched_config_refused(tmp_path: Path, edit, message: str) -> None:
    _predictor("ddk").save(tmp_path)
    path = tmp_path / "config.json"
    d = json.loads(path.read_text())
    edit(d)
    path.write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match="content differs from its checksum"):  # an edit by hand
        load(tmp_path)
    write_config(tmp_path, d)  # the same content sealed anew: the checks behind the checksum
    with pytest.raises(ModelFileError, match=message):
        load(tmp_path)


def test_missing_or_garbage_files_refused(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="no config.json"):
        load(tmp_path)
    _predictor("ddk").save(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load(tmp_path)


@pytest.mark.parametrize("kind", sorted(VARIANTS))
def test_strided_forward_is_every_stride_th_step_of_the_full_forward(kind: str) -> None:
    """forward(stride=s) scores exactly steps 0, s, .. p of forward(stride=1), for c > 1 too."""
    torch.manual_seed(5)
    net = KoopmanNet(SMALL, kind).double()
    states = torch.randn(2, 24 + SMALL.c, SMALL.m, dtype=torch.float64)
    controls = torch.randn(2, 24, SMALL.n, dtype=torch.float64)
    with torch.no_grad():
        full, strided = net(states, controls), net(states, controls, stride=6)
        stepwise = net(states, controls, stepwise=True, stride=6)
    for key in ("s_true", "z_enc", "z_roll", "s_rec", "s_pred"):
        assert strided[key].shape[1] == 5
        np.testing.assert_allclose(strided[key].numpy(), full[key][:, ::6].numpy(), atol=1e-10)
        np.testing.assert_allclose(stepwise[key].numpy(), full[key][:, ::6].numpy(), atol=1e-10)


def test_identical_models_write_identical_bytes(tmp_path):
    # DVC hashes the model directory: the same weights must give the same file, byte for byte.
    import hashlib

    from ddk.model import KoopmanNet, ModelConfig, save

    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(K=8, **SPREAD_INIT), "wddk")
    digests = set()
    for i in range(6):
        save(net, NORM, tmp_path / str(i))
        digests.add(hashlib.md5((tmp_path / str(i) / "weights.safetensors").read_bytes()).hexdigest())
    assert len(digests) == 1


RESIDUAL = ModelConfig(K=10, c=1, encoder_hidden=(16,), decoder_hidden=(16, 16), **{**SPREAD_INIT, "readout": "residual"})


@pytest.mark.parametrize("kind", ["ddk", "deepedmd"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_residual_readout_returns_the_initial_state_exactly(kind: str, seed: int) -> None:
    """Step 0 of a prediction is s_0 itself, for any weights and any state: no reconstruction floor."""
    pr = _predictor(kind, RESIDUAL, seed)
    states, controls = _inputs(RESIDUAL, B=64, H=30, seed=seed + 10)
    states = states * np.array([40.0, 40.0, 3.0, 1.0, 1.0, 1.0])  # far outside the normalised range too
    out = pr.predict(states, controls)
    np.testing.assert_allclose(out[:, 0], states[:, -1], rtol=1e-13, atol=1e-12)
    assert np.abs(out[:, 1:] - out[:, :1]).max() > 1e-3  # and it does move afterwards
    # The paper's decoder on the same network has the floor.
    paper = _predictor(kind, dataclasses.replace(RESIDUAL, readout="paper"), seed)
    assert np.abs(paper.predict(states, controls)[:, 0] - states[:, -1]).max() > 1e-2


def test_residual_readout_of_hand_set_linear_networks_is_known_in_closed_form() -> None:
    """Oracle: weights set by hand. The encoder outputs the constants (1, 2) whatever the state; the
    decoder is linear, reads only the two features (3 f_0 into x, -0.5 f_1 into y) and has a bias.
    The residual read-out moves the state part by the decoder's change between z and the latent of z's
    own state, [s; 1; 2]: dx = 3 (f_0 - 1), dy = -0.5 (f_1 - 2); the bias cancels."""
    cfg = ModelConfig(K=8, c=1, encoder_hidden=(), decoder_hidden=(), **{**SPREAD_INIT, "readout": "residual"})
    net = KoopmanNet(cfg, "ddk").double()
    assert net.encoder is not None
    enc, dec = net.encoder[0], net.decoder[0]  # one Linear each (no hidden layers)
    assert isinstance(enc, torch.nn.Linear) and isinstance(dec, torch.nn.Linear)
    with torch.no_grad():
        enc.weight.zero_()
        enc.bias.copy_(torch.tensor([1.0, 2.0]))
        dec.weight.zero_()
        dec.weight[0, 6], dec.weight[1, 7] = 3.0, -0.5
        dec.bias.copy_(torch.arange(6.0) + 10.0)
    s = [0.5, -1.0, 0.2, 12.0, 0.1, -0.3]
    z = torch.tensor([[*s, 2.0, 7.0], [*s, 1.0, 2.0], [*s, 0.0, 0.0]], dtype=torch.float64)
    want = np.array(
        [
            [0.5 + 3.0, -1.0 - 2.5, 0.2, 12.0, 0.1, -0.3],  # f = (2, 7): dx = 3 (2 - 1) = 3, dy = -0.5 (7 - 2) = -2.5
            s,  # f = (1, 2): z is on the manifold, the state part itself
            [0.5 - 3.0, -1.0 + 1.0, 0.2, 12.0, 0.1, -0.3],  # f = (0, 0): dx = 3 (0 - 1) = -3, dy = -0.5 (0 - 2) = 1
        ]
    )
    np.testing.assert_allclose(net.read(z).detach().numpy(), want, rtol=0, atol=1e-12)


def test_residual_readout_ignores_what_the_decoder_ignores() -> None:
    """Property of any correct residual read-out, with the hidden layers of RESIDUAL: a decoder blind to the
    features (first layer's feature columns zero) decodes z and its projection alike, so the read-out is the
    state part exactly, on or off the manifold; a decoder that sees them moves it."""
    torch.manual_seed(3)
    net = KoopmanNet(RESIDUAL, "ddk").double()
    z = torch.randn(7, RESIDUAL.K, dtype=torch.float64) * 3.0
    assert np.abs(net.read(z).detach().numpy() - z[:, :6].numpy()).max() > 1e-3
    first = net.decoder[0]
    assert isinstance(first, torch.nn.Linear)
    with torch.no_grad():
        first.weight[:, 6:] = 0.0
    np.testing.assert_allclose(net.read(z).detach().numpy(), z[:, :6].numpy(), rtol=0, atol=1e-12)


def test_readout_choice_per_variant() -> None:
    assert KoopmanNet(RESIDUAL, "ddk_paper").cfg.readout == "paper"  # the paper's decoder, scored beside ddk
    assert KoopmanNet(RESIDUAL, "ddk").cfg.readout == "residual"
    assert KoopmanNet(RESIDUAL, "wddk").cfg.readout == "paper"  # no state in z: the variant fixes it
    with pytest.raises(ValueError, match="c = 1"):
        KoopmanNet(dataclasses.replace(RESIDUAL, c=2), "ddk")
    with pytest.raises(ValueError, match="readout"):
        ModelConfig(readout="magic")  # type: ignore[arg-type]  # deliberately no read-out: the runtime check under test


def test_residual_model_round_trips_and_old_files_mean_paper(tmp_path: Path) -> None:
    pr = _predictor("ddk", RESIDUAL, 4)
    pr.save(tmp_path / "r")
    back = load(tmp_path / "r")
    assert back.config.readout == "residual"
    states, controls = _inputs(RESIDUAL)
    np.testing.assert_array_equal(back.predict(states, controls), load(tmp_path / "r").predict(states, controls))
    np.testing.assert_allclose(back.predict(states, controls), pr.predict(states, controls), rtol=1e-6, atol=1e-6)
    # A model file from before read-outs existed has no `readout` key: it is the paper's decoder.
    _predictor("ddk").save(tmp_path / "old")
    desc = json.loads((tmp_path / "old" / "config.json").read_text())
    del desc["model"]["readout"]
    write_config(tmp_path / "old", desc)
    assert load(tmp_path / "old").config.readout == "paper"


@pytest.mark.parametrize("readout", ["paper", "residual"])
@pytest.mark.parametrize("kind", sorted(VARIANTS))
def test_scored_rows_forward_equals_the_full_window_forward(kind: str, readout: Readout) -> None:
    """The training path (states at the scored steps only, one decoder call) gives the losses and
    gradients of the full-window path it replaced."""
    from ddk.losses import LossWeights, koopman_loss

    cfg = dataclasses.replace(SMALL, c=1 if readout == "residual" else 2, readout=readout)
    if readout == "residual" and not VARIANTS[kind].concat_state:
        pytest.skip("no state part")
    torch.manual_seed(6)
    net = KoopmanNet(cfg, kind).double()
    states = torch.randn(3, 24 + cfg.c, cfg.m, dtype=torch.float64)
    controls = torch.randn(3, 24, cfg.n, dtype=torch.float64)
    rows = 6 * np.arange(5)[:, None] + np.arange(cfg.c)[None]  # WindowSampler.scored_rows(6)
    scored = states[:, torch.from_numpy(rows)]  # (B, 5, c, m)
    grads = []
    for s in (states, scored):
        loss, terms = koopman_loss(net(s, controls, stride=6), net, LossWeights(alpha_r=3.0))
        grads.append((float(loss.detach()), torch.autograd.grad(loss, list(net.parameters()))))
    assert grads[0][0] == pytest.approx(grads[1][0], rel=1e-12)
    for a, b in zip(grads[0][1], grads[1][1]):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-9, atol=1e-12)


C1 = ModelConfig(K=10, c=1, encoder_hidden=(16,), decoder_hidden=(16, 16))


@pytest.mark.parametrize("activation", ["elu", "relu", "tanh", "silu", "gelu"])
@pytest.mark.parametrize("readout", ["paper", "residual", "modes"])
@pytest.mark.parametrize("state_dynamics", ["diagonal", "coupled"])
def test_read_linearised_is_the_readout_and_its_finite_difference_jacobian(activation: str, readout: Readout, state_dynamics: StateDynamics) -> None:
    """The forward-mode Jacobian against central differences of the model's own read-out, on
    random weights (the modes term made non-zero) and latents off the encoder's manifold."""
    cfg = dataclasses.replace(C1, activation=activation, readout=readout, state_dynamics=state_dynamics)
    pr = _predictor("ddk", cfg, seed=3)
    if readout == "modes":
        with torch.no_grad():
            pr.net.modes.normal_(0.0, 0.5)
    rng = np.random.default_rng(4)
    z = pr.encode(rng.uniform(-1, 1, (7, 1, 6))) + rng.normal(0, 0.3, (7, cfg.K))
    s, J = pr.read_linearised(z)
    np.testing.assert_allclose(s, pr.decode(z), atol=1e-12)
    h = 1e-6
    fd = np.stack([(pr.decode(z + h * e) - pr.decode(z - h * e)) / (2 * h) for e in np.eye(cfg.K)], axis=-1)
    np.testing.assert_allclose(J, fd, atol=1e-7)
    # and torch's reverse mode, row by row
    zt = torch.as_tensor(z).requires_grad_(True)
    out = pr.net.read(zt)
    rows = [torch.autograd.grad(out[:, i].sum(), zt, retain_graph=True)[0].numpy() for i in range(cfg.m)]
    np.testing.assert_allclose(J, np.stack(rows, axis=1), atol=1e-12)


@pytest.mark.parametrize("readout", ["paper", "modes"])
def test_read_linearised_of_some_rows_is_those_rows_of_the_whole(readout: Readout) -> None:
    """rows (DDK-MPC's kinematic pose reads the velocities only): the same values as the whole read-out's rows,
    from the decoder cut to those rows."""
    cfg = dataclasses.replace(C1, readout=readout, state_dynamics="coupled")
    pr = _predictor("ddk", cfg, seed=6)
    if readout == "modes":
        with torch.no_grad():
            pr.net.modes.normal_(0.0, 0.5)
    z = pr.encode(np.random.default_rng(7).uniform(-1, 1, (5, 1, 6))) + np.random.default_rng(8).normal(0, 0.3, (5, cfg.K))
    s, J = pr.read_linearised(z)
    for rows in (slice(3, 6), slice(0, 1), slice(None)):
        sr, Jr = pr.read_linearised(z, rows)
        np.testing.assert_allclose(sr, s[:, rows], atol=1e-13)
        np.testing.assert_allclose(Jr, J[:, rows], atol=1e-13)


def test_read_linearised_follows_the_weights_after_they_change() -> None:
    """The numpy weights are cached on the model: after an in-place edit (an optimiser step, load_state_dict),
    a cast or a replaced parameter, the read-out and its Jacobian are a fresh model's with those weights, not the old ones."""
    cfg = dataclasses.replace(C1, readout="modes", state_dynamics="coupled")
    pr, other = _predictor("ddk", cfg, seed=9), _predictor("ddk", cfg, seed=10)
    z = np.random.default_rng(11).normal(0, 0.5, (4, cfg.K))
    before = pr.read_linearised(z)
    pr.net.load_state_dict(other.net.state_dict())  # in place: copy_ into the same parameters
    for a, b in zip(pr.read_linearised(z), _predictor("ddk", cfg, seed=10).read_linearised(z)):
        np.testing.assert_allclose(a, b, atol=1e-13)
    assert not np.allclose(pr.read_linearised(z)[1], before[1])
    opt = torch.optim.SGD(pr.net.parameters(), lr=0.1)
    pr.net.read(torch.as_tensor(z)).square().sum().backward()
    opt.step()
    stepped = _predictor("ddk", cfg, seed=0)
    stepped.net.load_state_dict(pr.net.state_dict())
    for a, b in zip(pr.read_linearised(z), stepped.read_linearised(z)):
        np.testing.assert_allclose(a, b, atol=1e-13)
    pr.net.float()  # a cast keeps each parameter and its version counter: the dtype tells
    cast = _predictor("ddk", cfg, seed=0)
    cast.net.load_state_dict(pr.net.state_dict())  # the float32-rounded weights, held as float64
    for a, b in zip(pr.read_linearised(z), cast.read_linearised(z)):
        np.testing.assert_allclose(a, b, atol=1e-13)
    pr.net.double()
    pr.net.modes = torch.nn.Parameter(torch.ones_like(pr.net.modes))  # a new parameter object
    fresh = _predictor("ddk", cfg, seed=0)
    fresh.net.load_state_dict(pr.net.state_dict())
    for a, b in zip(pr.read_linearised(z), fresh.read_linearised(z)):
        np.testing.assert_allclose(a, b, atol=1e-13)


def test_coupled_state_dynamics_is_block_triangular_and_rolls_out_exactly() -> None:
    """s' = (I + aD) s + aE g + B_s u, g' = Lambda g + B_g u: the strided rollout equals the
    step-by-step one, the feature block is the eigenvalue operator's, and the subsystem is the state block."""
    cfg = dataclasses.replace(C1, readout="modes", state_dynamics="coupled")
    torch.manual_seed(5)
    net = KoopmanNet(cfg, "ddk").double()
    assert isinstance(net.operator, CoupledOperator)
    with torch.no_grad():
        net.operator.D.normal_(0.0, 0.3)
        net.operator.E.normal_(0.0, 0.3)
    A = net.operator.matrix()
    m = cfg.m
    assert torch.equal(A[m:, :m], torch.zeros(cfg.K - m, m))
    torch.testing.assert_close(A[m:, m:], net.operator.features.matrix().double())
    torch.testing.assert_close(A[:m, :m], torch.eye(m, dtype=A.dtype) + 0.01 * net.operator.D)
    eig = np.sort_complex(net.operator.eigenvalues().numpy())
    np.testing.assert_allclose(eig, np.sort_complex(np.linalg.eigvals(A.detach().numpy())), atol=1e-10)
    z0, u = torch.randn(3, cfg.K, dtype=torch.float64), torch.randn(3, 40, cfg.n, dtype=torch.float64)
    full = net.operator.rollout_stepwise(z0, u @ net.B.T)
    torch.testing.assert_close(net.operator.rollout_strided(z0, u, net.B, 8), full[:, ::8], rtol=1e-10, atol=1e-10)
    Am, Bm = net.subsystem()
    torch.testing.assert_close(Am, A[:m, :m])
    with pytest.raises(ValueError, match="coupled"):
        KoopmanNet(dataclasses.replace(cfg, K=cfg.m), "ddk")  # no features to couple


@pytest.mark.parametrize("readout", ["paper", "modes"])
def test_canonical_frame_predictions_move_with_the_car(readout: Readout) -> None:
    """canonical_frame: the prediction from a state placed anywhere, pointing anywhere, is the
    prediction from the origin moved there (for any weights), and from a state at the origin it is
    the plain prediction; without it the model sees the frame."""
    from ddk.frames import from_vehicle_frame

    cfg = dataclasses.replace(C1, readout=readout, canonical_frame=True)
    pr = _predictor("ddk", cfg, seed=6)
    plain = KoopmanPredictor(KoopmanNet(dataclasses.replace(cfg, canonical_frame=False), "ddk"), NORM)
    plain.net.load_state_dict(pr.net.state_dict())
    states, controls = _inputs(cfg, B=4, H=30, seed=7)
    states[:, :, :3] = 0.0  # at the origin
    origin = np.array([[12.0, -4.0, 2.5], [-3.0, 8.0, -1.0], [0.0, 0.0, 3.1], [100.0, 50.0, -2.9]])
    moved = from_vehicle_frame(states, origin)
    np.testing.assert_allclose(pr.predict(moved, controls), from_vehicle_frame(pr.predict(states, controls), origin), atol=1e-9)
    np.testing.assert_allclose(pr.predict(states, controls), plain.predict(states, controls), atol=1e-12)
    np.testing.assert_allclose(pr.predict_subsystem(moved, controls), from_vehicle_frame(pr.predict_subsystem(states, controls), origin), atol=1e-9)
    assert np.abs(plain.predict(moved, controls) - from_vehicle_frame(plain.predict(states, controls), origin)).max() > 1e-3


def test_only_ddk_takes_the_coupled_dynamics_and_canonical_frame() -> None:
    """The comparison variants stay the paper's methods: with model.state_dynamics coupled and
    canonical_frame on, ddk gets the coupled operator, ddk_paper the paper's eigenvalue operator, and
    the weak and dense variants build (they cannot be coupled) with the frame as given."""
    from ddk.koopman import CoupledOperator
    from ddk.model import variant_config

    cfg = dataclasses.replace(C1, readout="modes", state_dynamics="coupled", canonical_frame=True)
    assert isinstance(KoopmanNet(cfg, "ddk").operator, CoupledOperator)
    for kind in ("ddk_paper", "wddk", "deepedmd", "lran"):
        net = KoopmanNet(cfg, kind)
        assert (net.cfg.state_dynamics, net.cfg.canonical_frame) == ("diagonal", False)
        assert not isinstance(net.operator, CoupledOperator)
        assert variant_config(cfg, kind) == net.cfg
    assert KoopmanNet(cfg, "ddk_paper").cfg.readout == "paper"
    with pytest.raises(ValueError, match="unknown"):
        variant_config(cfg, "nope")


@pytest.mark.parametrize("readout", ["paper", "modes"])
def test_kinematic_pose_is_the_integral_of_the_models_own_velocities(readout: Readout) -> None:
    """pose kinematic: the velocities are the latent model's (identical to the latent-pose view's),
    the pose their planar kinematics from the current pose; step 0 is the given state for the
    exact read-outs. The view shares the trained network."""
    from ddk.kinematics import integrate_pose

    cfg = dataclasses.replace(C1, readout=readout, pose="kinematic")
    pr = _predictor("ddk", cfg, seed=8)
    latent = pr.with_pose("latent")
    assert (pr.pose, latent.pose, latent.net is pr.net) == ("kinematic", "latent", True)
    states, controls = _inputs(cfg, B=4, H=40, seed=9)
    got, lat = pr.predict(states, controls), latent.predict(states, controls)
    np.testing.assert_array_equal(got[..., 3:], lat[..., 3:])
    np.testing.assert_allclose(got, integrate_pose(lat), atol=1e-12)
    if readout == "modes":
        np.testing.assert_allclose(got[:, 0], states[:, -1], atol=1e-12)
    assert np.abs(got[:, 1:, :3] - lat[:, 1:, :3]).max() > 1e-3  # an untrained latent pose is not kinematic
    with pytest.raises(ValueError, match="pose"):
        pr.with_pose("gps")  # type: ignore[arg-type]


def test_only_ddk_takes_the_kinematic_pose_and_old_files_read_latent(tmp_path: Path) -> None:
    cfg = dataclasses.replace(C1, readout="modes", pose="kinematic")
    assert KoopmanNet(cfg, "ddk").cfg.pose == "kinematic"
    for kind in ("ddk_paper", "wddk", "deepedmd", "lran"):
        assert KoopmanNet(cfg, kind).cfg.pose == "latent"
    pr = _predictor("ddk", cfg, seed=2)
    pr.save(tmp_path / "new")
    assert load(tmp_path / "new").pose == "kinematic"
    desc = json.loads((tmp_path / "new" / "config.json").read_text())
    del desc["model"]["pose"]  # a model file from before kinematic poses
    write_config(tmp_path / "new", desc)
    assert load(tmp_path / "new").pose == "latent"


def test_a_kinematic_pose_needs_the_designs_states() -> None:
    other = dataclasses.replace(NORM, state_names=("x", "y", "yaw", "vy", "vx", "yaw_rate"))
    with pytest.raises(ValueError, match="pose kinematic needs the states"):
        KoopmanPredictor(KoopmanNet(dataclasses.replace(C1, pose="kinematic"), "ddk"), other)
    KoopmanPredictor(KoopmanNet(dataclasses.replace(C1, pose="latent"), "ddk"), other)


@pytest.mark.parametrize("readout", ["residual", "modes"])
@pytest.mark.parametrize("state_dynamics", ["diagonal", "coupled"])
def test_training_forward_predicts_each_scored_step_from_a_plain_step_by_step_rollout(readout: Readout, state_dynamics: StateDynamics) -> None:
    """The training forward (which reads the rollout from step 1 on) against a loop over the horizon:
    z_(k+1) = A z_k + B u_k one step at a time from the encoded s_0, each scored step read on its own;
    step 0 is s_0 itself, which is what the read-out gives there for any weights."""
    cfg = dataclasses.replace(RESIDUAL, readout=readout, state_dynamics=state_dynamics)
    torch.manual_seed(11)
    net = KoopmanNet(cfg, "ddk").double()
    if readout == "modes":
        with torch.no_grad():
            net.modes.normal_()  # a non-zero C, so its term is exercised too
    frames = torch.randn(3, 5, 1, cfg.m, dtype=torch.float64)  # the scored steps 0, 6, .., 24 (c = 1)
    controls = torch.randn(3, 24, cfg.n, dtype=torch.float64)
    with torch.no_grad():
        out = net(frames, controls, stride=6)
        A, B = net.operator.matrix(), net.B
        z = net.lift_frames(frames[:, 0])
        want = [frames[:, 0, -1]]
        for k in range(24):
            z = z @ A.T + controls[:, k] @ B.T
            if (k + 1) % 6 == 0:
                want.append(net.read(z))
    np.testing.assert_allclose(out["s_pred"].numpy(), torch.stack(want, 1).numpy(), rtol=1e-10, atol=1e-12)
    assert float((out["s_pred"][:, 1:] - out["s_true"][:, 1:]).abs().max()) > 1e-3  # untrained: the steps are predictions


def test_in_place_elu_gives_the_out_of_place_gradients() -> None:
    """ELU runs in place (autograd takes its slope from the output): the loss and gradients are those
    of torch's out-of-place ELU, whose backward recomputes the slope from the input."""
    from ddk.losses import LossWeights, koopman_loss

    cfg = dataclasses.replace(RESIDUAL, readout="modes", state_dynamics="coupled", activation="elu")
    torch.manual_seed(12)
    net = KoopmanNet(cfg, "ddk").double()
    plain = copy.deepcopy(net)
    elus = [m for m in plain.modules() if isinstance(m, torch.nn.ELU)]
    assert elus and all(m.inplace for m in elus)
    for m in elus:
        m.inplace = False
    frames = torch.randn(4, 5, 1, cfg.m, dtype=torch.float64)
    controls = torch.randn(4, 24, cfg.n, dtype=torch.float64)
    got = []
    for n in (net, plain):
        loss, _ = koopman_loss(n(frames, controls, stride=6), n, LossWeights(alpha_r=3.0, horizon_gamma=1.5))
        got.append((float(loss.detach()), torch.autograd.grad(loss, list(n.parameters()))))
    assert got[0][0] == got[1][0]  # the forward is the same kernel
    for a, b in zip(got[0][1], got[1][1]):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-12, atol=1e-14)
