"""Boundary-value problems: a batch of start/end postures and velocities, durations and parameters.

Every input of a problem has a column name (:data:`COLUMNS`), one vocabulary for every file and
wing: ``start.<q>``, ``end.<q>``, ``start_velocity.<q>``, ``end_velocity.<q>`` (``<q>`` a coordinate),
``t0``, ``t1``, ``duration`` (``t1 - t0``) and ``parameters.<p>`` (``<p>`` a model parameter).
:meth:`ProblemBatch.column`, :meth:`~ProblemBatch.with_column`, :meth:`~ProblemBatch.columns` and
:meth:`ProblemBatch.from_columns` read and write a batch by them; :func:`parse_column` is the one
place a column name is checked, and :func:`check_names` the one place names given by group (a
mapping of coordinate or parameter names) are.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import torch

from torch_effort._device import check_device
from torch_effort.model import LagrangianModel

__all__ = ["ProblemBatch", "COLUMNS", "BOUNDARY_GROUPS", "column_names", "parse_column", "check_names"]

COLUMNS = (
    "duration",
    "t0",
    "t1",
    "parameters.<name>",
    "start.<q>",
    "end.<q>",
    "start_velocity.<q>",
    "end_velocity.<q>",
)
"""The column names of a problem's inputs (``<name>``: a model parameter, ``<q>``: a coordinate)."""

BOUNDARY_GROUPS = {
    "start": "start_position",
    "end": "end_position",
    "start_velocity": "start_velocity",
    "end_velocity": "end_velocity",
}
"""The per-coordinate column groups, in layout order, and the :class:`ProblemBatch` field of each."""


def column_names(
    coordinates: Sequence[str], parameters: Sequence[str] = (), times: Sequence[str] = ("t0", "t1", "duration")
) -> list[str]:
    """The columns of problems in the library's order: every group of :data:`BOUNDARY_GROUPS` with one
    column per coordinate (``Q`` order), then ``times``, then ``parameters.<p>`` for ``parameters``.

    A dataset shard's input columns are ``column_names(model.coordinates, varying)``, a surrogate's
    inputs ``column_names(model.coordinates, varying, times=("duration",))``.

    Returns:
        ``4 D + len(times) + len(parameters)`` names.
    """
    names = [f"{group}.{q}" for group in BOUNDARY_GROUPS for q in coordinates]
    return names + list(times) + [f"parameters.{p}" for p in parameters]


def parse_column(model: LagrangianModel, name: str, label: str = "column") -> tuple[str, str | None]:
    """The one validator of column names: ``(kind, item)`` of ``name`` for ``model``: ``("duration",
    None)``, ``("t0", None)``, ``("t1", None)``, ``("parameters", p)`` or ``(group, q)`` for a group of
    :data:`BOUNDARY_GROUPS` and a coordinate ``q``.

    Raises:
        ValueError: naming ``label``, the name given and what is expected.
    """
    if name in ("duration", "t0", "t1"):
        return name, None
    group, _, item = str(name).partition(".")
    if group == "parameters" and item in model.parameters:
        return group, item
    if group in BOUNDARY_GROUPS and item in model.coordinates:
        return group, item
    raise ValueError(
        f"{label}: {name!r} is not an input of a {type(model).__name__} problem; expected one of {list(COLUMNS)} "
        f"with a parameter of {sorted(model.parameters)} or a coordinate of {list(model.coordinates)}"
    )


def check_names(
    model: LagrangianModel, label: str, names, *, kind: str = "coordinates", required: bool = False
) -> None:
    """The one validator of names given by group: every name of ``names`` is a coordinate (``kind=
    "coordinates"``) or a parameter (``"parameters"``) of ``model``; with ``required``, every coordinate
    is among them.

    Raises:
        ValueError: ``"<label>: unknown coordinates [...]; the model has [...]"``, ``"<label>: missing
            coordinates [...]"`` or ``"<label>: unknown names [...]; the model has [...]"``.
    """
    if kind == "parameters":
        unknown = sorted(set(names) - set(model.parameters))
        if unknown:
            raise ValueError(f"{label}: unknown names {unknown}; the model has {sorted(model.parameters)}")
        return
    unknown = sorted(set(names) - set(model.coordinates))
    if unknown:
        raise ValueError(f"{label}: unknown coordinates {unknown}; the model has {list(model.coordinates)}")
    missing = [n for n in model.coordinates if n not in set(names)]
    if required and missing:
        raise ValueError(f"{label}: missing coordinates {missing} (every coordinate needs a value)")


def _tensor(name: str, value, dtype, device) -> torch.Tensor:
    """``value`` as a tensor, or a ``ValueError`` naming the argument."""
    try:
        return torch.as_tensor(value, dtype=dtype, device=device)
    except (TypeError, ValueError, RuntimeError) as e:
        raise ValueError(f"{name}: expected a number, a sequence of numbers or a tensor, got {value!r} ({e})") from e


def _rows(t: torch.Tensor, width: int | None) -> int | None:
    """The batch size a value asks for: rows of a ``(B, width)`` / ``(B,)`` value, ``None`` for one
    that broadcasts (a ``(width,)`` posture, a scalar, a single row)."""
    if width is None:
        return int(t.shape[0]) if t.ndim == 1 and t.shape[0] != 1 else None
    return int(t.shape[0]) if t.ndim == 2 and t.shape[0] != 1 else None


def _as_batch(name: str, t: torch.Tensor, batch: int, width: int) -> torch.Tensor:
    """A ``(width,)``, ``(1, width)`` or ``(batch, width)`` value as ``(batch, width)``."""
    if t.ndim == 1 and t.shape[0] == width:
        t = t[None]
    if t.ndim != 2 or t.shape[1] != width or t.shape[0] not in (1, batch):
        shapes = f"({width},) or (1, {width})" + (f" or ({batch}, {width})" if batch != 1 else "")
        raise ValueError(f"{name}: expected shape {shapes}, got {tuple(t.shape)}")
    return t.expand(batch, width).clone() if t.shape[0] != batch else t


def _as_column(name: str, t: torch.Tensor, batch: int) -> torch.Tensor:
    """A scalar, ``(1,)`` or ``(batch,)`` value as ``(batch,)``."""
    if t.ndim == 0 or t.shape == (1,):
        return t.reshape(()).expand(batch).clone()
    if t.shape != (batch,):
        raise ValueError(f"{name}: expected a scalar or shape ({batch},), got {tuple(t.shape)}")
    return t


@dataclass
class ProblemBatch:
    """``B`` least-effort problems for one model, batched on dimension 0.

    Positions and velocities are in ``Q`` order (passive first, then active), shape ``(B, D)``;
    times are ``(B,)``; ``parameters`` maps model parameter names to ``(B,)`` values (others keep
    the model's values). Every argument broadcasts along the batch: a ``(D,)`` posture or velocity,
    a scalar time or parameter stands for all ``B`` elements, and ``B`` is the one batch size the
    batched arguments share (1 when none is batched). So
    ``ProblemBatch(model, [0.0, 0.0], [pi, 0.0], t1=torch.tensor([58.0, 60.0, 62.0]))`` is three
    problems that differ only in duration.

    Non-finite values are allowed here and recorded in :attr:`finite`; the solver raises on them by
    default (``throw=True``) or gives those elements the ``NONFINITE_INPUT`` status.

    Raises:
        ValueError: a value that is not numeric, wrong shapes, batched arguments whose batch sizes
            differ, ``t1 <= t0``, or an unknown parameter name.
    """

    model: LagrangianModel
    start_position: torch.Tensor
    end_position: torch.Tensor
    start_velocity: torch.Tensor | None = None
    end_velocity: torch.Tensor | None = None
    t0: torch.Tensor | float = 0.0
    t1: torch.Tensor | float = 1.0
    parameters: Mapping[str, torch.Tensor | float] = field(default_factory=dict)
    dtype: torch.dtype = torch.float64
    device: torch.device | str | None = None

    def __post_init__(self) -> None:
        D = self.model.n_coordinates
        dt = self.dtype
        check_names(self.model, "parameters", self.parameters, kind="parameters")
        if self.device is not None:
            self.device = check_device(self.device, "device")
        x0 = _tensor("start_position", self.start_position, dt, self.device)
        dev = x0.device
        self.device = dev
        rows = {"start_position": (x0, D)}
        for name in ("end_position", "start_velocity", "end_velocity"):
            if getattr(self, name) is not None:
                rows[name] = (_tensor(name, getattr(self, name), dt, dev), D)
        for name in ("t0", "t1"):
            rows[name] = (_tensor(name, getattr(self, name), dt, dev), None)
        for name, default in self.model.parameters.items():
            label = f"parameters[{name!r}]"
            rows[label] = (_tensor(label, self.parameters.get(name, default), dt, dev), None)
        asked = {name: n for name, (t, width) in rows.items() if (n := _rows(t, width)) is not None}
        sizes = sorted(set(asked.values()))
        if len(sizes) > 1:
            by_size = "; ".join(f"{n}: {', '.join(k for k, v in asked.items() if v == n)}" for n in sizes)
            raise ValueError(f"batch sizes disagree: every batched argument must have the same rows ({by_size})")
        B = sizes[0] if sizes else 1
        self.start_position = _as_batch("start_position", x0, B, D)
        self.end_position = _as_batch("end_position", rows["end_position"][0], B, D)
        for name in ("start_velocity", "end_velocity"):
            value = _as_batch(name, rows[name][0], B, D) if name in rows else torch.zeros(B, D, dtype=dt, device=dev)
            setattr(self, name, value)
        for name in ("t0", "t1"):
            setattr(self, name, _as_column(name, rows[name][0], B))
        backwards = ~(self.t1 > self.t0) & torch.isfinite(self.t0) & torch.isfinite(self.t1)
        if backwards.any():
            i = int(backwards.nonzero()[0])
            raise ValueError(
                f"t1: expected t1 > t0 for every element, "
                f"got t0={float(self.t0[i])}, t1={float(self.t1[i])} at element {i}"
            )
        self.parameters = {
            name: _as_column(f"parameters[{name!r}]", rows[f"parameters[{name!r}]"][0], B)
            for name in self.model.parameters
        }
        self.model.check_parameters(self.parameters, "parameters")  # each inside the model's declared domain

    # ---- construction by coordinate name -----------------------------------------------------
    @classmethod
    def from_named(
        cls,
        model: LagrangianModel,
        start: Mapping[str, object],
        end: Mapping[str, object],
        start_velocity: Mapping[str, object] | None = None,
        end_velocity: Mapping[str, object] | None = None,
        **kwargs,
    ) -> ProblemBatch:
        """Build from dicts ``coordinate name -> value (scalar or (B,))``; missing velocities are 0.

        Raises:
            ValueError: unknown or missing coordinate names.
        """
        dtype = kwargs.get("dtype", torch.float64)

        labelled = {
            "start": (start, True),
            "end": (end, True),
            "start_velocity": (start_velocity, False),
            "end_velocity": (end_velocity, False),
        }
        columns = {}
        for label, (values, required) in labelled.items():
            values = dict(values or {})
            check_names(model, label, values, required=required)
            columns[label] = [torch.as_tensor(values.get(n, 0.0), dtype=dtype).reshape(-1) for n in model.coordinates]
        # one batch size for every field: the longest given value, scalars broadcast
        sizes = {c.numel() for cols in columns.values() for c in cols}
        for key in ("t0", "t1"):
            if key in kwargs:
                sizes.add(torch.as_tensor(kwargs[key]).reshape(-1).numel())
        sizes.discard(1)
        if len(sizes) > 1:
            raise ValueError(f"from_named: values must be scalars or share one batch size, got sizes {sorted(sizes)}")
        B = sizes.pop() if sizes else 1

        def stack(label):
            return torch.stack([c.expand(B) for c in columns[label]], dim=1)

        return cls(
            model,
            stack("start"),
            stack("end"),
            stack("start_velocity"),
            stack("end_velocity"),
            **kwargs,
        )

    # ---- the column layout -------------------------------------------------------------------
    def column(self, name: str) -> torch.Tensor:
        """``(B,)`` values of the input column ``name`` (:data:`COLUMNS`) of each problem.

        Raises:
            ValueError: an unknown column name (:func:`parse_column`).
        """
        kind, item = parse_column(self.model, name)
        if kind == "duration":
            return self.duration
        if kind in ("t0", "t1"):
            return getattr(self, kind)
        if kind == "parameters":
            return self.parameters[item]
        return getattr(self, BOUNDARY_GROUPS[kind])[:, self.model.coordinates.index(item)]

    def columns(self, names: Sequence[str]) -> torch.Tensor:
        """``(B, F)`` the input columns ``names`` side by side, in the batch's dtype and device.

        Raises:
            ValueError: an unknown column name, naming it.
        """
        B = self.batch_size
        if not len(names):
            return torch.zeros(B, 0, dtype=self.dtype, device=self.device)
        return torch.stack([self.column(name).reshape(B) for name in names], dim=1)

    def with_column(self, name: str, values: torch.Tensor | float) -> ProblemBatch:
        """The problems with the input column ``name`` set to ``values`` (a number or ``(B,)``);
        everything else unchanged. Elements whose value equals their own keep their field bit for bit
        (so ``t1`` is not recomputed as ``t0 + duration`` where the duration is unchanged); setting
        ``duration`` moves ``t1``.

        Raises:
            ValueError: an unknown column name, or values the problem rejects (e.g. ``t1 <= t0``).
        """
        kind, item = parse_column(self.model, name)
        current = self.column(name)
        v = torch.as_tensor(values, dtype=current.dtype, device=current.device).expand_as(current)
        same = v == current
        if kind == "duration":
            return replace(self, t1=torch.where(same, self.t1, self.t0 + v))
        if kind in ("t0", "t1"):
            return replace(self, **{kind: torch.where(same, current, v)})
        if kind == "parameters":
            return replace(self, parameters={**self.parameters, item: torch.where(same, current, v)})
        attr = BOUNDARY_GROUPS[kind]
        block = getattr(self, attr).clone()
        block[:, self.model.coordinates.index(item)] = torch.where(same, current, v)
        return replace(self, **{attr: block})

    @classmethod
    def from_columns(
        cls,
        model: LagrangianModel,
        names: Sequence[str],
        matrix: torch.Tensor,
        *,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str | None = None,
    ) -> ProblemBatch:
        """The problems whose input columns ``names`` are the columns of ``matrix``: what
        :meth:`columns` reads, written back.

        Every ``start.<q>`` and ``end.<q>`` must be given; missing velocities are 0, a missing ``t0``
        is 0, ``t1`` is the ``t1`` column or else ``t0 + duration`` (one of them must be given), and
        missing parameters keep the model's values.

        Args:
            model: the problems' model.
            names: ``F`` column names (:data:`COLUMNS`), each at most once.
            matrix: ``(B, F)`` values.
            dtype, device: of the batch.

        Raises:
            ValueError: an unknown or repeated name, a missing start or end column, neither ``t1`` nor
                ``duration``, a matrix of another width, and what :class:`ProblemBatch` rejects.
        """
        names = list(names)
        x = torch.as_tensor(matrix)
        if x.ndim != 2 or x.shape[1] != len(names):
            raise ValueError(f"matrix: expected shape (B, {len(names)}) for {len(names)} names, got {tuple(x.shape)}")
        where: dict[str, int] = {}
        for j, name in enumerate(names):
            parse_column(model, name, "names")
            if name in where:
                raise ValueError(f"names: {name!r} is given twice")
            where[name] = j
        missing = [f"{g}.{q}" for g in ("start", "end") for q in model.coordinates if f"{g}.{q}" not in where]
        if missing:
            raise ValueError(f"names: missing columns {missing} (every start and end position is needed)")
        if "t1" not in where and "duration" not in where:
            raise ValueError("names: expected a t1 or a duration column, got neither")
        x = x.to(dtype=dtype, device=device)
        B = x.shape[0]

        def col(name: str, default: float = 0.0) -> torch.Tensor:
            return x[:, where[name]] if name in where else torch.full((B,), default, dtype=dtype, device=x.device)

        def group(g: str) -> torch.Tensor:
            return torch.stack([col(f"{g}.{q}") for q in model.coordinates], dim=1)

        t0 = col("t0")
        t1 = x[:, where["t1"]] if "t1" in where else t0 + x[:, where["duration"]]
        parameters = {p: x[:, where[f"parameters.{p}"]] for p in model.parameters if f"parameters.{p}" in where}
        return cls(
            model,
            group("start"),
            group("end"),
            group("start_velocity"),
            group("end_velocity"),
            t0,
            t1,
            parameters,
            dtype=dtype,
            device=x.device,
        )

    @classmethod
    def cat(cls, batches: Sequence[ProblemBatch]) -> ProblemBatch:
        """The problems of ``batches`` one after another (their model, dtype and device: the first's).

        Raises:
            ValueError: no batches, or batches of models that differ in anything but parameter values.
        """
        if not len(batches):
            raise ValueError("batches: expected at least one ProblemBatch, got none")
        first = batches[0]
        for i, b in enumerate(batches[1:], 1):
            difference = first.model.difference(b.model)
            if difference is not None:
                raise ValueError(f"batches[{i}]: a problem of another model than batches[0]'s ({difference})")
        opts = {"dtype": first.dtype, "device": first.device}

        def joined(attr: str) -> torch.Tensor:
            return torch.cat([getattr(b, attr).to(**opts) for b in batches])

        return cls(
            first.model,
            *(joined(attr) for attr in BOUNDARY_GROUPS.values()),
            joined("t0"),
            joined("t1"),
            {k: torch.cat([b.parameters[k].to(**opts) for b in batches]) for k in first.parameters},
            **opts,
        )

    # ---- batch helpers ---------------------------------------------------------------------
    @property
    def batch_size(self) -> int:
        return self.start_position.shape[0]

    def __len__(self) -> int:
        return self.batch_size

    @property
    def duration(self) -> torch.Tensor:
        """``(B,)`` ``t1 - t0``."""
        return self.t1 - self.t0

    @property
    def finite(self) -> torch.Tensor:
        """``(B,)`` bool: every boundary value, time and parameter of the element is finite."""
        parts = [self.start_position, self.end_position, self.start_velocity, self.end_velocity]
        ok = torch.stack([torch.isfinite(p).all(dim=1) for p in parts]).all(dim=0)
        ok &= torch.isfinite(self.t0) & torch.isfinite(self.t1)
        for v in self.parameters.values():
            ok &= torch.isfinite(v)
        return ok

    def take(self, index: torch.Tensor) -> ProblemBatch:
        """A new batch of the elements ``index`` (a 1-D index tensor)."""
        return ProblemBatch(
            self.model,
            self.start_position[index],
            self.end_position[index],
            self.start_velocity[index],
            self.end_velocity[index],
            self.t0[index],
            self.t1[index],
            {k: v[index] for k, v in self.parameters.items()},
            dtype=self.dtype,
            device=self.device,
        )

    def repeat_interleave(self, repeats: int) -> ProblemBatch:
        """Each problem ``repeats`` times in a row (for multi-start solves)."""
        idx = torch.arange(self.batch_size, device=self.device).repeat_interleave(repeats)
        return self.take(idx)

    def to(self, dtype: torch.dtype | None = None, device=None) -> ProblemBatch:
        """The same problems in another dtype/device."""
        dtype = dtype or self.dtype
        device = device or self.device
        cast = {"dtype": dtype, "device": device}
        return ProblemBatch(
            self.model,
            self.start_position.to(**cast),
            self.end_position.to(**cast),
            self.start_velocity.to(**cast),
            self.end_velocity.to(**cast),
            self.t0.to(**cast),
            self.t1.to(**cast),
            {k: v.to(**cast) for k, v in self.parameters.items()},
            dtype=dtype,
            device=device,
        )
