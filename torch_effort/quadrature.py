"""Quadrature rules on the normalised interval ``s in [0, 1]``.

A rule gives nodes ``s_j`` and weights ``w_j`` with ``sum w_j = 1``; an integral over
``[t0, t1]`` is ``T * sum_j w_j f(s_j)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = [
    "Quadrature",
    "GaussLegendre",
    "MappedGaussLegendre",
    "Simpson",
    "default_quadrature",
    "converged_quadrature",
]


class Quadrature:
    """Base class: subclasses implement :meth:`nodes_and_weights`."""

    def nodes_and_weights(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def n_nodes(self) -> int:
        return len(self.nodes_and_weights()[0])


@dataclass(frozen=True)
class GaussLegendre(Quadrature):
    """Gauss-Legendre rule with ``n_nodes`` nodes on ``[0, 1]`` (exact for degree ``2n - 1``)."""

    nodes: int

    def __post_init__(self) -> None:
        if int(self.nodes) < 1:
            raise ValueError(f"GaussLegendre.nodes: expected an integer >= 1, got {self.nodes!r}")

    def nodes_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        s, w = _gauss_legendre(int(self.nodes))
        return s.copy(), w.copy()

    @property
    def n_nodes(self) -> int:  # without computing the nodes (O(n^3))
        return int(self.nodes)


# above this many nodes the rule comes from Newton's method on the three-term recurrence (O(n^2)
# time, O(n) memory) instead of numpy's companion-matrix eigenvalues (O(n^3) time, O(n^2) memory:
# 0.3 s at 816 nodes, tens of seconds at the 6416 of the converged rule for N_p = 800)
_EIGEN_LIMIT = 1000


@lru_cache(maxsize=32)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights on ``[0, 1]``, computed once per ``n``."""
    x, w = np.polynomial.legendre.leggauss(n) if n <= _EIGEN_LIMIT else _legendre_newton(n)
    return (x + 1.0) / 2.0, w / 2.0


def _legendre_newton(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on ``[-1, 1]`` by Newton's method from Tricomi's asymptotic
    guesses, P_n and P_n' by the three-term recurrence, vectorised over the nodes of one half (the
    rule is symmetric). Converges to rounding in a few steps for every ``n``."""
    m = (n + 1) // 2
    k = np.arange(1, m + 1, dtype=np.float64)
    theta = np.pi * (4 * k - 1) / (4 * n + 2)
    x = (1 - (n - 1) / (8.0 * n**3) - (39 - 28 / np.sin(theta) ** 2) / (384.0 * n**4)) * np.cos(theta)
    for _ in range(100):
        p0, p1 = np.ones_like(x), x.copy()
        for j in range(2, n + 1):
            p0, p1 = p1, ((2 * j - 1) * x * p1 - (j - 1) * p0) / j
        dp = n * (x * p1 - p0) / (x * x - 1)
        dx = p1 / dp
        x = x - dx
        if np.max(np.abs(dx)) <= 4 * np.finfo(np.float64).eps:
            break
    p0, p1 = np.ones_like(x), x.copy()
    for j in range(2, n + 1):
        p0, p1 = p1, ((2 * j - 1) * x * p1 - (j - 1) * p0) / j
    dp = n * (x * p1 - p0) / (x * x - 1)
    w = 2 / ((1 - x * x) * dp * dp)
    # x is decreasing from near 1; mirror it (the middle node of an odd rule is 0 exactly)
    if n % 2:
        x[-1] = 0.0
    nodes = np.concatenate([-x, x[::-1][n % 2 :]])
    weights = np.concatenate([w, w[::-1][n % 2 :]])
    return nodes, weights


@dataclass(frozen=True)
class Simpson(Quadrature):
    """Composite Simpson rule with an even number of equal ``intervals``.

    The paper's published code uses ``2 * N_a`` intervals; that reproduces its numbers but does not
    resolve the effort integrand (see README). Keep it for reproduction only.
    """

    intervals: int

    def __post_init__(self) -> None:
        n = self.intervals
        if int(n) != n or n < 2 or n % 2:
            raise ValueError(f"Simpson.intervals: expected an even integer >= 2, got {n!r}")

    def nodes_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(self.intervals)
        s = np.linspace(0.0, 1.0, n + 1)
        w = np.ones(n + 1)
        w[1:-1:2] = 4.0
        w[2:-1:2] = 2.0
        return s, w / (3.0 * n)

    @property
    def n_nodes(self) -> int:
        return int(self.intervals) + 1


def default_quadrature(n_passive_modes: int, n_active_modes: int) -> GaussLegendre:
    """The default rule: Gauss-Legendre with ``2 (max(N_p, N_a) + 2)`` nodes.

    Measured: re-evaluating with 4x the nodes changes the effort by <= 1e-8 relative on toy 2 and the
    lazy monkey (tests/test_quadrature.py checks it).
    """
    return GaussLegendre(2 * (max(n_passive_modes, n_active_modes) + 2))


def converged_quadrature(n_passive_modes: int, n_active_modes: int) -> GaussLegendre:
    """A rule 4x finer than :func:`default_quadrature`, used to report converged efforts."""
    return GaussLegendre(4 * default_quadrature(n_passive_modes, n_active_modes).nodes)


@dataclass(frozen=True)
class MappedGaussLegendre(Quadrature):
    """Gauss-Legendre with ``nodes`` nodes in the angle variable ``tau`` of ``s = (1 - cos(pi tau)) / 2``.

    Nodes ``s_j = sin^2(pi tau_j / 2)``, weights ``w_j (pi / 2) sin(pi tau_j)`` (the Jacobian
    ``ds/dtau``): exponentially convergent for integrands analytic in ``tau``, such as the effort of a
    motion that leaves rest with ``v ~ sqrt(t - t0)`` (:class:`~torch_effort.basis.Chebyshev`), where a
    rule in ``s`` converges only algebraically.
    """

    nodes: int

    def __post_init__(self) -> None:
        if int(self.nodes) < 1:
            raise ValueError(f"MappedGaussLegendre.nodes: expected an integer >= 1, got {self.nodes!r}")

    def nodes_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        tau, w = _gauss_legendre(int(self.nodes))
        return np.sin(tau * (np.pi / 2)) ** 2, w * (np.pi / 2) * np.sin(np.pi * tau)

    @property
    def n_nodes(self) -> int:
        return int(self.nodes)
