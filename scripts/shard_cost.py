"""Cost of one real shard: ``python scripts/shard_cost.py <dataset> <shard_size> <folder>``.

Generates shard 0 of the dataset config ``configs/dataset/<dataset>.yaml`` (its defaults otherwise)
with ``shard_size`` problems into ``folder`` and prints, as JSON, the wall time, the process's CPU time
(what a dedicated core takes, also on a busy machine), the CPU time per problem, the shard's bytes
and per problem, the statuses and the peak resident memory of the process. docs/cluster.md's recipe
for 10^6 samples comes from it.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

from hydra import compose, initialize_config_dir

import torch_effort as te
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_generation


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", help="a config of configs/dataset/, e.g. toy2 or monkey_handstand")
    parser.add_argument("shard_size", type=int, help="problems in the shard")
    parser.add_argument("folder", help="where to write it (a fresh folder)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    """Generate the shard and return (and print) its figures."""
    args = parse_args(argv)
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="shard_cost"):
        cfg = compose(config_name="generate", overrides=[f"+dataset={args.dataset}", f"output={args.folder}"])
    built = build_generation(cfg)
    wall, cpu = time.perf_counter(), time.process_time()
    manifest = te.datasets.generate(
        args.folder, built.transcription, built.distribution, args.shard_size, 1, 0, built.solver
    )
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    shard = manifest["shards"][0]
    record = {
        "dataset": args.dataset,
        "shard_size": args.shard_size,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "cpu_per_problem_s": round(cpu / args.shard_size, 4),
        "bytes": shard["bytes"],
        "bytes_per_problem": round(shard["bytes"] / args.shard_size),
        "status_counts": shard["status_counts"],
        "peak_rss_MiB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
    }
    print(json.dumps(record))
    return record


if __name__ == "__main__":
    main()
