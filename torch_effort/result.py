"""The result of a batched solve: per-element numbers, statuses and trajectory evaluation."""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import torch

from torch_effort.problem import ProblemBatch

__all__ = ["Status", "Solution", "SolveError", "SolveInterrupted"]


class Status(enum.IntEnum):
    """Outcome of one batch element."""

    RUNNING = -1
    CONVERGED = 0
    MAX_ITERATIONS = 1
    NONFINITE_INPUT = 2
    NONFINITE = 3
    INFEASIBLE = 4
    STALLED = 5
    NOT_A_MINIMUM = 6
    INTERRUPTED = 7
    TIME_LIMIT = 8
    INDEFINITE_MASS = 9
    STAGNATED = 10
    IMPRECISE = 11
    UNRESOLVED = 12

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.RUNNING: "still running (internal)",
    Status.CONVERGED: "converged: constraints and stationarity within tolerance, reduced Hessian not negative",
    Status.MAX_ITERATIONS: "stopped at the iteration limit before converging",
    Status.NONFINITE_INPUT: "non-finite boundary values, times or parameters; not solved",
    Status.NONFINITE: "effort, constraints or derivatives became non-finite during the solve",
    Status.INFEASIBLE: (
        "no feasible point nearby: a feasibility solve from the last iterate stopped at a local minimum of the "
        "constraint violation above the tolerance (see Solution.reason); the problem may have no solution"
    ),
    Status.STALLED: "the line search made no progress (stalled) before converging",
    Status.NOT_A_MINIMUM: "stationary and feasible, but the reduced Hessian has a negative eigenvalue (a saddle)",
    Status.INTERRUPTED: "stopped by an interrupt (SIGINT or SIGTERM) before converging; the iterate reached is kept",
    Status.TIME_LIMIT: "stopped at the solver's time limit before converging; the iterate reached is kept",
    Status.INDEFINITE_MASS: (
        "the model's mass matrix (the kinetic energy's velocity Hessian) is not positive definite along this "
        "element's motion: the model is not physical there"
    ),
    Status.STAGNATED: (
        "the method stopped making progress towards feasibility, but nothing shows the problem to be infeasible "
        "(a feasibility solve from its iterate found a feasible point, or no local minimum of the violation): the "
        "method lost its way; try another start or method"
    ),
    Status.IMPRECISE: (
        "feasible and stationary only at the rounding level of its constraint terms, far above the constraint "
        "tolerance asked (Solver.max_tolerance_raise): its figures carry no more precision than that; the problem "
        "is badly scaled (a very short duration, huge positions or parameters)"
    ),
    Status.UNRESOLVED: (
        "feasible and stationary at the collocation nodes, but max |A_p| between them exceeds the solver's "
        "max_dense_residual: a point of the transcription that obeys Newton only at the nodes, not a motion; try "
        "another start or more passive modes (N_p)"
    ),
}


def _join_data(values, pieces):
    if any(v is None for v in values):
        return None
    return type(values[0]).cat(values)


def _join_notes(values, pieces):
    if all(v is None for v in values):
        return None
    return [note for v, p in zip(values, pieces) for note in (v if v is not None else [""] * p.batch_size)]


# how Solution.cat joins each field that is not a batched tensor
_JOIN = {
    "transcription": lambda values, pieces: values[0],
    "problems": lambda values, pieces: ProblemBatch.cat(values),
    "wall_time": lambda values, pieces: sum(values),
    "data": _join_data,
    "reasons": lambda values, pieces: {k: v for r in values for k, v in r.items()},
    "warm_start_notes": _join_notes,
}


def number_cell(x: float, width: int, decimals: int) -> str:
    """``x`` in ``width`` characters: fixed point with ``decimals`` where that fits and keeps
    significant digits, else ``.{decimals}g`` (scientific for huge and tiny numbers)."""
    fixed = f"{x:>{width}.{decimals}f}"
    if len(fixed) <= width and (x == 0 or not math.isfinite(x) or abs(x) >= 1e-3):
        return fixed
    return f"{x:>{width}.{decimals}g}"


def status_counts(statuses) -> str:
    """``"CONVERGED 62, INFEASIBLE 2"``: how many elements have each status (status names or codes),
    in the order of :class:`Status`."""
    found = [Status[s] if isinstance(s, str) else Status(int(s)) for s in statuses]
    return ", ".join(f"{st.name} {found.count(st)}" for st in Status if st in found)


class SolveError(RuntimeError):
    """Raised by ``throw=True`` when some elements did not converge; carries the solution."""

    def __init__(self, message: str, solution: Solution) -> None:
        super().__init__(message)
        self.solution = solution


class SolveInterrupted(KeyboardInterrupt):
    """A ``KeyboardInterrupt`` (Ctrl-C) during a solve: the elements still running were stopped with
    ``Status.INTERRUPTED``; ``.solution`` is the partial solution (converged elements included).

    A ``KeyboardInterrupt`` so that ``except Exception`` does not swallow it and a script still stops::

        try:
            solution = te.solve(tr, problems)
        except te.SolveInterrupted as e:
            solution = e.solution
    """

    def __init__(self, message: str, solution: Solution) -> None:
        super().__init__(message)
        self.solution = solution


@dataclass
class Solution:
    """Per-element result of :func:`torch_effort.solve` (all tensors batched on dim 0).

    Attributes:
        coefficients: ``(B, n)`` basis coefficients (layout in :mod:`torch_effort.transcription`).
        multipliers: ``(B, m)`` Lagrange multipliers of the constraints.
        effort: ``(B,)`` effort under the quadrature the solve used.
        effort_converged: ``(B,)`` effort of the same coefficients under a converged Gauss-Legendre rule.
        constraint_violation: ``(B,)`` ``max |C|`` (at the collocation nodes: ``max |A_p(t_i)|``).
        stationarity: ``(B,)`` ``|| grad_x (F + lambda . C) ||_inf``.
        iterations: ``(B,)`` Newton iterations, with those of any feasibility check the solver ran (so a
            count can exceed ``Solver.max_iterations`` by the last check's own iterations).
        status: ``(B,)`` integer :class:`Status` codes.
        penalty: ``(B,)`` final augmented-Lagrangian penalty.
        reduced_hessian_min_eigenvalue: ``(B,)`` smallest eigenvalue of the Hessian of the Lagrangian
            on the constraints' null space (negative: a saddle, not a minimum).
        wall_time: seconds for the whole batch.
        data: the transcription's prepared per-element data the solve used
            (:class:`~torch_effort.transcription.ProblemData`; ``None`` for a solution built by hand,
            :meth:`problem_data` then prepares it); indexing keeps it row for row.
        reasons: status code -> what triggered it under the method that solved (overrides
            :attr:`Status.message` in :meth:`failure_message` and :meth:`reason`).
        feasibility_tolerance: ``(B,)`` the violation each element was held to: the solver's
            ``constraint_tolerance``, or the rounding level of its constraints where that is larger
            and the violation stopped falling there (:meth:`Solver.constraint_tolerance_for`).
        warm_started: ``(B,)`` bool, the elements that started from a warm start's proposal
            (``te.solve(..., warm_start=...)``); false for those that started cold (``None`` for a
            solution built by hand).
        warm_start_notes: ``B`` strings from the warm start: ``""`` where it was used, else why the
            element started cold (e.g. an input outside a surrogate's training range); ``None`` when
            the solve had no warm start.
    """

    transcription: Any
    problems: ProblemBatch
    coefficients: torch.Tensor
    multipliers: torch.Tensor
    effort: torch.Tensor
    effort_converged: torch.Tensor
    constraint_violation: torch.Tensor
    stationarity: torch.Tensor
    iterations: torch.Tensor
    status: torch.Tensor
    penalty: torch.Tensor
    reduced_hessian_min_eigenvalue: torch.Tensor
    wall_time: float = 0.0
    data: Any = field(default=None, repr=False)
    reasons: dict[int, str] = field(default_factory=dict, repr=False)
    feasibility_tolerance: torch.Tensor | None = None
    warm_started: torch.Tensor | None = None
    warm_start_notes: list[str] | None = field(default=None, repr=False)

    # ---- status ------------------------------------------------------------------------------
    @property
    def batch_size(self) -> int:
        return self.coefficients.shape[0]

    @property
    def converged(self) -> torch.Tensor:
        """``(B,)`` bool mask of converged elements."""
        return self.status == Status.CONVERGED

    def statuses(self) -> list[Status]:
        return [Status(int(s)) for s in self.status.tolist()]

    def reason(self, status: Status | int) -> str:
        """Why an element ends with ``status``, in the words of the method that solved it."""
        return self.reasons.get(int(status), Status(int(status)).message)

    def failure_message(self, limit: int = 10) -> str | None:
        """A readable list of failed elements, or None if all converged."""
        bad = (~self.converged).nonzero().squeeze(1).tolist()
        if not bad:
            return None
        lines = [f"{len(bad)} of {self.batch_size} problems did not converge:"]
        for i in bad[:limit]:
            st = Status(int(self.status[i]))
            lines.append(
                f"  element {i}: {st.name} ({self.reason(st)}); violation={float(self.constraint_violation[i]):.3e}, "
                f"stationarity={float(self.stationarity[i]):.3e}, iterations={int(self.iterations[i])}"
            )
        if len(bad) > limit:
            lines.append(f"  ... and {len(bad) - limit} more")
        return "\n".join(lines)

    def error_if_failed(self) -> Solution:
        """Raise :class:`SolveError` naming the failed elements; return self otherwise."""
        msg = self.failure_message()
        if msg is not None:
            raise SolveError(msg + "\n(pass throw=False to inspect per-element statuses)", self)
        return self

    # ---- trajectories ------------------------------------------------------------------------
    def evaluate(self, times: torch.Tensor) -> dict[str, torch.Tensor]:
        """Positions, velocities, accelerations, generalized forces and power at physical times.

        Args:
            times: ``(N,)`` times shared by all elements, or ``(B, N)`` per element, each within its
                ``[t0, t1]``.

        Returns:
            dict: ``position``, ``velocity``, ``acceleration``, ``force`` of shape ``(B, N, D)``;
            ``power`` ``(B, N)`` (the transcription's power expression). Under the Chebyshev basis
            (:class:`~torch_effort.basis.Chebyshev`) ``acceleration``, ``force`` and ``power`` are NaN at
            ``t0`` and ``t1`` themselves: a least-effort motion from or to rest has an unbounded
            acceleration there (``v ~ sqrt(t - t0)``); positions and velocities are exact.
            :meth:`grid_times` avoids the ends.

        Raises:
            ValueError: times of another shape, or outside an element's interval.
        """
        tr = self.transcription
        t = torch.as_tensor(times, dtype=tr.dtype, device=tr.device)
        B = self.batch_size
        t0, T = self.problems.t0.to(t), self.problems.duration.to(t)
        if t.ndim == 1:
            t = t.expand(B, -1)
        if t.ndim != 2 or t.shape[0] != B:
            raise ValueError(f"times: expected shape (N,) or ({B}, N), got {tuple(t.shape)}")
        s = (t - t0[:, None]) / T[:, None]
        if s.shape[1] and (s.amin() < -1e-12 or s.amax() > 1 + 1e-12):
            raise ValueError("times: expected every time within its element's [t0, t1]")
        shared = B > 0 and bool((s == s[:1]).all())  # one set of basis matrices serves every row
        return tr.evaluate(self.problem_data(), self.coefficients, s[0] if shared else s)

    def problem_data(self) -> Any:
        """The transcription's per-element data for :attr:`problems`: :attr:`data` as the solve
        prepared it, or prepared now (``transcription.prepare``) for a solution built without it.

        Raises:
            ValueError: if :attr:`data` does not have one row per element.
        """
        if self.data is None:
            return self.transcription.prepare(self.problems)
        if self.data.batch_size != self.batch_size:
            raise ValueError(f"data: expected {self.batch_size} rows, one per element, got {self.data.batch_size}")
        return self.data

    def uniform_times(self, n: int) -> torch.Tensor:
        """``(B, n)`` equally spaced physical times over each element's interval."""
        u = torch.linspace(0, 1, n, dtype=self.problems.t0.dtype, device=self.problems.t0.device)
        return self.problems.t0[:, None] + u[None, :] * self.problems.duration[:, None]

    def grid_times(self, n: int) -> torch.Tensor:
        """``(B, n)`` physical times even in the basis's grid variable
        (:meth:`Basis.dense_grid <torch_effort.basis.Basis.dense_grid>`): :meth:`uniform_times` for
        Appendix A; for the Chebyshev basis times denser near the ends, where the motion changes
        fastest, and inside them (every quantity finite)."""
        s = self.transcription.basis.dense_grid(n - 1, dtype=self.problems.t0.dtype, device=self.problems.t0.device)
        return self.problems.t0[:, None] + s[None, :] * self.problems.duration[:, None]

    # ---- reporting ---------------------------------------------------------------------------
    def summary_rows(self) -> list[dict[str, Any]]:
        """One dict per element: status, effort, converged effort, violation, the violation it was held to
        (``feasibility_tolerance``, ``nan`` for a solution built without it), stationarity, iterations."""
        per = self.wall_time / max(1, self.batch_size)
        held = self.feasibility_tolerance
        rows = []
        for i in range(self.batch_size):
            rows.append(
                {
                    "element": i,
                    "status": Status(int(self.status[i])).name,
                    "effort": float(self.effort[i]),
                    "effort_converged": float(self.effort_converged[i]),
                    "violation": float(self.constraint_violation[i]),
                    "feasibility_tolerance": float(held[i]) if held is not None else math.nan,
                    "stationarity": float(self.stationarity[i]),
                    "iterations": int(self.iterations[i]),
                    "min_reduced_eig": float(self.reduced_hessian_min_eigenvalue[i]),
                    "time_share_s": per,
                }
            )
        return rows

    def format_table(self, limit: int | None = 50, *, time_column: bool = False, more: str = "") -> str:
        """A plain-text table of :meth:`summary_rows`: the first ``limit`` rows (``None`` or 0: all),
        then the status counts and the batch's wall time.

        Efforts that fixed point cannot show in their column (huge, or tiny) are written ``.9g``, so
        the columns stay aligned. ``time_column`` adds ``time/B(s)``, the batch's wall time divided
        by ``B`` (a batched solve has no per-element clock; a footnote says so). ``more`` is appended
        to the "... N more rows" line (e.g. where the other rows are).
        """
        rows = self.summary_rows()
        head = (
            f"{'#':>5} {'status':<15} {'effort':>15} {'effort(conv)':>15} {'violation':>10} "
            f"{'stationar.':>10} {'iter':>5}" + (f" {'time/B(s)':>9}" if time_column else "")
        )
        lines = [head, "-" * len(head)]
        for r in rows[:limit] if limit else rows:
            lines.append(
                f"{r['element']:>5} {r['status']:<15} {number_cell(r['effort'], 15, 9)} "
                f"{number_cell(r['effort_converged'], 15, 9)} {r['violation']:>10.2e} {r['stationarity']:>10.2e} "
                f"{r['iterations']:>5}" + (f" {r['time_share_s']:>9.3f}" if time_column else "")
            )
        if limit and len(rows) > limit:
            lines.append(f"... {len(rows) - limit} more rows{more}")
        if time_column:
            lines.append("time/B(s): the batch's wall time divided by B (the batch is solved at once)")
        n_ok = int(self.converged.sum())
        lines.append(f"converged {n_ok}/{self.batch_size}: {status_counts(self.status.tolist())}")
        lines.append(f"wall time {self.wall_time:.2f} s for the batch")
        return "\n".join(lines)

    @classmethod
    def cat(cls, pieces: Sequence[Solution], order: Sequence[torch.Tensor] | None = None) -> Solution:
        """The rows of ``pieces`` (solutions of one transcription) as one :class:`Solution`.

        Every dataclass field is joined by its rule, so that none is dropped: batched tensors are
        concatenated (an optional one, ``feasibility_tolerance`` or ``warm_started``, only when every
        piece has it, else ``None``), ``problems`` by :meth:`ProblemBatch.cat`, ``data`` by
        :meth:`ProblemData.cat <torch_effort.transcription.ProblemData.cat>` (``None`` unless every
        piece has it), ``warm_start_notes`` joined with ``""`` for the rows of pieces without notes,
        ``reasons`` merged, ``wall_time`` summed. A field of another kind without a rule is an error
        (a new field must say how it joins).

        Args:
            pieces: the solutions, at least one.
            order: ``None`` (the rows of the pieces one after another), or one 1-D index tensor per
                piece: the rows of the result that piece ``i``'s rows become (together a permutation
                of ``0 .. N-1``), e.g. the problems each piece solved.

        Returns:
            The joined solution (``N`` rows, the pieces' rows in total).

        Raises:
            ValueError: no pieces, pieces of different transcriptions, an ``order`` that is not one
                index per row forming a permutation.
            TypeError: a field with no rule to join it.
        """
        pieces = list(pieces)
        if not pieces:
            raise ValueError("pieces: expected at least one Solution, got none")
        first = pieces[0]
        for i, p in enumerate(pieces[1:], 1):
            if (
                p.transcription is not first.transcription
                and p.transcription.describe() != first.transcription.describe()
            ):
                raise ValueError(f"pieces[{i}]: a solution of another transcription than pieces[0]'s")
        joined = {}
        for f in fields(cls):
            values = [getattr(p, f.name) for p in pieces]
            rule = _JOIN.get(f.name)
            if rule is not None:
                joined[f.name] = rule(values, pieces)
            elif all(isinstance(v, torch.Tensor) for v in values):
                joined[f.name] = torch.cat(values)
            elif all(v is None or isinstance(v, torch.Tensor) for v in values):
                joined[f.name] = None  # an optional batched tensor some piece lacks
            else:
                kinds = sorted({type(v).__name__ for v in values})
                raise TypeError(f"Solution.cat: no rule to join field {f.name!r} of type {kinds}")
        out = cls(**joined)
        if order is None:
            return out
        positions = torch.cat([torch.as_tensor(o, dtype=torch.long).reshape(-1).cpu() for o in order])
        if len(order) != len(pieces) or positions.numel() != out.batch_size:
            raise ValueError(f"order: expected one index per row of each of the {len(pieces)} pieces")
        if not torch.equal(torch.sort(positions).values, torch.arange(out.batch_size)):
            raise ValueError(f"order: expected a permutation of 0..{out.batch_size - 1}, got {positions.tolist()[:20]}")
        wall = out.wall_time
        out = out[torch.argsort(positions)]
        out.wall_time = wall
        return out

    def __getitem__(self, index) -> Solution:
        """The sub-batch ``index`` (int, slice or index tensor)."""
        if isinstance(index, int):
            index = [index]
        idx = torch.arange(self.batch_size)[index]
        idx = idx.reshape(-1).to(self.coefficients.device)
        return Solution(
            self.transcription,
            self.problems.take(idx),
            self.coefficients[idx],
            self.multipliers[idx],
            self.effort[idx],
            self.effort_converged[idx],
            self.constraint_violation[idx],
            self.stationarity[idx],
            self.iterations[idx],
            self.status[idx],
            self.penalty[idx],
            self.reduced_hessian_min_eigenvalue[idx],
            self.wall_time,
            self.data.take(idx) if self.data is not None else None,
            self.reasons,
            self.feasibility_tolerance[idx] if self.feasibility_tolerance is not None else None,
            self.warm_started[idx] if self.warm_started is not None else None,
            [self.warm_start_notes[i] for i in idx.tolist()] if self.warm_start_notes is not None else None,
        )
