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

import hashlib
import json
import logging
import os
import platform
import time
import warnings
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_effort.io import describe_options, jsonable, write_atomic, write_json
from torch_effort.result import Solution, Status
from torch_effort.sampling import ProblemDistribution
from torch_effort.solvers import Solver, solve
from torch_effort.transcription import Transcription

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "START_STRATEGIES",
    "generate",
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
START_STRATEGIES = ("zero",)
"""Start strategies of :func:`generate`: ``zero`` starts every element from zero coefficients."""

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
def _transcription_record(tr: Transcription) -> dict[str, Any]:
    return {
        "N_a": tr.n_active_modes,
        "N_p": tr.n_passive_modes,
        "n_variables": tr.n_variables,
        "n_constraints": tr.n_constraints,
        "quadrature": describe_options(tr.quadrature),
        "constraints": tr.constraint_kind,
        "power": describe_options(tr.power),
        "effort_rate": describe_options(tr.effort_rate),
        "joint_limits": {tr.model.coordinates[i]: list(b) for i, b in sorted(tr.joint_limits.items())},
        "dtype": str(tr.dtype).removeprefix("torch."),
    }


def _layout(tr: Transcription) -> dict[str, Any]:
    model = tr.model
    return {
        "n": tr.n_variables,
        "m": tr.n_constraints,
        "N_a": tr.n_active_modes,
        "N_p": tr.n_passive_modes,
        "order": "passive coordinates first, each its N_p coefficients, then the active ones, each its N_a",
        "passive": list(model.passive),
        "active": list(model.active),
        "blocks": [{"coordinate": name, "start": start, "stop": start + modes} for name, start, modes in _blocks(tr)],
    }


def _blocks(tr: Transcription):
    start = 0
    for name in tr.model.passive:
        yield name, start, tr.n_passive_modes
        start += tr.n_passive_modes
    for name in tr.model.active:
        yield name, start, tr.n_active_modes
        start += tr.n_active_modes


def dataset_config(
    transcription: Transcription,
    distribution: ProblemDistribution,
    shard_size: int,
    seed: int,
    solver: Solver,
    start_strategy: str = "zero",
) -> dict[str, Any]:
    """What makes the shards what they are: the manifest's ``config`` block, which a re-run in the
    same folder must match (``n_shards`` is not part of it: more shards extend a dataset).

    Returns:
        A JSON-ready dict: ``model``, ``layout``, ``transcription``, ``distribution``, ``solver``,
        ``seed``, ``shard_size``, ``start_strategy``, ``format_version``.
    """
    model = transcription.model
    solver_record = jsonable(solver)
    for key in _NOT_RESULTS_SOLVER:
        solver_record.pop(key, None)
    return {
        "format_version": FORMAT_VERSION,
        "model": {
            "class": type(model).__name__,
            "coordinates": list(model.coordinates),
            "parameters": jsonable(dict(model.parameters)),
        },
        "layout": _layout(transcription),
        "transcription": _transcription_record(transcription),
        "distribution": distribution.to_dict(),
        "solver": {"method_class": type(solver.method).__name__, **solver_record},
        "seed": seed,
        "shard_size": shard_size,
        "start_strategy": start_strategy,
    }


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
    names = distribution.model.coordinates
    cols = [f"{group}.{n}" for group in ("start", "end", "start_velocity", "end_velocity") for n in names]
    cols += ["t0", "t1", "duration"]
    cols += [f"parameters.{p}" for p in distribution.model.parameters if p in distribution.parameters]
    return cols


def shard_table(solution: Solution, distribution: ProblemDistribution, index: int, start_strategy: str = "zero"):
    """The Parquet table of shard ``index`` solved as ``solution`` (a ``pyarrow.Table``, one row per
    problem, failed ones included with their status). Floats are stored as float64.

    Args:
        solution: the solve of ``distribution.shard(index, B, seed)``.
        distribution: its distribution (for the coordinate and varying-parameter names).
        index: the shard's index (the ``sample`` column is ``index * B + row``).
        start_strategy: recorded in the ``start_strategy`` column.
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
    names = distribution.model.coordinates
    for group, t in (
        ("start", pb.start_position),
        ("end", pb.end_position),
        ("start_velocity", pb.start_velocity),
        ("end_velocity", pb.end_velocity),
    ):
        values = f64(t)
        for j, n in enumerate(names):
            columns[f"{group}.{n}"] = pa.array(values[:, j])
    columns["t0"] = pa.array(f64(pb.t0))
    columns["t1"] = pa.array(f64(pb.t1))
    columns["duration"] = pa.array(f64(pb.duration))
    for p in distribution.model.parameters:
        if p in distribution.parameters:
            columns[f"parameters.{p}"] = pa.array(f64(pb.parameters[p]).reshape(B))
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


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise OSError(e.errno, f"folder {str(folder)!r}: cannot write a dataset there ({e.strerror or e})") from e


# ---- generation ------------------------------------------------------------------------------------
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
    interrupt: Any = None,
) -> dict[str, Any]:
    """Solve ``n_shards`` shards of ``distribution`` into Parquet files in ``folder``, resumably.

    Shard ``i`` is ``distribution.shard(i, shard_size, seed)`` solved as one batch with
    ``solve(transcription, problems, solver=solver, throw=False)``; every problem is kept, failed ones
    with their status. After each shard ``_manifest.json`` is rewritten (atomically).

    Args:
        folder: the dataset's folder (created if absent).
        transcription: the transcription to solve with; its model's class and coordinates must be the
            distribution's.
        distribution: the problems.
        shard_size: problems per shard, ``>= 1``.
        n_shards: shards to have in the folder, ``>= 1`` (a re-run with more extends the dataset).
        seed: the dataset's seed, ``>= 0``; shard ``i`` depends only on ``(seed, i)``.
        solver: default :meth:`Solver.for_dtype` of the transcription's dtype.
        start_strategy: how each element starts: ``"zero"`` (zero coefficients; the only one so far).
        interrupt: an object with ``is_set()`` (e.g. a ``threading.Event`` set by a signal handler):
            once set, the shard being solved is dropped (not written) and generation stops, with the
            manifest's ``complete`` false.

    Returns:
        The manifest written (see ``docs/datasets.md``).

    Raises:
        ValueError: ``shard_size``, ``n_shards`` or ``seed`` out of range, an unknown start strategy, a
            distribution for another model, or a folder whose manifest was made with another config
            (naming the first differing field); all before any solve.
        OSError: the folder cannot be written (before any solve), or a write failed (disk full): the
            shards written before are intact and listed in the manifest.

    Warns:
        UserWarning: a shard listed in the manifest whose file is missing or whose sha256 differs
            (truncated, edited), naming it; it is regenerated.
    """
    start_clock = time.perf_counter()
    shard_size = _integer("shard_size", shard_size, 1)
    n_shards = _integer("n_shards", n_shards, 1)
    seed = _integer("seed", seed, 0)
    if start_strategy not in START_STRATEGIES:
        raise ValueError(f"start_strategy: expected one of {list(START_STRATEGIES)}, got {start_strategy!r}")
    if not isinstance(transcription, Transcription):
        raise ValueError(f"transcription: expected a Transcription, got {type(transcription).__name__}")
    if not isinstance(distribution, ProblemDistribution):
        raise ValueError(f"distribution: expected a ProblemDistribution, got {type(distribution).__name__}")
    model = transcription.model
    if type(distribution.model) is not type(model) or distribution.model.coordinates != model.coordinates:
        raise ValueError(
            f"distribution: drawn for a {type(distribution.model).__name__} {list(distribution.model.coordinates)}, "
            f"but the transcription's model is a {type(model).__name__} {list(model.coordinates)}"
        )
    solver = solver if solver is not None else Solver.for_dtype(transcription.dtype)
    config = dataset_config(transcription, distribution, shard_size, seed, solver, start_strategy)
    columns = _input_columns(distribution)
    _pyarrow()

    folder = Path(folder)
    _check_writable(folder)
    done: dict[int, dict[str, Any]] = {}
    previous_wall = 0.0
    if (folder / MANIFEST).exists():
        saved = read_manifest(folder)
        diff = _first_difference(saved.get("config"), config)
        if diff is not None:
            raise ValueError(
                f"folder {str(folder)!r} holds a dataset made with another config: {diff}; "
                "use another folder (or delete this one)"
            )
        previous_wall = float(saved.get("wall_time_s") or 0.0)
        for entry in saved.get("shards", []):
            path = folder / entry["file"]
            digest = _sha256(path)
            if digest == entry["sha256"]:
                done[int(entry["index"])] = entry
            else:
                why = "is missing" if digest is None else "does not have the sha256 the manifest records"
                warnings.warn(f"{entry['file']} {why} (truncated or edited?); regenerating it", stacklevel=2)
    for tmp in folder.glob(".shard-*.parquet.tmp"):  # left by a killed run
        tmp.unlink(missing_ok=True)

    def wall() -> float:
        return previous_wall + time.perf_counter() - start_clock

    def write_manifest(complete: bool) -> dict[str, Any]:
        record = _manifest(config, n_shards, done, columns, wall(), complete)
        write_json(folder / MANIFEST, record)
        return record

    todo = [i for i in range(n_shards) if i not in done]
    log.info(
        "%s: %d of %d shards of %d problems to solve (%d complete)",
        folder,
        len(todo),
        n_shards,
        shard_size,
        n_shards - len(todo),
    )
    write_manifest(not todo)
    for i in todo:
        if interrupt is not None and interrupt.is_set():
            break
        t = time.perf_counter()
        problems = distribution.shard(i, shard_size, seed, dtype=transcription.dtype, device=transcription.device)
        solution = solve(transcription, problems, solver=solver, throw=False, interrupt=interrupt)
        if interrupt is not None and interrupt.is_set():
            break  # a shard with INTERRUPTED elements is not written: a re-run redoes it
        data = _parquet_bytes(shard_table(solution, distribution, i, start_strategy))
        name = shard_name(i)
        try:
            write_atomic(folder / name, data)
        except OSError as e:
            write_manifest(False)
            why = f"{folder / name}: could not be written ({e.strerror or e}); the shards before it are intact"
            raise OSError(e.errno, why) from e
        counts = Counter(Status(int(c)).name for c in solution.status.tolist())
        done[i] = {
            "index": i,
            "file": name,
            "rows": solution.batch_size,
            "sha256": hashlib.sha256(data).hexdigest(),
            "bytes": len(data),
            "status_counts": {st.name: counts[st.name] for st in Status if counts[st.name]},
            "solve_wall_time_s": solution.wall_time,
            "wall_time_s": time.perf_counter() - t,
        }
        log.info("%s: %d/%d converged, %.2f s", name, counts["CONVERGED"], solution.batch_size, done[i]["wall_time_s"])
        write_manifest(False)
    return write_manifest(all(i in done for i in range(n_shards)))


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
