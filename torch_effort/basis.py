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

from torch_effort.quadrature import (
    GaussLegendre,
    MappedGaussLegendre,
    Quadrature,
    converged_quadrature,
    default_quadrature,
)

__all__ = [
    "Basis",
    "AppendixA",
    "Chebyshev",
    "make_basis",
    "BASES",
    "angle_of",
    "time_of",
    "mode_matrices",
    "boundary_matrices",
    "boundary_coefficients",
]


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

    def rule(self, nodes: int) -> Quadrature:  # pragma: no cover - interface
        """The basis's Gauss-Legendre family with ``nodes`` nodes (the kind of its default rule)."""
        raise NotImplementedError

    def collocation_nodes(self, n: int) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def collocation_matrices(self, s: torch.Tensor, n_modes: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mode and boundary matrices at the collocation times ``s`` of :meth:`collocation_nodes`, and
        ``(N,)`` flags of the nodes whose second row is not an acceleration but the amplitude of an
        acceleration unbounded at a rest end (``lim (s-distance to the end) x_ss``, see
        :class:`Chebyshev`); where set, the transcription imposes ``A_p`` without its acceleration-free
        part there (its limit times that distance), which keeps the passive force finite at the end.
        Default: the plain matrices, no flags."""
        flags = torch.zeros(s.shape[0], dtype=torch.bool, device=s.device)
        return self.mode_matrices(s, n_modes), self.boundary_matrices(s), flags

    def grid_variable(self, s: torch.Tensor) -> torch.Tensor:
        """The variable ``g`` in which this basis's motions are smooth, as a function of ``s``
        (``s`` itself for a basis smooth in time); grids for checks and plots are even in ``g``."""
        return s

    def grid_time(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(s, ds/dg)`` at grid-variable values ``g`` (the inverse of :meth:`grid_variable`)."""
        return g, torch.ones_like(g)

    def dense_grid(self, n: int, *, dtype=torch.float64, device=None) -> torch.Tensor:
        """``(n + 1,)`` normalised times even in :meth:`grid_variable`: both ends and ``n`` intervals, or,
        for a basis whose second derivatives are unbounded at the ends, the midpoints of ``n + 1``
        equal intervals."""
        g = torch.linspace(0.0, 1.0, n + 1, dtype=dtype, device=device)
        return self.grid_time(g)[0]

    #: the smallest grid-variable distance from an end at which second derivatives are evaluated (0:
    #: they are finite at the ends themselves)
    end_margin: float = 0.0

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

    def rule(self, nodes: int) -> GaussLegendre:
        return GaussLegendre(nodes)

    def collocation_nodes(self, n: int) -> np.ndarray:
        return np.linspace(0.0, 1.0, n)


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


# ---- the mapped Chebyshev basis ----------------------------------------------------------------
def angle_of(s: torch.Tensor) -> torch.Tensor:
    """The angle variable ``tau in [0, 1]`` of ``s = (1 - cos(pi tau)) / 2``, accurate at both ends
    (``tau = (2 / pi) atan2(sqrt(s), sqrt(1 - s))``)."""
    return torch.atan2(torch.sqrt(s.clamp(0.0, 1.0)), torch.sqrt((1.0 - s).clamp(0.0, 1.0))) * (2.0 / math.pi)


def time_of(tau: np.ndarray | torch.Tensor):
    """``s = sin^2(pi tau / 2)`` (numpy or torch), the inverse of :func:`angle_of`."""
    if isinstance(tau, torch.Tensor):
        return torch.sin(tau * (math.pi / 2)) ** 2
    return np.sin(np.asarray(tau) * (np.pi / 2)) ** 2


def _gauss_rule(n: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Gauss-Legendre nodes and weights on ``[0, 1]`` as tensors like ``like``."""
    from torch_effort.quadrature import _gauss_legendre

    x, w = _gauss_legendre(n)
    return torch.as_tensor(x, dtype=like.dtype, device=like.device), torch.as_tensor(
        w, dtype=like.dtype, device=like.device
    )


# Chebyshev terms beyond a mode's own degree in the series of its position: the position is the
# integral of the velocity polynomial times ds/dtau = (pi / 2) sin(pi tau), whose Chebyshev
# coefficients in z fall like (pi / 4)^m / m! (below 1e-18 from m = 18)
_POSITION_EXTRA_TERMS = 24


class Chebyshev(Basis):
    """Chebyshev velocity modes in the angle variable of the time map ``s = (1 - cos(pi tau)) / 2``.

    With ``z = 2 tau - 1`` and ``u = T dx/dt`` (the velocity in ``s`` units), every coordinate's
    velocity is::

        u = u0 (1 - s) + u1 s + c (1 - z^2)  +  sum_k b_k (1 - z^2) (T_k(z) - beta_k),   k = 1 .. N

    and its position ``x = x0 + integral_0^s u ds``. ``c = (x1 - x0 - (u0 + u1) / 2) / I_0`` with
    ``I_0 = integral_0^1 (1 - z^2) ds = 8 / pi^2`` carries the displacement, ``beta_k`` makes each mode's
    displacement zero (``beta_k = 0`` for odd ``k``, by symmetry), so the boundary positions and
    velocities hold for any coefficients. With ``z = cos(theta)`` the velocity modes are
    ``sin^2(theta) (cos(k theta) - beta_k)``, their ``s``-acceleration ``(du/dtau) / (ds/dtau)``; the
    mode positions, integrals of entire functions, are Chebyshev series ``sum_j C_kj cos(j theta)``
    whose coefficients are computed once (:meth:`position_coefficients`, to rounding).

    Why: with finite power a least-effort motion leaves and reaches rest with ``v ~ sqrt(t - t0)``
    (toy 1 in closed form, :mod:`torch_effort.reference.closed_form`), which no series smooth in
    ``t`` represents well (the Appendix A basis converges at first order). Under the map
    ``sqrt(t - t0) = sqrt(T) sin(pi tau / 2)`` is analytic in ``tau``, and so is the whole motion,
    expanded in half powers of ``t - t0`` and ``t1 - t``: a Chebyshev series in ``tau`` converges
    exponentially. Such a motion's acceleration (and force) is unbounded at a rest end, ``~ 1 /
    sqrt(t - t0)``, while its power stays finite: :meth:`mode_matrices` and :meth:`boundary_matrices`
    give NaN for the second derivative at ``s = 0`` and ``s = 1`` themselves, and exact positions and
    velocities there.

    Defaults, chosen by measurement (docs/basis.md): ``N_p = 4 N_a`` (the dense passive residual falls
    to ~1e-11 by ``N_a = 16-24`` on the short reference motions; ``N_p = N_a`` and ``2 N_a`` leave
    1e-3 .. 1e-6), Gauss-Legendre effort quadrature in ``tau``
    (:class:`~torch_effort.quadrature.MappedGaussLegendre`) with ``2 (max(N_p, N_a) + 6)`` nodes,
    collocation of Eq. 18 at both ends (:meth:`collocation_matrices`) and the ``N_p`` Chebyshev-Gauss
    points in ``tau`` between them.

    Where it is the better basis, and where not (docs/basis.md): motions of a few seconds without
    many oscillations converge exponentially (toy 1 to rounding at ``N_a = 6``; the physics between
    the nodes to 1e-11 on toy 2, the cart-pole at rest, moving and with friction), but a polynomial in
    ``tau`` spends its resolution near the ends: long oscillatory motions (the monkey's T = 60
    hand-stand, a 3-link chain over T = 20) need several times the modes of Appendix A, and from zero
    coefficients the chain's solves end in spurious points that obey Newton only at the nodes. And
    wherever an active velocity passes through zero inside the interval, a least-effort motion has
    the same ``sqrt`` behaviour there (the paper, end of section XI), which no global basis
    represents: efforts then converge algebraically in either basis.
    """

    name = "chebyshev"
    n_boundary = 4
    # tau from an end where the re-simulation of the passive equations evaluates the prescribed active
    # motion (its acceleration is unbounded at a rest end; 1e-6 in tau is t - t0 = 2.5e-12 T)
    end_margin = 1e-6

    def grid_variable(self, s: torch.Tensor) -> torch.Tensor:
        return angle_of(s)

    def grid_time(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return time_of(g), self._jacobian(g)[0]

    def dense_grid(self, n: int, *, dtype=torch.float64, device=None) -> torch.Tensor:
        g = (torch.arange(n + 1, dtype=dtype, device=device) + 0.5) / (n + 1)
        return time_of(g)

    @staticmethod
    def _jacobian(tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``ds/dtau``, ``d2s/dtau2`` and where they vanish (the ends), accurate near ``tau = 1`` too."""
        near = torch.minimum(tau, 1 - tau)
        st = (math.pi / 2) * torch.sin(math.pi * near)
        stt = (math.pi**2 / 2) * torch.cos(math.pi * tau)
        return st, stt, near == 0

    @staticmethod
    def _theta(tau: torch.Tensor) -> torch.Tensor:
        """``theta = arccos(2 tau - 1)`` in ``[0, pi]``, accurate at both ends."""
        return 2 * torch.atan2(torch.sqrt((1 - tau).clamp(min=0.0)), torch.sqrt(tau.clamp(min=0.0)))

    def displacements(self, n_modes: int, *, dtype=torch.float64, device=None) -> torch.Tensor:
        """``(n_modes,)`` ``beta_k = I_k / I_0``, ``I_k = integral_0^1 (1 - z^2) T_k(z) ds`` (``k = 1 ..
        n_modes``; zero for odd ``k``): the constants that give every mode zero displacement."""
        cache = self.__dict__.setdefault("_displacements", {})
        if n_modes not in cache:
            x, w = _gauss_rule(n_modes // 2 + 40, torch.empty(0, dtype=torch.float64))
            theta = self._theta(x)
            k = torch.arange(n_modes + 1, dtype=torch.float64)
            weight = w * torch.sin(theta) ** 2 * (math.pi / 2) * torch.sin(math.pi * x)
            moments = weight @ torch.cos(theta[:, None] * k[None, :])
            beta = moments[1:] / moments[0]
            beta[0::2] = 0.0  # odd k (index k - 1 even): zero by symmetry, exactly
            cache[n_modes] = beta
        return cache[n_modes].to(dtype=dtype, device=device)

    def _velocity_modes(self, tau: torch.Tensor, n_modes: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(u, du/dtau)`` of modes ``k = 1 .. n_modes``, each ``(N, n_modes)``."""
        theta = self._theta(tau)
        k = torch.arange(1, n_modes + 1, dtype=tau.dtype, device=tau.device)
        ktheta = theta[:, None] * k[None, :]
        cos, sin = torch.cos(theta)[:, None], torch.sin(theta)[:, None]
        T = torch.cos(ktheta) - self.displacements(n_modes, dtype=tau.dtype, device=tau.device)
        u = sin * sin * T
        # d/dtau = 2 d/dz; d/dz [(1 - z^2) T_k] = -2 z T_k + k sin(theta) sin(k theta)
        du = 2 * (-2 * cos * T + k * sin * torch.sin(ktheta))
        return u, du

    def position_coefficients(self, n_modes: int, *, dtype=torch.float64, device=None) -> torch.Tensor:
        """``(J, n_modes)`` Chebyshev coefficients of the mode positions, ``x_k(tau) = sum_j C_jk cos(j theta)``
        with ``J = n_modes + 26``, computed once per ``n_modes`` in float64: the positions integrated
        by Gauss-Legendre at ``J`` Chebyshev points, then transformed exactly (a discrete cosine transform)."""
        cache = self.__dict__.setdefault("_position_coefficients", {})
        if n_modes not in cache:
            J = n_modes + 2 + _POSITION_EXTRA_TERMS
            theta = (torch.arange(J, dtype=torch.float64) + 0.5) * (math.pi / J)  # Chebyshev-Gauss points
            tau = (1 + torch.cos(theta)) / 2
            values = self._integrated_positions(tau, n_modes)  # (J, K)
            j = torch.arange(J, dtype=torch.float64)
            basis = torch.cos(theta[:, None] * j[None, :])  # (J points, J terms), orthogonal columns
            scale = torch.full((J,), 2.0 / J, dtype=torch.float64)
            scale[0] = 1.0 / J
            cache[n_modes] = (basis.T @ values) * scale[:, None]
        return cache[n_modes].to(dtype=dtype, device=device)

    def _integrated_positions(self, tau: torch.Tensor, n_modes: int) -> torch.Tensor:
        """``(N, n_modes)`` ``integral_0^tau u ds`` by Gauss-Legendre on the shorter of ``[0, tau]`` and
        ``[tau, 1]`` (a mode's whole integral is zero): exact to rounding for these entire integrands."""
        x, w = _gauss_rule(n_modes // 2 + 24, tau)
        upper = tau > 0.5
        a = torch.where(upper, tau, torch.zeros_like(tau))
        length = torch.where(upper, 1 - tau, tau)
        sub = (a[:, None] + length[:, None] * x[None, :]).reshape(-1)
        u, _ = self._velocity_modes(sub, n_modes)
        values = (u * self._jacobian(sub)[0][:, None]).reshape(tau.shape[0], x.shape[0], n_modes)
        integral = length[:, None] * torch.einsum("q,nqk->nk", w, values)
        return torch.where(upper[:, None], -integral, integral)

    def mode_matrices(self, s: torch.Tensor, n_modes: int) -> torch.Tensor:
        tau = angle_of(s)
        u, du = self._velocity_modes(tau, n_modes)
        st, _, end = self._jacobian(tau)
        safe = torch.where(end, torch.ones_like(st), st)
        acceleration = torch.where(end[:, None], math.nan, du / safe[:, None])
        C = self.position_coefficients(n_modes, dtype=s.dtype, device=s.device)
        j = torch.arange(C.shape[0], dtype=s.dtype, device=s.device)
        position = torch.cos(self._theta(tau)[:, None] * j[None, :]) @ C
        return torch.stack([position, u, acceleration], dim=1)

    def boundary_matrices(self, s: torch.Tensor) -> torch.Tensor:
        tau = angle_of(s)
        one, zero = torch.ones_like(s), torch.zeros_like(s)
        st, _, end = self._jacobian(tau)
        pi = math.pi
        e = 4 * tau * (1 - tau)
        # integral_0^tau (1 - z^2) ds, by parts: g = 4 t (1 - t), F = -g cos/2 + g' sin/(2 pi) - 4 cos/pi^2
        cos, sin = torch.cos(pi * tau), torch.sin(pi * tau)
        shape = -0.5 * e * cos + (4 - 8 * tau) * sin / (2 * pi) + (4 / pi**2) * (1 - cos)
        i0 = 8 / pi**2
        safe = torch.where(end, torch.ones_like(st), st)
        de = torch.where(end, math.nan, 4 * (1 - 2 * tau) / safe)
        f0 = torch.stack([one, s - s * s / 2, s * s / 2, shape / i0], dim=-1)
        f1 = torch.stack([zero, 1 - s, s, e / i0], dim=-1)
        f2 = torch.stack([zero, -one, one, de / i0], dim=-1)
        return torch.stack([f0, f1, f2], dim=1)

    def boundary_coefficients(self, x0, x1, v0, v1, duration) -> torch.Tensor:
        T = duration[:, None]
        u0, u1 = v0 * T, v1 * T
        return torch.stack([x0, u0, u1, x1 - x0 - (u0 + u1) / 2], dim=1)

    def default_passive_modes(self, n_active_modes: int) -> int:
        return 4 * int(n_active_modes)

    def default_quadrature(self, n_passive_modes: int, n_active_modes: int) -> Quadrature:
        return MappedGaussLegendre(2 * (max(n_passive_modes, n_active_modes) + 6))

    def converged_quadrature(self, n_passive_modes: int, n_active_modes: int) -> Quadrature:
        return MappedGaussLegendre(4 * self.default_quadrature(n_passive_modes, n_active_modes).nodes)

    def rule(self, nodes: int) -> MappedGaussLegendre:
        return MappedGaussLegendre(nodes)

    def collocation_nodes(self, n: int) -> np.ndarray:
        """Both ends (where the passive force must stay finite: :meth:`collocation_matrices`) and the
        ``n - 2`` Chebyshev-Gauss points in ``tau`` between them."""
        if n < 2:
            raise ValueError(f"collocation_nodes: expected n >= 2, got {n}")
        m = n - 2
        z = np.cos((2 * np.arange(m)[::-1] + 1) * np.pi / (2 * m)) if m else np.zeros(0)
        return np.concatenate([[0.0], time_of((z + 1) / 2), [1.0]])

    def collocation_matrices(self, s: torch.Tensor, n_modes: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """At an end the acceleration of a least-effort motion from rest is unbounded, ``x_ss ~ a / d``
        with ``d`` the ``tau``-distance to the end, and ``A_p = M_p(Q) Q_ss + h(Q, Q_s)`` with it; a
        finite passive force there needs ``M_p(Q_end) a = 0``. At the end nodes the second row is that
        amplitude, ``a = lim d x_ss = (2 / pi^2) du/dtau``."""
        phi = self.mode_matrices(s, n_modes)
        psi = self.boundary_matrices(s)
        tau = angle_of(s)
        ends = (tau == 0) | (tau == 1)
        if bool(ends.any()):
            _, du = self._velocity_modes(tau[ends], n_modes)
            phi[ends, 2] = (2 / math.pi**2) * du
            e_tau = 4 * (1 - 2 * tau[ends])  # d/dtau (1 - z^2); the other boundary velocities are smooth in s
            zero = torch.zeros_like(e_tau)
            psi[ends, 2] = torch.stack([zero, zero, zero, (2 / math.pi**2) * e_tau / (8 / math.pi**2)], dim=-1)
        return phi, psi, ends


BASES: dict[str, type[Basis]] = {AppendixA.name: AppendixA, Chebyshev.name: Chebyshev}
