"""Where a hypothesis start with flipped hypotheses and one round of hopping spends its iterations
(not a test; the tenth session's measurement in docs/families.md).

For held-out problems of a surrogate's family (drawn as ``scripts/family_benchmark.py`` draws them,
with its ``--reference-cache`` for the lowest known efforts), solve
``solve_hypotheses(flip=[...])`` (the zero start as its own batch, the K hypotheses and their K flipped
ones in one more) and one round of ``--hop-k`` perturbations around each problem's kept solve (as
``te.BasinHopping(rounds=1)`` does, seed ``--hop-seed``), and print the element-iterations of each
part, the hypotheses' iteration quantiles, how many distinct minima their converged solves reach per
problem, the iterations spent reaching a minimum another hypothesis of the problem also reached, and,
for a cap on the hypotheses' iterations (``max_iterations`` of ``solve_hypotheses``; the zero starts
and the hopping keep the solver's), how many problems would still reach the reference (from these
solves: a hypothesis past the cap counts as not converged; the hopping's starts are those of the
uncapped incumbent, so with hopping the figure is an estimate)::

    PYTHONPATH=. python scripts/hypothesis_budget.py surrogate/artifacts/monkey_posture --seed 515151 \\
        --reference-cache build/benchmarks/monkey_posture-reference-64-strong.pt --flip alpha
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import torch

import torch_effort as te
from surrogate.hypotheses import solve_hypotheses
from surrogate.network import SurrogateNetwork, family_of
from surrogate.warm_start import OnnxWarmStart
from torch_effort.search import random_starts

REACH = 1e-6


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stem", help="a surrogate: STEM.json/.pt/.onnx")
    parser.add_argument("--problems", type=int, default=64)
    parser.add_argument("--seed", type=int, required=True, help="the held-out draw of the reference cache")
    parser.add_argument("--reference-cache", type=Path, required=True, help="written by family_benchmark.py")
    parser.add_argument("--flip", nargs="+", default=[], metavar="COORDINATE")
    parser.add_argument("--hop-k", type=int, default=4)
    parser.add_argument("--hop-seed", type=int, default=4242)
    parser.add_argument("--caps", type=int, nargs="+", default=[25, 30, 40, 60, 100])
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    spec = SurrogateNetwork.load(args.stem).spec
    model, tr, distribution, cap = family_of(spec)
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=cap)
    B = args.problems
    problems = distribution.sample(B, args.seed)
    saved = torch.load(args.reference_cache, weights_only=True)
    if saved["key"]["seed"] != args.seed or saved["key"]["problems"] != B:
        raise ValueError(
            f"--reference-cache: holds seed {saved['key']['seed']} and {saved['key']['problems']} problems"
        )
    ref = saved["reference"]
    reference = torch.where(ref["converged"], ref["effort"], torch.tensor(math.inf, dtype=torch.float64))
    warm = OnnxWarmStart(Path(args.stem).with_suffix(".onnx"), intra_op_num_threads=1)
    found = solve_hypotheses(tr, problems, warm, solver=solver, throw=False, flip=args.flip)
    el = found.elements
    owner, it = found.owner, el.iterations.cpu()
    first = torch.searchsorted(owner, torch.arange(B))
    zero = torch.zeros_like(owner, dtype=torch.bool)
    zero[first] = True
    effort = torch.where(el.converged.cpu(), el.effort.detach().cpu().double(), math.inf)
    # one round of hopping around the kept solves
    k = args.hop_k
    noise = random_starts(tr, B, k, 0.3, 1.0, args.hop_seed)
    starts = (found.solution.coefficients.detach().cpu()[:, None] + noise).reshape(B * k, -1)
    hop = te.solve(tr, problems.take(torch.arange(B).repeat_interleave(k)), starts, solver=solver, throw=False)
    hop_it = hop.iterations.cpu()
    hop_effort = torch.where(hop.converged.cpu(), hop.effort.detach().cpu().double(), math.inf)
    hop_owner = torch.arange(B).repeat_interleave(k)

    def per_problem(values, who):
        return torch.full((B,), math.inf, dtype=torch.float64).scatter_reduce(0, who, values, "amin")

    def reach(best):
        return int((best <= reference * (1 + REACH)).sum())

    hyp = ~zero
    distinct, duplicate_its = [], 0
    for b in range(B):
        seen: list[float] = []
        for r in (hyp & (owner == b)).nonzero().squeeze(1).tolist():
            e = float(effort[r])
            if not math.isfinite(e):
                continue
            if any(abs(e - f) <= REACH * abs(f) for f in seen):
                duplicate_its += int(it[r])
            else:
                seen.append(e)
        distinct.append(len(seen))
    q = torch.tensor([0.5, 0.9, 0.95])
    out = {
        "stem": args.stem,
        "seed": args.seed,
        "problems": B,
        "flip": args.flip,
        "hypotheses_per_problem": found.n_hypotheses,
        "iterations": {
            "zero_starts": int(it[zero].sum()),
            "hypotheses": int(it[hyp].sum()),
            "hopping": int(hop_it.sum()),
        },
        "hypothesis_elements": int(hyp.sum()),
        "hypothesis_iterations_median_p90_p95": torch.quantile(it[hyp].double(), q.double()).tolist(),
        "hypotheses_at_the_cap_fraction": float((it[hyp] >= cap).double().mean()),
        "distinct_minima_per_problem_median": float(torch.tensor(distinct).double().median()),
        "iterations_reaching_a_minimum_already_reached": duplicate_its,
        "reach": {
            "zero_start": reach(effort[zero]),
            "hypothesis_start": reach(per_problem(effort, owner)),
            "then_hopping": reach(torch.minimum(per_problem(effort, owner), per_problem(hop_effort, hop_owner))),
        },
        "caps": [],
    }
    for c in args.caps:
        kept = torch.where(zero | (it <= c), effort, math.inf)
        out["caps"].append(
            {
                "cap": c,
                "reach_hypothesis_start": reach(per_problem(kept, owner)),
                "reach_then_hopping": reach(
                    torch.minimum(per_problem(kept, owner), per_problem(hop_effort, hop_owner))
                ),
                "iterations": int(it[zero].sum() + it[hyp].clamp(max=c).sum() + hop_it.sum()),
            }
        )
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
