"""The family surrogates against the issue-22 targets, on held-out problems (not a test).

For one or more surrogates of one family (the same training distribution, e.g. K = 1, 2, 4, 8), draw
``--problems`` held-out problems of that distribution with a seed the dataset did not use, and solve

- cold: ``te.solve`` from zero, one batch;
- reference: ``Then(Continuation(duration from --start in steps of --step), MultiStart(k=--reference-k))``
  (a duration continuation whose end is one start of a multi-start with the zero start and k random
  ones), optionally followed by ``--reference-hops`` rounds of ``BasinHopping`` around its best, the
  lower of it and the cold solve kept per problem: the lowest known minimum here;
- warm, per surrogate: ``surrogate.hypotheses.HypothesisStart(OnnxWarmStart(STEM.onnx))``, the zero
  start (the cold solve itself, its own batch) and the K hypotheses (one more batch), the lowest
  converged kept (wall time includes inference and both batches);
  and, for comparison, the plain warm start of the hypothesis of lowest predicted effort
  (``te.solve(..., warm_start=OnnxWarmStart(...))``: one element per problem, no guarantee); with
  ``--warm-hops R``, also the hypothesis start followed by ``R`` rounds of basin hopping around each
  problem's best (``te.BasinHopping(first=HypothesisStart(...))``: still never worse than cold).

Reports per surrogate: how often warm reaches the reference (effort within 1e-6 relative) or lower,
the converged share, the median and max iterations of the kept solve, the batch wall times and their
ratios, where warm is worse than cold (never, by construction), the raw best hypothesis (the one of
lowest predicted effort, what an engine shows without a solve) against the exact motion (the lowest
found: the largest angle error over a dense grid) and its max|A_p| at the nodes (median, 95th
percentile), how many converged solves break Newton between the nodes (max |A_p| on a dense grid above
``--max-dense-residual``: points of the transcription that are no motion; with
``--dense-bound-in-solver`` every solve runs with that bound, so such points are ``UNRESOLVED`` and
no search keeps them), and the batch-1 ONNX
inference time (one thread; all K and their efforts)::

    PYTHONPATH=. python scripts/family_benchmark.py surrogate/artifacts/toy2_wide --problems 256 \\
        --start 1 --step 0.5 --json docs/benchmarks/family-toy2_wide.json
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

import torch_effort as te
from surrogate.hypotheses import HypothesisStart, mirror_signs_for, solve_hypotheses
from surrogate.network import SurrogateNetwork
from surrogate.warm_start import OnnxWarmStart
from torch_effort.verification import dense_residual_of

REACH = 1e-6


def figures(sol: te.Solution, wall: float) -> dict:
    it = sol.iterations.double()
    return {
        "iterations_median": float(it.median()),
        "iterations_max": int(it.max()),
        "iterations_at_most_3_fraction": float((it <= 3).double().mean()),
        "iterations_at_most_10_fraction": float((it <= 10).double().mean()),
        "converged_fraction": float(sol.converged.double().mean()),
        "wall_s": wall,
    }


def lowest(a: te.Solution, b: te.Solution) -> te.Solution:
    """Per problem the lower converged of two solutions of the same batch."""
    ea = torch.where(a.converged, a.effort, torch.full_like(a.effort, math.inf))
    eb = torch.where(b.converged, b.effort, torch.full_like(b.effort, math.inf))
    pick_b = eb < ea
    both = te.Solution.cat([a, b])
    B = a.batch_size
    rows = torch.where(pick_b, torch.arange(B) + B, torch.arange(B))
    return both[rows]


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def converged_efforts(effort: torch.Tensor, converged: torch.Tensor) -> list:
    """Per problem the effort, ``None`` where not converged (a JSON list)."""
    return [float(e) if c else None for e, c in zip(effort.tolist(), converged.tolist())]


def per_problem(sol: te.Solution, reached: torch.Tensor | None = None) -> dict:
    """One solve's figures per problem, for :mod:`scripts.held_out` to pool sets of problems: effort
    (``None`` where not converged), iterations, status and, against the reference, whether it reached it."""
    effort = converged_efforts(sol.effort, sol.converged)
    out = {"effort": effort, "iterations": sol.iterations.tolist(), "status": sol.status.tolist()}
    if reached is not None:
        out["reached"] = reached.tolist()
    return out


def misses(missed: torch.Tensor, effort: torch.Tensor, reference: torch.Tensor) -> dict:
    """How far above the reference the solves marked ``missed`` end: ``effort / reference - 1`` (median,
    largest, and how many within 1%)."""
    excess = (effort[missed] / reference[missed] - 1).double()
    if excess.numel() == 0:
        return {"count": 0}
    return {
        "count": int(excess.numel()),
        "excess_median": float(excess.median()),
        "excess_max": float(excess.max()),
        "within_1_percent": int((excess <= 0.01).sum()),
    }


def raw_figures(tr, problems, network, exact, points: int = 201, mirror: bool = False) -> dict:
    """The raw hypothesis of lowest predicted effort against the exact (lowest found) motion; with
    ``mirror``, of lowest predicted effort among the problem's and its mirror image's (negated)."""
    from surrogate.network import problem_inputs

    x = problem_inputs(problems, network.input_names, torch.float32)
    with torch.no_grad():
        if mirror:
            flip = mirror_signs_for(network.spec).to(torch.float32)
            c, f = network.hypotheses(x)
            cm, fm = network.hypotheses(x * flip)
            c, f = torch.cat([c, -cm], dim=1), torch.cat([f, fm], dim=1)
            chosen = c[torch.arange(c.shape[0]), f.argmin(dim=1)].to(tr.dtype)
        else:
            chosen = network(x).to(tr.dtype)
    data = tr.prepare(problems)
    s = torch.linspace(0, 1, points, dtype=tr.dtype).expand(problems.batch_size, -1)
    ok = exact.converged
    raw = tr.evaluate(data, chosen, s)["position"]
    ref = tr.evaluate(data, exact.coefficients, s)["position"]
    angle = (raw - ref).abs().amax(dim=(1, 2))[ok]
    C = tr.constraints(data, chosen)  # max |A_p| at the nodes (none without passive coordinates)
    violation = C.abs().amax(dim=1) if C.shape[1] else C.new_zeros(C.shape[0])
    q = torch.tensor([0.5, 0.95], dtype=torch.float64)
    # no converged exact motion (e.g. none obeys the solver's dense bound): no angle error to give
    some = bool(ok.any())
    every = torch.full((problems.batch_size,), math.nan, dtype=torch.float64)
    every[ok] = angle.double()
    return {
        "rows": int(ok.sum()),
        "angle_error_per_problem": [None if math.isnan(a) else a for a in every.tolist()],
        "violation_per_problem": violation.double().tolist(),
        "angle_error_median": float(angle.double().quantile(q[0])) if some else None,
        "angle_error_p95": float(angle.double().quantile(q[1])) if some else None,
        "angle_error_max": float(angle.max()) if some else None,
        "violation_median": float(violation.double().quantile(q[0])),
        "violation_p95": float(violation.double().quantile(q[1])),
    }


def own_minima(found, network, problems) -> Baseline:
    """Per problem the solve that started from its raw best hypothesis (the one of lowest predicted
    effort, :func:`raw_figures`) in the hypothesis batch ``found`` (a :class:`HypothesisSolve` of all K
    hypotheses, no mirror or flip): the local minimum that raw motion lies next to. A problem whose
    hypotheses were not solved (outside the ranges) counts as not converged."""
    from surrogate.network import problem_inputs

    B, K = problems.batch_size, found.n_hypotheses
    if K != network.n_hypotheses:
        raise ValueError(f"found: expected the solve of all {network.n_hypotheses} hypotheses, got {K}")
    with torch.no_grad():
        _, predicted = network.hypotheses(problem_inputs(problems, network.input_names, torch.float32))
    slot = torch.zeros(B, dtype=torch.long) if predicted is None else predicted.argmin(dim=1)
    first = torch.searchsorted(found.owner, torch.arange(B))  # every problem's zero start (rows by owner)
    rows = torch.where(found.used, first + 1 + slot, first)
    el = found.elements[rows]
    return Baseline(el.status, el.converged & found.used.to(el.converged.device), el.effort, el.coefficients)


def batch1_us(path: Path, spec: dict, repeats: int = 5000) -> dict:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    low, high = np.array(spec["training_ranges"]["min"]), np.array(spec["training_ranges"]["max"])
    feed = {"inputs": ((low + high) / 2).astype(np.float32)[None]}
    outputs = [o.name for o in session.get_outputs()]
    for _ in range(300):
        session.run(outputs, feed)
    times = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        session.run(outputs, feed)
        times[i] = time.perf_counter() - t
    median, p90 = float(np.median(times) * 1e6), float(np.percentile(times, 90) * 1e6)
    return {"outputs": outputs, "median_us": median, "p90_us": p90}


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stems", nargs="+", help="surrogates of one family: STEM.json/.pt/.onnx")
    parser.add_argument("--problems", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=424242, help="held-out draw (not a dataset seed)")
    parser.add_argument("--start", type=float, required=True, help="the reference continuation's first duration")
    parser.add_argument("--step", type=float, required=True, help="its step")
    parser.add_argument(
        "--max-dense-residual",
        type=float,
        default=1.0,
        help="count the converged solves whose max |A_p| between the nodes exceeds this (default 1.0)",
    )
    parser.add_argument(
        "--dense-bound-in-solver",
        action="store_true",
        help="every solve (cold, reference, warm) runs with Solver(max_dense_residual=--max-dense-residual): "
        "a converged point that obeys Newton only at the nodes is UNRESOLVED, and each search keeps the "
        "lowest that obeys it between them too (default: the bound only counts)",
    )
    parser.add_argument("--reference-k", type=int, default=16, help="random starts of the reference multi-start")
    parser.add_argument(
        "--reference-hops",
        type=int,
        default=0,
        help="rounds of basin hopping around the reference's best (te.BasinHopping, --reference-hop-k each; 0: none)",
    )
    parser.add_argument("--reference-hop-k", type=int, default=8, help="perturbations per round of the hopping")
    parser.add_argument(
        "--reference-hypothesis-hops",
        type=int,
        default=0,
        metavar="R",
        help="also lower the reference by R rounds of basin hopping (--reference-hop-k each) after the first "
        "surrogate's hypotheses (and, with --flip, the flipped ones): a family whose strong search the "
        "hypotheses beat needs a reference that searches where they start; its wall is recorded apart, the "
        "wall ratios stay against the strong search's (0: not done)",
    )
    parser.add_argument(
        "--warm-hops",
        type=int,
        default=0,
        help="also measure the hypothesis start followed by this many rounds of basin hopping around its best "
        "(te.BasinHopping(first=HypothesisStart(...)), --warm-hop-k each; 0: not measured)",
    )
    parser.add_argument("--warm-hop-k", type=int, default=4, help="perturbations per round of that hopping")
    parser.add_argument("--warm-hop-seed", type=int, default=4242, help="the seed of its perturbations (4242)")
    parser.add_argument(
        "--labels",
        type=Path,
        default=None,
        help="a dataset folder of the family (the surrogates' training data): also measure the start from "
        "each problem's --label-m nearest converged labels and zero (te.datasets.NearestLabels), and each "
        "surrogate's hypotheses with those labels beside them; the reference is also reported lowered by them",
    )
    parser.add_argument("--label-m", type=int, default=4, help="labels per problem with --labels (default 4)")
    parser.add_argument(
        "--flip",
        nargs="+",
        default=None,
        metavar="COORDINATE",
        help="also measure each surrogate with every hypothesis beside it with these coordinates' "
        "coefficients negated (solve_hypotheses(flip=[...]): 2K hypotheses)",
    )
    parser.add_argument(
        "--flip-hypotheses",
        type=int,
        default=None,
        metavar="N",
        help="with --flip: only the N hypotheses of lowest predicted effort and their N flipped ones "
        "(solve_hypotheses(hypotheses=N, flip=[...]); default all K)",
    )
    parser.add_argument(
        "--flip-max-iterations",
        type=int,
        default=None,
        metavar="N",
        help="with --flip: the hypotheses' solves stop at N iterations (solve_hypotheses(max_iterations=N); "
        "the zero starts keep the solver's cap)",
    )
    parser.add_argument(
        "--only-composition",
        action="store_true",
        help="with --flip and --warm-hops: measure the hypotheses and the flipped hypotheses followed by the "
        "hopping (with_flip_and_hopping), not the flip and the hopping each alone (a set of a pooled held-out "
        "benchmark, scripts/held_out.py, at about three quarters of the cost)",
    )
    parser.add_argument(
        "--mirror",
        action="store_true",
        help="also measure each surrogate with its mirror images' hypotheses (solve_hypotheses(mirror=True)): "
        "all 2K, and the K of lowest predicted effort among them (surrogates trained on mirror images only)",
    )
    parser.add_argument("--max-iterations", type=int, default=None, help="the solver's cap (default the dataset's)")
    parser.add_argument(
        "--reference-cache",
        type=Path,
        default=None,
        help="a file for the cold and reference solves (torch.save of tensors, read with weights_only): "
        "written after they are solved, read instead of solving them again when its problems and settings "
        "are this run's (so a retrained surrogate is measured against the same reference)",
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.only_composition and not (args.flip and args.warm_hops):
        parser.error("--only-composition: only with --flip and --warm-hops")
    for name in ("flip_hypotheses", "flip_max_iterations"):
        if getattr(args, name) is not None and not args.flip:
            parser.error(f"--{name.replace('_', '-')}: only with --flip")
    return args


@dataclasses.dataclass
class Baseline:
    """What the benchmark keeps of a cold or reference solve (per problem)."""

    status: torch.Tensor
    converged: torch.Tensor
    effort: torch.Tensor
    coefficients: torch.Tensor

    @classmethod
    def of(cls, sol: te.Solution) -> Baseline:
        return cls(sol.status, sol.converged, sol.effort, sol.coefficients)


def _cache_key(args, spec: dict, cap: int) -> dict:
    return {
        "problems": args.problems,
        "seed": args.seed,
        "start": args.start,
        "step": args.step,
        "reference_k": args.reference_k,
        **({"reference_hops": [args.reference_hops, args.reference_hop_k]} if args.reference_hops else {}),
        **(
            {
                "reference_hypothesis_hops": [
                    args.reference_hypothesis_hops,
                    args.flip,
                    file_sha256(Path(args.stems[0]).with_suffix(".onnx")),
                ]
            }
            if args.reference_hypothesis_hops
            else {}
        ),
        "max_iterations": cap,
        **({"solver_max_dense_residual": args.max_dense_residual} if args.dense_bound_in_solver else {}),
        "model": json.dumps(spec["model"], sort_keys=True),
        "transcription": json.dumps(spec["transcription"], sort_keys=True),
        "distribution": json.dumps(spec["training"]["dataset"]["distribution"], sort_keys=True),
    }


def baselines(args, tr, problems, solver, spec: dict, cap: int) -> tuple[Baseline, Baseline, dict, dict]:
    """The cold solve and the reference (the lower of the reference search and the cold solve), with
    their figures: from ``--reference-cache`` when it holds this run's, else solved (and cached)."""
    key = _cache_key(args, spec, cap)
    cache = args.reference_cache
    if cache is not None and cache.is_file():
        saved = torch.load(cache, weights_only=True)
        if saved.get("key") == key:
            print(f"cold and reference solves read from {cache}", flush=True)
            cold, ref = (Baseline(**saved[name]) for name in ("cold", "reference"))
            return cold, ref, saved["cold_figures"], {**saved["reference_figures"], "read_from": str(cache)}
        print(f"{cache}: another run's problems or settings; solving again", flush=True)
    t = time.perf_counter()
    cold = te.solve(tr, problems, solver=solver, throw=False)
    cold_figures = figures(cold, time.perf_counter() - t)
    print("cold", cold_figures, flush=True)
    search = te.Then(
        te.Continuation(field="duration", start=args.start, step=args.step, grow=1.0, min_step=args.step / 16),
        te.MultiStart(k=args.reference_k, seed=777),
    )
    hops = ""
    if args.reference_hops:
        search = te.BasinHopping(rounds=args.reference_hops, k=args.reference_hop_k, seed=9001, first=search)
        hops = f", then BasinHopping(rounds={args.reference_hops}, k={args.reference_hop_k}, scale=0.3)"
    t = time.perf_counter()
    found = search.search(tr, problems, solver=solver, throw=False)
    wall = time.perf_counter() - t
    reference = lowest(found.solution, cold)
    reference_figures = {
        **figures(found.solution, wall),
        "search": f"Then(Continuation(duration, start={args.start:g}, step={args.step:g}, grow=1), "
        f"MultiStart(k={args.reference_k})){hops}, with cold",
        "converged_fraction_with_cold": float(reference.converged.double().mean()),
        "solves": found.report.solves,
        "starts": found.report.starts,
    }
    if args.reference_hypothesis_hops:
        stem = Path(args.stems[0])
        flip = tuple(args.flip or ())
        through = te.BasinHopping(
            rounds=args.reference_hypothesis_hops,
            k=args.reference_hop_k,
            seed=9002,
            first=HypothesisStart(OnnxWarmStart(stem.with_suffix(".onnx"), intra_op_num_threads=1), flip=flip),
        )
        t = time.perf_counter()
        hyp = through.search(tr, problems, solver=solver, throw=False)
        hyp_wall = time.perf_counter() - t
        before = torch.where(reference.converged, reference.effort, torch.full_like(reference.effort, math.inf))
        reference = lowest(reference, hyp.solution)
        after = torch.where(reference.converged, reference.effort, torch.full_like(reference.effort, math.inf))
        reference_figures["search"] += (
            f", lowered by BasinHopping(rounds={args.reference_hypothesis_hops}, k={args.reference_hop_k}, "
            f"first=HypothesisStart({stem.name}, flip={list(flip)}))"
        )
        reference_figures["converged_fraction_with_cold"] = float(reference.converged.double().mean())
        reference_figures["hypothesis_search"] = {
            **figures(hyp.solution, hyp_wall),
            "starts": hyp.report.starts,
            "lowers": int((after < before * (1 - REACH)).sum()),
        }
    print("reference", reference_figures, flush=True)
    cold, reference = Baseline.of(cold), Baseline.of(reference)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "key": key,
            "cold": dataclasses.asdict(cold),
            "reference": dataclasses.asdict(reference),
            "cold_figures": cold_figures,
            "reference_figures": reference_figures,
        }
        torch.save(record, cache)
    return cold, reference, cold_figures, reference_figures


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    first = SurrogateNetwork.load(args.stems[0])
    spec = first.spec
    model = te.models.from_record(spec["model"])
    tr = te.Transcription.from_record(model, spec["transcription"])
    distribution = te.ProblemDistribution.from_dict(model, spec["training"]["dataset"]["distribution"])
    cap = args.max_iterations or int(spec["training"]["dataset"].get("max_iterations") or 1000)
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=cap)
    if args.dense_bound_in_solver:
        solver = dataclasses.replace(solver, max_dense_residual=args.max_dense_residual)
    problems = distribution.sample(args.problems, args.seed)
    out: dict = {
        "surrogate": args.stems[0],
        "model": spec["model"]["class"],
        "problems": args.problems,
        "seed": args.seed,
        "max_iterations": cap,
        "solver_max_dense_residual": solver.max_dense_residual,
        "threads": 1,
        "load_average_start": list(os.getloadavg()),
    }
    cold, reference, out["cold"], out["reference"] = baselines(args, tr, problems, solver, spec, cap)
    bound = args.max_dense_residual

    def breaks_newton(converged: torch.Tensor, coefficients: torch.Tensor) -> torch.Tensor:
        """Converged elements whose max |A_p| between the nodes exceeds ``--max-dense-residual``."""
        return converged & ~(dense_residual_of(tr, problems, coefficients.detach()) <= bound)

    out["max_dense_residual"] = bound
    out["per_problem"] = {
        name: {
            "effort": converged_efforts(base.effort, base.converged),
            "status": base.status.tolist(),
        }
        for name, base in (("cold", cold), ("reference", reference))
    }
    for name, base in (("cold", cold), ("reference", reference)):
        out[name]["converged_above_max_dense_residual"] = int(breaks_newton(base.converged, base.coefficients).sum())
    ref_effort = torch.where(reference.converged, reference.effort, torch.full_like(reference.effort, math.inf))
    cold_effort = torch.where(cold.converged, cold.effort, torch.full_like(cold.effort, math.inf))
    with_labels_effort = ref_effort

    def measured(sol: te.Solution, wall: float) -> dict:
        """A warm solve's figures against the reference and the cold solve."""
        effort = torch.where(sol.converged, sol.effort, torch.full_like(sol.effort, math.inf))
        reached = sol.converged & (effort <= ref_effort * (1 + REACH))
        breaks = breaks_newton(sol.converged, sol.coefficients)
        return {
            **figures(sol, wall),
            "reaches_reference_fraction": float(reached.double().mean()),
            "strictly_lower_than_reference": int((sol.converged & (effort < ref_effort * (1 - REACH))).sum()),
            "reaches_reference_lowered_by_labels_fraction": float(
                (sol.converged & (effort <= with_labels_effort * (1 + REACH))).double().mean()
            ),
            "converged_above_max_dense_residual": int(breaks.sum()),
            "reaches_reference_within_max_dense_residual_fraction": float((reached & ~breaks).double().mean()),
            "misses": misses(sol.converged & ~reached, effort, ref_effort),
            "worse_than_cold": int((cold.converged & (effort > cold_effort * (1 + 1e-9))).sum()),
            "wall_ratio_reference_over_warm": out["reference"]["wall_s"] / wall,
            "wall_ratio_cold_over_warm": out["cold"]["wall_s"] / wall,
            "per_problem": per_problem(sol, reached),
        }

    labels = None
    if args.labels is not None:
        labels = te.datasets.NearestLabels(args.labels, args.label_m, max_dense_residual=bound)
        label_starts = labels.starts(tr, problems)
        t = time.perf_counter()
        # the cold solve itself (the zero start as its own batch: never worse than cold, bit for bit), and
        # the labels in one more batch
        from_labels = te.MultiStart(k=0, zero=False).search(tr, problems, label_starts, solver=solver, throw=False)
        found = lowest(te.solve(tr, problems, solver=solver, throw=False), from_labels.solution)
        label_wall = time.perf_counter() - t
        label_effort = torch.where(found.converged, found.effort, torch.full_like(found.effort, math.inf))
        with_labels_effort = torch.minimum(ref_effort, label_effort)
        lower = label_effort < ref_effort
        lowered = Baseline(  # the reference lowered by the labels: the motion the raw error is also measured against
            torch.where(lower, found.status, reference.status),
            reference.converged | found.converged,
            torch.where(lower, found.effort, reference.effort),
            torch.where(lower[:, None], found.coefficients, reference.coefficients),
        )
        out["nearest_labels"] = {
            "search": f"the cold solve and MultiStart(k=0, zero=False) from the {label_starts.shape[1]} nearest "
            f"converged labels of {args.labels.name} ({labels.coefficients.shape[0]} labels at most {bound} "
            "between the nodes)",
            **measured(found, label_wall),
            "lowers_the_reference": int((label_effort < ref_effort * (1 - REACH)).sum()),
            "starts_per_problem": 1 + label_starts.shape[1],
        }
        print("nearest labels", json.dumps(out["nearest_labels"], indent=1), flush=True)

    def hopping(first: HypothesisStart, described: str) -> dict:
        """``--warm-hops`` rounds of basin hopping after ``first``, measured."""
        strategy = te.BasinHopping(rounds=args.warm_hops, k=args.warm_hop_k, seed=args.warm_hop_seed, first=first)
        t = time.perf_counter()
        hopped = strategy.search(tr, problems, solver=solver, throw=False).solution
        return {
            "search": f"BasinHopping(rounds={args.warm_hops}, k={args.warm_hop_k}, scale=0.3, "
            f"seed={args.warm_hop_seed}, first={described})",
            **measured(hopped, time.perf_counter() - t),
        }

    out["surrogates"] = []
    for stem in args.stems:
        stem = Path(stem)
        network = SurrogateNetwork.load(stem)
        warm_start = OnnxWarmStart(stem.with_suffix(".onnx"), intra_op_num_threads=1)
        t = time.perf_counter()
        solved = solve_hypotheses(tr, problems, warm_start, solver=solver, throw=False)
        wall = time.perf_counter() - t
        warm = solved.solution
        effort = torch.where(warm.converged, warm.effort, torch.full_like(warm.effort, math.inf))
        against = measured(warm, wall)
        for name in figures(warm, wall):  # the solve's own figures go under "warm"
            against.pop(name)
        # the plain warm start of the hypothesis of lowest predicted effort (one element per problem,
        # no zero start: no guarantee), for comparison
        t = time.perf_counter()
        plain = te.solve(tr, problems, solver=solver, throw=False, warm_start=warm_start)
        plain_wall = time.perf_counter() - t
        plain_effort = torch.where(plain.converged, plain.effort, torch.full_like(plain.effort, math.inf))
        entry = {
            "stem": str(stem),
            # the files measured (a stem is a path: a network retrained in place keeps it)
            "sha256": {"onnx": warm_start.fingerprint(), "pt": file_sha256(stem.with_suffix(".pt"))},
            "plain_warm_start": {
                **figures(plain, plain_wall),
                "reaches_reference_fraction": float(
                    (plain.converged & (plain_effort <= ref_effort * (1 + REACH))).double().mean()
                ),
                "worse_than_cold": int((cold.converged & (plain_effort > cold.effort * (1 + 1e-9))).sum()),
                "wall_ratio_cold_over_plain": out["cold"]["wall_s"] / plain_wall,
            },
            "hypotheses": network.n_hypotheses,
            "warm": figures(warm, wall),
            **against,
            "kept_zero_start": int((solved.chosen < 0).sum()),
            "started_warm_fraction": float(solved.used.double().mean()),
            "same_as_cold_fraction": float(
                (
                    (warm.status == cold.status)
                    & (~cold.converged | ((effort - cold_effort).abs() <= 1e-9 * cold_effort.abs()))
                )
                .double()
                .mean()
            ),
            "elements_solved": solved.elements.batch_size,
            "raw_best_hypothesis": raw_figures(tr, problems, network, reference),
            # the same raw motion against the minimum its own solve reached (a motion that obeys Newton,
            # not always the lowest): how far what an engine shows is from some least-effort motion
            "raw_best_hypothesis_vs_its_own_solve": raw_figures(
                tr, problems, network, own_minima(solved, network, problems)
            ),
            "onnx_batch1": batch1_us(stem.with_suffix(".onnx"), network.spec),
            "validation": network.spec.get("validation"),
            "training_rows": network.spec["training"]["dataset"]["rows"],
        }
        if args.warm_hops and not args.only_composition:
            entry["with_hopping"] = hopping(HypothesisStart(warm_start), "HypothesisStart")
        if args.mirror:
            K = network.n_hypotheses
            entry["raw_best_hypothesis_with_mirror"] = raw_figures(tr, problems, network, reference, mirror=True)
            for name, chosen in (("with_mirror", None), ("with_mirror_best_k", K)):
                t = time.perf_counter()
                found = solve_hypotheses(
                    tr, problems, warm_start, solver=solver, throw=False, mirror=True, hypotheses=chosen
                )
                entry[name] = {
                    "search": f"solve_hypotheses(mirror=True, hypotheses={chosen or 2 * K}): the zero start and "
                    f"{chosen or 2 * K} of the {2 * K} hypotheses of the problem and its mirror image",
                    **measured(found.solution, time.perf_counter() - t),
                    "kept_mirror_image": int((found.chosen >= K).sum()) if chosen is None else None,
                }
                print(name, json.dumps(entry[name], indent=1), flush=True)
        chosen = args.flip_hypotheses  # None without --flip
        if args.flip and not args.only_composition:
            t = time.perf_counter()
            found = solve_hypotheses(
                tr,
                problems,
                warm_start,
                solver=solver,
                throw=False,
                flip=list(args.flip),
                hypotheses=chosen,
                max_iterations=args.flip_max_iterations,
            )
            K = chosen or network.n_hypotheses
            which = (
                f"the {K} hypotheses"
                if chosen is None
                else f"the {K} of {network.n_hypotheses} hypotheses of lowest predicted effort"
            )
            entry["with_flip"] = {
                "search": f"solve_hypotheses(flip={list(args.flip)}, hypotheses={chosen}, "
                f"max_iterations={args.flip_max_iterations}): the zero start, {which} "
                f"and those {K} with the coefficients of {', '.join(args.flip)} negated",
                **measured(found.solution, time.perf_counter() - t),
                "kept_flipped": int((found.chosen >= K).sum()),
            }
            print("with_flip", json.dumps(entry["with_flip"], indent=1), flush=True)
        if args.flip and args.warm_hops:  # the flipped hypotheses, then the hopping
            entry["with_flip_and_hopping"] = hopping(
                HypothesisStart(
                    warm_start, hypotheses=chosen, flip=tuple(args.flip), max_iterations=args.flip_max_iterations
                ),
                f"HypothesisStart(hypotheses={chosen}, flip={list(args.flip)}, "
                f"max_iterations={args.flip_max_iterations})",
            )
            print("with_flip_and_hopping", json.dumps(entry["with_flip_and_hopping"], indent=1), flush=True)
        if labels is not None:
            entry["raw_best_hypothesis_vs_lowered"] = raw_figures(tr, problems, network, lowered)
            t = time.perf_counter()
            lent = HypothesisStart(warm_start, labels=labels)
            both = lent.search(tr, problems, solver=solver, throw=False).solution
            entry["with_labels"] = {
                "search": f"HypothesisStart(labels=NearestLabels(m={args.label_m})): the nearest labels beside the "
                "hypotheses",
                **measured(both, time.perf_counter() - t),
            }
        out["surrogates"].append(entry)
        print(json.dumps(entry, indent=1), flush=True)
    out["load_average_end"] = list(os.getloadavg())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        partial = args.json.with_name(args.json.name + ".partial")  # a stop while writing leaves no record
        partial.write_text(json.dumps(out, indent=2) + "\n")
        os.replace(partial, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
