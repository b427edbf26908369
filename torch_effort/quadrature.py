"""Quadrature rules on the normalised interval ``s in [0, 1]``.

A rule gives nodes ``s_j`` and weights ``w_j`` with ``sum w_j = 1``; an integral over
``[t0, t1]`` is ``T * sum_j w_j f(s_j)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Quadrature", "GaussLegendre", "Simpson", "default_quadrature", "converged_quadrature"]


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


@lru_cache(maxsize=32)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights on ``[0, 1]``, computed once per ``n`` (``leggauss`` is O(n^3): 0.3 s at 816)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return (x + 1.0) / 2.0, w / 2.0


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
