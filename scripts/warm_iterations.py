"""How close a warm start must be for the solver to finish in a few iterations (not a test).

For one surrogate (its family: model, transcription and training distribution from its spec), draw
``--problems`` held-out problems, solve them cold (the exact minima ``x*``), and solve again from

- ``x* + s (x_net - x*)`` for each ``s`` of ``--scales``: the surrogate's own error ``x_net - x*``
  (its raw prediction, the hypothesis of lowest predicted effort) shrunk by ``s``, so ``s = 1`` is the
  plain warm start and ``s = 0.1`` a network ten times as accurate, with the same shape of error;
- ``x* + eps |x*| / sqrt(n) g`` for each ``eps`` of ``--noise`` (``g`` standard normal per
  coefficient): an error of relative size ``eps`` spread over every mode.

Each start's relative coefficient error ``|x0 - x*| / |x*|`` and the solver's iterations (median, 95th
percentile, max, share at most 3) are printed and written to ``--json``; so is the error after one
iteration from each start (what the first Newton step leaves). The solver is the family's (the
default one, the dataset's iteration cap)::

    PYTHONPATH=. python scripts/warm_iterations.py surrogate/artifacts/toy2_wide --problems 256 \\
        --json docs/benchmarks/warm-iterations-toy2_wide.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path

import torch

import torch_effort as te
from surrogate.network import SurrogateNetwork, problem_inputs


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stem", help="a surrogate: STEM.json/.pt")
    parser.add_argument("--problems", type=int, default=256)
    parser.add_argument("--seed", type=int, default=424242, help="held-out draw (not a dataset seed)")
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5, 0.25, 0.1, 0.03, 0.01])
    parser.add_argument("--noise", type=float, nargs="+", default=[0.1, 0.01, 1e-3, 1e-4])
    parser.add_argument(
        "--method",
        default=None,
        help="a key of te.METHODS for the solves from the perturbed starts (the exact minima are the default "
        "method's cold solves either way)",
    )
    parser.add_argument("--json", type=Path, default=None)
    return parser.parse_args(argv)


def _relative(x: torch.Tensor, exact: torch.Tensor) -> torch.Tensor:
    return (x - exact).norm(dim=1) / exact.norm(dim=1)


def _row(label: str, tr, problems, solver, exact: te.Solution, x0: torch.Tensor) -> dict:
    ok = exact.converged
    sol = te.solve(tr, problems, x0, solver=solver, throw=False)
    one = te.solve(tr, problems, x0, solver=dataclasses.replace(solver, max_iterations=1), throw=False)
    it = sol.iterations[ok].double()
    q = torch.tensor([0.5, 0.95], dtype=torch.float64)
    start, after = _relative(x0, exact.coefficients)[ok], _relative(one.coefficients, exact.coefficients)[ok]
    same = sol.converged & ((sol.effort - exact.effort).abs() <= 1e-9 * exact.effort.abs())
    row = {
        "start": label,
        "start_error_median": float(start.quantile(q[0])),
        "after_one_iteration_error_median": float(after.quantile(q[0])),
        "iterations_median": float(it.quantile(q[0])),
        "iterations_p95": float(it.quantile(q[1])),
        "iterations_max": int(it.max()),
        "at_most_3": float((it <= 3).double().mean()),
        "same_minimum": float(same[ok].double().mean()),
    }
    print(
        f"{label:>22}  start error {row['start_error_median']:.2e}"
        f"  after one {row['after_one_iteration_error_median']:.2e}"
        f"  iterations median {row['iterations_median']:g}, p95 {row['iterations_p95']:g}, max {row['iterations_max']}"
        f"  <= 3: {row['at_most_3']:.0%}  same minimum {row['same_minimum']:.0%}",
        flush=True,
    )
    return row


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(1)
    net = SurrogateNetwork.load(args.stem)
    spec = net.spec
    model = te.models.from_record(spec["model"])
    tr = te.Transcription.from_record(model, spec["transcription"])
    distribution = te.ProblemDistribution.from_dict(model, spec["training"]["dataset"]["distribution"])
    cap = int(spec["training"]["dataset"].get("max_iterations") or 1000)
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=cap)
    problems = distribution.sample(args.problems, args.seed)
    exact = te.solve(tr, problems, solver=solver, throw=False)
    with torch.no_grad():
        predicted = net(problem_inputs(problems, net.input_names, torch.float32)).to(tr.dtype)
    x, error = exact.coefficients, predicted - exact.coefficients
    if args.method is not None:
        if args.method not in te.METHODS:
            raise SystemExit(f"--method: expected one of {sorted(te.METHODS)}, got {args.method!r}")
        solver = dataclasses.replace(solver, method=te.METHODS[args.method]().for_dtype(tr.dtype))
    rows = [_row("cold (zero)", tr, problems, solver, exact, torch.zeros_like(x))]
    rows += [_row(f"surrogate error x {s:g}", tr, problems, solver, exact, x + s * error) for s in args.scales]
    g = torch.Generator().manual_seed(args.seed)
    for eps in args.noise:
        noise = torch.randn(x.shape, generator=g, dtype=x.dtype) * x.norm(dim=1, keepdim=True) / x.shape[1] ** 0.5
        rows.append(_row(f"random noise {eps:g}", tr, problems, solver, exact, x + eps * noise))
    out = {
        "surrogate": args.stem,
        "model": spec["model"]["class"],
        "problems": args.problems,
        "seed": args.seed,
        "cold_converged": int(exact.converged.sum()),
        "max_iterations": cap,
        "method": args.method or "augmented-lagrangian",
        "threads": 1,
        "load_average": list(os.getloadavg()),
        "rows": rows,
    }
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
