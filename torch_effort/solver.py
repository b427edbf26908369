"""Batched augmented-Lagrangian solver with second-order (Newton) steps.

Each element minimises the effort ``F(x)`` subject to ``C(x) = 0``. Both inner solvers below take
Newton steps built from the exact Hessian of the Lagrangian and the augmented-Lagrangian system::

    (H_L + mu J^T J + delta I) dx = -(grad F + J^T (lambda + mu C))

made positive definite by an IPOPT-style shift ``delta`` (Cholesky retries,
:func:`~torch_effort._linalg.shifted_cholesky_solve`), and globalise with a backtracking Armijo line
search on the augmented Lagrangian ``L_A = F + lambda . C + (rho / 2) |C|^2``.

* :class:`PrimalDualNewton` (default): the step above is the regularised KKT (stabilised SQP) step;
  the multipliers move with it, ``dlambda = mu (C + J dx)``, and the line search runs on ``L_A`` in
  ``(x, lambda)`` jointly, with the penalty ``rho`` raised as needed for descent (as in SNOPT's merit
  function). Fast local convergence, robust from the zero guess on the lazy monkey.
* :class:`Newton`: the classical method of multipliers: Newton minimisation of ``L_A`` at fixed
  ``lambda``, then ``lambda <- lambda + mu C`` (LANCELOT-style outer updates).

Everything is per element: penalties, multipliers, shifts, step lengths and statuses are ``(B,)``
tensors. Every iteration works on the still-running elements only (gathered by index and scattered
back), so a converged or failed element is frozen and cannot affect the others.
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
    "AugmentedLagrangian",
    "SolverState",
    "solve",
]


@dataclass(frozen=True)
class BacktrackingLineSearch:
    """Armijo backtracking on the augmented Lagrangian.

    Args:
        armijo: sufficient-decrease constant ``c`` in ``phi(a) <= phi(0) + c a phi'(0)``.
        shrink: step-length factor per rejection.
        max_steps: trial steps before the iteration counts as a failed line search.
    """

    armijo: float = 1e-4
    shrink: float = 0.5
    max_steps: int = 40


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

    def take(self, idx: torch.Tensor) -> SolverState:
        return SolverState(**{k: v[idx] for k, v in self.__dict__.items()})

    def put(self, idx: torch.Tensor, sub: SolverState) -> None:
        for k, v in sub.__dict__.items():
            getattr(self, k)[idx] = v

    def clone(self) -> SolverState:
        return SolverState(**{k: v.clone() for k, v in self.__dict__.items()})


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
    alpha = torch.ones_like(phi0)
    accepted = torch.zeros_like(phi0, dtype=torch.bool)
    new_x = x.clone()
    for _ in range(ls.max_steps):
        t = (~accepted).nonzero().squeeze(1)
        if t.numel() == 0:
            break
        trial = x[t] + alpha[t, None] * dx[t]
        Ft, Ct = tr.objective_and_constraints(data.take(t), trial)
        phit = _merit(Ft, Ct, lam[t] + alpha[t, None] * dlam[t], rho[t])
        # accept decreases predicted below rounding level if the merit does not rise beyond it
        noise = 10 * eps * torch.clamp(phi0[t].abs(), min=1.0)
        flat = (alpha[t] * slope[t]).abs() <= noise
        ok = torch.isfinite(phit) & ((phit <= phi0[t] + ls.armijo * alpha[t] * slope[t]) | (flat & (phit <= phi0[t] + noise)))
        acc = t[ok]
        new_x[acc] = trial[ok]
        accepted[acc] = True
        alpha[t[~ok]] *= ls.shrink
    return torch.where(accepted, alpha, torch.zeros_like(alpha)), accepted, new_x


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

    def test_multipliers(self, st: SolverState, C: torch.Tensor) -> torch.Tensor:
        return st.lam

    def advance(self, solver: AugmentedLagrangian, tr, data, st: SolverState, d: Derivatives, target) -> SolverState:
        viol = st.violation
        live = st.status == Status.RUNNING
        # feasibility that has not improved by 1% for `stagnation` iterations: no solution nearby
        improved = viol < 0.99 * st.eta
        st.eta = torch.where(improved, viol, st.eta)
        st.inner = torch.where(improved | (viol <= solver.constraint_tolerance), 0, st.inner + 1)
        high = st.mu >= self.high_penalty
        limit = torch.where(high, self.stagnation_high_penalty, self.stagnation)
        st.status[live & (st.inner >= limit)] = int(Status.INFEASIBLE)

        r = (st.status == Status.RUNNING).nonzero().squeeze(1)
        if r.numel() == 0:
            return st
        dr, sub = data.take(r), _take_derivatives(d, r)
        lam, mu = st.lam[r], st.mu[r]
        C, F, J = sub.constraints, sub.effort, sub.jacobian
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


def _record_step(solver, st: SolverState, r, new_x, alpha, accepted, shift) -> None:
    st.x[r] = new_x
    st.step_length[r] = alpha
    st.failures[r] = torch.where(accepted, 0, st.failures[r] + 1)
    st.status[r[st.failures[r] >= solver.stall_after]] = int(Status.STALLED)
    # a failed line search asks for a larger shift next time (more gradient-like steps)
    st.shift[r] = torch.where(accepted, shift, torch.clamp(shift * 100, min=1e-4))
    st.iterations[r] += 1


@dataclass(frozen=True)
class AugmentedLagrangian:
    """Batched augmented-Lagrangian solver (options; :meth:`solve` runs it).

    Convergence of an element: ``max |C| <= constraint_tolerance`` and
    ``|| grad (F + lambda . C) ||_inf <= stationarity_tolerance * max(1, |F|)`` (near feasibility the
    least-squares multipliers are tried too); then the reduced Hessian is checked: an eigenvalue below
    ``-saddle_tolerance * max(1, max |diag H|)`` gives ``NOT_A_MINIMUM``.

    Args:
        inner: the inner solver, :class:`PrimalDualNewton` (default) or :class:`Newton`.
        constraint_tolerance: default 1e-10 (float64); see :meth:`for_dtype` for float32.
        stationarity_tolerance: default 1e-8, relative to ``max(1, |F|)``.
        max_iterations: Newton iterations per element.
        initial_penalty, penalty_growth, max_penalty: the penalty schedule.
        max_multiplier: multipliers are clipped to this magnitude.
        infeasible_after: stagnation events at ``max_penalty`` before ``INFEASIBLE``.
        stall_after: consecutive failed line searches before ``STALLED``.
        saddle_tolerance: see above.
    """

    inner: PrimalDualNewton | Newton = field(default_factory=PrimalDualNewton)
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
