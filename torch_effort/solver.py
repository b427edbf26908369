"""Batched augmented-Lagrangian solver with a globalised Newton inner solve.

For each element the solver minimises the effort ``F(x)`` subject to ``C(x) = 0`` through the
augmented Lagrangian (method of multipliers, with the LANCELOT update rules)::

    L_A(x; lambda, mu) = F(x) + lambda . C(x) + (mu / 2) |C(x)|^2

The inner solver (:class:`Newton`) takes Newton steps on ``L_A`` with the exact Hessian
``H_F + sum_i (lambda + mu C)_i H_Ci + mu J^T J``, made positive definite by an IPOPT-style shift
(Cholesky retries, :func:`~torch_effort._linalg.shifted_cholesky_solve`), and a backtracking Armijo
line search on ``L_A``. When the inner gradient is below ``omega``, the outer step either updates the
multipliers (``lambda <- lambda + mu C`` if ``|C| <= eta``) or raises the penalty ``mu``.

Everything is per element: penalties, multipliers, tolerances, shifts, step lengths and statuses are
``(B,)`` tensors. Each iteration works on the still-running elements only (gathered by index and
scattered back), so a converged or failed element is frozen and cannot affect the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import torch

from torch_effort._linalg import lapack_threads, reduced_hessian_min_eigenvalue, shifted_cholesky_solve
from torch_effort.problem import ProblemBatch
from torch_effort.result import Solution, Status
from torch_effort.transcription import ProblemData, Transcription

__all__ = ["BacktrackingLineSearch", "Newton", "AugmentedLagrangian", "SolverState", "solve"]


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


@dataclass(frozen=True)
class Newton:
    """Newton inner solver on the augmented Lagrangian.

    Args:
        line_search: the globalisation.
        first_shift: first relative Hessian shift tried when a Cholesky factorisation fails.
        shift_growth: factor between shift tries.
        max_shift_tries: tries before falling back to a scaled gradient step.
    """

    line_search: BacktrackingLineSearch = field(default_factory=BacktrackingLineSearch)
    first_shift: float = 1e-8
    shift_growth: float = 10.0
    max_shift_tries: int = 40


@dataclass
class SolverState:
    """The per-element iteration state (all ``(B, ...)`` tensors)."""

    x: torch.Tensor  # (B, n) coefficients
    lam: torch.Tensor  # (B, m) multiplier estimates inside L_A
    mu: torch.Tensor  # (B,) penalty
    omega: torch.Tensor  # (B,) inner stationarity target
    eta: torch.Tensor  # (B,) violation at the previous outer update
    shift: torch.Tensor  # (B,) last relative Hessian shift
    inner: torch.Tensor  # (B,) Newton steps since the last outer update
    failures: torch.Tensor  # (B,) consecutive failed line searches
    capped: torch.Tensor  # (B,) outer updates at the maximum penalty without enough feasibility
    iterations: torch.Tensor  # (B,)
    status: torch.Tensor  # (B,) Status codes
    effort: torch.Tensor  # (B,)
    violation: torch.Tensor  # (B,)
    stationarity: torch.Tensor  # (B,)
    multipliers: torch.Tensor  # (B, m) lambda + mu C at the last evaluation
    step_length: torch.Tensor  # (B,) accepted line-search step (0: rejected)

    def take(self, idx: torch.Tensor) -> SolverState:
        return SolverState(**{k: v[idx] for k, v in self.__dict__.items()})

    def put(self, idx: torch.Tensor, sub: SolverState) -> None:
        for k, v in sub.__dict__.items():
            getattr(self, k)[idx] = v


@dataclass(frozen=True)
class AugmentedLagrangian:
    """Batched augmented-Lagrangian solver (options; :meth:`solve` runs it).

    Convergence of an element: ``max |C| <= constraint_tolerance`` and
    ``|| grad (F + lambda . C) ||_inf <= stationarity_tolerance * max(1, |F|)``, then the reduced
    Hessian is checked (a negative eigenvalue below ``-saddle_tolerance * max(1, |eig|max)`` gives
    ``NOT_A_MINIMUM``).

    Args:
        inner: the inner solver (:class:`Newton`).
        constraint_tolerance: default 1e-10 (float64). See :meth:`for_dtype` for float32.
        stationarity_tolerance: default 1e-8, relative to ``max(1, |F|)``.
        max_iterations: Newton iterations per element.
        initial_penalty, penalty_growth, max_penalty: the penalty schedule.
        max_inner_iterations: Newton steps before an outer update is forced.
        infeasible_after: outer updates at ``max_penalty`` without reaching ``eta`` before the element
            is declared ``INFEASIBLE``.
        stall_after: consecutive failed line searches before ``STALLED``.
        saddle_tolerance: see above.
    """

    inner: Newton = field(default_factory=Newton)
    constraint_tolerance: float = 1e-10
    stationarity_tolerance: float = 1e-8
    max_iterations: int = 1000
    initial_penalty: float = 10.0
    penalty_growth: float = 10.0
    max_penalty: float = 1e12
    max_inner_iterations: int = 30
    infeasible_after: int = 3
    stall_after: int = 8
    saddle_tolerance: float = 1e-6
    max_multiplier: float = 1e12

    @classmethod
    def for_dtype(cls, dtype: torch.dtype, **overrides) -> AugmentedLagrangian:
        """Defaults for ``dtype``: float32 uses 1e-5 (constraints), 1e-4 (stationarity), penalty <= 1e6."""
        if dtype == torch.float32:
            base = cls(constraint_tolerance=1e-5, stationarity_tolerance=1e-4, max_penalty=1e6, saddle_tolerance=1e-3)
        else:
            base = cls()
        return replace(base, **overrides)

    # ---- the loop ----------------------------------------------------------------------------
    def initial_state(
        self, tr: Transcription, data: ProblemData, finite: torch.Tensor, x0: torch.Tensor, lam0: torch.Tensor
    ) -> SolverState:
        B = x0.shape[0]
        opts = {"dtype": x0.dtype, "device": x0.device}
        mu = torch.full((B,), self.initial_penalty, **opts)
        status = torch.full((B,), int(Status.RUNNING), dtype=torch.long, device=x0.device)
        status[~finite] = int(Status.NONFINITE_INPUT)
        nan = torch.full((B,), float("nan"), **opts)
        return SolverState(
            x=x0.clone(),
            lam=lam0.clone(),
            mu=mu,
            omega=torch.ones(B, **opts),
            eta=torch.full((B,), float("inf"), **opts),
            shift=torch.zeros(B, **opts),
            inner=torch.zeros(B, dtype=torch.long, device=x0.device),
            failures=torch.zeros(B, dtype=torch.long, device=x0.device),
            capped=torch.zeros(B, dtype=torch.long, device=x0.device),
            iterations=torch.zeros(B, dtype=torch.long, device=x0.device),
            status=status,
            effort=nan.clone(),
            violation=nan.clone(),
            stationarity=nan.clone(),
            multipliers=lam0.clone(),
            step_length=torch.zeros(B, **opts),
        )

    def step(self, tr: Transcription, data: ProblemData, st: SolverState) -> SolverState:
        """One Newton iteration for the (running) elements of ``st``; returns the new state."""
        st = SolverState(**{k: v.clone() for k, v in st.__dict__.items()})
        d = tr.derivatives(data, st.x)
        C = d.constraints
        F = d.effort

        def lagrangian_gradient(lam):
            nu = lam + st.mu[:, None] * C
            return nu, d.effort_gradient + torch.einsum("bm,bmn->bn", nu, d.jacobian)

        nu, g = lagrangian_gradient(st.lam)
        viol = C.abs().amax(dim=1) if C.shape[1] else torch.zeros_like(F)
        stat = g.abs().amax(dim=1).clone()
        st.effort, st.violation, st.stationarity, st.multipliers = F, viol, stat, nu

        finite = torch.isfinite(F) & torch.isfinite(stat) & torch.isfinite(viol)
        st.status[~finite] = int(Status.NONFINITE)
        target = self.stationarity_tolerance * torch.clamp(F.abs(), min=1.0)
        # Near feasibility, judge stationarity with least-squares multipliers: the noise in
        # lambda + mu C grows with mu, the projected gradient's does not.
        cand = ((viol <= self.constraint_tolerance) & (stat > target) & finite).nonzero().squeeze(1)
        if cand.numel() and C.shape[1]:
            lam_ls, stat_ls = least_squares_multipliers(d.effort_gradient[cand], d.jacobian[cand])
            better = stat_ls < stat[cand]
            ci = cand[better]
            stat[ci] = stat_ls[better]
            st.multipliers[ci] = lam_ls[better]
            st.stationarity = stat
        done = (viol <= self.constraint_tolerance) & (stat <= target) & finite
        st.status[done] = int(Status.CONVERGED)

        # outer (multiplier / penalty) updates: method of multipliers; the penalty grows when the
        # violation has not fallen to a quarter of its value at the previous outer update
        gnorm = g.abs().amax(dim=1)
        # an inner solve also ends when the last line search found no decrease near the target
        # (the merit function is then flat to rounding at this lambda, mu)
        stuck = (st.failures > 0) & (gnorm <= 1e3 * st.omega)
        outer = (gnorm <= st.omega) | (st.inner >= self.max_inner_iterations) | stuck
        outer = outer & ~done & finite
        raise_mu = outer & (viol > 0.25 * st.eta)
        at_cap = st.mu >= self.max_penalty
        st.capped = torch.where(raise_mu & at_cap, st.capped + 1, torch.where(outer & ~raise_mu, 0, st.capped))
        st.status[(st.capped >= self.infeasible_after) & (st.status == Status.RUNNING)] = int(Status.INFEASIBLE)
        st.lam = torch.where(outer[:, None], torch.clamp(nu, -self.max_multiplier, self.max_multiplier), st.lam)
        st.mu = torch.where(raise_mu, torch.clamp(st.mu * self.penalty_growth, max=self.max_penalty), st.mu)
        st.eta = torch.where(outer, viol, st.eta)
        floor = target
        st.omega = torch.where(outer, torch.clamp(st.omega * 0.1, min=floor), st.omega)
        st.inner = torch.where(outer, 0, st.inner + 1)
        nu, g = lagrangian_gradient(st.lam)

        running = st.status == Status.RUNNING
        if not running.any():
            return st
        # Newton direction on L_A for the running elements
        r = running.nonzero().squeeze(1)
        dr = data.take(r)
        sub = Derivatives_take(d, r)
        HL = tr.lagrangian_hessian(dr, sub, nu[r])
        diag_scale = torch.clamp(HL.diagonal(dim1=1, dim2=2).abs().mean(dim=1), min=1e-12)
        H = HL + st.mu[r, None, None] * (sub.jacobian.mT @ sub.jacobian)
        opt = self.inner
        dx, shift, _ = shifted_cholesky_solve(
            H, -g[r], diag_scale, st.shift[r], first=opt.first_shift, growth=opt.shift_growth, max_tries=opt.max_shift_tries
        )
        st.shift[r] = torch.nan_to_num(shift, nan=0.0)
        slope = (g[r] * dx).sum(dim=1)
        # safeguard: a non-descent direction (numerical trouble) becomes the steepest descent
        bad = ~(slope < 0)
        if bad.any():
            dx[bad] = -g[r][bad] / diag_scale[bad, None]
            slope[bad] = (g[r][bad] * dx[bad]).sum(dim=1)

        lam_r, mu_r = st.lam[r], st.mu[r]

        def merit(Fv, Cv, lam, mu):
            return Fv + (lam * Cv).sum(dim=1) + 0.5 * mu * (Cv * Cv).sum(dim=1)

        phi0 = merit(F[r], C[r], lam_r, mu_r)
        ls = opt.line_search
        eps = torch.finfo(phi0.dtype).eps
        alpha = torch.ones_like(phi0)
        accepted = torch.zeros_like(phi0, dtype=torch.bool)
        x_r = st.x[r]
        new_x = x_r.clone()
        for _ in range(ls.max_steps):
            t = (~accepted).nonzero().squeeze(1)
            if t.numel() == 0:
                break
            trial = x_r[t] + alpha[t, None] * dx[t]
            Ft, Ct = tr.objective_and_constraints(dr.take(t), trial)
            phit = merit(Ft, Ct, lam_r[t], mu_r[t])
            # accept decreases predicted below rounding level if the merit does not rise beyond it
            noise = 10 * eps * torch.clamp(phi0[t].abs(), min=1.0)
            flat = (alpha[t] * slope[t]).abs() <= noise
            ok = torch.isfinite(phit) & (
                (phit <= phi0[t] + ls.armijo * alpha[t] * slope[t]) | (flat & (phit <= phi0[t] + noise))
            )
            acc = t[ok]
            new_x[acc] = trial[ok]
            accepted[acc] = True
            alpha[t[~ok]] *= ls.shrink
        st.x[r] = new_x
        st.step_length[r] = torch.where(accepted, alpha, torch.zeros_like(alpha))
        st.failures[r] = torch.where(accepted, 0, st.failures[r] + 1)
        stalled = r[st.failures[r] >= self.stall_after]
        st.status[stalled] = int(Status.STALLED)
        # a failed line search asks for a larger shift next time (more gradient-like steps)
        st.shift[r] = torch.where(accepted, st.shift[r], torch.clamp(st.shift[r] * 100, min=1e-4))
        st.iterations[r] += 1
        return st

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
            multipliers: ``(B, m)`` starting multipliers; default zero.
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
        st = self.initial_state(tr, data, finite, x0, lam0)
        for _ in range(self.max_iterations + 1):
            running = (st.status == Status.RUNNING).nonzero().squeeze(1)
            if running.numel() == 0:
                break
            sub = st.take(running)
            limit = sub.iterations >= self.max_iterations
            new = self.step(tr, data.take(running), sub)
            # elements at the iteration limit were evaluated once more above; mark them now
            new.status[limit & (new.status == Status.RUNNING)] = int(Status.MAX_ITERATIONS)
            new.x[limit] = sub.x[limit]
            st.put(running, new)
        st.status[st.status == Status.RUNNING] = int(Status.MAX_ITERATIONS)
        return self._finish(tr, problems, data, st, time.perf_counter() - start, throw)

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

    def _finish(self, tr, problems, data, st: SolverState, wall: float, throw: bool) -> Solution:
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
            # judge minimality only for converged elements, relative to the reduced Hessian's scale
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
            wall_time=wall,
            data=data,
        )
        if throw:
            sol.error_if_failed()
        return sol


def least_squares_multipliers(grad: torch.Tensor, J: torch.Tensor):
    """Multipliers minimising ``|grad + J^T lam|`` and the resulting ``inf``-norm stationarity."""
    with lapack_threads():
        G = J @ J.mT
        L, info = torch.linalg.cholesky_ex(G)
        rhs = -(J @ grad[:, :, None])
        lam = torch.cholesky_solve(rhs, L)[..., 0]
    stat = (grad + (J.mT @ lam[:, :, None])[..., 0]).abs().amax(dim=1)
    stat = torch.where(info == 0, stat, torch.full_like(stat, float("inf")))
    return lam, stat


def Derivatives_take(d, idx):
    """Sub-batch of a :class:`~torch_effort.transcription.Derivatives`."""
    return type(d)(**{k: v[idx] for k, v in d.__dict__.items()})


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
