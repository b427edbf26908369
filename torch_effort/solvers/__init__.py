"""Batched solvers of the transcribed least-effort problem.

Layout: :mod:`~torch_effort.solvers.loop` is the batched loop (:class:`Solver`: gather the running
elements, evaluate, test convergence, let the method step, scatter, final checks);
:mod:`~torch_effort.solvers.state` what the loop and a method exchange;
:mod:`~torch_effort.solvers.line_search` and :mod:`~torch_effort.solvers.steps` the pieces methods
share; one module per method:

* :class:`AugmentedLagrangianSQP` (:mod:`~torch_effort.solvers.augmented_lagrangian`, the default):
  exact SQP steps, an augmented-Lagrangian merit search with a flexible, non-monotone acceptance;
* :class:`FilterSQP` (:mod:`~torch_effort.solvers.filter_sqp`): exact SQP steps, filter line search;
* :class:`PrimalDualNewton` (:mod:`~torch_effort.solvers.primal_dual`): stabilised SQP steps with an
  augmented-Lagrangian merit search;
* :class:`MethodOfMultipliers` (:mod:`~torch_effort.solvers.multipliers`, old name ``Newton``).

:mod:`~torch_effort.solvers.feasibility` is the evidence behind ``INFEASIBLE``: a feasibility solve
(:class:`FeasibilityCheck`) of every element a method gives up on as infeasible.

Every method is batched on dimension 0 and owns its per-element state.
"""

from __future__ import annotations

import torch

from torch_effort.solvers.augmented_lagrangian import AugmentedLagrangianSQP
from torch_effort.solvers.feasibility import FeasibilityCheck
from torch_effort.solvers.filter_sqp import FilterSQP
from torch_effort.solvers.line_search import BacktrackingLineSearch
from torch_effort.solvers.loop import IterationState, Progress, Solver, default_method, solve
from torch_effort.solvers.multipliers import MethodOfMultipliers
from torch_effort.solvers.primal_dual import PrimalDualNewton
from torch_effort.solvers.state import BatchState, Limits, Method, Problem, Step
from torch_effort.solvers.steps import ShiftSchedule

__all__ = [
    "Solver",
    "solve",
    "Progress",
    "Method",
    "METHODS",
    "default_method",
    "make_method",
    "AugmentedLagrangianSQP",
    "FilterSQP",
    "PrimalDualNewton",
    "MethodOfMultipliers",
    "Newton",
    "AugmentedLagrangian",
    "BacktrackingLineSearch",
    "ShiftSchedule",
    "FeasibilityCheck",
    "BatchState",
    "IterationState",
    "Limits",
    "Problem",
    "Step",
]

Newton = MethodOfMultipliers  # the old name

# methods by name (the Hydra ``solver.method`` option, ``scripts/benchmark.py --method``)
METHODS = {
    "augmented-lagrangian": AugmentedLagrangianSQP,
    "filter-sqp": FilterSQP,
    "primal-dual": PrimalDualNewton,
    "primal-dual-null-space": lambda: PrimalDualNewton(step="null-space"),
    "multipliers": MethodOfMultipliers,
    "newton": MethodOfMultipliers,
}


def make_method(name: str) -> Method:
    """A method by its name in :data:`METHODS`.

    Raises:
        ValueError: naming the valid names.
    """
    try:
        return METHODS[name]()
    except KeyError:
        raise ValueError(f"method: expected one of {sorted(METHODS)}, got {name!r}") from None


def _rename_inner(options: dict) -> dict:
    if "inner" in options:
        if "method" in options:
            raise ValueError("AugmentedLagrangian: give inner= or method=, not both")
        options["method"] = options.pop("inner")
    return options


class AugmentedLagrangian:
    """The old name of :class:`Solver`: ``AugmentedLagrangian(inner=m, ...)`` is ``Solver(method=m, ...)``
    and ``AugmentedLagrangian.for_dtype`` is :meth:`Solver.for_dtype` (both return a :class:`Solver`)."""

    def __new__(cls, inner: Method | None = None, **options) -> Solver:
        if inner is not None:
            options["inner"] = inner
        return Solver(**_rename_inner(options))

    @staticmethod
    def for_dtype(dtype: torch.dtype, **overrides) -> Solver:
        return Solver.for_dtype(dtype, **_rename_inner(overrides))
