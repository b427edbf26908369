"""What a baseline solver returns (:class:`BaselineResult`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["BaselineResult"]


@dataclass
class BaselineResult:
    """Per-problem outcome of a baseline solver (NumPy arrays of length ``B``).

    Attributes:
        method: ``"slsqp"`` or ``"ipopt"``.
        coefficients: ``(B, n)`` final coefficients in the transcription's layout.
        effort: ``(B,)`` effort under the transcription's quadrature.
        constraint_violation: ``(B,)`` ``max |C|`` at the final point.
        iterations: ``(B,)`` the solver's iteration count.
        converged: ``(B,)`` bool: the solver reported success *and* ``max |C| <= feasibility``.
        messages: the solver's own status text per problem.
        times: ``(B,)`` wall seconds per problem (excluding any one-off graph construction).
        setup_time: seconds of one-off construction (CasADi graph, solver object); 0 for SLSQP.
        settings: the options used, for the benchmark record.
    """

    method: str
    coefficients: np.ndarray
    effort: np.ndarray
    constraint_violation: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray
    messages: list[str]
    times: np.ndarray
    setup_time: float = 0.0
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return len(self.effort)

    @property
    def wall_time(self) -> float:
        """Total seconds spent solving (sum of :attr:`times`)."""
        return float(np.sum(self.times))
