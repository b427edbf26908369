#!/usr/bin/env python
"""Our solver on one accelerator, float64 and float32: one prepared script, torch + numpy only.

Run from the repository root::

    PYTHONPATH=. python scripts/gpu_benchmark.py                      # CUDA, full sizes
    PYTHONPATH=. python scripts/gpu_benchmark.py --device cpu --quick # the CI check of this script

Cases are those of ``scripts/benchmark.py`` (toy 2: N_a = 10, N_p = 100; lazy-monkey hand-stand:
N_a = 12, N_p = 120, T ~ U[55, 65]), from zero coefficients. Each (case, dtype) first solves a small
warm-up batch (not timed: kernel loading, allocator), then each batch size in increasing order; a size
whose projected time (from the previous size) exceeds ``--budget`` seconds, or that would start after
``--deadline`` seconds of total run time, is skipped and recorded as such. Throughput counts
converged problems only. Efforts are compared per problem between float32 and float64 runs.

Output: a printed table, and JSON at ``--output`` (default ``$OUT/gpu_benchmark.json`` when ``OUT``
is set, else ``results/gpu_benchmark-<time>.json``). Partial results are written after every run,
so a run cut off by a time limit still leaves its table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import problems as catalogue  # noqa: E402

import torch_effort as te  # noqa: E402


def monkey_family(batch: int, seed: int) -> te.ProblemBatch:
    g = torch.Generator().manual_seed(seed)
    t1 = 55.0 + 10.0 * torch.rand(batch, generator=g, dtype=torch.float64)
    return catalogue.monkey_handstand(t1)


CASES = {
    "toy2": (te.models.SpringMasses, 10, 100, catalogue.toy2_family),
    "monkey": (te.models.LazyMonkey, 12, 120, monkey_family),
}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--quick", action="store_true", help="tiny modes and batches (for a CPU check of the script)")
    p.add_argument("--cases", default="toy2,monkey")
    p.add_argument("--dtypes", default="float32,float64")
    p.add_argument("--batch-sizes", default=None, help="default 1024,4096,16384 (quick: 2,4)")
    p.add_argument("--warmup", type=int, default=None, help="warm-up batch size (default 64; quick 2)")
    p.add_argument("--budget", type=float, default=150.0, help="max projected seconds for one run")
    p.add_argument("--deadline", type=float, default=480.0, help="start no run after this many seconds in total")
    p.add_argument(
        "--max-iterations", type=int, default=None, help="solver iteration limit (default: the solver's own; quick 20)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--output", default=None)
    args = p.parse_args(argv)
    args.cases = args.cases.split(",")
    args.dtypes = [getattr(torch, d) for d in args.dtypes.split(",")]
    args.batch_sizes = [int(b) for b in (args.batch_sizes or ("2,4" if args.quick else "1024,4096,16384")).split(",")]
    args.warmup = args.warmup if args.warmup is not None else (2 if args.quick else 64)
    if args.max_iterations is None and args.quick:
        args.max_iterations = 20
    if args.output is None:
        if os.environ.get("OUT"):
            args.output = str(Path(os.environ["OUT"]) / "gpu_benchmark.json")
        else:
            stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
            args.output = str(REPO / "results" / f"gpu_benchmark-{stamp}.json")
    return args


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_info(device: torch.device) -> dict:
    info = {
        "device": str(device),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu_threads": torch.get_num_threads(),
    }
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        info.update(name=props.name, memory_gib=props.total_memory / 2**30, cuda=torch.version.cuda)
    else:
        info["name"] = platform.processor() or platform.machine()
    return info


def solve_once(tr, problems: te.ProblemBatch, device: torch.device, max_iterations: int | None) -> dict:
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    synchronize(device)
    start = time.perf_counter()
    # threads=None: a CPU run uses torch's thread setting, not the solver's default of one
    options = {"threads": None} if max_iterations is None else {"threads": None, "max_iterations": max_iterations}
    solver = te.Solver.for_dtype(tr.dtype, **options)
    sol = te.solve(tr, problems, solver=solver, throw=False)
    synchronize(device)
    wall = time.perf_counter() - start
    status = sol.status.cpu().numpy()
    its = sol.iterations.cpu().numpy()
    conv = status == int(te.Status.CONVERGED)
    rec = {
        "batch": problems.batch_size,
        "wall_s": wall,
        "converged": int(conv.sum()),
        "fraction_converged": float(conv.mean()),
        "problems_per_s": float(conv.sum() / wall),
        "iterations_median": float(np.median(its)),
        "iterations_max": int(its.max()),
        "iterations_p90": float(np.percentile(its, 90)),
        "max_violation_converged": float(sol.constraint_violation[torch.as_tensor(conv)].max()) if conv.any() else None,
    }
    if device.type == "cuda":
        rec["peak_memory_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    rec["_effort"] = sol.effort.detach().double().cpu().numpy()
    rec["_converged"] = conv
    return rec


def table(result: dict) -> str:
    head = (
        f"{'case':<7} {'dtype':<8} {'batch':>6} {'wall s':>9} {'conv/s':>10} {'conv':>13} "
        f"{'it med':>6} {'it max':>6} {'mem GiB':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in result["runs"]:
        if "skipped" in r:
            lines.append(f"{r['case']:<7} {r['dtype']:<8} {r['batch']:>6} skipped: {r['skipped']}")
            continue
        lines.append(
            f"{r['case']:<7} {r['dtype']:<8} {r['batch']:>6} {r['wall_s']:>9.2f} {r['problems_per_s']:>10.1f} "
            f"{r['converged']:>6}/{r['batch']:<6} {r['iterations_median']:>6.0f} {r['iterations_max']:>6} "
            f"{r.get('peak_memory_gib', float('nan')):>8.2f}"
        )
    for c in result.get("float32_vs_float64", []):
        lines.append(
            f"{c['case']} B={c['batch']}: float32 vs float64 on {c['both_converged']} problems converged in both: "
            f"median rel. effort difference {c['median_relative_difference']:.1e}, {c['above_1e-4']} above 1e-4"
        )
    return "\n".join(lines)


def write(result: dict, path: str) -> None:
    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items() if not k.startswith("_")}
        if isinstance(o, list):
            return [clean(v) for v in o]
        return o

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(clean(result), indent=2, default=str))


def main(argv=None) -> dict:
    args = parse_args(argv)
    device = torch.device(args.device)
    start_all = time.perf_counter()
    result = {
        "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
        "machine": device_info(device),
        "quick": args.quick,
        "max_iterations": args.max_iterations or "solver default",
        "runs": [],
    }
    print(json.dumps(result["machine"]), flush=True)
    by_key = {}
    for name in args.cases:
        factory, Na, Np, family = CASES[name]
        if args.quick:
            Na, Np = 3, 30
        problems64 = family(max(args.batch_sizes + [args.warmup]), args.seed)
        for dtype in args.dtypes:
            dname = str(dtype).replace("torch.", "")
            tr = te.Transcription(factory(), Na, Np, dtype=dtype, device=device)
            problems = problems64.to(dtype, device)
            warm = problems.take(torch.arange(args.warmup, device=problems.start_position.device))
            solve_once(tr, warm, device, args.max_iterations)
            per_problem = None
            for B in sorted(args.batch_sizes):
                elapsed = time.perf_counter() - start_all
                skip = None
                if per_problem is not None and per_problem * B > args.budget:
                    skip = f"projected {per_problem * B:.0f} s > budget {args.budget:.0f} s"
                elif elapsed > args.deadline:
                    skip = f"past the deadline ({elapsed:.0f} s > {args.deadline:.0f} s)"
                if skip:
                    result["runs"].append({"case": name, "dtype": dname, "batch": B, "skipped": skip})
                    print(f"{name} {dname} B={B}: skipped ({skip})", flush=True)
                    continue
                idx = torch.arange(B, device=problems.start_position.device)
                rec = {"case": name, "dtype": dname, **solve_once(tr, problems.take(idx), device, args.max_iterations)}
                per_problem = rec["wall_s"] / B
                result["runs"].append(rec)
                by_key[(name, dname, B)] = rec
                print(
                    f"{name} {dname} B={B}: {rec['wall_s']:.2f} s, {rec['problems_per_s']:.1f} conv/s, "
                    f"converged {rec['converged']}/{B}, iterations median {rec['iterations_median']:.0f} "
                    f"max {rec['iterations_max']}",
                    flush=True,
                )
                write(result, args.output)
    comparisons = []
    for (name, dname, B), r32 in by_key.items():
        r64 = by_key.get((name, "float64", B))
        if dname != "float32" or r64 is None:
            continue
        both = r32["_converged"] & r64["_converged"]
        rel = np.abs(r32["_effort"] - r64["_effort"]) / np.maximum(1.0, np.abs(r64["_effort"]))
        comparisons.append(
            {
                "case": name,
                "batch": B,
                "both_converged": int(both.sum()),
                "median_relative_difference": float(np.median(rel[both])) if both.any() else float("nan"),
                "above_1e-4": int((rel[both] > 1e-4).sum()),
            }
        )
    result["float32_vs_float64"] = comparisons
    result["total_s"] = time.perf_counter() - start_all
    write(result, args.output)
    print("\n" + table(result))
    print(f"\nwrote {args.output} ({result['total_s']:.0f} s)")
    return result


if __name__ == "__main__":
    main()
