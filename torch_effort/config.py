"""Typed configuration of the Hydra entry point (``python -m torch_effort``).

Three layers, kept apart:

* **Schemas**: one dataclass per config (``SpringMassesConfig``, ``NamedProblemsConfig``, ...),
  registered in Hydra's :class:`~hydra.core.config_store.ConfigStore` by :func:`register_configs` as
  ``<group>/<name>_schema``. Every yaml file under ``configs/<group>/`` starts its ``defaults:`` list
  with its schema, so a misspelt key, a wrong type or an unknown choice (``power: ful``) is an error
  when the config is composed, before anything is solved.
* **Builders**: plain functions of typed arguments (:func:`build_model`, :func:`named_problems`,
  :func:`random_problems`, :func:`build_transcription`, :func:`build_solver`) that make library
  objects. They are the ``_target_`` of the configs and never see a ``DictConfig``.
* **Assembly**: :func:`build_run` instantiates the four groups of a composed config into a
  :class:`Run` (the only function here that takes a ``DictConfig``).

The config tree, the options and their defaults are documented in ``docs/cli.md``.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from hydra.errors import CompactHydraException
from hydra.utils import instantiate
from omegaconf import MISSING, DictConfig, OmegaConf

import torch_effort as te
from torch_effort._device import check_device
from torch_effort.basis import make_basis
from torch_effort.problem import check_names
from torch_effort.sampling import ProblemDistribution, Uniform

__all__ = [
    "DType",
    "QuadratureKind",
    "Constraints",
    "PowerKind",
    "EffortRateKind",
    "choice_name",
    "ModelConfig",
    "SpringMassesConfig",
    "FreeMassConfig",
    "LazyMonkeyConfig",
    "HangingChainConfig",
    "NamedProblemsConfig",
    "RandomProblemsConfig",
    "QuadratureConfig",
    "EffortRateConfig",
    "TranscriptionConfig",
    "SolverConfig",
    "Config",
    "DistributionConfig",
    "GenerateConfig",
    "SearchConfig",
    "ThenConfig",
    "FallbackConfig",
    "NeighbourExchangeConfig",
    "MultiStartConfig",
    "ContinuationConfig",
    "BasinHoppingConfig",
    "build_search",
    "register_configs",
    "config_choices",
    "ConfigError",
    "check_missing",
    "build_model",
    "named_problems",
    "random_problems",
    "build_transcription",
    "build_solver",
    "Run",
    "check_keys",
    "build_run",
    "build_distribution",
    "Generation",
    "build_generation",
    "AnimationWhen",
    "PlotOutputConfig",
    "AnimationOutputConfig",
    "MotionOutputConfig",
    "OutputConfig",
    "MOTION_FORMATS",
    "OutputPlan",
    "build_output",
]


# ---- choices (an unknown value is a composition error) -------------------------------------------
class DType(enum.Enum):
    float64 = "float64"
    float32 = "float32"


class QuadratureKind(enum.Enum):
    gauss_legendre = "gauss_legendre"
    mapped_gauss_legendre = "mapped_gauss_legendre"
    simpson = "simpson"


class BasisKind(enum.Enum):
    appendix_a = "appendix_a"
    chebyshev = "chebyshev"


class Constraints(enum.Enum):
    collocation = "collocation"
    fourier = "fourier"


class PowerKind(enum.Enum):
    full = "full"
    active = "active"
    paper = "paper"


class EffortRateKind(enum.Enum):
    p2 = "p2"
    polynomial = "polynomial"


def choice_name(value: Any) -> str:
    """The name of an enum member or the string itself (instantiate may pass either)."""
    return value.name if isinstance(value, enum.Enum) else str(value)


# Free-form maps (coordinate or parameter names, solver options) are typed ``Any`` with a null
# default: Hydra composes in struct mode, where a typed or empty dict takes no new key from a plain
# override, while ``problem.start_velocity={q:1.0}`` may replace a null. Their keys are checked by
# the builders (unknown coordinate, parameter or option names are a ValueError).


# ---- model group ----------------------------------------------------------------------------------
@dataclass
class ModelConfig:
    """Base of the ``model`` group: a built-in model by its registry name (``te.models.MODELS``)."""

    _target_: str = "torch_effort.config.build_model"
    name: str = MISSING


@dataclass
class SpringMassesConfig(ModelConfig):
    """Toy model 2 (section XII): masses ``m`` joined by a spring of stiffness ``k``."""

    name: str = "spring_masses"
    m: float = 1.0
    k: float = 1.0


@dataclass
class FreeMassConfig(ModelConfig):
    """Toy model 1 (section XI): a free point mass ``m``."""

    name: str = "free_mass"
    m: float = 1.0


@dataclass
class LazyMonkeyConfig(ModelConfig):
    """The lazy monkey (section XIII) in the paper's scaled units; no parameters."""

    name: str = "lazy_monkey"


@dataclass
class HangingChainConfig(ModelConfig):
    """``n_links`` uniform rods hanging from a bar; ``parameters`` overrides ``length<i>``,
    ``mass<i>`` and ``g`` (names depend on ``n_links`` and are checked by the model)."""

    name: str = "hanging_chain"
    n_links: int = 3
    parameters: Any = None


@dataclass
class CartPoleConfig(ModelConfig):
    """A pendulum on a driven cart (``te.models.CartPole``): cart mass ``M``, bob mass ``m``, rod
    length ``l``, gravity ``g``, hinge friction ``c``."""

    name: str = "cart_pole"
    M: float = 1.0
    m: float = 0.5
    l: float = 1.0  # noqa: E741 - the rod's length, as the model names it
    g: float = 9.81
    c: float = 0.0


# ---- problem group --------------------------------------------------------------------------------
@dataclass
class NamedProblemsConfig:
    """A batch of problems given by coordinate name (:func:`named_problems`).

    Every value (positions, velocities, ``t0``, ``t1``, parameters) is a number or a list of ``B``
    numbers; numbers are broadcast over the batch. Missing velocities are zero.
    """

    _target_: str = "torch_effort.config.named_problems"
    for_model: str | None = None
    start: Any = MISSING
    end: Any = MISSING
    start_velocity: Any = None
    end_velocity: Any = None
    t0: Any = 0.0
    t1: Any = MISSING
    parameters: Any = None


@dataclass
class RandomProblemsConfig(NamedProblemsConfig):
    """``batch_size`` problems drawn uniformly within ``+-scale`` of a centre (:func:`random_problems`)."""

    _target_: str = "torch_effort.config.random_problems"
    batch_size: int = MISSING
    seed: int = 0
    position_scale: float = 0.2
    velocity_scale: float = 0.2
    duration_scale: float = 0.2
    parameter_scale: float = 0.2


# ---- transcription group --------------------------------------------------------------------------
@dataclass
class QuadratureConfig:
    """``gauss_legendre`` (in ``s``) or ``mapped_gauss_legendre`` (in the angle variable of the
    Chebyshev basis) with ``nodes``, or ``simpson`` with ``intervals`` (null: ``2 N_a``, the paper's
    code). A null kind or null nodes: the basis's default rule."""

    kind: QuadratureKind | None = None
    nodes: int | None = None
    intervals: int | None = None


@dataclass
class EffortRateConfig:
    """``p2`` (``f = P^2``) or ``polynomial`` with ``coefficients`` ``{n: c_n}`` (section X)."""

    kind: EffortRateKind = EffortRateKind.p2
    coefficients: Any = None


@dataclass
class TranscriptionConfig:
    """Options of :class:`torch_effort.Transcription` (see its docstring)."""

    _target_: str = "torch_effort.config.build_transcription"
    n_active_modes: int = MISSING
    n_passive_modes: int | None = None
    basis: BasisKind = BasisKind.appendix_a
    quadrature: QuadratureConfig = field(default_factory=QuadratureConfig)
    constraints: Constraints = Constraints.collocation
    power: PowerKind = PowerKind.full
    effort_rate: EffortRateConfig = field(default_factory=EffortRateConfig)
    joint_limits: Any = None


# ---- solver group ---------------------------------------------------------------------------------
@dataclass
class SolverConfig:
    """:class:`torch_effort.Solver` options plus the dtype and device of the run.

    A null option keeps :meth:`~torch_effort.Solver.for_dtype`'s default for ``dtype``; ``options``
    passes further fields of the solver or its method by name (an unknown name is an error when
    built); ``method`` picks the method by name (see :data:`METHODS`; null: the library default);
    ``inner`` is its old name.
    """

    _target_: str = "torch_effort.config.build_solver"
    dtype: DType = DType.float64
    device: str = "cpu"
    constraint_tolerance: float | None = None
    stationarity_tolerance: float | None = None
    max_iterations: int | None = None
    threads: int | None = 1
    time_limit: float | None = None
    method: str | None = None
    inner: str | None = None
    options: Any = None


# ---- outputs group (what a run writes) -----------------------------------------------------------
class AnimationWhen(enum.Enum):
    """When a run writes its animation: ``auto`` (if the model has a geometry and the plotting packages
    are installed), ``always`` (a model without one, or missing packages, is an error before the solve)
    or ``never``."""

    auto = "auto"
    always = "always"
    never = "never"


@dataclass
class PlotOutputConfig:
    """Figures of each run's solution (``enabled``: :func:`torch_effort.plot.plot_solution`) and of a
    multirun's efforts against duration (``sweep``, into the sweep folder when the multirun ends),
    in ``formats``. ``enabled``: ``true``, ``false``, or ``auto`` (the default outputs: the figures
    where the plotting packages, the ``plot`` extra, are installed, else a one-line note)."""

    enabled: Any = True
    formats: list[str] = field(default_factory=lambda: ["png"])
    elements: Any = None
    n_times: int = 400
    sweep: bool = True


@dataclass
class AnimationOutputConfig:
    """An animation of one element (:func:`torch_effort.animation.animate`)."""

    when: AnimationWhen = AnimationWhen.auto
    formats: list[str] = field(default_factory=lambda: ["gif"])
    element: int = 0
    fps: float = 20.0
    duration: float | None = 10.0
    time_range: Any = None
    size: int = 480


@dataclass
class MotionOutputConfig:
    """Motion files of one element (``torch_effort.motion.write_motion``): ``csv``, ``gltf`` (``.glb``), ``bvh``."""

    formats: list[str] = field(default_factory=list)
    fps: float = 30.0
    time_range: Any = None
    element: int = 0


@dataclass
class OutputConfig:
    """The ``outputs`` group: what a run writes, all of it under Hydra's run directory (``folder``
    is a sub-folder of it for the figures, animations and motion files; ``.``: the run directory)."""

    name: str = MISSING
    folder: str = "."
    summary: bool = True
    results: bool = True
    coefficients: bool = True
    plot: PlotOutputConfig = field(default_factory=PlotOutputConfig)
    animation: AnimationOutputConfig = field(default_factory=AnimationOutputConfig)
    motion: MotionOutputConfig = field(default_factory=MotionOutputConfig)


# ---- search group (torch_effort.search) -----------------------------------------------------------
@dataclass
class SearchConfig:
    """Base of the ``search`` group, and its ``zero`` choice: how the lowest effort is searched for
    (:func:`build_search`). ``zero``: one solve from zero coefficients (no search).

    ``effort_tolerance`` and ``coefficient_tolerance`` tell distinct minima apart in the report
    (:class:`torch_effort.search.MinimumTolerance`).
    """

    _target_: str = "torch_effort.config.build_search"
    kind: str = "zero"
    effort_tolerance: float = 1e-6
    coefficient_tolerance: float = 1e-3


@dataclass
class MultiStartConfig(SearchConfig):
    """:class:`torch_effort.MultiStart`: ``k`` seeded random starts (``b_j ~ N(0, (scale / k_j^decay)^2)``)
    and the zero start per problem, in one batch."""

    kind: str = "multi_start"
    k: int = 16
    scale: float = 1.0
    decay: float = 1.0
    seed: int = 0
    zero: bool = True


@dataclass
class ContinuationConfig(SearchConfig):
    """:class:`torch_effort.Continuation` along ``field`` from ``start`` to each problem's own value.
    ``max_step`` null: unbounded; ``schedule``: values every path passes; ``first``: the search at
    ``start`` as ``{kind: multi_start, k: 8, ...}`` (null: one solve from zero); ``keep``: its minima
    continued per problem."""

    kind: str = "continuation"
    field: str = "duration"
    start: Any = 20.0  # a number, or a list (an ensemble of paths)
    step: Any = 10.0  # a number, or one per start
    min_step: float = 0.1
    max_step: float | None = None
    grow: float = 1.5
    shrink: float = 0.5
    schedule: Any = None
    first: Any = None
    keep: int = 1
    max_rounds: int = 200
    # null: a step succeeds when it converges; {deviation, end_state, dense_residual} (te.Tolerances
    # fields, {} for the defaults): only when te.verify passes too
    verification: Any = None


@dataclass
class BasinHoppingConfig(SearchConfig):
    """:class:`torch_effort.BasinHopping`: ``rounds`` of ``k`` perturbations of the incumbent, whose
    first value comes from ``first`` (``{kind: continuation, ...}``; null: one solve from zero)."""

    kind: str = "basin_hopping"
    rounds: int = 4
    k: int = 8
    scale: float = 0.3
    decay: float = 1.0
    seed: int = 0
    first: Any = None


@dataclass
class NeighbourContinuationConfig(SearchConfig):
    """:class:`torch_effort.search.NeighbourContinuation`: warm starts along a nearest-neighbour tree
    through the problems; ``root``: the search of the tree's root as ``{kind: multi_start, k: 8, ...}``
    (null: one solve from zero, as ``te.solve``)."""

    kind: str = "neighbour_continuation"
    root: Any = None


@dataclass
class ThenConfig(SearchConfig):
    """:class:`torch_effort.Then`: ``second`` started from the ``keep`` lowest minima ``first`` found per
    problem, the lower of the two kept; ``first`` and ``second`` nested ``{kind: ..., ...}``."""

    kind: str = "then"
    first: Any = None
    second: Any = None
    keep: int = 1


@dataclass
class NeighbourExchangeConfig(SearchConfig):
    """:class:`torch_effort.search.NeighbourExchange`: ``first`` (nested ``{kind: ..., ...}``; null:
    one solve from zero), then up to ``rounds`` rounds in which every problem is solved again from
    its ``m`` nearest converged neighbours' solutions, the lowest kept."""

    kind: str = "neighbour_exchange"
    first: Any = None
    m: int = 4
    rounds: int = 2
    improvement: float = 1e-9


@dataclass
class FallbackConfig(SearchConfig):
    """:class:`torch_effort.Fallback`: ``second`` only on the problems ``first`` left without a
    converged result, the lower of the two kept; ``first`` and ``second`` nested ``{kind: ..., ...}``."""

    kind: str = "fallback"
    first: Any = None
    second: Any = None


# ---- top level ------------------------------------------------------------------------------------
@dataclass
class Config:
    """The primary config. The groups are typed by their own schemas; this one checks the top level.

    Attributes:
        verify: also run :func:`torch_effort.verification.verify` on the solution and save its report.
        throw: when any element did not converge, log which and why (the ``te.SolveError`` text) as
            an error; the exit code is 3 as without it. From Python, :func:`torch_effort.cli.run`
            raises the ``SolveError`` (after saving). Contradicts ``allow_failures``.
        allow_failures: exit 0 even when some elements did not converge (default: exit code 3).
        resume: skip the solve when the output directory already holds a complete ``results.json``
            for the same config (an interrupted job's is incomplete, so it is redone).
        print_limit: rows of the summary table to print (null: all).
        save_coefficients: write ``coefficients.pt`` next to ``results.json`` (the older switch;
            ``outputs.coefficients`` is the other: both must be true).
        progress: ``auto`` (a bar on a terminal, else a log line every 10 s), ``bar``, ``log`` or
            ``none`` (:class:`torch_effort.progress.SolveProgress`).
        outputs: what the run writes (the ``outputs`` group, :class:`OutputConfig`).
        search: the ``search`` group (:class:`SearchConfig`): ``zero`` solves once from zero; another
            strategy searches for the lowest effort (results.json gains a ``search`` report, and
            ``search.csv`` one row per problem).
    """

    model: Any = MISSING
    problem: Any = MISSING
    transcription: Any = MISSING
    solver: Any = MISSING
    verify: bool = False
    throw: bool = False
    allow_failures: bool = False
    resume: bool = False
    print_limit: int | None = 100
    save_coefficients: bool = True
    progress: str = "auto"
    outputs: Any = MISSING
    search: Any = None


@dataclass
class DistributionConfig:
    """A :class:`~torch_effort.sampling.ProblemDistribution` by coordinate name (:func:`build_distribution`).

    A spec is a number (fixed), ``[low, high]`` (uniform) or ``{kind: uniform|normal|fixed, ...}``;
    give ``t1`` or ``duration``, not both.
    """

    _target_: str = "torch_effort.config.build_distribution"
    start: Any = MISSING
    end: Any = MISSING
    start_velocity: Any = None
    end_velocity: Any = None
    t0: Any = 0.0
    t1: Any = None
    duration: Any = None
    parameters: Any = None


@dataclass
class GenerateConfig:
    """The primary config of ``python -m torch_effort.generate`` (``configs/generate.yaml``).

    Attributes:
        name: the dataset's name (set by the ``dataset`` file; the default output folder).
        output: the dataset's folder (re-running into it resumes; another config there is refused).
        distribution: the problems (:class:`DistributionConfig`).
        shard_size, n_shards, seed: as :func:`torch_effort.datasets.generate`.
        search: the ``search`` group (:class:`SearchConfig`, as the main entry point's): how each
            shard's problems start (``zero``: one solve from zero; ``multi_start``,
            ``neighbour_continuation``, ``continuation``, ``basin_hopping``).
        start_strategy, start_options: the older spelling of ``search`` (``zero``, ``best_of_k``,
            ``continuation`` and ``{k: 8, scale: 1.0, ...}``, :data:`torch_effort.datasets.START_OPTIONS`),
            still read; not together with a ``search`` other than ``zero``.
        shards, part, parts: the shards this job does (:func:`torch_effort.datasets.shard_range`):
            ``shards`` null (all) or ``"start:stop"``, split into ``parts`` blocks of which this job
            does block ``part`` (a multirun: ``-m part=range(4) parts=4`` or ``-m shards=0:8,8:16``).
        engine: ``local`` (this process) or ``ray`` (one Ray task per shard,
            :func:`torch_effort.datasets.generate_ray`, joining ``ray_address``).
        ray_address: the Ray cluster to join (null: ``RAY_ADDRESS`` or a local instance; ``auto``).
        progress: ``auto`` (a bar on a terminal, else log lines), ``bar``, ``log`` or ``none``.
    """

    model: Any = MISSING
    transcription: Any = MISSING
    solver: Any = MISSING
    distribution: DistributionConfig = field(default_factory=DistributionConfig)
    name: str = MISSING
    output: str = MISSING
    shard_size: int = 16
    n_shards: int = 4
    seed: int = 0
    start_strategy: str | None = None
    shards: str | None = None
    part: int = 0
    parts: int = 1
    engine: str = "local"
    ray_address: str | None = None
    progress: str = "auto"
    start_options: Any = None
    search: Any = None


_SCHEMAS = {
    ("model", "spring_masses_schema"): SpringMassesConfig,
    ("model", "free_mass_schema"): FreeMassConfig,
    ("model", "lazy_monkey_schema"): LazyMonkeyConfig,
    ("model", "hanging_chain_schema"): HangingChainConfig,
    ("model", "cart_pole_schema"): CartPoleConfig,
    ("problem", "named_problems_schema"): NamedProblemsConfig,
    ("problem", "random_problems_schema"): RandomProblemsConfig,
    ("transcription", "transcription_schema"): TranscriptionConfig,
    ("solver", "solver_schema"): SolverConfig,
    ("outputs", "outputs_schema"): OutputConfig,
    ("search", "search_schema"): SearchConfig,
    ("search", "multi_start_schema"): MultiStartConfig,
    ("search", "continuation_schema"): ContinuationConfig,
    ("search", "basin_hopping_schema"): BasinHoppingConfig,
    ("search", "neighbour_continuation_schema"): NeighbourContinuationConfig,
    ("search", "then_schema"): ThenConfig,
    ("search", "fallback_schema"): FallbackConfig,
    ("search", "neighbour_exchange_schema"): NeighbourExchangeConfig,
}


def register_configs() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent): ``config_schema`` at the top and
    ``<group>/<name>_schema`` for the groups, as the yaml files' ``defaults:`` lists name them; and
    register the ``torch_effort_choices`` resolver the ``--help`` text lists the choices with
    (:func:`config_choices`)."""
    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    cs.store(name="generate_schema", node=GenerateConfig)
    for (group, name), node in _SCHEMAS.items():
        cs.store(group=group, name=name, node=node)
    OmegaConf.register_new_resolver("torch_effort_choices", config_choices, replace=True)


def config_choices() -> str:
    """The config groups and their choices, one line per group (``model: free_mass, ...``), as Hydra's
    ``$APP_CONFIG_GROUPS`` lists them but without the ``*_schema`` entries, which type the groups'
    files and are not choices to make (``configs/config.yaml``'s ``hydra.help.template`` uses it as
    ``${torch_effort_choices:}``). Empty outside a Hydra command line."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.object_type import ObjectType

    hydra = GlobalHydra.instance()
    if not hydra.is_initialized():
        return ""
    loader = hydra.config_loader()

    def groups(parent: str) -> list[str]:
        out = []
        for name in loader.get_group_options(parent, ObjectType.GROUP):
            group = f"{parent}/{name}" if parent else name
            if group == "hydra" or group.startswith("hydra/"):
                continue
            out.append(group)
            out += groups(group)
        return out

    lines = []
    for group in sorted(groups("")):
        options = [o for o in loader.get_group_options(group, ObjectType.CONFIG) if not o.endswith("_schema")]
        if options:
            lines.append(f"{group}: {', '.join(sorted(options))}")
    return "\n".join(lines)


# ---- builders (typed arguments in, library objects out) -------------------------------------------
def build_model(name: str, parameters: Mapping[str, float] | None = None, **kwargs: Any) -> te.LagrangianModel:
    """A built-in model: ``te.models.make_model(name, **kwargs, **parameters)``.

    Raises:
        ValueError: unknown model or parameter name.
    """
    return te.models.make_model(name, **kwargs, **dict(parameters or {}))


def _check_model(model: te.LagrangianModel, for_model: str | None) -> None:
    if for_model is None:
        return
    cls = te.models.MODELS.get(for_model)
    if cls is None:
        raise ValueError(f"problem.for_model: unknown model {for_model!r}; expected one of {sorted(te.models.MODELS)}")
    if type(model) is not cls:
        raise ValueError(
            f"problem: these boundary conditions are written for model {for_model!r} ({cls.__name__}), "
            f"got {type(model).__name__}; choose model={for_model} (or set problem.for_model=null)"
        )


def _is_number(value: Any) -> bool:
    # bool is an int to Python, but `problem.t1=true` is a mistake, not 1.0
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _column(label: str, value: Any) -> torch.Tensor:
    """A number or a list of numbers (or a 0-d/1-d real tensor or array) as a float64 tensor;
    anything else is a ValueError naming ``label`` and the value given."""
    if isinstance(value, (list, tuple)):
        ok = all(_is_number(v) for v in value)
    elif hasattr(value, "shape") and hasattr(value, "dtype"):  # a tensor or an array from Python
        t = torch.as_tensor(value)
        ok = not t.is_complex() and t.dtype != torch.bool
    else:
        ok = _is_number(value)
    if not ok:
        raise ValueError(f"{label}: expected a number or a list of numbers, got {value!r}")
    t = torch.as_tensor(value, dtype=torch.float64)
    if t.ndim > 1:
        raise ValueError(f"{label}: expected a number or a list of numbers, got shape {tuple(t.shape)}")
    return t


def _mapping(label: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{label}: expected {{name: value}}, got {value!r}")
    return dict(value)


def _broadcast(columns: dict[str, torch.Tensor]) -> tuple[int, dict[str, torch.Tensor]]:
    """Common batch size of scalar/``(B,)`` columns; each column expanded to ``(B,)``."""
    sizes = {label: t.numel() for label, t in columns.items() if t.ndim == 1}
    batch = max(sizes.values(), default=1)
    for label, n in sizes.items():
        if n not in (1, batch):
            raise ValueError(f"problem.{label}: expected 1 or {batch} values (the batch size), got {n}")
    return batch, {label: t.reshape(-1).expand(batch) for label, t in columns.items()}


def _named_columns(model, start, end, start_velocity, end_velocity, t0, t1, parameters) -> dict[str, torch.Tensor]:
    columns: dict[str, torch.Tensor] = {}
    for label, values, required in (
        ("start", start, True),
        ("end", end, True),
        ("start_velocity", start_velocity, False),
        ("end_velocity", end_velocity, False),
    ):
        values = _mapping(f"problem.{label}", values)
        check_names(model, f"problem.{label}", values, required=required)
        for n in model.coordinates:
            columns[f"{label}.{n}"] = _column(f"problem.{label}.{n}", values.get(n, 0.0))
    columns["t0"] = _column("problem.t0", t0)
    columns["t1"] = _column("problem.t1", t1)
    values = _mapping("problem.parameters", parameters)
    check_names(model, "problem.parameters", values, kind="parameters")
    for n, v in values.items():
        columns[f"parameters.{n}"] = _column(f"problem.parameters.{n}", v)
    return columns


def _assemble(model, columns: dict[str, torch.Tensor], dtype, device) -> te.ProblemBatch:
    """The problems of ``(B,)`` columns by name (:meth:`~torch_effort.ProblemBatch.from_columns`)."""
    names = list(columns)
    matrix = torch.stack([columns[n] for n in names], dim=1)
    return te.ProblemBatch.from_columns(model, names, matrix, dtype=dtype, device=device)


def named_problems(
    model: te.LagrangianModel,
    start: Mapping[str, Any],
    end: Mapping[str, Any],
    start_velocity: Mapping[str, Any] | None = None,
    end_velocity: Mapping[str, Any] | None = None,
    t0: float | Sequence[float] = 0.0,
    t1: float | Sequence[float] = 1.0,
    parameters: Mapping[str, Any] | None = None,
    *,
    for_model: str | None = None,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device | None = None,
) -> te.ProblemBatch:
    """A :class:`~torch_effort.ProblemBatch` from values by coordinate name, broadcast over the batch.

    Args:
        model: the model the problems are for.
        start, end: ``{coordinate: value}`` for every coordinate; a value is a number or ``B`` numbers.
        start_velocity, end_velocity: the same, missing coordinates at rest.
        t0, t1: a number or ``B`` numbers.
        parameters: ``{model parameter: number or B numbers}``.
        for_model: registry name of the model these values are written for; ``None`` for any.
        dtype, device: of the problem tensors.

    Returns:
        ``ProblemBatch`` of ``B`` problems, ``B`` the longest list given (1 if none).

    Raises:
        ValueError: wrong model, unknown or missing coordinates, lists of different lengths, and
            everything :class:`~torch_effort.ProblemBatch` rejects.
    """
    _check_model(model, for_model)
    columns = _named_columns(model, start, end, start_velocity, end_velocity, t0, t1, parameters)
    _, columns = _broadcast(columns)
    return _assemble(model, columns, dtype, device)


def random_problems(
    model: te.LagrangianModel,
    start: Mapping[str, Any],
    end: Mapping[str, Any],
    start_velocity: Mapping[str, Any] | None = None,
    end_velocity: Mapping[str, Any] | None = None,
    t0: float = 0.0,
    t1: float = 1.0,
    parameters: Mapping[str, Any] | None = None,
    *,
    batch_size: int,
    seed: int = 0,
    position_scale: float = 0.2,
    velocity_scale: float = 0.2,
    duration_scale: float = 0.2,
    parameter_scale: float = 0.2,
    for_model: str | None = None,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device | None = None,
) -> te.ProblemBatch:
    """``batch_size`` problems drawn uniformly within ``+-scale`` of the centre problem given by name.

    A :class:`~torch_effort.sampling.ProblemDistribution` of uniforms around the centre
    (:meth:`~torch_effort.sampling.ProblemDistribution.sample` with ``seed``: float64 draws, so the
    problems do not depend on ``dtype``). Every boundary value, ``t1`` and each listed parameter is
    perturbed; ``t0`` and parameters not listed are not. With the toy-2 centre this draws the same
    problems as ``tests/problems.py::toy2_family(batch_size, seed)``.

    Args:
        model, start, end, start_velocity, end_velocity, t0, t1, parameters, for_model, dtype, device:
            as in :func:`named_problems`, but every value a number (the centre).
        batch_size: ``B >= 1``.
        seed: of the generator.
        position_scale, velocity_scale, duration_scale, parameter_scale: half-widths of the uniform
            perturbations (additive).

    Returns:
        ``ProblemBatch`` of ``batch_size`` problems.

    Raises:
        ValueError: ``batch_size < 1``, a list where a number is expected, a negative scale, a
            ``duration_scale`` that allows ``t1 <= t0``, and as :func:`named_problems`.
    """
    _check_model(model, for_model)
    if not _is_number(batch_size) or int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"problem.batch_size: expected an integer >= 1, got {batch_size!r}")
    for name, value in (
        ("seed", seed),
        ("position_scale", position_scale),
        ("velocity_scale", velocity_scale),
        ("duration_scale", duration_scale),
        ("parameter_scale", parameter_scale),
    ):
        if not _is_number(value) or not math.isfinite(value):
            raise ValueError(f"problem.{name}: expected a finite number, got {value!r}")
        if name != "seed" and value < 0:
            raise ValueError(f"problem.{name}: expected a half-width >= 0, got {value!r}")
    columns = _named_columns(model, start, end, start_velocity, end_velocity, t0, t1, parameters)
    for label, t in columns.items():
        if t.ndim:
            raise ValueError(
                f"problem.{label}: expected a number (the centre of the random batch), got a list {t.tolist()}"
            )
    if not float(seed).is_integer() or seed < 0:
        raise ValueError(f"problem.seed: expected an integer >= 0, got {seed!r}")

    def around(label: str, scale: float) -> dict[str, Uniform]:
        return {n: Uniform.around(float(columns[f"{label}.{n}"]), scale) for n in model.coordinates}

    try:
        distribution = ProblemDistribution(
            model,
            start=around("start", position_scale),
            end=around("end", position_scale),
            start_velocity=around("start_velocity", velocity_scale),
            end_velocity=around("end_velocity", velocity_scale),
            t0=float(columns["t0"]),
            t1=Uniform.around(float(columns["t1"]), duration_scale),
            parameters={
                label.removeprefix("parameters."): Uniform.around(float(t), parameter_scale)
                for label, t in columns.items()
                if label.startswith("parameters.")
            },
        )
    except ValueError as e:
        raise ValueError(f"problem: {e}") from None
    return distribution.sample(int(batch_size), int(seed), dtype=dtype, device=device)


def build_transcription(
    model: te.LagrangianModel,
    n_active_modes: int,
    n_passive_modes: int | None = None,
    quadrature: Mapping[str, Any] | None = None,
    constraints: str | Constraints = "collocation",
    power: str | PowerKind = "full",
    effort_rate: Mapping[str, Any] | None = None,
    joint_limits: Mapping[str, Sequence[float]] | None = None,
    basis: str | BasisKind = "appendix_a",
    *,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device | None = None,
) -> te.Transcription:
    """A :class:`~torch_effort.Transcription` from plain options.

    Args:
        model: the model.
        n_active_modes, n_passive_modes: ``N_a``, ``N_p`` (``None``: the basis's default, ``10 N_a``
            for Appendix A).
        quadrature: ``{"kind": "gauss_legendre" | "mapped_gauss_legendre", "nodes": n | None}``
            (``None``: the basis's default rule; a null kind too) or ``{"kind": "simpson",
            "intervals": k | None}`` (``None``: ``2 N_a``, the paper's code).
        constraints: ``"collocation"`` or ``"fourier"``.
        power: ``"full"``, ``"active"`` or ``"paper"``.
        effort_rate: ``{"kind": "p2"}`` or ``{"kind": "polynomial", "coefficients": {n: c_n}}``.
        joint_limits: ``{active coordinate: [lower, upper]}``.
        basis: ``"appendix_a"`` or ``"chebyshev"`` (:mod:`torch_effort.basis`).
        dtype, device: of the transcription.

    Raises:
        ValueError: an option that does not belong to the chosen kind, and everything
            :class:`~torch_effort.Transcription` rejects.
    """
    quadrature = dict(quadrature or {})
    kind = quadrature.get("kind")
    kind = None if kind is None else choice_name(kind)
    nodes, intervals = quadrature.get("nodes"), quadrature.get("intervals")
    if kind in (None, "gauss_legendre", "mapped_gauss_legendre"):
        if intervals is not None:
            raise ValueError(f"quadrature.intervals: applies to kind simpson only, got {intervals!r} with {kind}")
        if nodes is None:
            rule = None
        elif kind is None:  # the basis's own Gauss-Legendre family
            rule = make_basis(choice_name(basis)).rule(int(nodes))
        else:
            rule = (te.GaussLegendre if kind == "gauss_legendre" else te.MappedGaussLegendre)(int(nodes))
    elif kind == "simpson":
        if nodes is not None:
            raise ValueError(f"quadrature.nodes: applies to kind gauss_legendre only, got {nodes!r} with simpson")
        rule = te.Simpson(2 * int(n_active_modes) if intervals is None else int(intervals))
    else:
        raise ValueError(
            f"quadrature.kind: expected 'gauss_legendre', 'mapped_gauss_legendre' or 'simpson', got {kind!r}"
        )

    effort_rate = dict(effort_rate or {})
    rate_kind = choice_name(effort_rate.get("kind", "p2"))
    coefficients = effort_rate.get("coefficients")
    if rate_kind == "p2":
        if coefficients is not None:
            raise ValueError("effort_rate.coefficients: applies to kind polynomial only (p2 is f = P^2)")
        rate = te.PowerSquared()
    elif rate_kind == "polynomial":
        if not coefficients:
            raise ValueError(
                "effort_rate.coefficients: kind polynomial needs {power: coefficient}, e.g. {2: 1.0, 3: 1.0}"
            )
        rate = te.PowerPolynomial({int(n): float(c) for n, c in coefficients.items()})
    else:
        raise ValueError(f"effort_rate.kind: expected 'p2' or 'polynomial', got {rate_kind!r}")

    limits = {}
    for name, bounds in dict(joint_limits or {}).items():
        if len(bounds) != 2:
            raise ValueError(f"joint_limits[{name!r}]: expected [lower, upper], got {list(bounds)}")
        limits[name] = (float(bounds[0]), float(bounds[1]))

    return te.Transcription(
        model,
        n_active_modes,
        n_passive_modes,
        quadrature=rule,
        constraints=choice_name(constraints),
        power=choice_name(power),
        effort_rate=rate,
        joint_limits=limits or None,
        dtype=dtype,
        device=device,
        basis=choice_name(basis),
    )


def torch_dtype(dtype: str | DType) -> torch.dtype:
    """``"float64"``/``"float32"`` (or the enum) as a ``torch.dtype``."""
    return {"float64": torch.float64, "float32": torch.float32}[choice_name(dtype)]


METHODS = te.METHODS


def build_solver(
    dtype: str | DType = "float64",
    device: str | None = None,
    constraint_tolerance: float | None = None,
    stationarity_tolerance: float | None = None,
    max_iterations: int | None = None,
    options: Mapping[str, Any] | None = None,
    method: str | None = None,
    inner: str | None = None,
    threads: int | None = 1,
    time_limit: float | None = None,
) -> te.Solver:
    """:meth:`Solver.for_dtype` with the given options (``None`` keeps the dtype's default).

    Args:
        dtype: the run's dtype; picks the default tolerances.
        device: the run's device; not a solver option (:func:`build_run` passes it to the
            transcription and the problems), accepted so the ``solver`` group instantiates whole.
        constraint_tolerance, stationarity_tolerance, max_iterations: see :class:`~torch_effort.Solver`.
        options: further fields by name, of :class:`~torch_effort.Solver` or of its method (e.g.
            ``max_penalty`` of an augmented-Lagrangian method).
        method: a key of :data:`METHODS`, or ``None`` for the library default.
        inner: the old name of ``method``.
        threads: CPU threads of the solve (:attr:`~torch_effort.Solver.threads`; ``None``: torch's
            own setting, which the ``OMP_NUM_THREADS`` environment variable sets).
        time_limit: seconds after which the elements still running stop with ``TIME_LIMIT``
            (:attr:`~torch_effort.Solver.time_limit`; ``None``: no limit).

    Raises:
        ValueError: an unknown option or method name.
    """
    if method is not None and inner is not None and method != inner:
        raise ValueError(f"solver.method and solver.inner (its old name) disagree: {method!r} vs {inner!r}")
    key = "solver.method"
    if method is None and inner is not None:
        method, key = inner, "solver.inner"
    overrides = dict(options or {})
    for name, value in (
        ("constraint_tolerance", constraint_tolerance),
        ("stationarity_tolerance", stationarity_tolerance),
        ("max_iterations", max_iterations),
    ):
        if value is not None:
            overrides[name] = value
    dt = torch_dtype(dtype)
    base = te.Solver.for_dtype(dt)
    if method is not None:
        if method not in METHODS:
            raise ValueError(f"{key}: expected one of {sorted(METHODS)}, got {method!r}")
        base = replace(base, method=METHODS[method]().for_dtype(dt))
    solver_fields = {f.name for f in fields(te.Solver)} - {"method"}
    method_fields = {f.name for f in fields(base.method)}
    unknown = sorted(set(overrides) - solver_fields - method_fields)
    if unknown:
        raise ValueError(
            f"solver.options: unknown options {unknown}; expected names from {sorted(solver_fields)} (the solver) "
            f"or {sorted(method_fields)} ({type(base.method).__name__})"
        )
    method_options = {k: v for k, v in overrides.items() if k in method_fields and k not in solver_fields}
    solver_options = {
        "threads": threads,
        "time_limit": time_limit,
        **{k: v for k, v in overrides.items() if k in solver_fields},
    }
    return replace(base, method=replace(base.method, **method_options), **solver_options)


_SEARCH_KINDS = (
    "zero",
    "multi_start",
    "continuation",
    "basin_hopping",
    "neighbour_continuation",
    "neighbour_exchange",
    "then",
    "fallback",
)


def build_search(kind: str = "zero", effort_tolerance: float = 1e-6, coefficient_tolerance: float = 1e-3, **options):
    """A :mod:`torch_effort.search` strategy from plain options (the ``search`` group).

    Args:
        kind: ``zero`` (:class:`~torch_effort.SingleStart`), ``multi_start``, ``continuation``,
            ``basin_hopping``, ``neighbour_continuation``, ``neighbour_exchange``, ``then`` or ``fallback``.
        effort_tolerance, coefficient_tolerance: :class:`~torch_effort.search.MinimumTolerance`.
        options: the strategy's fields (see :class:`MultiStartConfig`, :class:`ContinuationConfig`,
            :class:`BasinHoppingConfig`, :class:`NeighbourContinuationConfig`); ``first`` a nested
            ``{kind: ..., ...}`` (null: ``zero``), ``root`` one too (null: a solve from zero),
            ``max_step`` null for unbounded, ``schedule`` a list or null.

    Raises:
        ValueError: an unknown kind or option, and everything the strategy rejects.
    """
    from torch_effort import search

    kind = choice_name(kind)
    tolerance = search.MinimumTolerance(effort=effort_tolerance, coefficients=coefficient_tolerance)
    classes = {
        "zero": search.SingleStart,
        "multi_start": search.MultiStart,
        "continuation": search.Continuation,
        "basin_hopping": search.BasinHopping,
        "neighbour_continuation": search.NeighbourContinuation,
        "neighbour_exchange": search.NeighbourExchange,
        "then": search.Then,
        "fallback": search.Fallback,
    }
    if kind not in classes:
        raise ValueError(f"search.kind: expected one of {list(_SEARCH_KINDS)}, got {kind!r}")
    cls = classes[kind]
    options = dict(options)
    if kind in ("then", "fallback"):
        for name in ("first", "second"):
            if not options.get(name):
                raise ValueError(f"search.{name}: kind {kind!r} needs a nested strategy {{kind: ..., ...}}, got None")
        options["second"] = build_search(**dict(options.pop("second")))
    if "first" in options:
        first = options.pop("first")
        options["first"] = build_search(**dict(first)) if first else search.SingleStart(tolerance)
    if "root" in options:
        root = options.pop("root")
        options["root"] = build_search(**dict(root)) if root else None
    if options.get("max_step", 0.0) is None:
        options["max_step"] = math.inf
    if "schedule" in options:
        options["schedule"] = tuple(float(v) for v in (options["schedule"] or ()))
    if options.get("verification") is not None:
        options["verification"] = te.Tolerances(**{k: float(v) for k, v in dict(options["verification"]).items()})
    for name in ("start", "step"):
        if isinstance(options.get(name), (list, tuple)):
            options[name] = tuple(options[name])
    known = {f.name for f in fields(cls)} - {"tolerance"}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"search: unknown options {unknown} for kind {kind!r}; expected names from {sorted(known)}")
    if kind in ("then", "fallback"):  # no tolerance of their own: their stages' tolerances tell minima apart
        return cls(**options)
    return cls(**options, tolerance=tolerance)


# ---- assembly (the one DictConfig consumer here) ---------------------------------------------------
@dataclass
class Run:
    """The library objects a composed config describes."""

    model: te.LagrangianModel
    problems: te.ProblemBatch
    transcription: te.Transcription
    solver: te.Solver
    dtype: torch.dtype
    device: torch.device
    search: Any = None  # a torch_effort.search strategy (the search group), None: one solve from zero


class ConfigError(ValueError, CompactHydraException):
    """A composed config that cannot run, said in one message: a ``ValueError`` that Hydra's command
    line prints as it is, without a traceback (a Hydra "compact" exception)."""


def check_missing(cfg: DictConfig, groups: Sequence[str] | None = None) -> None:
    """Every required value (``???`` in a config, e.g. ``problem.start`` of ``problem=explicit``) is given.

    Args:
        cfg: the composed config.
        groups: check only the keys under these top-level groups (default: every key).

    Raises:
        ConfigError: naming every missing key, with how to give them on the command line.
    """
    missing = sorted(OmegaConf.missing_keys(cfg))
    if groups is not None:
        missing = [key for key in missing if key.split(".")[0] in groups]
    if not missing:
        return
    example = " ".join(f"'{key}=...'" for key in missing)
    hint = ""
    if any(key.startswith("problem.") for key in missing):
        hint = (
            " (positions and velocities by coordinate name, a number or a list of B numbers each, e.g. "
            "'problem.start={q:0.8,alpha:0}' 'problem.end={q:0.3,alpha:2.2}' 'problem.t1=[1.5,2.0]')"
        )
    raise ConfigError(
        f"{', '.join(missing)}: required by the chosen configs but not given; give "
        f"{'it' if len(missing) == 1 else 'them'} on the command line: {example}{hint}"
    )


def check_keys(cfg: DictConfig, path: str = "") -> None:
    """Every key of a schema-typed node is a field of its schema.

    Composition already rejects a misspelt key (``model.mm=2``); this also catches keys added
    explicitly with ``+`` (``+model.mm=2``, ``+verfy=true``), which Hydra lets past a schema.

    Raises:
        ConfigError: a ``ValueError`` naming the unknown key and the expected ones.
    """
    schema = OmegaConf.get_type(cfg)
    if dataclasses.is_dataclass(schema):
        expected = [f.name for f in fields(schema)]
        unknown = [k for k in cfg if k not in expected]
        if unknown:
            where = path or "the top level"
            raise ConfigError(f"{where}: unknown keys {unknown} for {schema.__name__}; expected keys from {expected}")
    for key in cfg:
        if OmegaConf.is_missing(cfg, key):
            continue
        value = cfg[key]
        if isinstance(value, DictConfig):
            check_keys(value, f"{path}.{key}" if path else str(key))


def build_run(cfg: DictConfig) -> Run:
    """Instantiate ``cfg.model``, ``cfg.problem``, ``cfg.transcription`` and ``cfg.solver``.

    Raises:
        ConfigError: a ``ValueError``: a key the schemas do not know (see :func:`check_keys`), a required
            value not given (:func:`check_missing`), a ``solver.device`` this machine does not have.
        hydra.errors.InstantiationException: wrapping the builder's ``ValueError``.
    """
    model, transcription, solver, dtype, device = _build_common(cfg)
    problems = instantiate(cfg.problem, model=model, dtype=dtype, device=device, _convert_="all")
    search = instantiate(cfg.search, _convert_="all") if cfg.get("search") is not None else None
    return Run(model, problems, transcription, solver, dtype, device, search)


def _build_common(cfg: DictConfig):
    """The groups the solve and the generation entry points share: check the keys, then build the
    model, its transcription and the solver in the solver group's dtype and device."""
    check_keys(cfg)
    check_missing(cfg, ("model", "transcription", "solver"))
    dtype = torch_dtype(cfg.solver.dtype)
    try:
        device = check_device(cfg.solver.device, "solver.device")
    except ValueError as e:
        raise ConfigError(str(e)) from None
    model = instantiate(cfg.model, _convert_="all")
    transcription = instantiate(cfg.transcription, model=model, dtype=dtype, device=device, _convert_="all")
    solver = instantiate(cfg.solver, _convert_="all")
    check_missing(cfg)  # the problems, the distribution, ...: once the groups above are known to build
    return model, transcription, solver, dtype, device


def build_distribution(
    model: te.LagrangianModel,
    start: Mapping[str, Any],
    end: Mapping[str, Any],
    start_velocity: Mapping[str, Any] | None = None,
    end_velocity: Mapping[str, Any] | None = None,
    t0: Any = 0.0,
    t1: Any = None,
    duration: Any = None,
    parameters: Mapping[str, Any] | None = None,
) -> ProblemDistribution:
    """:class:`~torch_effort.sampling.ProblemDistribution` of ``model`` from plain values (see
    :class:`DistributionConfig`).

    Raises:
        ValueError: everything :class:`~torch_effort.sampling.ProblemDistribution` rejects, the
            message prefixed with ``distribution.``.
    """
    try:
        return ProblemDistribution(
            model,
            start=start,
            end=end,
            start_velocity=start_velocity or {},
            end_velocity=end_velocity or {},
            t0=t0,
            t1=t1,
            duration=duration,
            parameters=parameters or {},
        )
    except ValueError as e:
        raise ValueError(f"distribution.{e}") from None


@dataclass
class Generation:
    """The library objects a composed ``generate`` config describes."""

    model: te.LagrangianModel
    distribution: ProblemDistribution
    transcription: te.Transcription
    solver: te.Solver
    search: Any = None  # the search group's strategy; None: one solve from zero
    start_strategy: str | None = None  # the older spelling, when the config uses it
    start_options: dict[str, Any] | None = None

    def start(self) -> dict[str, Any]:
        """The start keywords of :func:`torch_effort.datasets.generate` (``search=`` or the older spelling)."""
        if self.start_strategy is not None or self.start_options is not None:
            return {"start_strategy": self.start_strategy or "zero", "start_options": self.start_options}
        return {"search": self.search}


def build_generation(cfg: DictConfig) -> Generation:
    """Instantiate ``cfg.model``, ``cfg.distribution``, ``cfg.transcription``, ``cfg.solver`` and
    ``cfg.search`` of a config composed from ``configs/generate.yaml``.

    Raises:
        ValueError: a key the schemas do not know (see :func:`check_keys`); the older
            ``start_strategy``/``start_options`` together with a ``search`` other than ``zero``.
        hydra.errors.InstantiationException: wrapping the builder's ``ValueError``.
    """
    from torch_effort.search import SingleStart

    model, transcription, solver, _, _ = _build_common(cfg)
    distribution = instantiate(cfg.distribution, model=model, _convert_="all")
    search = instantiate(cfg.search, _convert_="all") if cfg.get("search") is not None else None
    strategy = cfg.get("start_strategy")
    options = dict(cfg.start_options) if cfg.get("start_options") is not None else None
    if (strategy is not None or options is not None) and search is not None and not isinstance(search, SingleStart):
        raise ValueError(
            f"start_strategy={strategy}: the older spelling of search=; give one of them (search={cfg.search.kind} is "
            "set): search=zero for zero, search=multi_start for best_of_k, search=neighbour_continuation for "
            "continuation (docs/datasets.md)"
        )
    return Generation(model, distribution, transcription, solver, search, strategy, options)


# ---- output plan (what a run writes; checked before the solve) ------------------------------------
FIGURE_FORMATS = ("png", "svg")
ANIMATION_FORMATS = ("gif", "mp4")
MOTION_FORMATS = {"csv": ".csv", "gltf": ".glb", "bvh": ".bvh"}
"""Motion-file formats of ``outputs.motion.formats`` and the suffix each is written with."""


@dataclass(frozen=True)
class OutputPlan:
    """The checked ``outputs`` group of a run (:func:`build_output`).

    Attributes:
        name: the group's choice (``default``, ``minimal``, ``all``, ...).
        folder: where figures, animations and motion files go (the run directory or a folder in it).
        summary, results, coefficients: log the summary table; write ``results.json``; write
            ``coefficients.pt``.
        plot_formats: formats of ``solution.<format>`` (empty: no figure).
        plot_elements: elements drawn (``None``: the first four).
        plot_n_times: times per element in the figure.
        sweep_formats: formats of a multirun's ``effort_vs_duration.<format>`` (empty: none).
        animation_formats: formats of ``animation.<format>`` (empty: none; with ``when=auto`` and a
            model without geometry, emptied by :meth:`for_model`).
        animation: the keyword arguments of :func:`torch_effort.animation.animate` (element, fps,
            duration, time_range, size).
        motion_formats: formats of ``motion.<suffix>`` (:data:`MOTION_FORMATS`).
        motion: the keyword arguments of ``torch_effort.motion.write_motion`` (fps, time_range, element).
        skipped: ``(file, why)`` of what is not written for want of the plotting packages
            (``outputs.plot.enabled=auto``, ``animation.when=auto``); :attr:`notes` says it in a line.
    """

    name: str
    folder: Any
    summary: bool
    results: bool
    coefficients: bool
    plot_formats: tuple[str, ...]
    plot_elements: tuple[int, ...] | None
    plot_n_times: int
    sweep_formats: tuple[str, ...]
    animation_when: str
    animation_formats: tuple[str, ...]
    animation: dict[str, Any]
    motion_formats: tuple[str, ...]
    motion: dict[str, Any]
    skipped: tuple[tuple[str, str], ...] = ()

    @property
    def notes(self) -> tuple[str, ...]:
        """One line for the run's log saying what is not written and why (empty: nothing skipped)."""
        if not self.skipped:
            return ()
        files = ", ".join(name for name, _ in self.skipped)
        return (
            f"{files} not written: {self.skipped[0][1]} (outputs.plot.enabled=true or outputs.animation.when=always "
            "makes that an error; outputs=minimal writes no figures)",
        )

    def for_model(self, model: te.LagrangianModel, problems: te.ProblemBatch) -> OutputPlan:
        """The plan for a run of ``problems`` of ``model``: animation dropped under ``when=auto``
        for a model without geometry, everything else checked against the model and the batch.

        Raises:
            ValueError: ``when=always`` (or glTF/BVH motion files) for a model without geometry; an
                element index (``outputs.plot.elements``, ``outputs.animation.element``,
                ``outputs.motion.element``) outside the batch; a ``time_range`` outside that element's
                ``[t0, t1]``; an ``outputs.motion.fps`` that would give more than
                :data:`torch_effort.motion.MAX_FRAMES` frames.
        """
        batch_size = problems.batch_size
        name = type(model).__name__
        formats = self.animation_formats
        if formats and not model.has_geometry:
            if self.animation_when == "always":
                raise ValueError(
                    f"outputs.animation.when=always: model {name} has no geometry (points(), point_names), so it "
                    "cannot be animated; set outputs.animation.when=auto (animate when there is a geometry) or never"
                )
            formats = ()
        drawn = [f for f in self.motion_formats if f != "csv"]
        if drawn and not model.has_geometry:
            raise ValueError(
                f"outputs.motion.formats: {drawn} need a model with geometry (a skeleton); model {name} has none "
                "(csv needs none)"
            )
        for label, indices, used in (
            ("outputs.plot.elements", self.plot_elements or (), bool(self.plot_formats)),
            ("outputs.animation.element", (self.animation["element"],), bool(formats)),
            ("outputs.motion.element", (self.motion["element"],), bool(self.motion_formats)),
        ):
            bad = [i for i in indices if i >= batch_size]
            if used and bad:
                raise ValueError(f"{label}: expected indices in 0..{batch_size - 1} (the batch), got {bad}")
        for label, options, used in (
            ("outputs.animation.time_range", self.animation, bool(formats)),
            ("outputs.motion.time_range", self.motion, bool(self.motion_formats)),
        ):
            span, i = options["time_range"], options["element"]
            t0, t1 = float(problems.t0[i]), float(problems.t1[i])
            if used and span is not None and not t0 <= span[0] < span[1] <= t1:
                raise ValueError(
                    f"{label}: expected [start, end] within element {i}'s [t0, t1] = [{t0:g}, {t1:g}], got {list(span)}"
                )
        # the frames a motion file would hold, before the solve (the writers check it again)
        limit = None
        if self.motion_formats:
            limit = getattr(importlib.import_module("torch_effort.motion"), "MAX_FRAMES", None)
        if limit is not None:
            i, span = self.motion["element"], self.motion["time_range"]
            length = (span[1] - span[0]) if span is not None else float(problems.t1[i] - problems.t0[i])
            count = math.floor(length * self.motion["fps"] * (1 + 1e-12) + 1e-9) + 1
            if count > limit:
                raise ValueError(
                    f"outputs.motion.fps: {self.motion['fps']!r} frames per unit of model time over element {i}'s "
                    f"{length:g} time units is {count} frames, more than {limit} a motion file holds; lower "
                    "outputs.motion.fps or set outputs.motion.time_range"
                )
        skipped = (
            self.skipped if model.has_geometry else tuple(p for p in self.skipped if not p[0].startswith("animation"))
        )
        return replace(self, animation_formats=formats, skipped=skipped)


def _formats(label: str, value: Any, allowed: Sequence[str]) -> tuple[str, ...]:
    if value is None:
        return ()
    values = [value] if isinstance(value, str) else list(value)
    bad = [v for v in values if v not in allowed]
    if bad:
        raise ValueError(f"{label}: unknown formats {bad}; expected names from {list(allowed)}")
    return tuple(dict.fromkeys(values))  # in order, once each


def _positive_number(label: str, value: Any, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if not (_is_number(value) and math.isfinite(value) and value > 0):
        raise ValueError(f"{label}: expected a number > 0{' or null' if optional else ''}, got {value!r}")
    return float(value)


def _index(label: str, value: Any) -> int:
    if not (_is_number(value) and float(value).is_integer() and value >= 0):
        raise ValueError(f"{label}: expected an element index (an integer >= 0), got {value!r}")
    return int(value)


def _time_range(label: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if not (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2) or not all(
        _is_number(v) and math.isfinite(v) for v in value
    ):
        raise ValueError(f"{label}: expected [start, end] (two numbers) or null, got {value!r}")
    if not value[0] < value[1]:
        raise ValueError(f"{label}: expected start < end, got {list(value)}")
    return float(value[0]), float(value[1])


def _writable_folder(label: str, folder: Any) -> None:
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-check-"):
            pass
    except OSError as e:
        raise ValueError(f"{label}: cannot write to {str(folder)!r} ({type(e).__name__}: {e})") from None


def build_output(output: Mapping[str, Any], output_dir: Any) -> OutputPlan:
    """Check the ``outputs`` group (a plain mapping of :class:`OutputConfig`) against the run's folder.

    Checks what can be checked before the model is built: format names, frame rates, durations,
    time ranges, sizes, element indices >= 0, the plotting packages a chosen output needs, and that
    the run directory and ``outputs.folder`` (a folder inside it) can be written.
    :meth:`OutputPlan.for_model` checks the rest once the model and the batch are built.

    Args:
        output: ``OmegaConf.to_container(cfg.outputs)``.
        output_dir: the run directory (Hydra's ``runtime.output_dir``).

    Returns:
        :class:`OutputPlan`.

    Raises:
        ValueError: naming the option (``outputs.animation.fps``, ``outputs.folder``, ...), the
            expected and the given value; a folder that cannot be written; a missing plotting
            package (``pip install torch-effort[plot]``).
    """
    from pathlib import Path

    o = dict(output)
    plot, animation, motion = dict(o.get("plot") or {}), dict(o.get("animation") or {}), dict(o.get("motion") or {})
    when = choice_name(animation.get("when", "auto"))
    if when not in AnimationWhen.__members__:
        raise ValueError(f"outputs.animation.when: expected one of {list(AnimationWhen.__members__)}, got {when!r}")

    formats = _formats("outputs.plot.formats", plot.get("formats"), FIGURE_FORMATS)
    enabled = plot.get("enabled", True)
    if not (isinstance(enabled, bool) or enabled == "auto"):
        raise ValueError(f"outputs.plot.enabled: expected true, false or auto, got {enabled!r}")
    plot_formats = formats if enabled else ()
    sweep_formats = formats if plot.get("sweep", True) else ()  # a multirun's figure: not the jobs' own
    elements = plot.get("elements")
    if elements is not None:
        elements = tuple(
            _index("outputs.plot.elements", e) for e in ([elements] if _is_number(elements) else list(elements))
        )
        if not elements:
            raise ValueError("outputs.plot.elements: expected an index, a list of indices or null, got []")
    n_times = plot.get("n_times", 400)
    if not (_is_number(n_times) and float(n_times).is_integer() and n_times >= 2):
        raise ValueError(f"outputs.plot.n_times: expected an integer >= 2, got {n_times!r}")

    animation_formats = () if when == "never" else _formats(
        "outputs.animation.formats", animation.get("formats"), ANIMATION_FORMATS
    )  # fmt: skip
    if when == "always" and not animation_formats:
        raise ValueError("outputs.animation.formats: expected at least one of ['gif', 'mp4'] with when=always, got []")
    fps = _positive_number("outputs.animation.fps", animation.get("fps", 20.0))
    if "gif" in animation_formats and fps > 50:
        raise ValueError(f"outputs.animation.fps: a GIF shows at most 50 frames per second, got {fps!r} (or write mp4)")
    size = animation.get("size", 480)
    if not (_is_number(size) and float(size).is_integer() and size >= 64 and size % 16 == 0):
        raise ValueError(f"outputs.animation.size: expected a multiple of 16 >= 64 (pixels), got {size!r}")
    animate = {
        "element": _index("outputs.animation.element", animation.get("element", 0)),
        "fps": fps,
        "duration": _positive_number("outputs.animation.duration", animation.get("duration"), optional=True),
        "time_range": _time_range("outputs.animation.time_range", animation.get("time_range")),
        "size": int(size),
    }
    motion_formats = _formats("outputs.motion.formats", motion.get("formats"), tuple(MOTION_FORMATS))
    write_motion = {
        "fps": _positive_number("outputs.motion.fps", motion.get("fps", 30.0)),
        "time_range": _time_range("outputs.motion.time_range", motion.get("time_range")),
        "element": _index("outputs.motion.element", motion.get("element", 0)),
    }

    from torch_effort.plot import require_plotting

    def missing(*modules: str) -> str | None:
        """Why the plotting packages ``modules`` cannot be used (``None``: they can)."""
        for module in modules:
            try:
                require_plotting(module)
            except ImportError as e:
                return str(e)
        return None

    # auto (the default outputs): what the installed packages allow; OutputPlan.notes says the rest
    skipped = []
    figure_why = missing("matplotlib") if enabled == "auto" and (plot_formats or sweep_formats) else None
    if figure_why:  # the multirun's figure too: it needs the same packages
        skipped += [(f"solution.{f}", figure_why) for f in plot_formats]
        plot_formats, sweep_formats = (), ()
    animation_modules = {"gif": ("matplotlib", "PIL"), "mp4": ("matplotlib", "imageio", "imageio_ffmpeg")}
    if when == "auto" and animation_formats:
        animation_why = missing(*dict.fromkeys(m for f in animation_formats for m in animation_modules[f]))
        if animation_why:
            skipped += [(f"animation.{f}", animation_why) for f in animation_formats]
            animation_formats = ()

    needs = []
    if plot_formats or animation_formats:
        needs.append(("outputs.plot" if plot_formats else "outputs.animation", "matplotlib"))
    if "gif" in animation_formats:
        needs.append(("outputs.animation.formats", "PIL"))
    if "mp4" in animation_formats:
        needs += [("outputs.animation.formats", "imageio"), ("outputs.animation.formats", "imageio_ffmpeg")]
    for label, module in needs:
        try:
            require_plotting(module)
        except ImportError as e:
            raise ValueError(f"{label}: {e} (or choose outputs=minimal)") from None
    if motion_formats:
        import importlib

        try:
            importlib.import_module("torch_effort.motion")
        except ImportError as e:
            raise ValueError(
                f"outputs.motion.formats: {list(motion_formats)} need torch_effort.motion, which cannot be imported "
                f"({e}; pip install torch-effort[motion]); set outputs.motion.formats=[]"
            ) from None

    run_dir = Path(output_dir)
    _writable_folder("hydra.run.dir (the run directory)", run_dir)
    folder_name = str(o.get("folder", "."))
    folder = (run_dir / folder_name).resolve()
    if Path(folder_name).is_absolute() or not folder.is_relative_to(run_dir.resolve()):
        raise ValueError(
            f"outputs.folder: expected a folder inside the run directory (relative, no '..'), got {folder_name!r}"
        )
    if plot_formats or animation_formats or motion_formats:
        _writable_folder("outputs.folder", folder)
    return OutputPlan(
        name=str(o.get("name", "?")),
        folder=folder,
        summary=bool(o.get("summary", True)),
        results=bool(o.get("results", True)),
        coefficients=bool(o.get("coefficients", True)),
        plot_formats=plot_formats,
        plot_elements=elements,
        plot_n_times=int(n_times),
        sweep_formats=sweep_formats,
        animation_when=when,
        animation_formats=animation_formats,
        animation=animate,
        motion_formats=motion_formats,
        motion=write_motion,
        skipped=tuple(skipped),
    )
