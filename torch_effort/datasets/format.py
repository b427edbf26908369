"""The dataset format: shard tables (Parquet, written deterministically), the manifest and its
config block (what makes the shards what they are), read in one place (:func:`read_manifest`).

The fields are in ``docs/datasets.md``.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_effort._version import __version__
from torch_effort.datasets.starts import start_record
from torch_effort.io import jsonable, record_differences
from torch_effort.problem import column_names
from torch_effort.result import Solution, Status
from torch_effort.sampling import ProblemDistribution
from torch_effort.solvers import Solver
from torch_effort.transcription import Transcription

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MANIFEST",
    "LOCK",
    "dataset_config",
    "config_difference",
    "input_columns",
    "shard_name",
    "shard_table",
    "shard_entry",
    "parquet_bytes",
    "read_manifest",
    "manifest_record",
]

FORMAT = "torch-effort-solutions"
FORMAT_VERSION = 1
MANIFEST = "_manifest.json"  # a leading "_": pyarrow and pandas skip it when reading the folder
LOCK = "_manifest.lock"
"""The lock file that serialises manifest updates of processes generating into the same folder."""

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


def pyarrow():
    """pyarrow with its Parquet module, or an ImportError saying how to install it."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as e:  # pragma: no cover - pyarrow is in the dev extra
        raise ImportError("solution datasets need pyarrow: pip install pyarrow") from e
    return pyarrow


def shard_name(index: int) -> str:
    """The file name of shard ``index``: ``shard-00000.parquet``."""
    return f"shard-{index:05d}.parquet"


def integer(where: str, value: Any, minimum: int) -> int:
    """``value`` as an int ``>= minimum``, or a ``ValueError`` naming ``where``."""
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
    *,
    search: Any = None,
    warm_start: Any = None,
) -> dict[str, Any]:
    """What makes the shards what they are: the manifest's ``config`` block, which a re-run in the
    same folder must match (``n_shards`` is not part of it: more shards extend a dataset).

    Args:
        transcription, distribution, shard_size, seed, solver: as :func:`~torch_effort.datasets.generate`.
        start_strategy, start_options: the older spelling of the start
            (:data:`~torch_effort.datasets.START_STRATEGIES`).
        search, warm_start: the start (:func:`~torch_effort.datasets.start_record`).

    Returns:
        A JSON-ready dict: ``model``, ``layout``, ``transcription``, ``distribution``, ``solver``,
        ``seed``, ``shard_size``, ``start_strategy``, ``format_version``, and the start's record
        (``start_options`` for ``best_of_k`` and ``continuation``, ``search`` for another strategy,
        the warm start's under its kind).
    """
    solver_record = jsonable(solver)
    for key in _NOT_RESULTS_SOLVER:
        solver_record.pop(key, None)
    return {
        "format_version": FORMAT_VERSION,
        "model": transcription.model.describe(),
        "layout": transcription.layout.describe(),
        "transcription": transcription.record(),
        "distribution": distribution.to_dict(),
        "solver": {"method_class": type(solver.method).__name__, **solver_record},
        "seed": seed,
        "shard_size": shard_size,
        **start_record(start_strategy, start_options, search=search, warm_start=warm_start),
    }


def config_difference(saved: Any, current: Any) -> str | None:
    """The first field where two configs differ, with both values (``"seed (there 2, here 4)"``),
    or ``None``. A transcription block without a basis is an Appendix A one (every file written
    before the basis was recorded)."""

    def basis_named(config: Any) -> Any:
        if isinstance(config, Mapping) and isinstance(config.get("transcription"), Mapping):
            block = dict(config["transcription"])
            basis = block.pop("basis", None)
            name = basis.get("name") if isinstance(basis, Mapping) and set(basis) == {"name"} else basis
            return {**config, "transcription": {"basis": name or "appendix_a", **block}}
        return config

    found = record_differences(basis_named(saved), basis_named(current))
    if not found:
        return None
    path, a, b = found[0]
    return f"{path} (there {a!r}, here {b!r})"


# ---- one shard as a table --------------------------------------------------------------------------
def input_columns(distribution: ProblemDistribution) -> list[str]:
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
    pa = pyarrow()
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
    names = input_columns(distribution)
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


def parquet_bytes(table) -> bytes:
    """The Parquet file of ``table``, with the fixed writer options (the same table, the same bytes)."""
    pa = pyarrow()
    sink = pa.BufferOutputStream()
    pa.parquet.write_table(table, sink, row_group_size=max(1, table.num_rows), **_PARQUET)
    return sink.getvalue().to_pybytes()


def sha256(path: Path) -> str | None:
    """The file's sha256 (hex), ``None`` when it does not exist."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except FileNotFoundError:
        return None
    return h.hexdigest()


def shard_entry(index: int, data: bytes, solution: Solution, wall_time: float) -> dict[str, Any]:
    """The manifest's entry of shard ``index`` written as ``data`` from ``solution``."""
    counts = Counter(Status(int(c)).name for c in solution.status.tolist())
    return {
        "index": index,
        "file": shard_name(index),
        "rows": solution.batch_size,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        "status_counts": {st.name: counts[st.name] for st in Status if counts[st.name]},
        "solve_wall_time_s": solution.wall_time,
        "wall_time_s": wall_time,
    }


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
    pa = pyarrow()
    return {
        "torch_effort": __version__,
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


def manifest_record(config, n_shards, shards, columns, wall_time, complete) -> dict[str, Any]:
    """The manifest: ``config``, the ``shards`` entries (by index, sorted), totals, ``columns`` and versions."""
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
