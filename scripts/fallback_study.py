"""What ``te.Fallback`` adds to a held-out folder's composition (not a test).

``te.Fallback(first, second)`` runs ``second`` only on the problems ``first`` left without a converged
result (one sub-batch) and keeps the lower per problem. For a folder of ``scripts/held_out.py`` this
replays it on the recorded composition (``--entry``, default ``with_flip_and_hopping``): per set, the
problems are drawn again as the benchmark drew them (``distribution.sample(problems, seed)``), the
ones the composition left unconverged are solved by ``second`` in one batch with the set's solver
(its iteration cap and, where the set had it, the dense bound), and the set's record gains the entry
``with_fallback``: the composition's per-problem result where it converged, the fallback's where that
converged, and the wall time of both (the composition's recorded one plus the fallback's measured
now). The sets are then pooled as ``held_out.py pool`` pools them. ``second`` is
``te.MultiStart(k=--k, seed=--seed)`` (the zero start and ``k`` random ones), after the reference's
duration continuation with ``--continuation`` (``te.Then(te.Continuation(duration, --start, --step),
...)`` as the benchmark's reference), then ``--hops`` rounds of ``te.BasinHopping``::

    PYTHONPATH=. OMP_NUM_THREADS=1 python scripts/fallback_study.py docs/benchmarks/held-out/monkey_posture \\
        --k 8 --json docs/benchmarks/fallback-monkey_posture.json

The sets' records are not changed. The wall of the fallback is measured on this machine now, the
composition's when its set was measured: compare the load averages (printed, and in the JSON).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import held_out  # noqa: E402

import torch_effort as te  # noqa: E402
from surrogate.network import SurrogateNetwork  # noqa: E402
from torch_effort.io import write_json  # noqa: E402

REACH = held_out.REACH


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a folder of scripts/held_out.py (settings.json and <seed>.json)")
    parser.add_argument("--entry", default="with_flip_and_hopping", help="the composition the fallback follows")
    parser.add_argument("--k", type=int, default=8, help="random starts of the fallback's multi-start (default 8)")
    parser.add_argument("--seed", type=int, default=5150, help="the seed of its starts (default 5150)")
    parser.add_argument(
        "--continuation", action="store_true", help="start the multi-start from the reference's duration continuation"
    )
    parser.add_argument("--hops", type=int, default=0, help="rounds of basin hopping after it (default none)")
    parser.add_argument("--hop-k", type=int, default=8, help="perturbations per round (default 8)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.k < 0 or args.hops < 0 or args.hop_k < 1:
        parser.error(f"--k, --hops: at least 0; --hop-k: at least 1; got {args.k}, {args.hops}, {args.hop_k}")
    return args


def _option(benchmark_args: list[str], name: str) -> str | None:
    return benchmark_args[benchmark_args.index(name) + 1] if name in benchmark_args else None


def fallback_search(args, benchmark_args: list[str]):
    """The strategy ``second`` and its description."""
    search = te.MultiStart(k=args.k, seed=args.seed)
    text = f"MultiStart(k={args.k}, seed={args.seed})"
    if args.continuation:
        start, step = float(_option(benchmark_args, "--start")), float(_option(benchmark_args, "--step"))
        search = te.Then(
            te.Continuation(field="duration", start=start, step=step, grow=1.0, min_step=step / 16), search
        )
        text = f"Then(Continuation(duration, start={start:g}, step={step:g}, grow=1), {text})"
    if args.hops:
        search = te.BasinHopping(rounds=args.hops, k=args.hop_k, seed=args.seed + 1, first=search)
        text = f"BasinHopping(rounds={args.hops}, k={args.hop_k}, first={text})"
    return search, text


def with_fallback(record: dict, entry: str, found: te.Solution | None, redo: list[int], wall: float, text: str) -> dict:
    """``record`` (a copy) whose first surrogate gains ``with_fallback``: ``entry`` with the fallback's
    results on the problems ``redo`` where they converged."""
    record = copy.deepcopy(record)
    surrogate = record["surrogates"][0]
    base = held_out._entry(surrogate, entry)
    pp = copy.deepcopy(base["per_problem"])
    ref = record["per_problem"]["reference"]["effort"]
    converted = 0
    for j, i in enumerate(redo):
        if found is None or not bool(found.converged[j]):
            continue
        converted += 1
        effort = float(found.effort[j])
        pp["effort"][i] = effort
        pp["iterations"][i] = int(found.iterations[j])
        if "status" in pp:
            pp["status"][i] = int(found.status[j])
        pp["reached"][i] = ref[i] is None or effort <= ref[i] * (1 + REACH)
    surrogate["with_fallback"] = {
        "search": f"Fallback({base['search']}, {text})",
        "wall_s": base["wall_s"] + wall,
        "fallback_wall_s": wall,
        "fallback_problems": len(redo),
        "fallback_converged": converted,
        "per_problem": pp,
    }
    return record


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    settings = json.loads((args.folder / held_out.SETTINGS).read_text())
    benchmark_args = settings["benchmark_args"]
    stem = benchmark_args[0]
    for ext, sha in (settings.get("files_sha256") or {}).get(stem, {}).items():
        if hashlib.sha256(Path(f"{stem}.{ext}").read_bytes()).hexdigest() != sha:
            raise SystemExit(f"fallback_study: {stem}.{ext} is not the file {args.folder}'s sets were measured with")
    spec = SurrogateNetwork.load(stem).spec
    model = te.models.from_record(spec["model"])
    tr = te.Transcription.from_record(model, spec["transcription"])
    distribution = te.ProblemDistribution.from_dict(model, spec["training"]["dataset"]["distribution"])
    search, text = fallback_search(args, benchmark_args)
    records = held_out.read_folder(args.folder)
    if not records:
        raise SystemExit(f"fallback_study: {args.folder} has no sets")
    out: dict = {
        "folder": str(args.folder),
        "entry": args.entry,
        "fallback": text,
        "load_average_start": list(os.getloadavg()),
        "sets": {},
    }
    changed = {}
    for seed, record in records.items():
        base = held_out._entry(record["surrogates"][0], args.entry)
        redo = [i for i, e in enumerate(base["per_problem"]["effort"]) if e is None]
        solver = dataclasses.replace(
            te.Solver.for_dtype(torch.float64),
            max_iterations=record["max_iterations"],
            max_dense_residual=record["solver_max_dense_residual"],
        )
        found, wall = None, 0.0
        if redo:
            problems = distribution.sample(record["problems"], seed).take(torch.tensor(redo))
            t = time.perf_counter()
            found = search.search(tr, problems, solver=solver, throw=False).solution
            wall = time.perf_counter() - t
        changed[seed] = with_fallback(record, args.entry, found, redo, wall, text)
        ref = record["per_problem"]["reference"]["effort"]
        entry = changed[seed]["surrogates"][0]["with_fallback"]
        out["sets"][seed] = {
            "redone": redo,
            "reference_converged": [ref[i] is not None for i in redo],
            "converged": [entry["per_problem"]["effort"][i] is not None for i in redo],
            "reached": [entry["per_problem"]["reached"][i] for i in redo],
            "wall_s": wall,
        }
        print(f"set {seed}: {len(redo)} unconverged, fallback converged {entry['fallback_converged']}, {wall:.1f} s")
    out["load_average_end"] = list(os.getloadavg())
    pooled = held_out.pool(changed)
    out["pooled"] = {
        name: pooled["surrogates"][0][name] for name in (args.entry, "with_fallback") if name in pooled["surrogates"][0]
    }
    out["reference"], out["cold"], out["problems"] = pooled["reference"], pooled["cold"], pooled["problems"]
    for name, e in out["pooled"].items():
        print(
            f"{name}: reaches {e['reaches_reference']} of {pooled['problems']}, converged {e['converged']}, kept "
            f"median {e['iterations_median']:g}, ref/warm {e['wall_ratio_reference_over_warm']:.2f}x "
            f"({e['wall_ratio_reference_over_warm_per_set']['min']:.1f}-"
            f"{e['wall_ratio_reference_over_warm_per_set']['max']:.1f}), worse than cold {e['worse_than_cold']}"
        )
    print(f"load average {out['load_average_start'][0]:.2f} -> {out['load_average_end'][0]:.2f}")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
