"""Solution datasets: many exact solutions, sharded into Parquet files with a JSON manifest.

:func:`generate` solves shard after shard of a :class:`~torch_effort.sampling.ProblemDistribution`
(shard ``i`` is ``distribution.shard(i, shard_size, seed)``, started as a :mod:`torch_effort.search`
strategy says, ``search=``, and optionally from a ``warm_start=``) and writes each into
``shard-<i>.parquet`` of a folder, with ``_manifest.json`` (the dataset card) beside them;
:func:`generate_ray` does the same with one Ray task per shard. :class:`SolutionDataset` reads a
folder back as a ``torch.utils.data.Dataset``; pyarrow, pandas and ``datasets.load_dataset("parquet",
...)`` read the shards without this package.

Nothing lost, nothing twice: each shard and the manifest are written to a temporary name, fsynced and
renamed (:func:`torch_effort.io.write_atomic`), the manifest after every shard. Re-running the same
call skips the shards the manifest lists whose file has the recorded sha256, and redoes the others
(missing, left by a killed run, truncated or edited: the last two with a warning naming the file).
Parquet is written deterministically (no timestamps, one row group per shard, fixed options), and a
shard's solve depends only on ``(seed, i)``, so after a SIGKILL at any moment and a re-run the shards
are byte for byte those of an uninterrupted run. A folder made with another config is refused.

The package's rooms: :mod:`~torch_effort.datasets.format` (shard tables, the manifest and its config,
read in one place), :mod:`~torch_effort.datasets.starts` (strategies, warm starts and the older
start-strategy names), :mod:`~torch_effort.datasets.generation` (local and Ray, locks, resume),
:mod:`~torch_effort.datasets.reading`, :mod:`~torch_effort.datasets.summary` and
:mod:`~torch_effort.datasets.exchange` (a dataset whose labels its problems lent each other:
:func:`exchange_labels`). The file format, the
manifest's fields and the resume rules are in ``docs/datasets.md``.
"""

from torch_effort.datasets.exchange import NearestLabels, exchange_labels
from torch_effort.datasets.format import (
    FORMAT,
    FORMAT_VERSION,
    LOCK,
    MANIFEST,
    dataset_config,
    read_manifest,
    shard_name,
    shard_table,
)
from torch_effort.datasets.generation import generate, generate_ray, shard_range
from torch_effort.datasets.reading import SolutionDataset, read_table
from torch_effort.datasets.starts import START_OPTIONS, START_STRATEGIES, solve_shard, start_options_of
from torch_effort.datasets.summary import summary_table
from torch_effort.search import neighbour_tree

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
    "exchange_labels",
    "NearestLabels",
    "shard_range",
    "summary_table",
    "dataset_config",
    "shard_name",
    "shard_table",
    "read_manifest",
    "read_table",
    "SolutionDataset",
]
