"""Search for the lowest effort (torch_effort.search): multi-start, continuation, basin hopping.

The small case with a known global minimum is a torque-driven pendulum swung up from hanging
(alpha = 0) to upright (alpha = pi) at rest in T = 8 with N_a = 2 (two coefficients, no constraints):
its effort on a 101 x 101 grid of coefficients over [-8, 8]^2 has two local minima, and the lower,
refined by one solve from the grid point, is the global one (about 0.6939; the other is about 1.2325).
"""

from __future__ import annotations

import json
import math

import pytest
import torch

import torch_effort as te
from torch_effort.search import field_values, random_starts, with_field


def _pendulum() -> te.FunctionModel:
    return te.FunctionModel(
        [],
        ["alpha"],
        kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
        potential_energy=lambda Q, p: -p["g"] * torch.cos(Q).sum(),
        parameters={"g": 1.0},
    )


PENDULUM = _pendulum()


def _swing_up(t1=8.0, g=1.0, end=math.pi) -> te.ProblemBatch:
    t1 = torch.as_tensor(t1, dtype=torch.float64).reshape(-1)
    return te.ProblemBatch(PENDULUM, [0.0], [end], t0=0.0, t1=t1, parameters={"g": g})


@pytest.fixture(scope="module")
def transcription() -> te.Transcription:
    return te.Transcription(PENDULUM, n_active_modes=2)


@pytest.fixture(scope="module")
def global_minimum(transcription) -> tuple[float, float]:
    """(global, other) minimum efforts of the T = 8 swing-up, from an exhaustive grid refined by a solve."""
    tr = transcription
    a = torch.linspace(-8.0, 8.0, 101, dtype=torch.float64)
    X = torch.stack(torch.meshgrid(a, a, indexing="ij"), dim=-1).reshape(-1, 2)
    F = tr.effort(tr.prepare(_swing_up().repeat_interleave(X.shape[0])), X).reshape(101, 101)
    inner = F[1:-1, 1:-1]
    neighbours = [F[:-2, 1:-1], F[2:, 1:-1], F[1:-1, :-2], F[1:-1, 2:], F[:-2, :-2], F[2:, 2:], F[:-2, 2:], F[2:, :-2]]
    local = (inner < torch.stack(neighbours).amin(dim=0)).nonzero() + 1
    assert local.shape[0] == 2  # two basins: the case is not trivially convex
    starts = X.reshape(101, 101, 2)[local[:, 0], local[:, 1]]
    refined = te.solve(tr, _swing_up().repeat_interleave(2), initial=starts)
    low, high = sorted(refined.effort.tolist())
    assert low == pytest.approx(0.69387, abs=1e-4) and high == pytest.approx(1.23251, abs=1e-4)
    return low, high


def test_best_of_k_finds_the_grid_global_minimum(transcription, global_minimum):
    low, high = global_minimum
    result = te.MultiStart(k=12, scale=3.0, seed=0, zero=False).search(transcription, _swing_up())
    assert result.solution.effort.item() == pytest.approx(low, rel=1e-9)
    found = result.report.problems[0]
    assert [m.effort for m in found.minima] == pytest.approx([low, high], rel=1e-9)  # both basins were hit
    assert sum(m.starts for m in found.minima) == found.converged == found.starts == 12
    assert result.report.solves == 1 and result.report.starts == 12
    json.dumps(result.report.to_dict())  # JSON-able as it is


@pytest.mark.slow
def test_multi_start_is_never_worse_than_its_starts_solved_alone(transcription):
    problems = _swing_up([8.0, 12.0])
    strategy = te.MultiStart(k=5, scale=3.0, seed=3)
    result = strategy.search(transcription, problems, throw=False)
    starts = strategy.starts_for(transcription, problems)
    assert starts.shape == (2, 6, 2) and bool((starts[:, 0] == 0).all())  # the zero start comes first
    for b in range(2):
        alone = [
            te.solve(transcription, problems.take(torch.tensor([b])), initial=starts[b, j : j + 1], throw=False)
            for j in range(starts.shape[1])
        ]
        best_alone = min(s.effort.item() for s in alone if bool(s.converged.all()))
        assert result.solution.effort[b].item() <= best_alone * (1 + 1e-12)
        assert result.solution.problems.t1[b] == problems.t1[b]


def test_random_starts_are_seeded_and_scaled(transcription):
    a = random_starts(transcription, 3, 4, scale=2.0, seed=7)
    assert a.shape == (3, 4, 2)
    assert torch.equal(a, random_starts(transcription, 3, 4, scale=2.0, seed=7))
    assert not torch.equal(a, random_starts(transcription, 3, 4, scale=2.0, seed=8))
    big = random_starts(transcription, 2000, 1, scale=2.0, decay=1.0, seed=0).reshape(-1, 2)
    # mode k has standard deviation scale / k
    assert big.std(dim=0).tolist() == pytest.approx([2.0, 1.0], rel=0.05)


def test_duration_continuation_reproduces_its_single_step_solves(transcription):
    result = te.Continuation(field="duration", start=4.0, step=2.0, grow=1.0).search(transcription, _swing_up(8.0))
    previous = None
    for t1 in (4.0, 6.0, 8.0):
        initial = None if previous is None else previous.coefficients
        previous = te.solve(transcription, _swing_up(t1), initial=initial)
    assert torch.allclose(result.solution.coefficients, previous.coefficients, rtol=0, atol=1e-12)
    assert result.solution.effort.item() == pytest.approx(previous.effort.item(), rel=1e-12)
    assert result.report.solves == 3 and [s["succeeded"] for s in result.report.steps] == [1, 1]
    assert result.report.problems[0].path == {"reached": True, "value": 8.0, "step": 2.0}


@pytest.mark.parametrize(
    ("name", "start", "target", "problem"),
    [
        ("parameters.g", 0.5, 1.0, lambda: _swing_up(8.0, g=1.0)),
        ("end.alpha", math.pi / 2, math.pi, lambda: _swing_up(8.0)),
    ],
)
def test_parameter_and_boundary_continuation_reproduce_their_solves(transcription, name, start, target, problem):
    problems = problem()
    result = te.Continuation(field=name, start=start, step=(target - start) / 2, grow=1.0).search(
        transcription, problems
    )
    previous = None
    for value in (start, (start + target) / 2, target):
        initial = None if previous is None else previous.coefficients
        previous = te.solve(transcription, with_field(problems, name, value), initial=initial)
    assert torch.allclose(result.solution.coefficients, previous.coefficients, rtol=0, atol=1e-12)
    assert field_values(result.solution.problems, name).item() == target


def test_continuation_is_batched_over_problems_with_their_own_targets(transcription):
    problems = _swing_up([6.0, 8.0, 9.0])
    result = te.Continuation(start=4.0, step=2.0, grow=1.0).search(transcription, problems)
    assert torch.equal(result.solution.problems.t1, problems.t1)
    assert [s["paths"] for s in result.report.steps] == [3, 2, 1]  # 4->6 (all), 6->8 (two), 8->9 (one)
    assert result.report.stages[0].starts == 1  # at T = 4 the three are one problem, solved once
    for b, t1 in enumerate((6.0, 8.0, 9.0)):
        alone = te.Continuation(start=4.0, step=2.0, grow=1.0).search(transcription, _swing_up(t1))
        assert result.solution.effort[b].item() == pytest.approx(alone.solution.effort.item(), rel=1e-10)


def test_step_control_shortens_a_failing_step_and_lengthens_after_success(transcription):
    # three iterations: a warm start 2 units of T away converges, one 4 away does not
    solver = te.Solver.for_dtype(torch.float64, max_iterations=3)
    at_start = te.solve(transcription, _swing_up(4.0))
    strategy = te.Continuation(start=4.0, step=8.0, min_step=0.05, grow=1.5)
    result = strategy.search(transcription, _swing_up(12.0), at_start.coefficients, solver=solver)
    steps = result.report.steps
    assert [s["failed"] for s in steps[:3]] == [1, 1, 0]  # 4 -> 12 and 4 -> 8 fail, 4 -> 6 converges
    assert [s["steps"][0] for s in steps[:4]] == [8.0, 4.0, 2.0, 3.0]  # halved twice, then grown
    assert result.report.problems[0].path["reached"] and bool(result.solution.converged.all())
    reference = te.Continuation(start=4.0, step=0.5, grow=1.0).search(transcription, _swing_up(12.0))
    assert result.solution.effort.item() == pytest.approx(reference.solution.effort.item(), rel=1e-8)


def test_a_path_that_stalls_gives_up_with_a_status(transcription):
    solver = te.Solver.for_dtype(torch.float64, max_iterations=1)
    at_start = te.solve(transcription, _swing_up(4.0))  # converged: the one-iteration solver accepts it at once
    strategy = te.Continuation(start=4.0, step=4.0, min_step=1.0)
    result = strategy.search(transcription, _swing_up(12.0), at_start.coefficients, solver=solver, throw=False)
    path = result.report.problems[0].path
    assert path["reached"] is False and path["value"] == 4.0 and path["step"] < 1.0
    assert result.solution.status.item() != te.Status.CONVERGED
    assert result.report.problems[0].effort is None
    with pytest.raises(te.SolveError):
        strategy.search(transcription, _swing_up(12.0), at_start.coefficients, solver=solver)


def test_no_converged_element_is_a_status_never_a_fabricated_best(transcription):
    solver = te.Solver.for_dtype(torch.float64, max_iterations=1)
    strategy = te.MultiStart(k=3, scale=3.0, zero=False, seed=1)
    result = strategy.search(transcription, _swing_up(8.0), solver=solver, throw=False)
    p = result.report.problems[0]
    assert p.status != "CONVERGED" and p.effort is None and p.converged == 0 and p.minima == []
    # the element returned is one of the real, failed elements: its coefficients are a solve's iterate
    alone = te.solve(
        transcription,
        _swing_up(8.0).repeat_interleave(3),
        initial=strategy.starts_for(transcription, _swing_up(8.0))[0],
        solver=solver,
        throw=False,
    )
    assert any(torch.equal(result.solution.coefficients[0], row) for row in alone.coefficients)
    with pytest.raises(te.SolveError):
        strategy.search(transcription, _swing_up(8.0), solver=solver)


def test_basin_hopping_leaves_the_higher_minimum(transcription, global_minimum):
    low, high = global_minimum
    stuck = te.MultiStart(k=12, scale=3.0, seed=0, zero=False).search(transcription, _swing_up())
    worse = stuck.minima[0][1:2]  # the higher minimum's coefficients
    first = te.SingleStart().search(transcription, _swing_up(), worse)
    assert first.solution.effort.item() == pytest.approx(high, rel=1e-9)
    result = te.BasinHopping(rounds=2, k=6, scale=3.0, seed=0).search(transcription, _swing_up(), worse)
    assert result.solution.effort.item() == pytest.approx(low, rel=1e-9)
    assert result.report.solves == 3 and result.report.starts == 1 + 2 * 6


def test_strategies_compose(transcription, global_minimum):
    low, _ = global_minimum
    # a multi-start at T = 4, its two lowest minima continued to T = 8, then perturbed
    strategy = te.Then(
        te.Continuation(start=4.0, step=2.0, first=te.MultiStart(k=4, scale=3.0), keep=2),
        te.BasinHopping(rounds=1, k=4, scale=3.0),
    )
    result = strategy.search(transcription, _swing_up(8.0))
    assert result.solution.effort.item() == pytest.approx(low, rel=1e-9)
    record = json.loads(json.dumps(result.report.to_dict()))
    assert record["strategy"]["first"]["first"]["kind"] == "multi_start"
    assert [s["strategy"]["kind"] for s in record["stages"]] == ["continuation", "basin_hopping"]
    assert result.candidates(3).shape == (1, 3, 2)


def test_bad_input_names_the_field(transcription):
    for kwargs, name in (({"k": -1}, "k"), ({"scale": math.nan}, "scale"), ({"scale": math.inf}, "scale")):
        with pytest.raises(ValueError, match=f"^{name}:"):
            te.MultiStart(**kwargs)
    with pytest.raises(ValueError, match="^k:.*K >= 1"):
        te.MultiStart(k=0, zero=False).search(transcription, _swing_up())
    for kwargs, name in (
        ({"step": 0.0}, "step"),
        ({"step": -1.0}, "step"),
        ({"min_step": 0.0}, "min_step"),
        ({"min_step": 20.0}, "min_step"),
        ({"start": math.nan}, "start"),
        ({"shrink": 1.0}, "shrink"),
        ({"keep": 0}, "keep"),
    ):
        with pytest.raises(ValueError, match=f"^{name}:"):
            te.Continuation(**kwargs)
    with pytest.raises(ValueError, match="^field:"):
        te.Continuation(field="mass").search(transcription, _swing_up())
    with pytest.raises(ValueError, match="^max_rounds:.*never reaches"):
        te.Continuation(start=4.0, step=1.0, max_step=1.0, max_rounds=2).search(transcription, _swing_up(8.0))
    with pytest.raises(ValueError, match="^start:"):
        te.Continuation(start=-1.0).search(transcription, _swing_up(8.0))  # a duration <= 0
    with pytest.raises(ValueError, match="^rounds:"):
        te.BasinHopping(rounds=0)
    with pytest.raises(ValueError, match="^scale:"):
        te.BasinHopping(scale=math.inf)
    with pytest.raises(ValueError, match="^starts:"):
        te.MultiStart(k=1).search(transcription, _swing_up(), torch.zeros(1, 3))


@pytest.mark.slow
def test_an_ensemble_of_continuations_beats_the_handmade_one_on_the_monkey_handstand():
    """Issue 11's target: below 3.6175 (the hand-made continuation T = 20, 30, ..., 60 reaches 3.3194
    with today's solver); the path T = 12, 24, ..., 60 of the ensemble reaches 2.948218."""
    from problems import monkey_handstand

    tr = te.Transcription(te.models.LazyMonkey(), n_active_modes=12, n_passive_modes=120, power="paper")
    strategy = te.Continuation(start=[20.0, 12.0], step=[10.0, 12.0], grow=1.0)
    result = strategy.search(tr, monkey_handstand(60.0))
    found = result.report.problems[0]
    assert [m.effort for m in found.minima] == pytest.approx([2.948218, 3.319398], abs=2e-6)
    assert result.solution.effort.item() < 3.6175 and result.origin.tolist() == [1]  # the T0 = 12 path
    assert result.report.solves == 1 + 4  # the two first solves in one batch, then four rounds (no re-solve)


# ---- interrupts ---------------------------------------------------------------------------------------
def _stop_at_solve(n: int, event=None):
    """A solve callback that, at the first pass of the search's ``n``-th solve, sets ``event`` (or,
    with no event, raises KeyboardInterrupt as Ctrl-C would)."""
    solves = []

    def callback(progress):
        if progress.iteration == 1:
            solves.append(progress.batch_size)
            if len(solves) == n:
                if event is None:
                    raise KeyboardInterrupt
                event.set()

    return callback, solves


def _check_continuation_cut_in_round_two(result, full):
    # 4 -> 6 done for all three paths, then round two (6 -> 8) stopped after one iteration: problem 0
    # (T = 6) has its finished answer; 1 and 2 return their last converged point (T = 6), evaluated at
    # their own T without a step
    report = result.report
    assert report.interrupted and [p.interrupted for p in report.problems] == [False, True, True]
    assert result.solution.statuses() == [te.Status.CONVERGED, te.Status.INTERRUPTED, te.Status.INTERRUPTED]
    assert [p.status for p in report.problems] == ["CONVERGED", "INTERRUPTED", "INTERRUPTED"]
    assert result.solution.effort[0].item() == full.solution.effort[0].item()
    assert torch.equal(result.solution.coefficients[1], result.solution.coefficients[0])
    assert torch.equal(result.solution.coefficients[2], result.solution.coefficients[0])
    assert result.solution.iterations.tolist()[1:] == [0, 0] and report.problems[1].effort is None
    assert [s["interrupted"] for s in report.steps] == [0, 2] and [s["failed"] for s in report.steps] == [0, 0]
    assert [p.path["reached"] for p in report.problems] == [True, False, False]
    assert report.solves == 4  # at T = 4, round one, round two (stopped), the evaluation at 8 and 9
    assert torch.equal(result.solution.problems.t1, full.solution.problems.t1)
    record = json.loads(json.dumps(report.to_dict()))
    assert record["interrupted"] is True and [p["interrupted"] for p in record["problems"]] == [False, True, True]


def test_an_interrupt_set_mid_continuation_keeps_the_best_so_far(transcription):
    import threading

    problems = _swing_up([6.0, 8.0, 9.0])
    strategy = te.Continuation(start=4.0, step=2.0, grow=1.0)
    full = strategy.search(transcription, problems)
    assert not full.report.interrupted and full.solution.iterations.tolist() == [3, 3, 3]
    event = threading.Event()
    callback, solves = _stop_at_solve(3, event)
    result = strategy.search(transcription, problems, throw=False, interrupt=event, callback=callback)
    assert solves == [1, 3, 2, 2]  # the callback saw every solve: T = 4, round one, round two, the evaluation
    _check_continuation_cut_in_round_two(result, full)
    # throw=True: the same result, raised
    event.clear()
    callback, _ = _stop_at_solve(3, event)
    with pytest.raises(te.SolveInterrupted) as caught:
        strategy.search(transcription, problems, interrupt=event, callback=callback)
    assert isinstance(caught.value, te.search.SearchInterrupted)
    _check_continuation_cut_in_round_two(caught.value.result, full)
    assert caught.value.solution is caught.value.result.solution


def test_a_keyboard_interrupt_in_a_solve_ends_the_search_with_what_it_found(transcription):
    problems = _swing_up([6.0, 8.0, 9.0])
    strategy = te.Continuation(start=4.0, step=2.0, grow=1.0)
    full = strategy.search(transcription, problems)
    callback, _ = _stop_at_solve(3)  # Ctrl-C inside round two's first iteration: that iteration is discarded
    with pytest.raises(te.search.SearchInterrupted) as caught:
        strategy.search(transcription, problems, throw=False, callback=callback)  # raised whatever throw says
    assert isinstance(caught.value, KeyboardInterrupt)
    _check_continuation_cut_in_round_two(caught.value.result, full)


def test_interrupted_multi_start_basin_hopping_and_then(transcription, global_minimum):
    import threading

    low, high = global_minimum
    event = threading.Event()
    event.set()  # before the search: every start is evaluated where it is, no step, no second solve
    multi = te.MultiStart(k=3, scale=3.0, seed=0, zero=False)
    result = multi.search(transcription, _swing_up([8.0, 12.0]), throw=False, interrupt=event)
    assert result.solution.statuses() == [te.Status.INTERRUPTED] * 2 and result.solution.iterations.tolist() == [0, 0]
    assert result.report.interrupted and all(p.interrupted and p.effort is None for p in result.report.problems)
    starts = multi.starts_for(transcription, _swing_up([8.0, 12.0]))
    assert any(torch.equal(result.solution.coefficients[0], s) for s in starts[0])  # a real start, unmoved
    # basin hopping from the higher minimum, stopped in its first round: the incumbent, marked unfinished
    stuck = te.MultiStart(k=12, scale=3.0, seed=0, zero=False).search(transcription, _swing_up())
    worse = stuck.minima[0][1:2]
    event = threading.Event()
    callback, solves = _stop_at_solve(2, event)
    hop = te.BasinHopping(rounds=3, k=6, scale=3.0, seed=0)
    found = hop.search(transcription, _swing_up(), worse, throw=False, interrupt=event, callback=callback)
    assert solves == [1, 6] and found.report.solves == 2
    assert found.solution.statuses() == [te.Status.CONVERGED] and found.report.problems[0].interrupted
    assert found.solution.effort.item() == pytest.approx(high, rel=1e-9)
    # Then: interrupted in its first strategy, the second is not run
    event = threading.Event()
    callback, solves = _stop_at_solve(1, event)
    then = te.Then(te.SingleStart(), te.BasinHopping(rounds=1, k=4, scale=3.0))
    found = then.search(transcription, _swing_up(), worse, throw=False, interrupt=event, callback=callback)
    assert solves == [1] and len(found.report.stages) == 1 and found.report.interrupted
    assert found.solution.effort.item() == pytest.approx(high, rel=1e-9)  # the single start converged at once
    with pytest.raises(ValueError, match="^interrupt: expected an object with is_set"):
        multi.search(transcription, _swing_up(), interrupt=True)


def test_the_threshold_search_pads_the_passive_modes_without_changing_the_motion():
    # scripts/search_benchmark.py --threshold raises N_p mid-continuation from the last verified point
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "search_benchmark.py"
    spec = importlib.util.spec_from_file_location("search_benchmark", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    model = te.models.HangingChain(2)  # two passive coordinates: the blocks are padded one by one
    coarse = te.Transcription(model, n_active_modes=3, n_passive_modes=4)
    fine = te.Transcription(model, n_active_modes=3, n_passive_modes=7)
    x = torch.randn(2, coarse.n_variables, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    padded = bench.pad_passive(x, coarse, 7)
    assert padded.shape == (2, fine.n_variables)
    problems = te.ProblemBatch(model, [0.0, 0.0], [1.0, 0.0], t0=0.0, t1=3.0).repeat_interleave(2)
    times = torch.linspace(0.0, 3.0, 13, dtype=torch.float64)
    solver = te.Solver.for_dtype(torch.float64, max_iterations=0)  # the starts themselves, as solutions
    a = te.solve(coarse, problems, initial=x, solver=solver, throw=False)
    b = te.solve(fine, problems, initial=padded, solver=solver, throw=False)
    assert torch.equal(a.coefficients, x) and torch.equal(b.coefficients, padded)
    a, b = a.evaluate(times), b.evaluate(times)
    for name in ("position", "velocity", "acceleration"):
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="^n_passive_modes: expected >= N_p = 4, got 3"):
        bench.pad_passive(x, coarse, 3)


def test_cat_solutions_keeps_the_warm_start_record():
    """Rows joined by cat_solutions keep which started warm and why the others did not."""
    from torch_effort.search import cat_solutions

    model = te.models.SpringMasses()
    tr = te.Transcription(model, n_active_modes=4, n_passive_modes=8)
    pb = te.ProblemBatch(
        model,
        start_position=torch.zeros(2, 2, dtype=torch.float64),
        end_position=torch.tensor([[0.5, 1.0], [0.2, -0.3]], dtype=torch.float64),
        t0=0.0,
        t1=2.0,
    )
    cold = te.solve(tr, pb)
    warm = te.solve(tr, pb, warm_start=te.warm_start.SolutionWarmStart(cold))
    assert warm.warm_started.tolist() == [True, True]
    cold.warm_started = torch.zeros(2, dtype=torch.bool)  # as a solve with a warm start that used none
    both = cat_solutions(cold, warm)
    assert both.warm_started.tolist() == [False, False, True, True]
    assert len(both.warm_start_notes) == 4 and both.warm_start_notes[2:] == ["", ""]


# ---- warm starts along a tree through the problems (issue 18, item 3) ------------------------------
@pytest.mark.slow
def test_neighbour_continuation_warm_starts_each_problem_from_its_parent():
    from problems import toy2_family

    tr = te.Transcription(te.models.SpringMasses(), 4)
    problems = toy2_family(7, seed=2)
    strategy = te.search.NeighbourContinuation(root=te.MultiStart(k=2, scale=0.3, seed=4))
    found = strategy.search(tr, problems)
    paths = [p.path for p in found.report.problems]
    parent, depth = te.search.neighbour_tree(te.search._problem_key(problems))
    roots = [b for b, p in enumerate(paths) if p["parent"] < 0 and p["start"] != "zero-fallback"]
    assert roots == [int((depth == 0).nonzero())] and paths[roots[0]]["start"] in ("zero", "random:1", "random:2")
    for b, p in enumerate(paths):
        if p["start"] == "neighbour":  # the row is the solve of its problem from its parent's solution
            assert p["parent"] == int(parent[b])
            again = te.solve(tr, problems.take(torch.tensor([b])), initial=found.solution.coefficients[[p["parent"]]])
            # alone, not in the level's batch: equal up to the rounding of batched products
            assert again.effort.item() == pytest.approx(found.solution.effort[b].item(), rel=1e-12)
            assert float((again.coefficients - found.solution.coefficients[[b]]).abs().max()) <= 1e-8
    assert found.report.strategy == {"kind": "neighbour_continuation", "root": strategy.root.describe()}
    assert found.report.solves == 1 + int(depth.max()) and len(found.report.stages) == 1
    # a cold root: one te.solve from zero (zero multipliers, as te.solve starts)
    cold = te.search.NeighbourContinuation(root=None).search(tr, problems)
    root = int((depth == 0).nonzero())
    direct = te.solve(tr, problems.take(torch.tensor([root])))
    assert cold.solution.effort[root].item() == pytest.approx(direct.effort.item(), rel=1e-12)
    assert cold.report.problems[root].path == {"reached": True, "start": "zero", "parent": -1}


def test_reseeded_sets_every_seed_of_a_composed_strategy():
    strategy = te.Then(te.MultiStart(seed=1), te.BasinHopping(seed=2, first=te.MultiStart(seed=3)))
    seeded = te.search.reseeded(strategy, 9)
    assert (seeded.first.seed, seeded.second.seed, seeded.second.first.seed) == (9, 9, 9)
    tree = te.search.reseeded(te.search.NeighbourContinuation(), 5)
    assert tree.root.seed == 5 and te.search.reseeded(te.search.NeighbourContinuation(root=None), 5).root is None
    assert te.search.reseeded(te.Continuation(), 3) == te.Continuation()  # nothing seeded: unchanged


def test_a_continuation_accepting_on_verification_stops_where_the_physics_fails_between_the_nodes():
    """verification=Tolerances(...): a converged step that te.verify fails is a failed step. Toy 2 at
    N_a = 4, N_p = 40 converges everywhere but leaves A_p ~1e-2 between its nodes: with loose
    tolerances every path arrives, with a strict dense-residual tolerance none leaves its start."""
    import problems as P

    problems = P.toy2_family(2)
    tr = te.Transcription(problems.model, 4, 40)
    loose = te.Tolerances(deviation=1.0, end_state=1.0, dense_residual=1.0)
    strict = te.Tolerances(dense_residual=1e-12)
    reports = {}
    for name, tolerances in (("none", None), ("loose", loose), ("strict", strict)):
        strategy = te.Continuation(field="duration", start=1.5, step=0.25, min_step=0.2, verification=tolerances)
        reports[name] = strategy.search(tr, problems, throw=False).report.to_dict()
    assert all(p["path"]["reached"] for p in reports["none"]["problems"])
    assert all(p["path"]["reached"] for p in reports["loose"]["problems"])
    assert not any(p["path"]["reached"] for p in reports["strict"]["problems"])
    assert reports["strict"]["steps"][0]["unverified"] == 2 and reports["loose"]["steps"][0]["unverified"] == 0
    assert reports["strict"]["strategy"]["verification"]["dense_residual"] == 1e-12
    with pytest.raises(ValueError, match="verification"):
        te.Continuation(verification={"dense_residual": 1e-3})


def test_fallback_runs_its_second_strategy_only_where_the_first_failed():
    """Toy 2, four problems: two start from zero and converge (6-7 iterations), two from starts of
    scale 300 and stop at a cap of 20 iterations. Fallback(SingleStart, MultiStart(k=2)) solves the
    multi-start on those two only (one sub-batch): the first two keep the first stage's solution
    exactly, the others converge to the cold solve's minimum; the report counts both stages."""
    import problems as P

    from torch_effort.config import build_search

    tr = te.Transcription(te.models.SpringMasses(), 10, 100)
    pb = P.toy2_family(4, seed=3)
    starts = torch.zeros(4, tr.n_variables, dtype=torch.float64)
    starts[2:] = 300.0 * torch.randn(2, tr.n_variables, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    solver = te.Solver(max_iterations=20)
    first = te.SingleStart().search(tr, pb, starts, solver=solver, throw=False)
    assert first.solution.statuses() == [te.Status.CONVERGED] * 2 + [te.Status.MAX_ITERATIONS] * 2
    strategy = te.Fallback(te.SingleStart(), te.MultiStart(k=2, seed=1))
    found = strategy.search(tr, pb, starts, solver=solver)
    assert found.solution.statuses() == [te.Status.CONVERGED] * 4
    assert torch.equal(found.solution.coefficients[:2], first.solution.coefficients[:2])
    cold = te.solve(tr, pb.take(torch.tensor([2, 3])), solver=solver)
    torch.testing.assert_close(found.solution.effort[2:], cold.effort, rtol=1e-9, atol=0)
    report = found.report
    assert [len(stage.problems) for stage in report.stages] == [4, 2]
    assert report.starts == 4 + 2 * 3 and report.solves == 2
    assert [p.starts for p in report.problems] == [1, 1, 4, 4]
    assert report.strategy == strategy.describe() and strategy.describe()["kind"] == "fallback"
    # nothing failed: the second strategy does not run
    easy = strategy.search(tr, pb.take(torch.tensor([0, 1])), solver=solver)
    assert len(easy.report.stages) == 1  # (a batch of 2 rounds otherwise than one of 4: not bit for bit)
    torch.testing.assert_close(easy.solution.coefficients, first.solution.coefficients[:2], rtol=1e-8, atol=1e-10)
    # the seeds of its stages follow a dataset's shard seed; the config group builds it
    assert te.search.reseeded(strategy, 7).second.seed == 7
    built = build_search(kind="fallback", first={"kind": "zero"}, second={"kind": "multi_start", "k": 2, "seed": 1})
    assert built.describe() == strategy.describe()
    with pytest.raises(ValueError, match="search.second: kind 'fallback' needs a nested strategy"):
        build_search(kind="fallback", first={"kind": "zero"})


def test_neighbour_exchange_carries_the_lower_minimum_along_the_problems_one_round_a_neighbour(transcription):
    """Four swing-ups, T = 8, 8.1, 8.25, 8.45 (each one's nearest neighbour is the one before it),
    the first started in the lower basin, the others in the higher one, the second from a start of
    scale 300 that does not converge within a cap of 20 iterations. With m = 1 the lower minimum
    moves one problem a round: round 1 resolves the second, rounds 2 and 3 lower the next two, a 4th
    round has nothing new to offer. Each exchanged row is the solve of its problem from its
    neighbour's minimum (efforts of the cold solves from the lower minimum); the first is untouched."""
    from torch_effort.config import build_search

    tr = transcription
    ms = te.MultiStart(k=12, scale=3.0, seed=0, zero=False).search(tr, _swing_up())
    low_x, high_x = ms.minima[0][0], ms.minima[0][1]
    pb = _swing_up([8.0, 8.1, 8.25, 8.45])
    starts = torch.stack([low_x, high_x, high_x, high_x])
    starts[1] = 300.0 * torch.randn(2, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    solver = te.Solver(max_iterations=20)
    first = te.SingleStart().search(tr, pb, starts, solver=solver, throw=False)
    assert first.solution.statuses()[1] == te.Status.MAX_ITERATIONS
    assert first.solution.effort[2:].tolist() == pytest.approx([1.2033975, 1.1864295], abs=1e-6)  # the higher basin
    lows = te.solve(tr, pb, initial=low_x.expand(4, -1), solver=solver).effort
    found = {}
    for rounds in (1, 2, 3, 4):
        strategy = te.search.NeighbourExchange(m=1, rounds=rounds)
        found[rounds] = strategy.search(tr, pb, starts, solver=solver, throw=False)
    efforts = {r: f.solution.effort for r, f in found.items()}
    assert found[1].solution.statuses() == [te.Status.CONVERGED] * 4
    torch.testing.assert_close(efforts[1][:2], lows[:2], rtol=1e-9, atol=0)
    assert torch.equal(efforts[1][2:], first.solution.effort[2:])
    torch.testing.assert_close(efforts[2][:3], lows[:3], rtol=1e-9, atol=0)
    assert float(efforts[2][3]) == float(first.solution.effort[3])
    torch.testing.assert_close(efforts[3], lows, rtol=1e-9, atol=0)
    assert torch.equal(efforts[4], efforts[3])
    assert torch.equal(found[4].solution.coefficients[0], first.solution.coefficients[0])  # never re-solved
    report = found[4].report
    assert [(s["problems"], s["improved"], s["resolved"]) for s in report.steps] == [(4, 1, 1), (2, 1, 0), (1, 1, 0)]
    assert [p.path["parent"] for p in report.problems] == [-1, 0, 1, 2]
    assert [p.path["start"] for p in report.problems] == ["warm", "exchange", "exchange", "exchange"]
    assert report.starts == 4 + 4 + 2 + 1 and report.solves == 4
    assert te.search.start_labels(te.search.NeighbourExchange(m=1, rounds=4), found[4]) == [
        "warm", "exchange", "exchange", "exchange"
    ]  # fmt: skip
    # never worse than its first stage, problem by problem
    assert bool((found[4].solution.effort[[0, 2, 3]] <= first.solution.effort[[0, 2, 3]]).all())
    # the config group builds it; its first stage's seed follows a shard's
    built = build_search(kind="neighbour_exchange", first={"kind": "multi_start", "k": 2, "seed": 1}, m=3, rounds=2)
    assert built.describe() == {
        "kind": "neighbour_exchange",
        "first": te.MultiStart(k=2, seed=1).describe(),
        "m": 3,
        "rounds": 2,
        "improvement": 1e-9,
    }
    assert te.search.reseeded(built, 7).first.seed == 7
    for bad, match in (({"m": 0}, "m: expected"), ({"rounds": 0}, "rounds: expected")):
        with pytest.raises(ValueError, match=match):
            te.search.NeighbourExchange(**bad)


def test_nearest_neighbours_skips_the_ineligible_and_the_row_itself():
    key = torch.tensor([[0.0], [1.0], [2.0], [4.0]], dtype=torch.float64)
    eligible = torch.tensor([True, True, False, True])
    near = te.search.nearest_neighbours(key, key, 2, eligible, exclude=torch.arange(4))
    assert near.tolist() == [[1, 3], [0, 3], [1, 3], [1, 0]]
    alone = te.search.nearest_neighbours(key[:1], key[:1], 2, torch.tensor([True]), exclude=torch.tensor([0]))
    assert alone.tolist() == [[-1, -1]]
