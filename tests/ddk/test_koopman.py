"""Closed-form powers and rollouts of the latent operator against direct matrix arithmetic."""

from __future__ import annotations

from typing import cast

import numpy as np
import pytest
import torch

from ddk.koopman import DenseOperator, EigenOperator, block_matrix, rollout_stepwise


@pytest.mark.parametrize("K", [16, 7, 1])
@pytest.mark.parametrize("stable", [True, False])
def test_closed_form_rollout_equals_stepwise(K: int, stable: bool) -> None:
    torch.manual_seed(K)
    op = EigenOperator(K, stable=stable).double()
    z0 = torch.randn(4, K, dtype=torch.float64)
    v = torch.randn(4, 300, K, dtype=torch.float64)  # longer than one chunk: chunk carry-over is exercised
    with torch.no_grad():
        closed = op.rollout(z0, v)
        step = rollout_stepwise(op.matrix(), z0, v)
    assert closed.shape == (4, 301, K)
    np.testing.assert_allclose(closed.numpy(), step.numpy(), rtol=0, atol=1e-11 * step.abs().max().item())


def test_closed_form_rollout_float32_precision() -> None:
    torch.manual_seed(1)
    op = EigenOperator(16)
    z0, v = torch.randn(8, 16), torch.randn(8, 80, 16)
    closed, step = op.rollout(z0, v), op.rollout_stepwise(z0, v)
    assert (closed - step).abs().max().item() < 1e-5 * step.abs().max().item()


def test_closed_form_gradients_match_stepwise() -> None:
    torch.manual_seed(2)
    op = EigenOperator(6).double()
    z0, v = torch.randn(3, 6, dtype=torch.float64), torch.randn(3, 40, 6, dtype=torch.float64)
    grads = []
    for fn in (op.rollout, op.rollout_stepwise):
        op.zero_grad()
        fn(z0, v).pow(2).sum().backward()
        grads.append(torch.cat([cast(torch.Tensor, p.grad).flatten() for p in op.parameters()]))  # every grad is set by backward()
    np.testing.assert_allclose(grads[0].numpy(), grads[1].numpy(), rtol=1e-9, atol=1e-9)


def test_powers_are_matrix_powers() -> None:
    op = EigenOperator(5, stable=False).double()
    with torch.no_grad():
        pw, pr = op.powers(12)
        A = op.matrix()
    Ak = torch.linalg.matrix_power(A, 12)
    # Pair j acts on (a, b) as w = a + ib -> mu w with mu = C - iP: A^12 block = [[Re, -Im], [Im, Re]] of mu^12.
    mu12 = pw[12]
    np.testing.assert_allclose(Ak[0, 0].item(), mu12[0].real.item(), atol=1e-12)
    np.testing.assert_allclose(Ak[1, 0].item(), mu12[0].imag.item(), atol=1e-12)
    np.testing.assert_allclose(Ak[4, 4].item(), pr[12, 0].item(), atol=1e-12)


def test_matrix_has_exactly_the_eigenvalues() -> None:
    C = torch.tensor([0.9, 0.5, -0.2], dtype=torch.float64)
    P = torch.tensor([0.3, -0.1, 0.7], dtype=torch.float64)
    R = torch.tensor([0.95], dtype=torch.float64)
    A = block_matrix(C, P, R)
    got = np.sort_complex(np.linalg.eigvals(A.numpy()))
    c, pp, r = C.numpy(), P.numpy(), R.numpy()
    want = np.sort_complex(np.concatenate([c + 1j * pp, c - 1j * pp, r]))
    np.testing.assert_allclose(got, want, atol=1e-12)
    # And the operator reports the eigenvalues of the matrix it builds.
    op = EigenOperator(9).double()
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(op.matrix().detach().numpy())),
        np.sort_complex(op.eigenvalues().detach().numpy()),
        atol=1e-12,
    )


def test_stable_parameterisation_bounds_radius_for_any_parameters() -> None:
    op = EigenOperator(9, stable=True, max_radius=0.9999)
    with torch.no_grad():
        op.nu.copy_(torch.linspace(-40, 3, op.nu.numel()))  # far beyond what training would reach
        mod = op.eigenvalues().abs()
    assert (mod < 1.0).all() and (mod <= 0.9999 + 1e-7).all() and (mod > 0).all()


def test_free_parameterisation_can_leave_unit_circle() -> None:
    op = EigenOperator(2, stable=False)
    with torch.no_grad():
        op.C.fill_(1.009)
        op.P.fill_(0.0)
        assert op.eigenvalues().abs().max().item() > 1.0  # the paper's form: nothing keeps it inside


def test_dense_operator_rollout() -> None:
    torch.manual_seed(3)
    A = torch.randn(5, 5, dtype=torch.float64) * 0.3
    op = DenseOperator(5, A).double()
    z0, v = torch.randn(2, 5, dtype=torch.float64), torch.randn(2, 7, 5, dtype=torch.float64)
    with torch.no_grad():
        out = op.rollout(z0, v)
    z = z0[0].numpy()
    An = A.numpy()
    for k in range(7):
        z = An @ z + v[0, k].numpy()
    np.testing.assert_allclose(out[0, -1].detach().numpy(), z, atol=1e-12)


@pytest.mark.parametrize("K", [16, 7, 1])
@pytest.mark.parametrize("stride", [1, 4, 25, 100])
@pytest.mark.parametrize("stable", [True, False])
def test_strided_rollout_equals_every_stride_th_stepwise_state(K: int, stride: int, stable: bool) -> None:
    torch.manual_seed(10 + K)
    op = EigenOperator(K, stable=stable, init_radius=(0.95, 0.9995), init_angle_max=0.3).double()
    z0 = torch.randn(3, K, dtype=torch.float64)
    u, Bm = torch.randn(3, 100, 2, dtype=torch.float64), torch.randn(K, 2, dtype=torch.float64)
    with torch.no_grad():
        got = op.rollout_strided(z0, u, Bm, stride)
        want = rollout_stepwise(op.matrix(), z0, u @ Bm.T)[:, ::stride]
    assert got.shape == (3, 100 // stride + 1, K)
    np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=0, atol=1e-11 * want.abs().max().item())


def test_strided_rollout_gradients_match_stepwise() -> None:
    torch.manual_seed(4)
    op = EigenOperator(7).double()
    Bm = torch.nn.Parameter(torch.randn(7, 2, dtype=torch.float64))
    z0, u = torch.randn(3, 7, dtype=torch.float64), torch.randn(3, 60, 2, dtype=torch.float64)
    grads = []
    for fn in (lambda: op.rollout_strided(z0, u, Bm, 6), lambda: rollout_stepwise(op.matrix(), z0, u @ Bm.T)[:, ::6]):
        op.zero_grad()
        Bm.grad = None
        fn().pow(2).sum().backward()
        grads.append(torch.cat([cast(torch.Tensor, p.grad).flatten() for p in [*op.parameters(), Bm]]))  # every grad is set by backward()
    np.testing.assert_allclose(grads[0].numpy(), grads[1].numpy(), rtol=1e-9, atol=1e-9)


def test_strided_rollout_rejects_a_horizon_that_is_no_multiple() -> None:
    op = EigenOperator(4)
    with pytest.raises(ValueError, match="multiple"):
        op.rollout_strided(torch.zeros(1, 4), torch.zeros(1, 10, 2), torch.zeros(4, 2), 3)


@pytest.mark.parametrize("stride", [1, 5, 40])
def test_dense_strided_rollout_equals_every_stride_th_stepwise_state(stride: int) -> None:
    torch.manual_seed(6)
    op = DenseOperator(5, torch.randn(5, 5, dtype=torch.float64) * 0.4).double()
    z0, u, Bm = torch.randn(2, 5, dtype=torch.float64), torch.randn(2, 40, 2, dtype=torch.float64), torch.randn(5, 2, dtype=torch.float64)
    with torch.no_grad():
        got = op.rollout_strided(z0, u, Bm, stride)
        want = rollout_stepwise(op.A, z0, u @ Bm.T)[:, ::stride]
    np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=0, atol=1e-11 * want.abs().max().item())
