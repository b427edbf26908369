"""Labels through the surrogate's own hypotheses, beside the family's label search, on the same shards
(not a test; a measurement for docs/families.md).

Generates the same shards of a surrogate's family twice with ``te.datasets.generate`` (resumable
folders under ``--out``): once with the label search the surrogate's own dataset used (rebuilt from
``spec["training"]["dataset"]["search"]`` and checked against it), once with
``BasinHopping(rounds=1, k=--hop-k, first=HypothesisStart(surrogate, flip=--flip))`` (the zero start,
the K hypotheses and their flipped images, then one round of hopping around the kept solve), both
under the family's dataset solver (the labels' cap and, by default, the dense bound 1.0). Prints
each one's wall time per problem and, per problem, which found the lower converged effort::

    PYTHONPATH=. python scripts/surrogate_labels.py surrogate/artifacts/monkey_posture --shards 2 \\
        --shard-size 16 --seed 818181 --flip alpha --out build/surrogate_labels

A folder already complete is not solved again (its wall time is then the one recorded in the
``--json`` of the run that made it, if any).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import pyarrow.parquet as pq
import torch

import torch_effort as te
from surrogate.hypotheses import HypothesisStart
from surrogate.network import SurrogateNetwork, family_of
from surrogate.warm_start import OnnxWarmStart

SAME = 1e-6  # relative: two efforts within this are the same minimum


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stem", help="a surrogate: STEM.json/.pt/.onnx")
    parser.add_argument("--shards", type=int, default=2)
    parser.add_argument("--shard-size", type=int, default=16)
    parser.add_argument("--seed", type=int, required=True, help="the generation seed (not a dataset's)")
    parser.add_argument("--flip", nargs="+", default=[], metavar="COORDINATE")
    parser.add_argument("--hop-k", type=int, default=4)
    parser.add_argument("--max-dense-residual", type=float, default=1.0, help="the solver's dense bound (0: none)")
    parser.add_argument("--out", type=Path, required=True, help="folder of the two generated datasets")
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def strategy_from_record(record: dict):
    """The strategy a dataset's ``config.search`` record describes (the kinds the label searches use:
    ``then``, ``neighbour_continuation``, ``multi_start``)."""
    kind = record["kind"]
    if kind == "then":
        return te.Then(
            strategy_from_record(record["first"]), strategy_from_record(record["second"]), keep=record["keep"]
        )
    if kind == "neighbour_continuation":
        root = record.get("root")
        return te.search.NeighbourContinuation(root=None if root is None else strategy_from_record(root))
    if kind == "multi_start":
        return te.MultiStart(k=record["k"], scale=record["scale"], decay=record["decay"], zero=record["zero"])
    raise SystemExit(f"the surrogate dataset's search has a kind this script does not rebuild: {kind!r}")


def without_seeds(record):
    """A describe() record without its ``seed`` fields (a dataset's record leaves them out)."""
    if isinstance(record, dict):
        return {k: without_seeds(v) for k, v in record.items() if k != "seed"}
    return record


def read(folder: Path) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
    """Every row's sample index, effort (``inf`` unless converged) and start label, by sample."""
    tables = [pq.read_table(f) for f in sorted(folder.glob("shard-*.parquet"))]
    sample = torch.tensor([v for t in tables for v in t.column("sample").to_pylist()])
    status = [v for t in tables for v in t.column("status").to_pylist()]
    effort = torch.tensor([v for t in tables for v in t.column("effort").to_pylist()], dtype=torch.float64)
    start = [v for t in tables for v in t.column("start").to_pylist()]
    effort = torch.where(torch.tensor([s == "CONVERGED" for s in status]), effort, math.inf)
    order = sample.argsort()
    return sample[order], effort[order], [start[i] for i in order.tolist()]


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    spec = SurrogateNetwork.load(args.stem).spec
    model, tr, distribution, cap = family_of(spec)
    solver = dataclasses.replace(
        te.Solver.for_dtype(torch.float64), max_iterations=cap, max_dense_residual=args.max_dense_residual or None
    )
    recorded = spec["training"]["dataset"].get("search")
    if recorded is None:
        raise SystemExit(f"{args.stem}: its dataset record has no label search (start_strategy search)")
    labels = strategy_from_record(recorded)
    described = json.loads(json.dumps(without_seeds(labels.describe())))
    if described != recorded:
        raise SystemExit(f"the label search rebuilt here {described} is not the surrogate dataset's {recorded}")
    surrogate = OnnxWarmStart(Path(args.stem).with_suffix(".onnx"), intra_op_num_threads=1)
    hypotheses = te.BasinHopping(rounds=1, k=args.hop_k, first=HypothesisStart(surrogate, flip=tuple(args.flip)))
    out: dict = {
        "stem": args.stem,
        "problems": args.shards * args.shard_size,
        "seed": args.seed,
        "max_iterations": cap,
        "solver_max_dense_residual": solver.max_dense_residual,
        "threads": 1,
        "load_average_start": list(__import__("os").getloadavg()),
        "searches": {},
    }
    for name, search in (("labels", labels), ("hypotheses", hypotheses)):
        folder = args.out / name
        clock = time.perf_counter()
        manifest = te.datasets.generate(
            folder, tr, distribution, args.shard_size, args.shards, args.seed, solver, search=search
        )
        wall = time.perf_counter() - clock
        out["searches"][name] = {
            "search": manifest["config"].get("search"),
            "wall_s": wall,
            "wall_per_problem_s": wall / out["problems"],
            "totals": manifest["totals"],
        }
    s_a, e_a, _ = read(args.out / "labels")
    s_b, e_b, start_b = read(args.out / "hypotheses")
    if not torch.equal(s_a, s_b):
        raise SystemExit("the two folders hold different samples")
    both = torch.isfinite(e_a) & torch.isfinite(e_b)
    lower_b = (e_b < e_a * (1 - SAME)) | (torch.isfinite(e_b) & ~torch.isfinite(e_a))
    lower_a = (e_a < e_b * (1 - SAME)) | (torch.isfinite(e_a) & ~torch.isfinite(e_b))
    gap = torch.where(both, e_a / e_b - 1, torch.nan)
    out["comparison"] = {
        "converged": {"labels": int(torch.isfinite(e_a).sum()), "hypotheses": int(torch.isfinite(e_b).sum())},
        "hypotheses_lower": int(lower_b.sum()),
        "labels_lower": int(lower_a.sum()),
        "same": int((both & ~lower_a & ~lower_b).sum()),
        "labels_above_hypotheses_by_median_when_lower": float(gap[lower_b & both].median())
        if bool((lower_b & both).any())
        else None,
        "hypotheses_above_labels_by_median_when_higher": float((e_b / e_a - 1)[lower_a & both].median())
        if bool((lower_a & both).any())
        else None,
        "hypotheses_kept_start": {s: start_b.count(s) for s in sorted(set(start_b))},
    }
    out["load_average_end"] = list(__import__("os").getloadavg())
    for name, rec in out["searches"].items():
        print(f"{name}: {rec['wall_s']:.1f} s ({rec['wall_per_problem_s']:.2f} s a problem), totals {rec['totals']}")
    print(json.dumps(out["comparison"], indent=1))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
