"""The differential form of the principle (paper section VIII): least-effort ODEs, integrated with torchdiffeq.

Three pieces, each checkable against the variational solver:

* **Toy model 1, closed form** (section XI, Eqs. 40-44): :func:`toy1_rest_to_rest`, the arch between
  the stationary points of Fig. 2, for ``f = P^2`` and a move of length ``D`` in time ``T`` from rest to
  rest. With ``tau = T / 4``, ``t_* = (t0 + t1) / 2``, peak velocity ``c = 5 D / (4 T)`` and
  ``r = |t - t_*| / tau in [0, 2]``, Eq. 42 is the cubic ``z^3 - 3 z + r = 0`` in ``z = sqrt(1 - v/c)``,
  whose root in ``[0, 1]`` is ``z = 2 sin(arcsin(r / 2) / 3)``; Eq. 44 then gives
  ``alpha = (x0 + x1)/2 + sign(t - t_*) (c tau / 5) z (3 u^2 + 4 u + 8)`` with ``u = 1 - z^2``, and
  ``P = sign(t_* - t) m (2 c^2 / (3 tau)) z``. The effort is ``F* = (125/36) m^2 D^4 / T^5``.

* **Toy model 2 with Lambda eliminated** (section XII): :class:`Toy2LeastEffort`. Derived here from
  ``psi = P^2 + Lambda A_1`` with the full power ``P = Qdot . A``: the two components of Eq. 28 are::

      q:      2P k (qd - ad) + k Lambda - d/dt(2P A_1) + d^2/dt^2 [m (2P qd + Lambda)] = 0
      alpha: -2P k (qd - ad) - k Lambda - d/dt(2P A_2) + d^2/dt^2 [2 m P ad]        = 0

  Their sum, integrated once, with ``Lambda`` from the second and Eqs. 53-54 on shell, is the first
  integral::

      2 qd Pd + (m / k) [ d^2/dt^2 (ad Pd) - qdd Pdd ] = C                               (Eq. 59, corrected)

  The paper prints ``-2 ad Pd`` where ``+2 qd Pd`` belongs (``form="printed"`` keeps it, for the test
  that shows it cannot fit a variational solution). With Eqs. 53-54 (``qdd = (k/m)(alpha - q)``,
  ``P = m ad (qdd + add)``) this is a first-order system in ``(q, qd, alpha, ad, P, Pd, Pdd)`` plus the
  constant ``C``: eight constants, for the eight boundary conditions. It is singular where ``ad = 0``.

* **The general system by autograd**: :class:`LeastEffortSystem`. For any model, power and effort rate
  of a :class:`~torch_effort.Transcription`, Eq. 28 with ``psi = f + Lambda . A_p`` (which is Eq. 29 when
  ``f = f(P)``) together with Eq. 10, differentiated twice (``d^2 A_p / dt^2 = 0``), is affine in the
  highest derivatives ``(Q4, Lambda_ddot)``; they are solved for by autograd (time derivatives along
  the jet as Jacobian-vector products) and a batched linear solve. State
  ``(Q, Qd, Qdd, Q3, Lambda, Lambda_dot)``;
  ``A_p = 0`` and ``dA_p/dt = 0`` are invariants imposed on the initial data
  (:meth:`LeastEffortSystem.initial_state`). The linear system is regular only if ``D_a = 1`` and the
  active velocity is non-zero (see the class docstring).

Fitting initial data to a trajectory (:func:`fit_initial_data`) is a batched Levenberg-Marquardt on
the integrated trajectory, Jacobian by central differences integrated as one batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch.func import grad, jvp, vmap
from torchdiffeq import odeint

from torch_effort._linalg import lapack_threads
from torch_effort.transcription import Transcription

__all__ = [
    "toy1_rest_to_rest",
    "toy1_effort",
    "Toy2LeastEffort",
    "toy2_state_derivatives",
    "toy2_multiplier",
    "LeastEffortSystem",
    "integrate",
    "FitResult",
    "fit_initial_data",
    "levenberg_marquardt",
]


def _max_norm(e: torch.Tensor) -> torch.Tensor:
    return e.abs().max()


def integrate(
    rhs: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    z0: torch.Tensor,
    times: torch.Tensor,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
) -> torch.Tensor:
    """``odeint`` with the max norm over the batch (the worst row controls the step), no autograd.

    Args:
        rhs: ``rhs(t, z) -> dz/dt`` for ``z`` of shape ``(B, n)``.
        z0: ``(B, n)`` initial state.
        times: ``(N,)`` increasing output times, ``times[0]`` the initial time.

    Returns:
        ``(N, B, n)`` states.
    """
    with torch.no_grad(), lapack_threads():  # one intra-op thread: the ODE tensors are tiny
        return odeint(rhs, z0, times, rtol=rtol, atol=atol, method=method, options={"norm": _max_norm})


# ---- toy model 1 ---------------------------------------------------------------------------------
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


# ---- toy model 2 ---------------------------------------------------------------------------------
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


# ---- the general system --------------------------------------------------------------------------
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
    by the double-vjp trick on the batch, with the model's Lagrangian evaluated by ``vmap``: plain
    reverse-mode autograd, 10-20x cheaper per right-hand side than the same equations as nested
    ``torch.func.jvp`` (measured 13 ms against 155 ms on the monkey), which
    :meth:`reference_derivatives` keeps as an independent check. ``A`` is formed here from the
    Lagrangian (Eq. 30, minus the model's non-conservative force) so that no functorch transform sits
    inside the reverse-mode graphs.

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
        """``A (E, D)`` from the Lagrangian (Eq. 30) minus the non-conservative force, differentiably."""
        L = vmap(self.model.lagrangian, in_dims=(0, 0, 0))(Q, Qd, p)
        L_Q, L_Qd = _gradient(L, (Q, Qd))
        A = _jvp(L_Qd, (Q, Qd), (Qd, Qdd)) - L_Q
        sample = {k: v[0] for k, v in p.items()}
        if self.model.nonconservative_force(Q[0].detach(), Qd[0].detach(), sample) is not None:
            A = A - vmap(self.model.nonconservative_force, in_dims=(0, 0, 0))(Q, Qd, p)
        return A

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


# ---- fitting initial data --------------------------------------------------------------------------
def levenberg_marquardt(
    residual_and_jacobian: Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]],
    theta: torch.Tensor,
    *,
    max_iterations: int = 40,
    tolerance: float = 1e-8,
    step_tolerance: float = 1e-9,
    damping: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Batched Levenberg-Marquardt (Marquardt's diagonal scaling), per-element damping.

    Args:
        residual_and_jacobian: ``theta (B, p) -> (r (B, M), J (B, M, p))``.
        theta: ``(B, p)`` start.
        max_iterations: outer iterations (each one residual-and-Jacobian evaluation).
        tolerance: stop an element when an accepted step lowers its cost by less than this fraction
            (residuals from an adaptive integrator carry noise of order rtol, so a tighter test only
            chases noise).
        step_tolerance: or when an accepted step is below this, relative to ``1 + |theta|``.
        damping: initial ``lambda``.

    Returns:
        ``(theta, r, iterations)``: the best parameters and their residuals.
    """
    r, J = residual_and_jacobian(theta)
    cost = (r**2).sum(1)
    lam = torch.full_like(cost, damping)
    active = torch.ones_like(cost, dtype=torch.bool)
    it = 0
    for it in range(1, max_iterations + 1):
        JTJ = J.mT @ J
        g = (J.mT @ r[..., None])[..., 0]
        scale = torch.diagonal(JTJ, dim1=1, dim2=2).clamp_min(1e-300)
        step = -torch.linalg.solve(JTJ + torch.diag_embed(lam[:, None] * scale), g)
        step = torch.where(active[:, None], step, torch.zeros_like(step))
        r_new, J_new = residual_and_jacobian(theta + step)
        cost_new = (r_new**2).sum(1)
        better = torch.isfinite(cost_new) & (cost_new < cost) & active
        decrease = torch.where(better, (cost - cost_new) / cost.clamp_min(1e-300), torch.zeros_like(cost))
        small = (step.abs() / (1 + theta.abs())).amax(dim=1) < step_tolerance
        theta = torch.where(better[:, None], theta + step, theta)
        r = torch.where(better[:, None], r_new, r)
        J = torch.where(better[:, None, None], J_new, J)
        cost = torch.where(better, cost_new, cost)
        lam = torch.where(better, lam / 3, lam * 4)
        active &= ~(better & ((decrease < tolerance) | small)) & (lam < 1e12)
        if not bool(active.any()):
            break
    return theta, r, it


@dataclass
class FitResult:
    """Result of :func:`fit_initial_data` (per element).

    Attributes:
        parameters: ``(B, p)`` fitted free initial data.
        initial_state: ``(B, n)`` the full initial state they give.
        trajectory: ``(N, B, n)`` the integrated fit at the sample times.
        max_error: ``(B,)`` largest ``|observed - target|`` over samples and observed components.
        iterations: Levenberg-Marquardt iterations.
    """

    parameters: torch.Tensor
    initial_state: torch.Tensor
    trajectory: torch.Tensor
    max_error: torch.Tensor
    iterations: int


def fit_initial_data(
    make_rhs: Callable[[torch.Tensor], Callable[[torch.Tensor, torch.Tensor], torch.Tensor]],
    build_state: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    observe: Callable[[torch.Tensor], torch.Tensor],
    times: torch.Tensor,
    target: torch.Tensor,
    guess: torch.Tensor,
    *,
    step: float = 1e-6,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
    max_iterations: int = 40,
) -> FitResult:
    """Least-squares fit of an ODE's free initial data so that its trajectory matches ``target``.

    The Jacobian is by central differences: the ``2 p + 1`` perturbed initial data of every element are
    integrated as one batch (one adaptive step sequence, so the differences are consistent).

    Args:
        make_rhs: ``index (R,) -> rhs(t, z)`` for ``R`` rows, row ``r`` belonging to element ``index[r]``
            (so per-element parameters can be expanded to the rows).
        build_state: ``(theta (R, p), index (R,)) -> z0 (R, n)``.
        observe: ``z (N, R, n) -> (N, R, c)`` observed components.
        times: ``(N,)`` increasing sample times, ``times[0]`` the initial time.
        target: ``(N, B, c)`` values to match.
        guess: ``(B, p)`` first estimate.
        step: relative central-difference step (``h = step * max(1, |theta|)``).
        rtol, atol, method: torchdiffeq settings.
        max_iterations: Levenberg-Marquardt iterations.

    Returns:
        :class:`FitResult`.
    """
    B, p = guess.shape
    eye = torch.eye(p, dtype=guess.dtype, device=guess.device)
    offsets = torch.cat([torch.zeros(1, p, dtype=guess.dtype, device=guess.device), eye, -eye])  # (2p + 1, p)
    index = torch.arange(B, device=guess.device).repeat_interleave(2 * p + 1)
    rhs_rows = make_rhs(index)
    opts = {"rtol": rtol, "atol": atol, "method": method}

    def trajectories(rows):
        try:
            return observe(integrate(rhs_rows, build_state(rows, index), times, rtol=rtol, atol=atol, method=method))
        except AssertionError:
            # torchdiffeq signals a step-size underflow (e.g. a trial step into a singularity of the ODE)
            # by an assert; redo element by element so one bad element cannot reject its neighbours' steps
            parts = []
            for b in range(B):
                sel = index == b
                try:
                    z = integrate(make_rhs(index[sel]), build_state(rows[sel], index[sel]), times, **opts)
                    parts.append(observe(z))
                except AssertionError:
                    parts.append(torch.full((len(times), int(sel.sum()), target.shape[-1]), math.inf).to(rows))
            return torch.cat(parts, dim=1)

    def residual_and_jacobian(theta):
        h = step * theta.abs().clamp_min(1.0)  # (B, p)
        rows = (theta[:, None, :] + offsets[None] * h[:, None, :]).reshape(-1, p)
        path = trajectories(rows)
        path = path.reshape(path.shape[0], B, 2 * p + 1, -1)  # (N, B, 2p+1, c)
        r = (path[:, :, 0] - target).permute(1, 0, 2).reshape(B, -1)
        diff = (path[:, :, 1 : p + 1] - path[:, :, p + 1 :]) / (2 * h[None, :, :, None])  # (N, B, p, c)
        J = diff.permute(1, 0, 3, 2).reshape(B, -1, p)
        return r, J

    theta, _, iterations = levenberg_marquardt(residual_and_jacobian, guess, max_iterations=max_iterations)
    own = torch.arange(B, device=guess.device)
    z0 = build_state(theta, own)
    trajectory = integrate(make_rhs(own), z0, times, rtol=rtol, atol=atol, method=method)
    error = (observe(trajectory) - target).abs().amax(dim=(0, 2))
    return FitResult(theta, z0, trajectory, error, iterations)
