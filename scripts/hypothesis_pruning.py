"""What stopping dominated hypotheses early would save, and what it would change (not a test; a
measurement for docs/families.md).

For held-out problems of a surrogate's family (drawn as ``scripts/family_benchmark.py`` draws them),
solve ``solve_hypotheses(flip=[...])`` under the labels' cap and, by default, the dense bound of
``--dense-bound-in-solver`` (the zero starts as their own batch, the hypotheses in one more),
recording every hypothesis's effort, ``max |C|`` and status after each pass of the solver
(``te.Progress.effort`` / ``violation``). Then, from those traces, for each rule "stop a running
hypothesis once it has taken at least ``--after`` iterations, its ``max |C|`` is at most ``v`` and its
effort is above ``(1 + margin)`` times the lowest converged effort of its problem so far (its zero
start's, which is solved first, or another hypothesis's that converged at an earlier pass)", print
the element-iterations it would save and the problems whose kept effort it would change (a stopped
hypothesis is not kept). A stop is decided at the evaluation, before that pass's step: a hypothesis
stopped at pass ``t`` (0-based) saves its iterations past ``t``; a stop decided after the pass (in a
callback) would save one iteration fewer per stopped hypothesis::

    PYTHONPATH=. python scripts/hypothesis_pruning.py surrogate/artifacts/monkey_posture --seed 515151 --flip alpha

The traces are the solve's own; no rule is applied to the solve.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import torch

import torch_effort as te
from surrogate.hypotheses import solve_hypotheses
from surrogate.network import SurrogateNetwork, family_of
from surrogate.warm_start import OnnxWarmStart

SAME = 1e-9  # a kept effort within this (relative) of the unstopped solve's is unchanged


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stem", help="a surrogate: STEM.json/.pt/.onnx")
    parser.add_argument("--problems", type=int, default=64)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--flip", nargs="+", default=[], metavar="COORDINATE")
    parser.add_argument(
        "--max-dense-residual",
        type=float,
        default=1.0,
        help="the solver's dense bound (0: none), as family_benchmark --dense-bound-in-solver",
    )
    parser.add_argument("--violations", type=float, nargs="+", default=[1e-1, 1e-2, 1e-3, 1e-4, 1e-6])
    parser.add_argument("--margins", type=float, nargs="+", default=[0.02, 0.05, 0.1, 0.25, 0.5, 1.0])
    parser.add_argument("--after", type=int, nargs="+", default=[0, 5, 10])
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def first_pass(mask: torch.Tensor) -> torch.Tensor:
    """``(P, R)`` bool -> ``(R,)`` the first pass index where true (``P`` where never)."""
    P = mask.shape[0]
    index = torch.where(mask, torch.arange(P)[:, None], P)
    return index.amin(dim=0)


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    spec = SurrogateNetwork.load(args.stem).spec
    model, tr, distribution, cap = family_of(spec)
    solver = dataclasses.replace(
        te.Solver.for_dtype(torch.float64),
        max_iterations=cap,
        max_dense_residual=args.max_dense_residual or None,
    )
    B = args.problems
    problems = distribution.sample(B, args.seed)
    warm = OnnxWarmStart(Path(args.stem).with_suffix(".onnx"), intra_op_num_threads=1)
    traces: list[list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]] = []

    def record(progress: te.Progress) -> None:
        if progress.iteration == 1:
            traces.append([])
        traces[-1].append((progress.effort.clone(), progress.violation.clone(), progress.status.clone()))

    started = time.perf_counter()
    found = solve_hypotheses(tr, problems, warm, solver=solver, throw=False, flip=args.flip, callback=record)
    wall = time.perf_counter() - started
    if len(traces) != 2:
        raise RuntimeError(f"expected two solves (zero starts, hypotheses), got {len(traces)}")
    el = found.elements
    owner = found.owner
    zero = torch.zeros_like(owner, dtype=torch.bool)
    zero[torch.searchsorted(owner, torch.arange(B))] = True
    hyp_rows = (~zero).nonzero().squeeze(1)
    effort = torch.where(el.converged.cpu(), el.effort.detach().cpu().double(), math.inf)
    iterations = el.iterations.cpu()
    E = torch.stack([t[0] for t in traces[1]]).cpu().double()  # (P, R) per pass, per hypothesis row
    V = torch.stack([t[1] for t in traces[1]]).cpu().double()
    S = torch.stack([t[2] for t in traces[1]]).cpu()
    P, R = E.shape
    who = owner[hyp_rows]
    final = effort[hyp_rows]  # +inf unless converged in the end (dense bound and checks included)
    its = iterations[hyp_rows]
    running = S == te.Status.RUNNING
    converged_at = first_pass(S == te.Status.CONVERGED)  # in-loop; kept only if converged in the end
    zero_effort = torch.full((B,), math.inf, dtype=torch.float64)
    zero_effort[owner[zero]] = effort[zero]
    # per pass, per problem: the lowest converged effort known (its zero start's, the hypotheses' that
    # converged at an earlier pass)
    known = zero_effort[None, :].repeat(P, 1)
    for t in range(P):
        done = (converged_at < t) & torch.isfinite(final)
        if bool(done.any()):
            known[t] = known[t].scatter_reduce(0, who[done], final[done], "amin")
    best_at = known[:, who]  # (P, R)
    unstopped = torch.minimum(
        zero_effort, torch.full((B,), math.inf, dtype=torch.float64).scatter_reduce(0, who, final, "amin")
    )
    hypothesis_its = int(its.sum())
    out = {
        "stem": args.stem,
        "seed": args.seed,
        "problems": B,
        "flip": args.flip,
        "solver_max_dense_residual": solver.max_dense_residual,
        "max_iterations": cap,
        "wall_s": wall,
        "hypothesis_rows": R,
        "passes": P,
        "iterations": {"zero_starts": int(iterations[zero].sum()), "hypotheses": hypothesis_its},
        "kept_from_a_hypothesis": int((found.chosen >= 0).sum()),
        "rules": [],
    }
    step = torch.arange(P)[:, None]
    for after in args.after:
        for v in args.violations:
            for margin in args.margins:
                stop = running & (step >= after) & (V <= v) & (E > (1 + margin) * best_at)
                at = first_pass(stop)
                stopped = at < P
                saved = int((its - at).clamp(min=0)[stopped].sum())
                left = torch.where(stopped, math.inf, final)
                kept = torch.minimum(
                    zero_effort, torch.full((B,), math.inf, dtype=torch.float64).scatter_reduce(0, who, left, "amin")
                )
                changed = ~(kept <= unstopped * (1 + SAME)) & torch.isfinite(unstopped)
                rise = (kept[changed] / unstopped[changed] - 1).tolist()
                out["rules"].append(
                    {
                        "after": after,
                        "violation": v,
                        "margin": margin,
                        "stopped": int(stopped.sum()),
                        "stopped_would_converge": int((stopped & torch.isfinite(final)).sum()),
                        "saved_iterations": saved,
                        "saved_share_of_hypotheses": saved / max(hypothesis_its, 1),
                        "saved_share_of_all": saved / max(hypothesis_its + int(iterations[zero].sum()), 1),
                        "problems_changed": int(changed.sum()),
                        "largest_rise": max(rise) if rise else 0.0,
                    }
                )
    print(
        f"seed {args.seed}: {B} problems, {R} hypothesis rows, {P} passes, wall {wall:.1f} s; element-iterations: "
        f"zero starts {out['iterations']['zero_starts']}, hypotheses {hypothesis_its}"
    )
    print("after  max|C| <=  margin  stopped (would converge)  saved (of hypotheses)  problems changed (largest rise)")
    for r in out["rules"]:
        print(
            f"{r['after']:5d}  {r['violation']:9.0e}  {r['margin']:6.2f}  "
            f"{r['stopped']:7d} ({r['stopped_would_converge']:4d})"
            f"  {r['saved_iterations']:7d} ({100 * r['saved_share_of_hypotheses']:5.1f}%)"
            f"  {r['problems_changed']:3d} ({100 * r['largest_rise']:.2f}%)"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
