"""A pendulum on a driven cart: the cart-pole of the basis study (docs/basis.md)."""

from __future__ import annotations

import torch

from torch_effort.model import LagrangianModel, Params

__all__ = ["CartPole"]


class CartPole(LagrangianModel):
    """A point mass ``m`` on a massless rod of length ``l`` hinged on a cart of mass ``M`` that moves
    along a horizontal rail; ``theta`` (passive) is the rod's angle from the downward vertical, ``x``
    (active) the cart's position::

        T = (M + m) xd^2 / 2 + m l xd thd cos(theta) + m l^2 thd^2 / 2,     U = -m g l cos(theta)

    and a non-conservative force ``g = c theta_dot`` acting on the hinge (it enters the generalized
    force as ``A = A_conservative - g``, section XIV): ``c < 0`` is friction, ``c > 0`` feeds energy in.
    Parameters (defaults): ``M = 1``, ``m = 0.5``, ``l = 1`` (positive), ``g = 9.81`` (non-negative),
    ``c = 0`` (real).
    """

    passive = ("theta",)
    active = ("x",)
    default_parameters = {"M": 1.0, "m": 0.5, "l": 1.0, "g": 9.81, "c": 0.0}
    parameter_domains = {"M": "positive", "m": "positive", "l": "positive", "g": "nonnegative"}
    point_names = ("cart", "bob")
    point_parents = (-1, 0)

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        thd, xd = Qdot[0], Qdot[1]
        return (
            0.5 * (p["M"] + p["m"]) * xd**2
            + p["m"] * p["l"] * xd * thd * torch.cos(Q[0])
            + 0.5 * p["m"] * p["l"] ** 2 * thd**2
        )

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        return -p["m"] * p["g"] * p["l"] * torch.cos(Q[0])

    def nonconservative_force(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        return torch.stack([p["c"] * Qdot[0], torch.zeros_like(Qdot[1])])

    def _points(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        """The cart on the rail (``y = 0``) and the bob: ``(..., 2, 2)``."""
        theta, x = Q[..., 0], Q[..., 1]
        length = p["l"]
        cart = torch.stack((x, torch.zeros_like(x)), dim=-1)
        bob = torch.stack((x + length * torch.sin(theta), -length * torch.cos(theta)), dim=-1)
        return torch.stack((cart, bob), dim=-2)
