"""Convergence study of the trajectory bases (issue 19): effort, dense residual and solve time against
the number of modes, for the Appendix A basis and the mapped Chebyshev basis, on the reference cases.

    python scripts/basis_study.py --out docs/benchmarks/basis-study.json             # every case but the monkey
    python scripts/basis_study.py --cases monkey --out docs/benchmarks/basis-monkey.json
    python scripts/basis_study.py --plot docs/benchmarks/basis-study.json docs/basis-convergence.png

Cases: toy 1 rest to rest (closed form), toy 2 with the paper's boundary values, the cart-pole of
the issue at rest and moving, the same cart-pole with a friction ``g = c theta_dot`` on the pole
(``c = +-0.3, +-1``), a 3-link chain at rest, and the monkey's T = 60 hand-stand. Every solve starts
from zero coefficients except the monkey's, which starts from the previous (coarser) solution of the same basis
moved onto the new mode counts by least squares (``Transcription.fit``), the first from the
Appendix A duration continuation. One thread, float64; times are wall seconds of ``te.solve`` alone.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import torch

import torch_effort as te
from torch_effort.reference import toy1_effort
from torch_effort.verification import dense_residual


def cart_pole(friction: float = 0.0) -> te.LagrangianModel:
    """The issue's cart-pole (``te.models.CartPole``: M = 1, m = 0.5, l = 1, g = 9.81), friction ``c``."""
    return te.models.CartPole(c=friction)


def cases() -> dict[str, dict]:
    """name -> {problems, power, exact (or None)}."""
    out = {
        "toy1": {
            "problems": te.ProblemBatch(te.models.FreeMass(), [0.0], [1.0], t1=2.0),
            "exact": toy1_effort(0.0, 2.0, 0.0, 1.0),
        },
        "toy2": {
            "problems": te.ProblemBatch.from_named(
                te.models.SpringMasses(),
                start={"q": 0.8, "alpha": 0.0},
                end={"q": 0.27788, "alpha": 2.2386683154980482},
                start_velocity={"q": -1.0, "alpha": 1.5},
                end_velocity={"q": 1.4204653029035241, "alpha": 1.3124052038675633},
                t1=2.0,
            ),
        },
    }
    rest = {"start": {"theta": 0.0, "x": 0.0}, "end": {"theta": 0.3, "x": 1.0}, "t1": 3.0}
    out["cart_rest"] = {"problems": te.ProblemBatch.from_named(cart_pole(), **rest)}
    out["cart_moving"] = {
        "problems": te.ProblemBatch.from_named(cart_pole(), start_velocity={"theta": 0.5, "x": 0.3}, **rest)
    }
    for c in (0.3, -0.3, 1.0, -1.0):
        out[f"cart_friction_{c:+g}"] = {"problems": te.ProblemBatch.from_named(cart_pole(c), **rest)}
    chain = te.models.HangingChain(3)
    out["chain3"] = {"problems": te.ProblemBatch(chain, [0.0, 0.0, 0.0], [math.pi / 2, 0.3, -0.3], t1=20.0)}
    out["monkey"] = {
        "problems": te.ProblemBatch(te.models.LazyMonkey(), [0.0, 0.0], [math.pi, 0.0], t1=60.0),
        "power": "paper",
    }
    return out


# (basis, ratio N_p / N_a, N_a values); the monkey's lists are its own
GRIDS = {
    "default": [
        ("appendix_a", 10, [5, 10, 20, 40]),
        ("chebyshev", 1, [4, 8, 12, 16, 24, 32, 48]),
        ("chebyshev", 2, [4, 8, 12, 16, 24, 32, 48]),
        ("chebyshev", 4, [4, 8, 12, 16, 24, 32]),
    ],
    "monkey": [
        ("appendix_a", 10, [12, 24]),
        ("chebyshev", 6, [32, 48, 64, 80]),
    ],
}


def run_case(name: str, case: dict, grid) -> list[dict]:
    problems = case["problems"]
    power = case.get("power", "full")
    rows = []
    initial = None
    previous = None
    if name == "monkey":  # the lowest App. A minimum the docs know starts near this path (docs/search.md)
        trA = te.Transcription(problems.model, 12, 120, power=power)
        previous = te.Continuation("duration", start=12.0, step=12.0).search(trA, problems, throw=False).solution
    for basis, ratio, modes in grid:
        for n in modes:
            tr = te.Transcription(problems.model, n, ratio * n, power=power, basis=basis)
            if previous is not None:
                s = tr.basis.dense_grid(2000)
                motion = previous.evaluate(problems.t0[:, None] + s[None, :] * problems.duration[:, None])
                initial = tr.fit(tr.prepare(problems), s, motion["position"], motion["velocity"])
            start = time.perf_counter()
            sol = te.solve(tr, problems, initial=initial, throw=False)
            wall = time.perf_counter() - start
            status = te.Status(int(sol.status[0])).name
            row = {
                "case": name,
                "basis": basis,
                "N_a": n,
                "N_p": ratio * n,
                "ratio": ratio,
                "n_variables": tr.n_variables,
                "quadrature_nodes": tr.quadrature.n_nodes,
                "status": status,
                "effort": float(sol.effort[0]),
                "effort_converged": float(sol.effort_converged[0]),
                "violation": float(sol.constraint_violation[0]),
                "dense_residual": float(dense_residual(sol)[0]),
                "iterations": int(sol.iterations[0]),
                "wall_s": wall,
            }
            if "exact" in case:
                row["relative_error"] = (row["effort_converged"] - case["exact"]) / case["exact"]
            rows.append(row)
            print(json.dumps(row), flush=True)
            if name == "monkey" and status == "CONVERGED":
                previous = sol
    return rows


def reference_effort(rows: list[dict]) -> tuple[float, dict | None]:
    """The closed form where there is one, else the finest converged effort whose dense residual is
    below 1e-8 (Chebyshev first, then Appendix A) and its row, left out of the figure: a case whose
    efforts converge slowly shows an error that is too small near that row."""
    for r in rows:
        if "relative_error" in r:
            return r["effort_converged"] / (1 + r["relative_error"]), None
    good = [r for r in rows if r["status"] == "CONVERGED" and r["dense_residual"] < 1e-8]
    for basis in ("chebyshev", "appendix_a"):
        mine = [r for r in good if r["basis"] == basis]
        if mine:
            best = max(mine, key=lambda r: (r["n_variables"], r["N_a"]))
            return best["effort_converged"], best
    return math.nan, None


def plot(path_in: Path, path_out: Path) -> None:
    """Relative effort difference to :func:`reference_effort` and dense residual against the number of
    coefficients, one column per case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = json.loads(path_in.read_text())["rows"]
    names = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(2, len(names), figsize=(2.6 * len(names), 5.4), squeeze=False)
    for j, name in enumerate(names):
        mine = [r for r in rows if r["case"] == name]
        ref, ref_row = reference_effort(mine)
        for basis, ratio in sorted({(r["basis"], r["ratio"]) for r in mine}):
            pts = sorted(
                (r for r in mine if r["basis"] == basis and r["ratio"] == ratio and r is not ref_row),
                key=lambda r: r["N_a"],
            )
            n = [r["n_variables"] for r in pts]
            err = [max(abs(r["effort_converged"] - ref) / abs(ref), 1e-16) for r in pts]
            style = "o-" if basis == "appendix_a" else "s-"
            label = f"{'App. A' if basis == 'appendix_a' else 'Chebyshev'} N_p={ratio}N_a"
            axes[0, j].loglog(n, err, style, ms=3, label=label)
            if any(r["dense_residual"] > 0 for r in pts):  # toy 1 has no passive coordinate
                axes[1, j].loglog(n, [max(r["dense_residual"], 1e-16) for r in pts], style, ms=3)
        axes[0, j].set_title(name, fontsize=9)
        axes[1, j].set_xlabel("coefficients n", fontsize=8)
    axes[0, 0].set_ylabel("|F - F_ref| / F_ref")
    axes[1, 0].set_ylabel("dense max |A_p|")
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path_out, dpi=100)


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; ``cases`` resolved to a list of names (an unknown name is an error)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=None, help="comma-separated case names (default: all but the monkey)")
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the rows")
    parser.add_argument("--plot", nargs=2, type=Path, metavar=("JSON", "PNG"), help="draw a study's figure")
    args = parser.parse_args(argv)
    names = list(cases())
    args.cases = args.cases.split(",") if args.cases else [c for c in names if c != "monkey"]
    unknown = [n for n in args.cases if n not in names]
    if unknown:
        parser.error(f"--cases: unknown {unknown}; expected names from {names}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.plot:
        plot(*args.plot)
        return 0
    torch.set_num_threads(1)
    everything = cases()
    rows = []
    for name in args.cases:
        rows += run_case(name, everything[name], GRIDS["monkey" if name == "monkey" else "default"])
    if args.out:
        meta = {"machine": platform.processor() or platform.machine(), "torch": torch.__version__, "threads": 1}
        args.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
