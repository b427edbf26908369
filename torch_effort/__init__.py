"""torch-effort: batched least-effort motion (R. M. L. Evans, 2025) in PyTorch.

The front door. Define an animal by its Lagrangian (:class:`LagrangianModel`), describe a batch of
boundary-value problems (:class:`ProblemBatch`), choose the finite problem (:class:`Transcription`)
and :func:`solve`; the :class:`Solution` holds per-element coefficients, efforts, statuses and can
evaluate the motion at any time.
"""

from torch_effort import datasets, models, motion, sampling, search, warm_start
from torch_effort._version import __version__ as __version__
from torch_effort.basis import AppendixA, Basis, Chebyshev
from torch_effort.effort import (
    ActivePower,
    BreakingStrength,
    CallablePower,
    CallableRate,
    EffortRate,
    FullPower,
    PaperPower,
    Power,
    PowerPolynomial,
    PowerSquared,
    WeightedPower,
)
from torch_effort.model import FunctionModel, LagrangianModel
from torch_effort.problem import ProblemBatch
from torch_effort.quadrature import GaussLegendre, MappedGaussLegendre, Quadrature, Simpson
from torch_effort.result import Solution, SolveError, SolveInterrupted, Status
from torch_effort.sampling import ProblemDistribution
from torch_effort.search import (
    BasinHopping,
    Continuation,
    Fallback,
    MultiStart,
    SearchInterrupted,
    SearchReport,
    SearchResult,
    SingleStart,
    Then,
)
from torch_effort.solvers import (
    METHODS,
    AugmentedLagrangian,
    AugmentedLagrangianSQP,
    BacktrackingLineSearch,
    FilterSQP,
    MethodOfMultipliers,
    Newton,
    PrimalDualNewton,
    Progress,
    Solver,
    solve,
)
from torch_effort.transcription import Transcription
from torch_effort.verification import Tolerances, VerificationReport, verify
from torch_effort.warm_start import SolutionWarmStart, WarmStart, WarmStarter

__all__ = [
    "models",
    "LagrangianModel",
    "FunctionModel",
    "ProblemBatch",
    "ProblemDistribution",
    "sampling",
    "datasets",
    "motion",
    "search",
    "MultiStart",
    "Continuation",
    "BasinHopping",
    "SingleStart",
    "Then",
    "Fallback",
    "SearchResult",
    "SearchReport",
    "SearchInterrupted",
    "Transcription",
    "verify",
    "VerificationReport",
    "Tolerances",
    "GaussLegendre",
    "MappedGaussLegendre",
    "Basis",
    "AppendixA",
    "Chebyshev",
    "Simpson",
    "Quadrature",
    "Power",
    "FullPower",
    "ActivePower",
    "PaperPower",
    "WeightedPower",
    "CallablePower",
    "EffortRate",
    "PowerSquared",
    "PowerPolynomial",
    "BreakingStrength",
    "CallableRate",
    "Solver",
    "METHODS",
    "AugmentedLagrangian",
    "AugmentedLagrangianSQP",
    "MethodOfMultipliers",
    "Newton",
    "PrimalDualNewton",
    "FilterSQP",
    "BacktrackingLineSearch",
    "solve",
    "Progress",
    "Solution",
    "SolveError",
    "SolveInterrupted",
    "Status",
    "warm_start",
    "WarmStart",
    "WarmStarter",
    "SolutionWarmStart",
]
