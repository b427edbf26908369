"""The evidence behind ``INFEASIBLE``: a feasibility solve from the iterate a method gave up on.

A method's own infeasibility test (the violation has not improved for so many iterations, or its
penalty hit a cap) says that *the method* makes no progress towards feasibility, not that no feasible
point exists: on the monkey hand-stand with the paper's Simpson-24 rule the default method wanders for
hundreds of iterations at a violation of about 1e-2 with its penalty fixed, and whether it finds its way
back before its test fires depends on the last bits the CPU's kernels round (measured: converged in 168
iterations with MKL's reproducible kernels, ``INFEASIBLE`` after 319 with those it picks on an AMD EPYC),
although the same constraints are met with the default rule.

So the loop (:class:`~torch_effort.solvers.Solver`) hands such an element to :class:`FeasibilityCheck`:
a Levenberg-Marquardt solve of ``min |C(x)|^2 / 2`` alone (no effort to trade against), batched over
the elements it is given. It ends each element in one of three ways:

* **feasible**: ``max |C|`` fell to the element's constraint tolerance. The problem is not infeasible;
  the loop restarts the method once from that point (with least-squares multipliers), and an element
  that gives up again ends ``STAGNATED``;
* **infeasible**: the violation stopped falling (less than ``decrease`` relative over ``window``
  iterations, or no step reduced it) at a point where it is stationary, ``|J^T C| <= stationarity
  |J| |C|`` (``|J|`` the largest singular value): a local minimum of the violation above the tolerance,
  the evidence ``INFEASIBLE`` then rests on;
* **undecided**: neither within ``max_iterations``; the element ends ``STAGNATED`` (the method lost its
  way, and nothing shows the problem to be infeasible).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import torch

from torch_effort._linalg import lapack_threads
from torch_effort.solvers.state import Problem
from torch_effort.solvers.steps import least_squares_multipliers

__all__ = ["Feasibility", "FeasibilityCheck", "FeasibilitySolve"]


class Feasibility(enum.IntEnum):
    """How :meth:`FeasibilityCheck.run` ended for one element."""

    RUNNING = -1
    FEASIBLE = 0
    INFEASIBLE = 1
    UNDECIDED = 2


@dataclass
class FeasibilitySolve:
    """Per-element result of :meth:`FeasibilityCheck.run` (all ``(E, ...)`` tensors).

    Attributes:
        x: ``(E, n)`` the last point (feasible where ``verdict`` is ``FEASIBLE``).
        multipliers: ``(E, m)`` least-squares multipliers at ``x`` (zero where not feasible).
        verdict: ``(E,)`` :class:`Feasibility` codes.
        violation: ``(E,)`` ``max |C|`` at ``x``.
        stationarity: ``(E,)`` ``|J^T C|_2 / (|J|_2 |C|_2)`` at ``x`` (0: a stationary point of the violation).
        iterations: ``(E,)`` Levenberg-Marquardt iterations (evaluations of the derivatives) spent.
    """

    x: torch.Tensor
    multipliers: torch.Tensor
    verdict: torch.Tensor
    violation: torch.Tensor
    stationarity: torch.Tensor
    iterations: torch.Tensor


@dataclass(frozen=True)
class FeasibilityCheck:
    """A feasibility solve (Levenberg-Marquardt on ``|C|^2 / 2``) for the elements a method gives up on.

    Args:
        max_iterations: iterations per element before it is ``UNDECIDED``.
        stationarity: ``|J^T C|_2 <= stationarity |J|_2 |C|_2`` makes a point where the violation stopped
            falling a stationary point of it. With ``J`` of full row rank the ratio is at least
            ``sigma_min / sigma_max`` of ``J`` (about 3e-5 for the monkey hand-stand), so only a ratio far
            below that shows ``C`` in the (near) null space of ``J^T``. Measured: the impossible T = 3
            hand-stand reaches 5e-7 by its 40th iteration and 2e-11 later; a feasible Simpson-24
            hand-stand (T = 60.78) from a bad iterate crawls along a valley at max |C| = 1.6 with the
            ratio at 9e-5 after 180 iterations (not evidence: it ends ``UNDECIDED``).
        window, decrease: the violation has stopped falling when ``|C|^2`` fell by less than ``decrease``
            (relative) over the last ``window`` iterations.
        restarts: how many times the loop restarts the method from a feasible point found here before an
            element that gives up again ends ``STAGNATED``.
        max_tries: damping increases per iteration before a step counts as impossible (no descent: the
            violation is stationary to rounding).

    Raises:
        ValueError: an option out of range.
    """

    max_iterations: int = 100
    stationarity: float = 1e-6
    window: int = 10
    decrease: float = 1e-3
    restarts: int = 1
    max_tries: int = 12

    def __post_init__(self) -> None:
        for name, low in (("max_iterations", 1), ("window", 1), ("restarts", 0), ("max_tries", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"FeasibilityCheck.{name}: expected an integer >= {low}, got {value!r}")
        for name in ("stationarity", "decrease"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1:
                raise ValueError(f"FeasibilityCheck.{name}: expected a number in (0, 1), got {value!r}")

    def describe(self) -> str:
        """The rule, in words, for failure messages."""
        return (
            f"a feasibility solve (Levenberg-Marquardt on |C|^2, at most {self.max_iterations} iterations) from the "
            "iterate the method gave up on"
        )

    def run(self, problem: Problem, x: torch.Tensor, tolerance: torch.Tensor) -> FeasibilitySolve:
        """Solve ``min |C|^2 / 2`` from ``x`` for every element of ``problem`` at once.

        Args:
            problem: the elements (``E`` rows).
            x: ``(E, n)`` their iterates.
            tolerance: ``(E,)`` the violation ``max |C|`` at which each counts as feasible.

        Returns:
            :class:`FeasibilitySolve`.
        """
        E, n = x.shape
        m = problem.transcription.n_constraints
        x = x.clone()
        opts = {"dtype": x.dtype, "device": x.device}
        verdict = torch.full((E,), int(Feasibility.RUNNING), dtype=torch.long, device=x.device)
        violation = torch.full((E,), math.nan, **opts)
        ratio = torch.full((E,), math.nan, **opts)
        multipliers = torch.zeros(E, m, **opts)
        iterations = torch.zeros(E, dtype=torch.long, device=x.device)
        damping = torch.full((E,), 1e-3, **opts)
        # |C|^2 / 2 over the last `window` iterations (a ring; +inf until filled)
        history = torch.full((E, self.window), math.inf, **opts)
        stuck = torch.zeros(E, dtype=torch.bool, device=x.device)  # the last iteration found no descent
        if m == 0:
            verdict[:] = int(Feasibility.FEASIBLE)
            return FeasibilitySolve(x, multipliers, verdict, torch.zeros(E, **opts), torch.zeros(E, **opts), iterations)
        for k in range(self.max_iterations + 1):
            rows = (verdict == Feasibility.RUNNING).nonzero().squeeze(1)
            if rows.numel() == 0:
                break
            sub = problem.take(rows)
            d = sub.derivatives(x[rows])
            C, J = d.constraints, d.jacobian
            iterations[rows] += 1
            viol = C.abs().amax(dim=1)
            squares = 0.5 * (C * C).sum(dim=1)
            norm_c = C.norm(dim=1)
            with lapack_threads():
                largest = torch.linalg.matrix_norm(J, ord=2)
            grad = torch.einsum("bm,bmn->bn", C, J)  # gradient of |C|^2 / 2
            r_ = grad.norm(dim=1) / (largest * norm_c).clamp(min=torch.finfo(x.dtype).tiny)
            violation[rows], ratio[rows] = viol, r_
            finite = torch.isfinite(squares) & torch.isfinite(grad).all(dim=1)
            feasible = finite & (viol <= tolerance[rows])
            if feasible.any():
                good = rows[feasible]
                lam, _ = least_squares_multipliers(d.effort_gradient[feasible], J[feasible])
                multipliers[good] = torch.nan_to_num(lam, nan=0.0, posinf=0.0, neginf=0.0)
                verdict[good] = int(Feasibility.FEASIBLE)
            slot = k % self.window
            before = history[rows, slot]  # |C|^2 / 2 `window` iterations ago
            history[rows, slot] = squares
            flat = squares > (1 - self.decrease) * before
            stationary = r_ <= self.stationarity
            infeasible = finite & ~feasible & stationary & (flat | stuck[rows])
            verdict[rows[infeasible]] = int(Feasibility.INFEASIBLE)
            verdict[rows[~finite]] = int(Feasibility.UNDECIDED)
            if k == self.max_iterations:
                break
            go = (verdict[rows] == Feasibility.RUNNING).nonzero().squeeze(1)
            if go.numel() == 0:
                break
            self._step(sub.take(go), x, rows[go], C[go], J[go], squares[go], damping, stuck)
        verdict[verdict == Feasibility.RUNNING] = int(Feasibility.UNDECIDED)
        return FeasibilitySolve(x, multipliers, verdict, violation, ratio, iterations)

    def _step(self, problem: Problem, x, rows, C, J, squares, damping, stuck) -> None:
        """One damped Gauss-Newton step for ``rows`` (updates ``x``, ``damping`` and ``stuck`` in place):
        ``dx = -J^T (J J^T + mu s I)^{-1} C`` (``s`` the mean diagonal of ``J J^T``), with ``mu`` raised
        fourfold until ``|C|^2`` falls and lowered threefold after a step that makes it fall."""
        E, m, _ = J.shape
        JJt = J @ J.mT
        scale = JJt.diagonal(dim1=1, dim2=2).mean(dim=1).clamp(min=torch.finfo(J.dtype).tiny)
        eye = torch.eye(m, dtype=J.dtype, device=J.device)
        todo = torch.arange(E, device=J.device)
        accepted = torch.zeros(E, dtype=torch.bool, device=J.device)
        mu = damping[rows].clone()
        for _ in range(self.max_tries):
            if todo.numel() == 0:
                break
            system = JJt[todo] + (mu[todo] * scale[todo])[:, None, None] * eye
            with lapack_threads():
                L, info = torch.linalg.cholesky_ex(system)
                y = torch.cholesky_solve(C[todo, :, None], L)[..., 0]
            dx = -(J[todo].mT @ y[:, :, None])[..., 0]
            trial = x[rows[todo]] + dx
            _, Ct = problem.take(todo).values(trial)
            trial_squares = 0.5 * (Ct * Ct).sum(dim=1)
            ok = (info == 0) & torch.isfinite(trial_squares) & (trial_squares < squares[todo])
            x[rows[todo[ok]]] = trial[ok]
            accepted[todo[ok]] = True
            mu[todo[ok]] = torch.clamp(mu[todo[ok]] / 3, min=1e-12)
            mu[todo[~ok]] = mu[todo[~ok]] * 4
            todo = todo[~ok]
        damping[rows] = mu
        stuck[rows] = ~accepted
