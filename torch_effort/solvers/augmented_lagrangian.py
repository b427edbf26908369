"""SQP steps globalised by an augmented-Lagrangian merit function in ``(x, lambda)``.

The default method. Each iteration computes the exact SQP step by the null-space method
(:class:`~torch_effort.solvers.steps.NullSpace`) together with its multipliers, and searches along
``(dx, lambda_+ - lambda)`` on the augmented Lagrangian

    ``phi_rho(x, lambda) = F(x) + lambda . C(x) + (rho / 2) |C(x)|^2``

(the primal-dual merit of Schittkowski 1981 and of SNOPT, Gill, Murray and Saunders 2005), with the
penalty ``rho`` raised only as far as needed to make the step a direction of sufficient descent.
Globalisation, each element on its own:

* **flexible penalty**: a trial point that reduces the violation but fails the sufficient-decrease
  test at the current ``rho`` is accepted when a larger admissible ``rho`` accepts it, and ``rho`` is
  raised to that value (so a step that restores feasibility at some cost in effort is not cut back,
  as a filter would not cut it back either);
* **non-monotone acceptance** (Grippo, Lampariello and Lucidi 1986): a trial point must decrease
  the largest of the last ``memory`` merit values (re-evaluated at the current penalty, and only of
  iterates about as feasible as the current one), not the current one, so the iterates may cross
  ridges of the merit on their way;
* optionally a **second-order correction**: a rejected full step whose violation grew is corrected
  once with the constraint value at the trial point (for the Maratos effect);
* **feasibility restoration**: when no step length down to the search's limit is acceptable, a
  minimum-norm Gauss-Newton step on ``C`` (backtracked until ``|C|_1`` falls);
* **two infeasibility tests**, each with its own status reason: the violation has not improved by 1%
  in ``stagnation`` iterations, or the penalty needed for descent exceeded ``max_penalty`` in
  ``infeasible_after`` consecutive iterations.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch

from torch_effort.result import Status
from torch_effort.solvers.filter_sqp import feasibility_restoration, stagnation_counter
from torch_effort.solvers.line_search import BacktrackingLineSearch, backtrack, rounding_level
from torch_effort.solvers.state import BatchState, Limits, Problem, Step
from torch_effort.solvers.steps import NullSpace, ShiftSchedule

__all__ = ["AugmentedLagrangianSQP", "AugmentedLagrangianState"]


@dataclass
class AugmentedLagrangianState(BatchState):
    """Per-element state of :class:`AugmentedLagrangianSQP`."""

    penalty: torch.Tensor  # (B,) rho
    shift: torch.Tensor  # (B,) last relative reduced-Hessian shift
    best_violation: torch.Tensor  # (B,) best violation so far (stagnation test)
    stagnant: torch.Tensor  # (B,) iterations without a 1% improvement of it
    capped: torch.Tensor  # (B,) consecutive iterations whose descent needed rho > max_penalty
    history_lagrangian: torch.Tensor  # (B, M) F + lambda . C at the last M iterates (-inf: empty)
    history_squares: torch.Tensor  # (B, M) |C|^2 there
    history_next: torch.Tensor  # (B,) next slot of the ring buffer


@dataclass(frozen=True)
class AugmentedLagrangianSQP:
    """SQP steps with an augmented-Lagrangian merit search (see the module docstring).

    Args:
        line_search: backtracking (``armijo`` is the sufficient-decrease constant on the merit).
        shifts: reduced-Hessian shift schedule (inertia correction).
        initial_penalty: ``rho`` at the start.
        descent: the step must satisfy ``phi' <= -descent * curvature`` (``curvature`` the step's
            reduced-Hessian curvature); ``rho`` is raised to ``penalty_margin`` times the smallest
            value that gives it.
        penalty_margin: see ``descent``.
        max_penalty: the largest ``rho``, relative to ``max(1, |F|)``; beyond it the multiplier step is
            dropped.
        memory: merit values the non-monotone test looks back over (1: monotone).
        comparable: only past iterates whose ``|C|_2`` is at most ``comparable`` times the current one
            enter the non-monotone reference.
        second_order_correction: try the correction for rejected full steps (measured on the
            monkey family: no gain, a longer tail; off by default).
        flexible_penalty: a trial that reduces the violation but fails the test at the current
            penalty is accepted if some admissible larger penalty accepts it, and the penalty is raised
            to that value (in the spirit of Curtis and Nocedal's flexible penalty functions, 2008).
        stagnation: iterations without a 1% improvement of the best violation before ``INFEASIBLE``;
            ``stagnation_high_penalty`` once ``rho > high_penalty max(1, |F|)`` (steps then seek only
            feasibility; on the benchmark's feasible families ``rho / max(1, |F|)`` stayed below
            1.2e4, on the impossible T = 3 hand-stand it passes 1e8 within 20 iterations).
        infeasible_after: consecutive iterations needing ``rho > max_penalty`` before ``INFEASIBLE``.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    shifts: ShiftSchedule = field(default_factory=ShiftSchedule)
    initial_penalty: float = 1.0
    descent: float = 0.5
    penalty_margin: float = 2.0
    max_penalty: float = 1e12
    memory: int = 10
    comparable: float = 10.0
    second_order_correction: bool = False
    flexible_penalty: bool = True
    stagnation: int = 300
    high_penalty: float = 1e8
    stagnation_high_penalty: int = 30
    infeasible_after: int = 25

    def __post_init__(self) -> None:
        if int(self.memory) != self.memory or self.memory < 1:
            raise ValueError(f"AugmentedLagrangianSQP.memory: expected an integer >= 1, got {self.memory!r}")

    # its steps factorise J^T (NullSpace): the loop's stationarity test shares the factorisation
    factorises_jacobian = True

    def for_dtype(self, dtype: torch.dtype) -> AugmentedLagrangianSQP:
        """float32: the penalty capped at 1e6 (beyond it the merit is dominated by rounding)."""
        return replace(self, max_penalty=min(self.max_penalty, 1e6)) if dtype == torch.float32 else self

    def reasons(self) -> dict[int, str]:
        return {
            int(Status.INFEASIBLE): f"the constraint violation did not improve by 1% in {self.stagnation} iterations "
            f"({self.stagnation_high_penalty} once the penalty exceeded {self.high_penalty:g} max(1, |F|)), or the "
            f"penalty needed for a descent step exceeded its limit ({self.max_penalty:g} max(1, |F|)) in "
            f"{self.infeasible_after} consecutive iterations; no feasible point nearby, the problem may have no "
            "solution",
        }

    def start(self, x: torch.Tensor, multipliers: torch.Tensor) -> AugmentedLagrangianState:
        B = x.shape[0]
        opts = {"dtype": x.dtype, "device": x.device}
        zeros = torch.zeros(B, dtype=torch.long, device=x.device)
        return AugmentedLagrangianState(
            penalty=torch.full((B,), self.initial_penalty, **opts),
            shift=torch.zeros(B, **opts),
            best_violation=torch.full((B,), float("inf"), **opts),
            stagnant=zeros,
            capped=zeros.clone(),
            history_lagrangian=torch.full((B, self.memory), -float("inf"), **opts),
            history_squares=torch.zeros(B, self.memory, **opts),
            history_next=zeros.clone(),
        )

    def stationarity_multipliers(self, multipliers, state, constraints):
        return multipliers

    def advance(self, problem: Problem, x, lam, state: AugmentedLagrangianState, d, limits: Limits) -> Step:
        st = state.clone()
        C_all, F_all = d.constraints, d.effort
        violation = C_all.abs().amax(dim=1) if C_all.shape[1] else torch.zeros_like(F_all)
        st.best_violation, st.stagnant = stagnation_counter(
            violation, st.best_violation, st.stagnant, violation <= limits.constraint_tolerance
        )
        high = st.penalty > self.high_penalty * torch.clamp(F_all.abs(), min=1.0)
        limit = torch.where(high, self.stagnation_high_penalty, self.stagnation)
        verdict = torch.full_like(st.stagnant, int(Status.RUNNING))
        verdict[(st.stagnant >= limit) | (st.capped >= self.infeasible_after)] = int(Status.INFEASIBLE)
        new_x, new_lam = x.clone(), lam.clone()
        accepted_all = torch.zeros(x.shape[0], dtype=torch.bool, device=x.device)
        r = (verdict == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return Step(new_x, new_lam, st, accepted_all, verdict)
        pr, sub = problem.take(r), d.take(r)
        x, lam, rho = x[r], lam[r], st.penalty[r]
        C, F, J, g = sub.constraints, sub.effort, sub.jacobian, sub.effort_gradient
        B = r.numel()
        everyone = torch.arange(B, device=x.device)

        nsp = NullSpace(sub, pr.hessian(sub, lam))
        dx, lam_plus, shift, ok, reduced, curvature = nsp.step(C, st.shift[r], self.shifts)
        dlam = lam_plus - lam
        Jdx = torch.einsum("bmn,bn->bm", J, dx)
        # directional derivative of phi_rho along (dx, dlam): a + rho * b (b = -|C|^2 for exact steps)
        a = ((g + torch.einsum("bm,bmn->bn", lam, J)) * dx).sum(dim=1) + (C * dlam).sum(dim=1)
        b = (C * Jdx).sum(dim=1)
        need = a + self.descent * curvature
        tiny = torch.finfo(b.dtype).tiny
        required = torch.where(b < 0, need / (-b).clamp(min=tiny), torch.full_like(b, float("inf")))
        short = need + rho * b > 0
        # the cap is relative to the effort's scale (rho |C|^2 competes with F)
        cap = self.max_penalty * torch.clamp(F.abs(), min=1.0)
        raise_rho = short & (b < 0) & (self.penalty_margin * required <= cap)
        rho = torch.where(raise_rho, torch.maximum(rho, self.penalty_margin * required), rho)
        # no admissible penalty: drop the multiplier step (the primal part alone)
        drop = short & ~raise_rho
        st.capped[r] = torch.where(drop & (b < 0), st.capped[r] + 1, torch.zeros_like(st.capped[r]))
        dlam = torch.where(drop[:, None], torch.zeros_like(dlam), dlam)
        a = torch.where(drop, ((g + torch.einsum("bm,bmn->bn", lam, J)) * dx).sum(dim=1), a)
        slope = a + rho * b

        lagrangian = F + (lam * C).sum(dim=1)
        squares = (C * C).sum(dim=1)
        phi0 = lagrangian + 0.5 * rho * squares
        # non-monotone reference: the largest merit over the last iterates, at the current penalty, of
        # those no more than `comparable` times as infeasible as this one (a far more infeasible past
        # iterate's merit is inflated by the penalty term and would accept any step)
        past = st.history_lagrangian[r] + 0.5 * rho[:, None] * st.history_squares[r]
        level = torch.clamp(squares, min=limits.constraint_tolerance[r] ** 2) * self.comparable**2
        past = torch.where(st.history_squares[r] <= level[:, None], past, torch.full_like(past, -float("inf")))
        reference = torch.maximum(phi0, past.amax(dim=1))
        noise = rounding_level(phi0) + rounding_level(lagrangian) + rounding_level(0.5 * rho * squares)
        ls = self.line_search
        theta = C.abs().sum(dim=1)

        def trial(rows, a_, points=None):
            """Acceptance of trial points of elements ``rows`` at step lengths ``a_`` (or at ``points``),
            their constraint values, and the penalty each accepted one needs."""
            xt = x[rows] + a_[:, None] * dx[rows] if points is None else points
            Ft, Ct = pr.take(rows).values(xt)
            lt = Ft + ((lam[rows] + a_[:, None] * dlam[rows]) * Ct).sum(dim=1)
            st_ = (Ct * Ct).sum(dim=1)
            phit = lt + 0.5 * rho[rows] * st_
            decrease = ls.armijo * a_ * slope[rows]
            flat = decrease.abs() <= noise[rows]
            ok_ = torch.isfinite(phit) & (
                (phit <= reference[rows] + decrease) | (flat & (phit <= phi0[rows] + noise[rows]))
            )
            need_rho = rho[rows]
            if self.flexible_penalty:
                # Armijo against this iterate's merit is affine in rho: A + rho Bq <= 0. A trial that
                # cuts the violation (Bq < 0) is acceptable for every rho >= A / -Bq; take it if that
                # penalty is admissible, and raise rho to it.
                A_ = lt - lagrangian[rows] - ls.armijo * a_ * a[rows]
                Bq = 0.5 * (st_ - squares[rows]) - ls.armijo * a_ * b[rows]
                inf = torch.full_like(phit, float("inf"))
                required_t = torch.where(Bq < 0, torch.clamp(A_, min=0) / (-Bq).clamp(min=tiny), inf)
                flexible = ~ok_ & torch.isfinite(lt) & (required_t <= cap[rows])
                ok_ = ok_ | flexible
                need_rho = torch.where(flexible, required_t, need_rho)
            return ok_, Ct, need_rho

        alpha = torch.ones_like(F)
        accepted, C1, need1 = trial(everyone, alpha)
        raised = torch.where(accepted, torch.maximum(rho, need1), rho)  # the penalty accepted steps need
        x_next = torch.where(accepted[:, None], x + dx, x)
        step_length = accepted.to(F.dtype)
        if self.second_order_correction:
            soc = ~accepted & (C1.abs().sum(dim=1) >= theta) & ok & (slope < 0)
            if soc.any():
                ts = everyone[soc]
                dxc = nsp.take(ts).corrected(C[ts] + C1[ts], None if reduced is None else reduced[ts])
                acc_c, _, need_c = trial(ts, alpha[ts], points=x[ts] + dxc)
                good = ts[acc_c]
                x_next[good] = x[good] + dxc[acc_c]
                accepted[good] = True
                step_length[good] = 1.0
                raised[good] = torch.maximum(rho[good], need_c[acc_c])
        todo = everyone[~accepted & (slope < 0)]
        alpha[todo] = ls.shrink

        def acceptance_and_penalty(rr, aa):
            ok_, _, need = trial(rr, aa)
            return ok_, need

        rows, a_acc, need_acc = backtrack(ls, todo, alpha, ls.max_steps - 1, acceptance_and_penalty)
        x_next[rows] = x[rows] + a_acc[:, None] * dx[rows]
        accepted[rows] = True
        step_length[rows] = a_acc
        if rows.numel():
            raised[rows] = torch.maximum(rho[rows], need_acc.to(rho.dtype))
        rho = raised
        # feasibility restoration where the search failed (or no descent direction existed)
        fail = (~accepted).nonzero().squeeze(1)
        if fail.numel():
            infeasible = fail[theta[fail] > 0]
            if infeasible.numel():
                xr, acc_r = feasibility_restoration(
                    pr.take(infeasible), x[infeasible], C[infeasible], J[infeasible], theta[infeasible], ls
                )
                x_next[infeasible] = xr
                accepted[infeasible] = acc_r
            step_length[fail] = 0.0
        new_x[r] = x_next
        new_lam[r] = torch.clamp(lam + step_length[:, None] * dlam, -limits.max_multiplier, limits.max_multiplier)
        st.penalty[r] = rho
        shift = torch.nan_to_num(shift, nan=0.0)
        st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
        # remember this iterate's merit parts for the non-monotone test
        slot = st.history_next[r] % self.memory
        st.history_lagrangian[r, slot] = lagrangian
        st.history_squares[r, slot] = squares
        st.history_next[r] = st.history_next[r] + 1
        accepted_all[r] = accepted
        return Step(new_x, new_lam, st, accepted_all, verdict)
