"""Warm starts: where a solve's starting point comes from, element by element.

A *warm start* is anything callable as ``warm_start(transcription, problems) -> WarmStart``: it
proposes starting coefficients (and optionally multipliers) for some elements of a batch and says,
per element, whether to use them (``used``) and, where not, why (``reasons``). The solver
(``te.solve(..., warm_start=...)``) starts the ``used`` elements from the proposal and the others
exactly as a cold solve would (zero coefficients, zero multipliers); the
:class:`~torch_effort.Solution` records which in ``warm_started``.

The library defines the protocol, :class:`SolutionWarmStart` (start from a previous solution) and
:class:`AnchorWarmStart` (every element from the same coefficients); the surrogates in the top-level
``surrogate`` package (ONNX or torch) follow the same protocol. A warm start a dataset uses
(``te.datasets.generate(..., warm_start=...)``) also has ``describe() -> {"kind": ..., ...}``, which
its manifest records.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch

if TYPE_CHECKING:  # pragma: no cover
    from torch_effort.problem import ProblemBatch
    from torch_effort.result import Solution
    from torch_effort.transcription import Transcription

__all__ = ["WarmStart", "WarmStarter", "SolutionWarmStart", "AnchorWarmStart", "resolve_warm_start"]


@dataclass
class WarmStart:
    """A proposed start for a batch of ``B`` problems.

    Attributes:
        initial: ``(B, n)`` starting coefficients (rows where ``used`` is false are ignored).
        multipliers: ``(B, m)`` starting multipliers, or ``None``: the solver then takes the
            least-squares multipliers at ``initial`` for the used elements.
        used: ``(B,)`` bool, the elements that start from ``initial``; the others start cold.
        reasons: ``B`` strings: ``""`` where used, else why that element starts cold (e.g. an input
            outside the surrogate's training range).
    """

    initial: torch.Tensor
    multipliers: torch.Tensor | None
    used: torch.Tensor
    reasons: Sequence[str]


@runtime_checkable
class WarmStarter(Protocol):
    """The protocol of ``warm_start=``: ``(transcription, problems) -> WarmStart``."""

    def __call__(self, transcription: Transcription, problems: ProblemBatch) -> WarmStart: ...


class SolutionWarmStart:
    """Start every element from a previous solution's coefficients and multipliers (same batch size).

    Args:
        solution: a :class:`~torch_effort.Solution` of a batch of the same size and transcription
            layout.
        only_converged: use only its converged elements (the others start cold).
    """

    def __init__(self, solution: Solution, *, only_converged: bool = True) -> None:
        self.solution = solution
        self.only_converged = only_converged

    def __call__(self, transcription: Transcription, problems: ProblemBatch) -> WarmStart:
        s = self.solution
        if s.batch_size != problems.batch_size:
            raise ValueError(f"solution: expected {problems.batch_size} elements, got {s.batch_size}")
        used = s.converged.clone() if self.only_converged else torch.ones(s.batch_size, dtype=torch.bool)
        reasons = ["" if u else "the previous solve did not converge" for u in used.tolist()]
        return WarmStart(s.coefficients, s.multipliers, used, reasons)


class AnchorWarmStart:
    """Start every element from the same coefficients, an anchor (with least-squares multipliers at
    it), so that the solves stay on the branch of minima the anchor lies on instead of landing where
    a zero start falls (a dataset of one branch: ``surrogate.data.generate_anchored``).

    Args:
        coefficients: ``(n,)`` the anchor (e.g. a solution's ``coefficients[0]``).
        description: where the anchor comes from (recorded by :meth:`describe`).

    Raises:
        ValueError: non-finite coefficients; at call time, a transcription with another ``n``.
    """

    kind = "anchor"

    def __init__(self, coefficients, description: str = "") -> None:
        self.coefficients = torch.as_tensor(coefficients, dtype=torch.float64).detach().reshape(-1).cpu()
        if not bool(torch.isfinite(self.coefficients).all()):
            raise ValueError("coefficients: expected finite values")
        self.description = str(description)

    def __call__(self, transcription: Transcription, problems: ProblemBatch) -> WarmStart:
        n, B = transcription.n_variables, problems.batch_size
        if self.coefficients.numel() != n:
            raise ValueError(f"anchor: expected {n} coefficients, got {self.coefficients.numel()}")
        x = self.coefficients.to(dtype=transcription.dtype, device=transcription.device)
        used = torch.ones(B, dtype=torch.bool, device=transcription.device)
        return WarmStart(x.expand(B, n), None, used, [""] * B)

    def describe(self) -> dict:
        """``{"kind": "anchor", "description": ..., "coefficients": [...]}`` (a manifest's ``config.anchor``)."""
        return {"kind": self.kind, "description": self.description, "coefficients": self.coefficients.tolist()}


def resolve_warm_start(
    warm_start: WarmStarter, transcription: Transcription, problems: ProblemBatch
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, list[str]]:
    """Call ``warm_start`` and check what it returns against the batch.

    Returns:
        ``initial`` ``(B, n)`` (zero on unused rows), ``multipliers`` ``(B, m)`` (zero on unused rows)
        or ``None``, ``used`` ``(B,)`` bool (on the transcription's device) and the ``B`` reasons.

    Raises:
        ValueError: ``warm_start`` not callable, or a result that is not a :class:`WarmStart` of the
            batch's shapes, or with non-finite values on used rows (naming the field).
    """
    if not callable(warm_start):
        raise ValueError(f"warm_start: expected a callable (transcription, problems) -> WarmStart, got {warm_start!r}")
    ws = warm_start(transcription, problems)
    if not isinstance(ws, WarmStart):
        raise ValueError(f"warm_start: expected it to return a WarmStart, got {type(ws).__name__}")
    B, n, m = problems.batch_size, transcription.n_variables, transcription.n_constraints
    opts = {"dtype": transcription.dtype, "device": transcription.device}
    used = torch.as_tensor(ws.used, device=transcription.device)
    if used.dtype != torch.bool or tuple(used.shape) != (B,):
        raise ValueError(f"warm_start.used: expected a ({B},) bool tensor, got {used.dtype} {tuple(used.shape)}")
    reasons = list(ws.reasons)
    if len(reasons) != B:
        raise ValueError(f"warm_start.reasons: expected {B} strings, got {len(reasons)}")

    def rows(name: str, value, width: int) -> torch.Tensor:
        t = torch.as_tensor(value, **opts)
        if tuple(t.shape) != (B, width):
            raise ValueError(f"warm_start.{name}: expected shape ({B}, {width}), got {tuple(t.shape)}")
        t = torch.where(used[:, None], t, torch.zeros((), **opts))
        if not bool(torch.isfinite(t).all()):
            bad = (~torch.isfinite(t).all(dim=1)).nonzero().squeeze(1).tolist()
            raise ValueError(f"warm_start.{name}: expected finite values on used rows; rows {bad[:10]} are not")
        return t

    initial = rows("initial", ws.initial, n)
    multipliers = None if ws.multipliers is None else rows("multipliers", ws.multipliers, m)
    return initial, multipliers, used, reasons
