"""Search for the lowest effort, not a local one: strategies that compose batched solves.

A least-effort problem of the lazy monkey or a chain has many local minima close together, and a
single solve ends in whichever one its start leads to. The strategies here compose batched
:func:`~torch_effort.solve` calls and return the lowest converged effort they found per problem:

* :class:`SingleStart`: one solve from zero coefficients or from given starts (the baseline);
* :class:`MultiStart`: ``K`` starts per problem in one batch of ``B K`` elements: the zero start,
  seeded random coefficients at a stated scale (:func:`random_starts`) and starts supplied by the
  caller (e.g. a surrogate's);
* :class:`Continuation`: solve at a start value of one input (the duration, a time, a model
  parameter, a boundary value), then step towards each problem's own value, warm-starting every
  solve from the last converged coefficients, batched over problems, with step control: a failed
  step is retried shorter, successes lengthen the step, and a path whose step falls below
  ``min_step`` gives up;
* :class:`BasinHopping`: rounds of seeded random perturbations around the best solution so far;
* :class:`NeighbourContinuation`: warm starts along a nearest-neighbour tree through the problems
  themselves (a dataset's shard stays on one branch of minima);
* :class:`NeighbourExchange`: rounds in which every problem is solved again from its nearest
  converged neighbours' solutions (a minimum one problem found is tried by those around it).

Every strategy has one method, ``search(transcription, problems, starts=None, *, solver=None,
throw=True, interrupt=None, callback=None) -> SearchResult``, and strategies compose through fields rather than flags: a
:class:`Continuation` and a :class:`BasinHopping` hold the strategy of their first solve
(``first=MultiStart(...)``), carrying its ``keep`` best distinct minima per problem along
(``Continuation(start=20, first=MultiStart(k=16), keep=4)``: a multi-start at ``T = 20``, then the
continuation of the best four minima of each problem to its own ``T``); :class:`Then` runs one
strategy from the minima another found.

Which minima were found is reported: :class:`SearchReport` lists per problem the distinct minima
(converged elements clustered by effort and coefficients, see :class:`MinimumTolerance`), their
efforts, how many starts reached each, and the solves, starts and wall time used; ``to_dict()`` is
JSON-ready. A problem none of whose elements converged keeps the status of a real element (the one
with the smallest constraint violation), never a fabricated best; ``throw=True`` then raises
:class:`~torch_effort.SolveError`.

A search can be stopped, and nothing it found is lost: ``interrupt`` (an object with ``is_set()``,
as :func:`~torch_effort.solve` takes) is handed to every solve and checked between them; once set,
the solve running stops at its next iteration, no further solve starts, and the result keeps the
best found so far per problem (a problem with nothing converged yet: ``INTERRUPTED``; the report
says ``interrupted``). A ``KeyboardInterrupt`` inside a solve (Ctrl-C) ends the search the same way
and raises :class:`SearchInterrupted` (a :class:`~torch_effort.SolveInterrupted`) carrying the
result. See ``docs/search.md``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch

from torch_effort.problem import COLUMNS, ProblemBatch, column_names, parse_column
from torch_effort.result import Solution, SolveInterrupted, Status
from torch_effort.solvers import Solver, solve
from torch_effort.transcription import Transcription

__all__ = [
    "Strategy",
    "SearchResult",
    "SearchReport",
    "ProblemSearch",
    "Minimum",
    "MinimumTolerance",
    "SingleStart",
    "MultiStart",
    "Continuation",
    "BasinHopping",
    "Then",
    "Fallback",
    "NeighbourContinuation",
    "NeighbourExchange",
    "SearchInterrupted",
    "neighbour_tree",
    "nearest_neighbours",
    "start_labels",
    "reseeded",
    "random_starts",
    "cat_solutions",
    "field_values",
    "with_field",
    "FIELDS",
]

FIELDS = COLUMNS
"""The inputs a :class:`Continuation` can follow: a problem's columns (:data:`torch_effort.problem.COLUMNS`;
``<name>``: a model parameter, ``<q>``: a coordinate)."""

log = logging.getLogger(__name__)


# ---- the inputs a continuation follows ----------------------------------------------------------
def field_values(problems: ProblemBatch, name: str) -> torch.Tensor:
    """``(B,)`` values of the input ``name`` of each problem: :meth:`ProblemBatch.column` (the older name).

    Raises:
        ValueError: an unknown field name.
    """
    return problems.column(name)


def with_field(problems: ProblemBatch, name: str, values: torch.Tensor | float) -> ProblemBatch:
    """The problems with the input ``name`` set to ``values``: :meth:`ProblemBatch.with_column` (the
    older name).

    Raises:
        ValueError: an unknown field name, or values the problem rejects (e.g. ``t1 <= t0``).
    """
    return problems.with_column(name, values)


# ---- random starts ----------------------------------------------------------------------------------
def _check_scale(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    return float(value)


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def random_starts(
    transcription: Transcription, batch_size: int, k: int, scale: float = 1.0, decay: float = 1.0, seed: int = 0
) -> torch.Tensor:
    """Seeded random coefficients: ``b_j ~ N(0, (scale / k_j^decay)^2)`` for the coefficient of mode
    ``k_j`` (``sin(pi s) sin(k pi s)`` in coordinate units: radians for an angle), so the random
    motions are smooth and their amplitude is about ``scale``.

    Drawn in float64 on the CPU from ``torch.Generator().manual_seed(seed)`` as one ``(batch_size, k,
    n)`` block, then cast to the transcription's dtype and device: the same on every machine.

    Args:
        transcription: gives ``n`` and the mode numbers.
        batch_size: ``B >= 0`` problems.
        k: starts per problem, ``>= 0``.
        scale: amplitude of the first mode, finite and ``>= 0``.
        decay: how fast the amplitude falls with the mode number, finite and ``>= 0``.
        seed: of the generator, ``>= 0``.

    Returns:
        ``(B, k, n)`` starts.

    Raises:
        ValueError: an argument out of range, naming it.
    """
    batch_size = _check_int("batch_size", batch_size, 0)
    k = _check_int("k", k, 0)
    scale = _check_scale("scale", scale)
    decay = _check_scale("decay", decay)
    seed = _check_int("seed", seed, 0)
    n = transcription.n_variables
    g = torch.Generator().manual_seed(seed)
    amplitude = scale / transcription.layout.mode_numbers() ** decay
    x = torch.randn(batch_size, k, n, generator=g, dtype=torch.float64) * amplitude
    return x.to(dtype=transcription.dtype, device=transcription.device)


def _as_starts(starts: torch.Tensor | None, batch_size: int, n: int, dtype, device) -> torch.Tensor:
    """Caller-supplied starts as ``(B, K', n)`` (``(B, n)`` is one start each; ``None`` is none)."""
    if starts is None:
        return torch.zeros(batch_size, 0, n, dtype=dtype, device=device)
    t = torch.as_tensor(starts, dtype=dtype, device=device)
    if t.ndim == 2:
        t = t[:, None]
    if t.ndim != 3 or t.shape[0] != batch_size or t.shape[2] != n:
        raise ValueError(f"starts: expected shape ({batch_size}, {n}) or ({batch_size}, K, {n}), got {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise ValueError("starts: expected finite values")
    return t


# ---- the report ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MinimumTolerance:
    """When two converged elements of one problem are the same minimum: both
    ``|E_a - E_b| <= effort * max(1, |E_a|)`` and ``max_j |x_a,j - x_b,j| <= coefficients * max(1, max_j |x_a,j|)``
    (``E`` the solve's effort, ``x`` the coefficients). The defaults separate minima whose efforts or
    shapes differ in the sixth or third digit; a solve converged to ``stationarity_tolerance = 1e-8``
    lands much closer than that to its minimum."""

    effort: float = 1e-6
    coefficients: float = 1e-3

    def __post_init__(self) -> None:
        _check_scale("tolerance.effort", self.effort)
        _check_scale("tolerance.coefficients", self.coefficients)


@dataclass(frozen=True)
class Minimum:
    """One distinct minimum of one problem.

    Attributes:
        effort: the solve's effort there (the lowest among the starts that reached it).
        effort_converged: its effort under the converged Gauss-Legendre rule.
        starts: how many starts (elements) reached it.
    """

    effort: float
    effort_converged: float
    starts: int


@dataclass
class ProblemSearch:
    """What a search found for one problem.

    Attributes:
        status: the :class:`~torch_effort.Status` name of the element returned (``CONVERGED`` when
            any start converged).
        effort: the returned element's effort (``None`` when none converged).
        starts: elements solved for this problem in the last stage (a continuation: its paths; the
            whole search's count is :attr:`SearchReport.starts`).
        converged: of which converged.
        minima: the distinct minima found, lowest effort first.
        path: for a continuation, ``{"reached": bool, "value": the last value solved, "step": the last
            step}``; for a neighbour continuation ``{"reached": True, "start": label, "parent": index}``;
            else ``None``.
        interrupted: the search of this problem was stopped by an interrupt before it finished (its
            best so far is returned; ``status`` is ``INTERRUPTED`` when nothing had converged yet).
    """

    status: str
    effort: float | None
    starts: int
    converged: int
    minima: list[Minimum] = dataclasses.field(default_factory=list)
    path: dict[str, Any] | None = None
    interrupted: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "interrupted": self.interrupted,
            "effort": self.effort,
            "starts": self.starts,
            "converged": self.converged,
            "distinct_minima": len(self.minima),
            "minima": [m.__dict__.copy() for m in self.minima],
            "path": self.path,
        }


@dataclass
class SearchReport:
    """What a search tried and found (JSON-ready through :meth:`to_dict`).

    Attributes:
        strategy: the strategy's description (:meth:`describe` of the strategy).
        problems: per problem, a :class:`ProblemSearch`.
        solves: batched :func:`~torch_effort.solve` calls made (stages included).
        starts: elements solved in all (a batch of ``B K`` counts ``B K``; stages included).
        wall_time: seconds, stages included.
        tolerance: how minima were told apart.
        stages: the reports of the strategies this one composed (a continuation's first solve, ...).
        steps: a continuation's rounds: ``{"round", "paths", "succeeded", "failed", "interrupted",
            "gave_up", "steps"}`` each (``steps``: the lengths tried, of the first eight paths of the round;
            ``interrupted``: paths whose solve an interrupt stopped, neither a success nor a failure).
        interrupted: an interrupt stopped the search before it finished (some problem's
            :attr:`ProblemSearch.interrupted` says which).
    """

    strategy: dict[str, Any]
    problems: list[ProblemSearch]
    solves: int
    starts: int
    wall_time: float
    tolerance: MinimumTolerance
    stages: list[SearchReport] = dataclasses.field(default_factory=list)
    steps: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    interrupted: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of everything in the report."""
        return {
            "strategy": self.strategy,
            "interrupted": self.interrupted,
            "solves": self.solves,
            "starts": self.starts,
            "wall_time_s": self.wall_time,
            "tolerance": {"effort": self.tolerance.effort, "coefficients": self.tolerance.coefficients},
            "problems": [p.to_dict() for p in self.problems],
            "steps": self.steps,
            "stages": [s.to_dict() for s in self.stages],
        }

    def format_table(self, limit: int | None = 50) -> str:
        """Per problem: status, best effort, starts, converged, distinct minima and the lowest few."""
        head = f"{'#':>5} {'status':<15} {'effort':>14} {'starts':>6} {'conv':>5} {'minima':>6}  lowest minima (starts)"
        lines = [head, "-" * len(head)]
        for i, p in enumerate(self.problems[:limit] if limit else self.problems):
            effort = f"{p.effort:>14.8f}" if p.effort is not None else f"{'-':>14}"
            lows = ", ".join(f"{m.effort:.6g} ({m.starts})" for m in p.minima[:4])
            lines.append(f"{i:>5} {p.status:<15} {effort} {p.starts:>6} {p.converged:>5} {len(p.minima):>6}  {lows}")
        if limit and len(self.problems) > limit:
            lines.append(f"... {len(self.problems) - limit} more problems")
        stopped = ", interrupted before it finished" if self.interrupted else ""
        kind = self.strategy.get("kind")
        lines.append(f"{kind}: {self.solves} solves, {self.starts} starts, {self.wall_time:.2f} s{stopped}")
        return "\n".join(lines)


@dataclass
class SearchResult:
    """A search's outcome.

    Attributes:
        solution: ``B`` rows, per problem the lowest-effort converged element found (or, when none
            converged, a real failed element with its status); ``wall_time`` is the search's.
        report: the :class:`SearchReport`.
        minima: per problem, the coefficients of its distinct minima, lowest effort first (each
            ``(M_b, n)``, ``M_b >= 0``): what :meth:`candidates` hands to a next strategy.
        origin: ``(B,)`` which of the problem's elements in the last batch was returned (a
            :class:`MultiStart`: the index of its start, 0 the zero start when ``zero=True``; a
            :class:`Continuation`: its path); ``None`` for :class:`BasinHopping` and :class:`Then`.
    """

    solution: Solution
    report: SearchReport
    minima: list[torch.Tensor]
    origin: torch.Tensor | None = None

    def candidates(self, keep: int = 1) -> torch.Tensor:
        """``(B, keep, n)`` starts for a next strategy: per problem its ``keep`` lowest distinct
        minima; a problem with fewer repeats its best, and one with none uses its returned element's
        coefficients (the iterate it reached).

        Raises:
            ValueError: ``keep < 1``.
        """
        keep = _check_int("keep", keep, 1)
        x = self.solution.coefficients
        rows = []
        for b, found in enumerate(self.minima):
            found = found if found.shape[0] else x[b : b + 1]
            pick = torch.arange(keep, device=found.device).clamp(max=found.shape[0] - 1)
            rows.append(found[pick])
        return torch.stack(rows) if rows else x.new_zeros(0, keep, x.shape[1])


class Strategy(Protocol):
    """What every strategy is: ``search(...) -> SearchResult`` and ``describe() -> dict``."""

    def search(
        self,
        transcription: Transcription,
        problems: ProblemBatch,
        starts: torch.Tensor | None = None,
        *,
        solver: Solver | None = None,
        throw: bool = True,
        interrupt: Any = None,
        callback: Any = None,
    ) -> SearchResult:
        """Search ``problems`` (``B``) from ``starts`` (``(B, n)``, ``(B, K, n)`` or ``None``).

        Args:
            transcription: the finite problem.
            problems: ``B`` problems of its model.
            starts: caller-supplied starting coefficients (what each strategy does with them: its
                docstring).
            solver: of every solve (default :meth:`~torch_effort.Solver.for_dtype`).
            throw: raise :class:`~torch_effort.SolveError` when a problem has no converged element,
                and :class:`SearchInterrupted` when an interrupt stopped the search.
            interrupt: an object with ``is_set()`` (e.g. a ``threading.Event``), handed to every
                solve: once set, the running solve stops at its next iteration, no other starts, and
                the best found so far is returned.
            callback: handed to every solve as its ``callback`` (see :func:`~torch_effort.solve`); a
                solve's first pass has ``iteration == 1``.

        Returns:
            :class:`SearchResult`: ``B`` rows.

        Raises:
            ValueError: bad arguments (naming them); ``interrupt`` without ``is_set()``.
            torch_effort.SolveError: ``throw=True`` and a problem with no converged element.
            SearchInterrupted: a ``KeyboardInterrupt`` in a solve (whatever ``throw`` says), or
                ``throw=True`` and the interrupt was set before the search finished.
        """
        ...

    def describe(self) -> dict[str, Any]: ...


# ---- interrupts ---------------------------------------------------------------------------------------
class SearchInterrupted(SolveInterrupted):
    """A search stopped by an interrupt: a ``KeyboardInterrupt`` (Ctrl-C) inside one of its solves,
    or, under ``throw=True``, the ``interrupt`` it was given. A :class:`~torch_effort.SolveInterrupted`
    (so a ``KeyboardInterrupt``: ``except Exception`` does not swallow it), whose ``.solution`` is
    the search's :attr:`SearchResult.solution` (the best found so far per problem) and ``.result``
    the whole :class:`SearchResult` (its report says ``interrupted``)::

        try:
            found = te.MultiStart(k=64).search(tr, problems)
        except te.search.SearchInterrupted as e:
            found = e.result
    """

    def __init__(self, message: str, result: SearchResult) -> None:
        super().__init__(message, result.solution)
        self.result = result


class _Stop:
    """The interrupt a search hands its solves: set once the caller's ``interrupt`` is, or once a
    ``KeyboardInterrupt`` ended one of the search's solves (:attr:`keyboard`)."""

    def __init__(self, interrupt: Any) -> None:
        if interrupt is not None and not callable(getattr(interrupt, "is_set", None)):
            raise ValueError(f"interrupt: expected an object with is_set() (e.g. a threading.Event), got {interrupt!r}")
        self.interrupt = interrupt
        self.keyboard: KeyboardInterrupt | None = None

    def is_set(self) -> bool:
        return self.keyboard is not None or (self.interrupt is not None and bool(self.interrupt.is_set()))


def _guarded_solve(tr, problems, stop: _Stop, solver, callback, initial=None) -> Solution:
    """One ``solve(..., throw=False)``; a Ctrl-C inside it returns its partial solution (noted in ``stop``)."""
    try:
        return solve(tr, problems, initial=initial, solver=solver, throw=False, interrupt=stop, callback=callback)
    except SolveInterrupted as e:
        stop.keyboard = e
        return e.solution


def _guarded_search(strategy, tr, problems, starts, stop: _Stop, solver, callback) -> SearchResult:
    """A composed strategy's ``search(..., throw=False)``; a Ctrl-C inside it returns what it found."""
    try:
        return strategy.search(tr, problems, starts, solver=solver, throw=False, interrupt=stop, callback=callback)
    except SearchInterrupted as e:
        stop.keyboard = e
        return e.result


def _rows_interrupted(solution: Solution, owner: torch.Tensor, batch_size: int) -> torch.Tensor:
    """``(B,)`` bool: problems with an ``INTERRUPTED`` row in ``solution`` (row ``r`` is ``owner[r]``'s)."""
    hit = (solution.status == Status.INTERRUPTED).cpu().long()
    return torch.zeros(batch_size, dtype=torch.long).index_add_(0, owner.cpu(), hit) > 0


def _mark_interrupted(result: SearchResult, interrupted: torch.Tensor) -> SearchResult:
    """Record which problems' searches an interrupt stopped (``(B,)`` bool); those with nothing
    converged get status ``INTERRUPTED`` (the returned element is still a real one)."""
    flags = interrupted.cpu().tolist()
    result.report.interrupted = any(flags)
    for b, (p, flag) in enumerate(zip(result.report.problems, flags)):
        p.interrupted = bool(flag)
        if flag and p.status != Status.CONVERGED.name:
            p.status = Status.INTERRUPTED.name
            result.solution.status[b] = int(Status.INTERRUPTED)
    return result


def _end(result: SearchResult, stop: _Stop, throw: bool) -> SearchResult:
    """Return ``result``, or raise: :class:`SearchInterrupted` after a Ctrl-C (always) or an interrupt
    (``throw``), :class:`~torch_effort.SolveError` for a problem with nothing converged (``throw``)."""
    if stop.keyboard is not None or (throw and result.report.interrupted):
        n = sum(p.interrupted for p in result.report.problems)
        why = "a KeyboardInterrupt" if stop.keyboard is not None else "the interrupt"
        raise SearchInterrupted(
            f"search interrupted by {why}: {n} of {len(result.report.problems)} problems' searches did not finish; "
            "the best found so far is this exception's .result (.solution its rows)",
            result,
        ) from stop.keyboard
    if throw:
        result.solution.error_if_failed()
    return result


# ---- shared machinery -------------------------------------------------------------------------------
class _Minima:
    """Per problem, the distinct minima seen so far (representative coefficients, efforts, counts)."""

    def __init__(self, batch_size: int, tolerance: MinimumTolerance) -> None:
        self.tolerance = tolerance
        self.found: list[list[list[Any]]] = [[] for _ in range(batch_size)]  # [x, effort, effort_conv, count]

    def _put(self, b: int, x: torch.Tensor, effort: float, effort_converged: float, count: int) -> None:
        tol = self.tolerance
        for entry in self.found[b]:
            rx, re = entry[0], entry[1]
            close = abs(effort - re) <= tol.effort * max(1.0, abs(re))
            if close and float((x - rx).abs().max()) <= tol.coefficients * max(1.0, float(rx.abs().max())):
                entry[3] += count
                if effort < re:
                    entry[0], entry[1], entry[2] = x, effort, effort_converged
                return
        self.found[b].append([x, effort, effort_converged, count])

    def add(self, solution: Solution, owner: torch.Tensor) -> None:
        """Cluster the converged rows of ``solution``; row ``r`` belongs to problem ``owner[r]``."""
        ok = solution.converged.cpu()
        effort = solution.effort.detach().cpu().tolist()
        conv = solution.effort_converged.detach().cpu().tolist()
        x = solution.coefficients.detach()
        owners = owner.cpu().tolist()
        for r in ok.nonzero().squeeze(1).tolist():
            self._put(owners[r], x[r], effort[r], conv[r], 1)

    def add_result(self, result: SearchResult) -> None:
        """The minima another search found (with their counts)."""
        for b, (xs, p) in enumerate(zip(result.minima, result.report.problems)):
            for xm, m in zip(xs, p.minima):
                self._put(b, xm, m.effort, m.effort_converged, m.starts)

    def minima(self, b: int) -> list[Minimum]:
        ordered = sorted(self.found[b], key=lambda e: e[1])
        return [Minimum(float(e[1]), float(e[2]), int(e[3])) for e in ordered]

    def coefficients(self, b: int, n: int, like: torch.Tensor) -> torch.Tensor:
        ordered = sorted(self.found[b], key=lambda e: e[1])
        if not ordered:
            return like.new_zeros(0, n)
        return torch.stack([e[0] for e in ordered])


def _best_rows(solution: Solution, owner: torch.Tensor, batch_size: int) -> torch.Tensor:
    """``(B,)`` per problem the row of ``solution`` to return: its lowest-effort converged row, or
    (none converged) its row with the smallest constraint violation (NaN last)."""
    inf = torch.tensor(float("inf"), dtype=solution.effort.dtype, device=solution.effort.device)
    effort = torch.where(solution.converged & torch.isfinite(solution.effort), solution.effort, inf)
    violation = torch.nan_to_num(solution.constraint_violation, nan=float("inf"))
    # key: converged rows by effort, then failed rows by violation (ranked after every converged one)
    rank_conv = torch.argsort(effort, stable=True)
    rank_fail = torch.argsort(violation, stable=True)
    order = torch.cat([rank_conv[torch.isfinite(effort[rank_conv])], rank_fail[~torch.isfinite(effort[rank_fail])]])
    position = torch.empty_like(order)
    position[order] = torch.arange(order.numel(), device=order.device)
    owner = owner.to(order.device)
    first = torch.full((batch_size,), order.numel(), dtype=order.dtype, device=order.device)
    first = first.scatter_reduce(0, owner, position, reduce="amin")
    return order[first]


def _gather(solution: Solution, rows: torch.Tensor, wall_time: float) -> Solution:
    out = solution[rows]
    out.wall_time = wall_time
    return out


def _problem_reports(solution: Solution, owner: torch.Tensor, minima: _Minima, batch_size: int, counts):
    """Per problem a :class:`ProblemSearch` for the returned ``solution`` (one row per problem)."""
    out = []
    for b in range(batch_size):
        st = Status(int(solution.status[b]))
        out.append(
            ProblemSearch(
                status=st.name,
                effort=float(solution.effort[b]) if st == Status.CONVERGED else None,
                starts=int(counts[b][0]),
                converged=int(counts[b][1]),
                minima=minima.minima(b),
            )
        )
    return out


def _finish(
    strategy,
    tr,
    flat: Solution,
    owner,
    minima: _Minima,
    batch_size,
    counts,
    solves,
    starts,
    clock,
    throw,
    stages=(),
    steps=(),
) -> SearchResult:
    """Pick the returned rows, build the report, raise under ``throw`` for problems with no converged element."""
    wall = time.perf_counter() - clock
    rows = _best_rows(flat, owner, batch_size)
    solution = _gather(flat, rows, wall)
    report = SearchReport(
        strategy=strategy.describe(),
        problems=_problem_reports(solution, owner, minima, batch_size, counts),
        solves=solves,
        starts=starts,
        wall_time=wall,
        tolerance=minima.tolerance,
        stages=list(stages),
        steps=list(steps),
    )
    found = [minima.coefficients(b, tr.n_variables, flat.coefficients) for b in range(batch_size)]
    # the problem's elements are contiguous in the batch: origin = row - the problem's first row
    owner = owner.to(rows.device)
    first_row = torch.full((batch_size,), owner.numel(), dtype=torch.long, device=rows.device)
    first_row = first_row.scatter_reduce(0, owner, torch.arange(owner.numel(), device=rows.device), reduce="amin")
    result = SearchResult(solution, report, found, (rows - first_row).cpu())
    if throw:
        solution.error_if_failed()
    return result


def _counts(flat: Solution, owner: torch.Tensor, batch_size: int) -> torch.Tensor:
    """``(B, 2)`` elements and converged elements per problem."""
    owner = owner.to(flat.status.device)
    total = torch.zeros(batch_size, dtype=torch.long, device=owner.device).index_add_(0, owner, torch.ones_like(owner))
    conv = torch.zeros(batch_size, dtype=torch.long, device=owner.device).index_add_(0, owner, flat.converged.long())
    return torch.stack([total, conv], dim=1).cpu().tolist()


def _solve_starts(
    tr, problems: ProblemBatch, starts: torch.Tensor, solver, stop: _Stop, callback
) -> tuple[Solution, torch.Tensor]:
    """One batched solve of ``(B, K, n)`` starts: ``B K`` elements, problem ``b``'s at rows ``b K .. b K + K - 1``."""
    B, K, n = starts.shape
    flat_problems = problems if K == 1 else problems.repeat_interleave(K)
    sol = _guarded_solve(tr, flat_problems, stop, solver, callback, initial=starts.reshape(B * K, n))
    owner = torch.arange(B).repeat_interleave(K)
    return sol, owner


def _problem_key(problems: ProblemBatch) -> torch.Tensor:
    """``(B, F)`` float64 on the CPU: everything that makes each problem what it is (boundary values
    and velocities, t0, t1, parameters); equal rows are the same problem."""
    model = problems.model
    names = column_names(model.coordinates, list(model.parameters), times=("t0", "t1"))
    return problems.columns(names).to("cpu", torch.float64)


def _check_problems(transcription, problems) -> None:
    if not isinstance(transcription, Transcription):
        raise ValueError(f"transcription: expected a Transcription, got {type(transcription).__name__}")
    if not isinstance(problems, ProblemBatch):
        raise ValueError(f"problems: expected a ProblemBatch, got {type(problems).__name__}")


# ---- strategies ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SingleStart:
    """One solve per start: from zero coefficients, or from the ``(B, n)`` starts given (with
    ``(B, K, n)`` starts, all ``K`` in one batch, the lowest kept: a multi-start of exactly those).

    Attributes:
        tolerance: how minima are told apart in the report.
    """

    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)

    def describe(self) -> dict[str, Any]:
        return {"kind": "single_start"}

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`: ``starts`` ``(B, n)`` or ``(B, K, n)``, default zero."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        x = _as_starts(starts, B, tr.n_variables, tr.dtype, tr.device)
        if x.shape[1] == 0:
            x = torch.zeros(B, 1, tr.n_variables, dtype=tr.dtype, device=tr.device)
        flat, owner = _solve_starts(tr, problems, x, solver, stop, callback)
        minima = _Minima(B, self.tolerance)
        minima.add(flat, owner)
        counts = _counts(flat, owner, B)
        result = _finish(self, tr, flat, owner, minima, B, counts, 1, flat.batch_size, clock, False)
        return _end(_mark_interrupted(result, _rows_interrupted(flat, owner, B)), stop, throw)


@dataclass(frozen=True)
class MultiStart:
    """``K`` starts per problem solved in one batch of ``B K`` elements; the lowest converged effort
    per problem is returned.

    The starts of problem ``b``, in this order: the zero start (``zero=True``), the caller's starts
    (``starts[b]``, ``(K', n)``), then ``k`` random ones, ``random_starts(tr, B, k, scale, decay,
    seed)[b]`` (``b_j ~ N(0, (scale / k_j^decay)^2)`` for mode number ``k_j``): ``K = zero + K' + k``.
    The zero start is one element of that batch, started like every other (least-squares multipliers
    at zero coefficients), so it is not the cold solve ``te.solve(tr, problems)``: a batched solve's
    rounding depends on the rows beside it, and on a problem whose paths part at rounding level the
    two end apart. Where a result must never be worse than the cold solve, solve that and keep the
    lower of the two (the surrogate's hypothesis start solves its zero starts as that very call).

    Attributes:
        k: random starts per problem, ``>= 0``.
        scale: amplitude of the random starts' first mode (coordinate units), finite ``>= 0``. For the
            lazy monkey's hand-stand, 1 rad (its minima's active coefficients are of order 1 to 5).
        decay: the random amplitude falls as ``1 / k_j^decay`` with the mode number.
        seed: of the random starts.
        zero: include the zero start.
        tolerance: how minima are told apart in the report.

    Raises:
        ValueError: ``k < 0``, no start at all (``K < 1``), a non-finite or negative scale or decay.
    """

    k: int = 16
    scale: float = 1.0
    decay: float = 1.0
    seed: int = 0
    zero: bool = True
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)

    def __post_init__(self) -> None:
        _check_int("k", self.k, 0)
        _check_scale("scale", self.scale)
        _check_scale("decay", self.decay)
        _check_int("seed", self.seed, 0)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "multi_start",
            "k": self.k,
            "scale": self.scale,
            "decay": self.decay,
            "seed": self.seed,
            "zero": self.zero,
        }

    def starts_for(self, transcription: Transcription, problems: ProblemBatch, starts=None) -> torch.Tensor:
        """``(B, K, n)``: the starts this strategy solves (zero, the caller's, the random ones).

        Raises:
            ValueError: ``K < 1`` (``k = 0``, ``zero=False`` and no caller's starts), naming ``k``.
        """
        tr, B = transcription, problems.batch_size
        given = _as_starts(starts, B, tr.n_variables, tr.dtype, tr.device)
        parts = []
        if self.zero:
            parts.append(torch.zeros(B, 1, tr.n_variables, dtype=tr.dtype, device=tr.device))
        parts.append(given)
        parts.append(random_starts(tr, B, self.k, self.scale, self.decay, self.seed))
        x = torch.cat(parts, dim=1)
        if x.shape[1] < 1:
            raise ValueError(
                f"k: expected at least one start per problem (K >= 1), got k={self.k}, zero={self.zero} and "
                f"{given.shape[1]} given starts"
            )
        return x

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` ``(B, n)`` or ``(B, K', n)`` are added to the zero and random ones."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        x = self.starts_for(tr, problems, starts)
        flat, owner = _solve_starts(tr, problems, x, solver, stop, callback)
        minima = _Minima(B, self.tolerance)
        minima.add(flat, owner)
        counts = _counts(flat, owner, B)
        result = _finish(self, tr, flat, owner, minima, B, counts, 1, flat.batch_size, clock, False)
        return _end(_mark_interrupted(result, _rows_interrupted(flat, owner, B)), stop, throw)


@dataclass(frozen=True)
class Continuation:
    """Follow one input (``field``) from ``start`` to each problem's own value, warm-starting every
    solve from the last converged coefficients (``initial=previous.coefficients``), batched: every
    round solves one step of every path still going in one batch.

    The path of a problem: from ``start`` through the ``schedule`` values that lie strictly between
    ``start`` and its own value, to its own value. The first solve, at ``start``, is ``first``'s
    (default :class:`SingleStart`: from zero, or from the given starts), and its ``keep`` lowest
    distinct minima per problem each start a path (``B keep`` paths). Step control per path: a step
    is at most ``step`` long (and never passes the next schedule value); after a converged step the
    step grows by ``grow`` (up to ``max_step``), after a failed one the path retries from its last
    converged point with the step times ``shrink``; once the step would be below ``min_step`` the
    path gives up. A path that gave up ends with one direct solve at the problem's own value from its
    last converged point (its status says whether that converged; the report's ``path`` says it gave
    up, where). Every path ends with a solve at exactly the given problem (a reached path's is a
    re-solve from its converged point, which returns it unchanged), so the solution's rows are the
    given problems.

    Attributes:
        field: the input followed (:data:`FIELDS`): ``"duration"``, ``"t1"``, ``"parameters.g"``,
            ``"end.q"``, ...
        start: where every path starts: a number, or several (``S`` paths per problem, one from each,
            all in the same batches: an ensemble of paths, the lowest end kept).
        step: the first step, ``> 0`` (a number, or one per start); ``inf`` goes straight to the next
            schedule value (or the end).
        min_step: a path gives up when its step would fall below this, ``> 0``.
        max_step: the longest step, ``>= step`` (default: unbounded).
        grow: step factor after a success, ``>= 1``.
        shrink: step factor after a failure, in ``(0, 1)``.
        schedule: values every path passes through on its way (those between its start and its end).
        first: the strategy of the solve at ``start``.
        keep: distinct minima of ``first`` per problem to continue, ``>= 1``.
        max_rounds: rounds of steps at most, ``>= 1``; paths still going then give up.
        tolerance: how minima are told apart in the report.
        verification: ``None`` (default): a step succeeds when its solve converges. A
            :class:`~torch_effort.verification.Tolerances`: it succeeds only when it converges *and*
            :func:`~torch_effort.verify` passes under those tolerances (obeys Newton between the nodes
            too), so that a path stops where the transcription stops resolving the motion: a feasibility
            threshold measured by verified motions, not by convergence at the nodes.

    Raises:
        ValueError: a non-positive or non-finite ``step``/``min_step``, ``min_step > step``, a
            ``max_step < step``, ``grow < 1``, ``shrink`` outside ``(0, 1)``, a non-finite ``start``
            or schedule value, ``keep < 1``; at search time an unknown ``field``, a problem whose value
            is not finite (its path never reaches it).
    """

    field: str = "duration"
    start: float | Sequence[float] = 20.0
    step: float | Sequence[float] = 10.0
    min_step: float = 0.1
    max_step: float = math.inf
    grow: float = 1.5
    shrink: float = 0.5
    schedule: Sequence[float] = ()
    first: Any = dataclasses.field(default_factory=SingleStart)
    keep: int = 1
    max_rounds: int = 200
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)
    verification: Any = None

    def __post_init__(self) -> None:
        from torch_effort.verification import Tolerances

        if self.verification is not None and not isinstance(self.verification, Tolerances):
            raise ValueError(f"verification: expected None or a te.Tolerances, got {self.verification!r}")

        def number(name, value, finite=True):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
                raise ValueError(f"{name}: expected a number, got {value!r}")
            if finite and not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            return float(value)

        starts = self._starts()
        for i, v in enumerate(starts):
            number("start" if len(starts) == 1 else f"start[{i}]", v)
        step_values = self._steps()
        if len(step_values) not in (1, len(starts)):
            raise ValueError(f"step: expected one step or one per start ({len(starts)}), got {len(step_values)}")
        for v in step_values:
            if not number("step", v, finite=False) > 0:
                raise ValueError(f"step: expected a step > 0, got {self.step!r}")
        step = min(float(v) for v in step_values)
        min_step = number("min_step", self.min_step)
        if not min_step > 0:
            raise ValueError(f"min_step: expected a step > 0, got {self.min_step!r}")
        if min_step > step:
            raise ValueError(f"min_step: expected min_step <= step ({self.step!r}), got {self.min_step!r}")
        if not number("max_step", self.max_step, finite=False) >= max(float(v) for v in step_values):
            raise ValueError(f"max_step: expected max_step >= step ({self.step!r}), got {self.max_step!r}")
        if not number("grow", self.grow) >= 1:
            raise ValueError(f"grow: expected a factor >= 1, got {self.grow!r}")
        if not 0 < number("shrink", self.shrink) < 1:
            raise ValueError(f"shrink: expected a factor in (0, 1), got {self.shrink!r}")
        for i, v in enumerate(self.schedule):
            number(f"schedule[{i}]", v)
        _check_int("keep", self.keep, 1)
        _check_int("max_rounds", self.max_rounds, 1)

    def _starts(self) -> tuple[float, ...]:
        return tuple(self.start) if isinstance(self.start, Sequence) else (self.start,)

    def _unverified(self, solution: Solution, converged: torch.Tensor) -> torch.Tensor:
        """``(B,)`` bool: converged rows that fail :func:`~torch_effort.verify` under :attr:`verification`."""
        from torch_effort.verification import verify

        rows = converged.nonzero().squeeze(1)
        report = verify(solution[rows], tolerances=self.verification)
        out = torch.zeros_like(converged)
        out[rows] = ~report.passed.cpu()
        return out

    def _steps(self) -> tuple[float, ...]:
        return tuple(self.step) if isinstance(self.step, Sequence) else (self.step,)

    def describe(self) -> dict[str, Any]:
        start, step = self._starts(), self._steps()
        return {
            "kind": "continuation",
            "field": self.field,
            "start": [float(v) for v in start] if isinstance(self.start, Sequence) else float(self.start),
            "step": [float(v) for v in step] if isinstance(self.step, Sequence) else float(self.step),
            "min_step": self.min_step,
            "max_step": self.max_step,
            "grow": self.grow,
            "shrink": self.shrink,
            "schedule": [float(v) for v in self.schedule],
            "keep": self.keep,
            "max_rounds": self.max_rounds,
            "first": self.first.describe(),
            "verification": None if self.verification is None else dataclasses.asdict(self.verification),
        }

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``first`` (the solve at ``start``).

        Interrupted, no further round starts; a path not yet at its problem ends with one evaluation
        there at its last converged point (a solve with the interrupt set takes no step), so its row is
        that point's real figures at the given problem (status ``INTERRUPTED`` unless it happens to
        be converged there)."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        parse_column(problems.model, self.field, "field")
        target = problems.column(self.field)
        if not bool(torch.isfinite(target).all()):
            bad = (~torch.isfinite(target)).nonzero().squeeze(1).tolist()
            raise ValueError(f"problems: {self.field} is not finite at elements {bad[:10]}: no path reaches it")
        start_values = torch.tensor(self._starts(), dtype=torch.float64)
        S = start_values.numel()
        step_values = torch.tensor(self._steps(), dtype=torch.float64).expand(S)
        distance = (target.to(torch.float64).cpu()[:, None] - start_values[None, :]).abs()
        longest = float(distance.max()) if B else 0.0
        if longest > self.max_rounds * self.max_step:
            raise ValueError(
                f"max_rounds: {self.max_rounds} steps of at most max_step={self.max_step} cover "
                f"{self.max_rounds * self.max_step:g}, but a path from start={self.start} to its problem's "
                f"{self.field} is {longest:g} long: it never reaches the target"
            )
        # S start values per problem, problem-major: row b S + s starts problem b at start_values[s]
        replicas = problems if S == 1 else problems.repeat_interleave(S)
        start_rows = start_values.repeat(B)
        try:
            at_start = replicas.with_column(self.field, start_rows.to(target))
        except ValueError as e:
            raise ValueError(f"start: {self.field} = {self.start} is not a valid problem ({e})") from None
        if starts is not None:
            starts = _as_starts(starts, B, tr.n_variables, tr.dtype, tr.device).repeat_interleave(S, dim=0)
        # problems that differ only in the field are the same problem at the start: solve each once
        key = _problem_key(at_start)
        if starts is not None:
            given = _as_starts(starts, B * S, tr.n_variables, tr.dtype, tr.device)
            key = torch.cat([key, given.reshape(B * S, -1).to("cpu", torch.float64)], dim=1)
        unique, inverse = torch.unique(key, dim=0, return_inverse=True)
        R = key.shape[0]
        representative = torch.full((unique.shape[0],), R, dtype=torch.long)
        representative = representative.scatter_reduce(0, inverse, torch.arange(R), reduce="amin")
        rep_dev = representative.to(at_start.device)
        first_starts = None if starts is None else given[representative.to(given.device)]
        first = _guarded_search(self.first, tr, at_start.take(rep_dev), first_starts, stop, solver, callback)
        K = self.keep
        P = B * S * K
        x = first.candidates(K)[inverse.to(first.solution.coefficients.device)].reshape(P, tr.n_variables).clone()
        owner = torch.arange(B).repeat_interleave(S * K)
        paths = problems if S * K == 1 else problems.repeat_interleave(S * K)
        goal = paths.column(self.field).to(torch.float64).cpu()
        # a path starts only from a minimum its first solve found
        found = torch.tensor([m.shape[0] > 0 for m in first.minima], dtype=torch.bool)
        started = found[inverse].repeat_interleave(K)
        value = start_rows.repeat_interleave(K)
        h = step_values.repeat(B).repeat_interleave(K)
        going = started & (value != goal)
        gave_up = ~started
        # paths whose first solve an interrupt stopped
        first_cut = torch.tensor([p.interrupted for p in first.report.problems], dtype=torch.bool)
        cut = first_cut[inverse].repeat_interleave(K)
        schedule = torch.tensor(sorted(float(v) for v in self.schedule), dtype=torch.float64)
        pieces: list[tuple[Solution, torch.Tensor]] = []  # (rows solved at their own problem, their paths)
        steps, solves, n_starts, rounds = [], first.report.solves, first.report.starts, 0
        while bool(going.any()) and rounds < self.max_rounds and not stop.is_set():
            rounds += 1
            idx = going.nonzero().squeeze(1)
            c, g = value[idx], goal[idx]
            direction = torch.sign(g - c)
            # the next stop: the nearest schedule value strictly between c and g, else g
            nxt = g.clone()
            if schedule.numel():
                ahead = (schedule[None, :] - c[:, None]) * direction[:, None] > 0
                before = (g[:, None] - schedule[None, :]) * direction[:, None] > 0
                dist = torch.where(ahead & before, (schedule[None, :] - c[:, None]).abs(), torch.inf)
                near, j = dist.min(dim=1)
                nxt = torch.where(torch.isfinite(near), schedule[j], g)
            proposal = torch.where((nxt - c).abs() <= h[idx], nxt, c + direction * h[idx])
            sub = paths.take(idx.to(paths.device)).with_column(self.field, proposal.to(target))
            sol = _guarded_solve(tr, sub, stop, solver, callback, initial=x[idx.to(x.device)])
            solves, n_starts = solves + 1, n_starts + sol.batch_size
            ok = sol.converged.cpu()
            unverified = torch.zeros_like(ok)
            if self.verification is not None and bool(ok.any()):
                unverified = self._unverified(sol, ok)
                ok &= ~unverified
            # a solve an interrupt stopped is neither a success nor a failure: the path stays where it was
            halted = (sol.status == Status.INTERRUPTED).cpu()
            failed = ~ok & ~halted
            good, bad = idx[ok], idx[failed]
            x[good.to(x.device)] = sol.coefficients[ok.to(x.device)]
            taken = (proposal - c).abs()
            value[good] = proposal[ok]
            h[good] = torch.clamp(torch.maximum(h[good], taken[ok]) * self.grow, max=self.max_step)
            h[bad] = taken[failed] * self.shrink
            ended = bad[h[bad] < self.min_step]
            gave_up[ended] = True
            going[ended] = False
            arrived = ok & (proposal == g)
            going[idx[arrived]] = False
            if bool(arrived.any()):
                pieces.append((sol[arrived.nonzero().squeeze(1)], idx[arrived]))
            log.info(
                "continuation round %d: %d paths, %d converged, %d failed, %d interrupted, %d gave up; %s from %.6g "
                "to %.6g",
                rounds,
                idx.numel(),
                int(ok.sum()),
                int(failed.sum()),
                int(halted.sum()),
                int(ended.numel()),
                self.field,
                float(proposal.min()),
                float(proposal.max()),
            )
            steps.append(
                {
                    "round": rounds,
                    "paths": int(idx.numel()),
                    "succeeded": int(ok.sum()),
                    "failed": int(failed.sum()),
                    "interrupted": int(halted.sum()),
                    "gave_up": int(ended.numel()),
                    "unverified": int(unverified.sum()),
                    "steps": [float(v) for v in taken[:8]],
                }
            )
        if stop.is_set():
            cut |= going  # stopped on the way
        else:
            gave_up |= going  # out of rounds
        # the paths with no solve at their own problem yet (gave up, never started, or starting there):
        # one direct solve from their last converged point
        arrived_paths = torch.cat([p for _, p in pieces]) if pieces else torch.zeros(0, dtype=torch.long)
        rest = torch.ones(P, dtype=torch.bool)
        rest[arrived_paths] = False
        rest_idx = rest.nonzero().squeeze(1)
        if rest_idx.numel():
            rows = rest_idx.to(x.device)
            # interrupted: an evaluation at the problem (no step), its last converged point's real figures
            sol = _guarded_solve(tr, paths.take(rows), stop, solver, callback, initial=x[rows])
            solves, n_starts = solves + 1, n_starts + sol.batch_size
            pieces.append((sol, rest_idx))
            cut[rest_idx] |= (sol.status == Status.INTERRUPTED).cpu()
        flat = Solution.cat([piece for piece, _ in pieces], order=[rows for _, rows in pieces])
        minima = _Minima(B, self.tolerance)
        minima.add(flat, owner)
        counts = _counts(flat, owner, B)
        result = _finish(
            self, tr, flat, owner, minima, B, counts, solves, n_starts, clock, False, stages=[first.report], steps=steps
        )
        chosen = _best_rows(flat, owner, B).cpu()
        for b, p in enumerate(result.report.problems):
            r = int(chosen[b])
            p.path = {
                "reached": not bool(gave_up[r] | cut[r]),
                "value": float(value[r]) if bool(started[r]) else None,
                "step": float(h[r]),
            }
        interrupted = torch.zeros(B, dtype=torch.long).index_add_(0, owner, cut.long()) > 0
        return _end(_mark_interrupted(result, interrupted), stop, throw)


@dataclass(frozen=True)
class BasinHopping:
    """Rounds of restarts around the best solution so far (the incumbent): each round solves ``k``
    seeded perturbations ``x* + random_starts(tr, B, k, scale, decay, seed + round)`` per problem in
    one batch and keeps the lowest converged effort (the incumbent changes only to a lower one).

    Attributes:
        rounds: rounds of perturbations, ``>= 1``.
        k: perturbations per problem and round, ``>= 1``.
        scale, decay: of the perturbations (as :func:`random_starts`), finite ``>= 0``.
        seed: round ``r`` (0, 1, ...) draws with ``seed + r``.
        first: the strategy that gives the first incumbent (default :class:`SingleStart`).
        tolerance: how minima are told apart in the report.

    Raises:
        ValueError: ``rounds < 1``, ``k < 1``, a non-finite or negative scale or decay.
    """

    rounds: int = 4
    k: int = 8
    scale: float = 0.3
    decay: float = 1.0
    seed: int = 0
    first: Any = dataclasses.field(default_factory=SingleStart)
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)

    def __post_init__(self) -> None:
        _check_int("rounds", self.rounds, 1)
        _check_int("k", self.k, 1)
        _check_scale("scale", self.scale)
        _check_scale("decay", self.decay)
        _check_int("seed", self.seed, 0)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "basin_hopping",
            "rounds": self.rounds,
            "k": self.k,
            "scale": self.scale,
            "decay": self.decay,
            "seed": self.seed,
            "first": self.first.describe(),
        }

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``first``. Interrupted, no further round
        starts (every problem's search is then unfinished) and the incumbent is returned."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        incumbent = _guarded_search(self.first, tr, problems, starts, stop, solver, callback)
        cut = torch.tensor([p.interrupted for p in incumbent.report.problems], dtype=torch.bool)
        best = incumbent.solution
        minima = _Minima(B, self.tolerance)
        minima.add_result(incumbent)
        total = torch.tensor([[p.starts, p.converged] for p in incumbent.report.problems], dtype=torch.long)
        solves, n_starts = incumbent.report.solves, incumbent.report.starts
        owner = torch.arange(B).repeat_interleave(self.k)
        for r in range(self.rounds):
            if stop.is_set():  # the rounds left are not done: no problem's search finished
                cut[:] = True
                break
            noise = random_starts(tr, B, self.k, self.scale, self.decay, self.seed + r)
            flat, _ = _solve_starts(tr, problems, best.coefficients[:, None] + noise, solver, stop, callback)
            cut |= _rows_interrupted(flat, owner, B)
            if stop.is_set() and r < self.rounds - 1:
                cut[:] = True
            solves, n_starts = solves + 1, n_starts + flat.batch_size
            minima.add(flat, owner)
            total += torch.tensor(_counts(flat, owner, B), dtype=torch.long)
            # the incumbent and this round's rows: keep the lower (a converged one beats a failed one)
            both = Solution.cat([best, flat])
            rows = _best_rows(both, torch.cat([torch.arange(B), owner]), B)
            best = both[rows]
        result = _finish(
            self,
            tr,
            best,
            torch.arange(B),
            minima,
            B,
            total.tolist(),
            solves,
            n_starts,
            clock,
            False,
            stages=[incumbent.report],
        )
        result.origin = None  # the incumbent may come from any round
        return _end(_mark_interrupted(result, cut), stop, throw)


def cat_solutions(a: Solution, b: Solution) -> Solution:
    """The rows of ``a`` then those of ``b``: ``Solution.cat([a, b])`` (the older name)."""
    return Solution.cat([a, b])


@dataclass(frozen=True)
class Then:
    """``second`` started from the ``keep`` lowest distinct minima ``first`` found per problem
    (``second.search(tr, problems, first_result.candidates(keep))``), on the same problems. E.g.
    ``Then(Continuation(start=20), BasinHopping())``: perturb the minimum a continuation reached.

    Raises:
        ValueError: ``keep < 1``.
    """

    first: Any
    second: Any
    keep: int = 1

    def __post_init__(self) -> None:
        _check_int("keep", self.keep, 1)

    def describe(self) -> dict[str, Any]:
        return {"kind": "then", "first": self.first.describe(), "second": self.second.describe(), "keep": self.keep}

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``first``. Interrupted during ``first``,
        ``second`` is not run (every problem's search is then unfinished)."""
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        B = problems.batch_size
        a = _guarded_search(self.first, transcription, problems, starts, stop, solver, callback)
        results = [a]
        if not stop.is_set():
            results.append(
                _guarded_search(self.second, transcription, problems, a.candidates(self.keep), stop, solver, callback)
            )
        # the lower of the two per problem (the second usually is, but never report worse than the first)
        both = Solution.cat([r.solution for r in results])
        solution = both[_best_rows(both, torch.arange(B).repeat(len(results)), B)]
        wall = time.perf_counter() - clock
        solution.wall_time = wall
        minima = _Minima(B, results[-1].report.tolerance)
        for r in results:
            minima.add_result(r)
        rows = []
        for i in range(B):
            st = Status(int(solution.status[i]))
            parts = [r.report.problems[i] for r in results]
            effort = float(solution.effort[i]) if st == Status.CONVERGED else None
            starts_i, conv_i = sum(p.starts for p in parts), sum(p.converged for p in parts)
            path = results[1].report.problems[i].path if len(results) > 1 else None
            rows.append(ProblemSearch(st.name, effort, starts_i, conv_i, minima.minima(i), path))
        report = SearchReport(
            self.describe(),
            rows,
            sum(r.report.solves for r in results),
            sum(r.report.starts for r in results),
            wall,
            minima.tolerance,
            [r.report for r in results],
        )
        found = [minima.coefficients(i, transcription.n_variables, solution.coefficients) for i in range(B)]
        result = SearchResult(solution, report, found)
        cut = torch.tensor([any(r.report.problems[i].interrupted for r in results) for i in range(B)], dtype=torch.bool)
        if len(results) == 1:  # second never ran
            cut[:] = True
        return _end(_mark_interrupted(result, cut), stop, throw)


@dataclass(frozen=True)
class Fallback:
    """``second`` on the problems ``first`` left without a converged result only (one sub-batch),
    the lower of the two kept per problem. E.g. ``Fallback(labels, Continuation(start=20))``: a
    duration continuation for the problems a label search left ``UNRESOLVED`` or failed, at no cost
    for the others. ``second`` starts from its own starts (a failed point is no start).
    """

    first: Any
    second: Any

    def describe(self) -> dict[str, Any]:
        return {"kind": "fallback", "first": self.first.describe(), "second": self.second.describe()}

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``first``. Interrupted during ``first``,
        ``second`` is not run (the problems it would have taken are unfinished)."""
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        B = problems.batch_size
        a = _guarded_search(self.first, transcription, problems, starts, stop, solver, callback)
        cut = torch.tensor([p.interrupted for p in a.report.problems], dtype=torch.bool)
        redo = (~a.solution.converged.cpu() & ~cut).nonzero().squeeze(1)
        minima = _Minima(B, a.report.tolerance)
        minima.add_result(a)
        solution, rows, stages = a.solution, list(a.report.problems), [a.report]
        solves, n_starts = a.report.solves, a.report.starts
        if redo.numel() and stop.is_set():
            cut[redo] = True
        elif redo.numel():
            sub = problems.take(redo.to(problems.start_position.device))
            b = _guarded_search(self.second, transcription, sub, None, stop, solver, callback)
            stages.append(b.report)
            solves, n_starts = solves + b.report.solves, n_starts + b.report.starts
            R = int(redo.numel())
            both = Solution.cat([a.solution[redo], b.solution])
            chosen = both[_best_rows(both, torch.arange(R).repeat(2), R)]
            keep = (~torch.isin(torch.arange(B), redo)).nonzero().squeeze(1)
            solution = Solution.cat([a.solution[keep], chosen], order=[keep, redo])
            for j, i in enumerate(redo.tolist()):
                for xm, m in zip(b.minima[j], b.report.problems[j].minima):
                    minima._put(i, xm, m.effort, m.effort_converged, m.starts)
                pa, pb = rows[i], b.report.problems[j]
                cut[i] = bool(pb.interrupted)
                st = Status(int(solution.status[i]))
                effort = float(solution.effort[i]) if st == Status.CONVERGED else None
                rows[i] = ProblemSearch(
                    st.name, effort, pa.starts + pb.starts, pa.converged + pb.converged, minima.minima(i), pb.path
                )
        wall = time.perf_counter() - clock
        solution.wall_time = wall
        report = SearchReport(self.describe(), rows, solves, n_starts, wall, minima.tolerance, stages)
        found = [minima.coefficients(i, transcription.n_variables, solution.coefficients) for i in range(B)]
        return _end(_mark_interrupted(SearchResult(solution, report, found), cut), stop, throw)


# ---- warm starts along a tree through the problems ----------------------------------------------------
def neighbour_tree(inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A nearest-neighbour tree through the rows of ``inputs`` (a minimum spanning tree, Prim's, grown
    from the row nearest the mean), in inputs standardised per column (constant columns dropped).

    Args:
        inputs: ``(B, F)`` one row per problem.

    Returns:
        ``(parent, depth)``, each ``(B,)`` int64: every row's neighbour in the tree towards the root
        (``-1`` for the root) and its distance in edges from the root.
    """
    X = inputs.to(torch.float64)
    B = X.shape[0]
    parent = torch.full((B,), -1, dtype=torch.long)
    depth = torch.zeros(B, dtype=torch.long)
    if B == 0:
        return parent, depth
    spread = X.std(dim=0) if B > 1 else torch.zeros(X.shape[1], dtype=X.dtype)
    keep = spread > 0
    Z = (X[:, keep] - X[:, keep].mean(dim=0)) / spread[keep] if bool(keep.any()) else X.new_zeros(B, 1)
    D = torch.cdist(Z, Z)
    root = int(Z.norm(dim=1).argmin())
    in_tree = torch.zeros(B, dtype=torch.bool)
    in_tree[root] = True
    best, via = D[root].clone(), torch.full((B,), root, dtype=torch.long)
    for _ in range(B - 1):  # Prim's algorithm: B - 1 vector steps of length B (book-keeping, not a solve)
        j = int(torch.where(in_tree, torch.inf, best).argmin())
        in_tree[j] = True
        parent[j], depth[j] = via[j], depth[via[j]] + 1
        closer = D[j] < best
        best, via = torch.where(closer, D[j], best), torch.where(closer, j, via)
    return parent, depth


@dataclass(frozen=True)
class NeighbourContinuation:
    """Warm starts along a nearest-neighbour tree through the problems themselves (not along one
    input, as :class:`Continuation`): :func:`neighbour_tree` through the problems' inputs (boundary
    values and velocities, ``t0``, ``t1``, parameters), its root solved by ``root``, then each level
    of the tree in one batch, every problem warm-started from its parent's coefficients; a problem
    whose warm start does not converge is solved again from zero (one batch per level), and its
    children start from that. Neighbouring problems so tend to stay on one branch of minima (the
    start strategy of a dataset a surrogate learns from; ``docs/search.md``).

    Each problem's :attr:`ProblemSearch.path` is ``{"reached": True, "start": label, "parent":
    index}`` (every path ends at its own problem): the start that produced it (the root's label from
    ``root``, :func:`start_labels`; ``"neighbour"``; ``"zero-fallback"``) and the problem (its index
    in the batch) whose solution was its warm start (``-1``: none).

    Attributes:
        root: the strategy that solves the root, or ``None``: one solve from zero, as ``te.solve``
            (zero coefficients and multipliers).
        tolerance: how minima are told apart in the report.
    """

    root: Any = dataclasses.field(default_factory=lambda: MultiStart(k=8))
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)

    def describe(self) -> dict[str, Any]:
        return {"kind": "neighbour_continuation", "root": None if self.root is None else self.root.describe()}

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``root`` for the root's row (the others
        start from their parent). Interrupted, each level left is evaluated where it starts (a solve
        with the interrupt set takes no step)."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        given = None if starts is None else _as_starts(starts, B, tr.n_variables, tr.dtype, tr.device)
        parent, depth = neighbour_tree(_problem_key(problems))
        labels = [""] * B
        start_from = torch.full((B,), -1, dtype=torch.long)
        x = torch.zeros(B, tr.n_variables, dtype=tr.dtype, device=tr.device)
        pieces: list[tuple[Solution, torch.Tensor]] = []
        stages, solves, n_starts = [], 0, 0
        for level in range(int(depth.max()) + 1 if B else 0):
            rows = (depth == level).nonzero().squeeze(1)
            dev = rows.to(x.device)
            if level == 0:
                sol, root_labels, report = self._solve_root(tr, problems.take(dev), given, rows, stop, solver)
                if report is None:
                    solves, n_starts = solves + 1, n_starts + rows.numel()
                else:
                    solves, n_starts = solves + report.solves, n_starts + report.starts
                    stages.append(report)
                for r, label in zip(rows.tolist(), root_labels):
                    labels[r] = label
            else:
                sol = _guarded_solve(tr, problems.take(dev), stop, solver, None, initial=x[parent[rows].to(x.device)])
                solves, n_starts = solves + 1, n_starts + sol.batch_size
                for r in rows.tolist():
                    labels[r], start_from[r] = "neighbour", int(parent[r])
                book = (labels, start_from, pieces)
                sol, rows, retried = self._fall_back(tr, problems, sol, rows, x, book, stop, solver)
                solves, n_starts = solves + bool(retried), n_starts + retried
            x[rows.to(x.device)] = sol.coefficients
            pieces.append((sol, rows))
        flat = Solution.cat([piece for piece, _ in pieces], order=[r for _, r in pieces])
        owner = torch.arange(B)
        minima = _Minima(B, self.tolerance)
        minima.add(flat, owner)
        result = _finish(
            self, tr, flat, owner, minima, B, _counts(flat, owner, B), solves, n_starts, clock, False, stages=stages
        )
        for b, p in enumerate(result.report.problems):
            p.path = {"reached": True, "start": labels[b], "parent": int(start_from[b])}
        result.origin = None
        return _end(_mark_interrupted(result, _rows_interrupted(flat, owner, B)), stop, throw)

    def _solve_root(self, tr, root_problems, given, rows, stop, solver):
        """The root's solution, its start labels and the root strategy's report (``None``: a cold solve)."""
        if self.root is None:
            sol = _guarded_solve(tr, root_problems, stop, solver, None)
            return sol, ["zero"] * rows.numel(), None
        starts = None if given is None else given[rows.to(given.device)]
        found = _guarded_search(self.root, tr, root_problems, starts, stop, solver, None)
        return found.solution, start_labels(self.root, found, 0 if starts is None else starts.shape[1]), found.report

    @staticmethod
    def _fall_back(tr, problems, sol, rows, x, book, stop, solver):
        """Solve the rows whose warm start failed again from zero; keep those that converge (in
        ``pieces``, their labels ``zero-fallback``); return the level's other rows and how many were
        solved again."""
        labels, start_from, pieces = book
        failed = (~sol.converged).nonzero().squeeze(1).cpu()
        if not failed.numel():
            return sol, rows, 0
        retry = _guarded_solve(tr, problems.take(rows[failed].to(x.device)), stop, solver, None)
        better = retry.converged.cpu()
        if not bool(better.any()):
            return sol, rows, failed.numel()
        keep = torch.ones(rows.numel(), dtype=torch.bool)
        keep[failed[better]] = False
        pieces.append((retry[better.nonzero().squeeze(1).to(x.device)], rows[failed[better]]))
        for r in rows[failed[better]].tolist():
            labels[r], start_from[r] = "zero-fallback", -1
        x[rows[failed[better]].to(x.device)] = retry.coefficients[better.to(x.device)]
        return sol[keep.nonzero().squeeze(1).to(x.device)], rows[keep], failed.numel()


def nearest_neighbours(
    key: torch.Tensor, pool: torch.Tensor, m: int, eligible: torch.Tensor, exclude: torch.Tensor | None = None
) -> torch.Tensor:
    """Per row of ``key``, its ``m`` nearest eligible rows of ``pool`` (standardised per column by the
    pool's spread, constant columns dropped, as :func:`neighbour_tree`), nearest first.

    Args:
        key: ``(B, F)`` the problems (:func:`_problem_key` rows).
        pool: ``(P, F)`` the problems whose solutions may be lent.
        m: neighbours per row, ``>= 1``.
        eligible: ``(P,)`` bool, the pool rows that may be chosen (e.g. converged ones).
        exclude: ``(B,)`` int64, per row one pool row it may not choose (itself; ``-1``: none).

    Returns:
        ``(B, m)`` int64 pool rows, ``-1`` where fewer than ``m`` are eligible. Computed in blocks of
        1024 rows (a ``1024 x P`` distance matrix at a time).
    """
    m = _check_int("m", m, 1)
    X, Y = key.to("cpu", torch.float64), pool.to("cpu", torch.float64)
    B, P = X.shape[0], Y.shape[0]
    out = torch.full((B, m), -1, dtype=torch.long)
    if B == 0 or P == 0:
        return out
    spread = Y.std(dim=0) if P > 1 else torch.zeros(Y.shape[1], dtype=Y.dtype)
    keep = spread > 0
    if not bool(keep.any()):
        keep, spread = torch.ones_like(keep), torch.ones_like(spread)
    Zx, Zy = X[:, keep] / spread[keep], Y[:, keep] / spread[keep]
    eligible = eligible.to("cpu", torch.bool)
    take = min(m, P)
    for lo in range(0, B, 1024):  # blocks of rows: memory, not a per-element loop
        D = torch.cdist(Zx[lo : lo + 1024], Zy)
        D[:, ~eligible] = torch.inf
        if exclude is not None:
            own = exclude[lo : lo + 1024].to("cpu", torch.long)
            rows = (own >= 0).nonzero().squeeze(1)
            D[rows, own[rows]] = torch.inf
        d, j = torch.topk(D, take, dim=1, largest=False)
        out[lo : lo + 1024, :take] = torch.where(torch.isfinite(d), j, -1)
    return out


@dataclass(frozen=True)
class NeighbourExchange:
    """``first``, then rounds in which every problem is solved again from the solutions of its ``m``
    nearest converged neighbours in the batch (nearest in the problems' inputs, standardised, as
    :func:`neighbour_tree`), the lowest converged kept. A neighbour's minimum is a good start on a
    many-minima family: on the gymnast (``HangingChain(3)``, 256 dataset problems), the four nearest
    labels of a shard resolved 8 of 8 problems the label search had left ``UNRESOLVED`` (efforts 2.1-3.3)
    and found a lower minimum for 15 of 29 converged labels (by up to 34%; docs/families.md).

    Round ``r`` reads every problem's best at the start of the round (the rounds are Jacobi sweeps: the
    result does not depend on the order of the problems) and solves, in one batch, only the problems
    that have a neighbour whose solution is new since they were last tried (round 1: every problem
    with a converged neighbour), from those neighbours' coefficients. It stops after ``rounds`` rounds
    or when a round changed nothing (an improvement counts when the effort falls by more than
    ``improvement`` relative, or the problem had no converged solution). Never worse than ``first``.

    Attributes:
        first: the strategy whose solutions are exchanged (default :class:`SingleStart`).
        m: neighbours per problem, ``>= 1``.
        rounds: exchange rounds at most, ``>= 1``.
        improvement: the relative fall in effort that counts as a new solution, ``>= 0``.
        tolerance: how minima are told apart in the report.

    The report's ``steps`` list per round ``{"round", "problems", "starts", "improved", "resolved"}``
    (``resolved``: problems with no converged solution before the round that have one after it).
    """

    first: Any = dataclasses.field(default_factory=SingleStart)
    m: int = 4
    rounds: int = 2
    improvement: float = 1e-9
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)

    def __post_init__(self) -> None:
        _check_int("m", self.m, 1)
        _check_int("rounds", self.rounds, 1)
        _check_scale("improvement", self.improvement)

    def describe(self) -> dict[str, Any]:
        return {
            "kind": "neighbour_exchange",
            "first": self.first.describe(),
            "m": self.m,
            "rounds": self.rounds,
            "improvement": self.improvement,
        }

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`Strategy`; ``starts`` are passed to ``first``. Interrupted, no further round
        starts; the round running keeps what its stopped solve reached where that is lower."""
        _check_problems(transcription, problems)
        stop = _Stop(interrupt)
        clock = time.perf_counter()
        tr, B = transcription, problems.batch_size
        a = _guarded_search(self.first, tr, problems, starts, stop, solver, callback)
        best = a.solution
        minima = _Minima(B, self.tolerance)
        minima.add_result(a)
        counts = torch.tensor([[p.starts, p.converged] for p in a.report.problems], dtype=torch.long).reshape(B, 2)
        solves, n_starts, steps = a.report.solves, a.report.starts, []
        key = _problem_key(problems)
        self_rows = torch.arange(B)
        parent = torch.full((B,), -1, dtype=torch.long)  # per problem the neighbour whose start it kept
        n_given = 0 if starts is None else _as_starts(starts, B, tr.n_variables, tr.dtype, tr.device).shape[1]
        labels = start_labels(self.first, a, n_given)
        new = best.converged.cpu().clone()  # solutions not yet offered to their neighbours
        cut = torch.tensor([p.interrupted for p in a.report.problems], dtype=torch.bool)
        for r in range(self.rounds):
            if stop.is_set() or not bool(new.any()):
                break
            ok = best.converged.cpu()
            near = nearest_neighbours(key, key, self.m, ok, exclude=self_rows)
            offered = (near >= 0) & new[near.clamp(min=0)]
            owner, lender = offered.nonzero(as_tuple=True)
            if not owner.numel():
                break
            lender = near[owner, lender]
            sub = problems.take(owner.to(problems.start_position.device))
            x0 = best.coefficients[lender.to(best.coefficients.device)]
            flat = _guarded_solve(tr, sub, stop, solver, callback, initial=x0)
            solves, n_starts = solves + 1, n_starts + flat.batch_size
            minima.add(flat, owner)
            counts += torch.tensor(_counts(flat, owner, B), dtype=torch.long)
            both = Solution.cat([best, flat])
            chosen = _best_rows(both, torch.cat([self_rows, owner]), B).cpu()
            e0, e1 = best.effort.detach().cpu(), both.effort.detach().cpu()[chosen]
            # the incumbent stays unless the neighbour's start is lower by more than `improvement`
            improved = both.converged.cpu()[chosen] & (~ok | (e1 < e0 - self.improvement * e0.abs()))
            chosen = torch.where(improved, chosen, self_rows)
            after = both[chosen.to(both.status.device)]
            after_ok = after.converged.cpu()
            if stop.is_set():  # this round's solve was stopped: its problems' exchange is unfinished
                cut[owner] = True
            won = chosen >= B  # a neighbour's start gave the kept row
            parent = torch.where(won, lender[(chosen - B).clamp(min=0)], parent)
            best, new = after, improved
            steps.append(
                {
                    "round": r + 1,
                    "problems": int(torch.unique(owner).numel()),
                    "starts": int(owner.numel()),
                    "improved": int(improved.sum()),
                    "resolved": int((after_ok & ~ok).sum()),
                }
            )
            log.info(
                "neighbour exchange round %d: %d problems from %d neighbours' solutions, %d improved, %d resolved",
                r + 1,
                steps[-1]["problems"],
                steps[-1]["starts"],
                steps[-1]["improved"],
                steps[-1]["resolved"],
            )
        wall = time.perf_counter() - clock
        best.wall_time = wall
        rows = []
        for i in range(B):
            st = Status(int(best.status[i]))
            effort = float(best.effort[i]) if st == Status.CONVERGED else None
            j = int(parent[i])
            path = {"reached": True, "start": "exchange" if j >= 0 else labels[i], "parent": j}
            rows.append(ProblemSearch(st.name, effort, int(counts[i, 0]), int(counts[i, 1]), minima.minima(i), path))
        report = SearchReport(self.describe(), rows, solves, n_starts, wall, minima.tolerance, [a.report], steps)
        found = [minima.coefficients(i, tr.n_variables, best.coefficients) for i in range(B)]
        return _end(_mark_interrupted(SearchResult(best, report, found), cut), stop, throw)


def start_labels(strategy: Any, result: SearchResult, n_given: int = 0) -> list[str]:
    """Per problem, the start that produced the element ``strategy`` returned in ``result``: for a
    :class:`MultiStart`, ``"zero"``, ``"warm"`` (one of the ``n_given`` starts the caller gave) or
    ``"random:<j>"`` (``j = 1..k``); for a :class:`SingleStart`, ``"zero"`` or ``"warm"``; for a
    :class:`NeighbourContinuation`, its path's ``start``; for any other strategy its kind
    (``describe()["kind"]``).
    """
    B = len(result.report.problems)
    if isinstance(strategy, MultiStart) and result.origin is not None:
        zero = int(strategy.zero)
        return [
            "zero" if j < zero else "warm" if j < zero + n_given else f"random:{j - zero - n_given + 1}"
            for j in result.origin.tolist()
        ]
    if isinstance(strategy, SingleStart):
        return ["warm" if n_given else "zero"] * B
    if isinstance(strategy, (NeighbourContinuation, NeighbourExchange)):
        return [p.path["start"] for p in result.report.problems]
    return [strategy.describe()["kind"]] * B


def reseeded(strategy: Any, seed: int) -> Any:
    """``strategy`` with every ``seed`` field, its own and its composed strategies' (``first``,
    ``second``, ``root``), set to ``seed`` (a dataset seeds shard ``i`` with ``shard_seed(seed, i)``)."""
    if strategy is None or not dataclasses.is_dataclass(strategy):
        return strategy
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(strategy):
        value = getattr(strategy, f.name)
        if f.name == "seed":
            changes["seed"] = int(seed)
        elif f.name in ("first", "second", "root") and value is not None:
            changes[f.name] = reseeded(value, seed)
    return dataclasses.replace(strategy, **changes)
