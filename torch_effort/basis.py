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
from typing import Any

import numpy as np
import torch

from torch_effort.quadrature import GaussLegendre, Quadrature, converged_quadrature, default_quadrature

__all__ = ["Basis", "AppendixA", "make_basis", "BASES", "mode_matrices", "boundary_matrices", "boundary_coefficients"]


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


class Basis:
    """A trajectory basis: how every coordinate is written on ``[t0, t1]`` in normalised time
    ``s = (t - t0) / T``, as fixed boundary functions carrying the boundary values and velocities plus
    modes that vanish with their first derivative at both ends (so any coefficients meet the boundary
    conditions).

    A basis supplies fixed matrices at nodes ``s_j``: :meth:`mode_matrices` ``(N, 3, K)`` and
    :meth:`boundary_matrices` ``(N, 3, n_boundary)``, the values and first two ``s``-derivatives, and
    :meth:`boundary_coefficients`; the transcription contracts them with coefficients. It also chooses
    its own default effort quadrature, the 4x finer rule that scores solutions, and the collocation
    times of Eq. 18.
    """

    name: str = ""
    n_boundary: int = 0

    def mode_matrices(self, s: torch.Tensor, n_modes: int) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def boundary_matrices(self, s: torch.Tensor) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def boundary_coefficients(self, x0, x1, v0, v1, duration) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def default_passive_modes(self, n_active_modes: int) -> int:  # pragma: no cover - interface
        raise NotImplementedError

    def default_quadrature(self, n_passive_modes: int, n_active_modes: int) -> Quadrature:  # pragma: no cover
        raise NotImplementedError

    def converged_quadrature(self, n_passive_modes: int, n_active_modes: int) -> Quadrature:  # pragma: no cover
        raise NotImplementedError

    def collocation_nodes(self, n: int) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """The record files carry: ``{"name": ...}``."""
        return {"name": self.name}

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Basis) and self.describe() == other.describe()

    def __hash__(self) -> int:
        return hash(self.name)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class AppendixA(Basis):
    """The paper's Appendix A basis (Eq. A1, module docstring): ``N_p = 10 N_a`` by default
    (section V.B), Gauss-Legendre effort quadrature in ``s`` with ``2 (max(N_p, N_a) + 2)`` nodes,
    collocation at ``N_p + 2`` equally spaced times including both ends."""

    name = "appendix_a"
    n_boundary = 4

    def mode_matrices(self, s: torch.Tensor, n_modes: int) -> torch.Tensor:
        return mode_matrices(s, n_modes)

    def boundary_matrices(self, s: torch.Tensor) -> torch.Tensor:
        return boundary_matrices(s)

    def boundary_coefficients(self, x0, x1, v0, v1, duration) -> torch.Tensor:
        return boundary_coefficients(x0, x1, v0, v1, duration)

    def default_passive_modes(self, n_active_modes: int) -> int:
        return 10 * int(n_active_modes)

    def default_quadrature(self, n_passive_modes: int, n_active_modes: int) -> GaussLegendre:
        return default_quadrature(n_passive_modes, n_active_modes)

    def converged_quadrature(self, n_passive_modes: int, n_active_modes: int) -> GaussLegendre:
        return converged_quadrature(n_passive_modes, n_active_modes)

    def collocation_nodes(self, n: int) -> np.ndarray:
        return np.linspace(0.0, 1.0, n)


BASES: dict[str, type[Basis]] = {AppendixA.name: AppendixA}


def make_basis(basis: str | Basis | dict | None) -> Basis:
    """A :class:`Basis` from its name, its record (:meth:`Basis.describe`) or itself; ``None`` is the default.

    Raises:
        ValueError: an unknown name or something that is not a basis.
    """
    if basis is None:
        return AppendixA()
    if isinstance(basis, Basis):
        return basis
    if isinstance(basis, dict):
        basis = basis.get("name")
    if isinstance(basis, str) and basis in BASES:
        return BASES[basis]()
    raise ValueError(f"basis: expected one of {sorted(BASES)} or a Basis, got {basis!r}")
