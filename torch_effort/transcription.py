"""Transcription: the effort and the physics constraints as functions of the basis coefficients.

Coefficient layout (documented contract): for a batch, ``x`` has shape ``(B, n)`` with
``n = D_p N_p + D_a N_a``, coordinate-major in ``Q`` order::

    x = [b_{q_1,1..N_p}, ..., b_{q_Dp,1..N_p}, b_{alpha_1,1..N_a}, ..., b_{alpha_Da,1..N_a}]

Constraints ``C`` have shape ``(B, m)``, node-major: ``C[(i, p)]`` is passive component ``p`` at
constraint ``i`` (``m = D_p (N_p + 2)``).

* ``constraints="collocation"`` (default, Eq. 18): ``C_i = A_p(t_i)`` at ``N_p + 2`` equally spaced
  times including both ends.
* ``constraints="fourier"`` (Eq. 16): ``C_i = (1/T) integral e_i(t) A_p dt`` with ``e_0 = 1`` then
  ``sin, cos(2 pi k t'/T)``, ``k = 1, 2, ...``, ``N_p + 2`` functions in all, integrated by the
  effort quadrature.

Derivatives exploit the structure of the problem: node states ``y_j = (Q, Qdot, Qddot)(t_j)`` are
linear in ``x`` through fixed basis matrices, so only small per-node derivatives (a gradient and a
``3D x 3D`` Hessian of the effort rate, a Jacobian and Hessians of ``A_p``) are taken with
``torch.func``, and the coefficient-space gradient, Jacobian and Hessian are contracted from them with
the basis matrices (a few large matrix products, no dense autograd Jacobians).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch
from torch.func import grad_and_value, jacrev, vmap

from torch_effort._batch import selects_all
from torch_effort._device import check_device
from torch_effort.basis import Basis, make_basis
from torch_effort.effort import (
    ActivePower,
    BreakingStrength,
    EffortRate,
    FullPower,
    PaperPower,
    Power,
    PowerPolynomial,
    PowerSquared,
    WeightedPower,
    make_power,
)
from torch_effort.io import ABSENT, describe_options, jsonable, record_differences
from torch_effort.model import LagrangianModel, check_transformable
from torch_effort.problem import ProblemBatch
from torch_effort.quadrature import _EIGEN_LIMIT, GaussLegendre, MappedGaussLegendre, Quadrature, Simpson

__all__ = [
    "Transcription",
    "Layout",
    "CoordinateBlock",
    "compare_records",
    "ProblemData",
    "Derivatives",
    "SizeEstimate",
    "estimate_size",
    "DEFAULT_MAX_MEMORY",
]

# Node-batched passes are split into chunks of at most this many nodes (memory bound). Smaller
# chunks (2^14) were 1.13-1.15x faster on one thread but up to 1.45x slower on two threads of this
# shared machine under load (four times the operators, each an OpenMP region).
_NODE_CHUNK = 1 << 16
# the (r, s) derivative-order pairs with r <= s: a node Hessian's own-coordinate block is symmetric
_ORDER_PAIRS = torch.triu_indices(3, 3)
# largest cached table of basis products for the Hessian assembly (numbers; 128 MiB in float64)
_PRODUCTS_LIMIT = 1 << 24
# Transcription(max_memory=...) default: the estimate (tables + one element's solve) it refuses above
DEFAULT_MAX_MEMORY = 4 << 30
# the library's own working memory at its first transforms and solve (peak RSS above the imported
# library: 84 MiB for toy 2 at N_a = 5, which includes about 40 MiB of tables)
_RUNTIME_MEMORY = 64 << 20


@dataclass(frozen=True)
class SizeEstimate:
    """What a transcription will take, estimated from its sizes alone (:func:`estimate_size`).

    Attributes:
        tables: bytes the transcription holds or passes through for one solve of one element: basis
            tables of the effort and constraint nodes, cached basis products, the Gauss-Legendre set-up
            (``numpy`` forms an ``n x n`` companion matrix up to 1000 nodes) for its rule and for the 4x finer rule that
            scores every solution (:meth:`Transcription.converged_effort`).
        per_element: bytes of one batch element's derivatives, Hessian and factors during a solve.
        setup_operations: floating-point operations of the set-up (the Gauss-Legendre eigenvalue
            problems, ``O(n^3)`` up to 1000 nodes, the recurrence's ``O(n^2)`` above).
        iteration_operations: operations per element per solver iteration (factorisations ``O(n^3)``
            in the number of coefficients ``n``, Hessian assembly).

    Measured against the peak RSS above the imported library, float64, one element, default ``N_p``
    and quadrature (estimate / measured, MiB): toy 2 at ``N_a`` = 5: 108 / 113, 10: 400 / 280 (the
    second products table, counted as an upper bound, is not built for toy 2's linear passive force),
    20: 131 / 160, 40: 366 / 361, 80: 965 / 882; 3-link chain at 20: 132 / 155, 40: 369 / 349. Toy 2 at
    ``N_a = 500``: 35107 MiB, about 9e13 operations to set up (the 40016-node converged rule's
    Gauss-Legendre eigenvalue problem) and 1e13 per iteration.
    """

    tables: int
    per_element: int
    setup_operations: float
    iteration_operations: float

    def total(self, batch_size: int = 1) -> int:
        """Bytes for a solve of ``batch_size`` elements at once."""
        return self.tables + batch_size * self.per_element

    def describe(self) -> str:
        gib = 1 << 30
        return (
            f"{self.total() / gib:.2f} GiB (tables and quadrature set-up {self.tables / gib:.2f} GiB, one "
            f"element's solve {self.per_element / gib:.2f} GiB); about {self.setup_operations:.1e} operations to "
            f"set up and {self.iteration_operations:.1e} per element per iteration"
        )


def estimate_size(
    model: LagrangianModel,
    n_active_modes: int,
    n_passive_modes: int,
    quadrature: Quadrature,
    constraints: str = "collocation",
    dtype: torch.dtype = torch.float64,
    basis: Basis | str | None = None,
) -> SizeEstimate:
    """Memory and work of a transcription, before building it; the formulas follow what
    :class:`Transcription` builds and a solve passes through.

    Measured against peak RSS: see :class:`SizeEstimate`.

    Returns:
        :class:`SizeEstimate`.
    """
    item = torch.finfo(dtype).bits // 8
    Dp, Da = model.n_passive, model.n_active
    D = Dp + Da
    K = max(n_passive_modes, n_active_modes)
    Ne = quadrature.n_nodes
    Nf = (n_passive_modes + 2) if Dp else 0  # constraint functions
    Nc = 0 if not Dp else (Nf if constraints == "collocation" else Ne)
    n, m = Dp * n_passive_modes + Da * n_active_modes, Dp * Nf
    fine = make_basis(basis).converged_quadrature(n_passive_modes, n_active_modes).n_nodes
    # Held: mode matrices (N, 3, K) of the effort and constraint nodes and their concatenation, the
    # converged rule's (cached at the end of the first solve), cached basis products; the second
    # products table ("effort+constraint") only for a model whose passive forces are not linear in the
    # node states, counted anyway (an upper bound).
    groups = ([n_passive_modes] if Dp else []) + [n_active_modes]
    tables = [3 * N * modes * (modes + 1) for modes in groups for N in (Ne, Ne + Nc)]
    tables = [size for size in tables if size <= _PRODUCTS_LIMIT]  # larger ones are not cached
    held = (3 * K * (2 * (Ne + Nc) + fine) + Nf * Ne) * item + 8 * sum(tables)
    # Passed through, one phase at a time (memory freed by one is reused by the next): numpy's float64
    # companion matrix and eigvalsh workspace (16 n^2 bytes) for a rule of at most 1000 nodes (larger
    # ones come from the O(n) recurrence), a rule's mode matrices being formed (about 6 N K
    # temporaries), or a products table being formed (float64, 3 temporaries of its size).
    gauss = [Ne] if isinstance(quadrature, GaussLegendre) else []  # rules from numpy's eigenvalue problem
    eigen = [N for N in gauss + [fine] if N <= _EIGEN_LIMIT]
    phases = [16 * N * N for N in eigen] + [6 * K * fine * item] + [24 * size for size in tables]
    total_tables = held + max(phases) + _RUNTIME_MEMORY
    # node Hessians (written once, scaled once), the Jacobian and its temporaries, the Hessian of the
    # Lagrangian, the complete QR of J^T (n x n and m x m) and the step's products
    node = 2 * 9 * D * D * (Ne + Nc * Dp)
    per_element = (node + 3 * m * n + 6 * n * n + m * m) * item
    newton = [N for N in gauss + [fine] if N > _EIGEN_LIMIT]  # ~5 Newton sweeps of the recurrence
    setup = sum(4 / 3 * N**3 for N in eigen) + sum(15.0 * N * N for N in newton) + 9 * K * (2 * (Ne + Nc) + fine)
    iteration = 4.0 * n**3 + 2.0 * n * m * m + 6.0 * (Ne + Nc) * K * K * D * D
    return SizeEstimate(int(total_tables), int(per_element), float(setup), float(iteration))


# ---- the coefficient layout and the record of a transcription -----------------------------------
@dataclass(frozen=True)
class CoordinateBlock:
    """One coordinate's coefficients in the coefficient vector ``x`` (:class:`Layout`).

    Attributes:
        name: the coordinate's name.
        passive: a passive coordinate (``N_p`` modes) or an active one (``N_a``).
        modes: its number of coefficients.
        start: the index of its first coefficient in ``x``.
    """

    name: str
    passive: bool
    modes: int
    start: int

    @property
    def stop(self) -> int:
        """One past the index of its last coefficient."""
        return self.start + self.modes

    @property
    def slice(self) -> slice:
        """``x[:, block.slice]`` are its coefficients, mode 1 first."""
        return slice(self.start, self.stop)

    @property
    def kind(self) -> str:
        """``"passive"`` or ``"active"``."""
        return "passive" if self.passive else "active"

    @property
    def mode_numbers(self) -> range:
        """The mode number ``k`` of each of its coefficients: ``1 .. modes``."""
        return range(1, self.modes + 1)


@dataclass(frozen=True)
class Layout:
    """The coefficient layout (the documented contract of the module docstring): coordinate-major in
    ``Q`` order, every passive coordinate's ``N_p`` coefficients, then every active one's ``N_a``;
    multipliers ``(m,)`` node-major, ``m = D_p (N_p + 2)``.

    It depends only on the coordinate names and the mode counts, so a file's record rebuilds it
    (``Layout(passive, active, N_p, N_a)``) without building a transcription.

    Args:
        passive, active: the coordinate names.
        n_passive_modes, n_active_modes: ``N_p`` and ``N_a``.
    """

    passive: tuple[str, ...]
    active: tuple[str, ...]
    n_passive_modes: int
    n_active_modes: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "passive", tuple(self.passive))
        object.__setattr__(self, "active", tuple(self.active))
        object.__setattr__(self, "n_passive_modes", int(self.n_passive_modes))
        object.__setattr__(self, "n_active_modes", int(self.n_active_modes))

    @property
    def blocks(self) -> tuple[CoordinateBlock, ...]:
        """One :class:`CoordinateBlock` per coordinate, in ``Q`` order."""
        out, start = [], 0
        groups = ((self.passive, True, self.n_passive_modes), (self.active, False, self.n_active_modes))
        for names, passive, modes in groups:
            for name in names:
                out.append(CoordinateBlock(name, passive, modes, start))
                start += modes
        return tuple(out)

    @property
    def coordinates(self) -> tuple[str, ...]:
        return self.passive + self.active

    @property
    def n_variables(self) -> int:
        """``n = D_p N_p + D_a N_a``."""
        return len(self.passive) * self.n_passive_modes + len(self.active) * self.n_active_modes

    @property
    def n_constraints(self) -> int:
        """``m = D_p (N_p + 2)`` (constraint functions per passive coordinate: ``N_p + 2``)."""
        return len(self.passive) * (self.n_passive_modes + 2) if self.passive else 0

    def block(self, name: str) -> CoordinateBlock:
        """The block of coordinate ``name``.

        Raises:
            ValueError: an unknown name.
        """
        for b in self.blocks:
            if b.name == name:
                return b
        raise ValueError(f"coordinate: expected one of {list(self.coordinates)}, got {name!r}")

    def mode_numbers(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """``(n,)`` the mode number ``k`` of every coefficient (``1..N_p`` per passive coordinate, then
        ``1..N_a`` per active one), on the CPU."""
        numbers = [k for b in self.blocks for k in b.mode_numbers]
        return torch.tensor(numbers, dtype=dtype) if numbers else torch.zeros(0, dtype=dtype)

    @property
    def groups(self) -> list[tuple[int, int, int, slice]]:
        """Coordinates sharing a mode count: ``(first coordinate, last + 1, modes, slice of x)``,
        the passive group first (absent when ``D_p = 0``); the transcription contracts per group."""
        Dp, Da = len(self.passive), len(self.active)
        n_p = Dp * self.n_passive_modes
        out = [(0, Dp, self.n_passive_modes, slice(0, n_p))] if Dp else []
        out.append((Dp, Dp + Da, self.n_active_modes, slice(n_p, self.n_variables)))
        return out

    def describe(self) -> dict[str, Any]:
        """The record files carry (a dataset manifest's ``config.layout``): ``n``, ``m``, ``N_a``,
        ``N_p``, ``order`` (in words), ``passive``, ``active`` and ``blocks`` (``{"coordinate",
        "start", "stop"}`` each)."""
        return {
            "n": self.n_variables,
            "m": self.n_constraints,
            "N_a": self.n_active_modes,
            "N_p": self.n_passive_modes,
            "order": "passive coordinates first, each its N_p coefficients, then the active ones, each its N_a",
            "passive": list(self.passive),
            "active": list(self.active),
            "blocks": [{"coordinate": b.name, "start": b.start, "stop": b.stop} for b in self.blocks],
        }


def _normalised(record: Mapping[str, Any]) -> dict[str, Any]:
    """A transcription record with its basis by name (absent: Appendix A, as in every file written
    before the basis was recorded) and JSON values, so that records compare field by field."""
    out = jsonable(dict(record))
    basis = out.get("basis")
    if basis is None:
        out["basis"] = make_basis(None).name
    elif isinstance(basis, dict) and set(basis) == {"name"}:  # a basis with no options: by its name
        out["basis"] = basis["name"]
    return out


def compare_records(
    saved: Mapping[str, Any],
    current: Mapping[str, Any],
    *,
    saved_name: str = "file",
    current_name: str = "transcription",
    ignore: tuple[str, ...] = (),
) -> list[str]:
    """The fields where two transcription records differ, each in words: ``"basis: file has
    'appendix_a', transcription has 'chebyshev'"``, ``"quadrature.nodes: file has 88, transcription
    has 204"``.

    A record without ``basis`` is an Appendix A one (every file written before the basis was
    recorded); a record without ``model`` is not compared on it (files keep the model in a block of
    their own).

    Args:
        saved: the record a file carries (:meth:`Transcription.record` or :meth:`Transcription.describe`).
        current: the record of the transcription at hand.
        saved_name, current_name: what to call each side in the messages.
        ignore: top-level fields not compared (e.g. ``("dtype",)``).

    Returns:
        One line per differing field, in the saved record's order; empty when they agree.
    """
    a, b = _normalised(saved), _normalised(current)
    for key in ignore:
        a.pop(key, None), b.pop(key, None)
    if "model" not in a or "model" not in b:
        a.pop("model", None), b.pop("model", None)
    order = ["basis"] + [k for k in a if k != "basis"]
    a = {k: a[k] for k in order if k in a}
    lines = []
    for path, x, y in record_differences(a, b):
        shown = [v if v == ABSENT else repr(v) for v in (x, y)]
        lines.append(f"{path}: {saved_name} has {shown[0]}, {current_name} has {shown[1]}")
    return lines


_POWERS = {FullPower.__name__: "full", ActivePower.__name__: "active", PaperPower.__name__: "paper"}


def _quadrature_from(record: Mapping[str, Any]) -> Quadrature:
    options = dict(record)
    kind = options.pop("kind", None)
    rules = {"GaussLegendre": GaussLegendre, "MappedGaussLegendre": MappedGaussLegendre, "Simpson": Simpson}
    if kind not in rules:
        raise ValueError(f"quadrature.kind: expected one of {sorted(rules)}, got {kind!r}")
    return rules[kind](**options)


def _power_from(record: Mapping[str, Any]) -> str | Power:
    kind = record.get("kind")
    if kind in _POWERS:
        return _POWERS[kind]
    if kind == WeightedPower.__name__:
        return WeightedPower(record["weights"])
    names = sorted([*_POWERS, WeightedPower.__name__])
    raise ValueError(f"power.kind: expected one of {names} (pass the transcription yourself), got {kind!r}")


def _rate_from(record: Mapping[str, Any]) -> EffortRate:
    kind = record.get("kind")
    if kind == PowerSquared.__name__:
        return PowerSquared()
    if kind == PowerPolynomial.__name__:
        return PowerPolynomial({int(k): float(v) for k, v in dict(record.get("coefficients", {})).items()})
    if kind == BreakingStrength.__name__ and not record.get("base"):  # base {}: the default P^2
        return BreakingStrength(tuple(record["strengths"]), record.get("exponent", 1.0))
    names = [PowerSquared.__name__, PowerPolynomial.__name__, BreakingStrength.__name__]
    raise ValueError(f"effort_rate.kind: expected one of {names} (pass the transcription yourself), got {kind!r}")


@dataclass
class ProblemData:
    """Per-element data the transcription needs, all with leading dimension ``B``."""

    duration: torch.Tensor  # (B,)
    scales: torch.Tensor  # (B, 3): 1, 1/T, 1/T^2
    boundary: torch.Tensor  # (B, 4, D) Eq. A1 coefficients in solver coordinates
    parameters: dict[str, torch.Tensor]  # name -> (B,)
    base_effort: torch.Tensor  # (B, Ne, 3, D) boundary part at effort nodes, s-units
    base_constraint: torch.Tensor  # (B, Nc, 3, D)
    # (B, Nc, D_p) subtracted from A_p at the collocation nodes: at a node flagged by the basis
    # (Basis.collocation_matrices) A_p at zero acceleration amplitude, else 0; None: no flagged node
    constraint_offset: torch.Tensor | None = None

    def take(self, index: torch.Tensor) -> ProblemData:
        """The rows ``index`` (the object itself when ``index`` selects every row in order)."""
        if selects_all(index, self.batch_size):
            return self
        return ProblemData(
            self.duration[index],
            self.scales[index],
            self.boundary[index],
            {k: v[index] for k, v in self.parameters.items()},
            self.base_effort[index],
            self.base_constraint[index],
            None if self.constraint_offset is None else self.constraint_offset[index],
        )

    @classmethod
    def cat(cls, parts: Sequence[ProblemData]) -> ProblemData:
        """The rows of ``parts`` one after another (each field concatenated on dimension 0)."""
        if len(parts) == 1:
            return parts[0]
        joined = {f.name: [getattr(p, f.name) for p in parts] for f in fields(cls)}

        def join(vs):
            if isinstance(vs[0], dict):
                return {n: torch.cat([v[n] for v in vs]) for n in vs[0]}
            return None if vs[0] is None else torch.cat(vs)  # constraint_offset: None for every part or none

        return cls(**{k: join(vs) for k, vs in joined.items()})

    @property
    def batch_size(self) -> int:
        return self.duration.shape[0]


@dataclass
class Derivatives:
    """Values and coefficient-space first derivatives, plus node Hessians for assembly."""

    effort: torch.Tensor  # (B,)
    constraints: torch.Tensor  # (B, m)
    effort_gradient: torch.Tensor  # (B, n)
    jacobian: torch.Tensor  # (B, m, n)
    effort_node_hessian: torch.Tensor  # (B, Ne, 3, D, 3, D), scaled to coefficient units
    force_node_hessian: torch.Tensor  # (B, Nc, Dp, 3, D, 3, D), scaled
    # complete QR (Q (B, n, n), R (B, m, m)) of the Jacobian's transpose, once a solver has factorised
    # it (torch_effort.solvers.steps.jacobian_qr), so that one iteration factorises it once
    jacobian_qr: tuple[torch.Tensor, torch.Tensor] | None = None

    def take(self, index: torch.Tensor) -> Derivatives:
        """The rows ``index`` of every field (the object itself when ``index`` selects every row in order)."""
        if selects_all(index, self.effort.shape[0]):
            return self
        qr = None if self.jacobian_qr is None else tuple(t[index] for t in self.jacobian_qr)
        return Derivatives(**{k: v[index] for k, v in self.__dict__.items() if k != "jacobian_qr"}, jacobian_qr=qr)


class Transcription:
    """The finite-dimensional problem: basis, quadrature, constraints, power and effort rate.

    Args:
        model: the animal.
        n_active_modes: ``N_a >= 1`` modes per active coordinate.
        n_passive_modes: ``N_p >= N_a`` modes per passive coordinate; default ``10 N_a`` (section V.B).
        quadrature: effort quadrature; default Gauss-Legendre with ``2 (N_p + 2)`` nodes (converged on
            the reference tasks). ``Simpson(2 * N_a)`` reproduces the paper's code.
        constraints: ``"collocation"`` (Eq. 18) or ``"fourier"`` (Eq. 16).
        power: ``"full"``, ``"active"``, ``"paper"``, a :class:`~torch_effort.effort.Power` or a callable
            (see :mod:`torch_effort.effort`).
        effort_rate: an :class:`~torch_effort.effort.EffortRate`; default ``P^2``. Built-in and user
            rates are checked against Eqs. 7-8 on construction.
        joint_limits: ``{active name: (lower, upper)}``; such a coordinate is solved through
            ``alpha = lower + (upper - lower) cos^2 x`` (section XIII), so it stays inside the limits.
        dtype, device: of every tensor the transcription makes (float64 by default).
        max_memory: bytes; refuse a transcription whose estimated memory (:func:`estimate_size`: its
            tables and quadrature set-up plus one element's solve) exceeds it. Default
            :data:`DEFAULT_MAX_MEMORY` (4 GiB); ``None`` for no limit. A batch needs about
            ``per_element`` more per element solved at once (:attr:`size`).
        basis: the trajectory basis (:mod:`torch_effort.basis`): ``"appendix_a"`` (default, the paper's
            Eq. A1) or a :class:`~torch_effort.basis.Basis`. It also sets the defaults of ``N_p``, the
            quadrature, the collocation times and the converged rule that scores every solution.

    The model's functions (energies, friction), the power and the effort rate are evaluated once here on
    a sample state under the ``torch.func`` transforms the derivatives use, so that a Python ``if`` on a
    tensor or a ``float()`` of one is reported now, naming the function.

    A transcription solves problems of its own model: :meth:`prepare` accepts a problem batch whose
    model is the same in everything but parameter values (class, coordinates, parameter names and
    domains, a :class:`~torch_effort.FunctionModel`'s functions; :meth:`LagrangianModel.difference
    <torch_effort.LagrangianModel.difference>`). Parameter values always come from the problem
    batch (``ProblemBatch.parameters``, per problem, defaulting to the values of the batch's model), never
    from the transcription's model.

    Raises:
        ValueError: bad mode counts, unknown names, limits on a passive coordinate, ``lower >= upper``,
            an effort rate violating Eqs. 7-8 or not twice differentiable, a model function, power or
            rate that cannot be transformed, an estimated size above ``max_memory``.
    """

    def __init__(
        self,
        model: LagrangianModel,
        n_active_modes: int,
        n_passive_modes: int | None = None,
        *,
        quadrature: Quadrature | None = None,
        constraints: str = "collocation",
        power: str | Power = "full",
        effort_rate: EffortRate | None = None,
        joint_limits: Mapping[str, tuple[float, float]] | None = None,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
        max_memory: float | None = DEFAULT_MAX_MEMORY,
        basis: Basis | str | None = None,
    ) -> None:
        if not isinstance(model, LagrangianModel):
            raise ValueError(f"model: expected a LagrangianModel, got {type(model).__name__}")
        if int(n_active_modes) != n_active_modes or n_active_modes < 1:
            raise ValueError(f"n_active_modes: expected an integer >= 1, got {n_active_modes!r}")
        self.basis = make_basis(basis)
        if n_passive_modes is None:
            n_passive_modes = self.basis.default_passive_modes(int(n_active_modes))
        if int(n_passive_modes) != n_passive_modes or (model.n_passive and n_passive_modes < n_active_modes):
            raise ValueError(
                f"n_passive_modes: expected an integer >= n_active_modes = {n_active_modes}, got {n_passive_modes!r}"
            )
        if constraints not in ("collocation", "fourier"):
            raise ValueError(f"constraints: expected 'collocation' or 'fourier', got {constraints!r}")
        if dtype not in (torch.float64, torch.float32):
            raise ValueError(f"dtype: expected torch.float64 or torch.float32, got {dtype}")
        self.model = model
        self.n_active_modes = int(n_active_modes)
        self.n_passive_modes = int(n_passive_modes)
        self.quadrature = (
            quadrature
            if quadrature is not None
            else self.basis.default_quadrature(self.n_passive_modes, self.n_active_modes)
        )
        if not isinstance(self.quadrature, Quadrature):
            raise ValueError(f"quadrature: expected a Quadrature, got {self.quadrature!r}")
        self.size = estimate_size(
            model, self.n_active_modes, self.n_passive_modes, self.quadrature, constraints, dtype, self.basis
        )
        if max_memory is not None and self.size.total() > max_memory:
            raise ValueError(
                f"Transcription(n_active_modes={self.n_active_modes}, n_passive_modes={self.n_passive_modes}): "
                f"estimated memory {self.size.describe()}; exceeds max_memory = {max_memory / (1 << 30):.2f} GiB. "
                "Use fewer modes, or pass max_memory=<bytes> (None: no limit) if the machine has the memory and time"
            )
        self.constraint_kind = constraints
        self.power = make_power(power, model)
        self.effort_rate = effort_rate if effort_rate is not None else PowerSquared()
        if not isinstance(self.effort_rate, EffortRate):
            raise ValueError(f"effort_rate: expected an EffortRate, got {self.effort_rate!r}")
        self.effort_rate.check_properties(force_dim=model.n_coordinates, parameters=model.parameters)
        self.dtype = dtype
        self.device = check_device(device, "device") if device is not None else torch.device("cpu")
        self.joint_limits = self._check_limits(joint_limits or {})

        Dp, Da = model.n_passive, model.n_active
        self.n_passive = Dp
        self.n_active = Da
        self.n_coordinates = Dp + Da
        self.n_variables = Dp * self.n_passive_modes + Da * self.n_active_modes
        self.n_constraint_functions = (self.n_passive_modes + 2) if Dp else 0
        self.n_constraints = Dp * self.n_constraint_functions
        self.layout = Layout(model.passive, model.active, self.n_passive_modes, self.n_active_modes)
        # groups of coordinates sharing a mode count: (first coord, last coord, modes, x slice)
        self._groups = self.layout.groups
        self._build_nodes()
        self._check_functions()

    # ---- what the transcription is (the records files carry) --------------------------------
    def describe(self) -> dict[str, Any]:
        """Everything that makes the transcription what it is, JSON-ready.

        Returns:
            ``{"model": model.describe(), "basis": basis.describe(), "N_a", "N_p", "n_variables",
            "n_constraints", "quadrature", "constraints", "power", "effort_rate", "joint_limits",
            "dtype"}``; :meth:`from_record` rebuilds the transcription from it (for a built-in model
            with built-in power, rate and quadrature).
        """
        return {"model": self.model.describe(), "basis": self.basis.describe(), **self._fields()}

    def record(self) -> dict[str, Any]:
        """The transcription block files carry (a dataset manifest's ``config.transcription``, a
        surrogate spec's ``transcription``): :meth:`describe` without the model (files keep it in a
        block of their own) and without the basis when it is the default Appendix A one (so the
        files written before there was a choice of basis, and those written since, read the same).
        :func:`compare_records` compares it with another transcription's, naming the fields."""
        basis = self.basis.describe()
        return {**({} if basis == make_basis(None).describe() else {"basis": basis}), **self._fields()}

    def _fields(self) -> dict[str, Any]:
        return jsonable(
            {
                "N_a": self.n_active_modes,
                "N_p": self.n_passive_modes,
                "n_variables": self.n_variables,
                "n_constraints": self.n_constraints,
                "quadrature": describe_options(self.quadrature),
                "constraints": self.constraint_kind,
                "power": describe_options(self.power),
                "effort_rate": describe_options(self.effort_rate),
                "joint_limits": {self.model.coordinates[i]: list(b) for i, b in sorted(self.joint_limits.items())},
                "dtype": str(self.dtype).removeprefix("torch."),
            }
        )

    @classmethod
    def from_record(cls, model: LagrangianModel, record: Mapping[str, Any], **options: Any) -> Transcription:
        """The transcription a record describes (:meth:`describe` or :meth:`record`; a record without
        ``basis`` is an Appendix A one).

        Args:
            model: the model (a file's ``model`` block rebuilt by :func:`torch_effort.models.from_record`,
                or your own); where the record has a ``model``, its class and coordinates must match.
            record: ``N_a``, ``N_p``, ``quadrature``, ``constraints``, ``power``, ``effort_rate``,
                ``joint_limits``, ``dtype`` and optionally ``basis``, ``model``.
            options: passed on to :class:`Transcription` (``device``, ``max_memory``).

        Returns:
            The transcription; its :meth:`record` equals ``record`` (every field compared).

        Raises:
            ValueError: a quadrature, power or effort rate that cannot be rebuilt from its record (a
                callable one: build the transcription yourself), a model of another class or
                coordinates, or a rebuilt transcription whose record differs (naming the fields).
        """
        want = record.get("model")
        if want is not None:
            here = model.describe()
            for key in ("class", "coordinates"):
                if want.get(key) != here[key]:
                    raise ValueError(f"model.{key}: the record has {want.get(key)!r}, the model has {here[key]!r}")
        tr = cls(
            model,
            record["N_a"],
            record["N_p"],
            quadrature=_quadrature_from(record["quadrature"]),
            constraints=record["constraints"],
            power=_power_from(record["power"]),
            effort_rate=_rate_from(record["effort_rate"]),
            joint_limits={k: tuple(v) for k, v in dict(record.get("joint_limits") or {}).items()} or None,
            dtype=getattr(torch, record.get("dtype", "float64")),
            basis=make_basis(record.get("basis")),
            **options,
        )
        diff = compare_records(record, tr.describe(), saved_name="the record", current_name="the rebuilt one")
        if diff:
            raise ValueError("record: the rebuilt transcription differs: " + "; ".join(diff))
        return tr

    # ---- set-up ----------------------------------------------------------------------------
    def _check_functions(self) -> None:
        """The user's functions under the derivatives' transforms, one at a time (see the class docstring)."""
        model = self.model
        model.check_functions(self.dtype, self.device)
        Q, Qd, Qdd, p = model.sample_state(dtype=self.dtype, device=self.device)
        A = vmap(model.generalized_force)(Q, Qd, Qdd, p)
        check_transformable(f"power {self.power!r}", self.power, (Q, Qd, Qdd, A, p), (0, 1, 2, 3))
        # the effort rate: in EffortRate.check_properties, before its grid checks

    def _check_limits(self, limits):
        out = {}
        for name, bounds in limits.items():
            i = self.model.index(name)
            if i < self.model.n_passive:
                raise ValueError(f"joint_limits: {name!r} is passive; limits apply to active coordinates only")
            lo, hi = (float(b) for b in bounds)
            if not lo < hi:
                raise ValueError(f"joint_limits[{name!r}]: expected lower < upper, got ({lo}, {hi})")
            out[i] = (lo, hi)
        return out

    def _tensor(self, a) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a), dtype=self.dtype, device=self.device)

    def _build_nodes(self) -> None:
        K = max(self.n_passive_modes, self.n_active_modes)
        s_e, w_e = self.quadrature.nodes_and_weights()
        self.effort_nodes = self._tensor(s_e)
        self.effort_weights = self._tensor(w_e)
        self.phi_effort = self.basis.mode_matrices(self.effort_nodes, K)
        self.psi_effort = self.basis.boundary_matrices(self.effort_nodes)
        if self.n_passive == 0:
            s_c = np.zeros(0)
            self.constraint_matrix = None
        elif self.constraint_kind == "collocation":
            s_c = self.basis.collocation_nodes(self.n_constraint_functions)
            self.constraint_matrix = None
        else:
            s_c = s_e
            self.constraint_matrix = self._fourier_matrix(s_e, w_e)
        self.constraint_nodes = self._tensor(s_c)
        if self.constraint_kind == "collocation" and self.n_passive:
            phi, psi, flags = self.basis.collocation_matrices(self.constraint_nodes, K)
        else:
            phi = self.basis.mode_matrices(self.constraint_nodes, K)
            psi = self.basis.boundary_matrices(self.constraint_nodes)
            flags = torch.zeros(self.constraint_nodes.shape[0], dtype=torch.bool, device=self.device)
        self.phi_constraint, self.psi_constraint, self.amplitude_nodes = phi, psi, flags
        self._phi_all = torch.cat([self.phi_effort, self.phi_constraint], dim=0)

    def _fourier_matrix(self, s, w) -> torch.Tensor:
        rows = [np.ones_like(s)]
        k = 1
        while len(rows) < self.n_constraint_functions:
            rows.append(np.sin(2 * math.pi * k * s))
            if len(rows) < self.n_constraint_functions:
                rows.append(np.cos(2 * math.pi * k * s))
            k += 1
        return self._tensor(np.stack(rows) * w[None, :])

    # ---- coordinates with joint limits ------------------------------------------------------
    def to_physical(self, X, Xd, Xdd):
        """Map solver coordinates ``(X, Xdot, Xddot)`` (each ``(..., D)``) to model coordinates
        ``(Q, Qdot, Qddot)``; the identity without joint limits."""
        if not self.joint_limits:
            return X, Xd, Xdd
        Q, Qd, Qdd = list(X.unbind(-1)), list(Xd.unbind(-1)), list(Xdd.unbind(-1))
        for i, (lo, hi) in self.joint_limits.items():
            x, xd, xdd = X[..., i], Xd[..., i], Xdd[..., i]
            span = hi - lo
            Q[i] = lo + span * torch.cos(x) ** 2
            Qd[i] = -span * torch.sin(2 * x) * xd
            Qdd[i] = -span * (2 * torch.cos(2 * x) * xd**2 + torch.sin(2 * x) * xdd)
        return torch.stack(Q, -1), torch.stack(Qd, -1), torch.stack(Qdd, -1)

    def _boundary_to_solver(self, problems: ProblemBatch):
        x0, x1 = problems.start_position.clone(), problems.end_position.clone()
        v0, v1 = problems.start_velocity.clone(), problems.end_velocity.clone()
        for i, (lo, hi) in self.joint_limits.items():
            name = self.model.coordinates[i]
            for label, pos, vel in (("start", x0, v0), ("end", x1, v1)):
                a = pos[:, i]
                inside = (a > lo) & (a < hi) | ~torch.isfinite(a)
                if not inside.all():
                    j = int((~inside).nonzero()[0])
                    raise ValueError(
                        f"{label}_position[{j}, {name!r}]: expected strictly inside the joint limits "
                        f"({lo}, {hi}), got {float(a[j])}"
                    )
                span = hi - lo
                x = torch.arccos(torch.sqrt((a - lo) / span))
                pos[:, i] = x
                vel[:, i] = vel[:, i] / (-span * torch.sin(2 * x))
        return x0, x1, v0, v1

    # ---- problem data ------------------------------------------------------------------------
    def prepare(self, problems: ProblemBatch) -> ProblemData:
        """Check ``problems`` against this transcription and precompute per-element data.

        The batch's model must be this transcription's model in everything but parameter values; the
        values used are the batch's (``problems.parameters``), see the class docstring.

        Raises:
            ValueError: if the batch is for another model, outside joint limits, an element's parameters
                make the effort rate break Eq. 7 (:meth:`EffortRate.check_elements
                <torch_effort.effort.EffortRate.check_elements>`), or the model's mass matrix is not positive
                definite at an element's start or end state (naming the element, the state and the
                coordinates).
        """
        difference = self.model.difference(problems.model)
        if difference is not None:
            raise ValueError(
                f"problems.model: expected the transcription's model {type(self.model).__name__} (parameter values "
                f"may differ: the problems' are used), got a different model ({difference})"
            )
        problems = problems.to(self.dtype, self.device)
        self.effort_rate.check_elements(problems.parameters, self.n_coordinates)
        self._check_boundary_mass(problems)
        x0, x1, v0, v1 = self._boundary_to_solver(problems)
        T = problems.duration
        boundary = self.basis.boundary_coefficients(x0, x1, v0, v1, T)
        scales = torch.stack([torch.ones_like(T), 1 / T, 1 / T**2], dim=1)
        base_e = torch.einsum("jrc,bcd->bjrd", self.psi_effort, boundary)
        base_c = torch.einsum("jrc,bcd->bjrd", self.psi_constraint, boundary)
        data = ProblemData(T, scales, boundary, dict(problems.parameters), base_e, base_c)
        if bool(self.amplitude_nodes.any()):
            data.constraint_offset = self._constraint_offset(data)
        return data

    def _constraint_offset(self, data: ProblemData) -> torch.Tensor:
        """``(B, Nc, D_p)``: ``A_p`` at the flagged collocation nodes with the acceleration amplitude set
        to zero (every mode has zero value and velocity there, so this is fixed by the boundary data);
        subtracted, it leaves ``M_p(Q_end) a``, linear in the coefficients."""
        flags = self.amplitude_nodes
        Y = data.base_constraint[:, flags] * data.scales[:, None, :, None]
        Y = torch.cat([Y[:, :, :2], torch.zeros_like(Y[:, :, 2:])], dim=2)
        offset = data.base_constraint.new_zeros(data.batch_size, flags.shape[0], self.n_passive)
        offset[:, flags] = self._map_nodes(self._node_passive_force, Y, data.parameters)
        return offset

    def _check_boundary_mass(self, problems: ProblemBatch) -> None:
        """The mass matrix at every finite element's start and end state, in one batched check."""
        finite = problems.finite
        Q = torch.cat([problems.start_position, problems.end_position])
        Qd = torch.cat([problems.start_velocity, problems.end_velocity])
        p = {k: torch.cat([v, v]) for k, v in problems.parameters.items()}
        check = self.model.mass_matrix_check(Q, Qd, p)
        bad = check.bad & torch.cat([finite, finite])
        if bad.any():
            row = int(bad.nonzero()[0])
            B = problems.batch_size
            element, state = row % B, ("start", "end")[row // B]
            values = {k: float(v[row]) for k, v in p.items()}
            raise ValueError(
                f"problems: {self.model.describe_mass_defect(float(check.eigenvalue[row]), check.share[row])} at the "
                f"{state} state of element {element} of {type(self.model).__name__} (parameters {values}); a physical "
                "kinetic energy is positive definite in the velocities, and Lagrange's passive equations need it "
                "to be invertible"
            )

    def mass_defects(self, data: ProblemData, x: torch.Tensor) -> tuple[torch.Tensor, list[str]]:
        """Elements whose mass matrix is not positive definite at some effort node, batched over elements and nodes.

        Args:
            data: per-element problem data (:meth:`prepare`), ``B`` rows.
            x: ``(B, n)`` coefficients.

        Returns:
            ``(bad (B,) bool, descriptions)``: one line per bad element (in order), naming the
            coordinates and the time of its worst node.
        """
        B, N = x.shape[0], self.effort_nodes.shape[0]
        Y = self._states(x, data.base_effort, self.phi_effort, data.scales)  # (B, N, 3, D)
        Q, Qd, _ = self.to_physical(Y[:, :, 0], Y[:, :, 1], Y[:, :, 2])
        p = {k: v[:, None].expand(B, N).reshape(-1) for k, v in data.parameters.items()}
        check = self.model.mass_matrix_check(Q.reshape(B * N, -1), Qd.reshape(B * N, -1), p)
        bad = check.bad.reshape(B, N)
        # the worst node: the smallest eigenvalue among the bad ones (a non-finite one first)
        eig = torch.where(bad, check.eigenvalue.reshape(B, N).nan_to_num(-math.inf), math.inf)
        worst = eig.argmin(dim=1)
        rows = torch.arange(B, device=x.device) * N + worst
        lines = []
        for i in bad.any(dim=1).nonzero().squeeze(1).tolist():  # formatting only, over the bad elements
            j = int(rows[i])
            t = float(self.effort_nodes[worst[i]] * data.duration[i])
            lines.append(
                f"{self.model.describe_mass_defect(float(check.eigenvalue[j]), check.share[j])} at t0 + {t:.4g}"
            )
        return bad.any(dim=1), lines

    # ---- trajectory at nodes -----------------------------------------------------------------
    def split(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Coefficients per group: ``[(B, D_p, N_p), (B, D_a, N_a)]`` (passive group absent if D_p = 0)."""
        B = x.shape[0]
        return [x[:, sl].reshape(B, d1 - d0, K) for d0, d1, K, sl in self._groups]

    def _states(self, x, base, phi, scales) -> torch.Tensor:
        """Physical node states ``(B, N, 3, D)`` in solver coordinates."""
        parts = [
            torch.einsum("jrk,bdk->bjrd", phi[:, :, :K], c) for (_, _, K, _), c in zip(self._groups, self.split(x))
        ]
        return (base + torch.cat(parts, dim=-1)) * scales[:, None, :, None]

    def states_at(self, data: ProblemData, x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Solver-coordinate states at normalised times: the one evaluator of the basis expansion.

        Args:
            data: per-element problem data (:meth:`prepare`), ``B`` rows.
            x: ``(B, n)`` coefficients.
            s: ``(N,)`` normalised times in ``[0, 1]`` shared by every element, or ``(B, N)`` per element.

        Returns:
            ``(B, N, 3, D)``: value, first and second physical time derivative of every coordinate.

        Raises:
            ValueError: ``s`` neither ``(N,)`` nor ``(B, N)``.
        """
        K = max(self.n_passive_modes, self.n_active_modes)
        if s.ndim == 1:  # shared times: one set of basis matrices for the whole batch
            base = torch.einsum("jrc,bcd->bjrd", self.basis.boundary_matrices(s), data.boundary)
            return self._states(x, base, self.basis.mode_matrices(s, K), data.scales)
        B = x.shape[0]
        if s.ndim != 2 or s.shape[0] != B:
            raise ValueError(f"s: expected shape (N,) or ({B}, N), got {tuple(s.shape)}")
        N, flat = s.shape[1], s.reshape(-1)
        psi = self.basis.boundary_matrices(flat).reshape(B, N, 3, -1)
        phi = self.basis.mode_matrices(flat, K).reshape(B, N, 3, K)
        base = torch.einsum("bjrc,bcd->bjrd", psi, data.boundary)
        groups = zip(self._groups, self.split(x))
        parts = [torch.einsum("bjrk,bdk->bjrd", phi[..., :modes], c) for (_, _, modes, _), c in groups]
        return (base + torch.cat(parts, dim=-1)) * data.scales[:, None, :, None]

    # ---- per-node physics (one node; batched by vmap) -------------------------------------------
    def node_physics(self, y: torch.Tensor, p) -> tuple[torch.Tensor, ...]:
        """``(Q, Qdot, Qddot, A, P)`` at one node from its solver state ``y`` of shape ``(3, D)``."""
        Q, Qd, Qdd = self.to_physical(y[0], y[1], y[2])
        A = self.model.generalized_force(Q, Qd, Qdd, p)
        P = self.power(Q, Qd, Qdd, A, p)
        return Q, Qd, Qdd, A, P

    def _node_rate(self, y, p):
        _, _, _, A, P = self.node_physics(y, p)
        return self.effort_rate(P, A, p)

    def _node_passive_force(self, y, p):
        Q, Qd, Qdd = self.to_physical(y[0], y[1], y[2])
        return self.model.generalized_force(Q, Qd, Qdd, p)[: self.n_passive]

    def _node_rate_derivatives(self, y, p):
        def inner(yy):
            g, v = grad_and_value(self._node_rate)(yy, p)
            return g, (g, v)

        h, (g, v) = jacrev(inner, has_aux=True)(y)
        return v, g, h

    def _node_force_derivatives(self, y, p):
        def jac_and_value(yy):
            def f(z):
                a = self._node_passive_force(z, p)
                return a, a

            jac, a = jacrev(f, has_aux=True)(yy)
            return jac, (jac, a)

        h, (j, a) = jacrev(jac_and_value, has_aux=True)(y)
        return a, j, h

    def _map_nodes(self, fn, Y: torch.Tensor, params: dict[str, torch.Tensor], factors=None):
        """Apply a one-node function over ``(B, N, 3, D)`` states, chunked over the batch.

        ``factors``: optional, one per output, ``None`` or a tensor with leading dimension ``B`` that
        broadcasts against that output; it is multiplied in as each chunk is written (no second pass
        over the large node Hessians).
        """
        B, N = Y.shape[:2]
        batched = vmap(vmap(fn, in_dims=(0, None)), in_dims=(0, 0))
        if B * N <= _NODE_CHUNK or B <= 1:
            part = batched(Y, params)
            if factors is None:
                return part
            return tuple(p if f is None else p * f for p, f in zip(part, factors))
        step = max(1, _NODE_CHUNK // N)
        outs = None
        for i in range(0, B, step):
            part = batched(Y[i : i + step], {k: v[i : i + step] for k, v in params.items()})
            single = not isinstance(part, tuple)
            parts = (part,) if single else part
            if outs is None:
                outs = [p.new_empty((B,) + p.shape[1:]) for p in parts]
            for j, (out, p) in enumerate(zip(outs, parts)):
                f = None if factors is None else factors[j]
                if f is None:
                    out[i : i + step] = p
                else:
                    torch.mul(p, f[i : i + step], out=out[i : i + step])
        return outs[0] if single else tuple(outs)

    # ---- objective and constraints -----------------------------------------------------------
    def effort(self, data: ProblemData, x: torch.Tensor, quadrature: Quadrature | None = None) -> torch.Tensor:
        """``(B,)`` effort ``F`` under this transcription's rule, or under ``quadrature``."""
        if quadrature is None:
            s, w = self.effort_nodes, self.effort_weights
            Y = self._states(x, data.base_effort, self.phi_effort, data.scales)
        else:
            s, w, phi, psi = self._rule_matrices(quadrature)
            base = torch.einsum("jrc,bcd->bjrd", psi, data.boundary)
            Y = self._states(x, base, phi, data.scales)
        f = self._map_nodes(self._node_rate, Y, data.parameters)
        return data.duration * (f * w).sum(dim=1)

    def _rule_matrices(self, quadrature: Quadrature):
        """Nodes, weights and basis matrices of another rule, built once per rule."""
        cache = self.__dict__.setdefault("_rule_cache", {})
        if quadrature not in cache:
            s_np, w_np = quadrature.nodes_and_weights()
            s = self._tensor(s_np)
            K = max(self.n_passive_modes, self.n_active_modes)
            cache[quadrature] = (s, self._tensor(w_np), self.basis.mode_matrices(s, K), self.basis.boundary_matrices(s))
        return cache[quadrature]

    def converged_effort(self, data: ProblemData, x: torch.Tensor) -> torch.Tensor:
        """``(B,)`` effort of the same coefficients under a converged Gauss-Legendre rule."""
        return self.effort(data, x, self.basis.converged_quadrature(self.n_passive_modes, self.n_active_modes))

    def constraints(self, data: ProblemData, x: torch.Tensor) -> torch.Tensor:
        """``(B, m)`` constraint values (see module docstring for the layout)."""
        B = x.shape[0]
        if self.n_constraints == 0:
            return x.new_zeros(B, 0)
        Y = self._states(x, data.base_constraint, self.phi_constraint, data.scales)
        a = self._map_nodes(self._node_passive_force, Y, data.parameters)  # (B, Nc, Dp)
        if data.constraint_offset is not None:
            a = a - data.constraint_offset
        if self.constraint_matrix is not None:
            a = torch.einsum("ci,bip->bcp", self.constraint_matrix, a)
        return a.reshape(B, -1)

    def objective_and_constraints(self, data: ProblemData, x: torch.Tensor):
        """``(F (B,), C (B, m))`` values only (used by line searches)."""
        return self.effort(data, x), self.constraints(data, x)

    # ---- derivatives -------------------------------------------------------------------------
    def _contract_gradient(self, phi, G) -> torch.Tensor:
        """Coefficient gradient ``(B, n)`` from scaled node gradients ``G (B, N, 3, D)``."""
        B = G.shape[0]
        return torch.cat(
            [
                torch.einsum("jrk,bjrd->bdk", phi[:, :, :K], G[..., d0:d1]).reshape(B, -1)
                for d0, d1, K, _ in self._groups
            ],
            dim=1,
        )

    def derivatives(self, data: ProblemData, x: torch.Tensor) -> Derivatives:
        """Values, gradient of ``F``, Jacobian of ``C`` and node Hessians at ``x``."""
        B = x.shape[0]
        sc = data.scales  # (B, 3)
        T = data.duration
        Ye = self._states(x, data.base_effort, self.phi_effort, sc)
        w = self.effort_weights
        # node derivatives to coefficient units: quadrature weight T w_j, and 1/T^r per order r
        grad_factor = (T[:, None] * w[None, :])[:, :, None, None] * sc[:, None, :, None]  # (B, Ne, 3, 1)
        hess_factor = grad_factor[..., None, None] * sc[:, None, None, None, :, None]  # (B, Ne, 3, 1, 3, 1)
        f, G, H = self._map_nodes(
            self._node_rate_derivatives, Ye, data.parameters, factors=(None, grad_factor, hess_factor)
        )
        effort = T * (f * w).sum(dim=1)
        grad = self._contract_gradient(self.phi_effort, G)
        n, m = self.n_variables, self.n_constraints
        D = self.n_coordinates
        if m == 0:
            no_force = x.new_zeros(B, 0, 0, 3, D, 3, D)
            return Derivatives(effort, x.new_zeros(B, 0), grad, x.new_zeros(B, 0, n), H, no_force)
        Yc = self._states(x, data.base_constraint, self.phi_constraint, sc)
        jac_factor = sc[:, None, None, :, None]  # (B, 1, 1, 3, 1)
        hess_factor = jac_factor[..., None, None] * sc[:, None, None, None, None, :, None]
        # ja: (B, Nc, Dp, 3, D); ha: (B, Nc, Dp, 3, D, 3, D), both in coefficient units
        a, ja, ha = self._map_nodes(
            self._node_force_derivatives, Yc, data.parameters, factors=(None, jac_factor, hess_factor)
        )
        if data.constraint_offset is not None:
            a = a - data.constraint_offset
        phi = self.phi_constraint
        Ja = torch.cat(
            [
                torch.einsum("irk,biprd->bipdk", phi[:, :, :K], ja[..., d0:d1]).flatten(-2)
                for d0, d1, K, _ in self._groups
            ],
            dim=-1,
        )  # (B, Nc, Dp, n)
        if self.constraint_matrix is not None:
            a = torch.einsum("ci,bip->bcp", self.constraint_matrix, a)
            Ja = torch.einsum("ci,bipn->bcpn", self.constraint_matrix, Ja)
        return Derivatives(effort, a.reshape(B, m), grad, Ja.reshape(B, m, n), H, ha)

    def _symmetric_products(self, key: str, phi: torch.Tensor, K: int):
        """Packed products of one group's basis with itself, built once per node set ``key``.

        Returns ``None`` where the table would exceed ``_PRODUCTS_LIMIT`` numbers, else
        ``(products (6N, K(K+1)/2), row, col)``: row ``(j, r <= s)`` and column ``(k <= l)`` hold
        ``(phi[j,r,k] phi[j,s,l] + phi[j,s,k] phi[j,r,l]) / 2`` (a quarter of it where ``r = s``), to be
        contracted with ``h_rs + h_sr``; ``row, col`` give each packed column's ``(k, l)``.
        """
        cache = self.__dict__.setdefault("_product_cache", {})
        N = phi.shape[0]
        if 3 * N * K * (K + 1) > _PRODUCTS_LIMIT:
            return None
        if (key, K) not in cache:
            r, s = _ORDER_PAIRS.to(phi.device)
            row, col = torch.triu_indices(K, K, device=phi.device)
            basis = phi[:, :, :K].double()  # formed in float64, rounded once to phi's dtype below
            packed = basis[:, r][:, :, row] * basis[:, s][:, :, col] + basis[:, s][:, :, row] * basis[:, r][:, :, col]
            # the node factor is h_rs + h_sr, so r = s counts 2 h_rr (the 2 phi phi above): a quarter
            packed = packed * torch.where(r == s, 0.25, 0.5).to(packed.dtype)[None, :, None]
            cache[key, K] = (packed.reshape(N * 6, -1).to(phi.dtype).contiguous(), row, col)
        return cache[key, K]

    def _assemble(self, key: str, phi: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """``sum_j M_j^T h_j M_j`` as ``(B, n, n)`` from node Hessians ``h (B, N, 3, D, 3, D)``.

        A coordinate's own block (``d = e``; the largest is a passive coordinate's ``N_p x N_p``) is
        one GEMM of the symmetrised node Hessians ``(B, 6N)`` with the packed products of the basis
        (:meth:`_symmetric_products`, cached per node set ``key``), then unpacked; within a group the
        block ``(e, d)`` is the transpose of ``(d, e)``. Every other block, and an own block whose
        table would be too large: one batched product over nodes with the basis on the right (a
        contraction of length 3), then one large matrix product with the basis on the left over all
        nodes and derivative orders at once (length ``3N``). Batch chunks bound the intermediates to
        about 2^24 numbers.
        """
        B, N = h.shape[:2]
        out = h.new_empty(B, self.n_variables, self.n_variables)
        r, s = _ORDER_PAIRS.to(h.device)
        for gi, (a0, a1, Ka, sa) in enumerate(self._groups):
            left = phi[:, :, :Ka].reshape(N * 3, Ka).T  # (Ka, 3N)
            table = self._symmetric_products(key, phi, Ka)
            for b0, b1, Kb, sb in self._groups[gi:]:
                da, db = a1 - a0, b1 - b0
                same = sa == sb
                packed_own = same and table is not None
                pairs = [(d, e) for d in range(da) for e in range(db) if not packed_own or d < e]
                right = phi[:, :, :Kb].contiguous()  # (N, 3, Kb)
                step = max(1, (1 << 24) // max(1, N * 3 * len(pairs) * Kb, N * 6 + da * Ka * db * Kb))
                for i in range(0, B, step):
                    hb = h[i : i + step, :, :, a0:a1, :, b0:b1]  # (b, j, r, d, s, e)
                    c = hb.shape[0]
                    blk = h.new_empty(c, da, Ka, db, Kb)
                    if packed_own:
                        products, row, col = table
                        for d in range(da):
                            hd = hb[:, :, :, d, :, d]  # (b, j, r, s)
                            packed = (hd[:, :, r, s] + hd[:, :, s, r]).reshape(c, N * 6) @ products
                            own = blk[:, d, :, d, :]
                            own[:, row, col] = packed
                            own[:, col, row] = packed
                    if pairs:
                        he = torch.stack([hb[:, :, :, d, :, e] for d, e in pairs], dim=1)  # (b, P, j, r, s)
                        V = torch.bmm(he.permute(2, 3, 0, 1, 4).reshape(N, 3 * c * len(pairs), 3), right)
                        w = (left @ V.reshape(N * 3, c * len(pairs) * Kb)).reshape(Ka, c, len(pairs), Kb)
                        for p, (d, e) in enumerate(pairs):
                            blk[:, d, :, e, :] = w[:, :, p].transpose(0, 1)
                            if packed_own:
                                blk[:, e, :, d, :] = w[:, :, p].permute(1, 2, 0)
                    blk = blk.reshape(c, da * Ka, db * Kb)
                    out[i : i + step, sa, sb] = blk
                    if not same:
                        out[i : i + step, sb, sa] = blk.mT
        return out

    def lagrangian_hessian(self, data: ProblemData, d: Derivatives, multipliers: torch.Tensor) -> torch.Tensor:
        """``(B, n, n)`` Hessian of ``F + multipliers . C`` in coefficient space."""
        H = d.effort_node_hessian
        if self.n_constraints == 0:
            return self._assemble("effort", self.phi_effort, H)
        B = multipliers.shape[0]
        nu = multipliers.reshape(B, self.n_constraint_functions, self.n_passive)
        if self.constraint_matrix is not None:
            nu = torch.einsum("ci,bcp->bip", self.constraint_matrix, nu)
            hc = torch.einsum("bip,biprdse->birdse", nu, d.force_node_hessian)
            return self._assemble("effort", self.phi_effort, H + hc)
        if not bool(d.force_node_hessian.any()):  # A_p linear in the node states (toy 2): no curvature term
            return self._assemble("effort", self.phi_effort, H)
        hc = torch.einsum("bip,biprdse->birdse", nu, d.force_node_hessian)
        return self._assemble("effort+constraint", self._phi_all, torch.cat([H, hc], dim=1))

    # ---- evaluation at arbitrary times -------------------------------------------------------
    def fit(self, data: ProblemData, s: torch.Tensor, position: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        """Coefficients whose motion is closest to given positions and velocities, in least squares.

        For moving a motion between transcriptions (another basis or other mode counts): sample the old
        solution (``Solution.evaluate``) on a grid inside ``(0, 1)`` and fit. Each coordinate is fitted
        on its own, positions and ``T``-scaled velocities weighted alike, in solver coordinates (a
        joint-limited coordinate's map is undone first).

        Args:
            data: this transcription's problem data (:meth:`prepare`), ``B`` rows.
            s: ``(N,)`` normalised times, shared by every element.
            position, velocity: ``(B, N, D)`` model-coordinate positions and velocities at ``s``.

        Returns:
            ``(B, n)`` coefficients.

        Raises:
            ValueError: shapes that do not match.
        """
        B, D = data.batch_size, self.n_coordinates
        if s.ndim != 1 or position.shape != (B, s.shape[0], D) or velocity.shape != position.shape:
            raise ValueError(
                f"fit: expected s (N,) and position, velocity ({B}, N, {D}), got {tuple(s.shape)}, "
                f"{tuple(position.shape)}, {tuple(velocity.shape)}"
            )
        X, Xd = position.clone(), velocity.clone()
        for i, (lo, hi) in self.joint_limits.items():  # alpha = lo + span cos^2 x
            span = hi - lo
            x = torch.arccos(torch.sqrt(((position[..., i] - lo) / span).clamp(0.0, 1.0)))
            X[..., i] = x
            Xd[..., i] = velocity[..., i] / (-span * torch.sin(2 * x))
        K = max(self.n_passive_modes, self.n_active_modes)
        phi = self.basis.mode_matrices(s, K)[:, :2]  # (N, 2, K): value and s-derivative
        base = torch.einsum("jrc,bcd->bjrd", self.basis.boundary_matrices(s)[:, :2], data.boundary)
        target = torch.stack([X, Xd * data.duration[:, None, None]], dim=2) - base  # (B, N, 2, D), s units
        out = []
        for d0, d1, modes, _ in self._groups:
            A = phi[..., :modes].reshape(-1, modes)  # (2N, K)
            rhs = target[..., d0:d1].reshape(B, -1, d1 - d0)  # (B, 2N, d)
            coef = torch.linalg.lstsq(A.expand(B, *A.shape), rhs).solution  # (B, K, d)
            out.append(coef.transpose(1, 2).reshape(B, -1))
        return torch.cat(out, dim=1)

    def evaluate(self, data: ProblemData, x: torch.Tensor, times: torch.Tensor) -> dict[str, torch.Tensor]:
        """Model quantities at normalised times (:meth:`states_at`, then the node physics).

        Args:
            data: per-element problem data (:meth:`prepare`).
            x: ``(B, n)`` coefficients.
            times: ``(N,)`` normalised times in ``[0, 1]`` shared by every element, or ``(B, N)`` per element.

        Returns:
            dict with ``position``, ``velocity``, ``acceleration``, ``force`` ``(B, N, D)`` and
            ``power`` ``(B, N)``, in model coordinates.

        Raises:
            ValueError: ``times`` neither ``(N,)`` nor ``(B, N)``.
        """
        Y = self.states_at(data, x, times)
        Q, Qd, Qdd, A, P = self._map_nodes(self.node_physics, Y, data.parameters)
        return {"position": Q, "velocity": Qd, "acceleration": Qdd, "force": A, "power": P}
