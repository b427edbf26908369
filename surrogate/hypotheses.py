"""Several hypotheses per problem: their training loss, and the warm start that solves them all.

A many-minima family (the lazy monkey from any posture to any other, the 3-link gymnast) is not a
function a single network can fit: where the lowest minimum jumps from one branch to another, one
regression averages the branches and predicts neither. A surrogate with ``K`` hypotheses
(``spec["hypotheses"]``, :class:`surrogate.network.SurrogateNetwork`) predicts ``K`` coefficient
vectors and, by a value head, the effort of each.

Training (:func:`hypothesis_loss`, used by :func:`surrogate.train.train` when ``hypotheses > 1`` or
``predicts_effort``): per row the hypothesis nearest the label (in the normalised output space) is the
*winner*; the coefficient loss is the winner's squared error plus a small share (``relaxation``) of
every hypothesis's (relaxed winner-takes-all, so that no hypothesis is left untrained), plus a hinge
that keeps the hypotheses at least ``diversity_margin`` apart (mean squared distance), so they do not
collapse onto one branch. The value head learns the label's ``log F`` for the winner and, for the
others, at least that plus ``value_margin`` (a losing hypothesis stands for a minimum no lower than
the label, the lowest known): the lowest predicted effort so points at the winner.

Solving (:class:`HypothesisStart`, a :mod:`torch_effort.search` strategy, and :func:`solve_hypotheses`):
the zero start of every problem is solved as a batch of its own, ``te.solve(transcription, problems)``
itself (zero coefficients, zero multipliers, the same ``B`` rows in the same order), then the ``K``
hypotheses (and any extra starts) of every problem in one more batched ``te.solve`` (least-squares
multipliers); per problem the converged element of lowest effort is kept (elements within
``tie_tolerance``, 1e-9 relative, of it are the same minimum: the one of fewest iterations is kept).
So a warm-started result is never worse than a cold zero start: where the cold solve converges, the
result converges with an effort at most the cold one times ``1 + 1e-9``; where it does not, the result
is a hypothesis that converged, or the cold solve's failed element (``throw=False``). The zero
elements *are* the cold solve, bit for bit: a batched solve's rounding depends on the batch it is in
(the matrix products' kernels change with the number of rows), and on a problem whose paths part at
rounding level (the monkey's held-out problem 0: 126 iterations alone, 156 in a batch of two copies)
a zero start solved inside a larger batch is a different solve.
A problem outside the surrogate's training ranges (or whose prediction is not finite) has only its
zero start solved, and its note says why.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Any

import torch

import torch_effort as te
from surrogate.network import mirror_signs
from torch_effort.search import Minimum, MinimumTolerance, ProblemSearch, SearchReport, SearchResult
from torch_effort.warm_start import WarmStart

__all__ = [
    "hypothesis_loss",
    "mirror_signs_for",
    "solve_hypotheses",
    "HypothesisSolve",
    "HypothesisStart",
    "hypothesis_search",
]


def hypothesis_loss(z: torch.Tensor, y: torch.Tensor, value: torch.Tensor, target: torch.Tensor, options: Any):
    """The multi-hypothesis training loss (module docstring).

    Args:
        z: ``(R, K, n)`` the hypotheses in the normalised output space.
        y: ``(R, n)`` the labels, normalised the same way.
        value: ``(R, K)`` the value head's outputs (normalised ``log F``).
        target: ``(R,)`` the labels' normalised ``log F``.
        options: :class:`surrogate.train.TrainOptions` (``relaxation``, ``diversity_weight``,
            ``diversity_margin``, ``value_weight``, ``value_margin``).

    Returns:
        ``(total, fit, winner)``: the loss, the winner's mean squared error (the figure early
        stopping compares with a single-hypothesis run) and ``(R,)`` the winners' indices.
    """
    R, K, _ = z.shape
    error = (z - y[:, None, :]).square().mean(dim=2)  # (R, K)
    best, winner = error.min(dim=1)
    fit = best.mean()
    total = (1 - options.relaxation) * fit + options.relaxation * error.mean()
    if K > 1 and options.diversity_weight > 0:
        gap = (z[:, :, None, :] - z[:, None, :, :]).square().mean(dim=3)  # (R, K, K)
        pairs = torch.triu(torch.ones(K, K, dtype=torch.bool, device=z.device), diagonal=1)
        total = total + options.diversity_weight * torch.relu(options.diversity_margin - gap[:, pairs]).mean()
    if options.value_weight > 0:
        won = torch.nn.functional.one_hot(winner, K).to(z.dtype)
        exact = (value - target[:, None]).square()
        above = torch.relu(target[:, None] + options.value_margin - value).square()
        total = total + options.value_weight * (won * exact + (1 - won) * above).sum(dim=1).mean()
    return total, fit, winner


@dataclasses.dataclass
class HypothesisSolve:
    """What :func:`solve_hypotheses` found.

    Attributes:
        solution: ``B`` rows, the kept element of every problem (``warm_started`` true where a
            hypothesis was kept, ``warm_start_notes`` why a problem used only its zero start).
        chosen: ``(B,)`` int64: the kept start, ``-1`` the zero start, ``k < K`` hypothesis ``k``,
            ``K + e`` extra start ``e``.
        elements: the whole batch: per problem its zero start, then (where used) hypotheses
            ``0 .. K - 1``, then its extra starts (:attr:`owner` says whose each row is).
        predicted: ``(B, K)`` the predicted efforts (``None`` without a value head).
        used: ``(B,)`` bool, the problems whose hypotheses were solved.
        owner: ``(rows,)`` int64, the problem of every row of :attr:`elements` (a used problem has
            ``K + E + 1`` rows, its zero start first; another its zero start and extra starts).
        n_hypotheses: ``K``, the hypotheses solved per used problem.
    """

    solution: te.Solution
    chosen: torch.Tensor
    elements: te.Solution
    predicted: torch.Tensor | None
    used: torch.Tensor
    owner: torch.Tensor
    n_hypotheses: int = 0


class _Rows:
    """The warm start of the hypothesis and extra rows: every row starts from its ``initial`` row."""

    def __init__(self, initial: torch.Tensor) -> None:
        self.initial = initial

    def __call__(self, transcription, problems) -> WarmStart:
        rows = self.initial.shape[0]
        used = torch.ones(rows, dtype=torch.bool, device=self.initial.device)
        return WarmStart(self.initial, None, used, [""] * rows)


def mirror_signs_for(spec: dict) -> torch.Tensor:
    """``(F,)`` float64 ``-1`` for the boundary values among a surrogate's inputs (posture and velocity at
    either end), ``+1`` for the rest (duration, parameters): ``raw * mirror_signs_for(spec)`` is the mirror
    image's raw inputs.

    Raises:
        ValueError: a surrogate not trained on mirror images (``spec.training.options.mirror``).
    """
    options = dict(dict(spec.get("training") or {}).get("options") or {})
    if options.get("mirror") is not True:
        raise ValueError(
            "mirror: the surrogate was not trained on mirror images (spec.training.options.mirror is "
            f"{options.get('mirror')!r}, expected true), so its model is not known to be symmetric"
        )
    return mirror_signs(spec["input_names"])


def _check_max_iterations(max_iterations: Any) -> None:
    if max_iterations is not None and (
        isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1
    ):
        raise ValueError(f"max_iterations: expected None or an integer >= 1, got {max_iterations!r}")


def _flip_names(flip: Any) -> tuple[str, ...]:
    """``flip`` (see :func:`solve_hypotheses`) as a tuple of distinct names, or ``ValueError``."""
    if isinstance(flip, str) or not isinstance(flip, (list, tuple)):
        raise ValueError(f"flip: expected a list of coordinate names (e.g. ['alpha']), got {flip!r}")
    if len(set(flip)) != len(flip):
        raise ValueError(f"flip: expected distinct coordinate names, got {list(flip)!r}")
    return tuple(flip)


def _flip_slices(transcription: te.Transcription, flip: Any) -> list[slice]:
    """The coefficient slices of the coordinates named by ``flip`` (see :func:`solve_hypotheses`)."""
    out = []
    for name in _flip_names(flip):
        try:
            out.append(transcription.layout.block(name).slice)
        except ValueError as error:
            raise ValueError(f"flip: {error}") from None
    return out


def solve_hypotheses(
    transcription: te.Transcription,
    problems: te.ProblemBatch,
    surrogate: Any,
    *,
    hypotheses: int | None = None,
    solver: te.Solver | None = None,
    throw: bool = True,
    interrupt: Any = None,
    callback: Any = None,
    tie_tolerance: float = 1e-9,
    extra_starts: torch.Tensor | None = None,
    mirror: bool = False,
    flip: Sequence[str] = (),
    max_iterations: int | None = None,
) -> HypothesisSolve:
    """Solve every problem from its zero start (one batch: the cold solve itself) and from its
    surrogate hypotheses (a second batch); keep the lowest converged effort (module docstring: never
    worse than a cold zero start).

    Args:
        transcription: the problems' transcription (checked against the surrogate's spec).
        problems: ``B`` problems.
        surrogate: a :class:`surrogate.warm_start.SurrogateWarmStart` (``TorchWarmStart`` or
            ``OnnxWarmStart``) of a network with any ``K``.
        hypotheses: solve only the this many of lowest predicted effort (default all ``K``).
        solver, throw, interrupt, callback: as :func:`torch_effort.solve` (``throw`` applies to the
            kept rows: it raises when a problem has no converged element at all).
        tie_tolerance: converged elements whose efforts are within this (relative) of the lowest are
            the same minimum; the one of fewest iterations is kept (the zero start first among
            equals), so the kept effort is at most the lowest times ``1 + tie_tolerance``.
        extra_starts: ``(B, E, n)`` more starts per problem, solved in the hypotheses' batch after
            them (also where the surrogate is not used), e.g. the nearest labels of a dataset
            (:class:`torch_effort.datasets.NearestLabels`); a row that is not finite is refused.
        mirror: also the hypotheses of every problem's mirror image (every boundary value negated), with
            their coefficients negated: ``2K`` hypotheses, the mirror image's after the problem's own
            (``hypotheses`` then chooses among all ``2K``). Only for a surrogate trained on mirror
            images (``spec.training.options.mirror``, whose training checked that the model maps each
            solution to the mirrored problem's by negating its coefficients, :meth:`SurrogateData.mirrored`);
            a problem whose mirror image is outside the training ranges uses only its zero start.
        flip: coordinate names: also every hypothesis (after ``mirror`` and ``hypotheses``) with these
            coordinates' coefficients negated, after the others (``2K`` hypotheses, the flipped ones
            without a predicted effort: ``NaN`` in :attr:`HypothesisSolve.predicted`). A coordinate's
            coefficients are its motion's departure from its boundary interpolation (zero at both
            ends), so negating them bends that coordinate the other way round between the same ends:
            on the lazy monkey, ``flip=["alpha"]`` swings the hip to the other side, the branch its
            misses were on (docs/families.md, ninth session).
        max_iterations: the iteration limit of the hypotheses' (and extra starts') solves, at most the
            solver's; the zero starts keep the solver's own (they are the cold solve, so the guarantee
            holds). A hypothesis stopped there is ``MAX_ITERATIONS`` and not kept: a bounded cost per
            hypothesis. On the monkey about 5% of the hypotheses take more than 40 iterations; a limit
            of 60 gave no measurable gain in wall time there and changed the kept solve of a few
            problems (docs/families.md, tenth session).

    Returns:
        :class:`HypothesisSolve`.

    Raises:
        ValueError: a transcription the surrogate was not trained for, ``hypotheses`` outside
            ``1 .. K`` (``1 .. 2K`` with ``mirror``), ``extra_starts`` of another shape or not finite,
            ``mirror`` with a surrogate not trained on mirror images, ``flip`` not a list of distinct
            coordinate names of the transcription, ``max_iterations`` not a positive integer;
            ``torch_effort.SolveError``
            as above with ``throw=True``.
    """
    from surrogate.warm_start import check_compatible

    check_compatible(surrogate.spec, transcription)
    if not isinstance(mirror, bool):
        raise ValueError(f"mirror: expected true or false, got {mirror!r}")
    flipped = _flip_slices(transcription, flip)
    _check_max_iterations(max_iterations)
    B, n = problems.batch_size, transcription.n_variables
    raw = surrogate.raw_inputs(problems)
    used, reasons = surrogate.usable(problems, raw)
    coefficients, predicted = surrogate.predict_hypotheses(raw.to(torch.float32))
    if mirror:
        image = raw * mirror_signs_for(surrogate.spec)
        image_used, image_reasons = surrogate.usable(problems, image)
        for i in (used & ~image_used).nonzero().squeeze(1).tolist():
            reasons[i] = f"its mirror image: {image_reasons[i]}"
        used = used & image_used
        mirrored, predicted_mirrored = surrogate.predict_hypotheses(image.to(torch.float32))
        coefficients = torch.cat([coefficients, -mirrored], dim=1)
        if predicted is not None:
            predicted = torch.cat([predicted, predicted_mirrored], dim=1)
    K = coefficients.shape[1]
    if hypotheses is not None:
        if isinstance(hypotheses, bool) or not isinstance(hypotheses, int) or not 1 <= hypotheses <= K:
            raise ValueError(f"hypotheses: expected an integer in [1, {K}], got {hypotheses!r}")
        if hypotheses < K:
            if predicted is None:
                raise ValueError(f"hypotheses: choosing {hypotheses} of {K} needs predicted efforts (a value head)")
            order = predicted.argsort(dim=1)[:, :hypotheses]
            coefficients = coefficients.gather(1, order[:, :, None].expand(-1, -1, n))
            predicted = predicted.gather(1, order)
            K = hypotheses
    if flipped:
        other = coefficients.clone()
        for part in flipped:
            other[:, :, part] = -other[:, :, part]
        coefficients = torch.cat([coefficients, other], dim=1)
        if predicted is not None:
            predicted = torch.cat([predicted, torch.full_like(predicted, math.nan)], dim=1)
        K = coefficients.shape[1]
    coefficients = coefficients.to(transcription.dtype)
    finite = torch.isfinite(coefficients).flatten(1).all(dim=1)
    for i in (used & ~finite).nonzero().squeeze(1).tolist():
        reasons[i] = "the surrogate's prediction is not finite"
    used = used & finite
    device = transcription.device
    E = 0
    if extra_starts is not None:
        extra_starts = torch.as_tensor(extra_starts).to("cpu", coefficients.dtype)
        if extra_starts.ndim != 3 or extra_starts.shape[0] != B or extra_starts.shape[2] != n:
            raise ValueError(f"extra_starts: expected ({B}, E, {n}), got {tuple(extra_starts.shape)}")
        if not bool(torch.isfinite(extra_starts).all()):
            raise ValueError("extra_starts: expected finite coefficients, got NaN or inf")
        E = extra_starts.shape[1]
    # the flat layout: per problem its zero start (cold), its K hypotheses (only where used), then its
    # E extra starts; the zero starts are solved as a batch of their own, the very call a cold solve
    # of these problems is (so its rounding is that solve's, not that of a batch with other starts)
    hyps = torch.where(used[:, None, None], coefficients, torch.zeros((), dtype=coefficients.dtype))
    parts = [torch.zeros(B, 1, n, dtype=coefficients.dtype), hyps]
    if E:
        parts.append(extra_starts)
    initial = torch.cat(parts, dim=1)
    J = K + E + 1  # rows per problem
    j = torch.arange(J)
    row_used = ((used[:, None] & (j[None, :] >= 1) & (j[None, :] <= K)) | (j[None, :] > K)).reshape(-1)
    wanted = row_used | (j == 0).repeat(B)  # zero rows, used problems' hypotheses, the extra starts
    rows = wanted.nonzero().squeeze(1)
    is_zero = rows % J == 0
    options = dict(solver=solver, throw=False, interrupt=interrupt, callback=callback)
    cold = te.solve(transcription, problems, **options)
    pieces, order = [cold], [is_zero.nonzero().squeeze(1)]
    started = rows[~is_zero]
    if started.numel():
        warm = _Rows(initial.reshape(-1, n)[started].to(device))
        flat = problems.take(torch.div(started, J, rounding_mode="floor").to(device))
        if max_iterations is not None:  # the hypotheses' limit; the zero starts' solve above kept the solver's
            base = solver if solver is not None else te.Solver.for_dtype(transcription.dtype)
            limit = min(base.max_iterations, max_iterations)
            options = {**options, "solver": dataclasses.replace(base, max_iterations=limit)}
        pieces.append(te.solve(transcription, flat, warm_start=warm, **options))
        order.append((~is_zero).nonzero().squeeze(1))
    solved = te.Solution.cat(pieces, order)
    owner = torch.div(rows, J, rounding_mode="floor")
    slot = rows % J - 1  # -1: the zero start; 0 .. K - 1 the hypotheses; K .. K + E - 1 the extra starts
    effort = torch.where(solved.converged.cpu(), solved.effort.detach().cpu().to(torch.float64), math.inf)
    # per problem the lowest converged effort; efforts within tie_tolerance of it are one minimum,
    # of which the element with the fewest iterations is kept (the zero start first among equals);
    # a problem without a converged element keeps its zero start (the cold solve's failure)
    row = torch.arange(rows.numel())
    lowest = torch.full((B,), math.inf, dtype=torch.float64).scatter_reduce(0, owner, effort, "amin")
    same = torch.isfinite(effort) & (effort <= lowest[owner] * (1 + tie_tolerance))
    cost = torch.where(same, solved.iterations.cpu().to(torch.float64), math.inf)
    fewest = torch.full((B,), math.inf, dtype=torch.float64).scatter_reduce(0, owner, cost, "amin")
    candidate = same & (cost == fewest[owner])
    big = torch.full((B,), rows.numel(), dtype=torch.long)
    first = big.scatter_reduce(0, owner, row, "amin")  # every problem's zero start
    keep = big.scatter_reduce(0, owner, torch.where(candidate, row, rows.numel()), "amin")
    keep = torch.where(torch.isfinite(lowest), keep, first)
    kept = solved[keep.to(solved.status.device)]
    chosen = slot[keep]
    notes = [reasons[b] if not bool(used[b]) else "" for b in range(B)]
    kept = dataclasses.replace(kept, warm_started=(chosen >= 0).to(kept.status.device), warm_start_notes=notes)
    if throw and not bool(kept.converged.all()):
        failed = (~kept.converged).nonzero().squeeze(1).tolist()
        raise te.SolveError(
            f"{len(failed)} of {B} problems have no converged element among their zero start and hypotheses: "
            f"{failed[:10]} (pass throw=False to read their statuses)",
            kept,
        )
    return HypothesisSolve(kept, chosen, solved, predicted, used, owner, K)


@dataclasses.dataclass(frozen=True)
class HypothesisStart:
    """A :mod:`torch_effort.search` strategy: the zero start of every problem (the cold solve itself)
    and the surrogate's hypotheses (one more batch), the lowest converged kept
    (:func:`solve_hypotheses`). Usable wherever a strategy is (``strategy.search(tr, problems)``,
    ``te.datasets.generate(search=...)``).

    Attributes:
        surrogate: a :class:`surrogate.warm_start.SurrogateWarmStart`.
        hypotheses: solve only the this many of lowest predicted effort (default all).
        tie_tolerance: see :func:`solve_hypotheses`.
        tolerance: how minima are told apart in the report.
        labels: ``None``, or starts lent by solved problems: an object whose ``starts(transcription,
            problems)`` returns ``(B, E, n)`` coefficients, e.g.
            ``te.datasets.NearestLabels(folder, m=4)`` (the ``m`` nearest converged labels of a
            dataset of the family), solved beside the hypotheses (after the caller's ``starts``) in
            their batch. On the gymnast's 16 held-out problems the 4 nearest labels of its 864
            exchanged problems beside the checked-in K = 4 reach the strong reference lowered by
            those labels on 15 of 16 (12 without), kept median 10 iterations (13 without)
            (docs/families.md, eighth session).
        mirror: also solve the hypotheses of each problem's mirror image, negated (``mirror`` of
            :func:`solve_hypotheses`; a surrogate trained on mirror images only).
        flip: coordinate names: also solve every hypothesis with their coefficients negated (``flip``
            of :func:`solve_hypotheses`).
        max_iterations: the iteration limit of the hypotheses' solves (``max_iterations`` of
            :func:`solve_hypotheses`; the zero starts keep the solver's).
    """

    surrogate: Any
    hypotheses: int | None = None
    tie_tolerance: float = 1e-9
    tolerance: MinimumTolerance = dataclasses.field(default_factory=MinimumTolerance)
    labels: Any = None
    mirror: bool = False
    flip: tuple[str, ...] = ()
    max_iterations: int | None = None

    def __post_init__(self) -> None:
        _check_max_iterations(self.max_iterations)
        if not isinstance(self.mirror, bool):
            raise ValueError(f"mirror: expected true or false, got {self.mirror!r}")
        if self.mirror:
            mirror_signs_for(self.surrogate.spec)
        object.__setattr__(self, "flip", _flip_names(self.flip))
        if self.labels is not None and not callable(getattr(self.labels, "starts", None)):
            raise ValueError(
                "labels: expected None or an object with starts(transcription, problems) (e.g. "
                f"te.datasets.NearestLabels), got {type(self.labels).__name__}"
            )

    def describe(self) -> dict[str, Any]:
        spec = self.surrogate.spec
        out = {
            "kind": "hypotheses",
            "hypotheses": (self.hypotheses or int(spec.get("hypotheses", 1)) * (2 if self.mirror else 1))
            * (2 if self.flip else 1),
            **({"mirror": True} if self.mirror else {}),
            **({"flip": list(self.flip)} if self.flip else {}),
            **({"max_iterations": self.max_iterations} if self.max_iterations is not None else {}),
            # the surrogate's own record (its sha256 tells one network from another), else what its spec says
            "surrogate": (
                self.surrogate.describe()
                if callable(getattr(self.surrogate, "describe", None))
                else {"model": spec["model"]["class"], "input_names": spec["input_names"]}
            ),
        }
        if self.labels is not None:
            describe = getattr(self.labels, "describe", None)
            out["labels"] = describe() if callable(describe) else {"kind": type(self.labels).__name__}
        return out

    def search(
        self, transcription, problems, starts=None, *, solver=None, throw=True, interrupt=None, callback=None
    ) -> SearchResult:
        """See :class:`torch_effort.search.Strategy`; ``starts`` (``(B, n)`` or ``(B, E, n)``, e.g.
        :meth:`torch_effort.datasets.NearestLabels.starts`) and then :attr:`labels`' starts are solved
        after the hypotheses, in their batch (``extra_starts`` of :func:`solve_hypotheses`)."""
        clock = time.perf_counter()
        if starts is not None:
            starts = torch.as_tensor(starts)
            starts = starts[:, None, :] if starts.ndim == 2 else starts
        if self.labels is not None:
            lent = torch.as_tensor(self.labels.starts(transcription, problems)).cpu()
            starts = lent if starts is None else torch.cat([starts.cpu().to(lent.dtype), lent], dim=1)
        found = solve_hypotheses(
            transcription,
            problems,
            self.surrogate,
            hypotheses=self.hypotheses,
            tie_tolerance=self.tie_tolerance,
            solver=solver,
            throw=throw,
            interrupt=interrupt,
            callback=callback,
            extra_starts=starts,
            mirror=self.mirror,
            flip=self.flip,
            max_iterations=self.max_iterations,
        )
        return _result(self, found, problems.batch_size, time.perf_counter() - clock)


def hypothesis_search(
    surrogate: str,
    *,
    kind: str = "hypotheses",
    hypotheses: int | None = None,
    flip: Sequence[str] = (),
    max_iterations: int | None = None,
    margin: float = 0.0,
    hop_rounds: int = 1,
    hop_k: int = 4,
    hop_scale: float = 0.3,
    hop_decay: float = 1.0,
    seed: int = 0,
    effort_tolerance: float = 1e-6,
    coefficient_tolerance: float = 1e-3,
    **others: Any,
) -> Any:
    """The ``search=hypotheses`` choice of the Hydra search group (``configs/search/hypotheses.yaml``):
    ``te.BasinHopping(rounds=hop_rounds, k=hop_k, first=HypothesisStart(OnnxWarmStart(surrogate), ...))``,
    or the :class:`HypothesisStart` alone with ``hop_rounds=0``.

    Args:
        surrogate: the surrogate's ``.onnx`` file (its spec is checked against the transcription when
            it first solves; the dataset manifest records the file's sha256, not its path).
        kind: ``"hypotheses"`` (the search group's key).
        hypotheses, flip, max_iterations: as :class:`HypothesisStart`.
        margin: as :class:`surrogate.warm_start.OnnxWarmStart`.
        hop_rounds, hop_k, hop_scale, hop_decay, seed: the :class:`torch_effort.BasinHopping` after it
            (``rounds``, ``k``, ``scale``, ``decay``, ``seed``; generation replaces the seed by the shard's).
        effort_tolerance, coefficient_tolerance: how minima are told apart in the report.

    Raises:
        ValueError: another ``kind``, a negative ``hop_rounds``, an option of another strategy (e.g. the
            ``first``/``second`` a dataset config sets for ``search=labels``), and what the strategies refuse;
        FileNotFoundError: no such file.
    """
    from surrogate.warm_start import OnnxWarmStart

    if others:
        names = sorted(others)
        removal = " ".join(f"~search.{n}" for n in names)
        raise ValueError(
            f"search: unknown options {names} for kind 'hypotheses' (set for another search, e.g. by a dataset "
            f"config for search=labels): remove them ({removal})"
        )
    if kind != "hypotheses":
        raise ValueError(f"search.kind: expected 'hypotheses' for surrogate.hypotheses.hypothesis_search, got {kind!r}")
    if isinstance(hop_rounds, bool) or not isinstance(hop_rounds, int) or hop_rounds < 0:
        raise ValueError(f"search.hop_rounds: expected an integer >= 0 (0: no hopping), got {hop_rounds!r}")
    tolerance = MinimumTolerance(effort=effort_tolerance, coefficients=coefficient_tolerance)
    first = HypothesisStart(
        OnnxWarmStart(surrogate, margin=margin),
        hypotheses=hypotheses,
        tolerance=tolerance,
        flip=tuple(flip),
        max_iterations=max_iterations,
    )
    if hop_rounds == 0:
        return first
    return te.BasinHopping(
        rounds=hop_rounds, k=hop_k, scale=hop_scale, decay=hop_decay, seed=seed, first=first, tolerance=tolerance
    )


def _result(strategy: HypothesisStart, found: HypothesisSolve, B: int, wall: float) -> SearchResult:
    """The :class:`~torch_effort.search.SearchResult` of a hypothesis solve (distinct minima per problem)."""
    flat = found.elements
    K = found.n_hypotheses
    per_problem: list[list[int]] = [[] for _ in range(B)]
    for r, b in enumerate(found.owner.tolist()):
        per_problem[b].append(r)
    rows, minima = [], []
    for b in range(B):
        distinct: list[tuple[torch.Tensor, float, float, int]] = []
        for r in per_problem[b]:
            if not bool(flat.converged[r]):
                continue
            x, e = flat.coefficients[r], float(flat.effort[r])
            for i, (y, f, fc, count) in enumerate(distinct):
                close = abs(e - f) <= strategy.tolerance.effort * max(abs(f), 1e-300)
                near = float((x - y).abs().max()) <= strategy.tolerance.coefficients * max(float(y.abs().max()), 1e-300)
                if close and near:
                    distinct[i] = (y, f, fc, count + 1)
                    break
            else:
                distinct.append((x, e, float(flat.effort_converged[r]), 1))
        distinct.sort(key=lambda m: m[1])
        status = te.Status(int(found.solution.status[b]))
        effort = float(found.solution.effort[b]) if status == te.Status.CONVERGED else None
        rows.append(
            ProblemSearch(
                status.name,
                effort,
                len(per_problem[b]),
                sum(m[3] for m in distinct),
                [Minimum(f, fc, c) for _, f, fc, c in distinct],
                {"reached": True, "start": _label(int(found.chosen[b]), K)},
            )
        )
        like = found.solution.coefficients
        minima.append(torch.stack([m[0] for m in distinct]) if distinct else like.new_zeros(0, like.shape[1]))
    report = SearchReport(strategy.describe(), rows, 1, flat.batch_size, wall, strategy.tolerance)
    found.solution.wall_time = wall
    return SearchResult(found.solution, report, minima)


def _label(chosen: int, K: int) -> str:
    return "zero" if chosen < 0 else f"hypothesis:{chosen}" if chosen < K else f"extra:{chosen - K}"
