"""The classical method of multipliers: Newton minimisation of the augmented Lagrangian at fixed
multipliers, then ``lambda <- lambda + mu C`` (LANCELOT-style outer updates)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch

from torch_effort.result import Status
from torch_effort.solvers.line_search import BacktrackingLineSearch, merit, merit_search
from torch_effort.solvers.state import BatchState, Limits, Problem, Step
from torch_effort.solvers.steps import ShiftSchedule, newton_direction

__all__ = ["MethodOfMultipliers", "MultiplierState"]


@dataclass
class MultiplierState(BatchState):
    """Per-element state of :class:`MethodOfMultipliers`."""

    penalty: torch.Tensor  # (B,) mu
    omega: torch.Tensor  # (B,) stationarity target of the current subproblem
    reference_violation: torch.Tensor  # (B,) violation at the last outer update
    shift: torch.Tensor  # (B,) last relative Hessian shift
    inner_steps: torch.Tensor  # (B,) Newton steps since the last outer update
    failures: torch.Tensor  # (B,) consecutive failed line searches
    capped: torch.Tensor  # (B,) outer updates at the maximum penalty that still had to raise it


@dataclass(frozen=True)
class MethodOfMultipliers:
    """Method of multipliers with Newton subproblem solves.

    Each iteration takes one Newton step on ``L_A(x, lambda; mu)`` at fixed ``lambda`` (Armijo line
    search); the multipliers are updated, ``lambda <- lambda + mu C``, when the subproblem is solved
    to ``omega`` (which then shrinks tenfold), its step budget is spent, or the search finds the merit
    flat near ``omega``; ``mu`` grows when the violation fell by less than a quarter.

    Args:
        line_search: the globalisation.
        shifts: Hessian shift schedule (relative to the mean absolute diagonal of the Hessian).
        initial_penalty, penalty_growth, max_penalty: the penalty schedule.
        infeasible_after: outer updates at ``max_penalty`` that still ask for a larger penalty before
            the element is ``INFEASIBLE``.
        max_inner_iterations: Newton steps before an outer update is forced.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    shifts: ShiftSchedule = field(default_factory=ShiftSchedule)
    initial_penalty: float = 10.0
    penalty_growth: float = 10.0
    max_penalty: float = 1e12
    infeasible_after: int = 3
    max_inner_iterations: int = 30

    def for_dtype(self, dtype: torch.dtype) -> MethodOfMultipliers:
        """float32: the penalty capped at 1e6."""
        return replace(self, max_penalty=min(self.max_penalty, 1e6)) if dtype == torch.float32 else self

    def reasons(self) -> dict[int, str]:
        return {
            int(
                Status.INFEASIBLE
            ): f"the penalty reached its limit ({self.max_penalty:g}) and the violation still fell "
            f"by less than a quarter over {self.infeasible_after} multiplier updates; the problem may have no solution",
        }

    def start(self, x: torch.Tensor, multipliers: torch.Tensor) -> MultiplierState:
        B = x.shape[0]
        opts = {"dtype": x.dtype, "device": x.device}
        zeros = torch.zeros(B, dtype=torch.long, device=x.device)
        return MultiplierState(
            penalty=torch.full((B,), self.initial_penalty, **opts),
            omega=torch.ones(B, **opts),
            reference_violation=torch.full((B,), float("inf"), **opts),
            shift=torch.zeros(B, **opts),
            inner_steps=zeros,
            failures=zeros.clone(),
            capped=zeros.clone(),
        )

    def stationarity_multipliers(self, multipliers, state: MultiplierState, constraints):
        return multipliers + state.penalty[:, None] * constraints

    def advance(self, problem: Problem, x, lam, state: MultiplierState, d, limits: Limits) -> Step:
        st = state.clone()
        C, F = d.constraints, d.effort
        viol = C.abs().amax(dim=1) if C.shape[1] else torch.zeros_like(F)
        target = limits.stationarity_target
        nu = lam + st.penalty[:, None] * C
        gnorm = (d.effort_gradient + torch.einsum("bm,bmn->bn", nu, d.jacobian)).abs().amax(dim=1)
        # outer update when the subproblem is solved, its budget is spent, or the last line search
        # found the merit flat to rounding near the target
        stuck = (st.failures > 0) & (gnorm <= 1e3 * st.omega)
        outer = (gnorm <= st.omega) | (st.inner_steps >= self.max_inner_iterations) | stuck
        raise_mu = outer & (viol > 0.25 * st.reference_violation)
        at_cap = st.penalty >= self.max_penalty
        st.capped = torch.where(raise_mu & at_cap, st.capped + 1, torch.where(outer & ~raise_mu, 0, st.capped))
        verdict = torch.full_like(st.capped, int(Status.RUNNING))
        verdict[st.capped >= self.infeasible_after] = int(Status.INFEASIBLE)
        lam = torch.where(outer[:, None], torch.clamp(nu, -limits.max_multiplier, limits.max_multiplier), lam)
        st.penalty = torch.where(
            raise_mu, torch.clamp(st.penalty * self.penalty_growth, max=self.max_penalty), st.penalty
        )
        st.reference_violation = torch.where(outer, viol, st.reference_violation)
        st.omega = torch.where(outer, torch.clamp(st.omega * 0.1, min=target), st.omega)
        st.inner_steps = torch.where(outer, 0, st.inner_steps + 1)

        new_x, new_lam = x.clone(), lam.clone()
        accepted_all = torch.zeros(x.shape[0], dtype=torch.bool, device=x.device)
        r = (verdict == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return Step(new_x, new_lam, st, accepted_all, verdict)
        pr, sub = problem.take(r), d.take(r)
        lr, mu = lam[r], st.penalty[r]
        nu = lr + mu[:, None] * sub.constraints
        grad = sub.effort_gradient + torch.einsum("bm,bmn->bn", nu, sub.jacobian)
        dx, shift, curvature = newton_direction(pr.hessian(sub, nu), sub.jacobian, mu, grad, st.shift[r], self.shifts)
        phi0 = merit(F[r], C[r], lr, mu)
        alpha, accepted, x_next = merit_search(
            self.line_search, pr, x[r], dx, lr, torch.zeros_like(lr), mu, phi0, -curvature
        )
        new_x[r] = x_next
        st.failures[r] = torch.where(accepted, 0, st.failures[r] + 1)
        st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
        accepted_all[r] = accepted
        return Step(new_x, new_lam, st, accepted_all, verdict)
