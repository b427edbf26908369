"""Boundary-value problems: a batch of start/end postures and velocities, durations and parameters."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import torch

from torch_effort._device import check_device
from torch_effort.model import LagrangianModel

__all__ = ["ProblemBatch"]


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
        unknown = set(self.parameters) - set(self.model.parameters)
        if unknown:
            raise ValueError(
                f"parameters: unknown names {sorted(unknown)} for {type(self.model).__name__}; "
                f"expected {sorted(self.model.parameters)}"
            )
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
            unknown = set(values) - set(model.coordinates)
            if unknown:
                raise ValueError(f"{label}: unknown coordinates {sorted(unknown)}; expected {model.coordinates}")
            missing = [n for n in model.coordinates if n not in values]
            if required and missing:
                raise ValueError(f"{label}: missing coordinates {missing}; expected all of {model.coordinates}")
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
