"""How smooth a dataset's effort is in its inputs, per start strategy (issue 10, item 5).

Generates the lazy monkey's hand-stand family (configs/dataset/monkey_handstand.yaml: T in [55, 65],
+-0.02 rad of jitter on every boundary angle, N_a = 12, N_p = 120, the paper's power) with each start
strategy (zero, best_of_k, continuation) on the same problems, then measures:

* ``jump fraction``: over the converged samples, each warm-started from the stored solution of its
  nearest neighbour in input space (inputs standardised per column), the fraction that lands on a
  different minimum than the one stored (effort or coefficients apart by more than
  torch_effort.search.MinimumTolerance's defaults): 0 means one branch of minima, a map a surrogate
  can learn;
* the mean effort and the converged fraction; the wall time of generation.

    python scripts/dataset_smoothness.py --shards 2 --shard-size 12 --out docs/benchmarks/smoothness.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import torch
from hydra import compose, initialize_config_dir

import torch_effort as te
from torch_effort import datasets
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_generation
from torch_effort.io import jsonable
from torch_effort.search import MinimumTolerance


def family():
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="smoothness"):
        cfg = compose(config_name="generate", overrides=["+dataset=monkey_handstand"])
    return build_generation(cfg)


def jump_fraction(tr, solver, data: datasets.SolutionDataset, problems: te.ProblemBatch) -> dict:
    """Warm-start every converged sample from its nearest converged neighbour's coefficients."""
    ok = data.status == te.Status.CONVERGED
    idx = ok.nonzero().squeeze(1)
    X = data.inputs[idx]
    spread = X.std(dim=0)
    keep = spread > 0
    Z = (X[:, keep] - X[:, keep].mean(dim=0)) / spread[keep]
    D = torch.cdist(Z, Z)
    D.fill_diagonal_(torch.inf)
    nearest = D.argmin(dim=1)
    sub = problems.take(idx)
    again = te.solve(tr, sub, initial=data.coefficients[idx[nearest]], solver=solver, throw=False)
    tol = MinimumTolerance()
    stored_e, stored_x = data.effort[idx], data.coefficients[idx]
    same_effort = (again.effort - stored_e).abs() <= tol.effort * stored_e.abs().clamp(min=1.0)
    scale = stored_x.abs().amax(dim=1).clamp(min=1.0)
    same_x = (again.coefficients - stored_x).abs().amax(dim=1) <= tol.coefficients * scale
    same = again.converged & same_effort & same_x
    return {
        "pairs": int(idx.numel()),
        "different_minimum": int((~same).sum()),
        "jump_fraction": float((~same).double().mean()) if idx.numel() else None,
        "warm_start_not_converged": int((~again.converged).sum()),
        "lower_from_neighbour": int((again.converged & (again.effort < stored_e - tol.effort)).sum()),
    }


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; ``cases`` is the list of start strategies (an unknown one is an error)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shards", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=12)
    parser.add_argument("--k", type=int, default=3, help="random starts of best_of_k (and the continuation's root)")
    parser.add_argument("--strategies", dest="cases", default=",".join(datasets.START_STRATEGIES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    args.cases = args.cases.split(",")
    unknown = [s for s in args.cases if s not in datasets.START_STRATEGIES]
    if unknown:
        parser.error(f"--strategies: unknown {unknown}; expected names from {list(datasets.START_STRATEGIES)}")
    return args


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    built = family()
    tr, dist, solver = built.transcription, built.distribution, built.solver
    problems = [dist.shard(i, args.shard_size, args.seed) for i in range(args.shards)]
    rows = []
    print(f"monkey hand-stand family: {args.shards} shards of {args.shard_size}, N_a = 12, N_p = 120")
    print(f"{'strategy':<14} {'converged':>9} {'mean effort':>12} {'jump fraction':>14} {'pairs':>6} {'gen s':>7}")
    for strategy in args.cases:
        options = {} if strategy == "zero" else {"k": args.k}
        with tempfile.TemporaryDirectory() as folder:
            clock = time.perf_counter()
            datasets.generate(
                folder,
                tr,
                dist,
                args.shard_size,
                args.shards,
                args.seed,
                solver,
                start_strategy=strategy,
                start_options=options,
            )
            wall = time.perf_counter() - clock
            data = datasets.SolutionDataset(folder)
            table = datasets.read_table(folder)
            starts = table.column("start").to_pylist()
        all_problems = _concatenate(problems)
        smooth = jump_fraction(tr, solver, data, all_problems)
        ok = data.status == te.Status.CONVERGED
        mean = float(data.effort[ok].mean()) if bool(ok.any()) else float("nan")
        print(
            f"{strategy:<14} {int(ok.sum()):>4}/{len(data):<4} {mean:>12.5f} {smooth['jump_fraction']:>14.3f} "
            f"{smooth['pairs']:>6} {wall:>7.1f}",
            flush=True,
        )
        rows.append(
            {
                "strategy": strategy,
                "options": options,
                "converged": int(ok.sum()),
                "samples": len(data),
                "mean_effort": mean,
                "generation_wall_time_s": wall,
                "starts": {s: starts.count(s) for s in sorted(set(starts))},
                **smooth,
            }
        )
    if args.out:
        record = {
            "family": "monkey_handstand",
            "shards": args.shards,
            "shard_size": args.shard_size,
            "seed": args.seed,
            "k": args.k,
            "results": rows,
        }
        with open(args.out, "w") as f:
            json.dump(jsonable(record), f, indent=1)
        print(f"wrote {args.out}")


def _concatenate(batches: list[te.ProblemBatch]) -> te.ProblemBatch:
    first = batches[0]
    return te.ProblemBatch(
        first.model,
        torch.cat([b.start_position for b in batches]),
        torch.cat([b.end_position for b in batches]),
        torch.cat([b.start_velocity for b in batches]),
        torch.cat([b.end_velocity for b in batches]),
        torch.cat([b.t0 for b in batches]),
        torch.cat([b.t1 for b in batches]),
        {k: torch.cat([b.parameters[k] for b in batches]) for k in first.parameters},
        dtype=first.dtype,
    )


if __name__ == "__main__":
    main()
