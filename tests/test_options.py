"""Solver options: warm starts, joint limits, float32, Fourier constraints, threads."""

import subprocess
import sys

import problems as P
import pytest
import torch

import torch_effort as te
from torch_effort._linalg import lapack_threads


@pytest.fixture(scope="module")
def toy2_family_solved(toy2_transcription):
    """``(transcription, 8 toy-2 problems, their cold solve)`` at the paper's ``N_a = 10``."""
    pb = P.toy2_family(8, seed=3)
    return toy2_transcription, pb, te.solve(toy2_transcription, pb)


def test_warm_start_from_the_solution_stops_at_once(toy2_family_solved):
    tr, pb, cold = toy2_family_solved
    warm = te.solve(tr, pb, initial=cold.coefficients, multipliers=cold.multipliers)
    assert int(warm.iterations.max()) <= 1
    torch.testing.assert_close(warm.effort, cold.effort, rtol=1e-12, atol=0)


def test_warm_start_from_a_perturbed_solution_matches_the_cold_solve(toy2_family_solved):
    tr, pb, cold = toy2_family_solved
    g = torch.Generator().manual_seed(0)
    # a smooth error, as a surrogate's would be: mode k perturbed by 1e-2 / k^2
    k = torch.cat([torch.arange(1, 101), torch.arange(1, 11)]).to(torch.float64)
    start = cold.coefficients + 1e-2 * torch.randn(cold.coefficients.shape, generator=g, dtype=torch.float64) / k**2
    warm = te.solve(tr, pb, initial=start)  # multipliers: least-squares estimate at the start
    torch.testing.assert_close(warm.effort, cold.effort, rtol=1e-9, atol=0)
    assert float(warm.iterations.float().mean()) < float(cold.iterations.float().mean())


def test_many_starts_per_problem_are_one_batch(toy2_family_solved):
    tr, pb, cold = toy2_family_solved
    S = 3
    many = pb.repeat_interleave(S)
    g = torch.Generator().manual_seed(1)
    k = torch.cat([torch.arange(1, 101), torch.arange(1, 11)]).to(torch.float64)
    starts = 0.2 * torch.randn(len(many), tr.n_variables, generator=g, dtype=torch.float64) / k**2
    sol = te.solve(tr, many, initial=starts)
    # toy 2's least-effort problem has one minimum: every start finds the same effort
    torch.testing.assert_close(sol.effort.reshape(-1, S), cold.effort[:, None].expand(-1, S), rtol=1e-9, atol=0)


@pytest.mark.slow
def test_joint_limits_keep_the_joint_inside_and_satisfy_physics():
    model = te.models.LazyMonkey()
    pb = te.ProblemBatch(model, [0.0, 0.3], [0.8, -0.3], t1=12.0)
    times = torch.linspace(0, 12, 400, dtype=torch.float64)
    free = te.solve(te.Transcription(model, 6, 60, power="paper"), pb)
    # the free optimum swings the hinge to about -2.5: limits of +-2.2 exclude it
    assert float(free.evaluate(times)["position"][0, :, 1].min()) < -2.2
    limited = te.Transcription(model, 6, 60, power="paper", joint_limits={"alpha": (-2.2, 2.2)})
    sol = te.solve(limited, pb)
    out = sol.evaluate(times)
    alpha = out["position"][0, :, 1]
    assert float(alpha.max()) < 2.2 and float(alpha.min()) > -2.2
    torch.testing.assert_close(
        out["position"][0, [0, -1]], torch.tensor([[0.0, 0.3], [0.8, -0.3]], dtype=torch.float64)
    )
    torch.testing.assert_close(out["velocity"][0, [0, -1]], torch.zeros(2, 2, dtype=torch.float64), rtol=0, atol=1e-12)
    assert float(sol.constraint_violation[0]) <= 1e-10


def test_float32_solves_with_its_own_tolerances():
    tr64 = te.Transcription(te.models.SpringMasses(), 6, 60)
    tr32 = te.Transcription(te.models.SpringMasses(), 6, 60, dtype=torch.float32)
    pb = P.toy2_problem()
    sol64 = te.solve(tr64, pb)
    sol32 = te.solve(tr32, pb.to(torch.float32))
    assert sol32.coefficients.dtype == torch.float32
    assert sol32.status.tolist() == [te.Status.CONVERGED]
    assert float(sol32.constraint_violation[0]) <= 1e-5
    assert abs(float(sol32.effort[0]) / float(sol64.effort[0]) - 1) <= 1e-4


@pytest.mark.slow
def test_fourier_constraints_solve_toy2():
    col = te.solve(te.Transcription(te.models.SpringMasses(), 10, 100), P.toy2_problem())
    four = te.solve(te.Transcription(te.models.SpringMasses(), 10, 100, constraints="fourier"), P.toy2_problem())
    assert four.status.tolist() == [te.Status.CONVERGED]
    assert float(four.constraint_violation[0]) <= 1e-10
    # both discretise the same physics: efforts agree to the discretisation level
    assert abs(float(four.effort[0]) / float(col.effort[0]) - 1) <= 1e-3


def test_lapack_guard_restores_threads():
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # the suite runs with one thread; the guard must act on two
    try:
        with lapack_threads():
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _record_threads(tr, seen):
    """Make ``tr.prepare`` (called inside every solve) record torch's thread count."""
    prepare = tr.prepare

    def recording(problems):
        seen.append(torch.get_num_threads())
        return prepare(problems)

    tr.prepare = recording


@pytest.mark.parametrize(
    "caller, kwargs, inside",
    [
        (2, {}, 1),  # the default: one thread
        (1, {"threads": 2}, 2),
        (2, {"solver": te.Solver(threads=None)}, 2),  # None keeps the caller's setting
        (1, {"solver": te.Solver(threads=2), "threads": 1}, 1),  # te.solve's argument wins
    ],
)
def test_a_solve_runs_with_its_thread_count_and_restores_the_callers(caller, kwargs, inside):
    tr = te.Transcription(te.models.SpringMasses(), 4, 40)
    seen = []
    _record_threads(tr, seen)
    before = torch.get_num_threads()
    torch.set_num_threads(caller)
    try:
        te.solve(tr, P.toy2_problem(), **kwargs)
        assert seen == [inside]
        assert torch.get_num_threads() == caller
        # restored after a failing solve too
        with pytest.raises(te.SolveError):
            te.solve(tr, P.toy2_problem(), solver=te.Solver(max_iterations=1, **({"threads": 2} if not kwargs else {})))
        assert torch.get_num_threads() == caller
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("threads", [0, -1, 1.5, True])
def test_threads_option_is_checked(threads):
    with pytest.raises(ValueError, match="Solver.threads: expected None or an integer >= 1"):
        te.Solver(threads=threads)


@pytest.mark.slow
def test_batched_factorisations_do_not_hang_with_two_threads():
    """oneMKL was seen to hang in batched LU with 2 threads; the solver's linear algebra must finish."""
    code = (
        "import torch, torch_effort as te\n"
        "import sys; sys.path.insert(0, 'tests'); import problems as P\n"
        "torch.set_num_threads(2)\n"
        "tr = te.Transcription(te.models.SpringMasses(), 4, 40)\n"
        "sol = te.solve(tr, P.toy2_family(16), threads=2)\n"
        "print(int(sol.converged.sum()))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=240, cwd=__file__.rsplit("/tests/", 1)[0]
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "16"
    assert "oneMKL ERROR" not in out.stderr


@pytest.mark.slow
def test_every_method_reaches_the_toy2_optimum():
    """Every method in ``te.METHODS`` reaches the toy-2 reference optimum (a single minimum); the SQP
    steps (FilterSQP) take the fewest iterations."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100, power="paper")
    efforts, iterations = {}, {}
    for name in te.METHODS:
        sol = te.solve(tr, P.toy2_problem(), solver=te.Solver(method=te.solvers.make_method(name)))
        efforts[name] = float(sol.effort[0])
        iterations[name] = int(sol.iterations[0])
    assert list(efforts.values()) == pytest.approx([5.8204603315] * len(efforts), rel=2e-10)
    assert iterations["filter-sqp"] <= min(iterations.values())


def test_old_solver_names_still_work():
    """``AugmentedLagrangian(inner=...)`` is the old spelling of ``Solver(method=...)``; ``Newton`` of
    ``MethodOfMultipliers``."""
    assert te.AugmentedLagrangian(inner=te.Newton(), max_iterations=5) == te.Solver(
        method=te.MethodOfMultipliers(), max_iterations=5
    )
    assert te.AugmentedLagrangian.for_dtype(torch.float32, inner=te.FilterSQP()) == te.Solver.for_dtype(
        torch.float32, method=te.FilterSQP()
    )
    with pytest.raises(ValueError, match="not both"):
        te.AugmentedLagrangian(inner=te.FilterSQP(), method=te.FilterSQP())
    with pytest.raises(ValueError, match="expected one of"):
        te.solvers.make_method("filter")


def test_filter_sqp_without_degrees_of_freedom():
    """With N_a = 2 on toy 2, n = m = 22: the constraints fix the coefficients, the reduced Hessian is
    empty and one exact SQP step solves the (linear) constraints."""
    tr = te.Transcription(te.models.SpringMasses(), 2, 20)
    assert tr.n_variables == tr.n_constraints
    sol = te.solve(tr, P.toy2_problem())
    assert int(sol.iterations[0]) == 1
    assert float(sol.constraint_violation[0]) <= 1e-12


def test_primal_dual_step_is_checked():
    with pytest.raises(ValueError, match="step"):
        te.PrimalDualNewton(step="exact")
