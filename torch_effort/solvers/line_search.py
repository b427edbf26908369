"""Line searches shared by the methods: blocked batched backtracking and an Armijo search on the
augmented Lagrangian ``L_A(x, lambda; rho) = F + lambda . C + (rho / 2) |C|^2``."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["BacktrackingLineSearch", "backtrack", "merit", "merit_search", "rounding_level"]


@dataclass(frozen=True)
class BacktrackingLineSearch:
    """Backtracking options.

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


def rounding_level(value: torch.Tensor, factor: float = 10.0) -> torch.Tensor:
    """``(B,)`` the change of ``value`` that rounding can produce: ``factor * eps * max(1, |value|)``."""
    return factor * torch.finfo(value.dtype).eps * torch.clamp(value.abs(), min=1.0)


def backtrack(ls: BacktrackingLineSearch, todo: torch.Tensor, alpha: torch.Tensor, steps_left: int, trial_ok):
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


def merit(F: torch.Tensor, C: torch.Tensor, lam: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """``(B,)`` augmented Lagrangian ``F + lambda . C + (rho / 2) |C|^2``."""
    return F + (lam * C).sum(dim=1) + 0.5 * rho * (C * C).sum(dim=1)


def merit_search(ls: BacktrackingLineSearch, problem, x, dx, lam, dlam, rho, phi0, slope):
    """Backtracking on ``L_A(x + a dx, lam + a dlam; rho)`` from its value ``phi0`` and slope ``slope``.

    Returns ``(alpha, accepted, x_new)``; ``alpha`` is 0 where no step was accepted.
    """
    noise = rounding_level(phi0)

    def trial_ok(rows, a):
        trial = x[rows] + a[:, None] * dx[rows]
        Ft, Ct = problem.take(rows).values(trial)
        phit = merit(Ft, Ct, lam[rows] + a[:, None] * dlam[rows], rho[rows])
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
    rows, a, _ = backtrack(ls, everyone[~first], alpha, ls.max_steps - 1, trial_ok)
    accepted = first.clone()
    accepted[rows] = True
    alpha[rows] = a
    alpha = torch.where(accepted, alpha, torch.zeros_like(alpha))
    return alpha, accepted, x + alpha[:, None] * dx
