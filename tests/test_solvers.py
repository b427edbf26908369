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
    rounding level of the constraint terms (1.3e-7 to 2e-7: 1300 to 2000 times the tolerance asked).
    Held so far above what was asked, the elements end IMPRECISE, not CONVERGED (issue 21); a tolerance
    fit for forces of 1e8 (1e-6), or accepting any raise, gives CONVERGED: the same coefficients, the
    effort 1e16 times larger."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    pb = P.toy2_family(4, seed=1)
    big = dataclasses.replace(pb, parameters={"m": 1e8 * pb.parameters["m"], "k": 1e8 * pb.parameters["k"]})
    small = te.solve(tr, pb)
    held = te.solve(tr, big, throw=False)
    assert held.statuses() == [te.Status.IMPRECISE] * 4
    assert bool((held.feasibility_tolerance > 100 * 1e-10).all())
    assert "more than max_tolerance_raise = 100 times the tolerance asked" in held.reason(te.Status.IMPRECISE)
    with pytest.raises(te.SolveError, match="element 0: IMPRECISE"):
        te.solve(tr, big)
    for solver in (te.Solver(constraint_tolerance=1e-6), te.Solver(max_tolerance_raise=math.inf)):
        large = te.solve(tr, big, solver=solver)
        assert bool((large.constraint_violation <= large.feasibility_tolerance).all())
        torch.testing.assert_close(large.coefficients, small.coefficients, rtol=0, atol=1e-6)
        ratio = large.effort / small.effort
        torch.testing.assert_close(ratio, torch.full_like(small.effort, 1e16), rtol=1e-8, atol=0)
    assert bool((small.feasibility_tolerance == 1e-10).all())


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


# ---- CONVERGED means converged, INFEASIBLE means infeasible (issue 21) ------------------------------
def _toy2_pair(**changes) -> te.ProblemBatch:
    """Two toy-2 problems: the paper's, then the paper's with ``changes``."""
    bc = {"start": P.TOY2_START, "end": P.TOY2_END, "start_velocity": P.TOY2_START_VELOCITY}
    bc.update(end_velocity=P.TOY2_END_VELOCITY, t1=P.TOY2_T1)
    pair = {k: torch.tensor([v, changes.get(k, v)], dtype=torch.float64) for k, v in bc.items()}
    return te.ProblemBatch(
        te.models.SpringMasses(),
        pair["start"],
        pair["end"],
        pair["start_velocity"],
        pair["end_velocity"],
        t0=0.0,
        t1=pair["t1"],
    )


@pytest.mark.parametrize(
    "changes, held",
    [({"t1": 1e-6}, (1e-3, 1e-1)), ({"end": [0.27788, 1e12]}, (1e-4, 1e-2))],
)
def test_a_result_held_far_above_the_tolerance_asked_is_not_converged(changes, held):
    """Toy 2 over T = 1e-6, or to an end position of 1e12: the constraint terms are so large that the
    violation cannot fall below their rounding level, 1e-3 to 1e-2 against the 1e-10 asked. Such an
    element once read CONVERGED (and failed te.verify); it ends IMPRECISE, naming the level it was held
    to, throw=True raises, and a normal element in the same batch converges as alone."""
    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    batch = _toy2_pair(**changes)
    odd = batch.take(torch.tensor([1]))
    sol = te.solve(tr, odd, throw=False)
    assert sol.statuses() == [te.Status.IMPRECISE] and not bool(sol.converged.any())
    low, high = held
    assert low < float(sol.feasibility_tolerance[0]) < high
    assert float(sol.constraint_violation[0]) <= float(sol.feasibility_tolerance[0])
    reason = sol.reason(te.Status.IMPRECISE)
    assert "element 0: violation" in reason and "times the constraint tolerance 1e-10" in reason
    assert "IMPRECISE" in sol.format_table() and "converged 0/1: IMPRECISE 1" in sol.format_table()
    with pytest.raises(te.SolveError, match="element 0: IMPRECISE"):
        te.solve(tr, odd)
    loose = te.solve(tr, odd, solver=te.Solver(max_tolerance_raise=math.inf))
    assert loose.statuses() == [te.Status.CONVERGED]
    both = te.solve(tr, batch, throw=False)
    alone = te.solve(tr, batch.take(torch.tensor([0])))
    assert both.statuses() == [te.Status.CONVERGED, te.Status.IMPRECISE]
    torch.testing.assert_close(both.coefficients[:1], alone.coefficients, rtol=1e-12, atol=1e-14)


@dataclasses.dataclass(frozen=True)
class _GivesUpOnce:
    """A method that, at its ``at``-th step, gives up on every element as INFEASIBLE (its own test
    firing on a feasible problem), and otherwise steps as ``inner``."""

    inner: object
    at: int
    calls: list = dataclasses.field(default_factory=list)

    @property
    def factorises_jacobian(self):
        return self.inner.factorises_jacobian

    def start(self, x, multipliers):
        return self.inner.start(x, multipliers)

    def stationarity_multipliers(self, multipliers, state, constraints):
        return self.inner.stationarity_multipliers(multipliers, state, constraints)

    def reasons(self):
        return {int(te.Status.INFEASIBLE): "the test method gave up"}

    def for_dtype(self, dtype):
        return self

    def advance(self, problem, x, lam, state, d, limits):
        step = self.inner.advance(problem, x, lam, state, d, limits)
        self.calls.append(1)
        if len(self.calls) == self.at:
            step.verdict[:] = int(te.Status.INFEASIBLE)
            step.x.copy_(x)
        return step


def test_a_method_giving_up_on_a_feasible_problem_is_restarted_from_a_feasible_point():
    """The method's infeasibility test fires on feasible toy-2 problems at its second step: a
    feasibility solve from that iterate finds a feasible point, the method restarts from it and the
    elements converge to the optimum of an uninterrupted solve. With no restart allowed they end
    STAGNATED (not INFEASIBLE), saying a feasible point was found."""
    tr = te.Transcription(te.models.SpringMasses(), 6, 60)
    pb = P.toy2_family(3, seed=4)
    plain = te.solve(tr, pb)
    method = _GivesUpOnce(te.AugmentedLagrangianSQP(), at=2)
    restarted = te.solve(tr, pb, solver=te.Solver(method=method))
    assert restarted.statuses() == [te.Status.CONVERGED] * 3
    torch.testing.assert_close(restarted.effort, plain.effort, rtol=1e-9, atol=0)
    assert bool((restarted.iterations > plain.iterations).all())  # the feasibility solve's iterations count
    check = te.solvers.FeasibilityCheck(restarts=0)
    method = _GivesUpOnce(te.AugmentedLagrangianSQP(), at=2)
    lost = te.solve(tr, pb, solver=te.Solver(method=method, feasibility_check=check), throw=False)
    assert lost.statuses() == [te.Status.STAGNATED] * 3
    reason = lost.reason(te.Status.STAGNATED)
    assert "the test method gave up" in reason and "element 0: a feasible point" in reason


def test_feasibility_check_finds_the_local_minimum_of_an_impossible_hand_stand():
    """T = 3 is below the bound 2 sqrt(pi): from where the default method gives up, the feasibility
    solve stops at a local minimum of the violation (measured max |C| = 7.56, |J^T C| ~ 2e-6 |J| |C|)."""
    from torch_effort.solvers import Problem
    from torch_effort.solvers.feasibility import Feasibility

    tr = te.Transcription(te.models.LazyMonkey(), 6, 60, power="paper")
    pb = P.monkey_handstand(3.0)
    sol = te.solve(tr, pb, throw=False, solver=te.Solver(max_iterations=300))
    assert sol.statuses() == [te.Status.INFEASIBLE]
    assert "local minimum of the violation above the tolerance (element 0: max |C| = 7.56" in sol.reason(
        te.Status.INFEASIBLE
    )
    found = te.solvers.FeasibilityCheck().run(Problem(tr, tr.prepare(pb)), sol.coefficients, torch.tensor([1e-10]))
    assert found.verdict.tolist() == [int(Feasibility.INFEASIBLE)]
    assert 7.0 < float(found.violation[0]) < 8.0 and float(found.stationarity[0]) <= 1e-4


@pytest.mark.slow
def test_the_simpson_24_hand_stand_is_never_infeasible_whatever_the_kernels_round():
    """The README's reference row (T = 60, N_a = 12, N_p = 120, Eq. 69, Simpson(24)) with reproducible
    kernels (MKL_CBWR=COMPATIBLE, torch's ATEN_CPU_CAPABILITY=default: the same rounding on any x86 CPU)
    and with those MKL and torch pick for this CPU: the constraints are those of the Gauss-Legendre
    rule, which converges, so the problem is feasible. The default method's path depends on the
    kernels' rounding (measured: converged at 0.7257 in 168 iterations with the reproducible kernels;
    on an AMD EPYC with MKL's own choice it wandered at a violation of 2.5e-2 and its own test gave up
    after 319 iterations, once reported INFEASIBLE); either way the element converges."""
    script = (
        "import sys; sys.path.insert(0, 'tests'); import problems, torch_effort as te\n"
        "tr = te.Transcription(te.models.LazyMonkey(), 12, 120, power='paper', quadrature=te.Simpson(24))\n"
        "s = te.solve(tr, problems.monkey_handstand(60.0), throw=False)\n"
        "print(s.statuses()[0].name, int(s.iterations[0]), float(s.effort[0]))\n"
    )
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    for kernels in ("COMPATIBLE", None):
        env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(repo))
        env.pop("MKL_CBWR", None)
        env.pop("ATEN_CPU_CAPABILITY", None)
        if kernels:
            env.update(MKL_CBWR=kernels, ATEN_CPU_CAPABILITY="default")
        out = subprocess.run([sys.executable, "-c", script], cwd=repo, env=env, capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-2000:]
        status, iterations, effort = out.stdout.split()
        assert status == "CONVERGED", (kernels, out.stdout)
        if kernels == "COMPATIBLE":
            assert int(iterations) == 168 and float(effort) == pytest.approx(0.7256976, abs=1e-6)


@pytest.mark.slow
def test_a_family_feasible_under_another_rule_is_never_infeasible():
    """24 hand-stands of 58 to 62 time units with the paper's Simpson-24 rule: the same constraints as
    under the default Gauss-Legendre rule, where every one converges, so each is feasible; none may
    end INFEASIBLE (each converges, or, at worst, says the method lost its way). A family, so that
    some element meets a path on which the default method gives up whatever the CPU rounds (measured:
    T = 60.78 was INFEASIBLE after 36 iterations with MKL's AVX2 and with its reproducible kernels; a
    feasibility solve from there finds no local minimum of the violation: STAGNATED)."""
    durations = torch.linspace(58.0, 62.0, 24, dtype=torch.float64)
    pb = P.monkey_handstand(durations)
    simpson = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper", quadrature=te.Simpson(24))
    sol = te.solve(simpson, pb, throw=False)
    assert te.Status.INFEASIBLE not in sol.statuses(), sol.format_table()
    assert set(sol.statuses()) <= {te.Status.CONVERGED, te.Status.STAGNATED}, sol.format_table()
    # the feasibility of those that did not converge here: the Gauss-Legendre rule's solve converges
    others = (~sol.converged).nonzero().squeeze(1)
    gauss = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper")
    assert bool(te.solve(gauss, pb.take(others), throw=False).converged.all())


@pytest.mark.slow
def test_max_dense_residual_marks_points_that_obey_newton_only_at_the_nodes():
    """Two 3-link gymnast swings from hanging (the gymnast family, N_a = 10, N_p = 100) from zero: both
    converge at the nodes; the first at effort 2876 with max |A_p| 31.6 between them (measured), the
    second at 8.28 with 0.60. With max_dense_residual = 1 the first ends UNRESOLVED (same point, the
    reason names its residual), the second CONVERGED; off (the default) nothing changes, and the
    dataset record of the solver is the same as before the option existed."""
    tr = te.Transcription(te.models.HangingChain(3), 10, 100)
    pb = te.ProblemBatch.from_named(
        tr.model,
        start={"theta1": 0.0, "phi2": 0.0, "phi3": 0.0},
        end={"theta1": [2.72, 3.07], "phi2": [-0.46, 0.06], "phi3": [-0.08, -0.44]},
        t1=[37.9, 38.6],
    )
    plain = te.solve(tr, pb, solver=te.Solver(max_iterations=200), throw=False)
    assert plain.statuses() == [te.Status.CONVERGED] * 2
    dense = te.verification.dense_residual(plain)
    assert (
        10 < float(dense[0]) < 100
        and 0.1 < float(dense[1]) < 1
        and float(plain.effort[0]) > 100 * float(plain.effort[1])
    )
    bounded = te.Solver(max_iterations=200, max_dense_residual=1.0)
    again = te.solve(tr, pb, initial=plain.coefficients, multipliers=plain.multipliers, solver=bounded, throw=False)
    assert again.statuses() == [te.Status.UNRESOLVED, te.Status.CONVERGED]
    torch.testing.assert_close(again.effort, plain.effort, rtol=1e-9, atol=0)
    assert f"max_dense_residual = 1; element 0: {float(dense[0]):.3g})" in again.reason(te.Status.UNRESOLVED)
    with pytest.raises(te.SolveError, match="element 0: UNRESOLVED"):
        te.solve(tr, pb, initial=plain.coefficients, multipliers=plain.multipliers, solver=bounded)
    from torch_effort.datasets.format import dataset_config

    distribution = te.ProblemDistribution.from_dict(
        tr.model,
        {
            "start": {"theta1": 0.0, "phi2": 0.0, "phi3": 0.0},
            "end": {"theta1": 2.0, "phi2": 0.0, "phi3": 0.0},
            "t1": 30.0,
        },
    )
    off = dataset_config(tr, distribution, 4, 0, te.Solver())["solver"]
    on = dataset_config(tr, distribution, 4, 0, bounded)["solver"]
    assert "max_dense_residual" not in off and on["max_dense_residual"] == 1.0
    for bad in (0, -1.0, math.inf, True):
        with pytest.raises(ValueError, match="Solver.max_dense_residual: expected None or a finite number > 0"):
            te.Solver(max_dense_residual=bad)
