"""Solution datasets: many exact solutions, sharded into Parquet files with a JSON manifest.

:func:`generate` solves shard after shard of a :class:`~torch_effort.sampling.ProblemDistribution`
(shard ``i`` is ``distribution.shard(i, shard_size, seed)``, one batched :func:`~torch_effort.solve`)
and writes each into ``shard-<i>.parquet`` of a folder, with ``_manifest.json`` (the dataset card)
beside them. :class:`SolutionDataset` reads a folder back as a ``torch.utils.data.Dataset``; pyarrow,
pandas and ``datasets.load_dataset("parquet", ...)`` read the shards without this package.

Nothing lost, nothing twice: each shard and the manifest are written to a temporary name, fsynced and
renamed (:func:`torch_effort.io.write_atomic`), the manifest after every shard. Re-running the same
call skips the shards the manifest lists whose file has the recorded sha256, and redoes the others
(missing, left by a killed run, truncated or edited: the last two with a warning naming the file).
Parquet is written deterministically (no timestamps, one row group per shard, fixed options), and a
shard's solve depends only on ``(seed, i)``, so after a SIGKILL at any moment and a re-run the shards
are byte for byte those of an uninterrupted run. A folder made with another config is refused.

The file format, the manifest's fields and the resume rules are in ``docs/datasets.md``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import platform
import time
import warnings
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

try:  # manifest updates from concurrent jobs are serialised with flock (not on Windows)
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

from torch_effort.io import jsonable, write_atomic, write_json
from torch_effort.problem import ProblemBatch, column_names
from torch_effort.progress import GenerationProgress, format_duration
from torch_effort.result import Solution, Status
from torch_effort.sampling import ProblemDistribution, shard_seed
from torch_effort.search import MultiStart
from torch_effort.solvers import Solver, solve
from torch_effort.transcription import Transcription

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "START_STRATEGIES",
    "LOCK",
    "START_OPTIONS",
    "start_options_of",
    "solve_shard",
    "neighbour_tree",
    "generate",
    "generate_ray",
    "shard_range",
    "summary_table",
    "dataset_config",
    "shard_name",
    "shard_table",
    "read_manifest",
    "read_table",
    "SolutionDataset",
]

log = logging.getLogger(__name__)

FORMAT = "torch-effort-solutions"
FORMAT_VERSION = 1
MANIFEST = "_manifest.json"  # a leading "_": pyarrow and pandas skip it when reading the folder
START_STRATEGIES = ("zero", "best_of_k", "continuation")
"""Start strategies of :func:`generate` (see :func:`solve_shard`): ``zero`` starts every element from
zero coefficients; ``best_of_k`` solves the zero start and ``k`` seeded random ones per problem in one
batch (:class:`torch_effort.MultiStart`) and keeps the lowest; ``continuation`` orders the shard's
problems along a nearest-neighbour tree through input space and warm-starts each from its solved
neighbour (one batch per tree level)."""
START_OPTIONS = {
    "zero": {},
    "best_of_k": {"k": 8, "scale": 1.0, "decay": 1.0},
    "continuation": {"root": "best_of_k", "k": 8, "scale": 1.0, "decay": 1.0},
}
"""Each start strategy's options and their defaults (``start_options`` of :func:`generate`):
``k``, ``scale``, ``decay``: the random starts of :func:`torch_effort.search.random_starts` (seeded
per shard by :func:`~torch_effort.sampling.shard_seed`); ``root``: how the continuation's first problem
is solved (``best_of_k`` or ``zero``)."""

# Solver fields that do not change what a solve computes (a re-run may use another value).
_NOT_RESULTS_SOLVER = ("threads",)
# Parquet writer options, fixed so that the same table gives the same bytes (no timestamps are written).
_PARQUET = dict(
    compression="zstd",
    compression_level=3,
    use_dictionary=False,
    write_statistics=True,
    version="2.6",
    data_page_version="1.0",
    store_schema=True,
)


def _pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as e:  # pragma: no cover - pyarrow is in the dev extra
        raise ImportError("solution datasets need pyarrow: pip install pyarrow") from e
    return pyarrow


def shard_name(index: int) -> str:
    """The file name of shard ``index``: ``shard-00000.parquet``."""
    return f"shard-{index:05d}.parquet"


def _integer(where: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{where}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


# ---- what a dataset is -----------------------------------------------------------------------------
def dataset_config(
    transcription: Transcription,
    distribution: ProblemDistribution,
    shard_size: int,
    seed: int,
    solver: Solver,
    start_strategy: str = "zero",
    start_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """What makes the shards what they are: the manifest's ``config`` block, which a re-run in the
    same folder must match (``n_shards`` is not part of it: more shards extend a dataset).

    Returns:
        A JSON-ready dict: ``model``, ``layout``, ``transcription``, ``distribution``, ``solver``,
        ``seed``, ``shard_size``, ``start_strategy``, ``format_version``, and ``start_options`` (the
        strategy's options with their defaults) for a strategy other than ``zero``.
    """
    model = transcription.model
    solver_record = jsonable(solver)
    for key in _NOT_RESULTS_SOLVER:
        solver_record.pop(key, None)
    return {
        "format_version": FORMAT_VERSION,
        "model": model.describe(),
        "layout": transcription.layout.describe(),
        "transcription": transcription.record(),
        "distribution": distribution.to_dict(),
        "solver": {"method_class": type(solver.method).__name__, **solver_record},
        "seed": seed,
        "shard_size": shard_size,
        "start_strategy": start_strategy,
        **({"start_options": start_options_of(start_strategy, start_options)} if start_strategy != "zero" else {}),
    }


def start_options_of(strategy: str, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The options of start strategy ``strategy``: :data:`START_OPTIONS` updated by ``options``.

    Raises:
        ValueError: an unknown strategy, an unknown option (naming it) or a value out of range.
    """
    if strategy not in START_STRATEGIES:
        raise ValueError(f"start_strategy: expected one of {list(START_STRATEGIES)}, got {strategy!r}")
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


# ---- start strategies ------------------------------------------------------------------------------
def _input_matrix(problems: ProblemBatch) -> torch.Tensor:
    """``(B, F)`` float64 inputs of each problem: boundary values and velocities, t0, t1, parameters."""
    model = problems.model
    names = column_names(model.coordinates, list(model.parameters), times=("t0", "t1"))
    return problems.columns(names).to("cpu", torch.float64)


def neighbour_tree(inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A nearest-neighbour tree through the rows of ``inputs`` (a minimum spanning tree, Prim's, grown
    from the row nearest the mean), in inputs standardised per column (constant columns dropped).

    Args:
        inputs: ``(B, F)`` one row per problem.

    Returns:
        ``(parent, depth)``, each ``(B,)`` int64: every row's neighbour in the tree towards the root
        (``-1`` for the root) and its distance in edges from the root.
    """
    X = inputs.to(torch.float64)
    B = X.shape[0]
    parent = torch.full((B,), -1, dtype=torch.long)
    depth = torch.zeros(B, dtype=torch.long)
    if B == 0:
        return parent, depth
    spread = X.std(dim=0) if B > 1 else torch.zeros(X.shape[1], dtype=X.dtype)
    keep = spread > 0
    Z = (X[:, keep] - X[:, keep].mean(dim=0)) / spread[keep] if bool(keep.any()) else X.new_zeros(B, 1)
    D = torch.cdist(Z, Z)
    root = int(Z.norm(dim=1).argmin())
    in_tree = torch.zeros(B, dtype=torch.bool)
    in_tree[root] = True
    best, via = D[root].clone(), torch.full((B,), root, dtype=torch.long)
    for _ in range(B - 1):  # Prim's algorithm: B - 1 vector steps of length B (book-keeping, not a solve)
        j = int(torch.where(in_tree, torch.inf, best).argmin())
        in_tree[j] = True
        parent[j], depth[j] = via[j], depth[via[j]] + 1
        closer = D[j] < best
        best, via = torch.where(closer, D[j], best), torch.where(closer, j, via)
    return parent, depth


def solve_shard(
    transcription: Transcription,
    problems: ProblemBatch,
    solver: Solver,
    strategy: str = "zero",
    options: Mapping[str, Any] | None = None,
    seed: int = 0,
    *,
    first_sample: int = 0,
    interrupt: Any = None,
    callback: Any = None,
) -> tuple[Solution, list[str], torch.Tensor]:
    """Solve one shard's problems with a start strategy (:data:`START_STRATEGIES`).

    * ``zero``: one batch from zero coefficients.
    * ``best_of_k``: :class:`torch_effort.MultiStart` with the zero start and ``k`` random ones
      (``scale``, ``decay``, seeded by ``seed``), one batch of ``B (k + 1)``; the lowest converged
      effort per problem.
    * ``continuation``: :func:`neighbour_tree` through the problems' inputs; its root solved with
      ``root`` (``best_of_k`` as above, or ``zero``), then each tree level in one batch, every problem
      warm-started from its parent's coefficients; a problem whose warm start does not converge is
      solved again from zero in one batch per level (and its children start from that).

    Args:
        transcription, problems, solver: what to solve.
        strategy, options: the start strategy and its options (:func:`start_options_of`).
        seed: of the random starts (a dataset passes ``shard_seed(seed, shard)``).
        first_sample: the ``sample`` index of the first problem (for the ``start`` labels).
        interrupt: passed to the solves of ``zero`` and ``continuation``.
        callback: the solve's per-iteration callback (``zero`` only: the other strategies run several
            solves, and a progress display moves once per shard for them).

    Returns:
        ``(solution, start, start_from)``: the ``B`` rows in the problems' order; per problem a label
        of the start that produced it (``zero``, ``random:<j>`` (``j = 1..k``), ``neighbour``,
        ``zero-fallback``); ``(B,)`` int64 the sample whose solution was its warm start (``-1``: none).
    """
    opts = start_options_of(strategy, options)
    B = problems.batch_size
    none = torch.full((B,), -1, dtype=torch.long)
    if strategy == "zero":
        sol = solve(transcription, problems, solver=solver, throw=False, interrupt=interrupt, callback=callback)
        return sol, ["zero"] * B, none
    if strategy == "best_of_k":
        return (*_best_of_k(transcription, problems, solver, opts, seed), none)
    parent, depth = neighbour_tree(_input_matrix(problems))
    labels = [""] * B
    start_from = none.clone()
    x = torch.zeros(B, transcription.n_variables, dtype=transcription.dtype, device=transcription.device)
    pieces: list[tuple[Solution, torch.Tensor]] = []
    for level in range(int(depth.max()) + 1 if B else 0):
        rows = (depth == level).nonzero().squeeze(1)
        dev = rows.to(x.device)
        if level == 0:
            if opts["root"] == "best_of_k":
                sol, root_labels = _best_of_k(transcription, problems.take(dev), solver, opts, seed)
            else:
                sol = solve(transcription, problems.take(dev), solver=solver, throw=False, interrupt=interrupt)
                root_labels = ["zero"] * rows.numel()
            for r, label in zip(rows.tolist(), root_labels):
                labels[r] = label
        else:
            sol = solve(
                transcription,
                problems.take(dev),
                initial=x[parent[rows].to(x.device)],
                solver=solver,
                throw=False,
                interrupt=interrupt,
            )
            for r in rows.tolist():
                labels[r] = "neighbour"
                start_from[r] = first_sample + int(parent[r])
            failed = (~sol.converged).nonzero().squeeze(1).cpu()
            if failed.numel():
                retry = solve(
                    transcription,
                    problems.take(rows[failed].to(x.device)),
                    solver=solver,
                    throw=False,
                    interrupt=interrupt,
                )
                better = retry.converged.cpu()
                if bool(better.any()):
                    keep = torch.ones(rows.numel(), dtype=torch.bool)
                    keep[failed[better]] = False
                    pieces.append((retry[better.nonzero().squeeze(1).to(x.device)], rows[failed[better]]))
                    for r in rows[failed[better]].tolist():
                        labels[r], start_from[r] = "zero-fallback", -1
                    x[rows[failed[better]].to(x.device)] = retry.coefficients[better.to(x.device)]
                    sol, rows = sol[keep.nonzero().squeeze(1).to(x.device)], rows[keep]
        x[rows.to(x.device)] = sol.coefficients
        pieces.append((sol, rows))
    flat = Solution.cat([piece for piece, _ in pieces], order=[rows for _, rows in pieces])
    return flat, labels, start_from


def _best_of_k(transcription, problems, solver, opts, seed) -> tuple[Solution, list[str]]:
    strategy = MultiStart(k=opts["k"], scale=opts["scale"], decay=opts["decay"], seed=seed, zero=True)
    result = strategy.search(transcription, problems, solver=solver, throw=False)
    labels = ["zero" if j == 0 else f"random:{j}" for j in result.origin.tolist()]
    return result.solution, labels


def _first_difference(saved: Any, current: Any, path: str = "") -> str | None:
    """The dotted path of the first field where two records differ, with both values; ``None`` if equal."""
    if isinstance(saved, Mapping) and isinstance(current, Mapping):
        for key in list(saved) + [k for k in current if k not in saved]:
            where = f"{path}.{key}" if path else str(key)
            if key not in saved or key not in current:
                return f"{where} (there {saved.get(key, '<absent>')!r}, here {current.get(key, '<absent>')!r})"
            found = _first_difference(saved[key], current[key], where)
            if found:
                return found
        return None
    if isinstance(saved, list) and isinstance(current, list) and len(saved) == len(current):
        for i, (a, b) in enumerate(zip(saved, current)):
            found = _first_difference(a, b, f"{path}[{i}]")
            if found:
                return found
        return None
    return None if saved == current else f"{path} (there {saved!r}, here {current!r})"


# ---- one shard as a table --------------------------------------------------------------------------
def _input_columns(distribution: ProblemDistribution) -> list[str]:
    """A shard's input columns: every problem column, the parameters only where the distribution varies them."""
    model = distribution.model
    return column_names(model.coordinates, [p for p in model.parameters if p in distribution.parameters])


def shard_table(
    solution: Solution,
    distribution: ProblemDistribution,
    index: int,
    start_strategy: str = "zero",
    start: Sequence[str] | None = None,
    start_from: torch.Tensor | None = None,
):
    """The Parquet table of shard ``index`` solved as ``solution`` (a ``pyarrow.Table``, one row per
    problem, failed ones included with their status). Floats are stored as float64.

    Args:
        solution: the solve of ``distribution.shard(index, B, seed)``.
        distribution: its distribution (for the coordinate and varying-parameter names).
        index: the shard's index (the ``sample`` column is ``index * B + row``).
        start_strategy: recorded in the ``start_strategy`` column.
        start: per row the start that produced it (the ``start`` column; default ``start_strategy``).
        start_from: ``(B,)`` per row the sample its warm start came from, ``-1`` for none (the
            ``start_from`` column; default ``-1``).
    """
    pa = _pyarrow()
    pb, B = solution.problems, solution.batch_size

    def f64(t: torch.Tensor) -> np.ndarray:
        return np.ascontiguousarray(t.detach().to("cpu", torch.float64).numpy())

    def matrix(t: torch.Tensor):
        values = f64(t).reshape(B, -1)
        if values.shape[1] == 0:  # Arrow has no fixed-size list of size 0
            return pa.array([[] for _ in range(B)], type=pa.list_(pa.float64()))
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])

    columns: dict[str, Any] = {
        "sample": pa.array(np.arange(B, dtype=np.int64) + index * B),
        "shard": pa.array(np.full(B, index, dtype=np.int32)),
    }
    names = _input_columns(distribution)
    inputs = f64(pb.columns(names))
    for j, name in enumerate(names):
        columns[name] = pa.array(inputs[:, j])
    columns["coefficients"] = matrix(solution.coefficients)
    columns["multipliers"] = matrix(solution.multipliers)
    codes = solution.status.detach().cpu().tolist()
    columns["status"] = pa.array([Status(int(c)).name for c in codes], type=pa.string())
    columns["status_code"] = pa.array(np.asarray(codes, dtype=np.int8))
    for name, t in (
        ("effort", solution.effort),
        ("effort_converged", solution.effort_converged),
        ("violation", solution.constraint_violation),
        ("stationarity", solution.stationarity),
    ):
        columns[name] = pa.array(f64(t))
    columns["iterations"] = pa.array(solution.iterations.detach().cpu().numpy().astype(np.int64))
    columns["reduced_hessian_min_eigenvalue"] = pa.array(f64(solution.reduced_hessian_min_eigenvalue))
    columns["start_strategy"] = pa.array([start_strategy] * B, type=pa.string())
    columns["start"] = pa.array(list(start) if start is not None else [start_strategy] * B, type=pa.string())
    origin = start_from.cpu().numpy() if start_from is not None else np.full(B, -1)
    columns["start_from"] = pa.array(origin.astype(np.int64))
    return pa.table(columns)


def _parquet_bytes(table) -> bytes:
    pa = _pyarrow()
    sink = pa.BufferOutputStream()
    pa.parquet.write_table(table, sink, row_group_size=max(1, table.num_rows), **_PARQUET)
    return sink.getvalue().to_pybytes()


def _sha256(path: Path) -> str | None:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except FileNotFoundError:
        return None
    return h.hexdigest()


# ---- the manifest ----------------------------------------------------------------------------------
def read_manifest(folder: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a dataset folder.

    Raises:
        FileNotFoundError: no ``_manifest.json`` in ``folder``.
        ValueError: it is not a torch-effort solution dataset's manifest.
    """
    path = Path(folder) / MANIFEST
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a JSON manifest ({e})") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} manifest (format {record.get('format')!r})")
    return record


def _versions() -> dict[str, str]:
    import torch_effort

    pa = _pyarrow()
    return {
        "torch_effort": torch_effort.__version__,
        "torch": torch.__version__,
        "pyarrow": pa.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def _totals(shards: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    counts: Counter = Counter()
    for s in shards:
        counts.update(s["status_counts"])
    return {st.name: counts[st.name] for st in Status if counts[st.name]}


def _manifest(config, n_shards, shards, columns, wall_time, complete) -> dict[str, Any]:
    shards = sorted(shards.values(), key=lambda s: s["index"])
    return {
        "format": FORMAT,
        "complete": complete,
        "config": config,
        "n_shards": n_shards,
        "rows": sum(s["rows"] for s in shards),
        "totals": _totals(shards),
        "columns": columns,
        "shards": shards,
        "wall_time_s": wall_time,
        "versions": _versions(),
    }


def _writer_id() -> str:
    return f"{platform.node() or 'host'}-{os.getpid()}-{os.urandom(4).hex()}"


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test-{_writer_id()}"  # unique: jobs on other hosts may share a pid
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise OSError(e.errno, f"folder {str(folder)!r}: cannot write a dataset there ({e.strerror or e})") from e


# ---- generation ------------------------------------------------------------------------------------
LOCK = "_manifest.lock"
"""The lock file that serialises manifest updates of processes generating into the same folder."""


def shard_range(shards: Any, n_shards: int, part: int = 0, parts: int = 1) -> range:
    """The shards one job generates: ``shards`` (all of ``0 .. n_shards - 1`` by default), split into
    ``parts`` contiguous blocks of which this job does block ``part`` (the first blocks one shard
    larger when they do not divide evenly).

    Args:
        shards: ``None`` (all), ``"start:stop"`` (either side may be empty), ``(start, stop)`` or a
            ``range`` of step 1; ``0 <= start < stop <= n_shards``.
        n_shards: the dataset's shards.
        part: this job's block, ``0 <= part < parts`` (e.g. a Hydra sweep ``part=range(8) parts=8``).
        parts: blocks, ``>= 1``; a block may be empty when ``parts`` exceeds the shards.

    Returns:
        The range of shard indices.

    Raises:
        ValueError: naming ``shards``, ``part`` or ``parts`` and the value given.
    """
    n_shards = _integer("n_shards", n_shards, 1)
    parts = _integer("parts", parts, 1)
    part = _integer("part", part, 0)
    if part >= parts:
        raise ValueError(f"part: expected an integer in [0, parts = {parts}), got {part!r}")
    if shards is None:
        start, stop = 0, n_shards
    else:
        try:
            if isinstance(shards, str):
                low, sep, high = shards.partition(":")
                if not sep:
                    raise ValueError
                start = int(low) if low.strip() else 0
                stop = int(high) if high.strip() else n_shards
            elif isinstance(shards, range) and shards.step == 1:
                start, stop = shards.start, shards.stop
            elif isinstance(shards, Sequence) and len(shards) == 2 and all(_is_index(v) for v in shards):
                start, stop = int(shards[0]), int(shards[1])
            else:
                raise ValueError
        except ValueError:
            raise ValueError(
                f'shards: expected null, "start:stop", [start, stop] or a range of step 1, got {shards!r}'
            ) from None
        if not 0 <= start < stop <= n_shards:
            raise ValueError(f"shards: expected 0 <= start < stop <= n_shards = {n_shards}, got {shards!r}")
    size, extra = divmod(stop - start, parts)
    first = start + part * size + min(part, extra)
    return range(first, first + size + (1 if part < extra else 0))


def _is_index(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer))


@contextlib.contextmanager
def _manifest_lock(folder: Path):
    """Hold an exclusive ``flock`` on ``folder/_manifest.lock`` (released when the process dies, so a
    killed job leaves no stale lock); yields whether the lock is held. Where the file system has no
    ``flock`` (some parallel file systems, or no ``fcntl``: Windows) it warns once and goes on
    unlocked: concurrent jobs may then drop each other's manifest entries, and a re-run redoes the
    unlisted shards (identical bytes)."""
    global _warned_no_lock
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        locked = False
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                locked = True
            except OSError as e:
                reason = e.strerror or str(e)
        else:
            reason = "no fcntl on this platform"
        if not locked and not _warned_no_lock:
            _warned_no_lock = True
            warnings.warn(
                f"{folder / LOCK}: cannot lock it ({reason}); concurrent jobs writing this folder may drop "
                "each other's manifest entries (a re-run restores them)",
                stacklevel=3,
            )
        yield locked
    finally:
        os.close(fd)  # releases the lock


_warned_no_lock = False


@dataclass(frozen=True)
class _Job:
    """What solving a shard needs (picklable: Ray sends it to its workers once)."""

    transcription: Transcription
    distribution: ProblemDistribution
    shard_size: int
    seed: int
    solver: Solver
    start_strategy: str
    start_options: Mapping[str, Any]


def _solve_shard(job: _Job, i: int, interrupt: Any = None, callback: Any = None) -> tuple[bytes, dict] | None:
    """Solve shard ``i``: its Parquet bytes and manifest entry, or ``None`` when ``interrupt`` was set
    during the solve (a shard with ``INTERRUPTED`` elements is not written: a re-run redoes it)."""
    t = time.perf_counter()
    tr = job.transcription
    problems = job.distribution.shard(i, job.shard_size, job.seed, dtype=tr.dtype, device=tr.device)
    solution, starts, start_from = solve_shard(
        tr,
        problems,
        job.solver,
        job.start_strategy,
        job.start_options,
        shard_seed(job.seed, i),
        first_sample=i * job.shard_size,
        interrupt=interrupt,
        callback=callback,
    )
    if interrupt is not None and interrupt.is_set():
        return None
    data = _parquet_bytes(shard_table(solution, job.distribution, i, job.start_strategy, starts, start_from))
    counts = Counter(Status(int(c)).name for c in solution.status.tolist())
    entry = {
        "index": i,
        "file": shard_name(i),
        "rows": solution.batch_size,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        "status_counts": {st.name: counts[st.name] for st in Status if counts[st.name]},
        "solve_wall_time_s": solution.wall_time,
        "wall_time_s": time.perf_counter() - t,
    }
    return data, entry


def _ray_shard(job: _Job, i: int) -> tuple[bytes, dict]:
    """A Ray task: shard ``i`` solved in a worker (the driver writes it)."""
    out = _solve_shard(job, i)
    assert out is not None  # no interrupt in a worker: the driver cancels the task instead
    return out


class _Generation:
    """One process's generation into a folder: checks, the resume scan, shard writes, manifest merges.

    The manifest is read, updated and rewritten under :data:`LOCK`, so jobs that generate disjoint
    shard ranges into the same folder at once (a Hydra multirun, SLURM array jobs) all end up listed.
    Each process adds its own elapsed time to the manifest's ``wall_time_s``.
    """

    def __init__(
        self,
        folder,
        transcription,
        distribution,
        shard_size,
        n_shards,
        seed,
        solver,
        start_strategy,
        start_options,
        shards,
    ):
        self.clock = time.perf_counter()
        shard_size = _integer("shard_size", shard_size, 1)
        self.n_shards = n_shards = _integer("n_shards", n_shards, 1)
        seed = _integer("seed", seed, 0)
        if start_strategy not in START_STRATEGIES:
            raise ValueError(f"start_strategy: expected one of {list(START_STRATEGIES)}, got {start_strategy!r}")
        options = start_options_of(start_strategy, start_options)
        if not isinstance(transcription, Transcription):
            raise ValueError(f"transcription: expected a Transcription, got {type(transcription).__name__}")
        if not isinstance(distribution, ProblemDistribution):
            raise ValueError(f"distribution: expected a ProblemDistribution, got {type(distribution).__name__}")
        model = transcription.model
        if type(distribution.model) is not type(model) or distribution.model.coordinates != model.coordinates:
            raise ValueError(
                f"distribution: drawn for a {type(distribution.model).__name__} "
                f"{list(distribution.model.coordinates)}, but the transcription's model is a "
                f"{type(model).__name__} {list(model.coordinates)}"
            )
        if isinstance(shards, range) and shards.step == 1 and 0 <= shards.start <= shards.stop <= n_shards:
            self.range = shards  # an empty block of shard_range(..., part, parts) included
        else:
            self.range = shard_range(shards, n_shards)
        solver = solver if solver is not None else Solver.for_dtype(transcription.dtype)
        self.job = _Job(transcription, distribution, shard_size, seed, solver, start_strategy, options)
        self.config = dataset_config(transcription, distribution, shard_size, seed, solver, start_strategy, options)
        self.columns = _input_columns(distribution)
        _pyarrow()

        self.folder = folder = Path(folder)
        _check_writable(folder)
        self.contributed = 0.0  # seconds of this process already added to the manifest's wall_time_s
        saved = self._check_saved()  # before any solve: another config is refused here
        damaged = []
        listed = {int(e["index"]): e for e in (saved or {}).get("shards", [])}
        for i in self.range:
            entry = listed.get(i)
            if entry is None:
                continue
            digest = _sha256(folder / entry["file"])
            if digest != entry["sha256"]:
                damaged.append(i)
                why = "is missing" if digest is None else "does not have the sha256 the manifest records"
                warnings.warn(f"{entry['file']} {why} (truncated or edited?); regenerating it", stacklevel=3)
        self.todo = [i for i in self.range if i not in listed or i in damaged]
        for i in self.todo:  # temporaries left by a killed run (only this job's shards: others may be in flight)
            (folder / f".{shard_name(i)}.tmp").unlink(missing_ok=True)
        log.info(
            "%s: %d of the %d shards [%d, %d) of %d, of %d problems, to solve",
            folder,
            len(self.todo),
            len(self.range),
            self.range.start,
            self.range.stop - 1,
            n_shards,
            shard_size,
        )
        self.manifest = self.merge({}, drop=damaged)

    def _check_saved(self) -> dict[str, Any] | None:
        if not (self.folder / MANIFEST).exists():
            return None
        saved = read_manifest(self.folder)
        diff = _first_difference(saved.get("config"), self.config)
        if diff is not None:
            raise ValueError(
                f"folder {str(self.folder)!r} holds a dataset made with another config: {diff}; "
                "use another folder (or delete this one)"
            )
        return saved

    def merge(self, entries: Mapping[int, dict[str, Any]], drop: Sequence[int] = ()) -> dict[str, Any]:
        """Rewrite the manifest, under the lock, as the saved one with ``drop`` removed and ``entries`` added."""
        with _manifest_lock(self.folder) as locked:
            saved = self._check_saved()
            listed = {int(e["index"]): e for e in (saved or {}).get("shards", [])}
            for i in drop:
                listed.pop(i, None)
            listed.update(entries)
            now = time.perf_counter() - self.clock
            wall = float((saved or {}).get("wall_time_s") or 0.0) + now - self.contributed
            self.contributed = now
            complete = all(i in listed for i in range(self.n_shards))
            record = _manifest(self.config, self.n_shards, listed, self.columns, wall, complete)
            if locked:
                write_json(self.folder / MANIFEST, record)
            else:  # unlocked writers must not share write_atomic's temporary name: a private one, renamed
                private = self.folder / f"_manifest.{_writer_id()}.json"
                write_json(private, record)
                os.replace(private, self.folder / MANIFEST)
        self.manifest = record
        return record

    def write(self, data: bytes, entry: dict[str, Any]) -> None:
        """Write a solved shard (atomically), then list it in the manifest.

        Raises:
            OSError: the write failed; the manifest lists the shards written before it.
        """
        name = entry["file"]
        try:
            write_atomic(self.folder / name, data)
        except OSError as e:
            self.merge({})
            why = f"{self.folder / name}: could not be written ({e.strerror or e}); the shards before it are intact"
            raise OSError(e.errno, why) from e
        self.merge({int(entry["index"]): entry})
        counts = entry["status_counts"]
        log.debug("%s: %d/%d converged, %.2f s", name, counts.get("CONVERGED", 0), entry["rows"], entry["wall_time_s"])


def _reporter(progress: str | GenerationProgress) -> GenerationProgress:
    if isinstance(progress, GenerationProgress):
        return progress
    return GenerationProgress(progress, logger=log)


def generate(
    folder: str | os.PathLike,
    transcription: Transcription,
    distribution: ProblemDistribution,
    shard_size: int,
    n_shards: int,
    seed: int,
    solver: Solver | None = None,
    *,
    start_strategy: str = "zero",
    start_options: Mapping[str, Any] | None = None,
    shards: Any = None,
    progress: str | GenerationProgress = "none",
    interrupt: Any = None,
) -> dict[str, Any]:
    """Solve ``n_shards`` shards of ``distribution`` into Parquet files in ``folder``, resumably.

    Shard ``i`` is ``distribution.shard(i, shard_size, seed)`` solved as one batch with
    ``solve(transcription, problems, solver=solver, throw=False)``; every problem is kept, failed ones
    with their status. After each shard ``_manifest.json`` is rewritten (atomically, under a lock, so
    that several processes may generate disjoint ``shards`` into one folder at once).

    Args:
        folder: the dataset's folder (created if absent).
        transcription: the transcription to solve with; its model's class and coordinates must be the
            distribution's.
        distribution: the problems.
        shard_size: problems per shard, ``>= 1``.
        n_shards: shards the dataset has, ``>= 1`` (a re-run with more extends it).
        seed: the dataset's seed, ``>= 0``; shard ``i`` depends only on ``(seed, i)``.
        solver: default :meth:`Solver.for_dtype` of the transcription's dtype.
        start_strategy: how each element starts (:data:`START_STRATEGIES`, :func:`solve_shard`):
            ``"zero"``, ``"best_of_k"`` or ``"continuation"``; random starts are seeded by
            ``shard_seed(seed, i)``, so a shard still depends only on ``(seed, i)``.
        start_options: the strategy's options (:data:`START_OPTIONS`; recorded in the manifest).
        shards: the shards this call generates (the others may be another job's): ``None`` (all),
            ``"start:stop"``, ``(start, stop)`` or a ``range`` (:func:`shard_range`). Only these are
            checked against their sha256 and (re)solved.
        progress: ``"none"``, ``"log"`` (a line per shard, at most one every 10 s, with the converged
            fraction and an ETA), ``"bar"`` (tqdm on stderr) or ``"auto"`` (a bar on a terminal, else
            log lines), or a :class:`torch_effort.progress.GenerationProgress` (whose counts then
            tell what this call solved).
        interrupt: an object with ``is_set()`` (e.g. a ``threading.Event`` set by a signal handler):
            once set, the shard being solved is dropped (not written) and generation stops, with the
            manifest's ``complete`` false.

    Returns:
        The manifest written (see ``docs/datasets.md``); ``complete`` is true when every shard
        ``0 .. n_shards - 1`` is listed, whichever job wrote it.

    Raises:
        ValueError: ``shard_size``, ``n_shards``, ``seed``, ``shards`` or ``progress`` out of range, an
            unknown start strategy, a distribution for another model, or a folder whose manifest was
            made with another config (naming the first differing field); all before any solve.
        OSError: the folder cannot be written (before any solve), or a write failed (disk full): the
            shards written before are intact and listed in the manifest.

    Warns:
        UserWarning: a shard of ``shards`` listed in the manifest whose file is missing or whose
            sha256 differs (truncated, edited), naming it; it is regenerated.
    """
    report = _reporter(progress)  # checks the mode before any solve
    run = _Generation(
        folder, transcription, distribution, shard_size, n_shards, seed, solver, start_strategy, start_options, shards
    )
    with report.start(len(run.todo), run.job.shard_size):
        for i in run.todo:
            if interrupt is not None and interrupt.is_set():
                break
            out = _solve_shard(run.job, i, interrupt=interrupt, callback=report.solve_callback())
            if out is None:
                break
            run.write(*out)
            report.shard_done(out[1])
    return run.merge({})


def generate_ray(
    folder: str | os.PathLike,
    transcription: Transcription,
    distribution: ProblemDistribution,
    shard_size: int,
    n_shards: int,
    seed: int,
    solver: Solver | None = None,
    *,
    start_strategy: str = "zero",
    start_options: Mapping[str, Any] | None = None,
    shards: Any = None,
    progress: str | GenerationProgress = "none",
    interrupt: Any = None,
    address: str | None = None,
    num_cpus: float = 1,
    max_in_flight: int | None = None,
) -> dict[str, Any]:
    """:func:`generate` with one Ray task per shard: the shards are solved by Ray's workers (on this
    machine or a cluster) and written, in the order they finish, by this process (the driver), so
    the folder needs to be reachable from the driver only. The shards are those of :func:`generate`,
    byte for byte, and the manifest lists the same entries.

    Args:
        folder, transcription, distribution, shard_size, n_shards, seed, solver, start_strategy,
            start_options, shards, progress: as :func:`generate` (the bar moves once per shard).
        interrupt: once set, the tasks not finished are cancelled and the shards written so far kept.
        address: the cluster to join when Ray is not initialised yet (``ray.init(address=...)``:
            ``None`` starts a local instance unless ``RAY_ADDRESS`` is set, ``"auto"`` joins the one
            running on this machine); this call shuts down only an instance it started. Workers must
            be able to import ``torch_effort`` (installed there, or a ``runtime_env``).
        num_cpus: CPUs Ray reserves per task (a solve uses the solver's ``threads``, default 1).
        max_in_flight: tasks submitted at once (default: every shard to do; Ray queues them).

    Returns:
        The manifest written.

    Raises:
        ImportError: Ray is not installed (``pip install "torch-effort[cluster]"``).
        ValueError: as :func:`generate`; ``num_cpus`` or ``max_in_flight`` not positive; all before
            Ray starts.
        OSError: as :func:`generate`.
        ray.exceptions.RayTaskError: a task failed (the shards written before are listed).
    """
    try:
        import ray
    except ImportError as e:
        raise ImportError('generate_ray needs Ray: pip install "torch-effort[cluster]" (or ray)') from e
    if not (isinstance(num_cpus, (int, float)) and not isinstance(num_cpus, bool) and num_cpus > 0):
        raise ValueError(f"num_cpus: expected a number > 0, got {num_cpus!r}")
    if max_in_flight is not None:
        max_in_flight = _integer("max_in_flight", max_in_flight, 1)
    report = _reporter(progress)  # checks the mode before any solve
    run = _Generation(
        folder, transcription, distribution, shard_size, n_shards, seed, solver, start_strategy, start_options, shards
    )
    if not run.todo:
        return run.merge({})
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    try:
        job = ray.put(run.job)
        task = ray.remote(num_cpus=num_cpus, max_retries=1)(_ray_shard)
        queue, pending = list(run.todo), {}
        limit = max_in_flight or len(queue)
        with report.start(len(run.todo), run.job.shard_size):
            while queue or pending:
                if interrupt is not None and interrupt.is_set():
                    for ref in pending:
                        ray.cancel(ref)
                    break
                while queue and len(pending) < limit:
                    i = queue.pop(0)
                    pending[task.remote(job, i)] = i
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in ready:
                    pending.pop(ref)
                    data, entry = ray.get(ref)
                    run.write(data, entry)
                    report.shard_done(entry)
    finally:
        if started:
            ray.shutdown()
    return run.merge({})


def summary_table(manifest: Mapping[str, Any], run: Any = None) -> str:
    """The closing table of a generation: this run's and the dataset's shards, problems, converged
    (count and share), problems/s and disk size.

    Args:
        manifest: the manifest :func:`generate` returned.
        run: this run's :class:`~torch_effort.progress.GenerationProgress` (its ``shards``,
            ``problems``, ``converged`` and ``elapsed_s``), or ``None`` for the dataset's row only.

    Returns:
        The table, one line per row, with a header.
    """
    rows = []
    if run is not None:
        rate = run.problems / run.elapsed_s if run.elapsed_s > 0 and run.problems else float("nan")
        rows.append(("this run", str(run.shards), run.problems, run.converged, rate, run.elapsed_s, None))
    listed = manifest["shards"]
    problems = int(manifest["rows"])
    converged = int(manifest["totals"].get(Status.CONVERGED.name, 0))
    solving = sum(float(s["wall_time_s"]) for s in listed)
    rate = problems / solving if solving > 0 else float("nan")
    disk = sum(int(s["bytes"]) for s in listed)
    shards = f"{len(listed)}/{manifest['n_shards']}"
    rows.append(("dataset", shards, problems, converged, rate, float(manifest["wall_time_s"]), disk))

    def size(n: int | None, per: int) -> str:
        if n is None:
            return "-"
        unit = next((u for u, k in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)) if n >= k), "B")
        scale = {"GB": 1e9, "MB": 1e6, "kB": 1e3, "B": 1.0}[unit]
        return f"{n / scale:.1f} {unit} ({n / max(1, per):.0f} B/problem)"

    head = f"{'':10s} {'shards':>10s} {'problems':>9s} {'converged':>17s} {'problems/s':>11s} {'time':>12s}  disk"
    lines = [head]
    for name, n_shards, n, ok, per_s, seconds, nbytes in rows:
        share = f"{ok} ({100.0 * ok / n:.1f}%)" if n else "0"
        lines.append(
            f"{name:10s} {n_shards:>10s} {n:>9d} {share:>17s} {per_s:>11.2f} {format_duration(seconds):>12s}  "
            f"{size(nbytes, n)}"
        )
    lines.insert(1, "-" * max(len(line) for line in lines))
    return "\n".join(lines)


# ---- reading ---------------------------------------------------------------------------------------
def read_table(folder: str | os.PathLike, *, verify: bool = True):
    """Every shard the manifest of ``folder`` lists, concatenated in shard order (a ``pyarrow.Table``).

    Args:
        verify: check each file's sha256 against the manifest first.

    Raises:
        ValueError: a shard whose sha256 differs from the manifest's (``verify=True``).
    """
    pa = _pyarrow()
    folder = Path(folder)
    manifest = read_manifest(folder)
    tables = []
    for entry in manifest["shards"]:
        path = folder / entry["file"]
        if verify and _sha256(path) != entry["sha256"]:
            raise ValueError(f"{path}: sha256 differs from the manifest's (truncated or edited); re-run generate")
        tables.append(pa.parquet.read_table(path))
    if not tables:
        raise ValueError(f"{folder}: the manifest lists no shards yet")
    return pa.concat_tables(tables)


class SolutionDataset(torch.utils.data.Dataset):
    """A dataset folder made by :func:`generate`, as a ``torch.utils.data.Dataset``.

    Everything is loaded at construction (``(N, ...)`` tensors, ``N`` rows over the listed shards):

    Attributes:
        manifest: the folder's manifest.
        input_names: the names of the columns of :attr:`inputs` (``start.<q>``, ..., ``t0``, ``t1``,
            ``duration``, ``parameters.<p>`` for the varying parameters).
        inputs: ``(N, F)`` float64.
        coefficients: ``(N, n)`` float64, in the layout of ``manifest["config"]["layout"]``.
        multipliers: ``(N, m)`` float64.
        status: ``(N,)`` int64 :class:`~torch_effort.Status` codes.
        effort, effort_converged, violation, stationarity, reduced_hessian_min_eigenvalue: ``(N,)`` float64.
        iterations: ``(N,)`` int64.
        sample: ``(N,)`` int64 sample index (``shard * shard_size + row``).

    Args:
        folder: the dataset's folder.
        converged_only: keep only rows whose status is ``CONVERGED``.
        verify: check each shard's sha256 against the manifest.
        dtype: of the float tensors.

    ``dataset[i]`` is a dict of the row's tensors (the names above).
    """

    FIELDS = (
        "inputs",
        "coefficients",
        "multipliers",
        "status",
        "effort",
        "effort_converged",
        "violation",
        "stationarity",
        "reduced_hessian_min_eigenvalue",
        "iterations",
        "sample",
    )

    def __init__(
        self,
        folder: str | os.PathLike,
        *,
        converged_only: bool = False,
        verify: bool = True,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        table = read_table(folder, verify=verify)
        self.manifest = read_manifest(folder)
        self.input_names = list(self.manifest["columns"])
        layout = self.manifest["config"]["layout"]

        def column(name: str) -> np.ndarray:
            return table.column(name).to_numpy()

        def matrix(name: str, width: int) -> torch.Tensor:
            flat = table.column(name).combine_chunks().flatten().to_numpy()
            return torch.from_numpy(np.array(flat, dtype=np.float64).reshape(table.num_rows, width)).to(dtype)

        self.inputs = torch.from_numpy(np.stack([column(n) for n in self.input_names], axis=1)).to(dtype)
        self.coefficients = matrix("coefficients", layout["n"])
        self.multipliers = matrix("multipliers", layout["m"])
        self.status = torch.from_numpy(column("status_code").astype(np.int64))
        for name in ("effort", "effort_converged", "violation", "stationarity", "reduced_hessian_min_eigenvalue"):
            setattr(self, name, torch.from_numpy(column(name).astype(np.float64)).to(dtype))
        self.iterations = torch.from_numpy(column("iterations").astype(np.int64))
        self.sample = torch.from_numpy(column("sample").astype(np.int64))
        if converged_only:
            keep = self.status == Status.CONVERGED
            for name in self.FIELDS:
                setattr(self, name, getattr(self, name)[keep])

    def __len__(self) -> int:
        return int(self.status.shape[0])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name)[i] for name in self.FIELDS}
