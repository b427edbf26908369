"""Appendix A basis: exact boundary conditions and correct derivatives."""

import math

import torch

import torch_effort as te
from torch_effort.basis import boundary_coefficients, boundary_matrices, mode_matrices


def test_boundary_conditions_hold_for_any_coefficients():
    model = te.models.HangingChain(3)
    g = torch.Generator().manual_seed(0)
    B = 5
    pb = te.ProblemBatch(
        model,
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        t0=torch.rand(B, generator=g, dtype=torch.float64),
        t1=2 + torch.rand(B, generator=g, dtype=torch.float64) * 3,
    )
    tr = te.Transcription(model, 4, 12)
    data = tr.prepare(pb)
    x = torch.randn(B, tr.n_variables, generator=g, dtype=torch.float64)
    Y = tr.states_at(data, x, torch.tensor([0.0, 1.0], dtype=torch.float64))
    torch.testing.assert_close(Y[:, 0, 0], pb.start_position, rtol=0, atol=1e-13)
    torch.testing.assert_close(Y[:, 1, 0], pb.end_position, rtol=0, atol=1e-13)
    torch.testing.assert_close(Y[:, 0, 1], pb.start_velocity, rtol=0, atol=1e-12)
    torch.testing.assert_close(Y[:, 1, 1], pb.end_velocity, rtol=0, atol=1e-12)


def test_mode_and_boundary_derivatives_match_autograd():
    s = torch.linspace(0.05, 0.95, 17, dtype=torch.float64)
    K = 7
    phi = mode_matrices(s, K)
    psi = boundary_matrices(s)

    def modes(t):
        return mode_matrices(t.reshape(1), K)[0, 0]

    def bounds(t):
        return boundary_matrices(t.reshape(1))[0, 0]

    for fn, mats in ((modes, phi), (bounds, psi)):
        d1 = torch.stack([torch.autograd.functional.jacobian(fn, t) for t in s])
        d2 = torch.stack(
            [
                torch.autograd.functional.jacobian(
                    lambda u: torch.autograd.functional.jacobian(fn, u, create_graph=True), t
                )
                for t in s
            ]
        )
        torch.testing.assert_close(mats[:, 1], d1, rtol=1e-12, atol=1e-10)
        torch.testing.assert_close(mats[:, 2], d2, rtol=1e-12, atol=1e-9)


def test_boundary_coefficients_reproduce_eq_A1():
    x0, x1 = torch.tensor([[0.3]]), torch.tensor([[-1.2]])
    v0, v1 = torch.tensor([[2.0]]), torch.tensor([[0.5]])
    T = torch.tensor([3.0])
    a = boundary_coefficients(x0, x1, v0, v1, T)[0, :, 0]
    omega = math.pi / 3.0
    expected = [
        (0.3 - 1.2) / 2 + (0.5 - 2.0) / omega,
        (0.3 + 1.2) / 2 + (2.0 + 0.5) / omega,
        2 * 2.0 / omega,
        -2 * 0.5 / omega,
    ]
    torch.testing.assert_close(a, torch.tensor(expected), rtol=1e-6, atol=1e-6)
