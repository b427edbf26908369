"""Toy model 1 in closed form (paper section XI, Eqs. 40-44): a test oracle.

:func:`toy1_rest_to_rest` is the arch between the stationary points of Fig. 2, for ``f = P^2`` and a
move of length ``D`` in time ``T`` from rest to rest. With ``tau = T / 4``, ``t_* = (t0 + t1) / 2``,
peak velocity ``c = 5 D / (4 T)`` and ``r = |t - t_*| / tau in [0, 2]``, Eq. 42 is the cubic
``z^3 - 3 z + r = 0`` in ``z = sqrt(1 - v/c)``, whose root in ``[0, 1]`` is
``z = 2 sin(arcsin(r / 2) / 3)``; Eq. 44 then gives
``alpha = (x0 + x1)/2 + sign(t - t_*) (c tau / 5) z (3 u^2 + 4 u + 8)`` with ``u = 1 - z^2``, and
``P = sign(t_* - t) m (2 c^2 / (3 tau)) z``. The effort is ``F* = (125/36) m^2 D^4 / T^5``
(:func:`toy1_effort`).
"""

from __future__ import annotations

import torch

__all__ = ["toy1_rest_to_rest", "toy1_effort"]


def toy1_rest_to_rest(
    t: torch.Tensor, t0: float, t1: float, x0: float, x1: float, m: float = 1.0
) -> dict[str, torch.Tensor]:
    """Closed-form least-effort rest-to-rest move of toy model 1 (``f = P^2``; Eqs. 40-44).

    Args:
        t: times in ``[t0, t1]`` (any shape); differentiable (autograd gives the derivatives).
        t0, t1: the interval.
        x0, x1: start and end positions (start and end velocities are zero).
        m: the mass.

    Returns:
        dict ``position``, ``velocity``, ``power`` (shape of ``t``); ``velocity`` is
        ``v ~ sqrt(t - t0)`` near the ends (unbounded acceleration, finite power).
    """
    T = t1 - t0
    D = x1 - x0
    tau = T / 4
    c = 5 * D / (4 * T)
    mid = (t0 + t1) / 2
    r = ((t - mid).abs() / tau).clamp(max=2.0)
    z = 2 * torch.sin(torch.arcsin(r / 2) / 3)
    u = 1 - z**2
    sign = torch.sign(t - mid)
    position = (x0 + x1) / 2 + sign * (c * tau / 5) * z * (3 * u**2 + 4 * u + 8)
    velocity = c * u
    power = -sign * m * (2 * c * abs(c) / (3 * tau)) * z
    return {"position": position, "velocity": velocity, "power": power}


def toy1_effort(t0: float, t1: float, x0: float, x1: float, m: float = 1.0) -> float:
    """``F* = (125/36) m^2 D^4 / T^5`` of :func:`toy1_rest_to_rest`."""
    return 125.0 / 36.0 * m**2 * (x1 - x0) ** 4 / (t1 - t0) ** 5
