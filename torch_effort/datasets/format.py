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
    "check_manifest",
    "check_shard_table",
    "read_shard",
    "manifest_record",
]

FORMAT = "torch-effort-solutions"
FORMAT_VERSION = 1
MANIFEST = "_manifest.json"  # a leading "_": pyarrow and pandas skip it when reading the folder
LOCK = "_manifest.lock"
"""The lock file that serialises manifest updates of processes generating into the same folder."""

# Solver fields that do not change what a solve computes (a re-run may use another value).
_NOT_RESULTS_SOLVER = ("threads",)
# Solver options added after datasets were written, whose off value (None) solves as before them.
_OFF_BY_DEFAULT_SOLVER = ("max_dense_residual",)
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
    for key in _OFF_BY_DEFAULT_SOLVER:  # recorded only when on: off, it is the solve of the records before it
        if solver_record.get(key) is None:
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
_MISSING = object()
_STATUS_NAMES = tuple(st.name for st in Status)
_CONFIG_BLOCKS = ("model", "layout", "transcription", "distribution", "solver")
_SHARD_FIELDS = ("index", "file", "rows", "sha256", "bytes", "status_counts", "solve_wall_time_s", "wall_time_s")
_HEX = frozenset("0123456789abcdef")


def _shown(value: Any) -> str:
    """``repr(value)``, cut at 80 characters, or 1024 for a string (a file name is shown whole: a
    temporary folder's path alone can pass 80)."""
    text, limit = repr(value), 1024 if isinstance(value, str) else 80
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Fields:
    """Reads the fields of one block of a manifest, each checked; a bad one is a ``ValueError`` naming
    the manifest, the shard (where there is one) and the field, with what was expected and given."""

    def __init__(self, path: Path, where: str = "") -> None:
        self.path, self.where = path, where

    def fail(self, field: str, expected: str, value: Any = _MISSING) -> None:
        got = "no such field" if value is _MISSING else _shown(value)
        raise ValueError(f"{self.path}: {self.where}field {field!r}: expected {expected}, got {got}")

    def get(self, block: Mapping[str, Any], key: str, field: str, expected: str) -> Any:
        if key not in block:
            self.fail(field, expected)
        return block[key]

    def mapping(self, block, key, field) -> Mapping[str, Any]:
        value = self.get(block, key, field, "an object")
        if not isinstance(value, Mapping):
            self.fail(field, "an object", value)
        return value

    def integer(self, block, key, field, minimum: int = 0) -> int:
        expected = f"an integer >= {minimum}"
        value = self.get(block, key, field, expected)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            self.fail(field, expected, value)
        return value

    def seconds(self, block, key, field) -> float:
        expected = "a finite number of seconds >= 0"
        value = self.get(block, key, field, expected)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
            self.fail(field, expected, value)
        return float(value)

    def string(self, block, key, field) -> str:
        value = self.get(block, key, field, "a string")
        if not isinstance(value, str):
            self.fail(field, "a string", value)
        return value

    def strings(self, block, key, field) -> list[str]:
        expected = "a list of distinct strings"
        value = self.get(block, key, field, expected)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or len(set(value)) < len(value):
            self.fail(field, expected, value)
        return value

    def counts(self, block, key, field) -> dict[str, int]:
        value = self.mapping(block, key, field)
        for name, count in value.items():
            if name not in _STATUS_NAMES:
                self.fail(f"{field}.{name}", f"a te.Status name ({', '.join(_STATUS_NAMES)})", name)
            self.integer(value, name, f"{field}.{name}", 0)
        return dict(value)


def _check_layout(f: _Fields, config: Mapping[str, Any]) -> None:
    """``config.layout`` is a coefficient layout and agrees with ``config.transcription``."""
    layout = f.mapping(config, "layout", "config.layout")
    n = f.integer(layout, "n", "config.layout.n")
    f.integer(layout, "m", "config.layout.m")
    n_active = f.integer(layout, "N_a", "config.layout.N_a")
    n_passive = f.integer(layout, "N_p", "config.layout.N_p")
    passive = f.strings(layout, "passive", "config.layout.passive")
    active = f.strings(layout, "active", "config.layout.active")
    blocks = f.get(layout, "blocks", "config.layout.blocks", "a list of blocks")
    if not isinstance(blocks, list) or len(blocks) != len(passive) + len(active):
        f.fail("config.layout.blocks", f"a list of {len(passive) + len(active)} blocks (passive, active)", blocks)
    stop = 0
    for j, (block, name) in enumerate(zip(blocks, passive + active)):
        field = f"config.layout.blocks[{j}]"
        if not isinstance(block, Mapping):
            f.fail(field, "an object", block)
        if block.get("coordinate") != name:
            f.fail(f"{field}.coordinate", repr(name), block.get("coordinate", _MISSING))
        size = n_passive if j < len(passive) else n_active
        for key, value in (("start", stop), ("stop", stop + size)):
            if f.get(block, key, f"{field}.{key}", f"{value}") != value or isinstance(block[key], bool):
                f.fail(f"{field}.{key}", f"{value} (blocks of N_p, then N_a, coefficients in a row)", block[key])
        stop += size
    if n != stop:
        f.fail("config.layout.n", f"{stop} (the blocks' end: N_p per passive, N_a per active coordinate)", n)
    transcription = f.mapping(config, "transcription", "config.transcription")
    for key, other in (("n", "n_variables"), ("m", "n_constraints"), ("N_a", "N_a"), ("N_p", "N_p")):
        value = f.get(transcription, other, f"config.transcription.{other}", f"config.layout.{key} = {layout[key]}")
        if value != layout[key] or isinstance(value, bool):
            raise ValueError(
                f"{f.path}: field 'config.layout.{key}' = {layout[key]!r} disagrees with field "
                f"'config.transcription.{other}' = {_shown(value)}"
            )


def _check_config(f: _Fields, record: Mapping[str, Any]) -> Mapping[str, Any]:
    config = f.mapping(record, "config", "config")
    version = f.integer(config, "format_version", "config.format_version", 1)
    if version != FORMAT_VERSION:
        f.fail(
            "config.format_version", f"{FORMAT_VERSION} (this package reads format version {FORMAT_VERSION})", version
        )
    for key in _CONFIG_BLOCKS:
        f.mapping(config, key, f"config.{key}")
    f.integer(config, "seed", "config.seed", 0)
    f.integer(config, "shard_size", "config.shard_size", 1)
    f.string(config, "start_strategy", "config.start_strategy")
    _check_layout(f, config)
    return config


def _check_columns(f: _Fields, record: Mapping[str, Any], config: Mapping[str, Any]) -> None:
    """``columns`` are the input columns of ``config.model`` and ``config.distribution``."""
    columns = f.strings(record, "columns", "columns")
    model = config["model"]
    coordinates = f.strings(model, "coordinates", "config.model.coordinates")
    parameters = f.mapping(model, "parameters", "config.model.parameters")
    varying = f.mapping(config["distribution"], "parameters", "config.distribution.parameters")
    expected = column_names(coordinates, [p for p in parameters if p in varying])
    if columns != expected:
        raise ValueError(
            f"{f.path}: field 'columns' = {columns} disagrees with fields 'config.model.coordinates', "
            f"'config.model.parameters' and 'config.distribution.parameters', whose input columns are {expected}"
        )


def _check_shard(path: Path, position: int, entry: Any, shard_size: int) -> dict[str, Any]:
    f = _Fields(path, f"shards[{position}], ")
    if not isinstance(entry, Mapping):
        f.fail("shards", "an object per shard", entry)
    index = f.integer(entry, "index", "index")
    f = _Fields(path, f"shard {index} (shards[{position}]), ")
    name = f.string(entry, "file", "file")
    if name != shard_name(index):
        f.fail("file", f"{shard_name(index)!r} (the name of shard {index}, inside the dataset's folder)", name)
    rows = f.integer(entry, "rows", "rows", 1)
    if rows != shard_size:
        f.fail("rows", f"config.shard_size = {shard_size}", rows)
    digest = f.string(entry, "sha256", "sha256")
    if len(digest) != 64 or not set(digest) <= _HEX:
        f.fail("sha256", "64 lowercase hex digits", digest)
    f.integer(entry, "bytes", "bytes", 1)
    counts = f.counts(entry, "status_counts", "status_counts")
    if sum(counts.values()) != rows:
        f.fail("status_counts", f"counts summing to rows = {rows}", counts)
    f.seconds(entry, "solve_wall_time_s", "solve_wall_time_s")
    f.seconds(entry, "wall_time_s", "wall_time_s")
    return dict(entry)


def check_manifest(record: Any, path: str | os.PathLike) -> dict[str, Any]:
    """``record`` (a manifest as read from ``path``) checked field by field: every field the writer
    writes is there with its type, each shard's ``file`` is the name of its ``index`` (so a manifest
    points at nothing outside its folder), the shards are listed once each in increasing order, and
    ``rows``, ``totals``, ``complete``, ``columns`` and ``config.layout`` agree with the rest.

    Returns:
        ``record``.

    Raises:
        ValueError: naming ``path``, the shard (where there is one) and the field, with the value
            expected and the one given.
    """
    path = Path(path)
    f = _Fields(path)
    if not isinstance(record, dict):
        raise ValueError(f"{path}: not a {FORMAT} manifest (a JSON {type(record).__name__}, not an object)")
    if record.get("format") != FORMAT:
        given = _shown(record["format"]) if "format" in record else "no such field"
        raise ValueError(f"{path}: not a {FORMAT} manifest (field 'format': expected {FORMAT!r}, got {given})")
    config = _check_config(f, record)
    _check_columns(f, record, config)
    n_shards = f.integer(record, "n_shards", "n_shards", 1)
    listed = f.get(record, "shards", "shards", "a list of shard entries")
    if not isinstance(listed, list):
        f.fail("shards", "a list of shard entries", listed)
    shards = [_check_shard(path, j, entry, config["shard_size"]) for j, entry in enumerate(listed)]
    for j in range(1, len(shards)):
        if shards[j]["index"] <= shards[j - 1]["index"]:
            f.fail(
                f"shards[{j}].index",
                f"an index above the previous shard's ({shards[j - 1]['index']}): each shard once, in order",
                shards[j]["index"],
            )
    rows = f.integer(record, "rows", "rows", 0)
    if rows != sum(s["rows"] for s in shards):
        f.fail("rows", f"{sum(s['rows'] for s in shards)} (the shards' rows summed)", rows)
    totals = f.counts(record, "totals", "totals")
    if totals != _totals(shards):
        f.fail("totals", f"{_totals(shards)} (the shards' status_counts summed)", totals)
    complete = f.get(record, "complete", "complete", "true or false")
    if not isinstance(complete, bool):
        f.fail("complete", "true or false", complete)
    indices = {s["index"] for s in shards}
    if complete is not all(i in indices for i in range(n_shards)):
        f.fail(
            "complete", f"{not complete} (whether every shard 0 .. n_shards - 1 = {n_shards - 1} is listed)", complete
        )
    f.seconds(record, "wall_time_s", "wall_time_s")
    versions = f.mapping(record, "versions", "versions")
    for key, value in versions.items():
        if not isinstance(value, str):
            f.fail(f"versions.{key}", "a version string", value)
    return record


def read_manifest(folder: str | os.PathLike) -> dict[str, Any]:
    """The manifest of a dataset folder, checked (:func:`check_manifest`).

    Raises:
        FileNotFoundError: no ``_manifest.json`` in ``folder``.
        ValueError: it is not a torch-effort solution dataset's manifest, or a field of it is wrong
            (naming the manifest, the shard and the field).
    """
    path = Path(folder) / MANIFEST
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a JSON manifest ({e})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a JSON manifest (not UTF-8 text: {e})") from None
    return check_manifest(record, path)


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


# ---- one shard file against its manifest entry -----------------------------------------------------
def _shard_schema(pa, columns: Sequence[str], n: int, m: int) -> list[tuple[str, Any]]:
    """The columns of a shard file in order, with their Arrow types (``start``, ``start_from`` last,
    absent in files written before they were)."""

    def vector(width: int):
        return pa.list_(pa.float64(), width) if width else pa.list_(pa.float64())

    f64 = pa.float64()
    return [
        ("sample", pa.int64()),
        ("shard", pa.int32()),
        *((name, f64) for name in columns),
        ("coefficients", vector(n)),
        ("multipliers", vector(m)),
        ("status", pa.string()),
        ("status_code", pa.int8()),
        *((name, f64) for name in ("effort", "effort_converged", "violation", "stationarity")),
        ("iterations", pa.int64()),
        ("reduced_hessian_min_eigenvalue", f64),
        ("start_strategy", pa.string()),
        ("start", pa.string()),
        ("start_from", pa.int64()),
    ]


def check_shard_table(table, entry: Mapping[str, Any], manifest: Mapping[str, Any], where: str | os.PathLike):
    """The table read from shard file ``where`` checked against its manifest ``entry``: the columns
    and their types (the manifest's ``columns`` and ``config.layout``'s ``n`` and ``m``), ``rows``, the
    ``shard`` column equal to the entry's index, the ``sample`` column ``index * shard_size + row``,
    and ``status_counts``.

    Returns:
        ``table``.

    Raises:
        ValueError: naming the file, the column, and the manifest's shard and field it disagrees with.
    """
    pa = pyarrow()
    index, config = entry["index"], manifest["config"]
    layout = config["layout"]
    against = f"shard {index} of {Path(where).parent / MANIFEST}"  # a shard file is inside its folder
    expected = _shard_schema(pa, manifest["columns"], layout["n"], layout["m"])
    names = table.column_names
    if names not in ([c for c, _ in expected], [c for c, _ in expected[:-2]]):
        missing = [c for c, _ in expected[:-2] if c not in names]
        extra = [c for c in names if c not in dict(expected)]
        raise ValueError(
            f"{where}: columns {names} are not those {against} has (field 'columns' {list(manifest['columns'])}, "
            f"then the fixed ones of docs/datasets.md, in order): missing {missing}, unexpected {extra}"
        )
    for name, kind in expected[: len(names)]:
        given = table.schema.field(name).type
        if given != kind:
            field = {"coefficients": " (field 'config.layout.n')", "multipliers": " (field 'config.layout.m')"}
            raise ValueError(f"{where}: column {name!r} is {given}, but {against} needs {kind}{field.get(name, '')}")
    if table.num_rows != entry["rows"]:
        raise ValueError(f"{where}: {table.num_rows} rows, but {against} has field 'rows' = {entry['rows']}")
    shard = table.column("shard").to_numpy()
    if shard.size and not (shard == index).all():
        raise ValueError(
            f"{where}: column 'shard' holds {sorted(set(shard.tolist()))}, but the file is {against} "
            f"(field 'index' = {index}): a copy of another shard?"
        )
    first = index * config["shard_size"]
    if not np.array_equal(table.column("sample").to_numpy(), np.arange(first, first + table.num_rows)):
        raise ValueError(
            f"{where}: column 'sample' is not {first} .. {first + table.num_rows - 1} "
            f"({against} of config.shard_size = {config['shard_size']} problems)"
        )
    codes = table.column("status_code").to_numpy().tolist()
    known = {int(st): st.name for st in Status}
    if not set(codes) <= set(known) or table.column("status").to_pylist() != [known.get(c) for c in codes]:
        raise ValueError(f"{where}: columns 'status' and 'status_code' are not te.Status names and their codes")
    counts = Counter(known[c] for c in codes)
    found = {st.name: counts[st.name] for st in Status if counts[st.name]}
    if found != {k: v for k, v in entry["status_counts"].items() if v}:
        raise ValueError(
            f"{where}: statuses {found}, but {against} has field 'status_counts' = {entry['status_counts']}"
        )
    return table


def read_shard(path: Path, entry: Mapping[str, Any], manifest: Mapping[str, Any]):
    """Shard file ``path`` as a ``pyarrow.Table``, checked against its manifest ``entry``
    (:func:`check_shard_table`).

    Raises:
        ValueError: the file is missing or not Parquet, or :func:`check_shard_table`'s.
    """
    pa = pyarrow()
    try:
        table = pa.parquet.read_table(path)
    except FileNotFoundError:
        raise ValueError(f"{path}: missing, but the manifest lists it; re-run generate") from None
    except (pa.ArrowException, OSError) as e:
        raise ValueError(f"{path}: not a readable Parquet file ({e}); re-run generate") from None
    return check_shard_table(table, entry, manifest, path)
