"""The paper's reference tasks: the efforts the solver must reach (issue 2, item 7)."""

import problems as P
import pytest
import torch

import torch_effort as te


@pytest.mark.parametrize(
    "power, quadrature, expected, tol",
    [
        ("paper", te.Simpson(20), P.TOY2_EFFORT_PAPER_SIMPSON20, 2e-6),
        ("paper", None, P.TOY2_EFFORT_PAPER_GL, 2e-7),
        ("full", None, P.TOY2_EFFORT_FULL_GL, 2e-7),
    ],
)
def test_toy2_paper_boundary_conditions(power, quadrature, expected, tol):
    tr = te.Transcription(te.models.SpringMasses(), 10, 100, power=power, quadrature=quadrature)
    sol = te.solve(tr, P.toy2_problem())
    assert sol.status.tolist() == [te.Status.CONVERGED]
    assert abs(float(sol.effort[0]) - expected) <= tol
    assert float(sol.constraint_violation[0]) <= 1e-10
    assert float(sol.stationarity[0]) <= 1e-8 * max(1.0, float(sol.effort[0]))
    assert float(sol.reduced_hessian_min_eigenvalue[0]) > 0


def test_default_quadrature_is_converged_on_toy2():
    """Re-evaluating the same coefficients with 4x the nodes changes the effort by <= 1e-8 relative."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    sol = te.solve(tr, P.toy2_problem())
    fine = tr.effort(sol.data, sol.coefficients, te.GaussLegendre(4 * tr.quadrature.nodes))
    assert abs(float(fine[0] / sol.effort[0]) - 1) <= 1e-8
    torch.testing.assert_close(sol.effort_converged, fine, rtol=1e-12, atol=0)


@pytest.fixture
def monkey_solutions(monkey_handstand_solutions):
    return monkey_handstand_solutions


@pytest.mark.slow
def test_monkey_handstand_from_zero_simpson24(monkey_solutions):
    sol = monkey_solutions["simpson24"]
    assert sol.status.tolist() == [te.Status.CONVERGED]
    assert float(sol.effort[0]) <= P.MONKEY_SIMPSON24_BOUND
    assert float(sol.constraint_violation[0]) <= 1e-10
    # the paper's rule under-resolves the effort: the converged re-evaluation is far larger
    assert float(sol.effort_converged[0]) > 2 * float(sol.effort[0])


@pytest.mark.slow
def test_monkey_handstand_from_zero_converged_quadrature(monkey_solutions):
    sol = monkey_solutions["gauss"]
    assert sol.status.tolist() == [te.Status.CONVERGED]
    assert float(sol.effort[0]) <= P.MONKEY_GL_BOUND
    assert float(sol.constraint_violation[0]) <= 1e-10
    tr = sol.transcription
    fine = tr.effort(sol.data, sol.coefficients, te.GaussLegendre(4 * tr.quadrature.nodes))
    assert abs(float(fine[0] / sol.effort[0]) - 1) <= 1e-8
    # the solution is physical at the nodes and reaches the hand-stand
    out = sol.evaluate(torch.tensor([0.0, 30.0, 60.0], dtype=torch.float64))
    torch.testing.assert_close(out["position"][0, -1], torch.tensor([torch.pi, 0.0], dtype=torch.float64))


@pytest.mark.slow
def test_default_method_reaches_the_augmented_lagrangian_handstand(monkey_solutions):
    """The default method (AugmentedLagrangianSQP) from zero reaches the same minimum as the
    PrimalDualNewton path (6.8560692), in fewer iterations (measured 37 against 55)."""
    default, pinned = monkey_solutions["default"], monkey_solutions["gauss"]
    assert default.status.tolist() == [te.Status.CONVERGED]
    assert float(default.effort[0]) == pytest.approx(float(pinned.effort[0]), rel=1e-8)
    assert int(default.iterations[0]) < int(pinned.iterations[0])
    assert float(default.reduced_hessian_min_eigenvalue[0]) > 0


@pytest.mark.slow
def test_filter_sqp_finds_a_lower_handstand(monkey_solutions):
    """FilterSQP's path reaches a lower local minimum than the augmented-Lagrangian paths (6.856)
    and IPOPT from zero (6.8195): measured 5.195169, a minimum (positive reduced Hessian), and one the
    120-mode passive series resolves between the nodes (dense residual 2.4e-5, passes verify)."""
    sol = monkey_solutions["filter_sqp"]
    assert sol.status.tolist() == [te.Status.CONVERGED]
    assert float(sol.constraint_violation[0]) <= 1e-10
    assert float(sol.effort[0]) < float(monkey_solutions["gauss"].effort[0]) - 1.0
    assert float(sol.reduced_hessian_min_eigenvalue[0]) > 0
    report = te.verify(sol)
    assert report.all_passed
    out = sol.evaluate(torch.tensor([60.0], dtype=torch.float64))
    torch.testing.assert_close(out["position"][0, -1], torch.tensor([torch.pi, 0.0], dtype=torch.float64))


@pytest.mark.slow
def test_handstand_too_short_has_no_solution():
    """|dq| <= T^2/4 bounds the swing: no hand-stand exists for T < 2 sqrt(pi) ~ 3.54."""
    tr = te.Transcription(te.models.LazyMonkey(), 6, 60, power="paper")
    sol = te.solve(tr, P.monkey_handstand(3.0), throw=False, solver=te.AugmentedLagrangian(max_iterations=200))
    assert sol.status.tolist() != [te.Status.CONVERGED]
    assert float(sol.constraint_violation[0]) > 1e-6
    with pytest.raises(te.SolveError, match="element 0"):
        sol.error_if_failed()
