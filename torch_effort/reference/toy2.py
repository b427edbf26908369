"""Toy model 2 with ``Lambda`` eliminated (paper section XII): the least-effort ODE, a test oracle.

Derived here from ``psi = P^2 + Lambda A_1`` with the full power ``P = Qdot . A``: the two components
of Eq. 28 are::

    q:      2P k (qd - ad) + k Lambda - d/dt(2P A_1) + d^2/dt^2 [m (2P qd + Lambda)] = 0
    alpha: -2P k (qd - ad) - k Lambda - d/dt(2P A_2) + d^2/dt^2 [2 m P ad]        = 0

Their sum, integrated once, with ``Lambda`` from the second and Eqs. 53-54 on shell, is the first
integral::

    2 qd Pd + (m / k) [ d^2/dt^2 (ad Pd) - qdd Pdd ] = C                               (Eq. 59, corrected)

The paper prints ``-2 ad Pd`` where ``+2 qd Pd`` belongs (``form="printed"`` of
:class:`Toy2LeastEffort` keeps it, for the test that shows it cannot fit a variational solution). With
Eqs. 53-54 (``qdd = (k/m)(alpha - q)``, ``P = m ad (qdd + add)``) this is a first-order system in
``(q, qd, alpha, ad, P, Pd, Pdd)`` plus the constant ``C``: eight constants, for the eight boundary
conditions. It is singular where ``ad = 0``.
"""

from __future__ import annotations

import torch
from torch.func import jvp

__all__ = ["Toy2LeastEffort", "toy2_state_derivatives", "toy2_multiplier"]


def toy2_state_derivatives(z: torch.Tensor, m: torch.Tensor, k: torch.Tensor) -> dict[str, torch.Tensor]:
    """Accelerations and jerks of toy 2 on shell (Eqs. 53-54) from ``z = (q, qd, alpha, ad, P, Pd, Pdd, ...)``.

    Args:
        z: ``(..., >= 7)`` states.
        m, k: parameters broadcastable to ``z[..., 0]``.

    Returns:
        dict ``qdd``, ``add``, ``qddd``, ``addd`` (shape ``z[..., 0]``).
    """
    q, qd, a, ad, P, Pd = (z[..., i] for i in range(6))
    qdd = k / m * (a - q)
    add = P / (m * ad) - qdd
    qddd = k / m * (ad - qd)
    addd = Pd / (m * ad) - P * add / (m * ad**2) - qddd
    return {"qdd": qdd, "add": add, "qddd": qddd, "addd": addd}


class Toy2LeastEffort(torch.nn.Module):
    """Least-effort ODE of toy model 2 with ``Lambda`` eliminated (``f = P^2``), first-order form.

    State ``z = (q, qd, alpha, alpha_dot, P, P_dot, P_ddot, C, F)``, shape ``(B, 9)``: ``C`` is the
    first integral's constant (``dC/dt = 0``) and ``F`` accumulates the effort ``int P^2 dt``.

    Args:
        m, k: ``(B,)`` or scalar parameters.
        form: ``"corrected"`` (``+2 qd Pd``, derived in the module docstring) or ``"printed"`` (the
            paper's Eq. 59, ``-2 ad Pd``).

    Raises:
        ValueError: unknown ``form``.
    """

    def __init__(self, m: torch.Tensor | float = 1.0, k: torch.Tensor | float = 1.0, form: str = "corrected") -> None:
        super().__init__()
        if form not in ("corrected", "printed"):
            raise ValueError(f"form: expected 'corrected' or 'printed', got {form!r}")
        self.m = torch.as_tensor(m, dtype=torch.float64)
        self.k = torch.as_tensor(k, dtype=torch.float64)
        self.form = form

    def forward(self, t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        m, k = self.m, self.k
        q, qd, a, ad, P, Pd, Pdd, C = (z[..., i] for i in range(8))
        d = toy2_state_derivatives(z, m, k)
        drive = -2 * qd * Pd if self.form == "corrected" else 2 * ad * Pd
        # (ad Pd)'' = addd Pd + 2 add Pdd + ad Pddd, solved for Pddd from the first integral
        Pddd = (k / m * (C + drive) + d["qdd"] * Pdd - d["addd"] * Pd - 2 * d["add"] * Pdd) / ad
        zero = torch.zeros_like(q)
        return torch.stack([qd, d["qdd"], ad, d["add"], Pd, Pdd, Pddd, zero, P**2], dim=-1)


def toy2_multiplier(z: torch.Tensor, m: torch.Tensor, k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``Lambda`` and ``Lambda_dot`` of toy 2 along a corrected-form state (``f = P^2``, ``P = Qdot . A``).

    From the alpha component of Eq. 28: ``k [2P (qd - ad) + Lambda] = -d/dt(2P A_2) + m d^2/dt^2(2P ad)``
    with ``A_2 = m (add + qdd)`` on shell; ``Lambda_dot`` is its derivative along the ODE (a jvp).

    Args:
        z: ``(B, >= 8)`` corrected-form states of :class:`Toy2LeastEffort`.
        m, k: ``(B,)`` parameters.

    Returns:
        ``(Lambda, Lambda_dot)``, each ``(B,)``: the multiplier convention of ``psi = f + Lambda . A_p``.
    """
    ode = Toy2LeastEffort(m, k, "corrected")
    full = torch.cat([z[..., :8], torch.zeros_like(z[..., :1])], dim=-1)

    def lam(state):
        q, qd, a, ad, P, Pd, Pdd = (state[..., i] for i in range(7))
        d = toy2_state_derivatives(state, m, k)
        A2 = m * (d["add"] + d["qdd"])
        A2d = m * (d["addd"] + d["qddd"])
        d_PA2 = Pd * A2 + P * A2d
        dd_Pad = Pdd * ad + 2 * Pd * d["add"] + P * d["addd"]
        return (-2 * d_PA2 + 2 * m * dd_Pad) / k - 2 * P * (qd - ad)

    value, rate = jvp(lam, (full,), (ode(torch.zeros(()), full),))
    return value, rate
