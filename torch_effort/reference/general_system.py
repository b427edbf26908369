"""The general least-effort system by autograd (paper section VIII): a test oracle.

For any model, power and effort rate of a :class:`~torch_effort.Transcription`,
:class:`LeastEffortSystem` takes Eq. 28 with ``psi = f + Lambda . A_p`` (which is Eq. 29 when
``f = f(P)``) together with Eq. 10, differentiated twice (``d^2 A_p / dt^2 = 0``), which is affine in
the highest derivatives ``(Q4, Lambda_ddot)``; they are solved for by autograd (time derivatives along
the jet as Jacobian-vector products) and a batched linear solve. State
``(Q, Qd, Qdd, Q3, Lambda, Lambda_dot)``; ``A_p = 0`` and ``dA_p/dt = 0`` are invariants imposed on
the initial data (:meth:`LeastEffortSystem.initial_state`). The linear system is regular only if
``D_a = 1`` and the active velocity is non-zero (see the class docstring).
"""

from __future__ import annotations

import torch
from torch.func import grad, jvp, vmap

from torch_effort.transcription import Transcription

__all__ = ["LeastEffortSystem"]


def _jvp(g: torch.Tensor, inputs: tuple[torch.Tensor, ...], tangents: tuple[torch.Tensor, ...]) -> torch.Tensor:
    """``J_g(inputs) . tangents`` by the double-vjp trick, itself differentiable (``create_graph``).

    ``g`` is ``(E, c)``, batched over rows that do not interact, so one pair of backward passes gives
    every row's directional derivative. Inputs ``g`` does not depend on contribute zero.
    """
    if not g.requires_grad:  # g is constant in every input
        return torch.zeros_like(g)
    u = torch.zeros_like(g, requires_grad=True)
    rows = torch.autograd.grad(g, inputs, grad_outputs=u, create_graph=True, allow_unused=True)
    pairs = [(r, v) for r, v in zip(rows, tangents) if r is not None and r.requires_grad]
    if not pairs:
        return torch.zeros_like(g)
    (out,) = torch.autograd.grad(
        [r for r, _ in pairs], u, grad_outputs=[v for _, v in pairs], create_graph=True, allow_unused=True
    )
    return torch.zeros_like(g) if out is None else out


def _gradient(f: torch.Tensor, inputs: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    """Row-wise gradients of ``f (E,)`` (rows independent), differentiable; zeros where ``f`` does not depend."""
    grads = torch.autograd.grad(f.sum(), inputs, create_graph=True, allow_unused=True)
    return tuple(torch.zeros_like(x) if g is None else g for x, g in zip(inputs, grads))


def _rows_of(g: torch.Tensor, wrt: torch.Tensor) -> torch.Tensor:
    """``(E, c, n)`` Jacobian of ``g (E, c)`` with respect to ``wrt (E, n)``, one backward pass per column of g."""
    out = []
    for i in range(g.shape[1]):  # unrolled over components (structure: D or D_p of them)
        r = None
        if g.requires_grad:
            (r,) = torch.autograd.grad(g[:, i].sum(), wrt, retain_graph=True, allow_unused=True)
        out.append(torch.zeros_like(wrt) if r is None else r)
    return torch.stack(out, dim=1) if out else wrt.new_zeros(wrt.shape[0], 0, wrt.shape[1])


class LeastEffortSystem(torch.nn.Module):
    """Eq. 29 (as Eq. 28 with ``psi = f + Lambda . A_p``) with Eq. 10, reduced to first order by autograd.

    State ``z = (Q, Qd, Qdd, Q3, Lambda, Lambda_dot)`` (``Q3`` the third derivative): shape
    ``(B, 4 D + 2 D_p)`` in model coordinates (a transcription's joint-limit map is not used: the
    equations are coordinate free). The ``D + D_p`` equations

        ``psi_Q - d/dt psi_Qd + d^2/dt^2 psi_Qdd = 0``  and  ``d^2/dt^2 A_p = 0``

    are affine in the highest derivatives ``w = (Q4, Lambda_ddot)``, with matrix
    ``[[psi_QddQdd, G^T], [G, 0]]`` (``G = dA_p/dQdd``): ``Q4`` enters ``d^2/dt^2 psi_Qdd`` through
    ``psi_QddQdd``, ``Lambda_ddot`` through ``psi_QddLambda = G^T``. :meth:`forward` evaluates the equations
    at ``w = 0`` and the matrix, and solves. Time derivatives along the jet
    (``d/dt g = g_Q . Qd + g_Qd . Qdd + g_Qdd . Q3 + g_Lambda . Lambda_dot``) are Jacobian-vector products
    by the double-vjp trick on the batch: plain reverse-mode autograd, 10-20x cheaper per right-hand side
    than the same equations as nested ``torch.func.jvp`` (measured 13 ms against 155 ms on the monkey),
    which :meth:`reference_derivatives` keeps as an independent check. ``A`` comes from the model's
    :meth:`~torch_effort.LagrangianModel.batched_generalized_force` with ``create_graph=True``, so that
    no functorch transform sits inside the reverse-mode graphs.

    Regularity: for a mechanical Lagrangian and ``f = f(P)``, ``psi_QddQdd = f'' u u^T`` (``u = dP/dQdd``)
    has rank one, so the matrix is singular whenever ``D_a >= 2`` (``rank <= 1 + 2 D_p < D + D_p``): the
    highest derivatives are not determined, the system is a higher-index DAE that would need further
    differentiation (a constraint analysis), and it is not handled here. With ``D_a = 1`` it is regular
    where the active velocity is non-zero (``u`` restricted to the null space of ``G`` is proportional to
    ``alpha_dot``). :meth:`regularity` reports the reciprocal condition number.

    Args:
        transcription: supplies model, power and effort rate.
        parameters: name -> ``(B,)`` tensors (e.g. ``solution.problems.parameters``).
    """

    def __init__(self, transcription: Transcription, parameters: dict[str, torch.Tensor]) -> None:
        super().__init__()
        self.model = transcription.model
        self.power = transcription.power
        self.effort_rate = transcription.effort_rate
        self.parameters = dict(parameters)
        self.D = self.model.n_coordinates
        self.Dp = self.model.n_passive
        self.calls = 0

    @property
    def state_size(self) -> int:
        return 4 * self.D + 2 * self.Dp

    def split(self, z: torch.Tensor):
        """``(Q, Qd, Qdd, Q3, Lambda, Lambda_dot)`` views of ``z (..., 4 D + 2 D_p)``."""
        D, Dp = self.D, self.Dp
        return torch.split(z, [D, D, D, D, Dp, Dp], dim=-1)

    # -- batched, plain autograd (the right-hand side) -------------------------------------------------
    def _force(self, Q, Qd, Qdd, p):
        """``A (E, D)``, differentiably: the model's batched form (no functorch transform in the graph)."""
        return self.model.batched_generalized_force(Q, Qd, Qdd, p, create_graph=True)

    def system(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The affine system for ``w = (Q4, Lambda_ddot)``: ``(matrix (B, n, n), offset (B, n))``, ``n = D + D_p``.

        The equations read ``matrix @ w + offset = 0``.
        """
        Dp, p = self.Dp, self.parameters
        with torch.enable_grad():
            Q, Qd, Qdd, Q3, lam, lamd = (t.detach().requires_grad_(True) for t in self.split(z))
            A = self._force(Q, Qd, Qdd, p)
            P = vmap(self.power, in_dims=(0, 0, 0, 0, 0))(Q, Qd, Qdd, A, p)
            psi = vmap(self.effort_rate, in_dims=(0, 0, 0))(P, A, p) + (lam * A[:, :Dp]).sum(1)
            psi_Q, psi_Qd, psi_Qdd = _gradient(psi, (Q, Qd, Qdd))
            low, rate = (Q, Qd, Qdd, lam), (Qd, Qdd, Q3, lamd)
            jet = (Q, Qd, Qdd, Q3, lam, lamd)
            rate_w0 = (Qd, Qdd, Q3, torch.zeros_like(Q3), lamd, torch.zeros_like(lamd))  # w = 0
            d_psi_Qdd = _jvp(psi_Qdd, low, rate)
            euler_lagrange = psi_Q - _jvp(psi_Qd, low, rate) + _jvp(d_psi_Qdd, jet, rate_w0)
            passive = A[:, :Dp]
            constraint = _jvp(_jvp(passive, low, rate), jet, rate_w0)
            offset = torch.cat([euler_lagrange, constraint], dim=1)
            hessian = _rows_of(psi_Qdd, Qdd)  # (E, D, D)
            G = _rows_of(passive, Qdd)  # (E, Dp, D)
        top = torch.cat([hessian, G.mT], dim=2)
        bottom = torch.cat([G, G.new_zeros(G.shape[0], Dp, Dp)], dim=2)
        return torch.cat([top, bottom], dim=1).detach(), offset.detach()

    def forward(self, t: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``dz/dt`` for ``z (B, 4 D + 2 D_p)``."""
        self.calls += 1
        matrix, offset = self.system(z)
        w = -torch.linalg.solve(matrix, offset)
        Q, Qd, Qdd, Q3, lam, lamd = self.split(z)
        return torch.cat([Qd, Qdd, Q3, w[:, : self.D], lamd, w[:, self.D :]], dim=-1)

    def regularity(self, z: torch.Tensor) -> torch.Tensor:
        """``(B,)`` reciprocal condition number ``s_min / s_max`` of the highest-derivative system."""
        s = torch.linalg.svdvals(self.system(z)[0])
        return s[:, -1] / s[:, 0]

    # -- one element, nested torch.func (the reference) ----------------------------------------------
    def _psi(self, Q, Qd, Qdd, lam, p):
        A = self.model.generalized_force(Q, Qd, Qdd, p)
        P = self.power(Q, Qd, Qdd, A, p)
        return self.effort_rate(P, A, p) + (lam * A[: self.Dp]).sum()

    def _passive_force(self, Q, Qd, Qdd, lam, p):
        return self.model.generalized_force(Q, Qd, Qdd, p)[: self.Dp]

    @staticmethod
    def _rate(g, p):
        """``(Q, Qd, Qdd, Q3, lam, lamd) -> d/dt g(Q, Qd, Qdd, lam)`` along the jet, by ``torch.func.jvp``."""

        def dg(Q, Qd, Qdd, Q3, lam, lamd):
            return jvp(lambda a, b, c, e: g(a, b, c, e, p), (Q, Qd, Qdd, lam), (Qd, Qdd, Q3, lamd))[1]

        return dg

    def _reference_equations(self, jet, w, p):
        Q, Qd, Qdd, Q3, lam, lamd = jet
        low = (Q, Qd, Qdd, Q3, lam, lamd)
        tangent = (Qd, Qdd, Q3, w[: self.D], lamd, w[self.D :])
        d_psi_Qd = self._rate(grad(self._psi, argnums=1), p)(*low)
        dd_psi_Qdd = jvp(self._rate(grad(self._psi, argnums=2), p), low, tangent)[1]
        euler_lagrange = grad(self._psi, argnums=0)(Q, Qd, Qdd, lam, p) - d_psi_Qd + dd_psi_Qdd
        dd_force = jvp(self._rate(self._passive_force, p), low, tangent)[1]
        return torch.cat([euler_lagrange, dd_force])

    def reference_derivatives(self, z: torch.Tensor) -> torch.Tensor:
        """``(B, D + D_p)`` highest derivatives ``(Q4, Lambda_ddot)`` by nested ``torch.func`` (slow; for tests).

        Independent of :meth:`system`: the model's own ``generalized_force``, ``torch.func.grad`` for the
        partial derivatives of ``psi``, nested ``jvp`` for the time derivatives, and the matrix from
        probing the (affine) equations at ``w = 0`` and at the unit vectors.
        """
        n = self.D + self.Dp
        probes = torch.cat([z.new_zeros(1, n), torch.eye(n, dtype=z.dtype, device=z.device)])

        def one(zz, p):
            jet = self.split(zz)
            values = vmap(lambda w: self._reference_equations(jet, w, p))(probes)  # (n + 1, n)
            return -torch.linalg.solve((values[1:] - values[:1]).mT, values[0])

        return vmap(one, in_dims=(0, 0))(z, self.parameters)

    def invariants(self, z: torch.Tensor) -> torch.Tensor:
        """``(B, 2 D_p)``: ``A_p`` and ``dA_p/dt``, zero on a consistent trajectory."""

        def one(zz, p):
            Q, Qd, Qdd, Q3, lam, lamd = self.split(zz)
            a = self._passive_force(Q, Qd, Qdd, lam, p)
            da = self._rate(self._passive_force, p)(Q, Qd, Qdd, Q3, lam, lamd)
            return torch.cat([a, da])

        return vmap(one, in_dims=(0, 0))(z, self.parameters)

    def initial_state(
        self,
        Q: torch.Tensor,
        Qd: torch.Tensor,
        active_acceleration: torch.Tensor,
        active_jerk: torch.Tensor,
        multiplier: torch.Tensor,
        multiplier_rate: torch.Tensor,
    ) -> torch.Tensor:
        """A state satisfying ``A_p = 0`` and ``dA_p/dt = 0``: the passive acceleration and jerk are solved for.

        Args:
            Q, Qd: ``(B, D)``.
            active_acceleration, active_jerk: ``(B, D_a)``.
            multiplier, multiplier_rate: ``(B, D_p)``.

        Returns:
            ``(B, 4 D + 2 D_p)``.
        """
        Dp = self.Dp
        probes = torch.cat([Q.new_zeros(1, Dp), torch.eye(Dp, dtype=Q.dtype, device=Q.device)])

        def one(Q, Qd, aa, aj, lam, lamd, p):
            def force(qdd):
                return self._passive_force(Q, Qd, torch.cat([qdd, aa]), lam, p)

            f = vmap(force)(probes)  # affine in qdd: A_p(0), A_p(e_j)
            Qdd = torch.cat([-torch.linalg.solve((f[1:] - f[:1]).mT, f[0]), aa])

            def force_rate(qj):
                return self._rate(self._passive_force, p)(Q, Qd, Qdd, torch.cat([qj, aj]), lam, lamd)

            g = vmap(force_rate)(probes)  # affine in the passive jerk
            Q3 = torch.cat([-torch.linalg.solve((g[1:] - g[:1]).mT, g[0]), aj])
            return torch.cat([Q, Qd, Qdd, Q3, lam, lamd])

        args = (Q, Qd, active_acceleration, active_jerk, multiplier, multiplier_rate)
        args = tuple(a.contiguous() for a in args)  # forward AD refuses expanded (aliased) inputs
        return vmap(one, in_dims=(0, 0, 0, 0, 0, 0, 0))(*args, self.parameters)
