"""How good a dataset's labels are: a sample of its problems re-solved by a stronger search.

The labels of a family dataset are the lowest minimum its label search found (``search=labels``,
configs/search/labels.yaml). This script draws a seeded sample of the dataset's rows, rebuilds their
problems exactly, and searches each again with a stronger search, independent of the label's
(other seeds): ``Then(Continuation(duration from --start in steps of --step), MultiStart(k = --factor
times the label search's k, zero start included))``, i.e. a duration continuation whose end is one
start of a multi-start with four times the random starts. It reports how often the stronger search
finds a lower minimum (by more than 1e-6 relative) and by how much, how often the labels are lower,
and writes that to the dataset card, ``<folder>/_label_quality.json`` (a leading ``_``: pyarrow and
pandas skip it; the dataset's reader does not read it)::

    PYTHONPATH=. python scripts/label_quality.py /work/data/toy2_wide --sample 64 --start 1 --step 0.5
    PYTHONPATH=. python scripts/label_quality.py /work/data/monkey_posture --sample 8 --start 20 --step 10

Run it with one thread (it sets it) and ``nice -n 10`` on a shared machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import torch

import torch_effort as te
from torch_effort.datasets import SolutionDataset
from torch_effort.io import write_json
from torch_effort.verification import dense_residual_of

CARD = "_label_quality.json"
LOWER = 1e-6  # relative: a minimum this much below the label counts as lower


def label_k(search: dict) -> int:
    """The random starts per problem of the label search's multi-start stage (its largest ``k``)."""
    ks = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("kind") == "multi_start":
                ks.append(int(node.get("k", 0)))
            for value in node.values():
                walk(value)

    walk(search)
    return max(ks) if ks else 8


def finite(record):
    """``record`` with infinite numbers as ``None`` (JSON has no infinity; ``max_step`` may be one)."""
    if isinstance(record, dict):
        return {k: finite(v) for k, v in record.items()}
    if isinstance(record, (list, tuple)):
        return [finite(v) for v in record]
    return None if isinstance(record, float) and not math.isfinite(record) else record


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", help="a dataset folder (python -m torch_effort.generate)")
    parser.add_argument("--sample", type=int, default=16, help="rows to re-solve (default 16)")
    parser.add_argument("--seed", type=int, default=0, help="of the sample and of the stronger search's starts")
    parser.add_argument("--factor", type=int, default=4, help="random starts: this times the label search's k")
    parser.add_argument("--start", type=float, required=True, help="the continuation's first duration")
    parser.add_argument("--step", type=float, required=True, help="its step (fixed: grow 1)")
    parser.add_argument(
        "--max-dense-residual",
        type=float,
        default=1.0,
        help="a label whose max |A_p| between the nodes exceeds this breaks Newton there (default 1.0)",
    )
    parser.add_argument("--output", help=f"the card (default <folder>/{CARD})")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    folder = Path(args.folder)
    data = SolutionDataset(folder, converged_only=False)
    config = data.manifest["config"]
    model = te.models.from_record(config["model"])
    tr = te.Transcription.from_record(model, config["transcription"])
    solver = dataclasses.replace(  # the label search's cap and dense bound (UNRESOLVED), so both searches compare
        te.Solver.for_dtype(torch.float64),
        max_iterations=int(config["solver"].get("max_iterations", 1000)),
        max_dense_residual=config["solver"].get("max_dense_residual"),
    )
    N = len(data)
    g = torch.Generator().manual_seed(args.seed)
    rows = torch.randperm(N, generator=g)[: min(args.sample, N)].sort().values
    problems = te.ProblemBatch.from_columns(model, data.input_names, data.inputs[rows])
    label = data.effort[rows]
    label_ok = data.status[rows] == int(te.Status.CONVERGED)
    k = args.factor * label_k(config.get("search") or config.get("start_options") or {})
    strong = te.Then(
        te.Continuation(field="duration", start=args.start, step=args.step, grow=1.0, min_step=args.step / 16),
        te.MultiStart(k=k, seed=1_000_003 + args.seed),
    )
    clock = time.perf_counter()
    found = strong.search(tr, problems, solver=solver, throw=False)
    wall = time.perf_counter() - clock
    s = found.solution
    strong_ok = s.converged.cpu()
    effort = s.effort.detach().cpu().to(torch.float64)
    both = label_ok & strong_ok
    gain = torch.where(both, (label - effort) / label, torch.zeros_like(label))
    lower = both & (gain > LOWER)
    higher = both & (gain < -LOWER)
    only_strong = strong_ok & ~label_ok
    lows = gain[lower]
    # physics between the nodes: every converged label's dense |A_p| and the strong search's solutions'
    every = torch.nonzero(data.status == int(te.Status.CONVERGED)).squeeze(1)
    all_problems = te.ProblemBatch.from_columns(model, data.input_names, data.inputs[every])
    dense = dense_residual_of(tr, all_problems, data.coefficients[every]).cpu()
    strong_dense = dense_residual_of(tr, problems, s.coefficients.detach()).cpu()
    bound = args.max_dense_residual
    physics = {
        "what": (
            "max |A_p| between the collocation nodes (torch_effort.verification.dense_residual_of, 20 points "
            "per interval) of every converged label: a label above max_dense_residual obeys Newton only at "
            "the nodes (surrogate training leaves such rows out with max_dense_residual)"
        ),
        "max_dense_residual": bound,
        "converged_labels": int(every.numel()),
        "labels_above": int((~(dense <= bound)).sum()),
        "quantiles": {
            q: float(dense.quantile(float(q))) if dense.numel() else None for q in ("0.5", "0.9", "0.99", "1.0")
        },
        "strong_lower_above": int((lower & ~(strong_dense <= bound)).sum()),
    }
    card = {
        "what": (
            "a sample of this dataset's problems re-solved by a stronger search: how often it finds a lower "
            "minimum than the label (by more than 1e-6 relative) and by how much"
        ),
        "command": "python scripts/label_quality.py " + " ".join(str(a) for a in (argv or __import__("sys").argv[1:])),
        "dataset_rows": N,
        "sample": int(rows.numel()),
        "sample_seed": args.seed,
        "strong_search": finite(strong.describe()),
        "random_starts_per_problem": k,
        "label_converged": int(label_ok.sum()),
        "strong_converged": int(strong_ok.sum()),
        "both_converged": int(both.sum()),
        "strong_lower": int(lower.sum()),
        "strong_lower_fraction": float(lower.sum()) / max(1, int(both.sum())),
        "strong_lower_gain_median": float(lows.median()) if lows.numel() else 0.0,
        "strong_lower_gain_max": float(lows.max()) if lows.numel() else 0.0,
        "label_lower": int(higher.sum()),
        "label_lower_gain_max": float((-gain[higher]).max()) if bool(higher.any()) else 0.0,
        "equal": int((both & ~lower & ~higher).sum()),
        "strong_converged_where_label_failed": int(only_strong.sum()),
        "physics": physics,
        "wall_time_s": wall,
        "solves": found.report.solves,
        "starts": found.report.starts,
        "threads": 1,
        "problems": [
            {
                "sample": int(data.sample[r]),
                "label": float(label[i]) if bool(label_ok[i]) else None,
                "strong": float(effort[i]) if bool(strong_ok[i]) else None,
                "relative_gain": float(gain[i]) if bool(both[i]) else None,
                "strong_dense_residual": float(strong_dense[i]) if bool(strong_ok[i]) else None,
            }
            for i, r in enumerate(rows.tolist())
        ],
        "versions": {"torch_effort": te.__version__, "torch": torch.__version__},
    }
    out = Path(args.output) if args.output else folder / CARD
    write_json(out, card)
    print(
        f"{folder}: {card['sample']} of {N} rows; label converged {card['label_converged']}, strong "
        f"{card['strong_converged']}; strong lower in {card['strong_lower']}/{card['both_converged']} "
        f"(median gain {card['strong_lower_gain_median']:.3g}, max {card['strong_lower_gain_max']:.3g}); label lower "
        f"in {card['label_lower']}; equal {card['equal']}; {wall:.0f} s -> {out}"
    )
    print(
        f"  dense |A_p| of the {physics['converged_labels']} converged labels: "
        f"median {physics['quantiles']['0.5']:.3g}, max {physics['quantiles']['1.0']:.3g}; "
        f"{physics['labels_above']} above {bound:g}; strong-lower solutions above it: {physics['strong_lower_above']}"
    )
    return 0 if math.isfinite(wall) else 1


if __name__ == "__main__":
    raise SystemExit(main())
