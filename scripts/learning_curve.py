"""Validation figures against dataset size and the number of hypotheses (not a test).

One validation set for every run: a seeded 15% of the dataset's converged rows. The training rows of
a run are the first ``fraction`` of the rest (in a seeded order), so a quarter is inside the half,
the half inside the whole; each run trains with the family's options (``configs/surrogate/<name>.yaml``,
``--epochs`` and ``--patience`` overriding) and ``hypotheses = K``, its early stopping on its own
split, and is measured on the common validation rows (``surrogate.train.evaluate``: the chosen
hypothesis's coefficient error, effort gap and max|A_p|; the best of K's error; how often the value
head chooses the best). The networks of the whole dataset are saved (``<out>/K<K>.json/.pt/.onnx``)
for ``scripts/family_benchmark.py``::

    PYTHONPATH=. python scripts/learning_curve.py configs/surrogate/toy2_wide.yaml --out build/curves/toy2_wide \\
        --fractions 0.25 0.5 1 --hypotheses 1 2 4 8 --json docs/benchmarks/curve-toy2_wide.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf

from surrogate.data import load_dataset
from surrogate.export import export_onnx
from surrogate.train import evaluate, options_from_mapping, train


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("config", help="a file of configs/surrogate/ (its data and training options)")
    parser.add_argument("--data", help="the dataset folder (default the config's)")
    parser.add_argument("--out", type=Path, required=True, help="folder for the whole-dataset networks")
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    parser.add_argument("--hypotheses", type=int, nargs="+", default=[1, 2, 4, 8])
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--patience", type=int, default=None)
    parser.add_argument("--hidden", type=int, nargs="+", default=None, help="layer widths (default the config's)")
    parser.add_argument(
        "--max-effort",
        type=float,
        default=None,
        help="leave out rows whose label effort exceeds this (before the split; the count is printed and recorded; "
        "default the config's training.max_effort)",
    )
    parser.add_argument(
        "--max-dense-residual",
        type=float,
        default=None,
        help="leave out rows whose label's max |A_p| between the nodes exceeds this (as --max-effort; default the "
        "config's training.max_dense_residual)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    config = OmegaConf.to_container(OmegaConf.load(args.config), resolve=True)
    data = load_dataset(args.data or config["data"])
    for name in ("max_effort", "max_dense_residual"):  # the config's bound unless the command line gives one
        if getattr(args, name) is None:
            setattr(args, name, config["training"].get(name))
    keep, left_out = data.label_mask(args.max_effort, args.max_dense_residual)
    data = data.rows(keep)
    print(f"left out {left_out['left_out']} rows: {left_out}", flush=True)
    g = torch.Generator().manual_seed(args.seed)
    order = torch.randperm(len(data), generator=g)
    n_val = max(1, round(0.15 * len(data)))
    validation, rest = order[:n_val], order[n_val:]
    results = []
    for K in args.hypotheses:
        for fraction in args.fractions:
            rows = rest[: max(2, round(fraction * rest.numel()))]
            training = dict(config["training"], hypotheses=K, predicts_effort=True, progress="never")
            if args.epochs:
                training["epochs"] = args.epochs
            if args.patience:
                training["patience"] = args.patience
            if args.hidden:
                training["hidden"] = list(args.hidden)
            options = options_from_mapping(training)
            clock = time.perf_counter()
            net, report = train(data.rows(rows), options)
            wall = time.perf_counter() - clock
            figures = evaluate(net, data, validation).to_dict()
            entry = {
                "hypotheses": K,
                "fraction": fraction,
                "training_rows": int(rows.numel()),
                "validation_rows": int(validation.numel()),
                "epochs": report["epochs"],
                "best_epoch": report["best_epoch"],
                "wall_s": wall,
                "validation": figures,
            }
            results.append(entry)
            print(json.dumps(entry), flush=True)
            if fraction == max(args.fractions):
                args.out.mkdir(parents=True, exist_ok=True)
                net.spec["training"]["curve"] = {k: v for k, v in entry.items() if k != "validation"}
                # the bounds were applied to the whole dataset above, before the common split
                net.spec["training"]["curve"]["dataset_rows"] = len(data) + left_out["left_out"]
                net.spec["training"]["curve"]["left_out"] = {**left_out, "max_effort": args.max_effort}
                net.spec["training"]["curve"]["left_out"]["max_dense_residual"] = args.max_dense_residual
                net.save(args.out / f"K{K}")
                export_onnx(net, args.out / f"K{K}.onnx")
    out = {
        "config": args.config,
        "dataset": str(args.data or config["data"]),
        "rows": len(data),
        "max_effort": args.max_effort,
        "max_dense_residual": args.max_dense_residual,
        "rows_left_out": left_out["left_out"],
        "rows_above_max_effort": left_out["above_max_effort"],
        "rows_above_max_dense_residual": left_out["above_max_dense_residual"],
        "runs": results,
        "load_average": list(os.getloadavg()),
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
