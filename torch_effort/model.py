"""Models: an animal defined by its Lagrangian.

A model names its coordinates (passive first, then active: ``Q = (q; alpha)``), gives the kinetic
energy ``T(Q, Qdot)`` and potential energy ``U(Q)`` (or a full Lagrangian ``L(Q, Qdot)``) as torch
functions of **one** configuration (``Q`` and ``Qdot`` have shape ``(D,)``; parameters arrive as a
dict of 0-d tensors), and optionally a non-conservative generalized force ``g(Q, Qdot)`` (friction,
paper section XIV: ``A = A_other - g``).

Everything else comes from autograd: the generalized force applied by the coordinates
(Eqs. 20, 30)::

    A = d/dt dL/dQdot - dL/dQ - g  =  (d^2L/dQdot^2) Qddot + (d^2L/dQdot dQ) Qdot - dL/dQ - g

is formed here and nowhere else, in two forms of the same equations:

* :meth:`LagrangianModel.generalized_force`: one configuration, ``torch.func`` (reverse mode only), for
  callers that take further ``torch.func`` transforms through ``A`` (the transcription vmaps it and
  takes per-node gradients and Hessians);
* :meth:`LagrangianModel.batched_generalized_force` (and :meth:`~LagrangianModel.batched_passive_force`,
  ``A_p`` with the passive mass block ``dA_p/dq_ddot``): ``(E, D)`` rows by plain batched autograd,
  optionally differentiable again (``create_graph``), for ODE right-hand sides (verification, the
  reference systems) where nested transforms would dominate the cost.

The power is ``P = Qdot . A`` (Eq. 26). The user's functions are batched by ``torch.func.vmap``, so they
must be written without Python control flow on tensor values.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import torch
from torch.func import grad, vmap

__all__ = ["LagrangianModel", "FunctionModel"]

Params = Mapping[str, torch.Tensor]


class LagrangianModel:
    """Base class for a mechanical model of an animal.

    Subclasses set the class attributes ``passive`` and ``active`` (coordinate names) and
    ``default_parameters`` (name -> float), and implement :meth:`kinetic_energy` and
    :meth:`potential_energy`, or :meth:`lagrangian` directly.

    Args:
        **parameters: overrides of ``default_parameters``. A parameter may also be given per batch
            element in :class:`~torch_effort.ProblemBatch`.

    Raises:
        ValueError: on an unknown parameter name or a non-finite value.
    """

    passive: tuple[str, ...] = ()
    active: tuple[str, ...] = ()
    default_parameters: Mapping[str, float] = {}

    def __init__(self, **parameters: float) -> None:
        merged = dict(self.default_parameters)
        for name, value in parameters.items():
            if name not in merged:
                raise ValueError(f"{type(self).__name__}: unknown parameter {name!r}; expected one of {sorted(merged)}")
            merged[name] = value
        for name, value in merged.items():
            if not torch.isfinite(torch.as_tensor(value, dtype=torch.float64)).all():
                raise ValueError(f"{type(self).__name__}: parameter {name!r} must be finite, got {value!r}")
        self.parameters: dict[str, float] = merged
        self._check_names()

    def _check_names(self) -> None:
        names = self.coordinates
        if len(set(names)) != len(names):
            raise ValueError(f"{type(self).__name__}: coordinate names must be unique, got {names}")
        if not self.active:
            raise ValueError(f"{type(self).__name__}: a model needs at least one active coordinate")

    # ---- structure -------------------------------------------------------------------------
    @property
    def coordinates(self) -> tuple[str, ...]:
        """All coordinate names in ``Q`` order: passive first, then active."""
        return tuple(self.passive) + tuple(self.active)

    @property
    def n_passive(self) -> int:
        """``D_p``."""
        return len(self.passive)

    @property
    def n_active(self) -> int:
        """``D_a``."""
        return len(self.active)

    @property
    def n_coordinates(self) -> int:
        """``D = D_p + D_a``."""
        return self.n_passive + self.n_active

    def index(self, name: str) -> int:
        """Position of coordinate ``name`` in ``Q``.

        Raises:
            ValueError: if the model has no such coordinate.
        """
        try:
            return self.coordinates.index(name)
        except ValueError:
            raise ValueError(
                f"{type(self).__name__}: unknown coordinate {name!r}; expected one of {self.coordinates}"
            ) from None

    # ---- physics written by the user --------------------------------------------------------
    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        """``T(Q, Qdot)`` for one configuration (0-d tensor)."""
        raise NotImplementedError(f"{type(self).__name__} must implement kinetic_energy or lagrangian")

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        """``U(Q)`` for one configuration (0-d tensor). Zero by default."""
        return Q.sum() * 0.0

    def lagrangian(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        """``L = T - U`` (Eq. 3) unless overridden."""
        return self.kinetic_energy(Q, Qdot, p) - self.potential_energy(Q, p)

    def energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        """``E = T + U`` (Eq. 4); only meaningful when ``T`` and ``U`` are defined."""
        return self.kinetic_energy(Q, Qdot, p) + self.potential_energy(Q, p)

    def nonconservative_force(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor | None:
        """Generalized friction force ``g`` *on* the coordinates, shape ``(D,)``; ``None`` if absent."""
        return None

    def paper_power(
        self, Q: torch.Tensor, Qdot: torch.Tensor, Qddot: torch.Tensor, A: torch.Tensor, p: Params
    ) -> torch.Tensor:
        """The paper's own simplified power expression, where it gives one (``power="paper"``)."""
        raise NotImplementedError(f"{type(self).__name__} has no paper-specific power expression")

    # ---- derived by autograd ---------------------------------------------------------------
    def generalized_force(self, Q: torch.Tensor, Qdot: torch.Tensor, Qddot: torch.Tensor, p: Params) -> torch.Tensor:
        """``A = d/dt dL/dQdot - dL/dQ - g`` (Eqs. 20, 30), shape ``(D,)``, by autograd.

        The time derivative of the momentum is formed by reverse mode only:
        ``d/dt dL/dQdot = (d^2L/dQdot dQ) Qdot + (d^2L/dQdot^2) Qddot`` is the ``Qdot``-gradient of the
        directional derivative ``dL/dQ . v + dL/dQdot . Qddot`` with ``v = Qdot`` held fixed (the
        second block is symmetric). Reverse-over-reverse nests more cheaply under the solver's
        per-node Hessians than a forward-mode ``jvp`` (about 2x on the reference models).
        """
        lagrangian = self.lagrangian

        def directional(q: torch.Tensor, qd: torch.Tensor):
            dq, dqd = grad(lagrangian, argnums=(0, 1))(q, qd, p)
            # Qdot and Qddot enter as constants at this level (closures), not through qd
            return (dq * Qdot).sum() + (dqd * Qddot).sum(), dq

        dmomentum_dt, dL_dQ = grad(directional, argnums=1, has_aux=True)(Q, Qdot)
        force = dmomentum_dt - dL_dQ
        friction = self.nonconservative_force(Q, Qdot, p)
        if friction is not None:
            force = force - friction
        return force

    # ---- batched, by plain autograd ----------------------------------------------------------
    def batched_generalized_force(
        self, Q: torch.Tensor, Qdot: torch.Tensor, Qddot: torch.Tensor, p: Params, *, create_graph: bool = False
    ) -> torch.Tensor:
        """:meth:`generalized_force` for a batch of configurations, by plain reverse-mode autograd.

        Which form to use: :meth:`generalized_force` (one configuration, ``torch.func``) wherever further
        ``torch.func`` transforms are taken through ``A`` (the transcription's per-node gradients and
        Hessians, vmapped); this one where ``A`` is needed for many unrelated configurations at once
        and nested transforms would cost more than they bring (an ODE right-hand side, an autograd
        graph that is differentiated further with ``torch.autograd``). The Lagrangian is evaluated
        batched by ``vmap`` (forward only) and differentiated with ``1 + D`` backward passes over the
        batch.

        Args:
            Q, Qdot, Qddot: ``(E, D)`` configurations in model coordinates.
            p: name -> ``(E,)`` parameters, one per row.
            create_graph: keep the graph, so ``A`` can be differentiated again with respect to ``Q``,
                ``Qdot`` (where they require grad) and ``Qddot``; otherwise the values are detached.

        Returns:
            ``(E, D)`` ``A = d/dt dL/dQdot - dL/dQ - g`` (Eqs. 20, 30).
        """
        force, _ = self._batched_force_rows(Q, Qdot, Qddot, p, self.n_coordinates, create_graph)
        return force

    def batched_passive_force(
        self, Q: torch.Tensor, Qdot: torch.Tensor, Qddot: torch.Tensor, p: Params
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The passive rows ``A_p`` and the passive mass block ``M_pp = dA_p/dq_ddot`` for a batch (values).

        ``A`` is affine in the accelerations for a Lagrangian ``L(Q, Qdot)``: ``A_p(q_ddot) = A_p(0) +
        M_pp q_ddot`` at fixed ``Q``, ``Qdot`` and active accelerations, so with the passive columns of
        ``Qddot`` set to zero this gives what Lagrange's passive equations ``A_p = 0`` (Eq. 10) need to
        be solved for ``q_ddot = -M_pp^{-1} A_p(0)``. Same computation as
        :meth:`batched_generalized_force`, restricted to the ``D_p`` passive rows (``1 + D_p`` backward
        passes).

        Args:
            Q, Qdot, Qddot: ``(E, D)`` configurations in model coordinates.
            p: name -> ``(E,)`` parameters.

        Returns:
            ``(A_p (E, D_p), M_pp (E, D_p, D_p))``, detached.
        """
        Dp = self.n_passive
        force, mass = self._batched_force_rows(Q, Qdot, Qddot, p, Dp, False)
        return force, mass[:, :, :Dp]

    def batched_nonconservative_force(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor | None:
        """:meth:`nonconservative_force` for ``(E, D)`` configurations, ``(E, D)``; ``None`` if the model has none."""
        if Q.shape[0] == 0:
            return None
        if self.nonconservative_force(Q[0].detach(), Qdot[0].detach(), {k: v[0] for k, v in p.items()}) is None:
            return None
        return vmap(self.nonconservative_force, in_dims=(0, 0, 0))(Q, Qdot, p)

    def _batched_force_rows(self, Q, Qdot, Qddot, p, n_rows: int, create_graph: bool):
        """Rows ``0 .. n_rows - 1`` of ``A (E, n_rows)`` and of ``dA/dQddot (E, n_rows, D)``.

        Row ``i`` of ``d/dt dL/dQdot`` is ``(d^2L/dQdot_i dQ) . Qdot + (d^2L/dQdot_i dQdot) . Qddot``;
        the second Hessian row is row ``i`` of the mass matrix ``dA/dQddot``.
        """

        def leaf(t: torch.Tensor) -> torch.Tensor:
            # under create_graph a caller's graph is kept; otherwise differentiate a detached copy
            return t if create_graph and t.requires_grad else t.detach().requires_grad_(True)

        with torch.enable_grad():
            Qv, Qdv = inputs = leaf(Q), leaf(Qdot)

            def gradients(f: torch.Tensor, create: bool) -> tuple[torch.Tensor, ...]:
                """Row-wise ``(df/dQ, df/dQdot)`` of ``f (E,)`` (rows independent); zeros where unused."""
                if not f.requires_grad:
                    return torch.zeros_like(Qv), torch.zeros_like(Qdv)
                grads = torch.autograd.grad(f.sum(), inputs, retain_graph=True, create_graph=create, allow_unused=True)
                return tuple(torch.zeros_like(x) if g is None else g for g, x in zip(grads, inputs))

            L = vmap(self.lagrangian, in_dims=(0, 0, 0))(Qv, Qdv, p)
            dL_dQ, dL_dQd = gradients(L, True)
            rows, mass = [], []
            for i in range(n_rows):  # unrolled over coordinates (structure), not batch or time
                h_q, h_qd = gradients(dL_dQd[:, i], create_graph)
                rows.append((h_q * Qdv).sum(1) + (h_qd * Qddot).sum(1) - dL_dQ[:, i])
                mass.append(h_qd)
            force = torch.stack(rows, dim=1) if rows else Qv.new_zeros(Qv.shape[0], 0)
            friction = self.batched_nonconservative_force(Qv, Qdv, p)
            if friction is not None:
                force = force - friction[:, :n_rows]
        mass = torch.stack(mass, dim=1) if mass else Qv.new_zeros(Qv.shape[0], 0, Qv.shape[1])
        if not create_graph:
            force, mass = force.detach(), mass.detach()
        return force, mass

    def __repr__(self) -> str:
        return f"{type(self).__name__}(passive={self.passive}, active={self.active}, parameters={self.parameters})"


class FunctionModel(LagrangianModel):
    """A model built from plain functions instead of a subclass.

    Args:
        passive: passive coordinate names.
        active: active coordinate names.
        kinetic_energy: ``T(Q, Qdot, p)``; with ``potential_energy`` ``U(Q, p)`` (optional).
        lagrangian: ``L(Q, Qdot, p)``, instead of ``kinetic_energy``/``potential_energy``.
        nonconservative_force: optional ``g(Q, Qdot, p) -> (D,)``.
        parameters: parameter names and default values.

    Example::

        cart_pole = FunctionModel(
            passive=["theta"], active=["x"],
            kinetic_energy=lambda Q, Qd, p: ...,
            potential_energy=lambda Q, p: ...,
            parameters={"m": 1.0})
    """

    def __init__(
        self,
        passive: Sequence[str],
        active: Sequence[str],
        *,
        kinetic_energy: Callable[..., torch.Tensor] | None = None,
        potential_energy: Callable[..., torch.Tensor] | None = None,
        lagrangian: Callable[..., torch.Tensor] | None = None,
        nonconservative_force: Callable[..., torch.Tensor] | None = None,
        parameters: Mapping[str, float] | None = None,
    ) -> None:
        if lagrangian is None and kinetic_energy is None:
            raise ValueError("FunctionModel: give kinetic_energy (and potential_energy) or lagrangian; got neither")
        if lagrangian is not None and (kinetic_energy is not None or potential_energy is not None):
            raise ValueError("FunctionModel: give either lagrangian or kinetic/potential energy, not both")
        self.passive = tuple(passive)
        self.active = tuple(active)
        self.default_parameters = dict(parameters or {})
        self._T, self._U, self._L, self._g = kinetic_energy, potential_energy, lagrangian, nonconservative_force
        super().__init__()

    def kinetic_energy(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        if self._T is None:
            raise NotImplementedError("FunctionModel was built from a Lagrangian; kinetic energy is not defined")
        return self._T(Q, Qdot, p)

    def potential_energy(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        return super().potential_energy(Q, p) if self._U is None else self._U(Q, p)

    def lagrangian(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        if self._L is not None:
            return self._L(Q, Qdot, p)
        return super().lagrangian(Q, Qdot, p)

    def nonconservative_force(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor | None:
        return None if self._g is None else self._g(Q, Qdot, p)
