"""Search for the lowest effort of the hand-stands (issue 11, item 2): strategies against each other.

For the lazy monkey's hand-stand (q 0 -> pi, alpha 0 -> 0, at rest, T = 60, N_a = 12, N_p = 120, the
paper's power Eq. 69, the converged Gauss-Legendre rule) and for a HangingChain(3) hand-stand (theta1
0 -> pi, the joints 0 -> 0, at rest, T = 60, N_a = 12, N_p = 120, P = Qdot . A), runs each strategy
and reports the effort reached, the distinct minima found (their spread), solves, starts and wall
time; then verifies the best solution (torch_effort.verify) at N_p = 120 and, refined from it by a
warm-started solve, at N_p = 240.

    python scripts/search_benchmark.py --model monkey --out docs/benchmarks/search-monkey.json
    python scripts/search_benchmark.py --model chain3 --strategies zero,handmade,ensemble

Each strategy is one call of its ``search``; every figure printed is measured in this run.

``--threshold`` measures instead the lazy monkey's feasibility threshold (issue 11, item 3) with
verification as the test of success: a duration continuation *down* from ``--t-start`` (solved from
zero), every step warm-started from the last verified solution; a step succeeds only when its solve
converges *and* ``te.verify`` passes. A converged solution that fails verification is re-solved at
twice the passive modes (the passive block padded with zero modes, the same motion) up to
``--np-max`` (and within the transcription's memory estimate), then verified again; a step that
fails is retried at half the length, and the search ends when the step falls below ``--min-step``
or the wall-time budget is spent. It reports the shortest verified T against the proven bound
T >= 2 sqrt(pi) ~ 3.545 and every attempt (T, N_p, status, effort, verification figures, seconds)::

    python scripts/search_benchmark.py --threshold --out docs/benchmarks/handstand-threshold-verified.json
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

import torch

import torch_effort as te
from torch_effort.io import jsonable

T = 60.0
# the continuation the issue reports by hand: T = 20, 30, 40, 50, 60 from zero
HANDMADE = te.Continuation(start=20.0, step=10.0, grow=1.0)
# an ensemble of duration continuations, one batch: from T0 in 8..20 to 60 in 3, 4 or 5 equal steps
ENSEMBLE_STARTS = [8.0, 10.0, 12.0, 15.0, 20.0]
ENSEMBLE_STEPS = [3, 4, 5]
ENSEMBLE = te.Continuation(
    start=[s for s in ENSEMBLE_STARTS for _ in ENSEMBLE_STEPS],
    step=[(T - s) / n for s in ENSEMBLE_STARTS for n in ENSEMBLE_STEPS],
    grow=1.0,
    min_step=0.5,
)

# a wider ensemble: T0 in 6..24, 2 to 6 equal steps (60 paths)
WIDE_STARTS = [6.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 16.0, 18.0, 20.0, 24.0]
WIDE_STEPS = [2, 3, 4, 5, 6]
ENSEMBLE_WIDE = te.Continuation(
    start=[s for s in WIDE_STARTS for _ in WIDE_STEPS],
    step=[(T - s) / n for s in WIDE_STARTS for n in WIDE_STEPS],
    grow=1.0,
    min_step=0.5,
)


def strategies() -> dict[str, object]:
    return {
        "zero": te.SingleStart(),
        "multi_start_16": te.MultiStart(k=16, scale=1.0, seed=0),
        "handmade": HANDMADE,
        "ensemble": ENSEMBLE,
        "ensemble+basin_hopping": te.Then(ENSEMBLE, te.BasinHopping(rounds=2, k=8, scale=0.1, seed=0)),
        "ensemble_wide": ENSEMBLE_WIDE,
    }


def handstand(model_name: str, n_passive_modes: int = 120):
    """The transcription and the T = 60 hand-stand problem of ``model_name`` (``monkey`` or ``chain3``)."""
    if model_name == "monkey":
        model = te.models.LazyMonkey()
        power = "paper"
    elif model_name == "chain3":
        model = te.models.HangingChain(3)
        power = "full"
    else:
        raise ValueError(f"--model: expected monkey or chain3, got {model_name!r}")
    tr = te.Transcription(model, n_active_modes=12, n_passive_modes=n_passive_modes, power=power)
    end = torch.zeros(model.n_coordinates, dtype=torch.float64)
    end[0] = math.pi  # the passive angle (q, theta1) turns over; the joints end where they started
    problems = te.ProblemBatch(model, torch.zeros_like(end), end, t0=0.0, t1=T)
    return tr, problems


def pad_passive(x: torch.Tensor, transcription: te.Transcription, n_passive_modes: int) -> torch.Tensor:
    """``(B, n)`` coefficients of ``transcription`` as ``(B, n')`` ones at ``n_passive_modes >=
    N_p`` passive modes describing the same motion: each passive coordinate's block padded with zero
    coefficients for the new modes (in either basis a mode's function depends on its number only: Appendix
    A's ``sin(pi s) sin(k pi s)``, the Chebyshev basis's ``(1 - z^2) (T_k(z) - beta_k)``).

    Raises:
        ValueError: ``n_passive_modes < N_p``.
    """
    Dp, Np = transcription.model.n_passive, transcription.n_passive_modes
    if n_passive_modes < Np:
        raise ValueError(f"n_passive_modes: expected >= N_p = {Np}, got {n_passive_modes}")
    passive = x[:, : Dp * Np].reshape(-1, Dp, Np)
    padded = torch.cat([passive, passive.new_zeros(passive.shape[0], Dp, n_passive_modes - Np)], dim=2)
    return torch.cat([padded.reshape(x.shape[0], -1), x[:, Dp * Np :]], dim=1)


def refine(solution: te.Solution, n_passive_modes: int) -> te.Solution:
    """The solution re-solved at ``n_passive_modes`` from its coefficients (the passive block padded
    with zero modes), same everything else."""
    tr = solution.transcription
    fine = te.Transcription(
        tr.model,
        n_active_modes=tr.n_active_modes,
        n_passive_modes=n_passive_modes,
        power="paper" if isinstance(tr.model, te.models.LazyMonkey) else "full",
    )
    start = pad_passive(solution.coefficients, tr, n_passive_modes)
    return te.solve(fine, solution.problems, initial=start, throw=False)


def verification(solution: te.Solution) -> dict:
    report = te.verify(solution)
    return {
        "N_p": solution.transcription.n_passive_modes,
        "status": solution.statuses()[0].name,
        "effort": float(solution.effort[0]),
        "effort_converged": float(solution.effort_converged[0]),
        "passed": bool(report.passed[0]),
        "node_violation": float(report.node_violation[0]),
        "dense_residual": float(report.dense_residual[0]),
        "windowed_deviation": float(report.windowed_deviation[0]),
        "windowed_end_state_error": float(report.windowed_end_state_error[0]),
    }


BOUND = 2.0 * math.sqrt(math.pi)
"""The proven bound on the hand-stand's duration: the bar's angular momentum bounds |dq| <= T^2/4."""


def monkey_at(T: float) -> te.ProblemBatch:
    """The lazy monkey's hand-stand (q 0 -> pi, alpha 0 -> 0, at rest) in ``T``."""
    model = te.models.LazyMonkey()
    return te.ProblemBatch(model, [0.0, 0.0], [math.pi, 0.0], t0=0.0, t1=float(T))


def threshold(args: argparse.Namespace) -> dict:
    """The verified duration continuation of ``--threshold`` (module docstring): its record."""
    clock = time.perf_counter()
    model = te.models.LazyMonkey()
    transcriptions: dict[int, te.Transcription] = {}

    def transcription(n_p: int) -> te.Transcription | None:
        if n_p not in transcriptions:
            try:
                transcriptions[n_p] = te.Transcription(
                    model, n_active_modes=args.n_active, n_passive_modes=n_p, power="paper", basis=args.basis
                )
            except ValueError as e:  # over the memory estimate's limit
                print(f"  N_p = {n_p}: {e}")
                return None
        return transcriptions[n_p]

    attempts: list[dict] = []

    def attempt(T: float, n_p: int, initial: torch.Tensor | None) -> tuple[te.Solution, dict]:
        t = time.perf_counter()
        tr = transcription(n_p)
        sol = te.solve(tr, monkey_at(T), initial=initial, throw=False)
        row = {
            "T": T,
            "N_p": n_p,
            "N_a": args.n_active,
            "basis": args.basis,
            "status": sol.statuses()[0].name,
            "iterations": int(sol.iterations[0]),
            "effort": float(sol.effort[0]),
            "effort_converged": float(sol.effort_converged[0]),
            "node_violation": float(sol.constraint_violation[0]),
            "memory": tr.size.describe(),
        }
        if bool(sol.converged[0]):
            report = te.verify(sol)
            row.update(
                passed=bool(report.passed[0]),
                dense_residual=float(report.dense_residual[0]),
                windowed_deviation=float(report.windowed_deviation[0]),
                windowed_end_state_error=float(report.windowed_end_state_error[0]),
            )
        else:
            row["passed"] = False
        row["seconds"] = time.perf_counter() - t
        attempts.append(row)
        shown = {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items() if k != "memory"}
        print("  " + ", ".join(f"{k} {v}" for k, v in shown.items()), flush=True)
        return sol, row

    def verified(T: float, n_p: int, x: torch.Tensor | None, n_from: int) -> tuple[te.Solution | None, int]:
        """Solve at ``T`` from ``x`` (at ``n_from`` modes), raising N_p while it converges but fails."""
        while True:
            sol, row = attempt(T, n_p, None if x is None else pad_passive(x, transcription(n_from), n_p))
            if row["passed"]:
                return sol, n_p
            if row["status"] != "CONVERGED" or 2 * n_p > args.np_max or transcription(2 * n_p) is None:
                return None, n_p
            n_p *= 2

    sol, n_p = verified(args.t_start, args.np, None, args.np)
    best = None if sol is None else (args.t_start, n_p, sol)
    T, h = args.t_start, args.step
    while best is not None and h >= args.min_step and time.perf_counter() - clock < args.budget:
        target = max(T - h, args.t_min)
        if target >= T:
            break
        print(f"T {T:.4g} -> {target:.4g} (step {h:.3g}), from N_p = {best[1]}", flush=True)
        sol, n_p = verified(target, best[1], best[2].coefficients, best[1])
        if sol is not None:
            T, best = target, (target, n_p, sol)
            h *= args.grow
        else:
            h *= 0.5
    record = {
        "bound": BOUND,
        "t_start": args.t_start,
        "t_min": args.t_min,
        "min_step": args.min_step,
        "N_a": args.n_active,
        "basis": args.basis,
        "N_p_start": args.np,
        "N_p_max": args.np_max,
        "shortest_verified_T": None if best is None else best[0],
        "its_N_p": None if best is None else best[1],
        "its_effort": None if best is None else float(best[2].effort[0]),
        "last_step": h,
        "stopped_by": [
            why
            for why, hit in (
                ("no verified start", best is None),
                ("budget", time.perf_counter() - clock >= args.budget),
                ("min_step", h < args.min_step),
                ("t_min", best is not None and best[0] <= args.t_min),
            )
            if hit
        ],
        "attempts": attempts,
        "wall_time_s": time.perf_counter() - clock,
        "machine": platform.platform(),
        "torch": torch.__version__,
        "threads": 1,
    }
    if best is not None:
        print(
            f"shortest verified T = {best[0]:.6g} (N_p = {best[1]}, effort {record['its_effort']:.6g}); "
            f"the bound 2 sqrt(pi) = {BOUND:.6f}; {len(attempts)} solves, {record['wall_time_s']:.0f} s"
        )
    return record


def parse_args(argv=None) -> argparse.Namespace:
    """The command line; ``cases`` is the list of strategy names (an unknown one is an error)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="monkey", choices=["monkey", "chain3"])
    parser.add_argument("--strategies", dest="cases", default=",".join(strategies()), help="comma-separated names")
    parser.add_argument("--no-verify", action="store_true", help="skip the verification of the best solution")
    parser.add_argument("--out", default=None, help="write the figures as JSON here")
    parser.add_argument("--threshold", action="store_true", help="the monkey's verified feasibility threshold")
    parser.add_argument("--t-start", type=float, default=12.0, help="--threshold: first T, solved from zero")
    parser.add_argument("--t-min", type=float, default=BOUND - 0.045, help="--threshold: lowest T tried")
    parser.add_argument("--step", type=float, default=2.0, help="--threshold: first step down in T")
    parser.add_argument("--grow", type=float, default=1.0, help="--threshold: step factor after a success")
    parser.add_argument("--min-step", type=float, default=0.02, help="--threshold: stop below this step")
    parser.add_argument("--np", type=int, default=120, help="--threshold: first N_p")
    parser.add_argument("--np-max", type=int, default=960, help="--threshold: largest N_p")
    parser.add_argument("--n-active", type=int, default=12, help="--threshold: N_a")
    parser.add_argument("--basis", default="appendix_a", choices=["appendix_a", "chebyshev"], help="--threshold: basis")
    parser.add_argument("--budget", type=float, default=280.0, help="--threshold: wall seconds")
    args = parser.parse_args(argv)
    args.cases = args.cases.split(",")
    unknown = [name for name in args.cases if name not in strategies()]
    if unknown:
        parser.error(f"--strategies: unknown {unknown}; expected names from {list(strategies())}")
    return args


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    if args.threshold:
        record = threshold(args)
        if args.out:
            with open(args.out, "w") as f:
                json.dump(jsonable(record), f, indent=1)
            print(f"wrote {args.out}")
        return
    tr, problems = handstand(args.model)
    chosen, table = args.cases, strategies()
    rows, best = [], None
    print(f"{args.model} hand-stand T = {T}, N_a = 12, N_p = 120, {tr.quadrature}, power {type(tr.power).__name__}")
    print(
        f"{'strategy':<24} {'status':<11} {'effort':>12} {'minima':>6} {'spread of minima':<26} {'solves':>6} "
        f"{'starts':>6} {'wall s':>7}"
    )
    for name in chosen:
        clock = time.perf_counter()
        result = table[name].search(tr, problems, throw=False)
        wall = time.perf_counter() - clock
        p = result.report.problems[0]
        efforts = [m.effort for m in p.minima]
        spread = f"{min(efforts):.4f} .. {max(efforts):.4f}" if efforts else "-"
        effort = f"{p.effort:.6f}" if p.effort is not None else "-"
        print(
            f"{name:<24} {p.status:<11} {effort:>12} {len(p.minima):>6} {spread:<26} {result.report.solves:>6} "
            f"{result.report.starts:>6} {wall:>7.1f}",
            flush=True,
        )
        rows.append(
            {
                "strategy": name,
                "description": result.report.strategy,
                "status": p.status,
                "effort": p.effort,
                "effort_converged": float(result.solution.effort_converged[0]),
                "minima": [m.__dict__ for m in p.minima],
                "solves": result.report.solves,
                "starts": result.report.starts,
                "wall_time_s": wall,
            }
        )
        if p.effort is not None and (best is None or p.effort < best[1]):
            best = (name, p.effort, result.solution)
    record = {
        "model": args.model,
        "T": T,
        "N_a": 12,
        "N_p": 120,
        "quadrature": str(tr.quadrature),
        "power": type(tr.power).__name__,
        "results": rows,
        "machine": platform.platform(),
        "torch": torch.__version__,
        "threads": 1,
    }
    if best is not None and not args.no_verify:
        name, effort, solution = best
        checks = [verification(solution)]
        fine = refine(solution, 240)
        checks.append(verification(fine))
        record["best"] = {"strategy": name, "effort": effort, "verification": checks}
        for c in checks:
            print(
                f"best ({name}) at N_p = {c['N_p']}: {c['status']} effort {c['effort']:.6f} "
                f"(converged rule {c['effort_converged']:.6f}); verify passed={c['passed']} "
                f"dense residual {c['dense_residual']:.2e}, windowed deviation {c['windowed_deviation']:.2e}"
            )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(jsonable(record), f, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
