"""Primal-dual (stabilised SQP) steps globalised by an augmented-Lagrangian merit search."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch

from torch_effort.result import Status
from torch_effort.solvers.filter_sqp import stagnation_counter
from torch_effort.solvers.line_search import BacktrackingLineSearch, merit, merit_search
from torch_effort.solvers.state import BatchState, Limits, Problem, Step
from torch_effort.solvers.steps import NullSpace, ShiftSchedule, newton_direction

__all__ = ["PrimalDualNewton", "PrimalDualState"]


@dataclass
class PrimalDualState(BatchState):
    """Per-element state of :class:`PrimalDualNewton`."""

    penalty: torch.Tensor  # (B,) mu: regularisation 1/mu of the constraint block and merit penalty
    shift: torch.Tensor  # (B,) last relative Hessian shift
    best_violation: torch.Tensor  # (B,)
    stagnant: torch.Tensor  # (B,) iterations without a 1% improvement of the best violation


@dataclass(frozen=True)
class PrimalDualNewton:
    """Regularised KKT (stabilised SQP) steps in ``(x, lambda)`` with an augmented-Lagrangian merit.

    The direction solves ``(W + mu J^T J + delta I) dx = -(grad F + J^T (lambda + mu C))``,
    ``dlambda = mu (C + J dx)`` (the KKT system with the constraint block regularised by
    ``-I / mu``); the line search runs on ``L_A(x, lambda; rho)`` along ``(dx, dlambda)``, with ``rho``
    raised until the directional derivative is at most ``-curvature / 2`` (as SNOPT's merit function
    does); when no penalty up to the cap gives that, the multiplier step is dropped (a pure ``L_A``
    Newton step, always a descent direction).

    Args:
        line_search: the globalisation.
        shifts: Hessian shift schedule.
        initial_penalty, penalty_growth, max_penalty: the penalty ``mu`` (and merit ``rho``) schedule.
        stagnation: iterations without a 1% improvement of the best violation before the element is
            declared ``INFEASIBLE``; ``stagnation_high_penalty`` once the penalty is above
            ``high_penalty`` (the steps then only seek feasibility, and find none).
        local_violation, local_growth: after a full step with violation below ``local_violation``,
            ``mu`` grows (by at most ``local_growth``) towards ``mu * local_violation / violation``.
        step: ``"regularized"`` (the step above) or ``"null-space"`` (the exact SQP step of
            :class:`~torch_effort.FilterSQP`, globalised by this merit search instead).
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    shifts: ShiftSchedule = field(default_factory=ShiftSchedule)
    initial_penalty: float = 10.0
    penalty_growth: float = 10.0
    max_penalty: float = 1e12
    stagnation: int = 150
    high_penalty: float = 1e9
    stagnation_high_penalty: int = 25
    local_violation: float = 1e-2
    local_growth: float = 100.0
    step: str = "regularized"

    def __post_init__(self) -> None:
        if self.step not in ("regularized", "null-space"):
            raise ValueError(f"PrimalDualNewton.step: expected 'regularized' or 'null-space', got {self.step!r}")

    @property
    def factorises_jacobian(self) -> bool:
        """Whether its steps factorise J^T (the null-space variant), so the loop shares the factors."""
        return self.step == "null-space"

    def for_dtype(self, dtype: torch.dtype) -> PrimalDualNewton:
        """float32: the penalty capped at 1e6 (beyond it the merit is dominated by rounding)."""
        return replace(self, max_penalty=min(self.max_penalty, 1e6)) if dtype == torch.float32 else self

    def reasons(self) -> dict[int, str]:
        return {
            int(Status.INFEASIBLE): f"the constraint violation did not improve by 1% in {self.stagnation} iterations "
            f"({self.stagnation_high_penalty} once the penalty exceeded {self.high_penalty:g}); the problem may have "
            "no solution",
        }

    def start(self, x: torch.Tensor, multipliers: torch.Tensor) -> PrimalDualState:
        B = x.shape[0]
        opts = {"dtype": x.dtype, "device": x.device}
        return PrimalDualState(
            penalty=torch.full((B,), self.initial_penalty, **opts),
            shift=torch.zeros(B, **opts),
            best_violation=torch.full((B,), float("inf"), **opts),
            stagnant=torch.zeros(B, dtype=torch.long, device=x.device),
        )

    def stationarity_multipliers(self, multipliers, state, constraints):
        return multipliers

    def advance(self, problem: Problem, x, lam, state: PrimalDualState, d, limits: Limits) -> Step:
        st = state.clone()
        C_all = d.constraints
        violation = C_all.abs().amax(dim=1) if C_all.shape[1] else torch.zeros_like(d.effort)
        st.best_violation, st.stagnant = stagnation_counter(
            violation, st.best_violation, st.stagnant, violation <= limits.constraint_tolerance
        )
        high = st.penalty >= self.high_penalty
        limit = torch.where(high, self.stagnation_high_penalty, self.stagnation)
        verdict = torch.full_like(st.stagnant, int(Status.RUNNING))
        verdict[st.stagnant >= limit] = int(Status.INFEASIBLE)
        new_x, new_lam = x.clone(), lam.clone()
        accepted_all = torch.zeros(x.shape[0], dtype=torch.bool, device=x.device)
        r = (verdict == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return Step(new_x, new_lam, st, accepted_all, verdict)
        pr, sub = problem.take(r), d.take(r)
        lam, mu, viol = lam[r], st.penalty[r], violation[r]
        C, F, J = sub.constraints, sub.effort, sub.jacobian
        if self.step == "null-space":
            nsp = NullSpace(sub, pr.hessian(sub, lam))
            dx, lam_new, shift, _, _, curvature = nsp.step(C, st.shift[r], self.shifts)
            Jdx = torch.einsum("bmn,bn->bm", J, dx)
            dlam = lam_new - lam
        else:
            grad_al = sub.effort_gradient + torch.einsum("bm,bmn->bn", lam + mu[:, None] * C, J)
            dx, shift, curvature = newton_direction(pr.hessian(sub, lam), J, mu, grad_al, st.shift[r], self.shifts)
            Jdx = torch.einsum("bmn,bn->bm", J, dx)
            dlam = mu[:, None] * (C + Jdx)
        # directional derivative of L_A(x, lam; rho) along (dx, dlam): a + rho * b
        a = ((sub.effort_gradient + torch.einsum("bm,bmn->bn", lam, J)) * dx).sum(dim=1) + (C * dlam).sum(dim=1)
        b = (C * Jdx).sum(dim=1)
        need = a + 0.5 * curvature
        rho = mu.clone()
        short = need + rho * b > 0
        with torch.no_grad():
            rho_req = torch.where(
                b < 0, need / (-b).clamp(min=torch.finfo(b.dtype).tiny), torch.full_like(b, float("inf"))
            )
        raise_rho = short & (b < 0) & (2 * rho_req <= self.max_penalty)
        rho = torch.where(raise_rho, torch.maximum(rho, 2 * rho_req), rho)
        drop = short & ~raise_rho
        dlam = torch.where(drop[:, None], torch.zeros_like(dlam), dlam)
        slope = torch.where(drop, -curvature, a + rho * b)
        phi0 = merit(F, C, lam, rho)
        alpha, accepted, x_next = merit_search(self.line_search, pr, x[r], dx, lam, dlam, rho, phi0, slope)
        # where the multiplier step had to be dropped and L_A at fixed lambda is already minimised
        # (no predicted decrease), take the method-of-multipliers update (lambda + mu C) and raise
        # the penalty, so that an infeasible minimiser of L_A cannot become a fixed point
        flat = drop & (curvature <= 1e-8 * torch.clamp(phi0.abs(), min=1.0))
        lam_next = torch.where(flat[:, None], lam + mu[:, None] * C, lam + alpha[:, None] * dlam)
        rho = torch.where(flat, torch.clamp(rho * self.penalty_growth, max=self.max_penalty), rho)
        new_lam[r] = torch.clamp(lam_next, -limits.max_multiplier, limits.max_multiplier)
        # near a solution (full steps, small violation) shrink the regularisation 1/mu like the
        # violation, for fast local convergence of the stabilised SQP steps
        local = (alpha == 1) & (viol < self.local_violation)
        boost = torch.clamp(
            self.local_violation * mu / viol.clamp(min=torch.finfo(mu.dtype).tiny), max=self.max_penalty
        )
        st.penalty[r] = torch.where(local, torch.maximum(rho, torch.minimum(boost, mu * self.local_growth)), rho)
        st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
        new_x[r] = x_next
        accepted_all[r] = accepted
        return Step(new_x, new_lam, st, accepted_all, verdict)
