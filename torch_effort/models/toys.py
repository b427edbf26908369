"""The paper's toy models 1 (section XI) and 2 (section XII)."""

from __future__ import annotations

import torch

from torch_effort.model import LagrangianModel, Params

__all__ = ["FreeMass", "SpringMasses"]


class FreeMass(LagrangianModel):
    """Toy model 1: one actively controlled free point mass, ``T = m alpha_dot^2 / 2``, ``U = 0``.

    Coordinates: ``Q = (alpha,)`` (no passive coordinate). Parameter: ``m > 0``.
    """

    passive = ()
    active = ("alpha",)
    default_parameters = {"m": 1.0}
    parameter_domains = {"m": "positive"}

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        return 0.5 * p["m"] * (Qdot**2).sum()


class SpringMasses(LagrangianModel):
    """Toy model 2: two equal masses joined by a Hookean spring; ``q`` passive, ``alpha`` active.

    ``U = k (q - alpha)^2 / 2``, ``T = m (alpha_dot^2 + q_dot^2) / 2``. Coordinates ``Q = (q, alpha)``.
    Parameters: ``m > 0`` (a mass), ``k >= 0`` (``k < 0`` is a spring that pushes the masses apart
    ever harder; ``k = 0`` two free masses). ``power="paper"`` uses Eq. 54, ``P = m alpha_dot (q_ddot + alpha_ddot)``,
    which equals ``Qdot . A`` only where Lagrange's equation (Eq. 53) holds.
    """

    passive = ("q",)
    active = ("alpha",)
    default_parameters = {"m": 1.0, "k": 1.0}
    parameter_domains = {"m": "positive", "k": "nonnegative"}

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        return 0.5 * p["m"] * (Qdot**2).sum()

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        return 0.5 * p["k"] * (Q[0] - Q[1]) ** 2

    def paper_power(self, Q, Qdot, Qddot, A, p) -> torch.Tensor:  # Eq. 54
        return p["m"] * Qdot[1] * (Qddot[0] + Qddot[1])
