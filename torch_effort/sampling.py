"""Distributions over boundary-value problems, by coordinate and parameter name.

A :class:`ProblemDistribution` says, per coordinate of a model, how the start and end positions and
velocities are drawn (:class:`Fixed`, :class:`Uniform` or :class:`Normal`), and likewise the
start time, the end time (or the duration) and model parameters. :meth:`ProblemDistribution.sample`
draws a :class:`~torch_effort.ProblemBatch`; :meth:`ProblemDistribution.shard` draws shard ``i`` of
a dataset from ``(seed, i)`` alone, so any shard can be regenerated anywhere, alone, identically.

Draws are float64 on the CPU whatever the batch's dtype and device (so a dataset does not depend on
them), in a fixed order: one ``(B, D)`` block of uniforms for each of the start positions, end
positions, start velocities and end velocities (``Q`` order), then one ``(B,)`` block for ``t1``
(or the duration), one for each model parameter in the model's order, and one for ``t0``. Every block is
drawn whether or not its entries are fixed, so fixing one coordinate leaves the others' draws
unchanged. A :class:`Normal` maps its uniform through the inverse normal CDF.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from torch_effort.model import LagrangianModel
from torch_effort.problem import BOUNDARY_GROUPS, ProblemBatch, check_names

__all__ = ["Fixed", "Uniform", "Normal", "ProblemDistribution", "as_spec", "shard_seed"]


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Fixed:
    """Always ``value``."""

    value: float

    def check(self, where: str) -> None:
        _number(f"{where}.value", self.value)

    def map(self, u: torch.Tensor) -> torch.Tensor:
        return torch.full_like(u, float(self.value))

    @property
    def bounds(self) -> tuple[float, float]:
        return float(self.value), float(self.value)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "fixed", "value": float(self.value)}


@dataclass(frozen=True)
class Uniform:
    """Uniform on ``[low, high]``, drawn as ``centre + half_width * (2 u - 1)``.

    :meth:`around` builds it from a centre and a half-width, which are then used exactly (the
    draws of ``random_problems`` and ``tests/problems.py::toy2_family`` are of that form)."""

    low: float
    high: float
    centre: float | None = None
    half_width: float | None = None

    @classmethod
    def around(cls, centre: float, half_width: float) -> Uniform:
        c, h = float(centre), float(half_width)
        return cls(c - h, c + h, c, h)

    def _mid_half(self) -> tuple[float, float]:
        if self.centre is not None and self.half_width is not None:
            return float(self.centre), float(self.half_width)
        return 0.5 * (self.low + self.high), 0.5 * (self.high - self.low)

    def check(self, where: str) -> None:
        low, high = _number(f"{where}.low", self.low), _number(f"{where}.high", self.high)
        if low > high:
            raise ValueError(f"{where}: expected low <= high, got low={low!r}, high={high!r}")
        if (self.centre is None) != (self.half_width is None):
            raise ValueError(f"{where}: give both centre and half_width or neither")
        if self.half_width is not None and _number(f"{where}.half_width", self.half_width) < 0:
            raise ValueError(f"{where}.half_width: expected a number >= 0, got {self.half_width!r}")

    def map(self, u: torch.Tensor) -> torch.Tensor:
        mid, half = self._mid_half()
        return mid + half * (2 * u - 1)

    @property
    def bounds(self) -> tuple[float, float]:
        mid, half = self._mid_half()
        return mid - half, mid + half

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": "uniform", "low": float(self.low), "high": float(self.high)}
        if self.centre is not None:
            out.update(centre=float(self.centre), half_width=float(self.half_width))
        return out


@dataclass(frozen=True)
class Normal:
    """Normal with ``mean`` and standard deviation ``std`` (``std = 0``: always ``mean``)."""

    mean: float
    std: float

    def check(self, where: str) -> None:
        _number(f"{where}.mean", self.mean)
        if _number(f"{where}.std", self.std) < 0:
            raise ValueError(f"{where}.std: expected a number >= 0, got {self.std!r}")

    def map(self, u: torch.Tensor) -> torch.Tensor:
        tiny = torch.finfo(u.dtype).tiny
        z = math.sqrt(2.0) * torch.special.erfinv(2 * u.clamp(min=tiny) - 1)
        return float(self.mean) + float(self.std) * z

    @property
    def bounds(self) -> tuple[float, float]:
        if self.std == 0:
            return float(self.mean), float(self.mean)
        return -math.inf, math.inf

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "normal", "mean": float(self.mean), "std": float(self.std)}


Spec = Fixed | Uniform | Normal
_KINDS = {"fixed": Fixed, "uniform": Uniform, "normal": Normal}


def as_spec(where: str, value: Any) -> Spec:
    """A spec from a number (fixed), a ``(low, high)`` pair (uniform), a spec, or its
    :meth:`to_dict` form (``{"kind": "uniform", "low": ..., "high": ...}``, ``{"kind": "normal", ...}``)."""
    if isinstance(value, (Fixed, Uniform, Normal)):
        spec = value
    elif isinstance(value, Mapping):
        fields_ = dict(value)
        kind = fields_.pop("kind", None)
        if kind not in _KINDS:
            raise ValueError(f"{where}.kind: expected one of {sorted(_KINDS)}, got {kind!r}")
        try:
            spec = _KINDS[kind](**fields_)
        except TypeError as e:
            raise ValueError(f"{where}: bad fields {sorted(fields_)} for a {kind} distribution ({e})") from None
    elif isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise ValueError(f"{where}: expected a number, a (low, high) pair or a distribution, got {value!r}")
        spec = Uniform(*value)
    else:
        spec = Fixed(value)
    spec.check(where)
    return spec


def shard_seed(seed: int, shard: int) -> int:
    """The generator seed of shard ``shard`` of a dataset seeded ``seed``: a function of the pair only
    (numpy's ``SeedSequence`` hash, so neighbouring pairs give unrelated streams)."""
    for name, v in (("seed", seed), ("shard", shard)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")
    return int(np.random.SeedSequence([int(seed), int(shard)]).generate_state(1, dtype=np.uint64)[0] >> 1)


_GROUPS = tuple(BOUNDARY_GROUPS)


@dataclass(frozen=True)
class ProblemDistribution:
    """A distribution over boundary-value problems of ``model``.

    Args:
        model: the model whose coordinates and parameters are named.
        start, end: ``coordinate name -> spec`` for the start and end positions; every coordinate
            must be given.
        start_velocity, end_velocity: the same for velocities; missing coordinates are fixed at 0.
        t0: spec of the start time (default 0).
        t1: spec of the end time; or give ``duration`` instead (``t1 = t0 + duration``).
        duration: spec of the duration.
        parameters: ``parameter name -> spec``; others keep the model's values.

    A spec is a number (fixed), a ``(low, high)`` pair (uniform), :class:`Fixed`, :class:`Uniform`,
    :class:`Normal`, or the dict form of one (see :func:`as_spec`).

    Raises:
        ValueError: an unknown or missing coordinate or parameter name, ``low > high``, a negative
            ``std``, a non-finite number, neither or both of ``t1`` and ``duration``, or times that can
            give ``t1 <= t0`` (a duration whose lowest value is not > 0, a ``t1`` whose lowest value is
            not above ``t0``'s highest).
    """

    model: LagrangianModel
    start: Mapping[str, Any]
    end: Mapping[str, Any]
    start_velocity: Mapping[str, Any] = field(default_factory=dict)
    end_velocity: Mapping[str, Any] = field(default_factory=dict)
    t0: Any = 0.0
    t1: Any = None
    duration: Any = None
    parameters: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = list(self.model.coordinates)
        for group in _GROUPS:
            given = getattr(self, group)
            if given is None:
                given = {}
            if not isinstance(given, Mapping):
                raise ValueError(f"{group}: expected a mapping of coordinate names to values, got {given!r}")
            check_names(self.model, group, given, required=group in ("start", "end"))
            specs = {n: as_spec(f"{group}[{n!r}]", given.get(n, 0.0)) for n in names}
            object.__setattr__(self, group, specs)
        check_names(self.model, "parameters", self.parameters or {}, kind="parameters")
        params = {n: as_spec(f"parameters[{n!r}]", v) for n, v in (self.parameters or {}).items()}
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "t0", as_spec("t0", self.t0))
        if (self.t1 is None) == (self.duration is None):
            raise ValueError(
                "t1, duration: expected exactly one of them, got " + ("both" if self.t1 is not None else "neither")
            )
        if self.duration is not None:
            d = as_spec("duration", self.duration)
            object.__setattr__(self, "duration", d)
            if not d.bounds[0] > 0:
                raise ValueError(
                    f"duration: expected values > 0 only (so that t1 > t0), but it reaches {d.bounds[0]!r}"
                )
        else:
            t1 = as_spec("t1", self.t1)
            object.__setattr__(self, "t1", t1)
            if not t1.bounds[0] > self.t0.bounds[1]:
                raise ValueError(
                    f"t1: expected values above every t0 (so that t1 > t0), but t1 reaches {t1.bounds[0]!r} "
                    f"and t0 {self.t0.bounds[1]!r}"
                )

    # ---- drawing ---------------------------------------------------------------------------------
    def sample(
        self, batch_size: int, seed: int, *, dtype: torch.dtype = torch.float64, device: Any = None
    ) -> ProblemBatch:
        """``batch_size`` problems from a generator seeded with ``seed`` (the draws of the Hydra
        ``toy2_random`` problems and of ``tests/problems.py::toy2_family``)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed: expected an integer, got {seed!r}")
        return self._draw(batch_size, torch.Generator().manual_seed(int(seed)), dtype, device)

    def shard(
        self, index: int, shard_size: int, seed: int, *, dtype: torch.dtype = torch.float64, device: Any = None
    ) -> ProblemBatch:
        """Shard ``index`` of a dataset: ``shard_size`` problems that depend only on ``(seed, index)``."""
        return self._draw(shard_size, torch.Generator().manual_seed(shard_seed(seed, index)), dtype, device)

    def _draw(self, batch_size: int, g: torch.Generator, dtype, device) -> ProblemBatch:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size: expected an integer >= 1, got {batch_size!r}")
        B, names = int(batch_size), list(self.model.coordinates)

        def block(*shape) -> torch.Tensor:
            return torch.rand(B, *shape, generator=g, dtype=torch.float64)

        values = {}
        for group in _GROUPS:
            u = block(len(names))
            specs = getattr(self, group)
            values[group] = torch.stack([specs[n].map(u[:, i]) for i, n in enumerate(names)], dim=1)
        end_time = (self.duration if self.duration is not None else self.t1).map(block())
        params = {}
        for name in self.model.parameters:
            u = block()
            if name in self.parameters:
                params[name] = self.parameters[name].map(u)
        t0 = self.t0.map(block())  # last, so that a fixed t0 (the usual case) changes nothing before it
        t1 = t0 + end_time if self.duration is not None else end_time
        return ProblemBatch(
            self.model,
            values["start"].to(dtype),
            values["end"].to(dtype),
            values["start_velocity"].to(dtype),
            values["end_velocity"].to(dtype),
            t0=t0.to(dtype),
            t1=t1.to(dtype),
            parameters={k: v.to(dtype) for k, v in params.items()},
            dtype=dtype,
            device=device,
        )

    # ---- records ---------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (the model by class name and coordinates; specs by their dicts)."""
        out: dict[str, Any] = {
            "model": type(self.model).__name__,
            "coordinates": list(self.model.coordinates),
        }
        for group in _GROUPS:
            out[group] = {n: s.to_dict() for n, s in getattr(self, group).items()}
        out["t0"] = self.t0.to_dict()
        out["t1"] = None if self.t1 is None else self.t1.to_dict()
        out["duration"] = None if self.duration is None else self.duration.to_dict()
        out["parameters"] = {n: s.to_dict() for n, s in self.parameters.items()}
        return out

    @classmethod
    def from_dict(cls, model: LagrangianModel, record: Mapping[str, Any]) -> ProblemDistribution:
        """The distribution :meth:`to_dict` described, for ``model`` (of the recorded class, with the
        recorded coordinates)."""
        if record.get("model", type(model).__name__) != type(model).__name__:
            raise ValueError(f"model: the record describes a {record['model']}, got a {type(model).__name__}")
        if list(record.get("coordinates", model.coordinates)) != list(model.coordinates):
            raise ValueError(
                f"coordinates: the record names {record.get('coordinates')}, the model {list(model.coordinates)}"
            )
        keys = (*_GROUPS, "t0", "t1", "duration", "parameters")
        return cls(model, **{k: record[k] for k in keys if k in record})
