"""An N-link chain of uniform rods hanging from a frictionless bar (a gymnast)."""

from __future__ import annotations

import torch

from torch_effort.model import LagrangianModel, Params

__all__ = ["HangingChain"]


class HangingChain(LagrangianModel):
    """``n_links`` uniform rods in a vertical plane, the first pivoting freely on a fixed bar.

    Coordinates: ``theta1`` (passive), the first link's angle from the downward vertical, then the
    relative joint angles ``phi2 .. phiN`` (active), so link ``i`` has absolute angle
    ``theta1 + phi2 + ... + phi_i``. Parameters: ``length1..N > 0``, ``mass1..N > 0`` (defaults 1) and
    ``g >= 0`` (default 1; gravity points down, ``-y``: a chain balanced above the bar is
    ``theta1`` near ``pi``, not ``g < 0``). Link ``i`` contributes ``m_i |v_com|^2 / 2 +
    m_i l_i^2 omega_i^2 / 24`` to ``T`` and ``m_i g y_com`` to ``U`` (``y`` up).

    With two links, ``length = 1``, ``mass = 6`` and ``g = 1/3`` this is the lazy monkey (Eqs. 66-67).

    Args:
        n_links: number of rods, at least 2.
        **parameters: overrides, e.g. ``length1=1.2, mass2=0.5, g=9.81``.
    """

    def __init__(self, n_links: int = 3, **parameters: float) -> None:
        if int(n_links) != n_links or n_links < 2:
            raise ValueError(f"HangingChain.n_links: expected an integer >= 2, got {n_links!r}")
        self.n_links = int(n_links)
        self.passive = ("theta1",)
        self.active = tuple(f"phi{i}" for i in range(2, self.n_links + 1))
        defaults = {f"length{i}": 1.0 for i in range(1, self.n_links + 1)}
        defaults.update({f"mass{i}": 1.0 for i in range(1, self.n_links + 1)})
        defaults["g"] = 1.0
        self.default_parameters = defaults
        self.parameter_domains = {name: "positive" for name in defaults} | {"g": "nonnegative"}
        self.point_names = ("bar", *(f"joint{i}" for i in range(2, self.n_links + 1)), "end")
        self.point_parents = tuple(range(-1, self.n_links))
        super().__init__(**parameters)

    def _points(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        """The bar at the origin, then each link's far end: ``(..., n_links + 1, 2)``, ``y`` up."""
        angles = torch.cumsum(Q, dim=-1)
        lengths = torch.stack(
            torch.broadcast_tensors(*(p[f"length{i + 1}"] * torch.ones_like(Q[..., 0]) for i in range(self.n_links))),
            dim=-1,
        )
        steps = torch.stack((lengths * torch.sin(angles), -lengths * torch.cos(angles)), dim=-1)
        origin = torch.zeros_like(steps[..., :1, :])
        return torch.cat((origin, origin + torch.cumsum(steps, dim=-2)), dim=-2)

    def _links(self, Q: torch.Tensor, Qdot: torch.Tensor):
        angles = torch.cumsum(Q, dim=0)
        rates = torch.cumsum(Qdot, dim=0)
        return angles, rates

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        angles, rates = self._links(Q, Qdot)
        vx = Q.new_zeros(())
        vy = Q.new_zeros(())
        total = Q.new_zeros(())
        for i in range(self.n_links):  # unrolled over links (structure), not over batch or time
            l_i, m_i = p[f"length{i + 1}"], p[f"mass{i + 1}"]
            c, s = torch.cos(angles[i]), torch.sin(angles[i])
            cx = vx + 0.5 * l_i * c * rates[i]
            cy = vy + 0.5 * l_i * s * rates[i]
            total = total + 0.5 * m_i * (cx**2 + cy**2) + m_i * l_i**2 * rates[i] ** 2 / 24
            vx = vx + l_i * c * rates[i]
            vy = vy + l_i * s * rates[i]
        return total

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        angles = torch.cumsum(Q, dim=0)
        y = Q.new_zeros(())
        total = Q.new_zeros(())
        for i in range(self.n_links):
            l_i, m_i = p[f"length{i + 1}"], p[f"mass{i + 1}"]
            c = torch.cos(angles[i])
            total = total + m_i * p["g"] * (y - 0.5 * l_i * c)
            y = y - l_i * c
        return total
