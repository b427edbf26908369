"""Generation: shard after shard solved and written, resumably, by one process or many (locks), or
by Ray's workers (:func:`generate_ray`).

Nothing lost, nothing twice: each shard and the manifest are written to a temporary name, fsynced and
renamed (:func:`torch_effort.io.write_atomic`), the manifest after every shard, under a lock
(:data:`~torch_effort.datasets.format.LOCK`) so that jobs generating disjoint shards into one folder
all end up listed. Re-running the same call skips the shards the manifest lists whose file has the
recorded sha256 and redoes the others; a folder made with another config is refused.
"""

from __future__ import annotations

import contextlib
import logging
import os
import platform
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:  # manifest updates from concurrent jobs are serialised with flock (not on Windows)
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None

from torch_effort.datasets.format import (
    LOCK,
    MANIFEST,
    config_difference,
    dataset_config,
    input_columns,
    integer,
    manifest_record,
    parquet_bytes,
    pyarrow,
    read_manifest,
    read_shard,
    sha256,
    shard_entry,
    shard_name,
    shard_table,
)
from torch_effort.datasets.starts import resolve_start, solve_shard
from torch_effort.io import write_atomic, write_json
from torch_effort.progress import GenerationProgress
from torch_effort.sampling import ProblemDistribution, shard_seed
from torch_effort.solvers import Solver
from torch_effort.transcription import Transcription

__all__ = ["generate", "generate_ray", "shard_range"]

log = logging.getLogger("torch_effort.datasets")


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
    n_shards = integer("n_shards", n_shards, 1)
    parts = integer("parts", parts, 1)
    part = integer("part", part, 0)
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
    search: Any  # a torch_effort.search strategy, None: one te.solve per shard
    warm_start: Any
    label: str  # the shards' start_strategy column (the manifest's config.start_strategy)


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
        job.search,
        seed=shard_seed(job.seed, i),
        first_sample=i * job.shard_size,
        interrupt=interrupt,
        callback=callback,
        warm_start=job.warm_start,
    )
    if interrupt is not None and interrupt.is_set():
        return None
    data = parquet_bytes(shard_table(solution, job.distribution, i, job.label, starts, start_from))
    return data, shard_entry(i, data, solution, time.perf_counter() - t)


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
        search=None,
        warm_start=None,
    ):
        self.clock = time.perf_counter()
        shard_size = integer("shard_size", shard_size, 1)
        self.n_shards = n_shards = integer("n_shards", n_shards, 1)
        seed = integer("seed", seed, 0)
        strategy, _ = resolve_start(start_strategy, start_options, search)
        if warm_start is not None and not callable(warm_start):
            raise ValueError(
                f"warm_start: expected a callable (transcription, problems) -> WarmStart, got {warm_start!r}"
            )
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
        self.config = dataset_config(
            transcription,
            distribution,
            shard_size,
            seed,
            solver,
            start_strategy,
            start_options,
            search=search,
            warm_start=warm_start,
        )
        label = self.config["start_strategy"]
        self.job = _Job(transcription, distribution, shard_size, seed, solver, strategy, warm_start, label)
        self.columns = input_columns(distribution)
        pyarrow()

        self.folder = folder = Path(folder)
        _check_writable(folder)
        self.contributed = 0.0  # seconds of this process already added to the manifest's wall_time_s
        saved = self._check_saved()  # before any solve: another config is refused here
        damaged = []
        listed = {e["index"]: e for e in (saved or {}).get("shards", [])}
        for i in self.range:
            entry = listed.get(i)
            if entry is None:
                continue
            path = folder / entry["file"]  # the canonical name of shard i (read_manifest checks it)
            digest = sha256(path)
            if digest != entry["sha256"]:
                damaged.append(i)
                why = "is missing" if digest is None else "does not have the sha256 the manifest records"
                warnings.warn(f"{entry['file']} {why} (truncated or edited?); regenerating it", stacklevel=3)
            else:  # the manifest's own record of the file: a file that is not shard i is refused, not kept
                read_shard(path, entry, saved)
        self.todo = [i for i in self.range if i not in listed or i in damaged]
        # temporaries left by a killed run, of this job's shards only (others may be in flight)
        for i in self.range:
            (folder / f".{shard_name(i)}.tmp").unlink(missing_ok=True)
        first, last, size = self.range.start, self.range.stop - 1, len(self.range)
        which = {0: "an empty block of shards", 1: f"shard {first}"}.get(size, f"the {size} shards {first} .. {last}")
        log.info(
            "%s: %d of %s to solve (the dataset has %d shards of %d problems)",
            folder,
            len(self.todo),
            which,
            n_shards,
            shard_size,
        )
        self.manifest = self.merge({}, drop=damaged)

    def _check_saved(self) -> dict[str, Any] | None:
        if not (self.folder / MANIFEST).exists():
            return None
        saved = read_manifest(self.folder)
        diff = config_difference(saved.get("config"), self.config)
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
            listed = {e["index"]: e for e in (saved or {}).get("shards", [])}
            for i in drop:
                listed.pop(i, None)
            listed.update(entries)
            now = time.perf_counter() - self.clock
            wall = float((saved or {}).get("wall_time_s") or 0.0) + now - self.contributed
            self.contributed = now
            complete = all(i in listed for i in range(self.n_shards))
            record = manifest_record(self.config, self.n_shards, listed, self.columns, wall, complete)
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
    search: Any = None,
    warm_start: Any = None,
    start_strategy: Any = "zero",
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
        search: how each shard's problems start: a :mod:`torch_effort.search` strategy
            (``te.MultiStart(k=8)``, ``te.search.NeighbourContinuation()``, ``te.Continuation(...)``,
            ``te.Then(...)``, ...; :mod:`torch_effort.datasets.starts`), ``None`` (default) for one
            ``te.solve`` per shard. Its seeds are replaced by ``shard_seed(seed, i)``, so a shard still
            depends only on ``(seed, i)``.
        warm_start: a warm start (as ``te.solve`` takes; with ``describe()``, which the manifest
            records), e.g. :class:`torch_effort.warm_start.AnchorWarmStart`; with a strategy, its
            proposals are the strategy's starts.
        start_strategy, start_options: the older spelling of ``search``: ``"zero"``, ``"best_of_k"``
            or ``"continuation"`` and their options (:data:`~torch_effort.datasets.START_STRATEGIES`,
            :data:`~torch_effort.datasets.START_OPTIONS`; recorded in the manifest as before).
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
            unknown start strategy (or both spellings), a warm start without ``describe()``, a
            distribution for another model, or a folder whose manifest was made with another config
            (naming the first differing field); all before any solve.
        OSError: the folder cannot be written (before any solve), or a write failed (disk full): the
            shards written before are intact and listed in the manifest.

    Warns:
        UserWarning: a shard of ``shards`` listed in the manifest whose file is missing or whose
            sha256 differs (truncated, edited), naming it; it is regenerated.
    """
    report = _reporter(progress)  # checks the mode before any solve
    run = _Generation(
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
        search,
        warm_start,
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
    search: Any = None,
    warm_start: Any = None,
    start_strategy: Any = "zero",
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
        folder, transcription, distribution, shard_size, n_shards, seed, solver, search, warm_start,
            start_strategy, start_options, shards, progress: as :func:`generate` (the bar moves once
            per shard; a warm start must be picklable to reach the workers).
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
        max_in_flight = integer("max_in_flight", max_in_flight, 1)
    report = _reporter(progress)  # checks the mode before any solve
    run = _Generation(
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
        search,
        warm_start,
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
