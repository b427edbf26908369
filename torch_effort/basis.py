"""Appendix A trajectory basis.

Every coordinate ``x`` (passive or active) is written on ``[t0, t1]`` in normalised time
``s = (t - t0) / T`` with ``T = t1 - t0`` as (Eq. A1, with ``omega = pi`` in ``s`` units)::

    x(s) = a0 + a1 cos(pi s) + a2 sin(pi s / 2) + a3 cos(pi s / 2)
           + sin(pi s) * sum_k b_k sin(k pi s),        k = 1 .. N

The first line carries the boundary values and velocities exactly; every ``b_k`` term has zero
value and zero first derivative at both ends, so the boundary conditions hold for any coefficients.
Physical derivatives are ``d/dt = (1/T) d/ds``.

The trajectory is linear in the coefficients: at a set of nodes ``s_j`` the values and first two
derivatives are ``fixed(s_j) + Phi_r(s_j) @ b`` with fixed matrices ``Phi_r`` (``r = 0, 1, 2``). The
whole solver is built on this factorisation.
"""

from __future__ import annotations

import math

import torch

__all__ = ["mode_matrices", "boundary_matrices", "boundary_coefficients"]


def mode_matrices(s: torch.Tensor, n_modes: int) -> torch.Tensor:
    """Values and first two ``s``-derivatives of the ``b_k`` modes at nodes ``s``.

    Args:
        s: ``(N,)`` normalised times in ``[0, 1]``.
        n_modes: number of modes ``K``.

    Returns:
        ``(N, 3, K)`` tensor: ``[:, r, k-1]`` is the ``r``-th ``s``-derivative of
        ``sin(pi s) sin(k pi s)`` (Eqs. A2-A4 with ``omega = pi``).
    """
    k = torch.arange(1, n_modes + 1, dtype=s.dtype, device=s.device)
    ps = math.pi * s[:, None]
    kps = k[None, :] * ps
    sin1, cos1 = torch.sin(ps), torch.cos(ps)
    sink, cosk = torch.sin(kps), torch.cos(kps)
    pi = math.pi
    phi0 = sin1 * sink
    phi1 = pi * cos1 * sink + k * pi * sin1 * cosk
    phi2 = 2 * k * pi**2 * cos1 * cosk - (1 + k**2) * pi**2 * sin1 * sink
    return torch.stack([phi0, phi1, phi2], dim=1)


def boundary_matrices(s: torch.Tensor) -> torch.Tensor:
    """Values and ``s``-derivatives of the four boundary functions of Eq. A1.

    Returns:
        ``(N, 3, 4)``: functions ``1, cos(pi s), sin(pi s/2), cos(pi s/2)``.
    """
    pi = math.pi
    ps = pi * s
    one = torch.ones_like(s)
    zero = torch.zeros_like(s)
    f0 = torch.stack([one, torch.cos(ps), torch.sin(ps / 2), torch.cos(ps / 2)], dim=-1)
    f1 = torch.stack([zero, -pi * torch.sin(ps), pi / 2 * torch.cos(ps / 2), -pi / 2 * torch.sin(ps / 2)], dim=-1)
    f2 = torch.stack(
        [zero, -(pi**2) * torch.cos(ps), -(pi**2) / 4 * torch.sin(ps / 2), -(pi**2) / 4 * torch.cos(ps / 2)], dim=-1
    )
    return torch.stack([f0, f1, f2], dim=1)


def boundary_coefficients(
    x0: torch.Tensor, x1: torch.Tensor, v0: torch.Tensor, v1: torch.Tensor, duration: torch.Tensor
) -> torch.Tensor:
    """Coefficients ``a0..a3`` of Eq. A1 for given boundary values and physical velocities.

    Args:
        x0, x1, v0, v1: ``(B, D)`` start/end values and start/end velocities (per unit time).
        duration: ``(B,)`` ``T = t1 - t0``.

    Returns:
        ``(B, 4, D)`` coefficients, in the order of :func:`boundary_matrices`.
    """
    # velocities in s units: dx/ds = T dx/dt
    u0 = v0 * duration[:, None]
    u1 = v1 * duration[:, None]
    pi = math.pi
    a0 = (x0 + x1) / 2 + (u1 - u0) / pi
    a1 = (x0 - x1) / 2 + (u0 + u1) / pi
    a2 = 2 * u0 / pi
    a3 = -2 * u1 / pi
    return torch.stack([a0, a1, a2, a3], dim=1)
