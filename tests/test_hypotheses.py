"""Several hypotheses per problem (surrogate.hypotheses): the one-hot choice the engines compute, the
predicted effort without Exp, the winner-takes-all training, and the warm start that is never worse
than a cold zero start, on the torque-driven pendulum of docs/search.md (two known minima)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch

import torch_effort as te
from surrogate import ARTIFACTS
from surrogate.data import SurrogateData
from surrogate.hypotheses import HypothesisStart, solve_hypotheses
from surrogate.network import (
    SurrogateNetwork,
    check_spec,
    input_names_for,
    log_effort_to_effort,
    make_spec,
    problem_inputs,
    select_lowest,
)
from surrogate.train import TrainOptions, train
from surrogate.warm_start import TorchWarmStart

REPO = Path(__file__).resolve().parents[1]

# the pendulum swung up from hanging to upright in T = 8: the two minima (N_a = 2), docs/search.md
LOWER = [0.18041637864739338, 0.40184299591261935]  # effort 0.693874, where the zero start lands
HIGHER = [-2.0256861061160056, -0.8411991944565246]  # effort 1.232513, the other way round


def pendulum():
    return te.FunctionModel(
        [],
        ["alpha"],
        kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
        potential_energy=lambda Q, p: -torch.cos(Q).sum(),
    )


@pytest.fixture(scope="module")
def family():
    model = pendulum()
    tr = te.Transcription(model, n_active_modes=2)
    distribution = te.ProblemDistribution(
        model,
        start={"alpha": (-0.5, 0.5)},
        end={"alpha": math.pi},
        start_velocity={"alpha": (-1.0, 1.0)},
        t0=0.0,
        duration=(6.0, 9.0),
    )
    return tr, distribution


def fixed_surrogate(tr, problems, hypotheses, values):
    """A K-hypothesis network that predicts the same coefficients for every input (weights zero)."""
    K = len(hypotheses)
    net = SurrogateNetwork(make_spec(tr, hypotheses=K, predicts_effort=True))
    with torch.no_grad():
        net.head.weight.zero_()
        net.head.bias.copy_(torch.tensor(hypotheses, dtype=torch.float32).reshape(-1))
        net.effort_head.weight.zero_()
        net.effort_head.bias.copy_(torch.tensor(values, dtype=torch.float32))
    x = problem_inputs(problems, net.input_names, torch.float64)
    net.spec["training_ranges"] = {"min": x.amin(0).tolist(), "max": x.amax(0).tolist()}
    return net


def test_select_lowest_is_one_hot_and_takes_the_first_of_ties():
    values = torch.tensor([[3.0, 1.0, 2.0], [1.0, 1.0, 0.5], [2.0, 2.0, 2.0], [0.0, 5.0, -1e-6], [7.0, 7.0, 8.0]])
    items = torch.arange(5 * 3 * 2, dtype=torch.float32).reshape(5, 3, 2)
    chosen, weights = select_lowest(values, items)
    expected = torch.tensor([1, 2, 0, 2, 0])
    assert torch.equal(weights, torch.nn.functional.one_hot(expected, 3).float())
    assert torch.equal(chosen, items[torch.arange(5), expected])
    one, w = select_lowest(values[:, :1], items[:, :1])
    assert torch.equal(one, items[:, 0]) and torch.equal(w, torch.ones(5, 1))


def test_select_lowest_agrees_with_argmin_on_random_values_with_ties():
    g = torch.Generator().manual_seed(3)
    for K in (2, 3, 4, 8):
        values = torch.randint(0, 4, (500, K), generator=g).float() * 0.25 - 0.4  # many ties
        values[:250] += torch.randn(250, K, generator=g) * 1e-3
        items = torch.randn(500, K, 3, generator=g)
        chosen, weights = select_lowest(values, items)
        expected = values.argmin(1)  # torch: the first of equal minima
        assert torch.equal(weights, torch.nn.functional.one_hot(expected, K).float()), K
        assert torch.equal(chosen, items[torch.arange(500), expected]), K


def test_predicted_effort_is_the_clipped_exp():
    log = torch.linspace(-5.0, 25.0, 2001, dtype=torch.float64)
    assert torch.equal(log_effort_to_effort(log, -6.0, 26.0), log.exp())
    assert float(log_effort_to_effort(torch.tensor([40.0]), -6.0, 26.0)) == pytest.approx(math.exp(26.0), rel=1e-6)
    assert float(log_effort_to_effort(torch.tensor([-90.0]), -6.0, 26.0)) == pytest.approx(math.exp(-6.0), rel=1e-6)


def test_folded_network_is_the_same_function_and_exports_fewer_nodes(tmp_path):
    """folded(): the scalings inside the weights, in float64 equal to the network to rounding; the
    exported coefficient graph is Sub -> Gemm -> Tanh ... (no Div, no output Mul/Add); it refuses save."""
    onnx = pytest.importorskip("onnx")
    from surrogate.export import export_onnx

    tr = te.Transcription(te.models.SpringMasses(), n_active_modes=4, n_passive_modes=12)
    for K, effort in ((1, False), (3, True)):
        net = SurrogateNetwork(make_spec(tr, hypotheses=K, predicts_effort=effort), dtype=torch.float64)
        g = torch.Generator().manual_seed(K)
        x = torch.randn(64, net.n_inputs, generator=g, dtype=torch.float64) * 0.1 + 2.0
        y = torch.randn(64, net.n_variables, generator=g, dtype=torch.float64) * 3.0 - 1.0
        net.set_normalisation(x, y)
        if effort:
            net.set_effort_normalisation(torch.rand(64, generator=g, dtype=torch.float64) * 5 + 0.1)
        with torch.no_grad():
            for p in net.parameters():
                p.copy_(torch.randn(p.shape, generator=g, dtype=torch.float64) * 0.3)
        folded = net.folded(torch.float64)
        assert folded.is_folded and not net.is_folded
        with torch.no_grad():
            assert float((folded(x) - net(x)).abs().max()) < 1e-12 * float(net(x).abs().max())
            if effort:
                for a, b in zip(net.predicted(x), folded.predicted(x)):
                    assert float((a - b).abs().max()) < 1e-12 * max(1.0, float(a.abs().max()))
            assert folded.folded(torch.float64)(x).equal(folded(x))
        with pytest.raises(ValueError, match="folded"):
            folded.save(tmp_path / "folded")
        graph = export_onnx(net, tmp_path / f"k{K}.onnx")
        ops = [n.op_type for n in onnx.load(str(graph.path)).graph.node]
        assert "Div" not in ops and ops[:2] == ["Sub", "Gemm"], ops
        if K == 1:
            assert ops == ["Sub", "Gemm", "Tanh", "Gemm", "Tanh", "Gemm"], ops


def test_warm_start_is_never_worse_than_a_cold_zero_start(family):
    """The surrogate points every problem at the higher branch and ranks it first: a plain warm
    start lands there, the hypothesis start keeps the zero start's lower minimum."""
    tr, distribution = family
    problems = distribution.sample(16, seed=1)
    net = fixed_surrogate(tr, problems, [LOWER, HIGHER], [1.0, 0.0])  # predicted: HIGHER is lower
    warm = TorchWarmStart(net)
    cold = te.solve(tr, problems)
    plain = te.solve(tr, problems, warm_start=warm)
    assert bool((plain.effort > cold.effort * 1.2).sum() >= 12)  # the plain warm start is worse
    found = solve_hypotheses(tr, problems, warm)
    assert bool(found.solution.converged.all())
    assert bool((found.solution.effort <= cold.effort * (1 + 1e-9)).all())
    assert torch.allclose(found.solution.effort, cold.effort, rtol=1e-10, atol=0)
    # the zero starts are the cold solve itself, bit for bit
    zero = found.elements[(torch.arange(found.owner.numel()) % 3 == 0).nonzero().squeeze(1)]
    for name in ("coefficients", "multipliers", "effort", "status", "iterations"):
        assert torch.equal(getattr(zero, name), getattr(cold, name)), name
    assert found.elements.batch_size == 3 * 16 and found.predicted.shape == (16, 2)
    # only the hypothesis of lowest predicted effort (HIGHER): still never worse
    one = solve_hypotheses(tr, problems, warm, hypotheses=1)
    assert one.elements.batch_size == 2 * 16
    assert bool((one.solution.effort <= cold.effort * (1 + 1e-9)).all())


def test_a_hypothesis_that_converges_is_kept_where_the_cold_solve_fails(family):
    tr, distribution = family
    problems = te.ProblemBatch(tr.model, [0.0], [math.pi], t0=0.0, t1=torch.tensor([8.0, 8.0]))
    net = fixed_surrogate(tr, problems, [HIGHER, LOWER], [0.0, 1.0])
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=3)
    cold = te.solve(tr, problems, solver=solver, throw=False)
    assert not bool(cold.converged.any())  # three iterations from zero are not enough
    result = HypothesisStart(TorchWarmStart(net)).search(tr, problems, solver=solver)
    assert bool(result.solution.converged.all()) and bool(result.solution.warm_started.all())
    assert result.solution.effort.tolist() == pytest.approx([0.6938739115966139] * 2, rel=1e-9)
    assert [p.path["start"] for p in result.report.problems] == ["hypothesis:1"] * 2
    assert [len(p.minima) for p in result.report.problems] == [2, 2]


def test_max_iterations_limits_the_hypotheses_not_the_zero_start(family):
    """From zero and from half of LOWER the pendulum takes 4 iterations, from HIGHER 1: with the
    hypotheses limited to 3, half of LOWER stops at the limit and is not kept, the zero start (the cold
    solve) still converges in 4; the limit is at most the solver's own."""
    tr, _ = family
    problems = te.ProblemBatch(tr.model, [0.0], [math.pi], t0=0.0, t1=torch.tensor([8.0, 8.0]))
    warm = TorchWarmStart(fixed_surrogate(tr, problems, [HIGHER, [0.5 * v for v in LOWER]], [0.0, 1.0]))
    free = solve_hypotheses(tr, problems, warm)
    assert free.elements.iterations.tolist() == [4, 1, 4] * 2 and bool(free.elements.converged.all())
    capped = solve_hypotheses(tr, problems, warm, max_iterations=3)
    assert capped.elements.iterations.tolist() == [4, 1, 3] * 2
    assert capped.elements.status.tolist() == [int(te.Status.CONVERGED)] * 2 + [int(te.Status.MAX_ITERATIONS)] + [
        int(te.Status.CONVERGED)
    ] * 2 + [int(te.Status.MAX_ITERATIONS)]
    cold = te.solve(tr, problems)
    for name in ("coefficients", "effort", "status", "iterations"):
        assert torch.equal(getattr(capped.solution, name), getattr(cold, name)), name
    assert capped.chosen.tolist() == [-1, -1]
    # a solver limited to 2: the zero start fails there, HIGHER (1 iteration) is kept; 3 does not raise it
    two = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=2)
    short = solve_hypotheses(tr, problems, warm, solver=two, max_iterations=3, throw=False)
    assert short.elements.iterations.tolist() == [2, 1, 2] * 2 and short.chosen.tolist() == [0, 0]
    assert short.solution.effort.tolist() == pytest.approx([1.2325131820595623] * 2, rel=1e-9)
    strategy = HypothesisStart(warm, max_iterations=3)
    assert strategy.describe()["max_iterations"] == 3
    assert strategy.search(tr, problems).solution.iterations.tolist() == [4, 4]
    for bad in (0, True, 2.5, "3"):
        with pytest.raises(ValueError, match=r"max_iterations: expected None or an integer >= 1, got"):
            solve_hypotheses(tr, problems, warm, max_iterations=bad)
        with pytest.raises(ValueError, match=r"max_iterations: expected None or an integer >= 1, got"):
            HypothesisStart(warm, max_iterations=bad)


def test_mirror_images_hypotheses_solve_the_mirrored_problem(family):
    """The pendulum is even in its angle. A surrogate that predicts the end-at-pi minimum for every
    input starts the end-at-minus-pi problem nowhere near its minimum; with ``mirror`` the mirror image's
    hypotheses (negated) start it at its own minimum (-LOWER), so in three iterations both problems
    converge, to mirror-image motions of the same effort."""
    tr, _ = family
    problems = te.ProblemBatch(tr.model, [0.0], torch.tensor([[math.pi], [-math.pi]]), t0=0.0, t1=8.0)
    net = fixed_surrogate(tr, problems, [LOWER, LOWER], [0.0, 1.0])
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=3)
    warm = TorchWarmStart(net)
    with pytest.raises(ValueError, match=r"mirror: the surrogate was not trained on mirror images \(spec.training"):
        solve_hypotheses(tr, problems, warm, solver=solver, mirror=True)
    with pytest.raises(ValueError, match="mirror: the surrogate was not trained on mirror images"):
        HypothesisStart(warm, mirror=True)
    net.spec["training"] = {"options": {"mirror": True}}
    warm = TorchWarmStart(net)
    plain = solve_hypotheses(tr, problems, warm, solver=solver, throw=False)
    assert plain.solution.converged.tolist() == [True, False]  # LOWER is no start for the mirrored problem
    found = solve_hypotheses(tr, problems, warm, solver=solver, mirror=True)
    assert found.elements.batch_size == 2 * 5 and found.predicted.shape == (2, 4)
    assert found.chosen.tolist() == [0, 2]  # the problem's own first hypothesis; the mirror image's first
    effort = found.solution.effort
    assert effort.tolist() == pytest.approx([0.6938739115966139] * 2, rel=1e-7)  # converged from a float32 start
    assert float(effort[1]) == pytest.approx(float(effort[0]), rel=1e-12)
    torch.testing.assert_close(found.solution.coefficients[1], -found.solution.coefficients[0], rtol=0, atol=1e-9)
    # the two of lowest predicted effort among the four: the first of each (predicted e^0)
    two = solve_hypotheses(tr, problems, warm, solver=solver, mirror=True, hypotheses=2)
    assert two.elements.batch_size == 2 * 3 and bool(two.solution.converged.all())
    result = HypothesisStart(warm, mirror=True).search(tr, problems, solver=solver)
    assert [p.path["start"] for p in result.report.problems] == ["hypothesis:0", "hypothesis:2"]
    assert HypothesisStart(warm, mirror=True).describe()["hypotheses"] == 4
    with pytest.raises(ValueError, match=r"hypotheses: expected an integer in \[1, 4\]"):
        solve_hypotheses(tr, problems, warm, mirror=True, hypotheses=5)
    # trained on the end-at-pi problem alone: its mirror image is outside the ranges, so with mirror it
    # has only its zero start, and its note says why
    one = problems.take(torch.arange(1))
    lone = fixed_surrogate(tr, one, [LOWER, LOWER], [0.0, 1.0])
    lone.spec["training"] = {"options": {"mirror": True}}
    alone = solve_hypotheses(tr, one, TorchWarmStart(lone), solver=solver, mirror=True, throw=False)
    assert alone.used.tolist() == [False] and alone.chosen.tolist() == [-1]
    assert alone.solution.warm_start_notes[0].startswith("its mirror image: ")
    assert "outside the training range" in alone.solution.warm_start_notes[0]


def test_flipped_hypotheses_bend_a_coordinate_the_other_way(family):
    """Hypotheses with the coordinate's coefficients negated: a surrogate that predicts -LOWER (the
    lower motion bent the other way between the same ends) does not converge in three iterations;
    its flipped hypothesis is LOWER itself, which does."""
    tr, _ = family
    problems = te.ProblemBatch(tr.model, [0.0], [math.pi], t0=0.0, t1=torch.tensor([8.0, 8.0]))
    net = fixed_surrogate(tr, problems, [[-v for v in LOWER], [-2 * v for v in LOWER]], [0.0, 1.0])
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=3)
    warm = TorchWarmStart(net)
    plain = solve_hypotheses(tr, problems, warm, solver=solver, throw=False)
    assert not bool(plain.solution.converged.any())
    found = solve_hypotheses(tr, problems, warm, solver=solver, flip=["alpha"])
    assert found.chosen.tolist() == [2, 2]  # the first hypothesis, flipped
    assert found.solution.effort.tolist() == pytest.approx([0.6938739115966139] * 2, rel=1e-7)
    assert found.elements.batch_size == 2 * 5 and found.predicted.shape == (2, 4)
    assert bool(found.predicted[:, :2].isfinite().all()) and bool(found.predicted[:, 2:].isnan().all())
    strategy = HypothesisStart(warm, flip=["alpha"])
    assert strategy.flip == ("alpha",) and strategy.describe()["hypotheses"] == 4
    assert [p.path["start"] for p in strategy.search(tr, problems, solver=solver).report.problems] == [
        "hypothesis:2"
    ] * 2
    one = solve_hypotheses(tr, problems, warm, solver=solver, flip=("alpha",), hypotheses=1)
    assert one.elements.batch_size == 2 * 3 and one.chosen.tolist() == [1, 1]
    for bad, match in (
        ("alpha", r"flip: expected a list of coordinate names \(e.g. \['alpha'\]\), got 'alpha'"),
        (["alpha", "alpha"], "flip: expected distinct coordinate names"),
        (["beta"], r"flip: coordinate: expected one of \['alpha'\], got 'beta'"),
    ):
        with pytest.raises(ValueError, match=match):
            solve_hypotheses(tr, problems, warm, flip=bad)
    with pytest.raises(ValueError, match="flip: expected a list of coordinate names"):
        HypothesisStart(warm, flip="alpha")


def test_the_benchmark_finds_the_minimum_next_to_the_raw_best_hypothesis(family):
    """scripts/family_benchmark.py's own_minima: per problem the solve that started from the hypothesis
    of lowest predicted effort (HIGHER here, predicted 0 against LOWER's 1), not the kept one (LOWER);
    a problem outside the ranges (its hypotheses not solved) counts as not converged."""
    import sys

    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import family_benchmark
    finally:
        sys.path.pop(0)
    tr, _ = family
    problems = te.ProblemBatch(tr.model, [[0.0], [0.0], [0.3]], [math.pi], t0=0.0, t1=torch.tensor([8.0, 8.0, 8.0]))
    net = fixed_surrogate(tr, problems.take(torch.arange(2)), [LOWER, HIGHER], [1.0, 0.0])
    found = solve_hypotheses(tr, problems, TorchWarmStart(net))
    assert found.used.tolist() == [True, True, False]
    assert found.solution.effort[:2].tolist() == pytest.approx([0.693874] * 2, rel=1e-6)  # LOWER kept
    own = family_benchmark.own_minima(found, net, problems)
    assert own.converged.tolist() == [True, True, False]
    assert own.effort[:2].tolist() == pytest.approx([1.232513] * 2, rel=1e-6)  # HIGHER's minimum
    figures = family_benchmark.raw_figures(tr, problems, net, own)
    assert figures["rows"] == 2 and figures["angle_error_max"] < 1e-5  # HIGHER is that minimum already
    flipped = solve_hypotheses(tr, problems, TorchWarmStart(net), flip=["alpha"])
    with pytest.raises(ValueError, match="found: expected the solve of all 2 hypotheses, got 4"):
        family_benchmark.own_minima(flipped, net, problems)


def test_problems_outside_the_ranges_use_only_their_zero_start(family):
    tr, distribution = family
    problems = distribution.sample(4, seed=2)
    net = fixed_surrogate(tr, problems.take(torch.arange(2)), [LOWER, HIGHER], [0.0, 1.0])
    found = solve_hypotheses(tr, problems, TorchWarmStart(net), throw=False)
    outside = ~found.used
    assert bool(outside.any())
    for b in outside.nonzero().squeeze(1).tolist():
        assert int(found.chosen[b]) == -1 and "outside the training range" in found.solution.warm_start_notes[b]
    assert found.elements.batch_size == 3 * int(found.used.sum()) + int(outside.sum())
    with pytest.raises(ValueError, match=r"hypotheses: expected an integer in \[1, 2\]"):
        solve_hypotheses(tr, problems, TorchWarmStart(net), hypotheses=3)


def test_extra_starts_are_solved_beside_the_hypotheses(family):
    """Both hypotheses point at the higher branch; an extra start (as NearestLabels gives) at the
    lower one is kept, for the problems outside the ranges too (they solve zero and extra starts)."""
    tr, distribution = family
    problems = te.ProblemBatch(tr.model, [0.0], [math.pi], t0=0.0, t1=torch.tensor([8.0, 8.0, 8.5]))
    net = fixed_surrogate(tr, problems.take(torch.arange(2)), [HIGHER, HIGHER], [0.0, 1.0])  # T = 8.5 outside
    warm = TorchWarmStart(net)
    extra = torch.tensor(LOWER, dtype=torch.float64).expand(3, 1, 2)
    found = solve_hypotheses(tr, problems, warm, extra_starts=extra, throw=False)
    low = te.solve(tr, problems, initial=extra[:, 0])
    torch.testing.assert_close(found.solution.effort, low.effort, rtol=1e-9, atol=0)
    assert found.used.tolist() == [True, True, False]
    assert found.elements.batch_size == 4 + 4 + 2  # zero, two hypotheses, one extra; zero and extra
    assert found.chosen.tolist() == [2, 2, 2]  # K + 0: the extra start, at the minimum already
    result = HypothesisStart(warm).search(tr, problems, extra[:, 0], throw=False)
    assert [p.path["start"] for p in result.report.problems][0] == "extra:0"

    class Lender:  # what te.datasets.NearestLabels is to the strategy: starts per problem
        def starts(self, transcription, problems):
            assert transcription is tr
            return extra

        def describe(self):
            return {"kind": "lender"}

    lent = HypothesisStart(warm, labels=Lender())
    by_field = lent.search(tr, problems, throw=False)
    assert torch.equal(by_field.solution.coefficients, result.solution.coefficients)
    assert lent.describe()["labels"] == {"kind": "lender"}
    both = lent.search(tr, problems, extra[:, 0] * 0.5, throw=False)  # the caller's starts first, then the lent
    assert [p.path["start"] for p in both.report.problems][0] == "extra:1"
    with pytest.raises(ValueError, match=r"labels: expected None or an object with starts\(transcription, problems\)"):
        HypothesisStart(warm, labels=extra)
    for bad, match in ((torch.zeros(3, 1, 5), r"extra_starts: expected \(3, E, 2\)"), (extra * math.nan, "finite")):
        with pytest.raises(ValueError, match=match):
            solve_hypotheses(tr, problems, warm, extra_starts=bad)


def test_spec_versions_and_refusals(tmp_path, family):
    tr, distribution = family
    old = SurrogateNetwork.load(ARTIFACTS / "toy2")  # today's files: version 1, one hypothesis
    assert old.spec["format_version"] == 1 and old.n_hypotheses == 1 and not old.predicts_effort
    spec = make_spec(tr, hypotheses=4, predicts_effort=True)
    assert spec["format_version"] == 2 and spec["hypotheses"] == 4
    assert make_spec(tr)["format_version"] == 1 and "hypotheses" not in make_spec(tr)
    with pytest.raises(ValueError, match="spec.predicts_effort: 4 hypotheses need a value head"):
        check_spec({**spec, "predicts_effort": False})
    with pytest.raises(ValueError, match="spec.format_version: expected 2 for hypotheses=4"):
        check_spec({**spec, "format_version": 1})
    with pytest.raises(ValueError, match="spec.hypotheses: expected an integer >= 1, got 0"):
        check_spec({**spec, "hypotheses": 0})
    with pytest.raises(ValueError, match="spec.predicts_multipliers: not with 4 hypotheses"):
        check_spec({**spec, "predicts_multipliers": True})
    problems = distribution.sample(4, seed=3)
    net = fixed_surrogate(tr, problems, [LOWER, HIGHER], [0.5, 0.25])
    net.save(tmp_path / "two")
    back = SurrogateNetwork.load(tmp_path / "two")
    x = problem_inputs(problems, net.input_names)
    assert torch.equal(back(x), net(x)) and torch.equal(back(x), torch.tensor([HIGHER] * 4, dtype=torch.float32))
    coefficients, effort = back.hypotheses(x)
    assert coefficients.shape == (4, 2, 2)
    assert effort[0].tolist() == pytest.approx([math.exp(0.5), math.exp(0.25)], rel=1e-5)
    state = torch.load(tmp_path / "two.pt", weights_only=True)
    state["head.weight"] = state["head.weight"][:2]
    with pytest.raises(ValueError, match=r"state\['head.weight'\]: expected shape \(4, 64\)"):
        SurrogateNetwork.from_spec(back.spec, state)


def test_winner_takes_all_fits_both_branches_a_single_hypothesis_averages(family):
    """Every problem twice, once labelled with each of its two minima: one hypothesis can only fit
    their mean; two hypotheses fit one branch each."""
    tr, distribution = family
    problems = distribution.sample(32, seed=4)
    lower = te.solve(tr, problems, initial=torch.tensor([LOWER] * 32, dtype=torch.float64))
    higher = te.solve(tr, problems, initial=torch.tensor([HIGHER] * 32, dtype=torch.float64))
    apart = (lower.coefficients - higher.coefficients).norm(dim=1) > 0.5 * lower.coefficients.norm(dim=1)
    keep = apart.nonzero().squeeze(1)
    assert keep.numel() >= 24  # two distinct minima for most of the family
    problems, lower, higher = problems.take(keep), lower[keep], higher[keep]
    both = te.Solution.cat([lower, higher])
    N = keep.numel()
    names = input_names_for(list(tr.model.coordinates))
    table_names = ["start.alpha", "end.alpha", "start_velocity.alpha", "end_velocity.alpha", "t0", "t1", "duration"]
    table = torch.cat([problems.columns(table_names)] * 2)
    data = SurrogateData(
        inputs=torch.cat([problem_inputs(problems, names, torch.float64)] * 2),
        coefficients=both.coefficients,
        multipliers=both.multipliers,
        effort=both.effort,
        iterations=both.iterations,
        sample=torch.arange(2 * N),
        input_names=names,
        varying_parameters=[],
        transcription=tr,
        manifest={"config": {"seed": 4, "distribution": distribution.to_dict()}, "columns": table_names},
        table_inputs=table,
    )
    common = {"hidden": (32, 32), "epochs": 400, "batch_size": 16, "patience": 400, "progress": "never"}
    common.update(validation_fraction=0.25, learning_rate=1e-2)
    _, single = train(data, TrainOptions(**common))
    _, multi = train(data, TrainOptions(**common, hypotheses=2))
    # measured: 0.985 for one hypothesis (the mean of the branches), 0.148 for the better of two (one
    # branch alone, one hypothesis: 0.053, so the rest is the 19 problems' own fit)
    assert single["validation"]["coefficient_error_median"] > 0.5
    assert multi["validation"]["best_hypothesis_error_median"] < 0.25
    assert multi["validation"]["hypotheses"] == 2


def hypothesis_monkey(basis: str = "appendix_a"):
    """A 3-hypothesis monkey surrogate with a value head and the hip limit (random weights), on
    ``basis``: its transcription, its posture-to-posture distribution and the network."""
    model = te.models.LazyMonkey()
    tr = te.Transcription(model, n_active_modes=3, n_passive_modes=12, joint_limits={"alpha": (-2.5, 2.5)}, basis=basis)
    distribution = te.ProblemDistribution(
        model,
        start={"q": (-1.5, 1.5), "alpha": (-1.5, 1.5)},
        end={"q": (-3.0, 3.0), "alpha": (-1.5, 1.5)},
        start_velocity={"q": (-0.2, 0.2), "alpha": (-0.2, 0.2)},
        t0=0.0,
        duration=(20.0, 60.0),
    )
    torch.manual_seed(0)
    net = SurrogateNetwork(make_spec(tr, hypotheses=3, predicts_effort=True, hidden=(16,)))
    x = problem_inputs(distribution.sample(64, seed=5), net.input_names)
    net.set_normalisation(x, torch.randn(64, tr.n_variables) * 0.3)
    net.set_effort_normalisation(torch.logspace(-1, 3, 64))
    return tr, distribution, net


@pytest.mark.parametrize("basis", ["appendix_a", "chebyshev"])
def test_exported_graphs_carry_the_hypotheses_and_their_efforts(tmp_path, basis):
    """Coefficient graph: the chosen coefficients, all K and their efforts; pose graphs: the chosen
    motion and its effort, or all K motions; onnxruntime and tract equal torch, the motions equal
    torch_effort's evaluator; the allow-listed operators only; on either basis."""
    pytest.importorskip("onnxruntime")
    import onnx

    from surrogate.export import ALLOWED_OPERATORS, export_onnx, export_pose_onnx, verify_export

    tr, _, net = hypothesis_monkey(basis)
    coefficients = export_onnx(net, tmp_path / "m.onnx")
    pose = export_pose_onnx(net, tmp_path / "m.pose.onnx")
    every = export_pose_onnx(net, tmp_path / "m.hypotheses.pose.onnx", hypotheses=True)
    for graph in (coefficients, pose, every):
        assert graph.opset == 15 and graph.ir_version <= 9 and set(graph.operators) <= ALLOWED_OPERATORS
        proto = onnx.load(str(graph.path))
        meta = {p.key: p.value for p in proto.metadata_props}
        assert meta["torch_effort.hypotheses"] == "3"
    shapes = {
        o.name: [d.dim_param or d.dim_value for d in o.type.tensor_type.shape.dim]
        for o in onnx.load(str(every.path)).graph.output
    }
    assert shapes == {
        "position": ["batch", 3, "frames", 2],
        "velocity": ["batch", 3, "frames", 2],
        "effort": ["batch", 3],
    }
    errors = verify_export(net, coefficients.path, pose.path, transcription=tr, hypotheses_pose_path=every.path)
    assert max(errors.values()) <= 1e-5, errors
    assert "tract.coefficients" in errors or pytest.importorskip("tract")
    assert {"onnxruntime.hypotheses", "onnxruntime.effort (relative)", "reference.hypotheses position"} <= set(errors)
    # the old files keep their format: no hypotheses key
    old = onnx.load(str(ARTIFACTS / "toy2.onnx"))
    assert "torch_effort.hypotheses" not in {p.key for p in old.metadata_props}


def test_refusals_name_the_field(tmp_path, family):
    """A K mismatch between a file's spec and its outputs, a surrogate of another family, a K-hypothesis
    spec read as coefficients only: each refused with the field and both values."""
    pytest.importorskip("onnxruntime")
    import json

    import onnx

    from surrogate.export import export_onnx
    from surrogate.warm_start import OnnxWarmStart

    model = te.models.SpringMasses()
    tr = te.Transcription(model, n_active_modes=2, n_passive_modes=4)
    net = SurrogateNetwork(make_spec(tr, hypotheses=3, predicts_effort=True, hidden=(8,)))
    problems = te.ProblemBatch(model, [0.8, 0.0], [0.27788, 2.2387], [-1.0, 1.5], [1.4205, 1.3124], t1=2.0)
    x = problem_inputs(problems, net.input_names)
    net.set_normalisation(torch.cat([x, x + 0.1]), torch.zeros(2, tr.n_variables))
    net.set_effort_normalisation(torch.tensor([1.0, 2.0]))
    path = export_onnx(net, tmp_path / "k3.onnx").path
    assert OnnxWarmStart(path).predict_hypotheses(x)[0].shape == (1, 3, tr.n_variables)
    proto = onnx.load(str(path))
    for entry in proto.metadata_props:
        if entry.key == "torch_effort.spec":
            spec = json.loads(entry.value)
            spec["hypotheses"] = 2
            entry.value = json.dumps(spec)
    onnx.save(proto, str(tmp_path / "k2.onnx"))
    with pytest.raises(ValueError, match=r"output 'hypotheses' has shape \['batch', 3, 6\], expected \(batch, 2, n\)"):
        OnnxWarmStart(tmp_path / "k2.onnx")
    other = te.Transcription(model, n_active_modes=3, n_passive_modes=4)
    with pytest.raises(
        ValueError, match="surrogate: N_a differs: the surrogate was trained with 2, the transcription has 3"
    ):
        solve_hypotheses(other, problems, TorchWarmStart(net))
    pendulum_tr, distribution = family
    with pytest.raises(ValueError, match="surrogate: model differs"):
        HypothesisStart(TorchWarmStart(net)).search(pendulum_tr, distribution.sample(2, seed=0))


@pytest.mark.slow
@pytest.mark.parametrize("basis", ["appendix_a", "chebyshev"])
@pytest.mark.parametrize("runtime", ["node", "web"])
def test_the_javascript_consumer_runs_a_hypothesis_surrogate(tmp_path, runtime, basis):
    """surrogate/node (animate.mjs, under onnxruntime-node and onnxruntime-web's WebAssembly) runs the
    files of a K-hypothesis surrogate on either basis: the chosen coefficients and its motion equal
    onnxruntime in Python (<= 1e-5), and the layout comes from the sidecar."""
    import json
    import shutil
    import subprocess

    import numpy as np
    import onnxruntime as ort

    from surrogate.export import export_onnx, export_pose_onnx

    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (CI has it: scripts/install.sh installs the npm package)")
    folder = REPO / "surrogate" / "node"
    if not (folder / "node_modules" / f"onnxruntime-{runtime}").is_dir():
        pytest.fail(f"onnxruntime-{runtime} is not installed: run scripts/install.sh (npm install in surrogate/node)")
    tr, distribution, net = hypothesis_monkey(basis)
    coefficients = export_onnx(net, tmp_path / "m.onnx")
    pose = export_pose_onnx(net, tmp_path / "m.pose.onnx")
    problems = distribution.sample(4, seed=11)
    x = problem_inputs(problems, net.input_names, torch.float32)
    times = problems.duration[:, None].float() * torch.linspace(0, 1, 9)[None]
    request = {
        "problems": [{n: float(x[b, j]) for j, n in enumerate(net.input_names)} for b in range(4)],
        "times": times.double().tolist(),
    }
    (tmp_path / "request.json").write_text(json.dumps(request))
    out = subprocess.run(
        [node, str(folder / "animate.mjs"), "--runtime", runtime, str(coefficients.path), str(pose.path)]
        + [str(tmp_path / "request.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    assert result["input_names"] == net.input_names and result["coordinates"] == ["q", "alpha"]
    got = {
        k: np.asarray(result[k]["data"]).reshape(result[k]["dims"]) for k in ("coefficients", "position", "velocity")
    }
    (want_coefficients, *_) = ort.InferenceSession(str(coefficients.path)).run(["coefficients"], {"inputs": x.numpy()})
    position, velocity = ort.InferenceSession(str(pose.path)).run(
        ["position", "velocity"], {"inputs": x.numpy(), "times": times.numpy()}
    )
    for name, want in (("coefficients", want_coefficients), ("position", position), ("velocity", velocity)):
        assert got[name].shape == want.shape, name
        scale = max(1.0, float(np.abs(want).max()))
        assert float(np.abs(got[name] - want).max()) <= 1e-5 * scale, name
