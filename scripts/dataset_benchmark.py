"""Dataset generation against bare solves: is anything but the solver the bottleneck? (issue 10, item 8)

For each case, the same shards are solved twice in one process, alternating: once by
``te.datasets.generate`` into a fresh folder (sampling, solving, Parquet, checksums, manifest), once
by a bare ``te.solve`` of ``distribution.shard(i, shard_size, seed)``. Printed: problems per second of
each and their ratio (target: generation >= 90% of the bare solves), the disk per problem, and the
time outside ``te.solve`` in the generator. Both use one thread (the solver's default).

    PYTHONPATH=. python scripts/dataset_benchmark.py                       # toy2 and monkey_handstand
    PYTHONPATH=. python scripts/dataset_benchmark.py --cases toy2 --shards 8 --shard-size 64 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

import torch_effort as te
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_generation

CASES = ("toy2", "monkey_handstand")  # configs/dataset/<name>.yaml, as `+dataset=<name>` runs them


def build(name: str):
    """The transcription, distribution and solver that ``python -m torch_effort.generate +dataset=name`` uses."""
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        cfg = compose("generate", overrides=[f"+dataset={name}"])
    g = build_generation(cfg)
    return g.transcription, g.distribution, g.solver


def run_case(name: str, shards: int, shard_size: int, seed: int, repeats: int) -> dict:
    tr, dist, solver = build(name)
    te.solve(tr, dist.shard(0, 2, seed), solver=solver, throw=False)  # one-time set-up out of the timings
    bare, gen, outside, disk = [], [], [], []
    for _ in range(repeats):
        start = time.perf_counter()
        solved = 0
        for i in range(shards):
            sol = te.solve(tr, dist.shard(i, shard_size, seed), solver=solver, throw=False)
            solved += sol.batch_size
        bare.append(time.perf_counter() - start)
        folder = Path(tempfile.mkdtemp(prefix="dataset-benchmark-"))
        try:
            start = time.perf_counter()
            manifest = te.datasets.generate(
                folder, tr, dist, shard_size=shard_size, n_shards=shards, seed=seed, solver=solver
            )
            gen.append(time.perf_counter() - start)
            outside.append(gen[-1] - sum(s["solve_wall_time_s"] for s in manifest["shards"]))
            disk.append(sum(p.stat().st_size for p in folder.glob("shard-*.parquet")))
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    n = shards * shard_size
    b, g = statistics.median(bare), statistics.median(gen)
    return {
        "case": name,
        "problems": n,
        "shards": shards,
        "shard_size": shard_size,
        "repeats": repeats,
        "bare_s": bare,
        "generate_s": gen,
        "bare_problems_per_s": n / b,
        "generate_problems_per_s": n / g,
        "ratio": b / g,
        "outside_solve_s": outside,
        "disk_bytes_per_problem": statistics.median(disk) / n,
    }


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", default=",".join(CASES), help="comma list of " + ",".join(CASES))
    p.add_argument("--shards", type=int, default=4)
    p.add_argument("--shard-size", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=2, help="alternating bare/generate runs; medians reported")
    p.add_argument("--output", default=None, help="JSON path for the figures")
    args = p.parse_args(argv)
    args.cases = args.cases.split(",")
    for c in args.cases:
        if c not in CASES:
            p.error(f"--cases: unknown case {c!r}; expected some of {sorted(CASES)}")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    cases = args.cases
    torch.set_num_threads(1)
    results = [run_case(c, args.shards, args.shard_size, args.seed, args.repeats) for c in cases]
    head = ("case", "problems", "bare /s", "generate /s", "ratio", "outside solve s", "B/problem")
    print(f"{head[0]:<17} " + " ".join(f"{h:>{max(9, len(h))}}" for h in head[1:]))
    for r in results:
        cells = (
            f"{r['problems']}",
            f"{r['bare_problems_per_s']:.2f}",
            f"{r['generate_problems_per_s']:.2f}",
            f"{r['ratio']:.3f}",
            f"{statistics.median(r['outside_solve_s']):.3f}",
            f"{r['disk_bytes_per_problem']:.0f}",
        )
        print(f"{r['case']:<17} " + " ".join(f"{c:>{max(9, len(h))}}" for c, h in zip(cells, head[1:])))
    if args.output:
        Path(args.output).write_text(json.dumps(results, indent=2) + "\n")
    return results


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
