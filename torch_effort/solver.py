"""Batched second-order solvers for the transcribed least-effort problem.

Each element minimises the effort ``F(x)`` subject to ``C(x) = 0`` with Newton steps built from the
exact Hessian ``W`` of the Lagrangian ``F + lambda . C``, made positive definite where needed by an
IPOPT-style shift ``delta`` (Cholesky retries, :func:`~torch_effort._linalg.shifted_cholesky_solve`).
Three inner solvers share the loop of :class:`AugmentedLagrangian`:

* :class:`FilterSQP` (default): exact SQP steps by the null-space method (QR of ``J^T``; the reduced
  Hessian is ``(n - m) x (n - m)``, small here) and a filter line search with second-order
  corrections and a feasibility-restoration step (Waechter and Biegler 2006). Fewest iterations
  and the most robust from the zero guess on the lazy-monkey family (measured in
  ``scripts/benchmark.py``).
* :class:`PrimalDualNewton`: the regularised KKT (stabilised SQP) step
  ``(W + mu J^T J + delta I) dx = -(grad F + J^T (lambda + mu C))``, ``dlambda = mu (C + J dx)``,
  with a backtracking Armijo search on the augmented Lagrangian
  ``L_A = F + lambda . C + (rho / 2) |C|^2`` in ``(x, lambda)`` and the penalty raised as SNOPT does.
* :class:`Newton`: the classical method of multipliers: Newton minimisation of ``L_A`` at fixed
  ``lambda``, then ``lambda <- lambda + mu C`` (LANCELOT-style outer updates).

Everything is per element: multipliers, filters, penalties, shifts, step lengths and statuses are
``(B, ...)`` tensors. Every iteration works on the still-running elements only (gathered by index
and scattered back), so a converged or failed element is frozen and cannot affect the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import torch

from torch_effort._linalg import lapack_threads, reduced_hessian_min_eigenvalue, shifted_cholesky_solve
from torch_effort.problem import ProblemBatch
from torch_effort.result import Solution, Status
from torch_effort.transcription import Derivatives, ProblemData, Transcription

__all__ = [
    "BacktrackingLineSearch",
    "Newton",
    "PrimalDualNewton",
    "FilterSQP",
    "AugmentedLagrangian",
    "SolverState",
    "solve",
]


# capacity of the per-element filter of FilterSQP (a ring buffer: the oldest entry is overwritten)
FILTER_SLOTS = 32


@dataclass(frozen=True)
class BacktrackingLineSearch:
    """Armijo backtracking on the augmented Lagrangian.

    Args:
        armijo: sufficient-decrease constant ``c`` in ``phi(a) <= phi(0) + c a phi'(0)``.
        shrink: step-length factor per rejection.
        max_steps: trial steps before the iteration counts as a failed line search.
        block: after a rejected full step, up to this many shorter steps per element are evaluated
            in one batched call (the first acceptable one is taken), so that a long backtrack of a
            few elements costs few calls; ``trials_per_call`` bounds the trials of one call, so a
            large batch backtracks one step at a time.
    """

    armijo: float = 1e-4
    shrink: float = 0.5
    max_steps: int = 40
    block: int = 8
    trials_per_call: int = 64


@dataclass
class SolverState:
    """The per-element iteration state (all ``(B, ...)`` tensors)."""

    x: torch.Tensor  # (B, n) coefficients
    lam: torch.Tensor  # (B, m) multipliers
    mu: torch.Tensor  # (B,) penalty
    omega: torch.Tensor  # (B,) inner stationarity target (Newton)
    eta: torch.Tensor  # (B,) reference violation (last outer update / best so far)
    shift: torch.Tensor  # (B,) last relative Hessian shift
    inner: torch.Tensor  # (B,) steps since the last outer update / since the violation last improved
    failures: torch.Tensor  # (B,) consecutive failed line searches
    capped: torch.Tensor  # (B,) stagnation counter at the maximum penalty
    iterations: torch.Tensor  # (B,)
    status: torch.Tensor  # (B,) Status codes
    effort: torch.Tensor  # (B,)
    violation: torch.Tensor  # (B,)
    stationarity: torch.Tensor  # (B,)
    multipliers: torch.Tensor  # (B, m) best multiplier estimate at the last evaluation
    step_length: torch.Tensor  # (B,) accepted line-search step (0: rejected)
    filter_theta: torch.Tensor  # (B, L) filter entries (FilterSQP); +inf marks an empty slot
    filter_phi: torch.Tensor  # (B, L)
    filter_next: torch.Tensor  # (B,) next slot to overwrite (ring buffer)
    theta_max: torch.Tensor  # (B,) FilterSQP bounds on the violation, set at the first iteration
    theta_min: torch.Tensor  # (B,)

    def take(self, idx: torch.Tensor) -> SolverState:
        return SolverState(**{k: v[idx] for k, v in self.__dict__.items()})

    def put(self, idx: torch.Tensor, sub: SolverState) -> None:
        for k, v in sub.__dict__.items():
            getattr(self, k)[idx] = v

    def clone(self) -> SolverState:
        return SolverState(**{k: v.clone() for k, v in self.__dict__.items()})


def _backtrack(ls: BacktrackingLineSearch, todo: torch.Tensor, alpha: torch.Tensor, steps_left: int, trial_ok):
    """Blocked backtracking for the elements ``todo``, starting at step lengths ``alpha[todo]``.

    ``trial_ok(rows, a)`` evaluates the trial points of elements ``rows`` (repeated per trial) at
    step lengths ``a`` (both flat) and returns their acceptance ``(N,)`` bool and a per-trial tag
    ``(N,)``. Returns ``(rows, a, tag)`` of the accepted trials (the longest acceptable one per
    element); ``alpha`` is updated in place for the rest.
    """
    acc_rows, acc_alpha, acc_tag = [], [], []
    while todo.numel() and steps_left > 0:
        k = max(1, min(ls.block, steps_left, ls.trials_per_call // todo.numel()))
        a = alpha[todo, None] * ls.shrink ** torch.arange(k, dtype=alpha.dtype, device=alpha.device)
        ok, tag = trial_ok(todo.repeat_interleave(k), a.flatten())
        ok, tag = ok.reshape(-1, k), tag.reshape(-1, k)
        hit = ok.any(dim=1)
        first = ok.to(torch.int8).argmax(dim=1)[hit]
        acc_rows.append(todo[hit])
        acc_alpha.append(a[hit, first])
        acc_tag.append(tag[hit, first])
        alpha[todo[~hit]] = a[~hit, -1] * ls.shrink
        todo = todo[~hit]
        steps_left -= k
    if not acc_rows:
        return todo.new_zeros(0), alpha.new_zeros(0), torch.zeros(0, dtype=torch.bool, device=alpha.device)
    return torch.cat(acc_rows), torch.cat(acc_alpha), torch.cat(acc_tag)


def _take_derivatives(d: Derivatives, idx: torch.Tensor) -> Derivatives:
    return Derivatives(**{k: v[idx] for k, v in d.__dict__.items()})


def least_squares_multipliers(grad: torch.Tensor, J: torch.Tensor):
    """Multipliers minimising ``|grad + J^T lam|`` and the resulting ``inf``-norm stationarity."""
    with lapack_threads():
        L, info = torch.linalg.cholesky_ex(J @ J.mT)
        lam = torch.cholesky_solve(-(J @ grad[:, :, None]), L)[..., 0]
    stat = (grad + (J.mT @ lam[:, :, None])[..., 0]).abs().amax(dim=1)
    stat = torch.where(info == 0, stat, torch.full_like(stat, float("inf")))
    return lam, stat


def _merit(F, C, lam, rho):
    return F + (lam * C).sum(dim=1) + 0.5 * rho * (C * C).sum(dim=1)


def _search(ls: BacktrackingLineSearch, tr, data, x, dx, lam, dlam, rho, phi0, slope):
    """Backtracking on ``L_A(x + a dx, lam + a dlam; rho)``; returns ``(alpha, accepted, x_new)``."""
    eps = torch.finfo(phi0.dtype).eps
    noise = 10 * eps * torch.clamp(phi0.abs(), min=1.0)

    def trial_ok(rows, a):
        trial = x[rows] + a[:, None] * dx[rows]
        Ft, Ct = tr.objective_and_constraints(data.take(rows), trial)
        phit = _merit(Ft, Ct, lam[rows] + a[:, None] * dlam[rows], rho[rows])
        # accept decreases predicted below rounding level if the merit does not rise beyond it
        flat = (a * slope[rows]).abs() <= noise[rows]
        ok = torch.isfinite(phit) & (
            (phit <= phi0[rows] + ls.armijo * a * slope[rows]) | (flat & (phit <= phi0[rows] + noise[rows]))
        )
        return ok, ok

    B = phi0.shape[0]
    alpha = torch.ones_like(phi0)
    everyone = torch.arange(B, device=phi0.device)
    first, _ = trial_ok(everyone, alpha)
    alpha[~first] = ls.shrink
    rows, a, _ = _backtrack(ls, everyone[~first], alpha, ls.max_steps - 1, trial_ok)
    accepted = first.clone()
    accepted[rows] = True
    alpha[rows] = a
    alpha = torch.where(accepted, alpha, torch.zeros_like(alpha))
    return alpha, accepted, x + alpha[:, None] * dx


def _direction(inner, tr, data, d: Derivatives, hessian_multipliers, mu, grad, previous_shift):
    """Shifted Newton direction on the augmented Lagrangian; returns ``(dx, shift, curvature)``."""
    HL = tr.lagrangian_hessian(data, d, hessian_multipliers)
    scale = torch.clamp(HL.diagonal(dim1=1, dim2=2).abs().mean(dim=1), min=1e-12)
    H = HL + mu[:, None, None] * (d.jacobian.mT @ d.jacobian) if d.jacobian.shape[1] else HL
    dx, shift, _ = shifted_cholesky_solve(
        H, -grad, scale, previous_shift, first=inner.first_shift, growth=inner.shift_growth, max_tries=inner.max_shift_tries
    )
    curvature = -(grad * dx).sum(dim=1)
    # safeguard: a non-descent direction (numerical trouble) becomes a scaled steepest descent
    bad = ~(curvature > 0)
    if bad.any():
        dx[bad] = -grad[bad] / scale[bad, None]
        curvature[bad] = -(grad[bad] * dx[bad]).sum(dim=1)
    return dx, torch.nan_to_num(shift, nan=0.0), curvature


@dataclass(frozen=True)
class Newton:
    """Method of multipliers: Newton minimisation of ``L_A`` at fixed ``lambda`` (inner solver).

    Args:
        line_search: the globalisation.
        first_shift, shift_growth, max_shift_tries: Hessian shift schedule (relative to the mean
            absolute diagonal of the Hessian of the Lagrangian).
        max_inner_iterations: Newton steps before an outer update is forced.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    first_shift: float = 1e-8
    shift_growth: float = 10.0
    max_shift_tries: int = 40
    max_inner_iterations: int = 30

    def test_multipliers(self, st: SolverState, C: torch.Tensor) -> torch.Tensor:
        return st.lam + st.mu[:, None] * C

    def advance(self, solver: AugmentedLagrangian, tr, data, st: SolverState, d: Derivatives, target) -> SolverState:
        C, F = d.constraints, d.effort
        viol = st.violation
        nu = st.lam + st.mu[:, None] * C
        gnorm = (d.effort_gradient + torch.einsum("bm,bmn->bn", nu, d.jacobian)).abs().amax(dim=1)
        live = st.status == Status.RUNNING
        # outer update when the inner problem is solved, the inner budget is spent, or the last line
        # search found the merit flat to rounding near the target
        stuck = (st.failures > 0) & (gnorm <= 1e3 * st.omega)
        outer = live & ((gnorm <= st.omega) | (st.inner >= self.max_inner_iterations) | stuck)
        raise_mu = outer & (viol > 0.25 * st.eta)
        at_cap = st.mu >= solver.max_penalty
        st.capped = torch.where(raise_mu & at_cap, st.capped + 1, torch.where(outer & ~raise_mu, 0, st.capped))
        st.status[(st.capped >= solver.infeasible_after) & live] = int(Status.INFEASIBLE)
        st.lam = torch.where(outer[:, None], torch.clamp(nu, -solver.max_multiplier, solver.max_multiplier), st.lam)
        st.mu = torch.where(raise_mu, torch.clamp(st.mu * solver.penalty_growth, max=solver.max_penalty), st.mu)
        st.eta = torch.where(outer, viol, st.eta)
        st.omega = torch.where(outer, torch.clamp(st.omega * 0.1, min=target), st.omega)
        st.inner = torch.where(outer, 0, st.inner + 1)

        r = (st.status == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return st
        dr, sub = data.take(r), _take_derivatives(d, r)
        lam, mu = st.lam[r], st.mu[r]
        nu = lam + mu[:, None] * sub.constraints
        grad = sub.effort_gradient + torch.einsum("bm,bmn->bn", nu, sub.jacobian)
        dx, shift, curvature = _direction(self, tr, dr, sub, nu, mu, grad, st.shift[r])
        phi0 = _merit(F[r], C[r], lam, mu)
        alpha, accepted, new_x = _search(
            self.line_search, tr, dr, st.x[r], dx, lam, torch.zeros_like(lam), mu, phi0, -curvature
        )
        _record_step(solver, st, r, new_x, alpha, accepted, shift)
        return st


@dataclass(frozen=True)
class PrimalDualNewton:
    """Regularised KKT (stabilised SQP) steps in ``(x, lambda)`` with an augmented-Lagrangian merit.

    The direction solves the KKT system with the constraint block regularised by ``-I / mu``; the
    line search runs on ``L_A(x, lambda; rho)`` along ``(dx, dlambda)``, with ``rho`` raised until the
    directional derivative is at most ``-curvature / 2`` (as SNOPT's merit function does); when no
    penalty up to the cap gives that, the multiplier step is dropped (a pure ``L_A`` Newton step,
    always a descent direction).

    Args:
        line_search: the globalisation.
        first_shift, shift_growth, max_shift_tries: Hessian shift schedule.
        stagnation: iterations without a 1% improvement of the best violation before the element is
            declared ``INFEASIBLE``; ``stagnation_high_penalty`` once the penalty is above
            ``high_penalty`` (the steps then only seek feasibility, and find none).
        local_violation, local_growth: after a full step with violation below ``local_violation``,
            ``mu`` grows (by at most ``local_growth``) towards ``mu * local_violation / violation``.
        step: ``"regularized"`` (the step above) or ``"null-space"`` (the exact SQP step of
            :class:`FilterSQP`, globalised by this augmented-Lagrangian merit search instead).
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    first_shift: float = 1e-8
    shift_growth: float = 10.0
    max_shift_tries: int = 40
    stagnation: int = 150
    high_penalty: float = 1e9
    stagnation_high_penalty: int = 25
    local_violation: float = 1e-2
    local_growth: float = 100.0
    step: str = "regularized"

    def __post_init__(self) -> None:
        if self.step not in ("regularized", "null-space"):
            raise ValueError(f"PrimalDualNewton.step: expected 'regularized' or 'null-space', got {self.step!r}")

    def test_multipliers(self, st: SolverState, C: torch.Tensor) -> torch.Tensor:
        return st.lam

    def advance(self, solver: AugmentedLagrangian, tr, data, st: SolverState, d: Derivatives, target) -> SolverState:
        viol = st.violation
        high = st.mu >= self.high_penalty
        _mark_stagnant(solver, st, torch.where(high, self.stagnation_high_penalty, self.stagnation))

        r = (st.status == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return st
        dr, sub = data.take(r), _take_derivatives(d, r)
        lam, mu = st.lam[r], st.mu[r]
        C, F, J = sub.constraints, sub.effort, sub.jacobian
        if self.step == "null-space":
            nsp = _NullSpace(J, tr.lagrangian_hessian(dr, sub, lam), sub.effort_gradient)
            dx, lam_new, shift, _, _, curvature = nsp.step(C, st.shift[r], self)
            Jdx = torch.einsum("bmn,bn->bm", J, dx)
            dlam = lam_new - lam
        else:
            grad_al = sub.effort_gradient + torch.einsum("bm,bmn->bn", lam + mu[:, None] * C, J)
            dx, shift, curvature = _direction(self, tr, dr, sub, lam, mu, grad_al, st.shift[r])
            Jdx = torch.einsum("bmn,bn->bm", J, dx)
            dlam = mu[:, None] * (C + Jdx)
        # directional derivative of L_A(x, lam; rho) along (dx, dlam): a + rho * b
        a = ((sub.effort_gradient + torch.einsum("bm,bmn->bn", lam, J)) * dx).sum(dim=1) + (C * dlam).sum(dim=1)
        b = (C * Jdx).sum(dim=1)
        need = a + 0.5 * curvature
        rho = mu.clone()
        short = need + rho * b > 0
        with torch.no_grad():
            rho_req = torch.where(b < 0, need / (-b).clamp(min=torch.finfo(b.dtype).tiny), torch.full_like(b, float("inf")))
        raise_rho = short & (b < 0) & (2 * rho_req <= solver.max_penalty)
        rho = torch.where(raise_rho, torch.maximum(rho, 2 * rho_req), rho)
        drop = short & ~raise_rho
        dlam = torch.where(drop[:, None], torch.zeros_like(dlam), dlam)
        slope = torch.where(drop, -curvature, a + rho * b)
        phi0 = _merit(F, C, lam, rho)
        alpha, accepted, new_x = _search(self.line_search, tr, dr, st.x[r], dx, lam, dlam, rho, phi0, slope)
        # where the multiplier step had to be dropped and L_A at fixed lambda is already minimised
        # (no predicted decrease), take the method-of-multipliers update (lambda + mu C) and raise
        # the penalty, so that an infeasible minimiser of L_A cannot become a fixed point
        flat = drop & (curvature <= 1e-8 * torch.clamp(phi0.abs(), min=1.0))
        lam_new = torch.where(flat[:, None], lam + mu[:, None] * C, lam + alpha[:, None] * dlam)
        rho = torch.where(flat, torch.clamp(rho * solver.penalty_growth, max=solver.max_penalty), rho)
        st.lam[r] = torch.clamp(lam_new, -solver.max_multiplier, solver.max_multiplier)
        # near a solution (full steps, small violation) shrink the regularisation 1/mu like the
        # violation, for fast local convergence of the stabilised SQP steps
        local = (alpha == 1) & (viol[r] < self.local_violation)
        boost = torch.clamp(self.local_violation * mu / viol[r].clamp(min=torch.finfo(mu.dtype).tiny), max=solver.max_penalty)
        st.mu[r] = torch.where(local, torch.maximum(rho, torch.minimum(boost, mu * self.local_growth)), rho)
        _record_step(solver, st, r, new_x, alpha, accepted, shift)
        return st


class _NullSpace:
    """Null-space factorisation of one SQP iteration: ``J^T = [Y Z] R`` and the reduced Hessian."""

    def __init__(self, J: torch.Tensor, W: torch.Tensor, g: torch.Tensor) -> None:
        B, m, n = J.shape
        self.J, self.W, self.g, self.m = J, W, g, m
        with lapack_threads():
            if m:
                Qm, R = torch.linalg.qr(J.mT, mode="complete")
                self.R = R[:, :m, :]
            else:
                Qm, self.R = torch.eye(n, dtype=J.dtype, device=J.device).expand(B, n, n), None
        self.Y, self.Z = Qm[:, :, :m], Qm[:, :, m:]

    def take(self, idx: torch.Tensor) -> _NullSpace:
        out = object.__new__(type(self))
        out.J, out.W, out.g, out.m = self.J[idx], self.W[idx], self.g[idx], self.m
        out.R = None if self.R is None else self.R[idx]
        out.Y, out.Z = self.Y[idx], self.Z[idx]
        return out

    def _range(self, c: torch.Tensor) -> torch.Tensor:
        """``Y p_y`` with ``R^T p_y = -c`` (the minimum-norm solution of ``J d = -c``)."""
        if not self.m:
            return torch.zeros_like(self.g)
        with lapack_threads():
            py = torch.linalg.solve_triangular(self.R.mT, -c[:, :, None], upper=False)[..., 0]
        return (self.Y @ py[:, :, None])[..., 0]

    def _multipliers(self, dx: torch.Tensor) -> torch.Tensor:
        if not self.m:
            return dx.new_zeros(dx.shape[0], 0)
        r = (self.Y.mT @ (self.g + (self.W @ dx[:, :, None])[..., 0])[:, :, None])
        with lapack_threads():
            return -torch.linalg.solve_triangular(self.R, r, upper=True)[..., 0]

    def step(self, C: torch.Tensor, previous_shift: torch.Tensor, opts):
        """SQP step, new multipliers, reduced-Hessian shift, ok flags, the reduced factor and the
        step's curvature ``p_z^T (Z^T W Z + delta I) p_z``."""
        ypy = self._range(C)
        Z = self.Z
        k = Z.shape[2]
        B = C.shape[0]
        if k == 0:
            dx = ypy
            ok = torch.ones(B, dtype=torch.bool, device=C.device)
            return dx, self._multipliers(dx), C.new_zeros(B), ok, None, C.new_zeros(B)
        Hz = Z.mT @ self.W @ Z
        Hz = (Hz + Hz.mT) / 2
        rhs = -(Z.mT @ (self.g + (self.W @ ypy[:, :, None])[..., 0])[:, :, None])[..., 0]
        scale = torch.clamp(Hz.diagonal(dim1=1, dim2=2).abs().mean(dim=1), min=1e-12)
        pz, shift, ok, factor = shifted_cholesky_solve(
            Hz, rhs, scale, previous_shift, first=opts.first_shift, growth=opts.shift_growth,
            max_tries=opts.max_shift_tries, return_factor=True,
        )
        dx = ypy + (Z @ pz[:, :, None])[..., 0]
        curvature = (pz * rhs).sum(dim=1).clamp(min=0)  # p_z^T (Z^T W Z + delta I) p_z
        return dx, self._multipliers(dx), shift, ok, factor, curvature

    def corrected(self, c: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
        """Second-order-corrected step: the same reduced system with the constraint value ``c``."""
        ypy = self._range(c)
        if self.Z.shape[2] == 0:
            return ypy
        rhs = -(self.Z.mT @ (self.g + (self.W @ ypy[:, :, None])[..., 0])[:, :, None])
        with lapack_threads():
            pz = torch.cholesky_solve(rhs, factor)[..., 0]
        return ypy + (self.Z @ pz[:, :, None])[..., 0]


@dataclass(frozen=True)
class FilterSQP:
    """SQP steps with a filter line search (Waechter and Biegler, Math. Program. 106, 2006, sec. 2).

    The direction is the exact SQP step, computed by the null-space method: with ``J^T = [Y Z] R``
    (QR), ``dx = Y p_y + Z p_z`` where ``R^T p_y = -C`` and ``(Z^T W Z + delta I) p_z =
    -Z^T (grad F + W Y p_y)``, ``W`` the Hessian of the Lagrangian; the new multipliers are
    ``-R^{-1} Y^T (grad F + W dx)``. The reduced Hessian is small (``n - m`` = 8 to 14 on the
    reference tasks), and its inertia is corrected by Cholesky shifts as elsewhere. A trial point is accepted when the
    filter of earlier ``(theta, F)`` pairs (``theta = |C|_1``) does not dominate it and it decreases
    either the violation or the effort sufficiently; where the step is a descent direction for the
    effort and the violation is below ``theta_min`` ("switching condition") the effort must satisfy
    Armijo's condition instead (no filter entry is added). A rejected full step whose violation
    grew gets one second-order correction. When no step length down to the search's limit is
    acceptable, a feasibility-restoration step (minimum-norm Gauss-Newton step on ``C``,
    backtracked on ``theta``) is taken and the current point enters the filter.

    Args:
        line_search: ``max_steps`` and ``shrink`` of the backtracking; ``armijo`` is ``eta_phi``.
        first_shift, shift_growth, max_shift_tries: Hessian shift schedule.
        gamma_theta, gamma_phi, s_theta, s_phi, delta: the filter constants of the reference.
        stagnation: iterations without a 1% improvement of the best violation before the element is
            declared ``INFEASIBLE``.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    first_shift: float = 1e-8
    shift_growth: float = 10.0
    max_shift_tries: int = 40
    gamma_theta: float = 1e-5
    gamma_phi: float = 1e-5
    s_theta: float = 1.1
    s_phi: float = 2.3
    delta: float = 1.0
    stagnation: int = 300

    def test_multipliers(self, st: SolverState, C: torch.Tensor) -> torch.Tensor:
        return st.lam

    def advance(self, solver: AugmentedLagrangian, tr, data, st: SolverState, d: Derivatives, target) -> SolverState:
        _mark_stagnant(solver, st, self.stagnation)
        r = (st.status == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return st
        dr, sub = data.take(r), _take_derivatives(d, r)
        x, lam = st.x[r], st.lam[r]
        C, F, J, g = sub.constraints, sub.effort, sub.jacobian, sub.effort_gradient
        theta = C.abs().sum(dim=1)
        fresh = torch.isnan(st.theta_max[r])
        st.theta_max[r] = torch.where(fresh, 1e4 * torch.clamp(theta, min=1.0), st.theta_max[r])
        st.theta_min[r] = torch.where(fresh, 1e-4 * torch.clamp(theta, min=1.0), st.theta_min[r])
        theta_max, theta_min = st.theta_max[r], st.theta_min[r]

        HL = tr.lagrangian_hessian(dr, sub, lam)
        nsp = _NullSpace(J, HL, g)
        dx, lam_new, shift, ok, reduced, _ = nsp.step(C, st.shift[r], self)
        dlam = lam_new - lam
        slope = (g * dx).sum(dim=1)  # directional derivative of the effort

        ls = self.line_search
        eps = torch.finfo(F.dtype).eps
        noise = 10 * eps * torch.clamp(F.abs(), min=1.0)
        B = r.numel()
        everyone = torch.arange(B, device=F.device)

        def trial_ok(rows, a, points=None):
            trial = x[rows] + a[:, None] * dx[rows] if points is None else points
            Ft, Ct = tr.objective_and_constraints(dr.take(rows), trial)
            th_t = Ct.abs().sum(dim=1)
            acc, htype = self._acceptable(
                st, r[rows], theta[rows], F[rows], slope[rows], a, th_t, Ft, theta_max[rows], theta_min[rows],
                noise[rows], ls.armijo,
            )
            return acc, htype, th_t, Ct

        alpha = torch.ones_like(F)
        accepted, h_type, th_1, C_1 = trial_ok(everyone, alpha)
        new_x = torch.where(accepted[:, None], x + dx, x)
        new_lam_step = accepted.to(F.dtype)
        # second-order correction, once, for a rejected full step whose violation grew
        soc = ~accepted & (th_1 >= theta) & ok
        if soc.any():
            ts = everyone[soc]
            dxc = nsp.take(ts).corrected(C[ts] + C_1[ts], None if reduced is None else reduced[ts])
            acc_c, ht_c, _, _ = trial_ok(ts, alpha[ts], points=x[ts] + dxc)
            good = ts[acc_c]
            new_x[good] = x[good] + dxc[acc_c]
            accepted[good] = True
            h_type[good] = ht_c[acc_c]
            new_lam_step[good] = 1.0
        alpha[~accepted] = ls.shrink
        rows, a, tag = _backtrack(ls, everyone[~accepted], alpha, ls.max_steps - 1, lambda rr, aa: trial_ok(rr, aa)[:2])
        new_x[rows] = x[rows] + a[:, None] * dx[rows]
        accepted[rows] = True
        h_type[rows] = tag
        new_lam_step[rows] = a
        # h-type steps (and restoration) add the current point to the filter
        add = h_type | ~accepted
        if add.any():
            self._augment(st, r[add], (1 - self.gamma_theta) * theta[add], F[add] - self.gamma_phi * theta[add])
        # feasibility restoration where the search failed
        fail = (~accepted).nonzero().squeeze(1)
        if fail.numel():
            xr, acc_r = self._restore(tr, dr.take(fail), x[fail], C[fail], J[fail], theta[fail], ls)
            new_x[fail] = xr
            accepted[fail] = acc_r
            new_lam_step[fail] = 0.0
        st.lam[r] = torch.clamp(lam + new_lam_step[:, None] * dlam, -solver.max_multiplier, solver.max_multiplier)
        _record_step(solver, st, r, new_x, torch.where(accepted, new_lam_step, torch.zeros_like(alpha)), accepted, torch.nan_to_num(shift, nan=0.0))
        return st

    def _acceptable(self, st, rows, theta, F, slope, alpha, th_t, Ft, theta_max, theta_min, noise, armijo):
        """``(accept, h_type)`` for trial points of elements ``rows`` of the state."""
        ft = st.filter_theta[rows]
        fp = st.filter_phi[rows]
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
    def _augment(st, rows, theta, phi) -> None:
        slot = st.filter_next[rows] % FILTER_SLOTS
        st.filter_theta[rows, slot] = theta
        st.filter_phi[rows, slot] = phi
        st.filter_next[rows] = st.filter_next[rows] + 1

    @staticmethod
    def _restore(tr, data, x, C, J, theta, ls):
        """Minimum-norm Gauss-Newton steps on ``C``, backtracked until ``|C|_1`` decreases."""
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
            _, Ct = tr.objective_and_constraints(data.take(rows), x[rows] + a[:, None] * dx[rows])
            ok = torch.isfinite(Ct).all(dim=1) & (Ct.abs().sum(dim=1) < theta[rows])
            return ok, ok

        alpha = torch.ones_like(theta)
        rows, a, _ = _backtrack(ls, torch.arange(theta.shape[0], device=theta.device), alpha, ls.max_steps, trial_ok)
        accepted = torch.zeros_like(theta, dtype=torch.bool)
        accepted[rows] = True
        new_x = x.clone()
        new_x[rows] = x[rows] + a[:, None] * dx[rows]
        return new_x, accepted


def _mark_stagnant(solver, st: SolverState, limit) -> None:
    """Feasibility that has not improved by 1% for ``limit`` iterations: no solution nearby, so the
    element becomes ``INFEASIBLE`` (``st.eta`` is the best violation, ``st.inner`` the count)."""
    viol = st.violation
    live = st.status == Status.RUNNING
    improved = viol < 0.99 * st.eta
    st.eta = torch.where(improved, viol, st.eta)
    st.inner = torch.where(improved | (viol <= solver.constraint_tolerance), 0, st.inner + 1)
    st.status[live & (st.inner >= limit)] = int(Status.INFEASIBLE)


def _record_step(solver, st: SolverState, r, new_x, alpha, accepted, shift) -> None:
    st.x[r] = new_x
    st.step_length[r] = alpha
    st.failures[r] = torch.where(accepted, 0, st.failures[r] + 1)
    st.status[r[st.failures[r] >= solver.stall_after]] = int(Status.STALLED)
    # a failed line search asks for a larger shift next time (more gradient-like steps)
    st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
    st.iterations[r] += 1


# inner solvers by name (the Hydra ``solver.inner`` option, ``scripts/benchmark.py --inner``)
INNER_SOLVERS = {
    "filter-sqp": FilterSQP,
    "primal-dual": PrimalDualNewton,
    "primal-dual-null-space": lambda: PrimalDualNewton(step="null-space"),
    "newton": Newton,
}


@dataclass(frozen=True)
class AugmentedLagrangian:
    """Batched augmented-Lagrangian solver (options; :meth:`solve` runs it).

    Convergence of an element: ``max |C| <= constraint_tolerance`` and
    ``|| grad (F + lambda . C) ||_inf <= stationarity_tolerance * max(1, |F|)`` (near feasibility the
    least-squares multipliers are tried too); then the reduced Hessian is checked: an eigenvalue below
    ``-saddle_tolerance * max(1, max |diag H|)`` gives ``NOT_A_MINIMUM``.

    Args:
        inner: the inner solver: :class:`FilterSQP` (default), :class:`PrimalDualNewton` or
            :class:`Newton`.
        constraint_tolerance: default 1e-10 (float64); see :meth:`for_dtype` for float32.
        stationarity_tolerance: default 1e-8, relative to ``max(1, |F|)``.
        max_iterations: Newton iterations per element.
        initial_penalty, penalty_growth, max_penalty: the penalty schedule.
        max_multiplier: multipliers are clipped to this magnitude.
        infeasible_after: stagnation events at ``max_penalty`` before ``INFEASIBLE``.
        stall_after: consecutive failed line searches before ``STALLED``.
        saddle_tolerance: see above.
    """

    inner: FilterSQP | PrimalDualNewton | Newton = field(default_factory=FilterSQP)
    constraint_tolerance: float = 1e-10
    stationarity_tolerance: float = 1e-8
    max_iterations: int = 1000
    initial_penalty: float = 10.0
    penalty_growth: float = 10.0
    max_penalty: float = 1e12
    max_multiplier: float = 1e12
    infeasible_after: int = 3
    stall_after: int = 8
    saddle_tolerance: float = 1e-6

    @classmethod
    def for_dtype(cls, dtype: torch.dtype, **overrides) -> AugmentedLagrangian:
        """Defaults for ``dtype``: float32 uses 1e-5 (constraints), 1e-4 (stationarity), penalty <= 1e6."""
        if dtype == torch.float32:
            base = cls(constraint_tolerance=1e-5, stationarity_tolerance=1e-4, max_penalty=1e6, saddle_tolerance=1e-3)
        else:
            base = cls()
        return replace(base, **overrides)

    # ---- the loop ----------------------------------------------------------------------------
    def initial_state(self, finite: torch.Tensor, x0: torch.Tensor, lam0: torch.Tensor) -> SolverState:
        B = x0.shape[0]
        opts = {"dtype": x0.dtype, "device": x0.device}
        status = torch.full((B,), int(Status.RUNNING), dtype=torch.long, device=x0.device)
        status[~finite] = int(Status.NONFINITE_INPUT)
        nan = torch.full((B,), float("nan"), **opts)
        zeros = torch.zeros(B, dtype=torch.long, device=x0.device)
        return SolverState(
            x=x0.clone(),
            lam=lam0.clone(),
            mu=torch.full((B,), self.initial_penalty, **opts),
            omega=torch.ones(B, **opts),
            eta=torch.full((B,), float("inf"), **opts),
            shift=torch.zeros(B, **opts),
            inner=zeros.clone(),
            failures=zeros.clone(),
            capped=zeros.clone(),
            iterations=zeros.clone(),
            status=status,
            effort=nan.clone(),
            violation=nan.clone(),
            stationarity=nan.clone(),
            multipliers=lam0.clone(),
            step_length=torch.zeros(B, **opts),
            filter_theta=torch.full((B, FILTER_SLOTS), float("inf"), **opts),
            filter_phi=torch.full((B, FILTER_SLOTS), float("inf"), **opts),
            filter_next=zeros.clone(),
            theta_max=nan.clone(),
            theta_min=nan.clone(),
        )

    def step(self, tr: Transcription, data: ProblemData, st: SolverState) -> SolverState:
        """One iteration for the elements of ``st`` (all assumed running); returns the new state."""
        st = st.clone()
        d = tr.derivatives(data, st.x)
        C, F = d.constraints, d.effort
        lam = self.inner.test_multipliers(st, C)
        stat = (d.effort_gradient + torch.einsum("bm,bmn->bn", lam, d.jacobian)).abs().amax(dim=1)
        viol = C.abs().amax(dim=1) if C.shape[1] else torch.zeros_like(F)
        st.effort, st.violation, st.stationarity, st.multipliers = F, viol, stat, lam.clone()
        finite = torch.isfinite(F) & torch.isfinite(stat) & torch.isfinite(viol)
        st.status[~finite] = int(Status.NONFINITE)
        target = self.stationarity_tolerance * torch.clamp(F.abs(), min=1.0)
        # Near feasibility, also judge stationarity with least-squares multipliers (their noise does
        # not grow with the penalty, unlike lambda + mu C).
        cand = ((viol <= self.constraint_tolerance) & (stat > target) & finite).nonzero().squeeze(1)
        if cand.numel() and C.shape[1]:
            lam_ls, stat_ls = least_squares_multipliers(d.effort_gradient[cand], d.jacobian[cand])
            better = stat_ls < stat[cand]
            st.stationarity[cand[better]] = stat_ls[better]
            st.multipliers[cand[better]] = lam_ls[better]
        done = (viol <= self.constraint_tolerance) & (st.stationarity <= target) & finite
        st.status[done] = int(Status.CONVERGED)
        return self.inner.advance(self, tr, data, st, d, target)

    def solve(
        self,
        transcription: Transcription,
        problems: ProblemBatch,
        initial: torch.Tensor | None = None,
        multipliers: torch.Tensor | None = None,
        *,
        throw: bool = True,
    ) -> Solution:
        """Solve a batch of problems.

        Args:
            transcription: the finite problem (model, basis, quadrature, power, effort rate).
            problems: ``B`` problems for the transcription's model.
            initial: ``(B, n)`` starting coefficients (warm start); default all zero.
            multipliers: ``(B, m)`` starting multipliers; default zero, or the least-squares
                multipliers at ``initial`` when only ``initial`` is given.
            throw: raise :class:`~torch_effort.SolveError` (or ``ValueError`` for non-finite input)
                naming the elements that did not converge. With ``False``, read ``Solution.status``.

        Returns:
            :class:`~torch_effort.Solution`.

        Raises:
            ValueError: bad shapes of ``initial``/``multipliers``; non-finite input with ``throw=True``.
            SolveError: with ``throw=True`` when any element does not converge.
        """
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
        x0 = self._check_start("initial", initial, (B, tr.n_variables), opts)
        lam0 = self._check_start("multipliers", multipliers, (B, tr.n_constraints), opts)
        data = tr.prepare(problems)
        if initial is not None and multipliers is None and tr.n_constraints:
            lam0 = self._estimate_multipliers(tr, data, finite, x0, lam0)
        st = self.initial_state(finite, x0, lam0)
        while True:
            running = (st.status == Status.RUNNING).nonzero().squeeze(1)
            if running.numel() == 0:
                break
            sub = st.take(running)
            limit = sub.iterations >= self.max_iterations
            new = self.step(tr, data.take(running), sub)
            # elements at the limit were evaluated once more (final figures); they take no step
            new.status[limit & (new.status == Status.RUNNING)] = int(Status.MAX_ITERATIONS)
            new.x[limit], new.lam[limit], new.iterations[limit] = sub.x[limit], sub.lam[limit], sub.iterations[limit]
            st.put(running, new)
        return self._finish(tr, problems, data, st, start, throw)

    @staticmethod
    def _estimate_multipliers(tr, data, finite, x0, lam0) -> torch.Tensor:
        """Least-squares multipliers at a warm start given without multipliers."""
        ok = finite.nonzero().squeeze(1)
        if ok.numel() == 0:
            return lam0
        d = tr.derivatives(data.take(ok), x0[ok])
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

    def _finish(self, tr, problems, data, st: SolverState, start: float, throw: bool) -> Solution:
        B = st.x.shape[0]
        eig = st.x.new_full((B,), float("nan"))
        conv_effort = st.x.new_full((B,), float("nan"))
        ok = (st.status != Status.NONFINITE_INPUT).nonzero().squeeze(1)
        if ok.numel():
            dk = data.take(ok)
            d = tr.derivatives(dk, st.x[ok])
            HL = tr.lagrangian_hessian(dk, d, st.multipliers[ok])
            eig[ok] = reduced_hessian_min_eigenvalue(HL, d.jacobian)
            conv_effort[ok] = tr.converged_effort(dk, st.x[ok])
            scale = torch.clamp(HL.diagonal(dim1=1, dim2=2).abs().amax(dim=1), min=1.0)
            saddle = (st.status[ok] == Status.CONVERGED) & (eig[ok] < -self.saddle_tolerance * scale)
            st.status[ok[saddle]] = int(Status.NOT_A_MINIMUM)
        sol = Solution(
            transcription=tr,
            problems=problems,
            coefficients=st.x,
            multipliers=st.multipliers,
            effort=st.effort,
            effort_converged=conv_effort,
            constraint_violation=st.violation,
            stationarity=st.stationarity,
            iterations=st.iterations,
            status=st.status,
            penalty=st.mu,
            reduced_hessian_min_eigenvalue=eig,
            wall_time=time.perf_counter() - start,
            data=data,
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
    solver: AugmentedLagrangian | None = None,
    throw: bool = True,
) -> Solution:
    """Solve ``problems`` with ``solver`` (default: :meth:`AugmentedLagrangian.for_dtype` of the
    transcription's dtype). See :meth:`AugmentedLagrangian.solve` for the arguments."""
    solver = solver if solver is not None else AugmentedLagrangian.for_dtype(transcription.dtype)
    return solver.solve(transcription, problems, initial, multipliers, throw=throw)
