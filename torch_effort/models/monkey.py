"""The lazy monkey (section XIII) in the paper's scaled units (Eqs. 66-67)."""

from __future__ import annotations

import torch

from torch_effort.model import LagrangianModel, Params

__all__ = ["LazyMonkey"]


class LazyMonkey(LagrangianModel):
    """Two equal uniform rods; ``q`` (passive) is the upper rod's angle from the downward vertical,
    ``alpha`` (active) the hinge angle between the rods.

    Scaled units: energy in ``m g r / 2``, time in ``sqrt(r / 3g)``::

        U = -3 cos q - cos(q + alpha)                                             (Eq. 66)
        T = 5 qd^2 + 2 qd ad + ad^2 + 3 qd (qd + ad) cos alpha                    (Eq. 67)

    This is :class:`~torch_effort.models.HangingChain` with two links, ``r = 1``, ``m = 6``,
    ``g = 1/3``. ``power="paper"`` uses Eq. 69, ``P = alpha_dot A_2``, with ``A_2`` from autograd (the
    printed Eq. 68 has ``alpha_ddot`` where ``2 alpha_ddot`` belongs in ``A_2``).
    """

    passive = ("q",)
    active = ("alpha",)
    default_parameters: dict[str, float] = {}
    point_names = ("hands", "hips", "feet")
    point_parents = (-1, 0, 1)

    def _points(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        """Hands on the bar at the origin, hips and feet; rods of length 1 (``r``): ``(..., 3, 2)``."""
        angles = torch.cumsum(Q, dim=-1)
        steps = torch.stack((torch.sin(angles), -torch.cos(angles)), dim=-1)
        origin = torch.zeros_like(steps[..., :1, :])
        return torch.cat((origin, origin + torch.cumsum(steps, dim=-2)), dim=-2)

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        qd, ad = Qdot[0], Qdot[1]
        return 5 * qd**2 + 2 * qd * ad + ad**2 + 3 * qd * (qd + ad) * torch.cos(Q[1])

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        return -3 * torch.cos(Q[0]) - torch.cos(Q[0] + Q[1])

    def paper_power(self, Q, Qdot, Qddot, A, p) -> torch.Tensor:  # Eq. 69
        return Qdot[1] * A[1]
