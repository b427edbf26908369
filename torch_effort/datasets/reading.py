"""Reading a dataset folder: its shards as one table (:func:`read_table`) or as a
``torch.utils.data.Dataset`` (:class:`SolutionDataset`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from torch_effort.datasets.format import MANIFEST, pyarrow, read_manifest, read_shard, sha256
from torch_effort.result import Status

__all__ = ["read_table", "SolutionDataset"]


def read_table(folder: str | os.PathLike, *, verify: bool = True):
    """Every shard the manifest of ``folder`` lists, concatenated in shard order (a ``pyarrow.Table``).

    Each shard file is checked against its manifest entry
    (:func:`~torch_effort.datasets.format.check_shard_table`): its columns and their types, its rows,
    its ``shard`` column equal to its index and its ``sample`` column.

    Args:
        verify: check each file's sha256 and size against the manifest first.

    Raises:
        ValueError: a field of the manifest is wrong (:func:`~torch_effort.datasets.read_manifest`); a
            shard whose sha256 or size differs from the manifest's (``verify=True``); a file that is
            not Parquet, or whose rows disagree with its entry (naming the file and the field).
    """
    return _read(folder, verify)[1]


def _read(folder: str | os.PathLike, verify: bool):
    """``(manifest, table)`` of ``folder``: the manifest read once, its shards checked against it."""
    pa = pyarrow()
    folder = Path(folder)
    manifest = read_manifest(folder)
    tables = []
    for position, entry in enumerate(manifest["shards"]):
        path = folder / entry["file"]  # the canonical name of its index (read_manifest checks it)
        if verify and sha256(path) != entry["sha256"]:
            raise ValueError(f"{path}: sha256 differs from the manifest's (truncated or edited); re-run generate")
        if verify and path.stat().st_size != entry["bytes"]:
            raise ValueError(
                f"{folder / MANIFEST}: shard {entry['index']} (shards[{position}]), field 'bytes': "
                f"expected the file's size {path.stat().st_size}, got {entry['bytes']!r}"
            )
        table = read_shard(path, entry, manifest)
        if tables and table.schema != tables[0].schema:
            raise ValueError(
                f"{path}: columns {table.column_names} differ from those of shard {manifest['shards'][0]['index']} "
                f"({tables[0].column_names}): shards of one dataset written by different versions?"
            )
        tables.append(table)
    if not tables:
        raise ValueError(f"{folder}: the manifest lists no shards yet")
    return manifest, pa.concat_tables(tables)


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

    Raises:
        ValueError: as :func:`read_table`.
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
        self.manifest, table = _read(folder, verify)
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
