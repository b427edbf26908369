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

Model checks (one home each, all here):

* parameter domains: ``parameter_domains`` (name -> ``"positive"``, ``"nonnegative"`` or ``"real"``)
  declares where a parameter is physical; :meth:`LagrangianModel.check_parameters` enforces it on the
  model's own values and on per-problem values (``ProblemBatch(parameters=...)``);
* the mass matrix ``M = d^2L/dQdot^2``: :meth:`LagrangianModel.mass_matrix_check` finds the rows where it
  is not positive definite (a negative or zero mass, an indefinite kinetic energy), batched;
* sameness: :meth:`LagrangianModel.difference` compares two models in everything but parameter values;
* transforms: :meth:`LagrangianModel.check_functions` runs the user's functions once under ``vmap`` and
  nested ``jacrev`` and names the function that cannot be transformed (see :func:`check_transformable`).

Geometry (for drawing, animations and motion files): a model that knows where its body is defines
:meth:`LagrangianModel.points` (named points of the body, e.g. joints and ends, in the plane or in
space) with :attr:`~LagrangianModel.point_names` and :attr:`~LagrangianModel.point_parents` (the
skeleton: each point's parent point, ``-1`` for a root). :attr:`~LagrangianModel.has_geometry` says
whether it does; a :class:`FunctionModel` takes ``points=`` as a function.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import torch
from torch.func import grad, jacrev, vmap

__all__ = ["LagrangianModel", "FunctionModel", "PARAMETER_DOMAINS", "MassMatrixCheck", "check_transformable"]

Params = Mapping[str, torch.Tensor]

# name -> (test on a tensor of values, what it says); a parameter without a declared domain is "real"
PARAMETER_DOMAINS: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], str]] = {
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, ">= 0"),
    "real": (lambda v: v == v, "a real number"),
}


class MassMatrixCheck(NamedTuple):
    """Where the mass matrix ``M = d^2L/dQdot^2`` of ``E`` configurations is not positive definite.

    Attributes:
        bad: ``(E,)`` bool, the smallest eigenvalue is ``<= 100 D eps max|M_ij|`` (indefinite,
            negative or singular; non-finite counts as bad).
        eigenvalue: ``(E,)`` the smallest eigenvalue where ``bad`` (NaN where ``M`` is not finite),
            NaN elsewhere (not computed).
        share: ``(E, D)`` each coordinate's share of the eigen-directions with eigenvalues at or below
            that level (row sums to their number; zero rows where ``bad`` is false).
    """

    bad: torch.Tensor
    eigenvalue: torch.Tensor
    share: torch.Tensor


def _construct(error: BaseException) -> str:
    """The construct a ``torch.func`` failure points to, from its message."""
    text = str(error)
    item = ".item()" in text or "converted to Python scalars" in text or "cannot be converted to Scalar" in text
    flow = "control flow" in text or "Boolean value of Tensor" in text
    if item and flow:
        return "data-dependent Python control flow (if/while on a tensor) or .item()/float()/int() on a tensor"
    if item:
        return ".item()/float()/int() on a tensor"
    if flow:
        return "data-dependent Python control flow (if/while/and/or on a tensor value)"
    return f"an operation torch.func cannot transform ({type(error).__name__})"


def check_transformable(label: str, fn: Callable, args: Sequence, argnums: tuple[int, ...]) -> None:
    """Evaluate ``fn(*args)`` on a batch of sample rows under ``vmap(jacrev(jacrev(...)))``.

    The transcription takes per-node gradients and Hessians of the user's functions under ``vmap``; a
    function with a Python ``if`` on a tensor or ``float(Q[0])`` fails there with a long traceback.
    This runs the same kind of transforms once, on ``args`` (each ``(E, ...)``), so that the failure
    is reported at construction.

    Args:
        label: what ``fn`` is, for the message (e.g. ``"FunctionModel.kinetic_energy"``).
        fn: the function.
        args: batched sample arguments (tensors ``(E, ...)`` or dicts of them, e.g. the parameters).
        argnums: positions in ``args`` to differentiate with respect to.

    Raises:
        ValueError: naming ``label`` and the construct (control flow, ``.item()``/``float()``), with
            the original exception chained.
    """
    second = jacrev(jacrev(fn, argnums=argnums), argnums=argnums)
    # plain vmap first: its messages tell control flow from .item() apart, the nested ones do not
    for transformed in (fn, second):
        try:
            vmap(transformed)(*args)
        except Exception as error:  # any failure here is the user's function failing under the transforms
            first = str(error).split(". ")[0][:160]
            raise ValueError(
                f"{label}: cannot be evaluated under torch.func.vmap/jacrev, which the transcription uses for "
                f"per-node derivatives: {_construct(error)}. Write it with tensor operations only (torch.where "
                f"instead of if, no float()/.item()); original error: {type(error).__name__}: {first}"
            ) from error


class LagrangianModel:
    """Base class for a mechanical model of an animal.

    Subclasses set the class attributes ``passive`` and ``active`` (coordinate names),
    ``default_parameters`` (name -> float) and optionally ``parameter_domains`` (name -> a key of
    :data:`PARAMETER_DOMAINS`: ``"positive"``, ``"nonnegative"``, ``"real"``; undeclared names are
    ``"real"``), and implement :meth:`kinetic_energy` and :meth:`potential_energy`, or
    :meth:`lagrangian` directly.

    Args:
        **parameters: overrides of ``default_parameters``. A parameter may also be given per batch
            element in :class:`~torch_effort.ProblemBatch`; it is checked against its domain there too.

    Raises:
        ValueError: on an unknown parameter name, a non-finite value, a value outside its domain, or a
            domain for an unknown parameter.
    """

    passive: tuple[str, ...] = ()
    active: tuple[str, ...] = ()
    default_parameters: Mapping[str, float] = {}
    parameter_domains: Mapping[str, str] = {}
    # geometry (optional): names of the points that :meth:`points` returns, and each point's parent
    # (index into point_names, -1 for a root such as a fixed pivot); empty when the model has none
    point_names: tuple[str, ...] = ()
    point_parents: tuple[int, ...] = ()

    def __init__(self, **parameters: float) -> None:
        merged = dict(self.default_parameters)
        for name, value in parameters.items():
            if name not in merged:
                raise ValueError(f"{type(self).__name__}: unknown parameter {name!r}; expected one of {sorted(merged)}")
            merged[name] = value
        for name, value in merged.items():
            if not torch.isfinite(torch.as_tensor(value, dtype=torch.float64)).all():
                raise ValueError(f"{type(self).__name__}: parameter {name!r} must be finite, got {value!r}")
        for name, domain in self.parameter_domains.items():
            if name not in merged:
                raise ValueError(
                    f"{type(self).__name__}.parameter_domains: unknown parameter {name!r}; expected one of "
                    f"{sorted(merged)}"
                )
            if domain not in PARAMETER_DOMAINS:
                raise ValueError(
                    f"{type(self).__name__}.parameter_domains[{name!r}]: expected one of {sorted(PARAMETER_DOMAINS)}, "
                    f"got {domain!r}"
                )
        self.parameters: dict[str, float] = merged
        self.check_parameters(merged)
        self._check_names()

    def check_parameters(self, parameters: Mapping[str, torch.Tensor | float], label: str | None = None) -> None:
        """Check parameter values against :attr:`parameter_domains`.

        Args:
            parameters: name -> a value or a ``(B,)`` tensor of per-problem values; names without a
                declared domain, and non-finite values (recorded elsewhere as non-finite input), pass.
            label: how the values are named in the message; default ``"<Model>: parameter"``, with
                ``"parameters"`` (:class:`~torch_effort.ProblemBatch`) the element is named too.

        Raises:
            ValueError: naming the parameter, the domain and the first value outside it.
        """
        for name, domain in self.parameter_domains.items():
            if name not in parameters:
                continue
            values = torch.as_tensor(parameters[name], dtype=torch.float64).reshape(-1)
            test, text = PARAMETER_DOMAINS[domain]
            bad = torch.isfinite(values) & ~test(values)
            if bad.any():
                i = int(bad.nonzero()[0])
                if label is None:
                    where = f"{type(self).__name__}: parameter {name!r}"
                else:
                    where = f"{label}[{name!r}] (element {i})" if values.numel() > 1 else f"{label}[{name!r}]"
                raise ValueError(
                    f"{where}: expected {text} ({domain}, declared in {type(self).__name__}.parameter_domains), "
                    f"got {float(values[i])!r}"
                )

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

    # ---- checks (see the module docstring) ----------------------------------------------------
    def batched_mass_matrix(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> torch.Tensor:
        """The mass matrix ``M = d^2L/dQdot^2 (E, D, D)`` of ``(E, D)`` configurations (values).

        The same computation as :meth:`batched_generalized_force` (``M = dA/dQddot``), ``1 + D``
        backward passes over the batch.
        """
        _, mass = self._batched_force_rows(Q, Qdot, torch.zeros_like(Qdot), p, self.n_coordinates, False)
        return mass

    def mass_matrix_check(self, Q: torch.Tensor, Qdot: torch.Tensor, p: Params) -> MassMatrixCheck:
        """Where the mass matrix of ``(E, D)`` configurations is not positive definite, batched.

        A physical kinetic energy is a positive definite quadratic form in the velocities; a negative
        mass or an indefinite ``T`` makes the least-effort problem meaningless (the solver may still
        "converge"), and a zero mass on a passive coordinate leaves Lagrange's passive equations without
        an acceleration to solve for. One ``D x D`` Cholesky factorisation per row, an eigendecomposition
        per bad row.

        Args:
            Q, Qdot: ``(E, D)`` configurations in model coordinates.
            p: name -> ``(E,)`` parameters.

        Returns:
            :class:`MassMatrixCheck`.
        """
        M = self.batched_mass_matrix(Q, Qdot, p)
        M = 0.5 * (M + M.mT)
        E, D = M.shape[0], self.n_coordinates
        finite = torch.isfinite(M).all(dim=2).all(dim=1)
        M = torch.where(finite[:, None, None], M, torch.zeros_like(M))
        # positive definite beyond rounding: a Cholesky factor of M - level I exists (3x cheaper than
        # eigenvalues); the few rows that fail get their eigenvalues for the message
        level = 100 * D * torch.finfo(M.dtype).eps * M.abs().amax(dim=(1, 2))
        eye = torch.eye(D, dtype=M.dtype, device=M.device)
        _, info = torch.linalg.cholesky_ex(M - level[:, None, None] * eye)
        bad = (info != 0) | ~finite
        eigenvalue = M.new_full((E,), float("nan"))
        share = M.new_zeros(E, D)
        rows = bad.nonzero().squeeze(1)
        if rows.numel():
            values, vectors = torch.linalg.eigh(M[rows])
            low = values <= level[rows, None]  # eigen-directions without a positive mass
            share[rows] = ((vectors**2) * low[:, None, :]).sum(dim=2)
            eigenvalue[rows] = torch.where(finite[rows], values[:, 0], eigenvalue[rows])
        return MassMatrixCheck(bad, eigenvalue, share)

    def describe_mass_defect(self, eigenvalue: float, share: torch.Tensor) -> str:
        """One row of a :class:`MassMatrixCheck` in words, naming the coordinates it concerns."""
        names = [self.coordinates[i] for i in range(self.n_coordinates) if float(share[i]) >= 0.1]
        names = names or list(self.coordinates)
        if eigenvalue != eigenvalue:
            kind = "not finite"
        elif eigenvalue < 0:
            kind = f"not positive definite (eigenvalue {eigenvalue:.6g})"
        else:
            kind = f"singular (eigenvalue {eigenvalue:.3g}: a massless direction)"
        which = ", ".join(repr(n) for n in names)
        return f"mass matrix d^2L/dQdot^2 {kind} along coordinate{'s' if len(names) > 1 else ''} {which}"

    def _identity(self) -> dict[str, object]:
        """What makes the model this model, except parameter values (see :meth:`difference`)."""
        fields = {k: v for k, v in vars(self).items() if k not in ("parameters", "default_parameters")}
        return {
            "class": type(self),
            "passive coordinates": tuple(self.passive),
            "active coordinates": tuple(self.active),
            "parameter names": sorted(self.parameters),
            "parameter domains": dict(self.parameter_domains),
            **fields,
        }

    def describe(self) -> dict[str, object]:
        """The record files carry of the model: ``{"class": class name, "coordinates": [Q order],
        "parameters": {name: value}}`` (a dataset manifest's ``config.model``); a built-in model is
        rebuilt from it by :func:`torch_effort.models.from_record`."""
        from torch_effort.io import jsonable

        return {
            "class": type(self).__name__,
            "coordinates": list(self.coordinates),
            "parameters": jsonable(dict(self.parameters)),
        }

    def difference(self, other: LagrangianModel) -> str | None:
        """How ``other`` differs from this model in anything but parameter values, or ``None``.

        Compared: the class, the coordinates, the parameter names and domains, and every other
        attribute of the instance (a :class:`FunctionModel`'s energy functions, by identity).
        Parameter values are per problem (:class:`~torch_effort.ProblemBatch` carries them), so they
        are not compared.
        """
        if other is self:
            return None
        mine, theirs = self._identity(), other._identity()
        for key in dict.fromkeys([*mine, *theirs]):
            a, b = mine.get(key), theirs.get(key)
            if not _same(a, b):
                show = (lambda v: v.__name__) if key == "class" else repr
                return f"{key}: {show(a)} against {show(b)}"
        return None

    def sample_state(self, rows: int = 2, dtype: torch.dtype = torch.float64, device=None):
        """``rows`` generic configurations ``(Q, Qdot, Qddot)`` (each ``(rows, D)``) and the default
        parameters as ``(rows,)`` tensors, for checks that need some state to evaluate on."""
        D = self.n_coordinates
        opts = {"dtype": dtype, "device": device}
        base = torch.arange(1, rows * D + 1, **opts).reshape(rows, D)
        Q, Qdot, Qddot = 0.3 * torch.sin(base), 0.2 * torch.cos(1.7 * base), 0.1 * torch.sin(2.3 * base)
        p = {k: torch.full((rows,), float(v), **opts) for k, v in self.parameters.items()}
        return Q, Qdot, Qddot, p

    def check_functions(self, dtype: torch.dtype = torch.float64, device=None) -> None:
        """Evaluate the model's functions once under ``vmap`` and nested ``jacrev`` (:func:`check_transformable`).

        Checked: :meth:`kinetic_energy` and :meth:`potential_energy` (or :meth:`lagrangian` where the
        model defines it instead), and :meth:`nonconservative_force`, on :meth:`sample_state`.

        Raises:
            ValueError: naming the function and the construct that cannot be transformed.
        """
        Q, Qdot, _, p = self.sample_state(dtype=dtype, device=device)
        name = type(self).__name__
        if self._defines_lagrangian():
            check_transformable(f"{name}.lagrangian", self.lagrangian, (Q, Qdot, p), (0, 1))
        else:
            check_transformable(f"{name}.kinetic_energy", self.kinetic_energy, (Q, Qdot, p), (0, 1))
            check_transformable(f"{name}.potential_energy", self.potential_energy, (Q, p), (0,))
        if self.nonconservative_force(Q[0], Qdot[0], {k: v[0] for k, v in p.items()}) is not None:
            check_transformable(f"{name}.nonconservative_force", self.nonconservative_force, (Q, Qdot, p), (0, 1))

    def _defines_lagrangian(self) -> bool:
        return type(self).lagrangian is not LagrangianModel.lagrangian

    @property
    def has_geometry(self) -> bool:
        """Whether the model says where its body is (:meth:`points`)."""
        return bool(self.point_names)

    def points(self, Q: torch.Tensor, parameters: Mapping[str, torch.Tensor | float] | None = None) -> torch.Tensor:
        """Positions of the body's named points (:attr:`point_names`) for configurations ``Q``.

        Args:
            Q: ``(..., D)`` coordinates (any leading shape, e.g. ``(B, N, D)`` for B motions at N times).
            parameters: model parameters, floats or tensors broadcastable to ``Q.shape[:-1]`` (per
                problem values); default the model's own :attr:`parameters`.

        Returns:
            ``(..., n_points, dim)`` positions, ``dim`` 2 (a plane, ``x`` right, ``y`` up) or 3.

        Raises:
            ValueError: when the model has no geometry, or ``Q``'s last dimension is not ``D``.
        """
        if not self.has_geometry:
            raise ValueError(
                f"{type(self).__name__} has no geometry: define points(), point_names and point_parents in the "
                "model (FunctionModel: pass points=, point_names= and point_parents=) to draw or animate it"
            )
        if Q.shape[-1:] != (self.n_coordinates,):
            raise ValueError(
                f"{type(self).__name__}.points: Q must have shape (..., {self.n_coordinates}), got {tuple(Q.shape)}"
            )
        merged = {**self.parameters, **(parameters or {})}
        p = {k: torch.as_tensor(v, dtype=Q.dtype, device=Q.device) for k, v in merged.items()}
        return self._points(Q, p)

    def _points(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(passive={self.passive}, active={self.active}, parameters={self.parameters})"


def _same(a: object, b: object) -> bool:
    """Equality that treats tensors by value and anything without a plain ``==`` by identity."""
    if a is b:
        return True
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and torch.equal(a, b)
    try:
        return bool(a == b)
    except Exception:  # an == that is not a truth value (arrays, custom objects)
        return False


class FunctionModel(LagrangianModel):
    """A model built from plain functions instead of a subclass.

    Args:
        passive: passive coordinate names.
        active: active coordinate names.
        kinetic_energy: ``T(Q, Qdot, p)``; with ``potential_energy`` ``U(Q, p)`` (optional).
        lagrangian: ``L(Q, Qdot, p)``, instead of ``kinetic_energy``/``potential_energy``.
        nonconservative_force: optional ``g(Q, Qdot, p) -> (D,)``.
        parameters: parameter names and default values.
        parameter_domains: optional name -> ``"positive"``, ``"nonnegative"`` or ``"real"`` (see
            :class:`LagrangianModel`), e.g. ``{"m": "positive"}``.
        points: optional geometry ``points(Q, p) -> (..., n_points, dim)`` for ``Q`` of shape
            ``(..., D)`` and parameters broadcastable to ``Q.shape[:-1]`` (see
            :meth:`LagrangianModel.points`); needs ``point_names``.
        point_names: names of the points ``points`` returns.
        point_parents: each point's parent index (``-1`` for a root); default a chain ``(-1, 0, 1, ...)``.

    Two FunctionModels are the same model (:meth:`~LagrangianModel.difference`) only when they hold
    the same function objects: pass one model to the problems and the transcription.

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
        parameter_domains: Mapping[str, str] | None = None,
        points: Callable[..., torch.Tensor] | None = None,
        point_names: Sequence[str] | None = None,
        point_parents: Sequence[int] | None = None,
    ) -> None:
        if lagrangian is None and kinetic_energy is None:
            raise ValueError("FunctionModel: give kinetic_energy (and potential_energy) or lagrangian; got neither")
        if lagrangian is not None and (kinetic_energy is not None or potential_energy is not None):
            raise ValueError("FunctionModel: give either lagrangian or kinetic/potential energy, not both")
        self.passive = tuple(passive)
        self.active = tuple(active)
        self.default_parameters = dict(parameters or {})
        self.parameter_domains = dict(parameter_domains or {})
        self._T, self._U, self._L, self._g = kinetic_energy, potential_energy, lagrangian, nonconservative_force
        if (points is None) != (point_names is None):
            raise ValueError("FunctionModel: give points and point_names together (geometry), or neither")
        self._points_fn = points
        self.point_names = tuple(point_names or ())
        self.point_parents = (
            tuple(point_parents) if point_parents is not None else tuple(range(-1, len(self.point_names) - 1))
        )
        if len(self.point_parents) != len(self.point_names) or any(
            not -1 <= parent < i for i, parent in enumerate(self.point_parents)
        ):
            raise ValueError(
                f"FunctionModel.point_parents: expected one parent per point, each -1 or an earlier point's index, "
                f"got {self.point_parents} for {len(self.point_names)} points"
            )
        super().__init__()

    def _points(self, Q: torch.Tensor, p: Params) -> torch.Tensor:
        return self._points_fn(Q, p)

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

    def _defines_lagrangian(self) -> bool:
        return self._L is not None

    def _identity(self) -> dict[str, object]:
        names = {
            "_T": "kinetic_energy",
            "_U": "potential_energy",
            "_L": "lagrangian",
            "_g": "nonconservative_force",
            "_points_fn": "points",
        }
        return {names.get(k, k): v for k, v in super()._identity().items()}
