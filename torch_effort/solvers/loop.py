"""The batched iteration loop shared by every method.

:class:`Solver` holds the options that do not depend on the method (tolerances, iteration limit,
stall and saddle tests) and a :class:`~torch_effort.solvers.state.Method`. Each iteration it gathers
the still-running elements, evaluates their derivatives once, decides convergence, lets the method
step the rest, and scatters the results back; a converged or failed element is frozen and cannot
affect the others. After the loop it checks the reduced Hessian (a saddle is ``NOT_A_MINIMUM``) and
scores the coefficients under a converged quadrature.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import torch

from torch_effort._batch import selects_all
from torch_effort._linalg import intra_op_threads, reduced_hessian_min_eigenvalue
from torch_effort.problem import ProblemBatch
from torch_effort.result import Solution, SolveInterrupted, Status
from torch_effort.solvers.augmented_lagrangian import AugmentedLagrangianSQP
from torch_effort.solvers.feasibility import Feasibility, FeasibilityCheck
from torch_effort.solvers.line_search import rounding_level
from torch_effort.solvers.state import BatchState, Limits, Method, Problem
from torch_effort.solvers.steps import jacobian_qr, least_squares_multipliers
from torch_effort.transcription import Transcription
from torch_effort.warm_start import WarmStarter, resolve_warm_start

__all__ = ["Solver", "IterationState", "Interrupt", "Progress", "solve"]


class Interrupt(Protocol):
    """What :meth:`Solver.solve` accepts as ``interrupt``: anything with ``is_set()``, e.g. a
    ``threading.Event`` that a signal handler or another thread sets."""

    def is_set(self) -> bool: ...


@dataclass
class IterationState(BatchState):
    """The loop's per-element state (all ``(B, ...)`` tensors)."""

    x: torch.Tensor  # (B, n) coefficients
    multipliers: torch.Tensor  # (B, m) the method's multipliers
    estimate: torch.Tensor  # (B, m) best multiplier estimate at the last evaluation (reported)
    status: torch.Tensor  # (B,) Status codes
    iterations: torch.Tensor  # (B,)
    failures: torch.Tensor  # (B,) consecutive rejected steps
    flat: torch.Tensor  # (B,) consecutive feasible iterations with no progress beyond rounding
    best_stationarity: torch.Tensor  # (B,)
    best_violation: torch.Tensor  # (B,)
    violation_flat: torch.Tensor  # (B,) iterations since the violation last fell by 10%
    tolerance: torch.Tensor  # (B,) the constraint tolerance at the last evaluation
    effort: torch.Tensor  # (B,)
    violation: torch.Tensor  # (B,)
    stationarity: torch.Tensor  # (B,)
    restarts: torch.Tensor  # (B,) restarts from a feasible point the feasibility check found
    # (B,) what the last feasibility check found (Feasibility codes; RUNNING: none ran), the violation
    # it reached and its stationarity ratio |J^T C| / (|J| |C|) there
    feasibility: torch.Tensor
    feasibility_violation: torch.Tensor
    feasibility_stationarity: torch.Tensor


@dataclass(frozen=True)
class Progress:
    """Where a solve stands after a pass of the loop: what :meth:`Solver.solve` passes to its ``callback``.

    Attributes:
        iteration: passes so far (1, 2, ...); in each pass every running element took one iteration.
        batch_size: ``B``, the elements of the solve.
        running: elements still running.
        converged: elements converged so far (``Status.CONVERGED``; the saddle and mass checks after
            the loop may still change a few).
        failed: elements that stopped without converging (``B - running - converged``).
        worst_violation: the largest ``max |C|`` among the running elements at their last evaluation
            (``nan`` when none is running).
        elapsed_s: seconds since the solve started.
        status: ``(B,)`` status codes (the loop's own tensor: read it, do not change it).
        effort: ``(B,)`` each element's effort at its last evaluation (the loop's own tensor, as
            ``status``; an element that stopped keeps the value it stopped at).
        violation: ``(B,)`` each element's ``max |C|`` there (the loop's own tensor).
    """

    iteration: int
    batch_size: int
    running: int
    converged: int
    failed: int
    worst_violation: float
    elapsed_s: float
    status: torch.Tensor
    effort: torch.Tensor | None = None
    violation: torch.Tensor | None = None

    @property
    def done(self) -> int:
        """Elements no longer running (``converged + failed``)."""
        return self.batch_size - self.running


def _progress(passes: int, it: IterationState, start: float) -> Progress:
    """The :class:`Progress` of ``it`` (one device-to-host copy of three numbers)."""
    running = it.status == Status.RUNNING
    worst = torch.where(running, it.violation, torch.full_like(it.violation, -math.inf)).amax()
    counts = torch.stack([running.sum().to(worst.dtype), (it.status == Status.CONVERGED).sum().to(worst.dtype), worst])
    n_running, n_converged, worst_value = counts.tolist()
    B = int(it.status.shape[0])
    return Progress(
        iteration=passes,
        batch_size=B,
        running=int(n_running),
        converged=int(n_converged),
        failed=B - int(n_running) - int(n_converged),
        worst_violation=worst_value if n_running else math.nan,
        elapsed_s=time.perf_counter() - start,
        status=it.status,
        effort=it.effort,
        violation=it.violation,
    )


def _callback_takes_progress(callback: Callable) -> bool:
    """Whether ``callback`` is called with one :class:`Progress` (``True``) or, as before, with
    ``(passes, status)`` (a callable that takes exactly two positional arguments).

    Raises:
        ValueError: ``callback`` is not callable, or takes neither one argument nor two.
    """
    if not callable(callback):
        raise ValueError(f"callback: expected a callable callback(progress), got {callback!r}")
    try:
        signature = inspect.signature(callback)
    except (TypeError, ValueError):  # a builtin without a signature: the current convention
        return True
    for args, new in (((None,), True), ((None, None), False)):
        try:
            signature.bind(*args)
        except TypeError:
            continue
        return new
    raise ValueError(
        f"callback: expected a callable callback(progress) (or the older callback(passes, status)), "
        f"got {callback!r} with signature {signature}"
    )


def default_method() -> Method:
    """The method :class:`Solver` uses unless told otherwise: :class:`AugmentedLagrangianSQP`
    (on the benchmark's lazy-monkey family from zero it converges most often; docs/benchmarks.md)."""
    return AugmentedLagrangianSQP()


@dataclass(frozen=True)
class Solver:
    """Batched solver of the transcribed least-effort problem: options; :meth:`solve` runs it.

    Convergence of an element: ``max |C| <= constraint_tolerance`` (raised to the rounding level of
    constraints with very large terms where the violation stops falling there, see
    :meth:`constraint_tolerance_for`) and
    ``|| grad (F + lambda . C) ||_inf <= stationarity_tolerance * max(1, |F|)``; near feasibility the
    least-squares multipliers are tried too, with the residual computed as the part of ``grad F``
    outside the range of ``J^T`` (accurate to rounding in float32 as in float64). Then the reduced
    Hessian is checked: an eigenvalue below ``-saddle_tolerance * max(1, max |diag H|)`` gives
    ``NOT_A_MINIMUM``. An element that is feasible but whose effort stays unchanged beyond rounding
    without its stationarity improving for ``stall_after`` iterations ends ``STALLED``, as does one
    whose steps are rejected ``stall_after`` times in a row.

    An element whose constraints are met only at a raised tolerance more than ``max_tolerance_raise``
    times the one asked ends ``IMPRECISE``, not ``CONVERGED`` (its figures carry no more precision than
    that level). With ``max_dense_residual`` set, a converged element whose ``max |A_p|`` on the dense
    grid between the nodes (:func:`torch_effort.verification.dense_residual_of`) exceeds it ends
    ``UNRESOLVED``. An element a method gives up on as infeasible goes to ``feasibility_check``
    (:class:`~torch_effort.solvers.feasibility.FeasibilityCheck`): it ends ``INFEASIBLE`` only where that
    feasibility solve stops at a local minimum of the violation above the tolerance; where it finds a
    feasible point the method is restarted from there (``feasibility_check.restarts`` times), and an
    element that is neither shown infeasible nor converges after that ends ``STAGNATED``.

    Args:
        method: the iteration rule (default :func:`~torch_effort.solvers.default_method`); see
            :data:`~torch_effort.solvers.METHODS`.
        constraint_tolerance: default 1e-10 (float64); see :meth:`for_dtype` for float32.
        stationarity_tolerance: default 1e-8, relative to ``max(1, |F|)``.
        max_iterations: iterations per element: an element whose count has reached it stops before the
            next pass; a feasibility check's iterations count too, and the check that runs last may take
            the count past the limit (seen: 252 at a limit of 200 on the monkey).
        max_multiplier: multipliers are clipped to this magnitude.
        stall_after: consecutive rejected steps before ``STALLED``.
        saddle_tolerance: see above.
        chunk_size: elements one iteration call handles; a larger batch takes each iteration in
            chunks of this many (every element still takes one step per pass; its result depends on
            the chunking only through rounding, where a batched kernel rounds differently at another
            batch size: chain, B = 512, 14986 against 14987 iterations in all). ``None``: 256 on the
            CPU, the whole batch on a GPU. Measured on toy 2 at B = 1024, two threads: peak memory
            833 MiB against 1414 MiB unchunked, 90 against 79 converged/s, the same 6214 iterations;
            chain at B = 512: 1632 against 1739 MiB, 5.6 against 5.7 converged/s.
        threads: torch's intra-op threads during a solve on the CPU (the caller's setting is restored
            afterwards); ``None`` leaves the current setting (``torch.get_num_threads()``). Default 1:
            a solve is thousands of small operators, which gain little from more threads and slow
            down many times when the cores are shared. Measured on this 2-core machine, 1 against 2
            threads, wall time: idle, hand-stand 2.00 / 1.86 s, toy 2 B = 256 4.13 / 3.25 s, monkey
            family B = 64 21.2 / 18.6 s; with one other busy process, 2.16 / 4.94 s, 4.53 / 8.56 s
            and 22.1 / 79.8 s. Raise it on a machine of your own with large batches.
        time_limit: seconds (from the start of :meth:`solve`) after which the elements still running
            stop with ``TIME_LIMIT``, as an interrupt request stops them (see :meth:`solve`);
            ``None``: no limit.
        max_tolerance_raise: the most the constraint tolerance may be raised to an element's rounding
            level (:meth:`constraint_tolerance_for`) for it to still count as ``CONVERGED``; beyond it
            the element ends ``IMPRECISE``. Default 100 (float32 families reach 10x: the monkey swing
            is held to 1e-4 against 1e-5; toy 2 at T = 1e-6 would be held to 7.6e-3 against 1e-10).
            ``math.inf``: any raise counts as converged.
        max_dense_residual: a converged element whose ``max |A_p|`` on 20 points per collocation
            interval exceeds this ends ``UNRESOLVED`` (``None``, the default: not checked). At
            Appendix A's default ``N_p`` a converged point can obey Newton at the nodes only: 12 of 15
            converged zero starts of the 3-link gymnast (``N_a = 10``, ``N_p = 100``, T in [20, 40])
            have 2.1 to 56 between them, where the lowest minima found have at most 0.04
            (docs/families.md); 1.0 separates the two on the monkey and the gymnast families. The
            check costs about 2 ms an element (the monkey, ``N_p = 120``, one core).
        feasibility_check: what an element a method gives up on as infeasible is checked with
            (:class:`~torch_effort.solvers.feasibility.FeasibilityCheck`).
    """

    method: Method = field(default_factory=default_method)
    constraint_tolerance: float = 1e-10
    stationarity_tolerance: float = 1e-8
    max_iterations: int = 1000
    max_multiplier: float = 1e12
    stall_after: int = 8
    saddle_tolerance: float = 1e-6
    chunk_size: int | None = None
    threads: int | None = 1
    time_limit: float | None = None
    max_tolerance_raise: float = 100.0
    feasibility_check: FeasibilityCheck = field(default_factory=FeasibilityCheck)
    max_dense_residual: float | None = None

    def __post_init__(self) -> None:
        for name in ("constraint_tolerance", "stationarity_tolerance", "max_multiplier"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Solver.{name}: expected a finite number > 0, got {value!r}")
        if not (isinstance(self.saddle_tolerance, (int, float)) and self.saddle_tolerance >= 0):
            raise ValueError(f"Solver.saddle_tolerance: expected a number >= 0, got {self.saddle_tolerance!r}")
        chunk = self.chunk_size
        if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
            raise ValueError(f"Solver.chunk_size: expected None or an integer >= 1, got {self.chunk_size!r}")
        if self.threads is not None and (
            isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1
        ):
            raise ValueError(f"Solver.threads: expected None or an integer >= 1, got {self.threads!r}")
        limit = self.time_limit
        if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float)) or not limit > 0):
            raise ValueError(f"Solver.time_limit: expected None or a number > 0 (seconds), got {limit!r}")
        raise_ = self.max_tolerance_raise
        if isinstance(raise_, bool) or not isinstance(raise_, (int, float)) or not raise_ >= 1:
            raise ValueError(f"Solver.max_tolerance_raise: expected a number >= 1 (or math.inf), got {raise_!r}")
        dense = self.max_dense_residual
        if dense is not None and (
            isinstance(dense, bool) or not isinstance(dense, (int, float)) or not (math.isfinite(dense) and dense > 0)
        ):
            raise ValueError(f"Solver.max_dense_residual: expected None or a finite number > 0, got {dense!r}")
        if not isinstance(self.feasibility_check, FeasibilityCheck):
            raise ValueError(
                f"Solver.feasibility_check: expected a te.solvers.FeasibilityCheck, got {self.feasibility_check!r}"
            )
        for name, low in (("max_iterations", 0), ("stall_after", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"Solver.{name}: expected an integer >= {low}, got {value!r}")
        for hook in ("start", "advance", "stationarity_multipliers", "reasons", "for_dtype"):
            if not callable(getattr(self.method, hook, None)):
                raise ValueError(
                    f"Solver.method: expected a method such as te.AugmentedLagrangianSQP() (one of te.METHODS), "
                    f"got {self.method!r}, which has no {hook}()"
                )

    @classmethod
    def for_dtype(cls, dtype: torch.dtype, **overrides) -> Solver:
        """Defaults for ``dtype``: float32 uses 1e-5 (constraints), 1e-4 (stationarity), saddle 1e-3,
        and the method's own float32 settings (:meth:`Method.for_dtype`)."""
        if dtype == torch.float32:
            base = cls(constraint_tolerance=1e-5, stationarity_tolerance=1e-4, saddle_tolerance=1e-3)
        else:
            base = cls()
        out = replace(base, **overrides)
        return replace(out, method=out.method.for_dtype(dtype))

    # ---- the loop ----------------------------------------------------------------------------
    def _start(self, finite: torch.Tensor, x0: torch.Tensor, lam0: torch.Tensor) -> IterationState:
        B = x0.shape[0]
        opts = {"dtype": x0.dtype, "device": x0.device}
        status = torch.full((B,), int(Status.RUNNING), dtype=torch.long, device=x0.device)
        status[~finite] = int(Status.NONFINITE_INPUT)
        nan = torch.full((B,), float("nan"), **opts)
        zeros = torch.zeros(B, dtype=torch.long, device=x0.device)
        return IterationState(
            x=x0.clone(),
            multipliers=lam0.clone(),
            estimate=lam0.clone(),
            status=status,
            iterations=zeros,
            failures=zeros.clone(),
            flat=zeros.clone(),
            best_stationarity=torch.full((B,), float("inf"), **opts),
            best_violation=torch.full((B,), float("inf"), **opts),
            violation_flat=zeros.clone(),
            tolerance=torch.full((B,), self.constraint_tolerance, **opts),
            effort=nan,
            violation=nan.clone(),
            stationarity=nan.clone(),
            restarts=zeros.clone(),
            feasibility=torch.full((B,), int(Feasibility.RUNNING), dtype=torch.long, device=x0.device),
            feasibility_violation=nan.clone(),
            feasibility_stationarity=nan.clone(),
        )

    def constraint_tolerance_for(self, d, x: torch.Tensor, it: IterationState) -> torch.Tensor:
        """``(B,)`` the violation at which each element counts as feasible.

        ``constraint_tolerance``, unless rounding forbids it: constraints whose terms are large (a very
        short or fast motion, heavy bodies) carry rounding of about ``eps max_i sum_k |J_ik x_k|``
        (measured: the smallest violation reached is 0.3 to 1.8 times that on toy 2, the monkey and
        the chain, in float32 and float64). An element whose violation is within 4 times that level
        and has not fallen by 10% for 3 iterations counts as feasible at that level.
        """
        tol = torch.full_like(d.effort, self.constraint_tolerance)
        if d.jacobian.shape[1]:
            terms = (d.jacobian * x[:, None, :]).abs().sum(dim=2).amax(dim=1)
            floor = 4 * torch.finfo(x.dtype).eps * terms
            stuck = (it.violation <= floor) & (it.violation_flat >= 3)
            tol = torch.where(stuck, torch.maximum(tol, floor), tol)
        return tol

    def iterate(self, problem: Problem, it: IterationState, state: BatchState, stop: Status | None = None) -> None:
        """One iteration for the elements of ``it`` and ``state`` (all running), updated in place.

        ``stop`` (``INTERRUPTED`` or ``TIME_LIMIT``): evaluate and test convergence, then give the
        elements still running that status instead of a step (their figures are those of their iterate).
        """
        d = problem.derivatives(it.x)
        C, F = d.constraints, d.effort
        lam = self.method.stationarity_multipliers(it.multipliers, state, C)
        stat = (d.effort_gradient + torch.einsum("bm,bmn->bn", lam, d.jacobian)).abs().amax(dim=1)
        viol = C.abs().amax(dim=1) if C.shape[1] else torch.zeros_like(F)
        previous_effort = it.effort
        it.effort, it.violation, it.stationarity, it.estimate = F, viol, stat, lam.clone()
        finite = torch.isfinite(F) & torch.isfinite(stat) & torch.isfinite(viol)
        it.status[~finite] = int(Status.NONFINITE)
        improved = viol < 0.9 * it.best_violation
        it.best_violation = torch.minimum(it.best_violation, viol)
        it.violation_flat = torch.where(improved, torch.zeros_like(it.violation_flat), it.violation_flat + 1)
        tol = self.constraint_tolerance_for(d, it.x, it)
        it.tolerance = tol
        target = self.stationarity_tolerance * torch.clamp(F.abs(), min=1.0)
        # Near feasibility, also judge stationarity with least-squares multipliers (their noise does
        # not grow with a penalty, unlike lambda + mu C, and their residual is computed to rounding).
        cand = ((viol <= tol) & (stat > target) & finite).nonzero().squeeze(1)
        if cand.numel() and C.shape[1]:
            # a method that takes null-space steps factorises J^T for every element it steps; factorise
            # them all here once, and it reuses the factors (jacobian_qr keeps them on d)
            qr = jacobian_qr(d) if getattr(self.method, "factorises_jacobian", False) else None
            if selects_all(cand, F.shape[0]):  # every element: no copies of J and its factors
                lam_ls, stat_ls = least_squares_multipliers(d.effort_gradient, d.jacobian, qr)
            else:
                qr = None if qr is None else tuple(t[cand] for t in qr)
                lam_ls, stat_ls = least_squares_multipliers(d.effort_gradient[cand], d.jacobian[cand], qr)
            better = stat_ls < stat[cand]
            it.stationarity[cand[better]] = stat_ls[better]
            it.estimate[cand[better]] = lam_ls[better]
        done = (viol <= tol) & (it.stationarity <= target) & finite
        # held to a tolerance far looser than asked (the rounding level of huge constraint terms): not CONVERGED
        loose = tol > self.max_tolerance_raise * self.constraint_tolerance
        it.status[done & ~loose] = int(Status.CONVERGED)
        it.status[done & loose] = int(Status.IMPRECISE)
        # elements at the limit were evaluated once more (final figures); they take no step
        it.status[(it.iterations >= self.max_iterations) & (it.status == Status.RUNNING)] = int(Status.MAX_ITERATIONS)
        # feasible, the effort unchanged beyond rounding and stationarity not improving: no progress
        # is possible at this precision (a badly scaled problem); stop after stall_after such steps
        unchanged = (F - previous_effort).abs() <= rounding_level(F, 100.0)
        improving = it.stationarity < 0.99 * it.best_stationarity
        it.best_stationarity = torch.minimum(it.best_stationarity, it.stationarity)
        it.flat = torch.where((viol <= tol) & unchanged & ~improving, it.flat + 1, torch.zeros_like(it.flat))
        it.status[(it.flat >= self.stall_after) & (it.status == Status.RUNNING)] = int(Status.STALLED)
        if stop is not None:
            it.status[it.status == Status.RUNNING] = int(stop)

        go = (it.status == Status.RUNNING).nonzero().squeeze(1)
        if go.numel() == 0:
            return
        # take() returns the object itself when every element steps (no copy of the node Hessians)
        step = self.method.advance(
            problem.take(go),
            it.x[go],
            it.multipliers[go],
            state.take(go),
            d.take(go),
            Limits(tol[go], target[go], self.max_multiplier),
        )
        state.put(go, step.state)
        it.status[go] = step.verdict
        moved = step.verdict == Status.RUNNING
        rows = go[moved]
        it.x[rows] = step.x[moved]
        it.multipliers[rows] = step.multipliers[moved]
        it.iterations[rows] += 1
        it.failures[rows] = torch.where(step.accepted[moved], 0, it.failures[rows] + 1)
        it.status[rows[it.failures[rows] >= self.stall_after]] = int(Status.STALLED)
        gave_up = go[step.verdict == Status.INFEASIBLE]
        if gave_up.numel():
            self._check_feasibility(problem, it, state, gave_up, tol[gave_up])

    def _check_feasibility(self, problem: Problem, it: IterationState, state: BatchState, rows, tol) -> None:
        """The method gave up on ``rows`` as infeasible: keep ``INFEASIBLE`` only where a feasibility solve
        stops at a local minimum of the violation; restart the method from a feasible point it finds (up to
        ``feasibility_check.restarts`` times); ``STAGNATED`` otherwise."""
        check = self.feasibility_check
        found = check.run(problem.take(rows), it.x[rows], tol)
        it.iterations[rows] += found.iterations
        it.feasibility[rows] = found.verdict
        it.feasibility_violation[rows] = found.violation
        it.feasibility_stationarity[rows] = found.stationarity
        feasible = found.verdict == Feasibility.FEASIBLE
        restart = feasible & (it.restarts[rows] < check.restarts)
        lost = (feasible & ~restart) | (found.verdict == Feasibility.UNDECIDED)
        it.status[rows[lost]] = int(Status.STAGNATED)
        if restart.any():
            again, x, lam = rows[restart], found.x[restart], found.multipliers[restart]
            it.x[again], it.multipliers[again], it.estimate[again] = x, lam, lam
            state.put(again, self.method.start(x, lam))
            it.status[again] = int(Status.RUNNING)
            it.restarts[again] += 1
            for name in ("failures", "flat", "violation_flat"):
                getattr(it, name)[again] = 0
            it.best_stationarity[again] = float("inf")
            it.best_violation[again] = float("inf")

    def solve(
        self,
        transcription: Transcription,
        problems: ProblemBatch,
        initial: torch.Tensor | None = None,
        multipliers: torch.Tensor | None = None,
        *,
        throw: bool = True,
        interrupt: Interrupt | None = None,
        callback: Callable[[Progress], object] | None = None,
        warm_start: WarmStarter | None = None,
    ) -> Solution:
        """Solve a batch of problems.

        Stopping early keeps the batch. Before each iteration (each chunk of one, see ``chunk_size``)
        the loop checks ``interrupt.is_set()`` and :attr:`time_limit`; once either holds, the elements
        still running are evaluated once more at their iterate (an element found converged then is
        ``CONVERGED``) and end ``INTERRUPTED`` or ``TIME_LIMIT`` with that iterate and its figures;
        converged and failed elements keep their status. Nothing global is installed: a command line
        that wants SIGINT/SIGTERM to stop a solve sets ``interrupt`` from its own signal handler (as
        ``python -m torch_effort`` does). A ``KeyboardInterrupt`` raised during an iteration (Ctrl-C in
        a script or a notebook without such a handler) discards that iteration, stops the running
        elements the same way and raises :class:`~torch_effort.SolveInterrupted`, a
        ``KeyboardInterrupt`` whose ``.solution`` is the partial :class:`~torch_effort.Solution`
        (whatever ``throw`` says: a script still stops; a second Ctrl-C while the partial solution is
        being finished stops at once, without it).

        Args:
            transcription: the finite problem (model, basis, quadrature, power, effort rate).
            problems: ``B`` problems for the transcription's model.
            initial: ``(B, n)`` starting coefficients (warm start); default all zero.
            multipliers: ``(B, m)`` starting multipliers; default zero, or the least-squares
                multipliers at ``initial`` when only ``initial`` is given.
            throw: raise :class:`~torch_effort.SolveError` (or ``ValueError`` for non-finite input)
                naming the elements that did not converge (interrupted ones included). With ``False``,
                read ``Solution.status``.
            interrupt: an object with ``is_set()``, e.g. a ``threading.Event``: set, it stops the solve
                at the next iteration (above).
            callback: called after each pass of the loop (every running element took one iteration)
                as ``callback(progress)`` with a :class:`Progress` (iteration, elements running and
                converged, worst violation among the running ones, elapsed time; building it costs
                one device-to-host copy a pass). A callable of two positional arguments is called as
                before, ``callback(passes, status)``: the passes so far (1, 2, ...) and the ``(B,)``
                status codes (read-only). It may set ``interrupt``; what it returns is ignored.
            warm_start: a :class:`~torch_effort.warm_start.WarmStarter`, called as
                ``warm_start(transcription, problems)`` (e.g. a surrogate): the elements it marks
                ``used`` start from its coefficients (and multipliers, else least-squares ones), the
                others exactly as a cold solve; ``Solution.warm_started`` says which. Not together
                with ``initial``/``multipliers``.

        Returns:
            :class:`~torch_effort.Solution`.

        Raises:
            ValueError: bad shapes of ``initial``/``multipliers``; non-finite input with ``throw=True``;
                ``interrupt`` without ``is_set()``, ``callback`` not callable (or taking neither one
                argument nor two); ``warm_start`` together with ``initial``/``multipliers``, or a warm
                start that does not fit the batch.
            SolveError: with ``throw=True`` when any element does not converge.
            SolveInterrupted: a ``KeyboardInterrupt`` during the iterations, carrying the solution.
        """
        if interrupt is not None and not callable(getattr(interrupt, "is_set", None)):
            raise ValueError(f"interrupt: expected an object with is_set() (e.g. a threading.Event), got {interrupt!r}")
        if callback is not None and not _callback_takes_progress(callback):
            old = callback

            def callback(progress: Progress) -> None:
                old(progress.iteration, progress.status)

        with intra_op_threads(self.threads if transcription.device.type == "cpu" else None):
            return self._solve(transcription, problems, initial, multipliers, throw, interrupt, callback, warm_start)

    def _stop_requested(self, interrupt, start: float) -> Status | None:
        if interrupt is not None and interrupt.is_set():
            return Status.INTERRUPTED
        if self.time_limit is not None and time.perf_counter() - start >= self.time_limit:
            return Status.TIME_LIMIT
        return None

    def _iterate_pass(self, problem: Problem, it: IterationState, state, chunk: int, stop) -> None:
        """Every running element takes one iteration, in chunks of at most ``chunk``; ``stop()``
        before each chunk gives ``None`` or the status that ends the running elements there."""
        B = it.x.shape[0]
        running = (it.status == Status.RUNNING).nonzero().squeeze(1)
        for rows in running.split(max(1, chunk)):
            status = stop()
            if rows.numel() == B:  # everyone, in one chunk: no gather and scatter
                self.iterate(problem, it, state, status)
                continue
            sub_it, sub_state = it.take(rows), state.take(rows)
            self.iterate(problem.take(rows), sub_it, sub_state, status)
            it.put(rows, sub_it)
            state.put(rows, sub_state)

    def _solve(
        self, transcription, problems, initial, multipliers, throw, interrupt=None, callback=None, warm_start=None
    ) -> Solution:
        tr = transcription
        start = time.perf_counter()
        B = problems.batch_size
        finite = problems.finite.to(tr.device)
        if throw and not bool(finite.all()):
            bad = (~finite).nonzero().squeeze(1).tolist()
            raise ValueError(
                f"problems: expected finite boundary values, times and parameters; elements {bad[:10]} are not "
                "(pass throw=False to give them the NONFINITE_INPUT status and solve the rest)"
            )
        opts = {"dtype": tr.dtype, "device": tr.device}
        warm, notes = None, None  # (B,) bool: the elements the warm start starts, and why not the others
        if warm_start is not None:
            if initial is not None or multipliers is not None:
                raise ValueError("warm_start: expected either warm_start or initial/multipliers, got both")
            initial, multipliers, warm, notes = resolve_warm_start(warm_start, tr, problems)
        x0 = self._check_start("initial", initial, (B, tr.n_variables), opts)
        lam0 = self._check_start("multipliers", multipliers, (B, tr.n_constraints), opts)
        data = tr.prepare(problems)
        problem = Problem(tr, data)
        if initial is not None and multipliers is None and tr.n_constraints:
            lam0 = self._estimate_multipliers(problem, finite if warm is None else finite & warm, x0, lam0)
        it = self._start(finite, x0, lam0)
        state = self.method.start(x0, lam0)
        chunk = self.chunk_size if self.chunk_size is not None else (256 if tr.device.type == "cpu" else B)
        passes = 0
        # a KeyboardInterrupt inside a pass leaves `it` and `state` half updated: keep the pass's
        # starting point to go back to (a few (B, n) copies, small beside one iteration)
        saved = (it.clone(), state.clone())
        try:
            while bool((it.status == Status.RUNNING).any()):
                self._iterate_pass(problem, it, state, chunk, lambda: self._stop_requested(interrupt, start))
                passes += 1
                if callback is not None:
                    callback(_progress(passes, it, start))
                saved = (it.clone(), state.clone())
        except KeyboardInterrupt as interrupted:
            it, state = saved
            # evaluate the running elements at the iterate they reached (no step), then finish
            self._iterate_pass(problem, it, state, chunk, lambda: Status.INTERRUPTED)
            solution = self._finish(problem, problems, it, state, start, False, (warm, notes))
            raise SolveInterrupted(
                f"interrupted: {int((solution.status == Status.INTERRUPTED).sum())} of {B} elements were still "
                "running (Status.INTERRUPTED); the partial solution is this exception's .solution",
                solution,
            ) from interrupted
        return self._finish(problem, problems, it, state, start, throw, (warm, notes))

    @staticmethod
    def _estimate_multipliers(problem: Problem, finite, x0, lam0) -> torch.Tensor:
        """Least-squares multipliers at a warm start given without multipliers."""
        ok = finite.nonzero().squeeze(1)
        if ok.numel() == 0:
            return lam0
        d = problem.take(ok).derivatives(x0[ok])
        lam, stat = least_squares_multipliers(d.effort_gradient, d.jacobian)
        good = torch.isfinite(stat) & torch.isfinite(lam).all(dim=1)
        lam0 = lam0.clone()
        lam0[ok[good]] = lam[good]
        return lam0

    @staticmethod
    def _check_start(name, value, shape, opts) -> torch.Tensor:
        if value is None:
            return torch.zeros(shape, **opts)
        t = torch.as_tensor(value, **opts)
        if tuple(t.shape) != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {tuple(t.shape)}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{name}: expected finite values")
        return t.clone()

    def reasons(self) -> dict[int, str]:
        """The loop's own failure reasons (a method's may add to them)."""
        return {
            int(Status.STALLED): f"no progress: {self.stall_after} consecutive steps were rejected by the line search, "
            f"or for {self.stall_after} iterations the iterate stayed feasible with the effort unchanged beyond "
            "rounding and the stationarity not improving (a badly scaled problem?)",
            int(Status.MAX_ITERATIONS): f"stopped at the iteration limit ({self.max_iterations}) before converging",
            int(Status.TIME_LIMIT): f"stopped at the solver's time limit ({self.time_limit} s) before converging; "
            "the iterate reached is kept",
        }

    def _feasibility_reasons(self, it: IterationState, reasons: dict[int, str]) -> dict[int, str]:
        """``INFEASIBLE`` and ``STAGNATED`` in words: the method's trigger, then what the feasibility check
        found, per element (the first five)."""
        check = self.feasibility_check
        trigger = reasons.get(int(Status.INFEASIBLE), "the method's own infeasibility test")
        out = {}
        lines = {Status.INFEASIBLE: [], Status.STAGNATED: []}
        for i in (it.feasibility != Feasibility.RUNNING).nonzero().squeeze(1).tolist():
            status = Status(int(it.status[i]))
            if status not in lines:
                continue
            found = Feasibility(int(it.feasibility[i]))
            v, r = float(it.feasibility_violation[i]), float(it.feasibility_stationarity[i])
            if found == Feasibility.INFEASIBLE:
                what = f"max |C| = {v:.3g}, |J^T C| = {r:.1e} |J| |C|"
            elif found == Feasibility.FEASIBLE:
                restarts = int(it.restarts[i])
                what = (
                    f"a feasible point (max |C| = {v:.1e}); restarted from it {restarts} time(s), the method gave up "
                    "again"
                )
            else:
                what = f"no local minimum of the violation within its iterations (max |C| = {v:.3g}, still falling)"
            lines[status].append(f"element {i}: {what}")
        for status, found_lines in lines.items():
            if not found_lines:
                continue
            shown = "; ".join(found_lines[:5]) + ("; ..." if len(found_lines) > 5 else "")
            if status == Status.INFEASIBLE:
                out[int(status)] = (
                    f"{trigger}; confirmed by {check.describe()}, which stopped at a local minimum of the violation "
                    f"above the tolerance ({shown})"
                )
            else:
                out[int(status)] = (
                    f"{Status.STAGNATED.message}. The method's test ({trigger}) fired, and {check.describe()} "
                    f"found {shown}"
                )
        return out

    def _imprecise_reason(self, it: IterationState) -> dict[int, str]:
        """``IMPRECISE`` in words, with each element's held tolerance (the first five)."""
        rows = (it.status == Status.IMPRECISE).nonzero().squeeze(1).tolist()
        if not rows:
            return {}
        asked = self.constraint_tolerance
        parts = [
            f"element {i}: violation {float(it.violation[i]):.2e} held to {float(it.tolerance[i]):.2e}, "
            f"{float(it.tolerance[i]) / asked:.2g} times the constraint tolerance {asked:g}"
            for i in rows[:5]
        ]
        listed = "; ".join(parts) + ("; ..." if len(rows) > 5 else "")
        return {
            int(Status.IMPRECISE): f"{Status.IMPRECISE.message}; more than max_tolerance_raise = "
            f"{self.max_tolerance_raise:g} times the tolerance asked ({listed}); rescale the problem, or pass "
            "Solver(max_tolerance_raise=math.inf) to accept such figures"
        }

    def _dense_check(self, tr: Transcription, problem: Problem, it: IterationState) -> dict[int, str]:
        """``max_dense_residual``: the converged elements above it become ``UNRESOLVED``; their reason."""
        if self.max_dense_residual is None:
            return {}
        converged = (it.status == Status.CONVERGED).nonzero().squeeze(1)
        if not converged.numel():
            return {}
        from torch_effort.verification import dense_residual_of  # verification imports the result types

        dense = dense_residual_of(tr, problem.data.take(converged), it.x[converged])
        above = ~(dense <= self.max_dense_residual)
        if not bool(above.any()):
            return {}
        it.status[converged[above]] = int(Status.UNRESOLVED)
        where = [f"element {i}: {float(v):.3g}" for i, v in zip(converged[above].tolist(), dense[above])]
        listed = "; ".join(where[:5]) + ("; ..." if len(where) > 5 else "")
        return {
            int(Status.UNRESOLVED): f"{Status.UNRESOLVED.message} (max_dense_residual = "
            f"{self.max_dense_residual:g}; {listed})"
        }

    def _finish(
        self, problem: Problem, problems, it: IterationState, state, start: float, throw: bool, warm=(None, None)
    ) -> Solution:
        warm, notes = warm
        tr = problem.transcription
        B = it.x.shape[0]
        eig = it.x.new_full((B,), float("nan"))
        conv_effort = it.x.new_full((B,), float("nan"))
        ok = (it.status != Status.NONFINITE_INPUT).nonzero().squeeze(1)
        if ok.numel():
            pk = problem.take(ok)
            d = pk.derivatives(it.x[ok])
            HL = pk.hessian(d, it.estimate[ok])
            eig[ok] = reduced_hessian_min_eigenvalue(HL, d.jacobian)
            conv_effort[ok] = tr.converged_effort(pk.data, it.x[ok])
            scale = torch.clamp(HL.diagonal(dim1=1, dim2=2).abs().amax(dim=1), min=1.0)
            saddle = (it.status[ok] == Status.CONVERGED) & (eig[ok] < -self.saddle_tolerance * scale)
            it.status[ok[saddle]] = int(Status.NOT_A_MINIMUM)
        # a converged element along whose motion the mass matrix is not positive definite is not physical
        mass_reason = {}
        converged = (it.status == Status.CONVERGED).nonzero().squeeze(1)
        if converged.numel():
            indefinite, lines = tr.mass_defects(problem.data.take(converged), it.x[converged])
            if lines:
                it.status[converged[indefinite]] = int(Status.INDEFINITE_MASS)
                where = [f"element {i}: {line}" for i, line in zip(converged[indefinite].tolist(), lines)]
                mass_reason[int(Status.INDEFINITE_MASS)] = (
                    f"{Status.INDEFINITE_MASS.message} ({'; '.join(where[:5])}{'; ...' if len(where) > 5 else ''})"
                )
        mass_reason.update(self._dense_check(tr, problem, it))
        penalty = getattr(state, "penalty", None)
        reasons = {**self.reasons(), **self.method.reasons(), **mass_reason}
        reasons.update(self._feasibility_reasons(it, reasons))
        reasons.update(self._imprecise_reason(it))
        sol = Solution(
            transcription=tr,
            problems=problems,
            coefficients=it.x,
            multipliers=it.estimate,
            effort=it.effort,
            effort_converged=conv_effort,
            constraint_violation=it.violation,
            stationarity=it.stationarity,
            iterations=it.iterations,
            status=it.status,
            penalty=penalty if penalty is not None else it.x.new_full((B,), float("nan")),
            reduced_hessian_min_eigenvalue=eig,
            wall_time=time.perf_counter() - start,
            data=problem.data,
            reasons=reasons,
            feasibility_tolerance=it.tolerance,
            warm_started=warm if warm is not None else torch.zeros(B, dtype=torch.bool, device=it.x.device),
            warm_start_notes=notes,
        )
        if throw:
            sol.error_if_failed()
        return sol


def solve(
    transcription: Transcription,
    problems: ProblemBatch,
    initial: torch.Tensor | None = None,
    multipliers: torch.Tensor | None = None,
    *,
    solver: Solver | None = None,
    throw: bool = True,
    threads: int | None = None,
    interrupt: Interrupt | None = None,
    callback: Callable[[Progress], object] | None = None,
    warm_start: WarmStarter | None = None,
) -> Solution:
    """Solve ``problems`` with ``solver`` (default: :meth:`Solver.for_dtype` of the transcription's
    dtype). ``threads``: the CPU threads of this solve; ``None`` takes the solver's
    :attr:`Solver.threads` (default 1; ``Solver(threads=None)`` keeps torch's own setting). See
    :meth:`Solver.solve` for the other arguments (``interrupt``, ``callback``, ``warm_start``, and what Ctrl-C
    does)."""
    solver = solver if solver is not None else Solver.for_dtype(transcription.dtype)
    if threads is not None:
        solver = replace(solver, threads=threads)
    return solver.solve(
        transcription,
        problems,
        initial,
        multipliers,
        throw=throw,
        interrupt=interrupt,
        callback=callback,
        warm_start=warm_start,
    )
