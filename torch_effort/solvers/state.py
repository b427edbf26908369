"""What the batched loop and the methods exchange: per-element state, limits and a step's outcome.

Every tensor here is batched on dimension 0. A method owns a state of its own (a :class:`BatchState`
dataclass: penalties, filters, Hessian shifts, counters); the loop gathers the rows of the running
elements with :meth:`BatchState.take`, hands them to the method with the shared iterate, and scatters
the method's new rows back with :meth:`BatchState.put`. Nothing in a method reads the loop's options:
it gets a :class:`Limits` object with the few numbers it needs.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Protocol

import torch

from torch_effort._batch import selects_all
from torch_effort.transcription import Derivatives, ProblemData, Transcription

__all__ = ["BatchState", "Limits", "Problem", "Step", "Method"]


class BatchState:
    """Mixin for dataclasses whose fields are all ``(B, ...)`` tensors: gather, scatter, copy."""

    def take(self, index: torch.Tensor):
        """The rows ``index`` (the object itself when ``index`` selects every row in order)."""
        first = getattr(self, fields(self)[0].name)
        if selects_all(index, first.shape[0]):
            return self
        return replace(self, **{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def put(self, index: torch.Tensor, rows) -> None:
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(rows, f.name)

    def clone(self):
        return replace(self, **{f.name: getattr(self, f.name).clone() for f in fields(self)})


@dataclass(frozen=True)
class Limits:
    """The loop's numbers a method may need.

    Attributes:
        constraint_tolerance: ``(B,)`` the violation ``max |C|`` at which an element counts as
            feasible.
        stationarity_target: ``(B,)`` the stationarity at which an element counts as stationary.
        max_multiplier: multipliers are clipped to this magnitude.
    """

    constraint_tolerance: torch.Tensor
    stationarity_target: torch.Tensor
    max_multiplier: float

    def take(self, index: torch.Tensor) -> Limits:
        return Limits(self.constraint_tolerance[index], self.stationarity_target[index], self.max_multiplier)


class Problem:
    """The transcription restricted to some elements: values, derivatives and Hessians at given ``x``."""

    def __init__(self, transcription: Transcription, data: ProblemData) -> None:
        self.transcription = transcription
        self.data = data

    @property
    def batch_size(self) -> int:
        return self.data.batch_size

    def take(self, index: torch.Tensor) -> Problem:
        if selects_all(index, self.batch_size):
            return self
        return Problem(self.transcription, self.data.take(index))

    def values(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(F (B,), C (B, m))`` at ``x (B, n)``: what a line search evaluates."""
        return self.transcription.objective_and_constraints(self.data, x)

    def derivatives(self, x: torch.Tensor) -> Derivatives:
        return self.transcription.derivatives(self.data, x)

    def hessian(self, d: Derivatives, multipliers: torch.Tensor) -> torch.Tensor:
        """``(B, n, n)`` Hessian of ``F + multipliers . C`` from the node Hessians in ``d``."""
        return self.transcription.lagrangian_hessian(self.data, d, multipliers)


@dataclass
class Step:
    """A method's answer for the elements it was given.

    Attributes:
        x: ``(B, n)`` next coefficients.
        multipliers: ``(B, m)`` next multipliers.
        state: the method's next state rows.
        accepted: ``(B,)`` the globalisation accepted a step (consecutive rejections stall an element).
        verdict: ``(B,)`` ``Status.RUNNING``, or the status the method gives an element it will not
            step (e.g. ``INFEASIBLE``); such an element keeps its iterate and takes no iteration.
    """

    x: torch.Tensor
    multipliers: torch.Tensor
    state: BatchState
    accepted: torch.Tensor
    verdict: torch.Tensor


class Method(Protocol):
    """An iteration rule for the batched loop (:class:`~torch_effort.solvers.Solver`).

    ``start`` makes the method's state for a batch; ``stationarity_multipliers`` gives the multiplier estimate
    the loop tests stationarity with; ``advance`` steps the running elements; ``reasons`` says, per
    failure status the method gives, what triggered it (used in failure messages).
    """

    def start(self, x: torch.Tensor, multipliers: torch.Tensor) -> BatchState: ...

    def stationarity_multipliers(
        self, multipliers: torch.Tensor, state: BatchState, constraints: torch.Tensor
    ) -> torch.Tensor: ...

    def advance(
        self,
        problem: Problem,
        x: torch.Tensor,
        multipliers: torch.Tensor,
        state: BatchState,
        d: Derivatives,
        limits: Limits,
    ) -> Step: ...

    def reasons(self) -> dict[int, str]: ...

    def for_dtype(self, dtype: torch.dtype) -> Method: ...
