"""The surrogate: data layout, training, the warm-start seam, ONNX/torch warm starts, refusals.

The warm-start tests use the checked-in artefacts (surrogate/artifacts/): the toy-2 surrogate on
held-out draws of its training distribution, and the lazy-monkey hand-stand surrogate on the
checked-in held-out set (surrogate/artifacts/monkey_handstand_heldout/, solved by the dataset
generator from its anchor). Training runs on a tiny dataset generated in tmp_path.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import sys
import types
from pathlib import Path

import pytest
import torch
from problems import toy2_distribution

import torch_effort as te
from surrogate.data import load_dataset
from surrogate.network import SurrogateNetwork, input_names_for, make_spec, problem_inputs
from surrogate.train import TrainOptions, evaluate, options_from_mapping, train
from surrogate.warm_start import OnnxWarmStart, TorchWarmStart, check_compatible
from torch_effort.basis import AppendixA

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "surrogate" / "artifacts"
TOY2 = ARTIFACTS / "toy2"
MONKEY = ARTIFACTS / "monkey_handstand"
MONKEY_HELDOUT = ARTIFACTS / "monkey_handstand_heldout"


def script(name: str):
    """The module of ``scripts/<name>.py`` (the scripts are not a package: imported with scripts/ on
    the path for the time of the import)."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.pop(0)


def transcription_of(spec) -> te.Transcription:
    return te.Transcription.from_record(te.models.from_record(spec["model"]), spec["transcription"])


@pytest.fixture(scope="module")
def toy2_net():
    return SurrogateNetwork.load(TOY2)


@pytest.fixture(scope="module")
def toy2_heldout(toy2_net):
    """Held-out toy-2 problems (a seed the training shards did not use), solved cold."""
    spec = toy2_net.spec
    tr = transcription_of(spec)
    distribution = te.ProblemDistribution.from_dict(tr.model, spec["training"]["dataset"]["distribution"])
    problems = distribution.sample(32, 9001)
    return tr, problems, te.solve(tr, problems)


# ---- layout and data --------------------------------------------------------------------------------
def test_the_library_never_imports_the_surrogate_package():
    """surrogate/ imports torch_effort, never the reverse: no module of torch_effort imports surrogate
    (the search group's hypotheses choice names it only in its config's _target_)."""
    import re

    pattern = re.compile(r"^\s*(from|import)\s+surrogate\b", re.MULTILINE)
    offenders = [
        str(f.relative_to(REPO)) for f in (REPO / "torch_effort").rglob("*.py") if pattern.search(f.read_text())
    ]
    assert offenders == []


def test_input_layout_names_and_problem_inputs():
    names = input_names_for(["q", "alpha"], ["m"])
    assert names == [
        "start.q", "start.alpha", "end.q", "end.alpha", "start_velocity.q", "start_velocity.alpha",
        "end_velocity.q", "end_velocity.alpha", "duration", "parameters.m",
    ]  # fmt: skip
    model = te.models.SpringMasses()
    pb = te.ProblemBatch(
        model, [[1.0, 2.0]], [[3.0, 4.0]], [[5.0, 6.0]], [[7.0, 8.0]], t0=0.5, t1=2.5, parameters={"m": 1.5}
    )
    x = problem_inputs(pb, names, torch.float64)
    assert x.tolist() == [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 2.0, 1.5]]
    with pytest.raises(ValueError, match="'parameters.g' is not an input"):
        problem_inputs(pb, ["parameters.g"])


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """Toy 2 at N_a = 4 (N_p = 40): 2 shards of 24 problems."""
    folder = tmp_path_factory.mktemp("toy2") / "ds"
    distribution = toy2_distribution()
    tr = te.Transcription(distribution.model, 4)
    te.datasets.generate(folder, tr, distribution, 24, 2, seed=0)
    return folder


def test_load_dataset_layout_matches_problem_inputs(tiny_dataset):
    data = load_dataset(tiny_dataset)
    assert len(data) == 48 and data.varying_parameters == ["m", "k"]
    assert data.input_names == input_names_for(["q", "alpha"], ["m", "k"])
    # the inputs are the problems' inputs; the problems rebuilt from the table solve to the stored coefficients
    problems = data.problems(torch.arange(6))
    assert torch.equal(problem_inputs(problems, data.input_names, torch.float64), data.inputs[:6])
    sol = te.solve(data.transcription, problems)
    assert (sol.coefficients - data.coefficients[:6]).abs().max() <= 1e-10
    # another transcription than the dataset's is refused, naming the field
    with pytest.raises(ValueError, match="it differs at N_a: the dataset has 4, transcription has 5"):
        load_dataset(tiny_dataset, transcription=te.Transcription(te.models.SpringMasses(), 5))
    other = te.Transcription(te.models.SpringMasses(), 4, basis=RenamedBasis())
    with pytest.raises(ValueError, match="differs at basis: the dataset has 'appendix_a', transcription has 'renamed"):
        load_dataset(tiny_dataset, transcription=other)


def test_an_anchored_dataset_is_one_generate_call_with_the_heldout_files_format(tmp_path):
    """``generate_anchored`` is ``te.datasets.generate(..., warm_start=AnchorWarmStart(...))``: its
    manifest has the fields of the checked-in anchored dataset, and every row starts from the anchor."""
    from surrogate.data import generate_anchored

    distribution = toy2_distribution()
    tr = te.Transcription(distribution.model, 3)
    anchor = te.solve(tr, distribution.shard(0, 1, seed=5)).coefficients[0]
    manifest = generate_anchored(tmp_path / "a", tr, distribution, 4, 2, 1, anchor, anchor_description="centre")
    heldout = json.loads((MONKEY_HELDOUT / "_manifest.json").read_text())
    assert list(manifest["config"]) == list(heldout["config"]) and list(manifest) == list(heldout)
    assert manifest["config"]["start_strategy"] == "anchor" and manifest["config"]["anchor"]["description"] == "centre"
    data = load_dataset(tmp_path / "a", converged_only=False)
    direct = te.solve(tr, data.problems(torch.arange(4)), initial=anchor.expand(4, -1), throw=False)
    assert torch.equal(data.coefficients[:4], direct.coefficients)
    with pytest.raises(ValueError, match="anchor: expected 33 coefficients, got 2"):
        generate_anchored(tmp_path / "b", tr, distribution, 4, 1, 1, anchor[:2])


# ---- training -----------------------------------------------------------------------------------
def test_train_seeded_early_stopping_figures_and_files(tiny_dataset, tmp_path):
    data = load_dataset(tiny_dataset)
    options = TrainOptions(hidden=(16,), epochs=400, patience=5, lr_patience=3, batch_size=32, progress="never")
    net, report = train(data, options)
    assert report["epochs"] < 400 and report["epochs"] - report["best_epoch"] <= 5  # stopped early
    again, report2 = train(data, options)
    for k, v in net.state_dict().items():  # same seed, same network
        assert torch.equal(v, again.state_dict()[k]), k
    assert report2["validation"] == report["validation"]
    # normalisation: the training rows' mean and std; the ranges: the distribution's declared ones (issue
    # 21: the rows' own min and max left the family's end points out), which hold every row
    train_idx, val_idx = data.split(options.validation_fraction, options.seed)
    assert torch.allclose(net.input_shift.double(), data.inputs[train_idx].mean(0), rtol=1e-6, atol=1e-7)
    dist = toy2_distribution()
    ranges = net.spec["training_ranges"]
    assert ranges["min"][data.input_names.index("duration")] == dist.t1.bounds[0]
    assert ranges["max"][data.input_names.index("parameters.k")] == dist.parameters["k"].bounds[1]
    assert ranges["min"][data.input_names.index("start.q")] == dist.start["q"].bounds[0]
    lo, hi = torch.tensor(ranges["min"], dtype=torch.float64), torch.tensor(ranges["max"], dtype=torch.float64)
    assert bool(((data.inputs >= lo) & (data.inputs <= hi)).all())
    assert bool((lo < data.inputs.amin(0)).all())  # every input here is drawn uniformly: strictly inside
    # the reported figures are those of the validation rows, recomputed here by hand for one of them
    fig = evaluate(net, data, val_idx)
    assert fig.to_dict() == report["validation"]
    i = val_idx[:1]
    with torch.no_grad():
        pred = net(data.inputs[i].float()).double()
    err = float((pred - data.coefficients[i]).norm() / data.coefficients[i].norm())
    pdata = data.transcription.prepare(data.problems(i))
    viol = float(data.transcription.constraints(pdata, pred).abs().max())
    one = evaluate(net, data, i)
    assert one.coefficient_error_max == pytest.approx(err, rel=1e-12)
    assert one.violation_max == pytest.approx(viol, rel=1e-12)
    assert 0 < report["validation"]["coefficient_error_median"] < 1
    # save/load: same outputs, no pickled code
    json_path, pt_path = net.save(tmp_path / "tiny")
    loaded = SurrogateNetwork.load(tmp_path / "tiny")
    with torch.no_grad():
        assert torch.equal(loaded(data.inputs[:5].float()), net(data.inputs[:5].float()))
    state = torch.load(pt_path, weights_only=True)
    assert set(state) == set(net.state_dict())
    assert json.loads(json_path.read_text())["input_names"] == data.input_names


def test_residual_loss_term_lowers_the_violation_of_raw_predictions(tiny_dataset):
    data = load_dataset(tiny_dataset)
    base = dict(hidden=(16,), epochs=60, patience=60, batch_size=32, progress="never")
    _, plain = train(data, TrainOptions(**base))
    _, physics = train(data, TrainOptions(**base, residual_weight=1e3))
    assert physics["validation"]["violation_median"] < plain["validation"]["violation_median"]


def test_multiplier_head_round_trip_and_warm_start(tiny_dataset, tmp_path):
    data = load_dataset(tiny_dataset)
    tr = data.transcription
    options = TrainOptions(hidden=(16,), epochs=20, batch_size=32, predicts_multipliers=True, progress="never")
    net, _ = train(data, options)
    coefficients, multipliers = net.predict(data.inputs[:3].float())
    assert coefficients.shape == (3, tr.n_variables) and multipliers.shape == (3, tr.n_constraints)
    net.save(tmp_path / "m")
    loaded = SurrogateNetwork.load(tmp_path / "m")
    with torch.no_grad():
        assert torch.equal(loaded.predict(data.inputs[:3].float())[1], multipliers.detach())
    problems = data.problems(torch.arange(8))
    warm_start = TorchWarmStart(loaded)
    proposal = warm_start(tr, problems)
    assert proposal.multipliers is not None and bool(proposal.used.all())
    warm, cold = te.solve(tr, problems, warm_start=warm_start), te.solve(tr, problems)
    assert float(((warm.effort - cold.effort).abs() / cold.effort).max()) <= 1e-9


def test_labels_solver_is_the_solver_the_labels_were_made_with(tmp_path):
    """Training keeps the dataset's whole solver record (a nested method option too); both warm starts
    rebuild that solver (the ONNX file from its metadata), and its solve of a problem is the problem's
    label; a spec without the record (the checked-in monkey's records max_iterations alone) is
    refused, naming the field."""
    from surrogate.export import export_onnx

    distribution = toy2_distribution()
    tr = te.Transcription(distribution.model, 4)
    base = te.Solver(max_iterations=40, max_dense_residual=0.5)
    solver = dataclasses.replace(base, method=dataclasses.replace(base.method, initial_penalty=3.0))
    te.datasets.generate(tmp_path / "ds", tr, distribution, 12, 2, seed=5, solver=solver)
    data = load_dataset(tmp_path / "ds")
    net, _ = train(data, TrainOptions(hidden=(8,), epochs=2, batch_size=8, progress="never"))
    warm = TorchWarmStart(net)
    assert warm.labels_solver() == solver and warm.labels_solver() != base
    export_onnx(net, tmp_path / "s.onnx")
    assert OnnxWarmStart(tmp_path / "s.onnx").labels_solver() == solver
    again = te.solve(data.transcription, data.problems(torch.arange(4)), solver=warm.labels_solver())
    assert (again.coefficients - data.coefficients[:4]).abs().max() <= 1e-12
    with pytest.raises(ValueError, match=r"dataset.solver: absent: .* \(it records max_iterations=200 only\); pass"):
        OnnxWarmStart(ARTIFACTS / "monkey_posture.onnx").labels_solver()
    warm.spec = {**net.spec, "training": None}
    with pytest.raises(ValueError, match=r"dataset.solver: absent: this surrogate does not record .* labels; pass"):
        warm.labels_solver()


def test_train_max_effort_leaves_out_the_rows_above_it(tiny_dataset):
    data = load_dataset(tiny_dataset)
    bound = float(data.effort.median())
    kept = int((data.effort <= bound).sum())
    options = TrainOptions(
        hidden=(8,), epochs=3, batch_size=32, progress="never", predicts_effort=True, max_effort=bound
    )
    net, report = train(data, options)
    assert net.spec["training"]["dataset"]["rows"] == kept
    assert net.spec["training"]["dataset"]["rows_left_out"] == len(data) - kept > 0
    assert report["rows"]["training"] + report["rows"]["validation"] == kept
    assert net.spec["effort_range"]["max"] <= bound  # the value head's range: kept rows only
    same, _ = train(data.rows(data.effort <= bound), dataclasses.replace(options, max_effort=None))
    for k, v in net.state_dict().items():  # the same as training on the kept rows alone
        assert torch.equal(v, same.state_dict()[k]), k
    with pytest.raises(ValueError, match="max_effort: expected a number > 0 or None, got -1"):
        TrainOptions(max_effort=-1)


def test_train_max_dense_residual_leaves_out_labels_that_break_newton_between_the_nodes(tiny_dataset):
    """Three labels moved by 1e-2 in a passive coefficient no longer obey Newton (dense |A_p| above 1,
    the others below 1e-2 at N_a = 4): the bound leaves out exactly those, the effort bound none of them."""
    data = load_dataset(tiny_dataset)
    moved = data.coefficients.clone()
    moved[[3, 17, 40], data.transcription.n_passive_modes // 2] += 1e-2
    data = dataclasses.replace(data, coefficients=moved)
    dense = data.dense_residual()
    assert dense.shape == (48,) and float(dense[[3, 17, 40]].min()) > 1.0
    others = torch.ones(48, dtype=torch.bool)
    others[[3, 17, 40]] = False
    assert float(dense[others].max()) < 0.1
    keep, counts = data.label_mask(max_effort=float(data.effort.max()), max_dense_residual=1.0)
    assert counts == {"above_max_effort": 0, "above_max_dense_residual": 3, "left_out": 3}
    assert torch.equal(keep, others)
    options = TrainOptions(hidden=(8,), epochs=3, batch_size=32, progress="never", max_dense_residual=1.0)
    net, report = train(data, options)
    dataset = net.spec["training"]["dataset"]
    assert dataset["rows"] == 45 and dataset["rows_left_out"] == 3 and dataset["rows_above_max_dense_residual"] == 3
    same, _ = train(data.rows(others), dataclasses.replace(options, max_dense_residual=None))
    for k, v in net.state_dict().items():  # the same as training on the kept rows alone
        assert torch.equal(v, same.state_dict()[k]), k
    with pytest.raises(ValueError, match="max_dense_residual: expected a number > 0 or None, got 0"):
        TrainOptions(max_dense_residual=0)


@pytest.mark.slow
def test_label_quality_card_has_the_labels_physics(tiny_dataset, tmp_path):
    """scripts/label_quality.py on a toy-2 dataset: the stronger search finds no lower minimum (one
    minimum per problem), and the card gives every converged label's dense |A_p| (none above 1)."""
    label_quality = script("label_quality")
    out = tmp_path / "card.json"
    argv = [str(tiny_dataset), "--sample", "2", "--start", "1.8", "--step", "0.1", "--output", str(out)]
    assert label_quality.main(argv) == 0
    card = json.loads(out.read_text())
    assert card["sample"] == 2 and card["strong_lower"] == 0 and card["equal"] == 2
    physics = card["physics"]
    assert physics["converged_labels"] == 48 and physics["labels_above"] == 0 and physics["max_dense_residual"] == 1.0
    assert 1e-4 < physics["quantiles"]["0.5"] <= physics["quantiles"]["1.0"] < 0.1
    assert all(0 < p["strong_dense_residual"] < 0.1 for p in card["problems"])


@pytest.mark.slow
def test_family_benchmark_on_the_wide_toy2_surrogate(tmp_path):
    """scripts/family_benchmark.py end to end on 3 held-out wide toy-2 problems (one minimum each, as
    the label-quality card found on 64): the hypothesis start, the plain warm start and the hypothesis
    start with a round of hopping all reach the reference, equal the cold solve, and no converged
    solve breaks Newton between the nodes."""
    family_benchmark = script("family_benchmark")
    hypothesis_budget = script("hypothesis_budget")
    out = tmp_path / "bench.json"
    stem = str(Path(__file__).resolve().parent.parent / "surrogate" / "artifacts" / "toy2_wide")
    # a few labels of the family for --labels (the nearest-label start)
    spec = SurrogateNetwork.load(stem).spec
    model = te.models.from_record(spec["model"])
    distribution = te.ProblemDistribution.from_dict(model, spec["training"]["dataset"]["distribution"])
    labels = tmp_path / "labels"
    te.datasets.generate(labels, te.Transcription.from_record(model, spec["transcription"]), distribution, 6, 1, 5)
    argv = [stem, "--problems", "3", "--start", "1", "--step", "1.5", "--reference-k", "1"]
    argv += ["--warm-hops", "1", "--warm-hop-k", "1", "--labels", str(labels), "--label-m", "2", "--json", str(out)]
    cache = tmp_path / "reference.pt"
    argv += [
        "--flip",
        "alpha",
        "--flip-hypotheses",
        "1",
        "--flip-max-iterations",
        "50",
        "--reference-cache",
        str(cache),
        "--reference-hypothesis-hops",
        "1",
        "--reference-hop-k",
        "2",
    ]
    assert family_benchmark.main(argv) == 0
    record = json.loads(out.read_text())
    assert record["cold"]["converged_fraction"] == 1.0
    # the reference also searched from the hypotheses (K = 1, its flipped one and the zero start, then
    # 2 perturbations a problem): one minimum each, so it lowers none
    through = record["reference"]["hypothesis_search"]
    assert through["starts"] == 3 * 3 + 3 * 2 and through["lowers"] == 0 and through["converged_fraction"] == 1.0
    assert "lowered by BasinHopping(rounds=1, k=2, first=HypothesisStart(toy2_wide" in record["reference"]["search"]
    assert record["reference"]["converged_above_max_dense_residual"] == 0
    (entry,) = record["surrogates"]
    assert entry["reaches_reference_fraction"] == 1.0 and entry["same_as_cold_fraction"] == 1.0
    assert entry["misses"] == {"count": 0}  # nothing converged above the reference
    assert entry["worse_than_cold"] == 0 and entry["converged_above_max_dense_residual"] == 0
    assert entry["plain_warm_start"]["reaches_reference_fraction"] == 1.0
    hop = entry["with_hopping"]
    assert hop["reaches_reference_fraction"] == 1.0 and hop["worse_than_cold"] == 0
    assert hop["converged_fraction"] == 1.0 and hop["converged_above_max_dense_residual"] == 0
    assert 0 < entry["raw_best_hypothesis"]["angle_error_median"] < 1.0
    for name in ("with_flip", "with_flip_and_hopping"):  # the flipped hypothesis beside the one of K = 1
        flipped = entry[name]
        assert "hypotheses=1" in flipped["search"] and "max_iterations=50" in flipped["search"]
        assert flipped["reaches_reference_fraction"] == 1.0
        assert flipped["worse_than_cold"] == 0 and flipped["converged_above_max_dense_residual"] == 0
    assert 0 <= entry["with_flip"]["kept_flipped"] <= 3
    with pytest.raises(SystemExit):  # --flip-hypotheses without --flip
        family_benchmark.parse_args([stem, "--start", "1", "--step", "1", "--flip-hypotheses", "1"])
    near = record["nearest_labels"]
    assert (
        near["reaches_reference_fraction"] == 1.0 and near["worse_than_cold"] == 0 and near["lowers_the_reference"] == 0
    )
    assert entry["with_labels"]["reaches_reference_fraction"] == 1.0 and entry["with_labels"]["worse_than_cold"] == 0
    assert near["starts_per_problem"] == 3  # zero and two labels
    # scripts/hypothesis_budget.py on the same problems and the reference cache just written
    budget = tmp_path / "budget.json"
    argv = [stem, "--problems", "3", "--seed", "424242", "--reference-cache", str(cache), "--flip", "alpha"]
    assert hypothesis_budget.main(argv + ["--hop-k", "1", "--caps", "1", "1000", "--json", str(budget)]) == 0
    spent = json.loads(budget.read_text())
    assert spent["hypotheses_per_problem"] == 2 and spent["hypothesis_elements"] == 6
    assert spent["reach"] == {"zero_start": 3, "hypothesis_start": 3, "then_hopping": 3}  # one minimum each
    assert spent["caps"][0]["reach_hypothesis_start"] == 3  # the zero starts are never capped
    assert spent["caps"][1]["iterations"] == sum(spent["iterations"].values())
    # the misses' excess on known efforts: 10% and 0.5% above, one reached, one not converged
    missed = torch.tensor([True, True, False, False])
    effort = torch.tensor([1.1, 2.01, 3.0, math.inf], dtype=torch.float64)
    got = family_benchmark.misses(missed, effort, torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64))
    assert got["count"] == 2 and got["within_1_percent"] == 1
    assert got["excess_max"] == pytest.approx(0.1) and got["excess_median"] == pytest.approx(0.005)


def _held_out_record(seed: int, reference, cold, warm, composed, walls=(100.0, 10.0, 5.0, 8.0)) -> dict:
    """A record as scripts/family_benchmark.py writes it, of known per-problem efforts (``None``: not
    converged) and walls (reference, cold, hypotheses, composition); iterations 10, 20, ... a problem."""

    def entry(efforts, wall, search=None):
        reached = [e is not None and f is not None and e <= f * (1 + 1e-6) for e, f in zip(efforts, reference)]
        record = {"effort": efforts, "iterations": [10 * (i + 1) for i in range(len(efforts))], "reached": reached}
        return {"wall_s": wall, "per_problem": record, **({"search": search} if search else {})}

    hypotheses = entry(warm, walls[2])
    raw = {
        "angle_error_per_problem": [0.5 * (i + 1) for i in range(len(warm))],
        "violation_per_problem": [1.0] * len(warm),
    }
    surrogate = {
        "stem": "net",
        "warm": {"wall_s": walls[2]},
        "per_problem": hypotheses["per_problem"],
        "with_flip_and_hopping": entry(composed, walls[3], "BasinHopping(...)"),
        "raw_best_hypothesis": raw,
        "raw_best_hypothesis_vs_its_own_solve": raw,
        "onnx_batch1": {"median_us": 20.0},
    }
    return {
        "seed": seed,
        "model": "LazyMonkey",
        "problems": len(reference),
        "max_iterations": 200,
        "solver_max_dense_residual": 1.0,
        "max_dense_residual": 1.0,
        "load_average_start": [1.0, 1.0, 1.0],
        "reference": {"search": "strong", "starts": 50, "wall_s": walls[0]},
        "cold": {"wall_s": walls[1]},
        "per_problem": {"reference": {"effort": reference}, "cold": {"effort": cold}},
        "surrogates": [surrogate],
    }


def test_fallback_study_adds_the_fallbacks_converged_results_to_a_set():
    """scripts/fallback_study.py: the composition's result where it converged, the fallback's where
    that converged (reaching the reference or not), the composition's failure where neither did; the
    wall is both; the set's own record is not changed; the pooled entry counts it."""
    fallback_study = script("fallback_study")
    a = _held_out_record(
        1, [1.0, 2.0, 3.0, None], [1.0, None, 3.0, None], [1.0, 2.2, 3.0, 4.0], [0.9, None, None, None]
    )
    found = types.SimpleNamespace(
        converged=torch.tensor([True, True, False]),
        effort=torch.tensor([2.0, 3.3, math.nan], dtype=torch.float64),
        iterations=torch.tensor([7, 9, 200]),
        status=torch.tensor([0, 0, 1]),
    )
    got = fallback_study.with_fallback(a, "with_flip_and_hopping", found, [1, 2, 3], 2.0, "MultiStart(k=8)")
    entry = got["surrogates"][0]["with_fallback"]
    assert entry["per_problem"]["effort"] == [0.9, 2.0, 3.3, None]
    assert entry["per_problem"]["reached"] == [True, True, False, False]  # 3.3 is 10% above the reference
    assert entry["per_problem"]["iterations"] == [10, 7, 9, 40]
    assert entry["wall_s"] == 10.0 and entry["fallback_converged"] == 2 and entry["fallback_problems"] == 3
    assert entry["search"] == "Fallback(BasinHopping(...), MultiStart(k=8))"
    assert "with_fallback" not in a["surrogates"][0] and a["surrogates"][0]["with_flip_and_hopping"]["per_problem"][
        "effort"
    ] == [0.9, None, None, None]
    pooled = script("held_out").pool({1: got})["surrogates"][0]
    assert pooled["with_fallback"]["converged"] == 3 and pooled["with_flip_and_hopping"]["converged"] == 1
    assert pooled["with_fallback"]["reaches_reference"] == 2
    assert pooled["with_fallback"]["wall_ratio_reference_over_warm"] == pytest.approx(100 / 10)


def test_held_out_pools_sets_by_their_per_problem_records():
    """scripts/held_out.py pool on two sets of known efforts: the counts, medians, misses and walls of
    the four problems together; sets measured otherwise, or without per-problem records, are refused."""
    held_out = script("held_out")
    a = _held_out_record(1, [1.0, 2.0], [1.0, None], [1.0, 2.2], [0.9, 2.0])
    b = _held_out_record(2, [3.0, 4.0], [3.5, 4.0], [3.0, None], [3.0, 4.4], walls=(300.0, 30.0, 15.0, 32.0))
    pooled = held_out.pool({1: a, 2: b})
    assert pooled["problems"] == 4 and pooled["sets"] == [1, 2]
    assert pooled["reference"] == {"search": "strong", "converged": 4, "starts": 100, "wall_s": 400.0}
    assert pooled["cold"] == {"converged": 3, "wall_s": 40.0}
    (s,) = pooled["surrogates"]
    warm, composed = s["warm"], s["with_flip_and_hopping"]
    # hypotheses: 1.0 and 3.0 reach, 2.2 is 10% above, the fourth did not converge (its cold solve did)
    assert warm["reaches_reference"] == 2 and warm["converged"] == 3 and warm["worse_than_cold"] == 1
    assert warm["reaches_reference_per_set"] == [1, 1]
    assert warm["misses"] == {
        "count": 2,
        "converged": 1,
        "excess_median": pytest.approx(0.1),
        "excess_max": pytest.approx(0.1),
    }
    assert warm["iterations_median"] == 15.0 and warm["iterations_max"] == 20
    assert warm["wall_ratio_reference_over_warm"] == pytest.approx(400 / 20)
    assert warm["wall_ratio_reference_over_warm_per_set"] == {"min": 20.0, "max": 20.0}
    # the composition: 0.9 is lower than the reference, 4.4 is 10% above it and above its cold solve
    assert composed["reaches_reference"] == 3 and composed["strictly_lower_than_reference"] == 1
    assert composed["worse_than_cold"] == 1 and composed["search"] == "BasinHopping(...)"
    assert composed["wall_ratio_reference_over_warm"] == pytest.approx(400 / 40)
    assert composed["wall_ratio_reference_over_warm_per_set"] == {"min": pytest.approx(300 / 32), "max": 12.5}
    assert composed["wall_ratio_cold_over_warm"] == pytest.approx(1.0)
    assert s["raw_best_hypothesis"]["angle_error"]["median"] == pytest.approx(0.75)
    assert "3 of 4 (75.0%; sets 1-2)" in held_out.table(pooled)
    other = _held_out_record(3, [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0])
    other["reference"]["search"] = "weak"
    with pytest.raises(ValueError, match="the reference search is 'weak', other sets have 'strong'"):
        held_out.pool({1: a, 3: other})
    del other["per_problem"]
    with pytest.raises(ValueError, match="set 3: no per-problem record"):
        held_out.pool({3: other})
    with pytest.raises(ValueError, match="set 2: its record is of seed 1"):
        held_out.pool({2: a})
    # another network at the same path: its validation figures, or its files' sha256, differ
    retrained = _held_out_record(3, [1.0, 1.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0])
    retrained["surrogates"][0]["validation"] = {"rows": 10}
    with pytest.raises(ValueError, match="set 3: the surrogates' validation figures and training rows"):
        held_out.pool({1: a, 3: retrained})
    a["surrogates"][0]["sha256"] = {"onnx": "1", "pt": "2"}
    assert held_out.pool({1: a, 2: b})["problems"] == 4  # a set without the sha256 pools by the rest
    b["surrogates"][0]["sha256"] = {"onnx": "1", "pt": "3"}
    with pytest.raises(ValueError, match="set 2: the surrogates' sha256 is"):
        held_out.pool({1: a, 2: b})


@pytest.mark.slow
def test_held_out_runs_sets_resumes_and_pools_them(tmp_path):
    """scripts/held_out.py run on two sets of two wide toy-2 problems (one minimum each): one record a
    set with per-problem figures; a second run skips both; other arguments into the folder and the
    script's own per-set arguments are refused; pooled, the four problems reach the reference."""
    held_out = script("held_out")
    stem = str(Path(__file__).resolve().parent.parent / "surrogate" / "artifacts" / "toy2_wide")
    folder = tmp_path / "toy2"
    args = [stem, "--problems", "2", "--start", "1", "--step", "1.5", "--reference-k", "1"]
    args += ["--flip", "alpha", "--warm-hops", "1", "--warm-hop-k", "1", "--only-composition"]
    assert held_out.run(folder, [11, 12], args, tmp_path / "cache") == 2
    assert sorted(p.name for p in folder.iterdir()) == ["11.json", "12.json", "settings.json"]
    record = json.loads((folder / "11.json").read_text())
    (entry,) = record["surrogates"]
    assert "with_flip" not in entry and "with_hopping" not in entry  # --only-composition
    assert entry["with_flip_and_hopping"]["per_problem"]["reached"] == [True, True]
    assert len(entry["raw_best_hypothesis"]["angle_error_per_problem"]) == 2
    assert (tmp_path / "cache" / "toy2" / "11.pt").is_file()
    assert held_out.run(folder, [12, 11], args, tmp_path / "cache") == 0  # both sets have records
    with pytest.raises(SystemExit, match="holds sets measured with"):
        held_out.run(folder, [13], [*args[:-1]], tmp_path / "cache")
    with pytest.raises(SystemExit, match="--seed is set per set by this script"):
        held_out.run(folder, [13], [*args, "--seed", "3"], tmp_path / "cache")
    # the folder keeps the sha256 of the files its sets were measured with; other files are refused
    settings = json.loads((folder / "settings.json").read_text())
    assert settings["files_sha256"] == held_out.surrogate_files(args)
    assert set(settings["files_sha256"][stem]) == {"onnx", "pt"}
    changed = {**settings, "files_sha256": {stem: {**settings["files_sha256"][stem], "pt": "0" * 64}}}
    (folder / "settings.json").write_text(json.dumps(changed))
    with pytest.raises(SystemExit, match=r"toy2_wide\.pt changed since"):
        held_out.run(folder, [13], args, tmp_path / "cache")
    (folder / "settings.json").write_text(json.dumps({"benchmark_args": args}))  # begun before the files were kept
    assert held_out.run(folder, [11, 12], args, tmp_path / "cache") == 0
    assert json.loads((folder / "settings.json").read_text()) == settings
    assert record["surrogates"][0]["sha256"] == settings["files_sha256"][stem]
    out = tmp_path / "pooled.json"
    assert held_out.main(["pool", str(folder), "--json", str(out)]) == 0
    pooled = json.loads(out.read_text())
    assert pooled["problems"] == 4 and pooled["benchmark_args"] == args
    assert pooled["files_sha256"] == settings["files_sha256"]
    (s,) = pooled["surrogates"]
    assert s["warm"]["reaches_reference"] == 4 and s["with_flip_and_hopping"]["reaches_reference"] == 4
    assert s["warm"]["worse_than_cold"] == 0 and s["warm"]["converged"] == 4
    with pytest.raises(SystemExit):  # --only-composition needs --flip and --warm-hops
        script("family_benchmark").parse_args([stem, "--start", "1", "--step", "1", "--only-composition"])


def test_hypothesis_pruning_replays_rules_on_the_recorded_traces(tmp_path):
    """scripts/hypothesis_pruning.py on 4 wide toy-2 problems (one minimum each, every zero start
    converges): a rule that can never fire stops nothing; one that fires on any hypothesis of a
    problem with a converged zero start stops them all at the first pass, saves every hypothesis
    iteration and changes no kept effort (the zero starts reach the same minimum)."""
    hypothesis_pruning = script("hypothesis_pruning")
    stem = str(Path(__file__).resolve().parent.parent / "surrogate" / "artifacts" / "toy2_wide")
    out = tmp_path / "pruning.json"
    argv = [stem, "--problems", "4", "--seed", "424242", "--flip", "alpha", "--max-dense-residual", "1.0"]
    argv += ["--violations", "1e300", "--margins", "1e300", "-1", "--after", "0", "--json", str(out)]
    assert hypothesis_pruning.main(argv) == 0
    record = json.loads(out.read_text())
    assert record["hypothesis_rows"] == 8 and record["solver_max_dense_residual"] == 1.0
    never, always = record["rules"]
    assert never["margin"] == 1e300 and never["stopped"] == 0 and never["saved_iterations"] == 0
    assert never["problems_changed"] == 0
    assert always["stopped"] == 8 and always["saved_iterations"] == record["iterations"]["hypotheses"] > 0
    assert always["problems_changed"] == 0 and always["saved_share_of_hypotheses"] == 1.0


def test_surrogate_labels_generates_both_searches_on_the_same_shards(tmp_path):
    """scripts/surrogate_labels.py on 4 wide toy-2 problems: the label search is rebuilt from the
    surrogate's dataset record, both folders hold the same samples, and (one minimum each) every
    problem has the same effort from both; a second run resumes both folders, solving nothing."""
    surrogate_labels = script("surrogate_labels")
    stem = str(Path(__file__).resolve().parent.parent / "surrogate" / "artifacts" / "toy2_wide")
    out = tmp_path / "record.json"
    argv = [
        stem,
        "--shards",
        "1",
        "--shard-size",
        "4",
        "--seed",
        "3",
        "--out",
        str(tmp_path / "ds"),
        "--json",
        str(out),
    ]
    assert surrogate_labels.main(argv) == 0
    record = json.loads(out.read_text())
    spec = SurrogateNetwork.load(stem).spec
    assert record["searches"]["labels"]["search"] == spec["training"]["dataset"]["search"]
    hop = record["searches"]["hypotheses"]["search"]
    assert hop["kind"] == "basin_hopping" and hop["first"]["kind"] == "hypotheses"
    assert hop["first"]["surrogate"]["kind"] == "onnx_surrogate"
    assert record["comparison"]["converged"] == {"labels": 4, "hypotheses": 4} and record["comparison"]["same"] == 4
    before = {f.name: f.read_bytes() for f in (tmp_path / "ds").rglob("*.parquet")}
    assert surrogate_labels.main(argv) == 0
    assert {f.name: f.read_bytes() for f in (tmp_path / "ds").rglob("*.parquet")} == before


@pytest.mark.slow
def test_family_benchmark_with_the_dense_bound_in_the_solver(tmp_path):
    """--dense-bound-in-solver: every solve runs with Solver(max_dense_residual=...). Converged wide
    toy-2 solves have max |A_p| of 1e-4 to 0.1 between the nodes (the label-quality card above), so a
    bound of 1e-6 makes every one UNRESOLVED: nothing converges, and nothing is counted above it."""
    family_benchmark = script("family_benchmark")
    stem = str(Path(__file__).resolve().parent.parent / "surrogate" / "artifacts" / "toy2_wide")
    out = tmp_path / "bench.json"
    argv = [stem, "--problems", "1", "--start", "1", "--step", "1.5", "--reference-k", "1", "--json", str(out)]
    assert family_benchmark.main(argv + ["--max-dense-residual", "1e-6", "--dense-bound-in-solver"]) == 0
    record = json.loads(out.read_text())
    assert record["solver_max_dense_residual"] == 1e-6
    assert record["cold"]["converged_fraction"] == 0.0 and record["reference"]["converged_fraction"] == 0.0
    (entry,) = record["surrogates"]
    assert entry["warm"]["converged_fraction"] == 0.0 and entry["converged_above_max_dense_residual"] == 0
    raw = entry["raw_best_hypothesis"]  # no exact motion to compare with, but the nodes' max |A_p|
    assert raw["rows"] == 0 and raw["angle_error_median"] is None and raw["violation_median"] > 0
    # without the flag the same bound only counts: the cold solve converges and is counted above it
    assert family_benchmark.main(argv + ["--max-dense-residual", "1e-6"]) == 0
    record = json.loads(out.read_text())
    assert record["solver_max_dense_residual"] is None
    assert record["cold"]["converged_fraction"] == 1.0 and record["cold"]["converged_above_max_dense_residual"] == 1


def test_output_scale_power_blends_each_modes_scale_with_a_common_one(tiny_dataset):
    """``s_i^p r^(1-p)``: columns of standard deviation 1 and 4 (r = sqrt(8.5)) and a constant one (1)."""
    data = load_dataset(tiny_dataset)
    net = SurrogateNetwork(make_spec(data.transcription, data.varying_parameters, hidden=(4,)))
    n = net.n_variables
    base = torch.tensor([-1.0, 1.0]).repeat(4)[:, None]  # 8 rows, mean 0, standard deviation 1
    coefficients = torch.zeros(8, n)
    coefficients[:, 0], coefficients[:, 1] = base[:, 0], 4 * base[:, 0] + 3
    inputs = torch.randn(8, net.n_inputs, generator=torch.Generator().manual_seed(0))
    std = torch.ones(n, dtype=torch.float64)
    std[1] = 4.0
    r = float(std.square().mean().sqrt())
    for p in (1.0, 0.5, 0.0):
        net.set_normalisation(inputs, coefficients, output_scale_power=p)
        torch.testing.assert_close(net.output_scale.double(), std**p * r ** (1 - p), rtol=1e-6, atol=0)
        torch.testing.assert_close(net.output_shift[:2], torch.tensor([0.0, 3.0]))
    assert abs(r - (1 + 15 / n) ** 0.5) < 1e-12
    with pytest.raises(ValueError, match=r"output_scale_power: expected a number in \[0, 1\], got 1.5"):
        net.set_normalisation(inputs, coefficients, output_scale_power=1.5)
    with pytest.raises(ValueError, match=r"output_scale_power: expected a number in \[0, 1\], got -0.1"):
        TrainOptions(output_scale_power=-0.1)
    options = TrainOptions(hidden=(8,), epochs=2, batch_size=32, progress="never", output_scale_power=0.0)
    trained, _ = train(data, options)
    scale = trained.output_scale
    assert bool((scale == scale[0]).all()) and trained.spec["training"]["options"]["output_scale_power"] == 0.0


class _PushedSprings(te.models.SpringMasses):
    """Toy 2 with a constant force on the passive mass: not symmetric under negating the coordinates."""

    def potential_energy(self, Q, p):
        return super().potential_energy(Q, p) + 0.5 * Q[0]


def test_mirrored_labels_are_exact_solutions_and_an_asymmetric_model_is_refused(tiny_dataset, tmp_path):
    data = load_dataset(tiny_dataset)
    mirror = data.rows(torch.arange(6)).mirrored()
    # toy 2 (U = k (q - alpha)^2 / 2) is even in the coordinates: the negated coefficients solve the
    # negated problems, to the solver's tolerance, with the same efforts
    tr = data.transcription
    problems = mirror.problems()
    assert torch.equal(problems.start_position, -data.problems(torch.arange(6)).start_position)
    assert torch.equal(problem_inputs(problems, data.input_names, torch.float64), mirror.inputs)
    sol = te.solve(tr, problems)
    assert (sol.coefficients - mirror.coefficients).abs().max() <= 1e-9
    torch.testing.assert_close(sol.effort, data.effort[:6], rtol=1e-10, atol=0)
    joined = data.rows(torch.arange(6)).joined(mirror)
    assert len(joined) == 12 and torch.equal(joined.coefficients[6:], -data.coefficients[:6])
    # training with mirror: the mirrored rows join the training rows only
    options = TrainOptions(hidden=(8,), epochs=2, batch_size=32, progress="never", mirror=True)
    net, report = train(data, options)
    assert report["rows"] == {"training": 41, "validation": 7, "mirrored": 41}
    assert net.spec["training"]["dataset"]["rows_mirrored"] == 41
    # a model with a constant force on q is refused, naming the row and both violations
    pushed = te.Transcription(_PushedSprings(), 4)
    folder = tmp_path / "pushed"
    te.datasets.generate(folder, pushed, toy2_distribution(_PushedSprings()), 4, 1, seed=0)
    other = load_dataset(folder, transcription=pushed)
    with pytest.raises(
        ValueError,
        match=r"mirror: _PushedSprings is not symmetric under negating its coordinates: "
        r"the mirrored label of row 0 \(sample 0\) has max\|C\| = [0-9.e+-]+, the label",
    ):
        other.mirrored()
    assert len(other.mirrored(check=False)) == 4
    with pytest.raises(ValueError, match="mirror: expected true or false, got 1"):
        TrainOptions(mirror=1)


def test_train_options_bad_input():
    with pytest.raises(ValueError, match=r"training: unknown options \['epoch'\]"):
        options_from_mapping({"epoch": 3})
    with pytest.raises(ValueError, match="patience: expected an integer >= 1, got 0"):
        TrainOptions(patience=0)
    with pytest.raises(ValueError, match="progress"):
        TrainOptions(progress="sometimes")


def test_train_config_composes_and_runs(tiny_dataset, tmp_path):
    """The Hydra job of ``python -m surrogate.train``, composed in-process (a subprocess costs its imports)."""
    from hydra import compose, initialize_config_dir

    from surrogate.train import run_config
    from torch_effort.cli import CONFIG_PATH

    out = tmp_path / "cli" / "toy"
    overrides = ["surrogate=toy2", f"data={tiny_dataset}", f"output={out}", "training.epochs=3"]
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        cfg = compose("surrogate_train", overrides=[*overrides, "training.hidden=[8]", "onnx=false"])
        monkey = compose("surrogate_train", overrides=["surrogate=monkey_handstand"])
        typo = compose("surrogate_train", overrides=[*overrides, "+training.epoch=3"])
    assert monkey.output == "surrogate/artifacts/monkey_handstand" and monkey.training.hidden == [64, 64]
    report = run_config(cfg)
    assert report["epochs"] == 3
    record = json.loads((out.parent / "toy.train.json").read_text())
    assert record["epochs"] == 3 and record["config"]["training"]["hidden"] == [8]
    net = SurrogateNetwork.load(out)
    assert net.spec["hidden"] == [8] and net.spec["validation"] == report["validation"]
    with pytest.raises(ValueError, match=r"training: unknown options \['epoch'\]"):
        run_config(typo)


def test_every_surrogate_config_gives_valid_training_options():
    """Each ``configs/surrogate/*.yaml`` training block builds its :class:`TrainOptions` (no unknown or
    bad option), and the families' choices are the documented ones."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torch_effort.cli import CONFIG_PATH

    names = sorted(p.stem for p in (Path(CONFIG_PATH) / "surrogate").glob("*.yaml"))
    assert {"toy2", "monkey_handstand", "toy2_wide", "monkey_posture", "gymnast"} <= set(names)
    options = {}
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        for name in names:
            cfg = compose("surrogate_train", overrides=[f"surrogate={name}"])
            options[name] = options_from_mapping(OmegaConf.to_container(cfg.training, resolve=True))
    monkey, gymnast = options["monkey_posture"], options["gymnast"]
    assert monkey.mirror and monkey.output_scale_power == 0.5 and gymnast.output_scale_power == 0.5
    assert not gymnast.mirror and options["toy2"].output_scale_power == 1.0


# ---- the warm-start seam ------------------------------------------------------------------------
@pytest.mark.slow
def test_seam_used_elements_start_warm_the_others_exactly_cold(toy2_heldout):
    tr, problems, cold = toy2_heldout
    used = torch.arange(problems.batch_size) % 3 == 0

    def half(transcription, batch):
        return te.WarmStart(cold.coefficients, None, used, ["" if u else "not this one" for u in used.tolist()])

    sol = te.solve(tr, problems, warm_start=half)
    assert torch.equal(sol.warm_started, used)
    assert sol.warm_start_notes[1] == "not this one" and sol.warm_start_notes[0] == ""
    # cold elements are solved as in a cold solve (to rounding: a batch's composition changes the
    # order of some sums); warm ones start at the solution
    assert float((sol.coefficients[~used] - cold.coefficients[~used]).abs().max()) <= 1e-12
    assert torch.equal(sol.iterations[~used], cold.iterations[~used])
    assert bool((sol.iterations[used] == 0).all())
    # indexing keeps the fields
    part = sol[torch.tensor([0, 1])]
    assert part.warm_started.tolist() == [True, False] and part.warm_start_notes == ["", "not this one"]
    assert cold.warm_started is not None and not bool(cold.warm_started.any()) and cold.warm_start_notes is None


def test_seam_bad_input(toy2_heldout):
    tr, problems, cold = toy2_heldout
    B = problems.batch_size
    ok = te.SolutionWarmStart(cold)
    with pytest.raises(ValueError, match="warm_start: expected either warm_start or initial/multipliers"):
        te.solve(tr, problems, initial=cold.coefficients, warm_start=ok)
    with pytest.raises(ValueError, match="warm_start: expected a callable"):
        te.solve(tr, problems, warm_start=3)
    with pytest.raises(ValueError, match="warm_start: expected it to return a WarmStart"):
        te.solve(tr, problems, warm_start=lambda t, p: cold.coefficients)
    short = te.WarmStart(cold.coefficients[:, :5], None, torch.ones(B, dtype=torch.bool), [""] * B)
    with pytest.raises(ValueError, match=rf"warm_start.initial: expected shape \({B}, {tr.n_variables}\)"):
        te.solve(tr, problems, warm_start=lambda t, p: short)
    nan = cold.coefficients.clone()
    nan[2, 0] = float("nan")
    bad = te.WarmStart(nan, None, torch.ones(B, dtype=torch.bool), [""] * B)
    with pytest.raises(ValueError, match=r"warm_start.initial: expected finite values on used rows; rows \[2\]"):
        te.solve(tr, problems, warm_start=lambda t, p: bad)
    # a non-finite proposal on an unused row is ignored
    unused = te.WarmStart(nan, None, torch.arange(B) != 2, [""] * B)
    assert not bool(te.solve(tr, problems, warm_start=lambda t, p: unused).warm_started[2])


def test_a_surrogate_warm_start_records_its_network_and_a_folder_refuses_another(toy2_net, tmp_path):
    """describe(): the ONNX file's sha256 (its sidecar's figure) or the torch network's (spec and
    weights); generation with the surrogate as warm start records it, a re-run with the same network
    resumes, one with other weights or the other engine is refused before any solve."""
    import copy

    from surrogate.hypotheses import HypothesisStart

    tr = transcription_of(toy2_net.spec)
    onnx_start = OnnxWarmStart(TOY2.with_suffix(".onnx"))
    sidecar = json.loads(TOY2.with_suffix(".onnx.json").read_text())
    record = onnx_start.describe()
    assert record["kind"] == "onnx_surrogate" and record["sha256"] == sidecar["sha256"]
    assert record["model"] == "SpringMasses" and record["input_names"] == toy2_net.spec["input_names"]
    torch_start = TorchWarmStart(toy2_net)
    assert torch_start.describe()["sha256"] == TorchWarmStart.load(TOY2).describe()["sha256"]  # same weights
    other = copy.deepcopy(toy2_net)
    with torch.no_grad():
        next(other.parameters()).view(-1)[0] += 1e-3
    assert TorchWarmStart(other).describe()["sha256"] != torch_start.describe()["sha256"]
    distribution = te.ProblemDistribution.from_dict(tr.model, toy2_net.spec["training"]["dataset"]["distribution"])
    folder = tmp_path / "warm"
    manifest = te.datasets.generate(folder, tr, distribution, 3, 2, 11, warm_start=onnx_start, shards="0:1")
    assert manifest["config"]["start_strategy"] == "onnx_surrogate"
    assert manifest["config"]["onnx_surrogate"]["sha256"] == sidecar["sha256"]
    from surrogate.export import export_onnx

    export_onnx(other, tmp_path / "other.onnx")
    for refused, why in (
        (TorchWarmStart(toy2_net), r"start_strategy \(there 'onnx_surrogate', here 'torch_surrogate'\)"),
        (OnnxWarmStart(TOY2.with_suffix(".onnx"), margin=0.5), r"onnx_surrogate.margin \(there 0.0, here 0.5\)"),
        (
            OnnxWarmStart(tmp_path / "other.onnx"),
            r"onnx_surrogate.sha256 \(there '[0-9a-f]{64}', here '[0-9a-f]{64}'\)",
        ),
    ):
        with pytest.raises(ValueError, match=f"holds a dataset made with another config: {why}"):
            te.datasets.generate(folder, tr, distribution, 3, 2, 11, warm_start=refused)
    done = te.datasets.generate(folder, tr, distribution, 3, 2, 11, warm_start=onnx_start)
    assert done["totals"]["CONVERGED"] == 6
    # the hypothesis start records the surrogate the same way
    assert HypothesisStart(torch_start).describe()["surrogate"] == torch_start.describe()


# ---- surrogate warm starts: toy 2 ---------------------------------------------------------------
@pytest.mark.parametrize("kind", ["onnx", "torch"])
def test_toy2_warm_start_equals_cold_in_fewer_iterations(kind, toy2_net, toy2_heldout):
    tr, problems, cold = toy2_heldout
    warm_start = OnnxWarmStart(TOY2.with_suffix(".onnx")) if kind == "onnx" else TorchWarmStart(toy2_net)
    warm = te.solve(tr, problems, warm_start=warm_start)
    assert bool(warm.warm_started.all())
    assert torch.equal(warm.status, cold.status)
    assert float(((warm.effort - cold.effort).abs() / cold.effort.abs()).max()) <= 1e-9
    assert float((warm.coefficients - cold.coefficients).abs().max()) <= 1e-7
    assert float(warm.iterations.double().median()) < float(cold.iterations.double().median())


def test_onnx_and_torch_predictions_agree(toy2_net, toy2_heldout):
    _, problems, _ = toy2_heldout
    onnx, torch_ws = OnnxWarmStart(TOY2.with_suffix(".onnx")), TorchWarmStart(toy2_net)
    x = onnx.inputs(problems)
    assert float((onnx.predict(x)[0] - torch_ws.predict(x)[0]).abs().max()) <= 1e-5


def test_out_of_range_elements_start_cold(toy2_net, toy2_heldout):
    tr, problems, cold = toy2_heldout
    far = problems.take(torch.arange(4))
    t1 = far.t1.clone()
    t1[1] = 5.0  # outside the trained durations [1.8, 2.2]
    k = far.parameters["k"].clone()
    k[3] = 3.0
    far = dataclasses.replace(far, t1=t1, parameters={**far.parameters, "k": k})
    sol = te.solve(tr, far, warm_start=TorchWarmStart(toy2_net), throw=False)
    assert sol.warm_started.tolist() == [True, False, True, False]
    assert sol.warm_start_notes[1].startswith("duration=5 outside the training range [1.8")
    assert sol.warm_start_notes[3].startswith("parameters.k=3 outside the training range")
    assert sol.warm_start_notes[0] == ""
    cold_far = te.solve(tr, far.take(torch.tensor([1, 3])), throw=False)
    assert float((sol.coefficients[[1, 3]] - cold_far.coefficients).abs().max()) <= 1e-12
    assert torch.equal(sol.iterations[[1, 3]], cold_far.iterations)


# ---- refusals -----------------------------------------------------------------------------------
class RenamedBasis(AppendixA):
    """Appendix A under another name: a basis the checked-in surrogates were not trained with."""

    name = "renamed_for_test"


def test_surrogate_for_another_transcription_is_refused(toy2_net):
    spec = toy2_net.spec
    model = te.models.SpringMasses()
    monkey = te.Transcription(te.models.LazyMonkey(), 10)
    cases = [
        (monkey, "surrogate: model differs: .*'SpringMasses'.*'LazyMonkey'"),
        (te.Transcription(model, 8, 100), "surrogate: N_a differs: .* 10.* 8"),
        (te.Transcription(model, 10, 80), "surrogate: N_p differs: .* 100.* 80"),
        (te.Transcription(model, 10, power="active"), r"surrogate: transcription differs at power.kind"),
        (te.Transcription(model, 10, quadrature=te.GaussLegendre(100)), "transcription differs at quadrature.nodes"),
        (
            te.Transcription(model, 10, basis=RenamedBasis()),
            "surrogate: transcription differs at basis: the surrogate has 'appendix_a', the transcription has "
            "'renamed_for_test'",
        ),
        (te.Transcription(te.models.SpringMasses(m=2.0), 10), None),  # m is an input: accepted
    ]
    for tr, message in cases:
        if message is None:
            check_compatible(spec, tr)
            continue
        with pytest.raises(ValueError, match=message):
            te.solve(tr, te.ProblemBatch(tr.model, [0.0, 0.0], [1.0, 1.0]), warm_start=TorchWarmStart(toy2_net))
    renamed = json.loads(json.dumps(spec))
    renamed["coordinates"]["active"] = ["beta"]
    with pytest.raises(ValueError, match=r"surrogate: coordinates.active differs: .*\['beta'\].*\['alpha'\]"):
        check_compatible(renamed, te.Transcription(model, 10))
    fixed = json.loads(json.dumps(spec))
    fixed["varying_parameters"] = ["m"]
    with pytest.raises(ValueError, match="surrogate: model.parameters differs"):
        check_compatible(fixed, te.Transcription(te.models.SpringMasses(k=2.0), 10))


def test_bad_onnx_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such ONNX surrogate file"):
        OnnxWarmStart(tmp_path / "absent.onnx")
    data = TOY2.with_suffix(".onnx").read_bytes()
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated.onnx: not a loadable ONNX model"):
        OnnxWarmStart(truncated)
    other = tmp_path / "weights.onnx"
    other.write_bytes(TOY2.with_suffix(".pt").read_bytes())
    with pytest.raises(ValueError, match="weights.onnx: not a loadable ONNX model"):
        OnnxWarmStart(other)
    import onnx

    bare = onnx.load(TOY2.with_suffix(".onnx"))
    del bare.metadata_props[:]
    onnx.save(bare, tmp_path / "bare.onnx")
    with pytest.raises(ValueError, match="bare.onnx: no surrogate spec"):
        OnnxWarmStart(tmp_path / "bare.onnx")
    with pytest.raises(ValueError, match="intra_op_num_threads: expected an integer >= 0"):
        OnnxWarmStart(TOY2.with_suffix(".onnx"), intra_op_num_threads=-1)


def test_network_spec_and_weights_bad_input(toy2_net, tmp_path):
    spec = dict(toy2_net.spec)
    with pytest.raises(ValueError, match="spec.format: expected 'torch-effort-surrogate'"):
        SurrogateNetwork({**spec, "format": "x"})
    with pytest.raises(ValueError, match=r"spec.activation: expected one of \['sigmoid', 'tanh'\], got 'relu'"):
        SurrogateNetwork({**spec, "activation": "relu"})
    state = toy2_net.state_dict()
    with pytest.raises(ValueError, match=r"state\['body.0.weight'\]: expected shape \(7, 11\), got \(64, 11\)"):
        SurrogateNetwork.from_spec({**spec, "hidden": [7, 7]}, state)
    bad = tmp_path / "bad"
    (tmp_path / "bad.json").write_text(json.dumps(spec))
    (tmp_path / "bad.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="bad.pt: not a readable weights file"):
        SurrogateNetwork.load(bad)
    with pytest.raises(ValueError, match="varying_parameters: unknown names"):
        make_spec(te.Transcription(te.models.SpringMasses(), 4), ["g"])


# ---- surrogate warm starts: the lazy monkey's hand-stand family ---------------------------------
@pytest.mark.slow
def test_monkey_warm_start_reaches_the_generators_minimum():
    data = load_dataset(MONKEY_HELDOUT, converged_only=False)
    tr = data.transcription
    status = torch.as_tensor(te.datasets.SolutionDataset(MONKEY_HELDOUT).status)
    problems = data.problems()
    warm = te.solve(tr, problems, warm_start=OnnxWarmStart(MONKEY.with_suffix(".onnx")), throw=False)
    assert bool(warm.warm_started.all())
    reference_ok = status == te.Status.CONVERGED
    assert not bool((reference_ok & ~warm.converged).any())  # never fails where the generator converged
    rel = (warm.effort - data.effort).abs() / data.effort.abs()
    same = reference_ok & warm.converged & (rel <= 1e-8)
    assert float(same.double().mean()) >= 0.95, (rel.tolist(), warm.statuses())
    assert float(warm.iterations.double().median()) < float(data.iterations.double().median())


def test_the_monkey_surrogate_is_warm_over_its_whole_family():
    """The checked-in monkey surrogate's family declares T in [55, 65]: its training ranges are those
    declared ranges, so the family's end points start warm (they started cold when the ranges were the
    sample's own min and max, 55.0058 and 64.9981); just outside, they start cold, saying why."""
    spec = json.loads(MONKEY.with_suffix(".json").read_text())
    duration = spec["input_names"].index("duration")
    assert (spec["training_ranges"]["min"][duration], spec["training_ranges"]["max"][duration]) == (55.0, 65.0)
    onnx_spec = json.loads({p.key: p.value for p in _onnx_metadata(MONKEY.with_suffix(".onnx"))}["torch_effort.spec"])
    assert onnx_spec["training_ranges"] == spec["training_ranges"]  # the checked-in ONNX file carries them
    model = te.models.LazyMonkey()
    t1 = torch.tensor([55.0, 65.0, 54.9, 65.1], dtype=torch.float64)
    end = torch.tensor([[math.pi, 0.0]] * 4, dtype=torch.float64)
    problems = te.ProblemBatch(model, torch.zeros(4, 2, dtype=torch.float64), end, t0=0.0, t1=t1)
    warm = OnnxWarmStart(MONKEY.with_suffix(".onnx"))
    tr = te.Transcription(model, 12, 120, power="paper")
    start = warm(tr, problems)
    assert start.used.tolist() == [True, True, False, False]
    assert start.reasons[2].startswith("duration=54.9 outside the training range [55")


def _onnx_metadata(path):
    import onnx

    return onnx.load(str(path), load_external_data=False).metadata_props
