"""Cold vs surrogate-warm-started solves on held-out problems, and batch-1 ONNX inference time.

For a checked-in (or any) surrogate: draw ``--problems`` held-out problems of its training
distribution (the spec records it) with a seed the training data did not use, and solve them

- cold: from zero coefficients (``te.solve``),
- warm: ``te.solve(..., warm_start=OnnxWarmStart(...))`` (wall time includes the inference),
- and, for a dataset made with an anchor (``surrogate.data.generate_anchored``), the dataset
  generator's own solve: from the anchor recorded in the spec.

Reports median and max iterations, the converged fraction, wall times, the fraction of elements where
warm and the reference (the generator's solve) reach the same minimum (both converged, effort within
1e-8 relative), and the batch-1 ONNX inference time on one thread (median of repeated runs).

    python scripts/surrogate_benchmark.py surrogate/artifacts/toy2 --problems 1024
    python scripts/surrogate_benchmark.py surrogate/artifacts/monkey_handstand --problems 256

Not a test: it prints a table and, with ``--json``, writes the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch_effort as te  # noqa: E402
from surrogate.network import SurrogateNetwork  # noqa: E402
from surrogate.warm_start import OnnxWarmStart  # noqa: E402

SAME = 1e-8


def figures(sol: te.Solution, wall: float) -> dict:
    it = sol.iterations.double()
    return {
        "iterations_median": float(it.median()),
        "iterations_max": int(it.max()),
        "iterations_mean": float(it.mean()),
        "converged_fraction": float(sol.converged.double().mean()),
        "wall_s": wall,
    }


def same_minimum(a: te.Solution, b: te.Solution) -> torch.Tensor:
    both = a.converged & b.converged
    rel = (a.effort - b.effort).abs() / b.effort.abs().clamp(min=1e-300)
    return both & (rel <= SAME)


def batch1_onnx_us(warm: OnnxWarmStart, repeats: int = 20000) -> dict:
    x = np.asarray(
        np.array(warm.spec["training_ranges"]["min"]) * 0.5 + np.array(warm.spec["training_ranges"]["max"]) * 0.5,
        dtype=np.float32,
    )[None]
    session, name, outputs = warm.session, warm._input, warm._outputs
    feed = {name: x}
    for _ in range(500):
        session.run(outputs, feed)
    times = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        session.run(outputs, feed)
        times[i] = time.perf_counter() - t
    # the same through OrtValues bound once (no numpy conversion per call)
    import onnxruntime as ort

    binding = session.io_binding()
    binding.bind_ortvalue_input(name, ort.OrtValue.ortvalue_from_numpy(x))
    for o in outputs:
        binding.bind_output(o)
    for _ in range(500):
        session.run_with_iobinding(binding)
    bound = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        session.run_with_iobinding(binding)
        bound[i] = time.perf_counter() - t
    return {
        "run_median_us": float(np.median(times) * 1e6),
        "run_p90_us": float(np.percentile(times, 90) * 1e6),
        "iobinding_median_us": float(np.median(bound) * 1e6),
        "iobinding_p90_us": float(np.percentile(bound, 90) * 1e6),
    }


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stem", help="the surrogate's files: <stem>.json/.pt/.onnx")
    parser.add_argument("--problems", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=424242, help="held-out draw (not a training seed)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--skip-cold", action="store_true")
    return parser.parse_args(argv)


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)

    stem = Path(args.stem)
    net = SurrogateNetwork.load(stem)
    spec = net.spec
    model = te.models.from_record(spec["model"])
    tr = te.Transcription.from_record(model, spec["transcription"])
    dataset = spec["training"]["dataset"]
    distribution = te.ProblemDistribution.from_dict(model, dataset["distribution"])
    problems = distribution.sample(args.problems, args.seed)
    warm_start = OnnxWarmStart(stem.with_suffix(".onnx"), intra_op_num_threads=1)
    out: dict = {"surrogate": str(stem), "problems": args.problems, "seed": args.seed, "model": spec["model"]["class"]}

    t = time.perf_counter()
    warm = te.solve(tr, problems, warm_start=warm_start, throw=False)
    out["warm"] = figures(warm, time.perf_counter() - t)
    out["warm"]["started_warm_fraction"] = float(warm.warm_started.double().mean())
    t = time.perf_counter()
    warm_start(tr, problems)
    out["warm"]["inference_s"] = time.perf_counter() - t
    print(f"warm: {out['warm']}", flush=True)
    reference = None
    anchor = dataset.get("anchor")
    if anchor is not None:
        x = torch.tensor(anchor["coefficients"], dtype=tr.dtype).expand(problems.batch_size, -1)
        t = time.perf_counter()
        reference = te.solve(tr, problems, initial=x, throw=False)
        out["generator"] = figures(reference, time.perf_counter() - t)
        out["generator"]["strategy"] = "anchor"
        print(f"generator (anchor): {out['generator']}", flush=True)
    if not args.skip_cold:
        t = time.perf_counter()
        cold = te.solve(tr, problems, throw=False)
        out["cold"] = figures(cold, time.perf_counter() - t)
        print(f"cold: {out['cold']}", flush=True)
        out["same_minimum_warm_vs_cold"] = float(same_minimum(warm, cold).double().mean())
        out["wall_ratio_cold_over_warm"] = out["cold"]["wall_s"] / out["warm"]["wall_s"]
        if reference is None:
            reference = cold
    if reference is not None:
        out["same_minimum_warm_vs_generator"] = float(same_minimum(warm, reference).double().mean())
        ref_ok = reference.converged
        out["warm_failed_where_generator_converged"] = int((ref_ok & ~warm.converged).sum())
    out["onnx_batch1"] = batch1_onnx_us(warm_start)
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
