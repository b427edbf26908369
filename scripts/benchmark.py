#!/usr/bin/env python
"""Benchmark torch-effort's batched solver against the paper's method (SLSQP) and CasADi/IPOPT.

Every method solves the *same* finite problem (one :class:`torch_effort.Transcription` per case: same
basis, mode counts, collocation times, quadrature nodes and weights and power expression), in one
process, with the same thread count, so the ratios are side by side. Cases:

* ``toy2``: toy model 2 (section XII), N_a = 10, N_p = 100, t in [0, 2 +- 0.2], boundary values,
  durations, m and k perturbed around the paper's (``tests/problems.py::toy2_family``);
* ``monkey``: the lazy-monkey hand-stand (section XIII), N_a = 12, N_p = 120, durations uniform in
  [55, 65], at rest at both ends;
* ``chain``: a 3-link hanging chain (``HangingChain(3)``), N_a = 8, N_p = 80, from rest hanging to
  rest at a random posture, durations in [9, 11].

All solvers start from zero coefficients. Our solver runs at each batch size (the first ``B`` problems
of one family); the baselines solve a fixed sample (the first ``S`` problems of the same family).
Throughput counts converged problems only; time spent on failures still counts. CasADi graph
construction is excluded from per-problem times and reported separately.

Usage::

    PYTHONPATH=. python scripts/benchmark.py --quick                 # CI-sized smoke run
    PYTHONPATH=. python scripts/benchmark.py --output results/b.json # the full run (long)

Writes a JSON record (default ``results/benchmark-<time>.json``) and prints a table.
"""

from __future__ import annotations

import argparse
import os
import sys

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def _early_threads(argv: list[str]) -> int:
    """``--threads`` from the command line, read before numpy/torch/casadi load their thread pools."""
    for i, a in enumerate(argv):
        if a == "--threads" and i + 1 < len(argv):
            return int(argv[i + 1])
        if a.startswith("--threads="):
            return int(a.split("=", 1)[1])
    return 2


if __name__ == "__main__":
    for _var in _THREAD_VARIABLES:
        os.environ[_var] = str(_early_threads(sys.argv[1:]))

import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))  # the shared problem catalogue

import problems as catalogue  # noqa: E402

import torch_effort as te  # noqa: E402

# problems whose efforts differ by more than this (relative to max(1, |F|)) are different local minima
SAME_MINIMUM_RTOL = 1e-6


# ---- cases ---------------------------------------------------------------------------------------
def monkey_family(batch: int, seed: int) -> te.ProblemBatch:
    g = torch.Generator().manual_seed(seed)
    t1 = 55.0 + 10.0 * torch.rand(batch, generator=g, dtype=torch.float64)
    return catalogue.monkey_handstand(t1)


def chain_family(batch: int, seed: int) -> te.ProblemBatch:
    g = torch.Generator().manual_seed(seed)

    def uniform(lo, hi):
        return lo + (hi - lo) * torch.rand(batch, generator=g, dtype=torch.float64)

    end = torch.stack([uniform(0.8, 1.2), uniform(-0.3, 0.3), uniform(-0.3, 0.3)], dim=1)
    model = te.models.HangingChain(3)
    return te.ProblemBatch(model, torch.zeros(batch, 3, dtype=torch.float64), end, t0=0.0, t1=uniform(9.0, 11.0))


def toy2_outlier_family(batch: int, seed: int) -> te.ProblemBatch:
    """The toy-2 family with 1 element in 100 (index 37 mod 100) given T = 0.05: feasible, but with an
    effort ~1e23 (issue 8, item 5: a few extreme elements must not set the batch's wall time)."""
    pb = catalogue.toy2_family(batch, seed)
    t1 = pb.t1.clone()
    t1[37::100] = 0.05
    return dataclasses.replace(pb, t1=t1)  # re-validated by ProblemBatch.__post_init__


CASES = {
    # name: (model factory, N_a, N_p, family(batch, seed), description)
    "toy2": (te.models.SpringMasses, 10, 100, catalogue.toy2_family, "toy model 2, t1 = 2 +- 0.2, BCs/m/k +- 0.2"),
    "monkey": (te.models.LazyMonkey, 12, 120, monkey_family, "lazy-monkey hand-stand, T ~ U[55, 65], zero start"),
    "chain": (lambda: te.models.HangingChain(3), 8, 80, chain_family, "3-link chain, rest to rest, T ~ U[9, 11]"),
    "toy2_outliers": (
        te.models.SpringMasses,
        10,
        100,
        toy2_outlier_family,
        "toy 2 with 1 in 100 elements at T = 0.05 (effort ~1e23)",
    ),
    # the mapped Chebyshev basis (docs/basis.md): N_a = 12, N_p = 4 N_a, dense |A_p| ~1e-12 on toy 2
    "toy2_chebyshev": (
        te.models.SpringMasses,
        12,
        48,
        catalogue.toy2_family,
        "toy model 2 as `toy2`, on the mapped Chebyshev basis",
        "chebyshev",
    ),
}
QUICK_MODES = {
    "toy2": (3, 30),
    "monkey": (3, 30),
    "chain": (3, 30),
    "toy2_outliers": (3, 30),
    "toy2_chebyshev": (3, 12),
}


# ---- measurement helpers -------------------------------------------------------------------------
def _rss_bytes() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:  # not Linux: peak RSS so far (KiB on Linux, bytes on macOS)
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * (1 if sys.platform == "darwin" else 1024)


@contextmanager
def memory_peak(record: dict, interval: float = 0.005):
    """Sample the resident set size in a thread; store the peak rise over the start in ``record``."""
    start = _rss_bytes()
    peak = [start]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], _rss_bytes())
            stop.wait(interval)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        peak[0] = max(peak[0], _rss_bytes())
        record["peak_rss_mib"] = peak[0] / 2**20
        record["peak_rss_increase_mib"] = (peak[0] - start) / 2**20


def _rows_of_first_argument(args) -> int:
    first = args[0]
    return int(first.shape[0] if hasattr(first, "shape") else first.effort.shape[0])


class Timers:
    """Wall time, call count and batch elements of the solver's main kernels (wrappers, no profiler).

    Wraps ``Transcription.derivatives``, ``lagrangian_hessian``, ``objective_and_constraints`` (the
    line search), ``converged_effort`` on the instance, and the solver module's
    ``shifted_cholesky_solve``, ``least_squares_multipliers``, ``reduced_hessian_min_eigenvalue``.
    Names the solver no longer has are skipped (the solver is being changed concurrently).
    """

    TRANSCRIPTION = {
        "derivatives": "derivatives (values, gradient, Jacobian, node Hessians)",
        "lagrangian_hessian": "Hessian assembly",
        "objective_and_constraints": "line search (values only)",
        "converged_effort": "final converged-quadrature effort",
    }
    # name -> (label, modules whose global of that name the solver calls)
    SOLVER = {
        "shifted_cholesky_solve": ("linear solve (shifted Cholesky)", ("torch_effort.solvers.steps",)),
        "jacobian_qr": (
            "QR of J^T (null-space steps and the least-squares stationarity test share it)",
            ("torch_effort.solvers.steps", "torch_effort.solvers.loop"),
        ),
        "least_squares_multipliers": ("linear solve (least-squares multipliers)", ("torch_effort.solvers.loop",)),
        "reduced_hessian_min_eigenvalue": ("final reduced-Hessian eigenvalues", ("torch_effort.solvers.loop",)),
    }

    def __init__(self) -> None:
        self.stats: dict[str, dict] = {}

    def _wrap(self, name, fn, batch_of):
        # stats keys without a leading underscore: the JSON writer drops private ("_") keys
        entry = self.stats.setdefault(name.lstrip("_"), {"calls": 0, "elements": 0, "seconds": 0.0})

        def wrapped(*a, **k):
            start = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                entry["seconds"] += time.perf_counter() - start
                entry["calls"] += 1
                entry["elements"] += batch_of(a)

        return wrapped

    @contextmanager
    def attach(self, tr: te.Transcription):
        saved = []
        for name in self.TRANSCRIPTION:
            if hasattr(tr, name):
                setattr(tr, name, self._wrap(name, getattr(tr, name), lambda a: int(a[0].batch_size)))
                saved.append(("tr", name))
        originals = []
        for name, (_, modules) in self.SOLVER.items():
            for module_name in modules:
                module = sys.modules.get(module_name)
                if module is not None and hasattr(module, name):
                    fn = getattr(module, name)
                    originals.append((module, name, fn))
                    setattr(module, name, self._wrap(name, fn, _rows_of_first_argument))
        try:
            yield self
        finally:
            for _, name in saved:
                delattr(tr, name)  # back to the class method
            for module, name, fn in originals:
                setattr(module, name, fn)

    def summary(self, total: float) -> dict:
        parts = {}
        accounted = 0.0
        labels = {**self.TRANSCRIPTION, **{k: v[0] for k, v in self.SOLVER.items()}}
        for name, label in labels.items():
            name = name.lstrip("_")
            s = self.stats.get(name)
            if s is None:
                continue
            accounted += s["seconds"]
            parts[name] = {**s, "label": label, "fraction": s["seconds"] / total if total > 0 else float("nan")}
        rest = max(0.0, total - accounted)
        parts["other"] = {
            "label": "other: iteration bookkeeping, gathers/scatters, J^T J, Python overhead",
            "seconds": rest,
            "fraction": rest / total if total > 0 else float("nan"),
        }
        return parts


def distribution(values) -> dict:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"n": 0}
    edges = [0, 10, 20, 50, 100, 200, 500, 1000, math.inf]
    hist = {}
    for lo, hi in zip(edges[:-1], edges[1:]):
        label = f"{lo}-{hi - 1}" if math.isfinite(hi) else f">={lo}"
        hist[label] = int(((v >= lo) & (v < hi)).sum())
    return {
        "n": int(v.size),
        "median": float(np.median(v)),
        "max": float(v.max()),
        "mean": float(v.mean()),
        "percentiles": {f"p{q}": float(np.percentile(v, q)) for q in (10, 25, 50, 75, 90, 99)},
        "histogram": hist,
    }


def machine_info(threads: int) -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {
        "platform": platform.platform(),
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "threads": {"torch": torch.get_num_threads(), **{v: os.environ.get(v) for v in _THREAD_VARIABLES}},
    }
    try:
        import scipy

        info["scipy"] = scipy.__version__
    except ImportError:
        info["scipy"] = None
    try:
        import casadi

        info["casadi"] = casadi.__version__
    except ImportError:
        info["casadi"] = None
    return info


# ---- runs ----------------------------------------------------------------------------------------
def parse_method(spec: str):
    """A method from ``name`` or ``name[field=value;field=value]`` (a key of ``torch_effort.METHODS``
    and options of that method, e.g. ``augmented-lagrangian[memory=1;flexible_penalty=false]``);
    ``None`` for ``default``.

    Raises:
        ValueError: an unknown method or field, or a malformed spec.
    """
    if spec == "default":
        return None
    name, _, rest = spec.partition("[")
    method = te.solvers.make_method(name)
    if not rest:
        return method
    if not rest.endswith("]"):
        raise ValueError(f"--methods: expected name[field=value;...], got {spec!r}")
    import yaml

    known = {f.name for f in dataclasses.fields(method)}
    changes = {}
    for item in filter(None, rest[:-1].split(";")):
        key, eq, value = item.partition("=")
        if not eq or key not in known:
            raise ValueError(
                f"--methods: in {spec!r}, expected field=value with a field of {sorted(known)}; got {item!r}"
            )
        changes[key] = yaml.safe_load(value)
    return dataclasses.replace(method, **changes)


def make_solver(tr, max_iterations: int | None, method: str = "default") -> te.Solver:
    """The default solver for the transcription's dtype, optionally with fewer iterations or
    another method (see :func:`parse_method`). ``threads=None``: every method runs with the
    ``--threads`` this script set process-wide, not the solver's own default of one."""
    overrides = {"threads": None}
    if max_iterations is not None:
        overrides["max_iterations"] = max_iterations
    chosen = parse_method(method)
    if chosen is not None:
        overrides["method"] = chosen
    return te.Solver.for_dtype(tr.dtype, **overrides)


def run_ours(tr, problems: te.ProblemBatch, batch: int, singles: int, timers: Timers, solver=None, label="") -> dict:
    """Solve the first ``batch`` problems as one batch (``batch == 1``: ``singles`` problems one by one)."""
    record: dict = {"method": "ours", "solver_method": label, "batch": batch}
    efforts, statuses, iterations = [], [], []
    with memory_peak(record), timers.attach(tr):
        start = time.perf_counter()
        chunks = [torch.tensor([i]) for i in range(singles)] if batch == 1 else [torch.arange(batch)]
        for idx in chunks:
            sol = te.solve(tr, problems.take(idx), solver=solver, throw=False)
            efforts.append(sol.effort.detach().cpu().double().numpy())
            statuses.append(sol.status.cpu().numpy())
            iterations.append(sol.iterations.cpu().numpy())
        wall = time.perf_counter() - start
    effort, status, its = np.concatenate(efforts), np.concatenate(statuses), np.concatenate(iterations)
    converged = status == int(te.Status.CONVERGED)
    n = len(effort)
    record.update(
        problems=n,
        wall_s=wall,
        converged=int(converged.sum()),
        fraction_converged=float(converged.mean()),
        problems_per_s=float(converged.sum() / wall),
        seconds_per_problem=wall / n,
        iterations=distribution(its),
        iterations_converged=distribution(its[converged]),
        statuses={te.Status(int(s)).name: int((status == s).sum()) for s in np.unique(status)},
        profile=timers.summary(wall),
    )
    record["_effort"], record["_converged"] = effort, converged
    return record


def run_baseline(solver, problems: te.ProblemBatch, label: str) -> dict:
    record: dict = {"method": label}
    with memory_peak(record):
        res = solver.solve(problems)
    wall = res.wall_time
    n = res.batch_size
    record.update(
        problems=n,
        wall_s=wall,
        setup_s=res.setup_time,
        converged=int(res.converged.sum()),
        fraction_converged=float(res.converged.mean()),
        problems_per_s=float(res.converged.sum() / wall) if wall > 0 else float("nan"),
        seconds_per_problem=wall / n,
        seconds_per_problem_distribution=distribution(res.times),
        iterations=distribution(res.iterations),
        iterations_converged=distribution(res.iterations[res.converged]),
        max_constraint_violation=float(np.max(res.constraint_violation)),
        messages={m: res.messages.count(m) for m in sorted(set(res.messages))},
        settings=res.settings,
    )
    record["_effort"], record["_converged"] = res.effort, res.converged
    return record


def agreement(ours: dict, base: dict) -> dict:
    """Compare efforts on the problems both solved; different local minima are counted apart."""
    n = min(len(ours["_effort"]), len(base["_effort"]))
    fo, fb = ours["_effort"][:n], base["_effort"][:n]
    co, cb = ours["_converged"][:n], base["_converged"][:n]
    both = co & cb
    rel = np.abs(fo - fb) / np.maximum(1.0, np.abs(fb))
    same = both & (rel <= SAME_MINIMUM_RTOL)
    different = both & ~same
    out = {
        "compared": int(both.sum()),
        "same_minimum": int(same.sum()),
        "max_relative_difference_same": float(rel[same].max()) if same.any() else None,
        "median_relative_difference_same": float(np.median(rel[same])) if same.any() else None,
        "different_minimum": int(different.sum()),
        "ours_lower": int((different & (fo < fb)).sum()),
        "baseline_lower": int((different & (fb < fo)).sum()),
        "only_ours_converged": int((co & ~cb).sum()),
        "only_baseline_converged": int((cb & ~co).sum()),
        "neither_converged": int((~co & ~cb).sum()),
        "different_cases": [
            {"problem": int(i), "ours": float(fo[i]), "baseline": float(fb[i])} for i in np.nonzero(different)[0]
        ],
    }
    return out


# ---- where the time goes -------------------------------------------------------------------------
def _rate(fn, flops: float, min_time: float = 0.3) -> float:
    fn()
    reps, start = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time:
            return flops * reps / elapsed / 1e9


def assembly_flops(tr: te.Transcription) -> float:
    """Flops per problem of one Hessian assembly, counted as the per-node product path does it.

    Per pair of coordinate groups (a, b) with ``d_a, d_b`` coordinates and ``K_a, K_b`` modes over
    ``N`` nodes: ``V = h . phi_b`` (``2 N 9 d_a d_b K_b``) then ``phi_a^T . V``
    (``2 (3 N) d_a K_a d_b K_b``). Collocation constraints add their nodes to the effort nodes.
    ``Transcription._assemble`` does a coordinate's own block as one GEMM with packed basis products
    (``2 (6 N) K (K + 1) / 2``, the same count less the small ``V`` term) and the block ``(e, d)`` of
    a group as a transpose, so this is the same work measure across both paths.
    """
    N = tr.effort_nodes.shape[0]
    if tr.n_constraints and tr.constraint_kind == "collocation":
        N += tr.constraint_nodes.shape[0]
    groups = []
    if tr.n_passive:
        groups.append((tr.n_passive, tr.n_passive_modes))
    groups.append((tr.n_active, tr.n_active_modes))
    total = 0.0
    for i, (da, Ka) in enumerate(groups):
        for db, Kb in groups[i:]:
            total += 2 * N * 9 * da * db * Kb + 2 * 3 * N * da * Ka * db * Kb
    return total


def matmul_rates(tr: te.Transcription, batch: int, threads: int) -> dict:
    """float64 rates with torch at the solver's shapes for ``batch`` problems."""
    dt = torch.float64
    n, m = tr.n_variables, tr.n_constraints
    N = tr.effort_nodes.shape[0] + (tr.constraint_nodes.shape[0] if tr.constraint_kind == "collocation" else 0)
    K = tr.n_passive_modes if tr.n_passive else tr.n_active_modes
    out: dict = {"batch": batch, "threads": threads, "n": n, "m": m, "nodes": N}
    big = torch.randn(1024, 1024, dtype=dt)
    out["square_mm_1024_gflops"] = _rate(lambda: big @ big, 2 * 1024**3)
    # the dominant GEMM of the Hessian assembly: (K, 3N) @ (3N, batch K)
    A = torch.randn(K, 3 * N, dtype=dt)
    V = torch.randn(3 * N, batch * K, dtype=dt)
    out["assembly_gemm_shape"] = [K, 3 * N, batch * K]
    out["assembly_gemm_gflops"] = _rate(lambda: A @ V, 2 * K * 3 * N * batch * K)
    # the same contraction as the solver writes it (einsum over a (B, N, 3, 1, 1, K) tensor)
    phi = torch.randn(N, 3, K, dtype=dt)
    Vb = torch.randn(batch, N, 3, 1, 1, K, dtype=dt)
    out["assembly_einsum_gflops"] = _rate(lambda: torch.einsum("jrk,bjrdel->bdkel", phi, Vb), 2 * K * 3 * N * batch * K)
    if m:
        J = torch.randn(batch, m, n, dtype=dt)
        out["jtj_bmm_shape"] = [batch, n, m, n]
        out["jtj_bmm_gflops"] = _rate(lambda: J.mT @ J, 2 * n * n * m * batch)
    H = torch.randn(batch, n, n, dtype=dt)
    H = H @ H.mT + n * torch.eye(n, dtype=dt)
    before = torch.get_num_threads()
    torch.set_num_threads(1)  # as the solver's lapack_threads() does
    try:
        out["cholesky_1thread_gflops"] = _rate(lambda: torch.linalg.cholesky_ex(H), batch * n**3 / 3)
    finally:
        torch.set_num_threads(before)
    out["cholesky_all_threads_gflops"] = _rate(lambda: torch.linalg.cholesky_ex(H), batch * n**3 / 3)
    return out


def kernel_profile(tr, problems: te.ProblemBatch, top: int = 8) -> dict:
    """One call of each main kernel at this batch: wall time, torch operator events and the top operators.

    One call each, not a whole solve: torch.profiler keeps every event, and one derivative pass of the
    3-link chain dispatches ~10^5 operators (a whole profiled solve took > 16 GB).
    """
    from torch.profiler import ProfilerActivity, profile

    data = tr.prepare(problems)
    g = torch.Generator().manual_seed(0)
    x = 1e-2 * torch.randn(problems.batch_size, tr.n_variables, generator=g, dtype=tr.dtype)
    d = tr.derivatives(data, x)
    lam = torch.zeros(problems.batch_size, tr.n_constraints, dtype=tr.dtype)
    calls = {
        "derivatives": lambda: tr.derivatives(data, x),
        "lagrangian_hessian": lambda: tr.lagrangian_hessian(data, d, lam),
        "objective_and_constraints": lambda: tr.objective_and_constraints(data, x),
    }
    out: dict = {"batch": problems.batch_size}
    for name, call in calls.items():
        start = time.perf_counter()
        call()
        wall = time.perf_counter() - start
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            call()
        events = prof.key_averages()
        n_events = sum(e.count for e in events)
        ranked = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)
        total = sum(e.self_cpu_time_total for e in events) or 1.0
        out[name] = {
            "wall_s": wall,
            "operator_events": int(n_events),
            "microseconds_per_event": 1e6 * wall / max(1, n_events),
            "top_ops": [
                {"op": e.key, "calls": int(e.count), "fraction_of_self_time": e.self_cpu_time_total / total}
                for e in ranked[:top]
            ],
        }
        del prof, events, ranked
    return out


# ---- driver --------------------------------------------------------------------------------------
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="CI-sized smoke run: few modes, tiny batches and samples")
    p.add_argument("--cases", default=None, help="comma list of " + ",".join(CASES) + " (default: toy2,monkey,chain)")
    p.add_argument("--batch-sizes", default=None, help="our solver's batch sizes (default 1,16,256,1024; quick 1,2)")
    p.add_argument("--singles", type=int, default=None, help="problems solved one by one for batch 1 (default 4)")
    p.add_argument("--sample", type=int, default=None, help="IPOPT sample per case (default 16; quick 2)")
    p.add_argument("--slsqp-sample", type=int, default=None, help="SLSQP sample per case (default 8; quick 1)")
    p.add_argument(
        "--slsqp-transcription-sample",
        type=int,
        default=None,
        help="problems for SLSQP with derivatives from the torch transcription itself (default: 1 on toy2, else 0)",
    )
    p.add_argument("--no-ours", action="store_true", help="baselines only (e.g. to check their reference figures)")
    p.add_argument("--no-ipopt", action="store_true")
    p.add_argument("--no-slsqp", action="store_true")
    p.add_argument(
        "--ipopt-graph",
        choices=("mx", "sx", "auto"),
        default=None,
        help="IPOPT graph form; auto builds both and keeps the faster Hessian (default auto; quick mx)",
    )
    p.add_argument("--power", default="full", help="power expression for every case: full, active or paper")
    p.add_argument(
        "--quadrature",
        choices=("gauss-legendre", "simpson"),
        default="gauss-legendre",
        help="effort quadrature: the default Gauss-Legendre rule or Simpson(2 N_a) as the paper's code",
    )
    p.add_argument("--threads", type=int, default=2, help="threads for every method (torch, OpenMP, BLAS)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--time-budget",
        type=float,
        default=None,
        help="skip a batch size of ours whose projected wall time exceeds this many seconds (default 1800)",
    )
    p.add_argument("--no-op-profile", action="store_true", help="skip the one-call torch.profiler kernel table")
    p.add_argument(
        "--max-iterations",
        type=int,
        default=None,
        help="our solver's iteration limit (default: the solver's own; quick 20, so failures end soon)",
    )
    p.add_argument(
        "--methods",
        default=None,
        help="comma list of our methods to run side by side: 'default', a key of torch_effort.METHODS, or "
        "name[field=value;...] with options of that method; ratios and agreement of the others are against the "
        "first (default: default)",
    )
    p.add_argument("--inner", default=None, help="old name of --methods with a single method")
    p.add_argument("--output", default=None, help="JSON path (default results/benchmark-<time>.json)")
    args = p.parse_args(argv)
    q = args.quick
    args.methods = (args.methods or args.inner or "default").split(",")
    for m in args.methods:
        try:
            parse_method(m)
        except ValueError as err:
            p.error(f"{err} (methods: 'default' or some of {sorted(te.METHODS)})")
    args.cases = (args.cases or "toy2,monkey,chain").split(",")
    for c in args.cases:
        if c not in CASES:
            p.error(f"--cases: unknown case {c!r}; expected some of {sorted(CASES)}")
    args.batch_sizes = [int(b) for b in (args.batch_sizes or ("1,2" if q else "1,16,256,1024")).split(",")]
    if args.no_ours:
        args.batch_sizes = []
    args.singles = args.singles if args.singles is not None else (1 if q else 4)
    args.sample = args.sample if args.sample is not None else (2 if q else 16)
    args.slsqp_sample = args.slsqp_sample if args.slsqp_sample is not None else (1 if q else 8)
    # None: 1 problem on toy 2 only (measured: 9 s there, 1020 s without converging on the monkey)
    args.ipopt_graph = args.ipopt_graph or ("mx" if q else "auto")
    if args.max_iterations is None and q:
        args.max_iterations = 20
    args.time_budget = args.time_budget if args.time_budget is not None else (600.0 if q else 1800.0)
    if args.output is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        args.output = str(REPO / "results" / f"benchmark-{'quick-' if q else ''}{stamp}.json")
    return args


def build_ipopt(tr, problems, mode: str, log) -> tuple[object | None, dict]:
    from torch_effort.baselines.ipopt import IpoptBaseline

    info: dict = {}
    if mode in ("mx", "sx"):
        solver = IpoptBaseline(tr, expand=mode == "sx")
        info[mode] = {"setup_s": solver.setup_time}
        return solver, info
    candidates = {}
    for form in ("mx", "sx"):
        s = IpoptBaseline(tr, expand=form == "sx")
        candidates[form] = s
        info[form] = {"setup_s": s.setup_time, "hessian_s": s.hessian_time(problems)}
        log(f"    IPOPT {form}: setup {s.setup_time:.1f} s, exact Hessian {1e3 * info[form]['hessian_s']:.1f} ms")
    best = min(candidates, key=lambda k: info[k]["hessian_s"])
    info["chosen"] = best
    return candidates[best], info


def run_case(name: str, args, log) -> dict:
    model_factory, Na, Np, family, description, *rest = CASES[name]
    basis = rest[0] if rest else "appendix_a"
    if args.quick:
        Na, Np = QUICK_MODES[name]
    model = model_factory()
    quadrature = te.Simpson(2 * Na) if args.quadrature == "simpson" else None
    try:
        tr = te.Transcription(model, Na, Np, power=args.power, quadrature=quadrature, basis=basis)
    except ValueError as err:  # e.g. power="paper" for a model without a paper expression
        log(f"\n== {name}: skipped ({err})")
        return {"skipped": str(err)}
    # one family of at least 1024 drawn the same way in every run: problem i is the same whatever the sizes
    biggest = max(args.batch_sizes + [args.sample, args.slsqp_sample, args.singles, 1024])
    problems = family(biggest, args.seed)
    case: dict = {
        "description": description,
        "model": type(model).__name__,
        "n_active_modes": Na,
        "n_passive_modes": Np,
        "basis": tr.basis.name,
        "n_variables": tr.n_variables,
        "n_constraints": tr.n_constraints,
        "quadrature": repr(tr.quadrature),
        "power": type(tr.power).__name__,
        "constraints": tr.constraint_kind,
        "ours": [],
        "baselines": {},
    }
    log(f"\n== {name}: {description}; N_a={Na}, N_p={Np}, n={tr.n_variables}, m={tr.n_constraints}, {tr.quadrature}")

    case["our_max_iterations"] = args.max_iterations or "solver default"
    case["our_methods"] = {}
    # our solver, per method, at each batch size (smallest first; a size whose time projected from the
    # previous batched size exceeds the budget is skipped)
    for method in args.methods:
        solver = make_solver(tr, args.max_iterations, method)
        label = method if method != "default" else f"default ({type(solver.method).__name__})"
        case["our_methods"][method] = repr(solver.method)
        per_problem = None
        for B in sorted(args.batch_sizes):
            count = args.singles if B == 1 else B
            if per_problem is not None and per_problem * count > args.time_budget:
                projected = per_problem * count
                log(f"  ours [{label}] B={B}: skipped (projected {projected:.0f} s > budget {args.time_budget:.0f} s)")
                case["ours"].append(
                    {
                        "method": "ours",
                        "solver_method": method,
                        "batch": B,
                        "skipped": f"projected {per_problem * count:.0f} s",
                    }
                )
                continue
            rec = run_ours(tr, problems, B, args.singles, Timers(), solver, method)
            if B > 1:  # project from batched runs only: one-by-one solves cost far more per problem
                per_problem = rec["seconds_per_problem"]
            case["ours"].append(rec)
            log(
                f"  ours [{label}] B={B}: {rec['wall_s']:.2f} s, {rec['problems_per_s']:.2f} conv/s, "
                f"converged {rec['converged']}/{rec['problems']}, iterations median {rec['iterations']['median']:.0f} "
                f"max {rec['iterations']['max']:.0f}"
            )

    # baselines on the fixed sample
    sample = problems.take(torch.arange(args.sample))
    ipopt_solver = None
    if not args.no_ipopt:
        try:
            ipopt_solver, info = build_ipopt(tr, sample, args.ipopt_graph, log)
            rec = run_baseline(ipopt_solver, sample, "ipopt")
            rec["graph_forms"] = info
            case["baselines"]["ipopt"] = rec
            log(
                f"  IPOPT S={args.sample}: {rec['wall_s']:.2f} s (+ setup {rec['setup_s']:.1f} s), "
                f"{rec['problems_per_s']:.2f} conv/s, converged {rec['converged']}/{rec['problems']}"
            )
        except ImportError as err:
            case["baselines"]["ipopt"] = {"skipped": str(err)}
            log(f"  IPOPT skipped: {err}")
    if not args.no_slsqp and args.slsqp_sample > 0:
        from torch_effort.baselines import SLSQPBaseline

        graph = ipopt_solver.graph if ipopt_solver is not None else None
        source = "casadi" if graph is not None else "transcription"
        solver = SLSQPBaseline(tr, derivatives=source, graph=graph)
        rec = run_baseline(solver, problems.take(torch.arange(args.slsqp_sample)), "slsqp")
        rec["derivatives"] = source
        case["baselines"]["slsqp"] = rec
        log(
            f"  SLSQP ({source} derivatives) S={args.slsqp_sample}: {rec['wall_s']:.2f} s, "
            f"{rec['problems_per_s']:.2f} conv/s, converged {rec['converged']}/{rec['problems']}"
        )
        n_torch = args.slsqp_transcription_sample
        if n_torch is None:
            n_torch = 1 if name == "toy2" and not args.quick else 0
        if n_torch > 0 and source != "transcription":
            solver = SLSQPBaseline(tr, derivatives="transcription")
            rec = run_baseline(solver, problems.take(torch.arange(n_torch)), "slsqp")
            rec["derivatives"] = "transcription"
            case["baselines"]["slsqp_transcription"] = rec
            log(
                f"  SLSQP (transcription derivatives) S={n_torch}: {rec['wall_s']:.2f} s, "
                f"{rec['problems_per_s']:.3f} conv/s"
            )

    # agreement and ratios, from this run
    done = [r for r in case["ours"] if "skipped" not in r]
    first_method = args.methods[0]
    for key, base in case["baselines"].items():
        if "skipped" in base:
            continue
        base["agreement"] = {}
        for method in args.methods:
            mine = [r for r in done if r["solver_method"] == method]
            # the smallest run covering the sample; else the largest run (compares the problems it covers)
            cover = [r for r in mine if r["problems"] >= base["problems"]] or sorted(mine, key=lambda r: -r["problems"])
            if not cover:
                continue
            a = agreement(cover[0], base)
            a["ours_batch"] = cover[0]["batch"]
            base["agreement"][method] = a
        for r in done:
            if base["problems_per_s"] > 0:
                r.setdefault("ratio", {})[key] = r["problems_per_s"] / base["problems_per_s"]
    # our methods against the first listed one, at each batch size both ran
    for method in args.methods[1:]:
        for r in done:
            if r["solver_method"] != method:
                continue
            ref = next((q for q in done if q["solver_method"] == first_method and q["batch"] == r["batch"]), None)
            if ref is not None:
                r["agreement_with_" + first_method] = agreement(r, ref)
                if ref["problems_per_s"] > 0:
                    r.setdefault("ratio", {})[first_method] = r["problems_per_s"] / ref["problems_per_s"]
    done = [r for r in done if r["solver_method"] == first_method] or done
    largest = done[-1] if done else None
    if largest is not None and not args.no_op_profile:
        pb = min(largest["problems"], 4 if args.quick else 64)
        case["kernel_profile"] = kernel_profile(tr, problems.take(torch.arange(pb)))
    if largest is not None:
        prof = largest["profile"]
        hess = prof.get("lagrangian_hessian")
        flops = assembly_flops(tr)
        where = {"from_batch": largest["batch"], "assembly_flops_per_problem": flops}
        if hess and hess["seconds"] > 0:
            where["assembly_achieved_gflops"] = flops * hess["elements"] / hess["seconds"] / 1e9
        mm_batch = min(largest["problems"], 256 if not args.quick else 4)
        where["matmul"] = matmul_rates(tr, mm_batch, args.threads)
        case["where_the_time_goes"] = where
    return case


def strip_private(obj):
    if isinstance(obj, dict):
        return {k: strip_private(v) for k, v in obj.items() if not k.startswith("_")}
    if isinstance(obj, list):
        return [strip_private(v) for v in obj]
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    return obj


def _agreement_line(label: str, other: str, a: dict) -> str:
    same = a["max_relative_difference_same"]
    return (
        f"        {label} vs {other}: {a['same_minimum']}/{a['compared']} same minimum "
        f"(max rel diff {same if same is None else f'{same:.1e}'}), {a['different_minimum']} different "
        f"(first lower {a['ours_lower']}, {other} lower {a['baseline_lower']}), "
        f"only first converged {a['only_ours_converged']}, only {other} {a['only_baseline_converged']}"
    )


def format_table(result: dict) -> str:
    methods = result.get("settings", {}).get("our_methods", ["default"])
    w = max(24, *(len(m) + 5 for m in methods))
    head = (
        f"{'case':<13} {'method':<{w}} {'batch':>5} {'wall s':>9} {'conv/s':>9} {'conv':>9} "
        f"{'it med':>6} {'it max':>6} {'peak MiB':>9} {'vs IPOPT':>9} {'vs SLSQP':>9} {'vs ' + methods[0][:10]:>13}"
    )
    lines = [head, "-" * len(head)]
    for name, case in result["cases"].items():
        if "skipped" in case:
            lines.append(f"{name:<13} skipped: {case['skipped']}")
            continue
        rows = list(case["ours"])
        rows += [dict(r, batch=r.get("problems")) for r in case["baselines"].values() if "skipped" not in r]
        for r in rows:
            label = r["method"] + (f" {r['solver_method']}" if r.get("solver_method") else "")
            label += f" ({r['derivatives'][:5]})" if r.get("derivatives") else ""
            if "skipped" in r:
                lines.append(f"{name:<13} {label:<{w}} {r['batch']:>5} skipped: {r['skipped']}")
                continue
            ratio = r.get("ratio", {})
            lines.append(
                f"{name:<13} {label:<{w}} {r['batch']:>5} {r['wall_s']:>9.2f} {r['problems_per_s']:>9.3f} "
                f"{r['converged']:>4}/{r['problems']:<4} "
                f"{r['iterations']['median']:>6.0f} {r['iterations']['max']:>6.0f} "
                f"{r['peak_rss_increase_mib']:>9.1f} "
                f"{ratio.get('ipopt', float('nan')):>9.2f} {ratio.get('slsqp', float('nan')):>9.2f} "
                f"{ratio.get(methods[0], float('nan')):>13.2f}"
            )
        for key, base in case["baselines"].items():
            for method, a in (base.get("agreement") or {}).items():
                lines.append(_agreement_line(f"ours {method}", key, a))
        for r in case["ours"]:
            a = r.get("agreement_with_" + methods[0])
            if a:
                lines.append(_agreement_line(f"ours {r['solver_method']} B={r['batch']}", methods[0], a))
        where = case.get("where_the_time_goes")
        if where:
            mm = where["matmul"]
            lines.append(
                f"        where the time goes (B={where['from_batch']}): Hessian assembly "
                f"{where.get('assembly_achieved_gflops', float('nan')):.2f} GFLOP/s achieved vs torch "
                f"{mm['assembly_gemm_gflops']:.2f} (GEMM) / {mm['assembly_einsum_gflops']:.2f} (einsum) at its shape, "
                f"{mm['square_mm_1024_gflops']:.2f} square 1024"
            )
            prof = next(r for r in reversed(case["ours"]) if "skipped" not in r and r["solver_method"] == methods[0])[
                "profile"
            ]
            parts = ", ".join(f"{k} {v['fraction']:.0%}" for k, v in prof.items())
            lines.append(f"        profile: {parts}")
        kp = case.get("kernel_profile")
        if kp:
            parts = ", ".join(
                f"{k} {v['wall_s']:.3f} s / {v['operator_events']} ops" for k, v in kp.items() if isinstance(v, dict)
            )
            lines.append(f"        one call at B={kp['batch']}: {parts}")
    return "\n".join(lines)


def main(argv=None) -> dict:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.set_default_dtype(torch.float64)

    def log(msg):
        print(msg, flush=True)

    result = {
        "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
        "quick": args.quick,
        "machine": machine_info(args.threads),
        "settings": {
            "threads_every_method": args.threads,
            "batch_sizes": args.batch_sizes,
            "singles_for_batch_1": args.singles,
            "ipopt_sample": args.sample,
            "slsqp_sample": args.slsqp_sample,
            "seed": args.seed,
            "power": args.power,
            "quadrature": args.quadrature,
            "our_methods": args.methods,
            "time_budget_s": args.time_budget,
            "same_minimum_rtol": SAME_MINIMUM_RTOL,
            "initial_coefficients": "zero for every method",
            "throughput": "converged problems per wall second (failures' time included)",
            "ipopt": "tol 1e-10, exact Hessian, one graph and solver object per case; setup excluded",
        },
        "cases": {},
    }
    start = time.perf_counter()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    for name in args.cases:
        result["cases"][name] = strip_private(run_case(name, args, log))
        result["total_s"] = time.perf_counter() - start
        out.write_text(json.dumps(result, indent=2, default=str))  # partial results survive a time limit
    result["total_s"] = time.perf_counter() - start
    result = strip_private(result)
    out.write_text(json.dumps(result, indent=2, default=str))
    log("\n" + format_table(result))
    log(f"\nwrote {out} ({result['total_s']:.0f} s)")
    return result


if __name__ == "__main__":
    main()
