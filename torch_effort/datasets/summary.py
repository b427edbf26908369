"""The closing table of a generation (:func:`summary_table`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch_effort.progress import format_duration
from torch_effort.result import Status

__all__ = ["summary_table"]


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
