"""The trajectory bases (Appendix A and the mapped Chebyshev basis): exact boundary conditions,
correct derivatives, and the Chebyshev basis's exponential convergence."""

import math

import numpy as np
import pytest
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


# ---- the mapped Chebyshev basis -------------------------------------------------------------------
def _random_chain_problems(B=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return te.ProblemBatch(
        te.models.HangingChain(3),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        torch.randn(B, 3, generator=g, dtype=torch.float64),
        t0=torch.rand(B, generator=g, dtype=torch.float64),
        t1=2 + torch.rand(B, generator=g, dtype=torch.float64) * 3,
    )


def test_chebyshev_boundary_conditions_hold_for_any_coefficients():
    """Positions and velocities at both ends, moving and at rest, for every coordinate; accelerations
    there are NaN (unbounded for a motion from rest), never a wrong finite number."""
    pb = _random_chain_problems()
    for problems in (pb, te.ProblemBatch(pb.model, pb.start_position, pb.end_position, t0=pb.t0, t1=pb.t1)):
        tr = te.Transcription(problems.model, 4, 7, basis="chebyshev")
        data = tr.prepare(problems)
        x = torch.randn(
            problems.batch_size, tr.n_variables, generator=torch.Generator().manual_seed(1), dtype=torch.float64
        )
        Y = tr.states_at(data, x, torch.tensor([0.0, 1.0], dtype=torch.float64))
        torch.testing.assert_close(Y[:, 0, 0], problems.start_position, rtol=0, atol=1e-13)
        torch.testing.assert_close(Y[:, 1, 0], problems.end_position, rtol=0, atol=1e-13)
        torch.testing.assert_close(Y[:, 0, 1], problems.start_velocity, rtol=0, atol=1e-13)
        torch.testing.assert_close(Y[:, 1, 1], problems.end_velocity, rtol=0, atol=1e-13)
        assert torch.isnan(Y[:, :, 2]).all()


@pytest.mark.slow
def test_chebyshev_mode_and_boundary_derivatives_match_autograd():
    basis = te.Chebyshev()
    s = torch.linspace(0.01, 0.99, 15, dtype=torch.float64)

    def derivative(values, t):  # each row depends on its own time only: one backward pass per column
        return torch.stack(
            [torch.autograd.grad(values[:, k].sum(), t, create_graph=True)[0] for k in range(values.shape[1])], dim=1
        )

    for K in (5, 30):
        for fn in (lambda t: basis.mode_matrices(t, K), basis.boundary_matrices):
            mats = fn(s)
            t = s.clone().requires_grad_(True)
            d1 = derivative(fn(t)[:, 0], t)
            d2 = derivative(d1, t)
            torch.testing.assert_close(mats[:, 1], d1.detach(), rtol=1e-11, atol=1e-12 * float(mats[:, 1].abs().max()))
            torch.testing.assert_close(mats[:, 2], d2.detach(), rtol=1e-9, atol=1e-11 * float(mats[:, 2].abs().max()))


def test_chebyshev_position_series_equals_the_integrated_velocity():
    """The Chebyshev series of the mode positions equals Gauss-Legendre integration of the velocity
    modes to rounding, every mode has zero displacement, and the amplitude rows at the end collocation
    nodes are the limits of (distance to the end) x acceleration."""
    basis = te.Chebyshev()
    s = torch.tensor([0.0, 1e-9, 0.003, 0.2, 0.5, 0.77, 1 - 1e-7, 1.0], dtype=torch.float64)
    K = 40
    series = basis.mode_matrices(s, K)[:, 0]
    direct = basis._integrated_positions(basis.grid_variable(s), K)
    assert float((series - direct).abs().max()) < 1e-14
    assert float(series[[0, -1]].abs().max()) < 1e-14
    phi, _, flags = basis.collocation_matrices(torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64), 6)
    assert flags.tolist() == [True, False, True]
    for end, d in ((0, 1e-5), (2, 1e-5)):  # the limit is approached at O(d)
        tau = torch.tensor([d if end == 0 else 1 - d], dtype=torch.float64)
        near = basis.mode_matrices(te.basis.time_of(tau), 6)[0, 2] * d
        torch.testing.assert_close(phi[end, 2], near, rtol=2e-3, atol=2e-3 * float(near.abs().max()))


def test_chebyshev_converges_exponentially_on_toy1():
    """Toy 1 rest to rest against the closed form: the error falls by orders of magnitude with every
    two modes (fitted rate), and is at rounding by N_a = 6 (App. A: 15% at N_a = 10)."""
    from torch_effort.reference import toy1_effort

    model = te.models.FreeMass()
    M, X0, X1, T0, T1 = 1.3, 0.2, 1.0, 0.5, 2.5
    problems = te.ProblemBatch(model, [X0], [X1], t0=T0, t1=T1, parameters={"m": M})
    exact = toy1_effort(T0, T1, X0, X1, M)
    modes, errors = [1, 2, 4, 6], []
    for n in modes:
        sol = te.solve(te.Transcription(model, n, n, basis="chebyshev"), problems)
        errors.append(abs(float(sol.effort_converged[0]) - exact) / exact)
    # measured: 4.96e-3, 6.62e-7, 2.40e-11, 4e-15 (rounding)
    assert errors[0] == pytest.approx(4.96e-3, rel=1e-2)
    assert errors[1] == pytest.approx(6.615e-7, rel=1e-2)
    assert errors[2] == pytest.approx(2.398e-11, rel=2e-2)
    assert errors[3] < 1e-13
    rate = np.polyfit(modes[:3], np.log10(errors[:3]), 1)[0]  # decades per mode
    assert rate < -2.5


@pytest.mark.slow
def test_chebyshev_motion_obeys_newton_between_the_nodes_and_verifies():
    """Toy 2 with the paper's moving boundary values: the dense residual on the mapped grid falls
    exponentially with N_p and te.verify (integrating in the angle variable) passes; Appendix A at
    N_a = 10 is left at 7e-3 in its first interval."""
    problems = te.ProblemBatch.from_named(
        te.models.SpringMasses(),
        start={"q": 0.8, "alpha": 0.0},
        end={"q": 0.27788, "alpha": 2.2386683154980482},
        start_velocity={"q": -1.0, "alpha": 1.5},
        end_velocity={"q": 1.4204653029035241, "alpha": 1.3124052038675633},
        t1=2.0,
    )
    residuals = []
    for n in (6, 8, 12):
        sol = te.solve(te.Transcription(problems.model, n, 2 * n, basis="chebyshev"), problems)
        residuals.append(float(te.verification.dense_residual(sol)[0]))
    # measured 1.9e-4, 4.6e-6, 2.5e-9
    assert residuals[0] > 10 * residuals[1] > 100 * residuals[2]
    assert residuals[2] < 1e-8
    report = te.verify(sol)
    assert report.all_passed
    assert float(report.dense_residual[0]) < 1e-8


def test_chebyshev_end_conditions_keep_the_passive_force_finite():
    """At rest the accelerations are unbounded at the ends; the end collocation conditions keep A_p
    small right next to them. Collocating at interior points only leaves A_p ~ 1 / (t - t0) there."""
    import problems as P

    class InteriorOnly(te.Chebyshev):
        def collocation_nodes(self, n):
            z = np.cos((2 * np.arange(n)[::-1] + 1) * np.pi / (2 * n))
            return te.basis.time_of((z + 1) / 2)

    problems = P.cart_pole_problem()
    tau = torch.tensor([1e-5, 1e-3, 0.5, 1 - 1e-3, 1 - 1e-5], dtype=torch.float64)
    forces = []
    for basis in (te.Chebyshev(), InteriorOnly()):
        tr = te.Transcription(problems.model, 16, 64, basis=basis)
        sol = te.solve(tr, problems)
        forces.append(tr.evaluate(sol.problem_data(), sol.coefficients, te.basis.time_of(tau))["force"][0, :, 0].abs())
    # measured: <= 2.4e-9 everywhere with the end conditions; 1.1e-5 at tau = 1e-5 without them
    assert float(forces[0].max()) < 1e-7
    assert float(forces[1][0]) > 1e3 * float(forces[0].max())
