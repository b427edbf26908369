"""How a dataset's problems start: a :mod:`torch_effort.search` strategy and a warm start, and the
older names (:data:`START_STRATEGIES`) that stand for three of them.

A dataset takes the strategy objects the rest of the library takes (``search=``): ``None`` or
:class:`~torch_effort.SingleStart` (one ``te.solve`` per shard, from zero or from ``warm_start=``),
:class:`~torch_effort.MultiStart`, :class:`~torch_effort.search.NeighbourContinuation`,
:class:`~torch_effort.Continuation`, :class:`~torch_effort.BasinHopping`, :class:`~torch_effort.Then`.
Every ``seed`` of the strategy (its composed ones' too) is replaced per shard by
``shard_seed(seed, shard)`` (:func:`torch_effort.search.reseeded`), so a shard depends only on
``(seed, shard)``. The older spelling ``start_strategy=``/``start_options=`` still works:

* ``"zero"`` is ``search=None``;
* ``"best_of_k"`` with ``{k, scale, decay}`` is ``MultiStart(k=k, scale=scale, decay=decay)``;
* ``"continuation"`` with ``{root, k, scale, decay}`` is ``NeighbourContinuation(root=MultiStart(k=k,
  scale=scale, decay=decay))`` (``root: best_of_k``) or ``NeighbourContinuation(root=None)``
  (``root: zero``).

The manifest records a start as before for these three (``start_strategy`` and ``start_options``,
whichever spelling made it), any other strategy as ``start_strategy: search`` with its
``describe()`` (without seeds) under ``search``, and a warm start by its ``describe()``: under its
``kind`` (``start_strategy: <kind>``) when the strategy is ``zero``, else under ``warm_start``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from torch_effort.problem import ProblemBatch
from torch_effort.result import Solution
from torch_effort.search import (
    MultiStart,
    NeighbourContinuation,
    NeighbourExchange,
    SingleStart,
    reseeded,
    start_labels,
)
from torch_effort.solvers import Solver, solve
from torch_effort.transcription import Transcription
from torch_effort.warm_start import resolve_warm_start

__all__ = [
    "START_STRATEGIES",
    "START_OPTIONS",
    "start_options_of",
    "strategy_from_name",
    "resolve_start",
    "start_record",
    "solve_shard",
]

START_STRATEGIES = ("zero", "best_of_k", "continuation")
"""The older names of three start strategies (``start_strategy=``; module docstring): ``zero`` starts
every element from zero coefficients; ``best_of_k`` solves the zero start and ``k`` seeded random ones
per problem in one batch (:class:`torch_effort.MultiStart`) and keeps the lowest; ``continuation``
orders the shard's problems along a nearest-neighbour tree through input space and warm-starts each
from its solved neighbour, one batch per tree level (:class:`torch_effort.search.NeighbourContinuation`)."""
START_OPTIONS = {
    "zero": {},
    "best_of_k": {"k": 8, "scale": 1.0, "decay": 1.0},
    "continuation": {"root": "best_of_k", "k": 8, "scale": 1.0, "decay": 1.0},
}
"""Each older start strategy's options and their defaults (``start_options``): ``k``, ``scale``,
``decay``: the random starts of :func:`torch_effort.search.random_starts`; ``root``: how the
continuation's first problem is solved (``best_of_k`` or ``zero``)."""

# config keys a warm start's kind may not take (the manifest's config block has them)
_RESERVED = ("format_version", "model", "layout", "transcription", "distribution", "solver", "seed", "shard_size")
_RESERVED += ("start_strategy", "start_options", "search", "warm_start", *START_STRATEGIES)


def start_options_of(strategy: str, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The options of the older start strategy ``strategy``: :data:`START_OPTIONS` updated by ``options``.

    Raises:
        ValueError: an unknown strategy, an unknown option (naming it) or a value out of range.
    """
    if strategy not in START_STRATEGIES:
        raise ValueError(
            f"start_strategy: expected one of {list(START_STRATEGIES)}, got {strategy!r} (or pass a strategy "
            "object: search=te.MultiStart(...), te.search.NeighbourContinuation(...), te.Continuation(...), ...)"
        )
    merged = dict(START_OPTIONS[strategy])
    unknown = sorted(set(options or {}) - set(merged))
    if unknown:
        raise ValueError(
            f"start_options: unknown options {unknown} for start strategy {strategy!r}; expected names from "
            f"{sorted(merged)}"
        )
    merged.update(options or {})
    if "k" in merged:
        MultiStart(k=merged["k"], scale=merged["scale"], decay=merged["decay"])  # range checks, naming the field
        merged["k"], merged["scale"], merged["decay"] = int(merged["k"]), float(merged["scale"]), float(merged["decay"])
    if "root" in merged and merged["root"] not in ("best_of_k", "zero"):
        raise ValueError(f"start_options.root: expected 'best_of_k' or 'zero', got {merged['root']!r}")
    return merged


def strategy_from_name(strategy: str, options: Mapping[str, Any] | None = None) -> Any:
    """The strategy object an older name stands for (module docstring); ``None`` for ``zero``.

    Raises:
        ValueError: as :func:`start_options_of`.
    """
    opts = start_options_of(strategy, options)
    if strategy == "zero":
        return None
    random = {"k": opts["k"], "scale": opts["scale"], "decay": opts["decay"]}
    if strategy == "best_of_k":
        return MultiStart(**random)
    return NeighbourContinuation(root=MultiStart(**random) if opts["root"] == "best_of_k" else None)


def _older_name(strategy: Any) -> tuple[str, dict[str, Any]] | None:
    """``(name, options)`` of a strategy one of the older names stands for, else ``None``."""
    if strategy is None or isinstance(strategy, SingleStart):
        return "zero", {}

    def random(ms: MultiStart) -> dict[str, Any]:
        return {"k": ms.k, "scale": ms.scale, "decay": ms.decay}

    if isinstance(strategy, MultiStart) and strategy.zero:
        return "best_of_k", start_options_of("best_of_k", random(strategy))
    if isinstance(strategy, NeighbourContinuation):
        if strategy.root is None:
            return "continuation", start_options_of("continuation", {"root": "zero"})
        if isinstance(strategy.root, MultiStart) and strategy.root.zero:
            return "continuation", start_options_of("continuation", {"root": "best_of_k", **random(strategy.root)})
    return None


def resolve_start(start_strategy: Any = "zero", start_options: Mapping[str, Any] | None = None, search: Any = None):
    """The start of a dataset from either spelling: ``(strategy, older)``, the strategy object (``None``:
    one ``te.solve`` from zero) and, for the older spelling, ``(name, options)`` (else ``None``).

    A strategy object passed as ``start_strategy`` counts as ``search``.

    Raises:
        ValueError: both spellings, something that is not a strategy, or what :func:`start_options_of` rejects.
    """
    if not isinstance(start_strategy, str):
        search, start_strategy = start_strategy, "zero"
    if search is not None:
        if start_strategy != "zero" or start_options:
            raise ValueError(
                "search: expected a strategy object (search=...) or the older start_strategy=/start_options=, "
                f"not both (got search={search!r}, start_strategy={start_strategy!r})"
            )
        if not (callable(getattr(search, "search", None)) and callable(getattr(search, "describe", None))):
            raise ValueError(f"search: expected a torch_effort.search strategy (search(), describe()), got {search!r}")
        return (None if isinstance(search, SingleStart) else search), None
    options = start_options_of(start_strategy, start_options)
    return strategy_from_name(start_strategy, options), (start_strategy, options)


def _without_seeds(record: Any) -> Any:
    if isinstance(record, Mapping):
        return {k: _without_seeds(v) for k, v in record.items() if k != "seed"}
    if isinstance(record, list):
        return [_without_seeds(v) for v in record]
    return record


def _warm_start_record(warm_start: Any) -> dict[str, Any]:
    describe = getattr(warm_start, "describe", None)
    record = describe() if callable(describe) else None
    if not isinstance(record, Mapping) or not isinstance(record.get("kind"), str):
        raise ValueError(
            "warm_start: expected a warm start with describe() -> {'kind': ..., ...} (the manifest records it, so "
            f"that a re-run can tell it is the same one), got {type(warm_start).__name__}"
        )
    if record["kind"] in _RESERVED:
        raise ValueError(f"warm_start.describe()['kind']: {record['kind']!r} is a config key; expected another name")
    return dict(record)


def start_record(
    start_strategy: Any = "zero",
    start_options: Mapping[str, Any] | None = None,
    *,
    search: Any = None,
    warm_start: Any = None,
) -> dict[str, Any]:
    """The manifest's record of a start (module docstring): ``{"start_strategy": name, ...}``.

    Raises:
        ValueError: as :func:`resolve_start`; a warm start without ``describe()``.
    """
    strategy, older = resolve_start(start_strategy, start_options, search)
    older = older or _older_name(strategy)
    if older is not None:
        name, options = older
        record: dict[str, Any] = {"start_strategy": name, **({"start_options": options} if name != "zero" else {})}
    else:
        record = {"start_strategy": "search", "search": _without_seeds(strategy.describe())}
    if warm_start is not None:
        described = _warm_start_record(warm_start)
        kind = described["kind"]
        if record["start_strategy"] == "zero":
            record = {"start_strategy": kind, kind: {k: v for k, v in described.items() if k != "kind"}}
        else:
            record["warm_start"] = described
    return record


def solve_shard(
    transcription: Transcription,
    problems: ProblemBatch,
    solver: Solver,
    strategy: Any = "zero",
    options: Mapping[str, Any] | None = None,
    seed: int = 0,
    *,
    first_sample: int = 0,
    interrupt: Any = None,
    callback: Any = None,
    warm_start: Any = None,
) -> tuple[Solution, list[str], torch.Tensor]:
    """Solve one shard's problems with a start strategy (a strategy object, or an older name with its
    ``options``; module docstring).

    * ``None``, ``"zero"`` or :class:`~torch_effort.SingleStart`: one ``te.solve`` (with ``warm_start``).
    * any other strategy: ``reseeded(strategy, seed).search(...)``; a warm start's proposals are its
      ``starts`` (zero for the elements it does not start).

    Args:
        transcription, problems, solver: what to solve.
        strategy, options: the start strategy (object, or name and options).
        seed: of the random starts (a dataset passes ``shard_seed(seed, shard)``).
        first_sample: the ``sample`` index of the first problem (for ``start_from``).
        interrupt: passed to the solves.
        callback: the solve's per-iteration callback (one ``te.solve`` only: a strategy runs several
            solves, and a progress display moves once per shard for them).
        warm_start: a :class:`~torch_effort.warm_start.WarmStarter` (as ``te.solve`` takes).

    Returns:
        ``(solution, start, start_from)``: the ``B`` rows in the problems' order; per problem a label
        of the start that produced it (``zero``, ``random:<j>`` (``j = 1..k``), ``warm``,
        ``neighbour``, ``zero-fallback``, the warm start's kind, or another strategy's kind:
        :func:`torch_effort.search.start_labels`); ``(B,)`` int64 the sample whose solution was its
        warm start (``-1``: none).
    """
    search, _ = resolve_start(strategy, options)
    B = problems.batch_size
    none = torch.full((B,), -1, dtype=torch.long)
    if search is None:
        sol = solve(
            transcription,
            problems,
            solver=solver,
            throw=False,
            interrupt=interrupt,
            callback=callback,
            warm_start=warm_start,
        )
        if warm_start is None:
            return sol, ["zero"] * B, none
        kind = _warm_start_record(warm_start)["kind"]
        return sol, [kind if used else "zero" for used in sol.warm_started.tolist()], none
    starts = None
    if warm_start is not None:
        starts, _, _, _ = resolve_warm_start(warm_start, transcription, problems)
    found = reseeded(search, seed).search(
        transcription, problems, starts, solver=solver, throw=False, interrupt=interrupt
    )
    labels = start_labels(search, found, 0 if starts is None else 1)
    start_from = none
    if isinstance(search, (NeighbourContinuation, NeighbourExchange)):
        parents = torch.tensor([p.path["parent"] for p in found.report.problems], dtype=torch.long)
        start_from = torch.where(parents >= 0, parents + first_sample, none)
    return found.solution, labels, start_from
