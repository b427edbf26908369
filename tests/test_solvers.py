"""The solver's loop and methods: float32 that does not depend on the CPU's last-bit rounding,
hopeless elements that end early without touching the others, scale-aware tolerances, and failure
messages that name each method's own trigger."""

import dataclasses
import math

import problems as P
import pytest
import torch

import torch_effort as te
from torch_effort.solvers.steps import least_squares_multipliers


# ---- float32 ---------------------------------------------------------------------------------
def _monkey_swing(batch: int, seed: int) -> te.ProblemBatch:
    g = torch.Generator().manual_seed(seed)
    end = torch.zeros(batch, 2, dtype=torch.float64)
    end[:, 0] = 0.5 + 0.5 * torch.rand(batch, generator=g, dtype=torch.float64)
    end[:, 1] = -0.3 + 0.6 * torch.rand(batch, generator=g, dtype=torch.float64)
    t1 = 4.0 + 2.0 * torch.rand(batch, generator=g, dtype=torch.float64)
    return te.ProblemBatch(te.models.LazyMonkey(), torch.zeros(batch, 2, dtype=torch.float64), end, t0=0.0, t1=t1)


def _chain(batch: int, seed: int) -> te.ProblemBatch:
    g = torch.Generator().manual_seed(seed)

    def uniform(lo, hi):
        return lo + (hi - lo) * torch.rand(batch, generator=g, dtype=torch.float64)

    end = torch.stack([uniform(0.3, 0.6), uniform(-0.3, 0.3), uniform(-0.3, 0.3)], dim=1)
    start = torch.zeros(batch, 3, dtype=torch.float64)
    return te.ProblemBatch(te.models.HangingChain(3), start, end, t0=0.0, t1=uniform(4, 6))


FLOAT32_FAMILIES = {
    # name: (problems, N_a, N_p)
    "toy2": (lambda: P.toy2_family(16, seed=5), 6, 60),
    "monkey_swing": (lambda: _monkey_swing(8, seed=1), 8, 40),
    "chain": (lambda: _chain(8, seed=1), 6, 30),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FLOAT32_FAMILIES))
def test_float32_family_converges_to_the_float64_optimum(name):
    """Every element of each family converges in float32 to the float64 optimum (measured relative
    effort differences <= 6e-6; the bound is 1e-4). A family of jittered problems, so a rounding
    pattern that one CPU's kernels happen to avoid is met by some element on every machine. The
    violation is held to 1e-5, or to the rounding level of the element's constraints where that is
    larger and the violation stops falling there (monkey swing: held to up to 1.0e-4, reached
    1e-5..2.7e-5); that level stays small."""
    make, Na, Np = FLOAT32_FAMILIES[name]
    pb = make()
    tr64 = te.Transcription(pb.model, Na, Np)
    tr32 = te.Transcription(pb.model, Na, Np, dtype=torch.float32)
    sol64 = te.solve(tr64, pb)
    sol32 = te.solve(tr32, pb.to(torch.float32))
    assert sol32.coefficients.dtype == torch.float32
    assert bool(sol32.converged.all())
    assert bool((sol32.constraint_violation <= sol32.feasibility_tolerance).all())
    assert float(sol32.feasibility_tolerance.min()) == pytest.approx(1e-5)
    assert float(sol32.feasibility_tolerance.max()) <= 3e-4
    assert bool((sol64.feasibility_tolerance == 1e-10).all())
    rel = (sol32.effort.double() / sol64.effort - 1).abs()
    assert float(rel.max()) <= 1e-4


def test_least_squares_residual_is_accurate_in_float32():
    """At the float64 optimum rounded to float32, the least-squares stationarity computed as the part
    of grad F outside range(J^T) is below the float32 target, while ``grad F + J^T lam`` formed with
    the same multipliers is not (rounding of order eps |J^T| |lam|, measured 6e-3..4e-2 against
    2e-4..8e-4); in float64 both are far below the float64 target, and the multipliers agree."""
    tr64 = te.Transcription(te.models.SpringMasses(), 6, 60)
    tr32 = te.Transcription(te.models.SpringMasses(), 6, 60, dtype=torch.float32)
    pb = P.toy2_family(4, seed=5)
    sol = te.solve(tr64, pb)
    d32 = tr32.derivatives(tr32.prepare(pb.to(torch.float32)), sol.coefficients.float())
    lam, stat = least_squares_multipliers(d32.effort_gradient, d32.jacobian)
    target = 1e-4 * d32.effort.abs().clamp(min=1.0)
    direct = (d32.effort_gradient + (d32.jacobian.mT @ lam[:, :, None])[..., 0]).abs().amax(dim=1)
    assert bool((stat <= target).all())
    assert bool((direct > target).all())
    d64 = tr64.derivatives(sol.data, sol.coefficients)
    lam64, stat64 = least_squares_multipliers(d64.effort_gradient, d64.jacobian)
    direct64 = (d64.effort_gradient + (d64.jacobian.mT @ lam64[:, :, None])[..., 0]).abs().amax(dim=1)
    target64 = 1e-8 * d64.effort.abs().clamp(min=1.0)
    assert bool((stat64 <= target64).all()) and bool((direct64 <= target64).all())
    torch.testing.assert_close(lam.double(), lam64, rtol=1e-3, atol=1e-3 * float(lam64.abs().max()))


# ---- hopeless and badly scaled elements --------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("method", ["augmented-lagrangian", "filter-sqp"])
def test_a_few_extreme_elements_cost_little_and_change_nothing_else(method):
    """Elements with T = 0.05 (feasible, effort ~1e23) in a toy-2 batch: they end within a few
    iterations, and every other element's status, iterations and effort equal the clean batch's.
    (Before the least-squares residual was computed by projection, they ran to the iteration limit
    with stationarity ~1e20 that rounding alone produced.)"""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    pb = P.toy2_family(16, seed=0)
    t1 = pb.t1.clone()
    bad = torch.tensor([0, 9])
    t1[bad] = 0.05
    dirty = dataclasses.replace(pb, t1=t1)
    solver = te.Solver(method=te.solvers.make_method(method))
    clean = te.solve(tr, pb, solver=solver)
    mixed = te.solve(tr, dirty, solver=solver, throw=False)
    good = torch.ones(16, dtype=torch.bool)
    good[bad] = False
    assert mixed.status[good].tolist() == clean.status[good].tolist()
    assert mixed.iterations[good].tolist() == clean.iterations[good].tolist()
    torch.testing.assert_close(mixed.effort[good], clean.effort[good], rtol=1e-12, atol=0)
    assert int(mixed.iterations[bad].max()) <= 3 * int(clean.iterations.max())
    assert bool(mixed.converged[bad].all())
    assert float(mixed.effort[bad].min()) > 1e20


@pytest.mark.slow
def test_chunked_iterations_give_the_unchunked_results():
    """A batch taken in chunks of 5 (the last chunk short, chunks shrinking as elements finish) ends
    with the statuses, iterations and optima of the batch taken whole."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    pb = P.toy2_family(16, seed=1)
    whole = te.solve(tr, pb, solver=te.Solver(chunk_size=16))
    chunked = te.solve(tr, pb, solver=te.Solver(chunk_size=5))
    assert chunked.status.tolist() == whole.status.tolist()
    assert chunked.iterations.tolist() == whole.iterations.tolist()
    assert len(set(whole.iterations.tolist())) > 1  # elements finish at different passes
    torch.testing.assert_close(chunked.coefficients, whole.coefficients, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(chunked.effort, whole.effort, rtol=1e-12, atol=0)


@pytest.mark.slow
def test_scaled_model_converges_to_the_same_motion():
    """m = k = 1e8 gives the same motion as m = k = 1 with forces 1e8 larger: the constraint values
    then carry rounding of ~1e-8, far above the absolute 1e-10 tolerance, which the loop raises to the
    rounding level of the constraint terms. Same coefficients, effort 1e16 times larger."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    pb = P.toy2_family(4, seed=1)
    big = dataclasses.replace(pb, parameters={"m": 1e8 * pb.parameters["m"], "k": 1e8 * pb.parameters["k"]})
    small = te.solve(tr, pb)
    large = te.solve(tr, big)
    assert bool((large.feasibility_tolerance > 1e-9).all()) and bool((small.feasibility_tolerance == 1e-10).all())
    assert bool((large.constraint_violation <= large.feasibility_tolerance).all())
    torch.testing.assert_close(large.coefficients, small.coefficients, rtol=0, atol=1e-6)
    torch.testing.assert_close(large.effort / small.effort, torch.full_like(small.effort, 1e16), rtol=1e-8, atol=0)


@pytest.mark.slow
def test_an_unreachable_stationarity_tolerance_stalls_early_and_says_why():
    """With a stationarity tolerance no float64 computation can meet, a feasible element makes no
    progress beyond rounding; it ends STALLED after ``stall_after`` such iterations instead of running
    to the iteration limit, and the message says so."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    solver = te.Solver(stationarity_tolerance=1e-30, max_iterations=500)
    sol = te.solve(tr, P.toy2_family(3, seed=2), solver=solver, throw=False)
    assert sol.statuses() == [te.Status.STALLED] * 3
    assert int(sol.iterations.max()) <= 40
    assert "rounding" in sol.reason(te.Status.STALLED)
    assert "element 0: STALLED (no progress" in sol.failure_message()


# ---- failure messages name each method's trigger ----------------------------------------------
@pytest.mark.parametrize(
    "method, words",
    [
        ("augmented-lagrangian", "penalty needed for a descent step"),
        ("filter-sqp", "feasibility restoration"),
        ("primal-dual", "did not improve by 1%"),
        ("multipliers", "the penalty reached its limit"),
    ],
)
def test_infeasible_message_names_the_method_trigger(method, words):
    solver = te.Solver(method=te.solvers.make_method(method))
    reason = solver.method.reasons()[int(te.Status.INFEASIBLE)]
    assert words in reason
    if method != "multipliers":
        assert "the penalty reached its limit" not in reason


@pytest.mark.slow
def test_infeasible_handstand_reason_under_the_default_method():
    """T = 3 is below the proven bound 2 sqrt(pi) ~ 3.545: no motion exists; the failure message
    carries the default method's own reason."""
    tr = te.Transcription(te.models.LazyMonkey(), 6, 60, power="paper")
    with pytest.raises(te.SolveError) as err:
        te.solve(tr, P.monkey_handstand(3.0), solver=te.Solver(max_iterations=300))
    sol = err.value.solution
    assert sol.statuses() == [te.Status.INFEASIBLE]
    assert sol.reason(te.Status.INFEASIBLE) in str(err.value)
    assert 2 * math.sqrt(math.pi) > 3.0


@pytest.mark.parametrize("name", sorted(te.METHODS))
def test_an_element_a_method_gives_up_on_leaves_the_others_alone(name):
    """One element's own infeasibility trigger fires inside a batch (its counter set to the limit):
    it gets the method's verdict and keeps its iterate, while the others take exactly the step they
    take without it (a regression: a per-element tolerance was once indexed over the wrong rows)."""
    from torch_effort.solvers import Limits, Problem

    method = te.solvers.make_method(name)
    tr = te.Transcription(te.models.SpringMasses(), 4, 40)
    pb = P.toy2_family(3, seed=7)
    problem = Problem(tr, tr.prepare(pb))
    x = 1e-2 * torch.randn(3, tr.n_variables, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    lam = torch.zeros(3, tr.n_constraints, dtype=torch.float64)
    d = problem.derivatives(x)
    limits = Limits(torch.full((3,), 1e-10, dtype=torch.float64), torch.full((3,), 1e-8, dtype=torch.float64), 1e12)
    state = method.start(x, lam)
    trigger = "capped" if name in ("multipliers", "newton") else "stagnant"
    limit = method.infeasible_after if trigger == "capped" else method.stagnation
    getattr(state, trigger)[1] = limit + 1
    if trigger == "stagnant":
        state.best_violation[1] = 0.0  # no improvement this iteration either
    step = method.advance(problem, x, lam, state, d, limits)
    assert step.verdict.tolist() == [te.Status.RUNNING, te.Status.INFEASIBLE, te.Status.RUNNING]
    torch.testing.assert_close(step.x[1], x[1], rtol=0, atol=0)
    keep = torch.tensor([0, 2])
    alone = method.advance(
        problem.take(keep), x[keep], lam[keep], method.start(x[keep], lam[keep]), d.take(keep), limits.take(keep)
    )
    torch.testing.assert_close(step.x[keep], alone.x, rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(step.multipliers[keep], alone.multipliers, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"max_iterations": -1}, "max_iterations: expected an integer >= 0, got -1"),
        ({"max_iterations": 2.5}, "max_iterations"),
        ({"constraint_tolerance": -1.0}, "constraint_tolerance: expected a finite number > 0, got -1.0"),
        ({"stationarity_tolerance": float("nan")}, "stationarity_tolerance"),
        ({"stall_after": 0}, "stall_after"),
        ({"saddle_tolerance": -1e-3}, "saddle_tolerance"),
        ({"chunk_size": 0}, "chunk_size: expected None or an integer >= 1, got 0"),
        ({"chunk_size": 2.0}, "chunk_size"),
        ({"method": "filter-sqp"}, "expected a method such as"),
    ],
)
def test_solver_options_are_checked(options, match):
    with pytest.raises(ValueError, match=match):
        te.Solver(**options)
    with pytest.raises(ValueError, match=match):
        te.Solver.for_dtype(torch.float32, **options)


def test_every_method_is_at_the_front_door():
    """The names the README uses (``te.AugmentedLagrangianSQP(...)``, ``te.FilterSQP()``, ...) exist."""
    for cls in {type(te.solvers.make_method(name)) for name in te.METHODS}:
        assert getattr(te, cls.__name__) is cls
        assert cls.__name__ in te.__all__
    assert isinstance(te.Solver().method, te.AugmentedLagrangianSQP)
