"""SQP with a filter line search (Waechter and Biegler, Math. Program. 106, 2006, sec. 2)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from torch_effort._linalg import lapack_threads
from torch_effort.result import Status
from torch_effort.solvers.line_search import BacktrackingLineSearch, backtrack, rounding_level
from torch_effort.solvers.state import BatchState, Limits, Problem, Step
from torch_effort.solvers.steps import NullSpace, ShiftSchedule

__all__ = ["FilterSQP", "FilterState", "stagnation_counter", "feasibility_restoration"]

# capacity of the per-element filter (a ring buffer: the oldest entry is overwritten)
FILTER_SLOTS = 32


def stagnation_counter(violation, best, count, feasible):
    """Iterations since the violation last improved by 1% (reset while feasible).

    Returns ``(best, count)`` updated for this iteration's ``violation``.
    """
    improved = violation < 0.99 * best
    best = torch.where(improved, violation, best)
    count = torch.where(improved | feasible, 0, count + 1)
    return best, count


@dataclass
class FilterState(BatchState):
    """Per-element state of :class:`FilterSQP`."""

    shift: torch.Tensor  # (B,) last relative reduced-Hessian shift
    best_violation: torch.Tensor  # (B,) best violation so far (stagnation test)
    stagnant: torch.Tensor  # (B,) iterations without a 1% improvement of it
    filter_theta: torch.Tensor  # (B, L) filter entries; +inf marks an empty slot
    filter_phi: torch.Tensor  # (B, L)
    filter_next: torch.Tensor  # (B,) next slot to overwrite
    theta_max: torch.Tensor  # (B,) bounds on the violation, set at the first iteration
    theta_min: torch.Tensor  # (B,)


@dataclass(frozen=True)
class FilterSQP:
    """SQP steps with a filter line search.

    The direction is the exact SQP step by the null-space method (:class:`~torch_effort.solvers.steps.NullSpace`;
    the reduced Hessian is ``(n - m) x (n - m)``, 8 to 14 on the reference tasks, and its inertia is
    corrected by Cholesky shifts). A trial point is accepted when the filter of earlier
    ``(theta, F)`` pairs (``theta = |C|_1``) does not dominate it and it decreases either the
    violation or the effort sufficiently; where the step is a descent direction for the effort and
    the violation is below ``theta_min`` ("switching condition") the effort must satisfy Armijo's
    condition instead (no filter entry is added). A rejected full step whose violation grew gets one
    second-order correction. When no step length down to the search's limit is acceptable, a
    feasibility-restoration step (minimum-norm Gauss-Newton step on ``C``, backtracked on ``theta``)
    is taken and the current point enters the filter.

    Args:
        line_search: ``max_steps`` and ``shrink`` of the backtracking; ``armijo`` is ``eta_phi``.
        shifts: reduced-Hessian shift schedule.
        gamma_theta, gamma_phi, s_theta, s_phi, delta: the filter constants of the reference.
        stagnation: iterations without a 1% improvement of the best violation before the element is
            declared ``INFEASIBLE``.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    shifts: ShiftSchedule = field(default_factory=ShiftSchedule)
    gamma_theta: float = 1e-5
    gamma_phi: float = 1e-5
    s_theta: float = 1.1
    s_phi: float = 2.3
    delta: float = 1.0
    stagnation: int = 300

    # its steps factorise J^T (NullSpace): the loop's stationarity test shares the factorisation
    factorises_jacobian = True

    def for_dtype(self, dtype: torch.dtype) -> FilterSQP:
        return self

    def reasons(self) -> dict[int, str]:
        return {
            int(Status.INFEASIBLE): f"the constraint violation did not improve by 1% in {self.stagnation} iterations "
            "(filter steps and feasibility restoration found no feasible point nearby); the problem may have no "
            "solution",
        }

    def start(self, x: torch.Tensor, multipliers: torch.Tensor) -> FilterState:
        B = x.shape[0]
        opts = {"dtype": x.dtype, "device": x.device}
        zeros = torch.zeros(B, dtype=torch.long, device=x.device)
        nan = torch.full((B,), float("nan"), **opts)
        return FilterState(
            shift=torch.zeros(B, **opts),
            best_violation=torch.full((B,), float("inf"), **opts),
            stagnant=zeros,
            filter_theta=torch.full((B, FILTER_SLOTS), float("inf"), **opts),
            filter_phi=torch.full((B, FILTER_SLOTS), float("inf"), **opts),
            filter_next=zeros.clone(),
            theta_max=nan,
            theta_min=nan.clone(),
        )

    def stationarity_multipliers(self, multipliers, state, constraints):
        return multipliers

    def advance(self, problem: Problem, x, lam, state: FilterState, d, limits: Limits) -> Step:
        st = state.clone()
        C, F, J, g = d.constraints, d.effort, d.jacobian, d.effort_gradient
        violation = C.abs().amax(dim=1) if C.shape[1] else torch.zeros_like(F)
        st.best_violation, st.stagnant = stagnation_counter(
            violation, st.best_violation, st.stagnant, violation <= limits.constraint_tolerance
        )
        verdict = torch.full_like(st.stagnant, int(Status.RUNNING))
        verdict[st.stagnant >= self.stagnation] = int(Status.INFEASIBLE)
        new_x, new_lam = x.clone(), lam.clone()
        accepted_all = torch.zeros(F.shape[0], dtype=torch.bool, device=F.device)
        r = (verdict == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return Step(new_x, new_lam, st, accepted_all, verdict)
        pr = problem.take(r)
        x, lam, C, F, J, g = x[r], lam[r], C[r], F[r], J[r], g[r]
        theta = C.abs().sum(dim=1)
        fresh = torch.isnan(st.theta_max[r])
        st.theta_max[r] = torch.where(fresh, 1e4 * torch.clamp(theta, min=1.0), st.theta_max[r])
        st.theta_min[r] = torch.where(fresh, 1e-4 * torch.clamp(theta, min=1.0), st.theta_min[r])
        theta_max, theta_min = st.theta_max[r], st.theta_min[r]
        filt_theta, filt_phi = st.filter_theta[r], st.filter_phi[r]

        sub = d.take(r)
        nsp = NullSpace(sub, pr.hessian(sub, lam))
        dx, lam_new, shift, ok, reduced, _ = nsp.step(C, st.shift[r], self.shifts)
        dlam = lam_new - lam
        slope = (g * dx).sum(dim=1)  # directional derivative of the effort

        ls = self.line_search
        noise = rounding_level(F)
        B = r.numel()
        everyone = torch.arange(B, device=F.device)

        def trial_ok(rows, a, points=None):
            trial = x[rows] + a[:, None] * dx[rows] if points is None else points
            Ft, Ct = pr.take(rows).values(trial)
            th_t = Ct.abs().sum(dim=1)
            acc, htype = self._acceptable(
                filt_theta[rows],
                filt_phi[rows],
                theta[rows],
                F[rows],
                slope[rows],
                a,
                th_t,
                Ft,
                theta_max[rows],
                theta_min[rows],
                noise[rows],
                ls.armijo,
            )
            return acc, htype, th_t, Ct

        alpha = torch.ones_like(F)
        accepted, h_type, th_1, C_1 = trial_ok(everyone, alpha)
        x_next = torch.where(accepted[:, None], x + dx, x)
        lam_step = accepted.to(F.dtype)
        # second-order correction, once, for a rejected full step whose violation grew
        soc = ~accepted & (th_1 >= theta) & ok
        if soc.any():
            ts = everyone[soc]
            dxc = nsp.take(ts).corrected(C[ts] + C_1[ts], None if reduced is None else reduced[ts])
            acc_c, ht_c, _, _ = trial_ok(ts, alpha[ts], points=x[ts] + dxc)
            good = ts[acc_c]
            x_next[good] = x[good] + dxc[acc_c]
            accepted[good] = True
            h_type[good] = ht_c[acc_c]
            lam_step[good] = 1.0
        alpha[~accepted] = ls.shrink
        rows, a, tag = backtrack(ls, everyone[~accepted], alpha, ls.max_steps - 1, lambda rr, aa: trial_ok(rr, aa)[:2])
        x_next[rows] = x[rows] + a[:, None] * dx[rows]
        accepted[rows] = True
        h_type[rows] = tag
        lam_step[rows] = a
        # h-type steps (and restoration) add the current point to the filter
        add = h_type | ~accepted
        if add.any():
            self._augment(st, r[add], (1 - self.gamma_theta) * theta[add], F[add] - self.gamma_phi * theta[add])
        # feasibility restoration where the search failed
        fail = (~accepted).nonzero().squeeze(1)
        if fail.numel():
            xr, acc_r = feasibility_restoration(pr.take(fail), x[fail], C[fail], J[fail], theta[fail], ls)
            x_next[fail] = xr
            accepted[fail] = acc_r
            lam_step[fail] = 0.0
        new_x[r] = x_next
        new_lam[r] = torch.clamp(lam + lam_step[:, None] * dlam, -limits.max_multiplier, limits.max_multiplier)
        shift = torch.nan_to_num(shift, nan=0.0)
        # a failed step asks for a larger shift next time (more gradient-like steps)
        st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
        accepted_all[r] = accepted
        return Step(new_x, new_lam, st, accepted_all, verdict)

    def _acceptable(self, ft, fp, theta, F, slope, alpha, th_t, Ft, theta_max, theta_min, noise, armijo):
        """``(accept, h_type)`` for trial points with filters ``(ft, fp)``."""
        in_filter = ~((th_t[:, None] <= ft) | (Ft[:, None] <= fp)).all(dim=1)
        switching = (slope < 0) & (alpha * (-slope).clamp(min=0) ** self.s_phi > self.delta * theta**self.s_theta)
        f_mode = switching & (theta <= theta_min)
        armijo_ok = Ft <= F + armijo * alpha * slope + noise
        sufficient = (th_t <= (1 - self.gamma_theta) * theta) | (Ft <= F - self.gamma_phi * theta)
        # at rounding level (violation and predicted change negligible) accept a flat step
        flat = ((alpha * slope).abs() <= noise) & (Ft <= F + noise) & (th_t <= theta + 1e-14)
        ok = torch.isfinite(Ft) & torch.isfinite(th_t) & (th_t <= theta_max) & ~in_filter
        accept = ok & ((f_mode & armijo_ok) | (~f_mode & sufficient) | flat)
        return accept, accept & ~f_mode & ~flat

    @staticmethod
    def _augment(st: FilterState, rows, theta, phi) -> None:
        slot = st.filter_next[rows] % FILTER_SLOTS
        st.filter_theta[rows, slot] = theta
        st.filter_phi[rows, slot] = phi
        st.filter_next[rows] = st.filter_next[rows] + 1


def feasibility_restoration(problem: Problem, x, C, J, theta, ls: BacktrackingLineSearch):
    """Minimum-norm Gauss-Newton step on ``C``, backtracked until ``|C|_1`` falls below ``theta``.

    Returns ``(x_new (B, n), accepted (B,))``.
    """
    JJt = J @ J.mT
    reg = 1e-12 * torch.clamp(JJt.diagonal(dim1=1, dim2=2).mean(dim=1), min=1e-300)
    m = C.shape[1]
    eye = torch.eye(m, dtype=C.dtype, device=C.device)
    with lapack_threads():
        L, info = torch.linalg.cholesky_ex(JJt + reg[:, None, None] * eye)
        y = torch.cholesky_solve(C[:, :, None], L)[..., 0]
    dx = -(J.mT @ y[:, :, None])[..., 0]
    dx = torch.where((info == 0)[:, None], dx, torch.zeros_like(dx))

    def trial_ok(rows, a):
        _, Ct = problem.take(rows).values(x[rows] + a[:, None] * dx[rows])
        ok = torch.isfinite(Ct).all(dim=1) & (Ct.abs().sum(dim=1) < theta[rows])
        return ok, ok

    alpha = torch.ones_like(theta)
    rows, a, _ = backtrack(ls, torch.arange(theta.shape[0], device=theta.device), alpha, ls.max_steps, trial_ok)
    accepted = torch.zeros_like(theta, dtype=torch.bool)
    accepted[rows] = True
    new_x = x.clone()
    new_x[rows] = x[rows] + a[:, None] * dx[rows]
    return new_x, accepted
