"""Integrating a least-effort ODE from initial data, and fitting the initial data to a trajectory.

:func:`integrate` is ``odeint`` with the max norm over the batch; :func:`fit_initial_data` is a batched
Levenberg-Marquardt (:func:`levenberg_marquardt`) on the integrated trajectory, Jacobian by central
differences integrated as one batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torchdiffeq import odeint

from torch_effort._linalg import lapack_threads

__all__ = ["integrate", "levenberg_marquardt", "FitResult", "fit_initial_data"]


def _max_norm(e: torch.Tensor) -> torch.Tensor:
    return e.abs().max()


def integrate(
    rhs: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    z0: torch.Tensor,
    times: torch.Tensor,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
) -> torch.Tensor:
    """``odeint`` with the max norm over the batch (the worst row controls the step), no autograd.

    Args:
        rhs: ``rhs(t, z) -> dz/dt`` for ``z`` of shape ``(B, n)``.
        z0: ``(B, n)`` initial state.
        times: ``(N,)`` increasing output times, ``times[0]`` the initial time.

    Returns:
        ``(N, B, n)`` states.
    """
    with torch.no_grad(), lapack_threads():  # one intra-op thread: the ODE tensors are tiny
        return odeint(rhs, z0, times, rtol=rtol, atol=atol, method=method, options={"norm": _max_norm})


def levenberg_marquardt(
    residual_and_jacobian: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    theta: torch.Tensor,
    *,
    max_iterations: int = 40,
    tolerance: float = 1e-8,
    step_tolerance: float = 1e-9,
    damping: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Batched Levenberg-Marquardt (Marquardt's diagonal scaling), per-element damping.

    Args:
        residual_and_jacobian: ``theta (B, p) -> (r (B, M), J (B, M, p))``.
        theta: ``(B, p)`` start.
        max_iterations: outer iterations (each one residual-and-Jacobian evaluation).
        tolerance: stop an element when an accepted step lowers its cost by less than this fraction
            (residuals from an adaptive integrator carry noise of order rtol, so a tighter test only
            chases noise).
        step_tolerance: or when an accepted step is below this, relative to ``1 + |theta|``.
        damping: initial ``lambda``.

    Returns:
        ``(theta, r, iterations)``: the best parameters and their residuals.
    """
    r, J = residual_and_jacobian(theta)
    cost = (r**2).sum(1)
    lam = torch.full_like(cost, damping)
    active = torch.ones_like(cost, dtype=torch.bool)
    it = 0
    for it in range(1, max_iterations + 1):
        JTJ = J.mT @ J
        g = (J.mT @ r[..., None])[..., 0]
        scale = torch.diagonal(JTJ, dim1=1, dim2=2).clamp_min(1e-300)
        step = -torch.linalg.solve(JTJ + torch.diag_embed(lam[:, None] * scale), g)
        step = torch.where(active[:, None], step, torch.zeros_like(step))
        r_new, J_new = residual_and_jacobian(theta + step)
        cost_new = (r_new**2).sum(1)
        better = torch.isfinite(cost_new) & (cost_new < cost) & active
        decrease = torch.where(better, (cost - cost_new) / cost.clamp_min(1e-300), torch.zeros_like(cost))
        small = (step.abs() / (1 + theta.abs())).amax(dim=1) < step_tolerance
        theta = torch.where(better[:, None], theta + step, theta)
        r = torch.where(better[:, None], r_new, r)
        J = torch.where(better[:, None, None], J_new, J)
        cost = torch.where(better, cost_new, cost)
        lam = torch.where(better, lam / 3, lam * 4)
        active &= ~(better & ((decrease < tolerance) | small)) & (lam < 1e12)
        if not bool(active.any()):
            break
    return theta, r, it


@dataclass
class FitResult:
    """Result of :func:`fit_initial_data` (per element).

    Attributes:
        parameters: ``(B, p)`` fitted free initial data.
        initial_state: ``(B, n)`` the full initial state they give.
        trajectory: ``(N, B, n)`` the integrated fit at the sample times.
        max_error: ``(B,)`` largest ``|observed - target|`` over samples and observed components.
        iterations: Levenberg-Marquardt iterations.
    """

    parameters: torch.Tensor
    initial_state: torch.Tensor
    trajectory: torch.Tensor
    max_error: torch.Tensor
    iterations: int


def fit_initial_data(
    make_rhs: Callable[[torch.Tensor], Callable[[torch.Tensor, torch.Tensor], torch.Tensor]],
    build_state: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    observe: Callable[[torch.Tensor], torch.Tensor],
    times: torch.Tensor,
    target: torch.Tensor,
    guess: torch.Tensor,
    *,
    step: float = 1e-6,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
    max_iterations: int = 40,
) -> FitResult:
    """Least-squares fit of an ODE's free initial data so that its trajectory matches ``target``.

    The Jacobian is by central differences: the ``2 p + 1`` perturbed initial data of every element are
    integrated as one batch (one adaptive step sequence, so the differences are consistent).

    Args:
        make_rhs: ``index (R,) -> rhs(t, z)`` for ``R`` rows, row ``r`` belonging to element ``index[r]``
            (so per-element parameters can be expanded to the rows).
        build_state: ``(theta (R, p), index (R,)) -> z0 (R, n)``.
        observe: ``z (N, R, n) -> (N, R, c)`` observed components.
        times: ``(N,)`` increasing sample times, ``times[0]`` the initial time.
        target: ``(N, B, c)`` values to match.
        guess: ``(B, p)`` first estimate.
        step: relative central-difference step (``h = step * max(1, |theta|)``).
        rtol, atol, method: torchdiffeq settings.
        max_iterations: Levenberg-Marquardt iterations.

    Returns:
        :class:`FitResult`.
    """
    B, p = guess.shape
    eye = torch.eye(p, dtype=guess.dtype, device=guess.device)
    offsets = torch.cat([torch.zeros(1, p, dtype=guess.dtype, device=guess.device), eye, -eye])  # (2p + 1, p)
    index = torch.arange(B, device=guess.device).repeat_interleave(2 * p + 1)
    rhs_rows = make_rhs(index)
    opts = {"rtol": rtol, "atol": atol, "method": method}

    def trajectories(rows):
        try:
            return observe(integrate(rhs_rows, build_state(rows, index), times, rtol=rtol, atol=atol, method=method))
        except AssertionError:
            # torchdiffeq signals a step-size underflow (e.g. a trial step into a singularity of the ODE)
            # by an assert; redo element by element so one bad element cannot reject its neighbours' steps
            parts = []
            for b in range(B):
                sel = index == b
                try:
                    z = integrate(make_rhs(index[sel]), build_state(rows[sel], index[sel]), times, **opts)
                    parts.append(observe(z))
                except AssertionError:
                    parts.append(torch.full((len(times), int(sel.sum()), target.shape[-1]), math.inf).to(rows))
            return torch.cat(parts, dim=1)

    def residual_and_jacobian(theta):
        h = step * theta.abs().clamp_min(1.0)  # (B, p)
        rows = (theta[:, None, :] + offsets[None] * h[:, None, :]).reshape(-1, p)
        path = trajectories(rows)
        path = path.reshape(path.shape[0], B, 2 * p + 1, -1)  # (N, B, 2p+1, c)
        r = (path[:, :, 0] - target).permute(1, 0, 2).reshape(B, -1)
        diff = (path[:, :, 1 : p + 1] - path[:, :, p + 1 :]) / (2 * h[None, :, :, None])  # (N, B, p, c)
        J = diff.permute(1, 0, 3, 2).reshape(B, -1, p)
        return r, J

    theta, _, iterations = levenberg_marquardt(residual_and_jacobian, guess, max_iterations=max_iterations)
    own = torch.arange(B, device=guess.device)
    z0 = build_state(theta, own)
    trajectory = integrate(make_rhs(own), z0, times, rtol=rtol, atol=atol, method=method)
    error = (observe(trajectory) - target).abs().amax(dim=(0, 2))
    return FitResult(theta, z0, trajectory, error, iterations)
