"""Lend a dataset's labels between its problems: :func:`exchange_labels`.

A family dataset's labels are the lowest minimum its label search found per problem, each problem
searched within its shard. On a many-minima family the minimum a neighbouring problem found is often
lower, and resolves problems the search left without a label: on the gymnast (256 problems, four
nearest converged labels of the same shard as starts) 8 of 8 ``UNRESOLVED`` problems were resolved
(efforts 2.1-3.3) and 15 of 29 converged labels lowered, by up to 34% (docs/families.md).

:func:`exchange_labels` reads a dataset folder and writes a new one, shard by shard, in which every
problem was solved again, with the dataset's own transcription and solver, from the labels of its
``m`` nearest converged problems of the *whole* dataset (nearest in its inputs, standardised:
:func:`torch_effort.search.nearest_neighbours`), the lower kept (an improvement: the effort falls by
more than ``improvement`` relative, or the problem had no converged label). Rounds sweep the shards in
order (Gauss-Seidel: a shard sees the labels the shards before it got in this round); a problem is
solved again only when a neighbour's label changed since it was last tried, and the rounds stop when
one changes nothing, or after ``rounds`` (a later call with more ``rounds`` goes on from there).

The output is a dataset like any other (same columns, ``SolutionDataset`` reads it); its manifest's
config is the source's with an ``exchange`` block (``m``, ``improvement``, the source
manifest's sha256), so ``generate`` does not extend it. Each shard is written atomically with the
manifest and ``_exchange.json`` (the sweep's progress: per row the step its label last changed and the
step it was last tried, per round what changed) after it, so a stopped run (``interrupt``, SIGTERM,
SIGKILL) resumes where it stopped and writes the same bytes as a run that never stopped. An improved
row's ``start`` is ``"exchange"`` and its ``start_from`` the sample whose label was its start.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_effort import models as _models
from torch_effort.datasets.format import (
    MANIFEST,
    check_manifest,
    config_difference,
    manifest_record,
    parquet_bytes,
    pyarrow,
    read_manifest,
    read_shard,
    sha256,
    shard_name,
    shard_table,
)
from torch_effort.io import write_atomic, write_json
from torch_effort.problem import ProblemBatch
from torch_effort.result import Status
from torch_effort.sampling import ProblemDistribution
from torch_effort.search import _problem_key, nearest_neighbours
from torch_effort.solvers import Solver, solve
from torch_effort.transcription import Transcription

__all__ = ["exchange_labels", "solver_from_record", "NearestLabels", "PROGRESS"]

log = logging.getLogger(__name__)

PROGRESS = "_exchange.json"
"""The sweep's progress file in the output folder (a leading ``_``: readers skip it)."""


def solver_from_record(record: Mapping[str, Any], dtype: torch.dtype = torch.float64) -> Solver:
    """The :class:`~torch_effort.Solver` a dataset's ``config.solver`` record describes: the defaults
    of ``dtype`` with every recorded field (nested method options too) set.

    Raises:
        ValueError: a field the solver does not have.
    """

    def fill(obj, rec, where):
        changes = {}
        names = {f.name: f for f in dataclasses.fields(obj)}
        for key, value in rec.items():
            if key == "method_class":
                continue
            if key not in names:
                raise ValueError(f"{where}: the solver has no field {key!r} (a record of another version?)")
            current = getattr(obj, key)
            if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
                changes[key] = fill(current, value, f"{where}.{key}")
            else:
                changes[key] = value
        return dataclasses.replace(obj, **changes)

    solver = Solver.for_dtype(dtype)
    kind = record.get("method_class")
    if kind is not None and kind != type(solver.method).__name__:
        raise ValueError(f"config.solver.method_class: expected {type(solver.method).__name__!r}, got {kind!r}")
    return fill(solver, record, "config.solver")


def _read_all(folder: Path, manifest: Mapping[str, Any]):
    """Per shard index its checked table, in the manifest's order."""
    out = {}
    for entry in manifest["shards"]:
        path = folder / entry["file"]
        if sha256(path) != entry["sha256"]:
            raise ValueError(f"{path}: sha256 differs from the manifest's (truncated or edited)")
        out[int(entry["index"])] = read_shard(path, entry, manifest)
    return out


def _column(table, name: str) -> np.ndarray:
    """A column as numpy; a fixed-size list column (coefficients) as ``(rows, width)`` float64."""
    col = table.column(name).combine_chunks()
    if pyarrow().types.is_fixed_size_list(col.type):
        width = col.type.list_size
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64).reshape(-1, width)
    return col.to_numpy(zero_copy_only=False)


def exchange_labels(
    source: str | Path,
    output: str | Path,
    *,
    m: int = 4,
    rounds: int = 2,
    improvement: float = 1e-9,
    interrupt: Any = None,
    on_shard: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Write ``output``: the dataset ``source`` with each label replaced by the lowest converged solve
    from its ``m`` nearest converged labels, in up to ``rounds`` sweeps (module docstring).

    Args:
        source: a complete or partial dataset folder (``python -m torch_effort.generate``).
        output: the folder to write (created; a folder holding an exchange of another source or with
            other options is refused; one of the same is resumed).
        m: neighbours per problem, ``>= 1``.
        rounds: sweeps at most, ``>= 1``; an output completed with fewer whose last sweep still
            changed labels goes on.
        improvement: the relative fall in effort that counts, ``>= 0``.
        interrupt: an object with ``is_set()``, checked between shards (and handed to the solves): once
            set, the shard being solved is not written and the function returns.
        on_shard: called after each written shard with ``{"round", "shard", "problems", "starts",
            "improved", "resolved", "wall_s"}``.

    Returns:
        The progress record (``_exchange.json``): ``complete``, ``rounds`` (per round its figures),
        ``m``, ``source_manifest_sha256``, ...

    Raises:
        ValueError: ``m < 1``, ``rounds < 1``, a negative ``improvement``, an output folder of another
            exchange, a source folder whose manifest or shards do not check.
    """
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"m: expected an integer >= 1, got {m!r}")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"rounds: expected an integer >= 1, got {rounds!r}")
    if not (isinstance(improvement, (int, float)) and improvement >= 0):
        raise ValueError(f"improvement: expected a number >= 0, got {improvement!r}")
    pa = pyarrow()
    source, output = Path(source), Path(output)
    if source.resolve() == output.resolve():
        raise ValueError(f"output: expected a folder other than the source {str(source)!r}")
    manifest = read_manifest(source)
    source_sha = sha256(source / MANIFEST)
    config = dict(manifest["config"])
    model = _models.from_record(config["model"])
    tr = Transcription.from_record(model, config["transcription"])
    solver = solver_from_record(config["solver"], tr.dtype)
    distribution = ProblemDistribution.from_dict(model, config["distribution"])
    # what makes the labels what they are (`rounds` is a limit: more rounds go on from the last)
    block = {"m": m, "improvement": float(improvement), "source_manifest_sha256": source_sha}
    out_config = {**config, "exchange": block}
    tables = _read_all(source, manifest)
    order = sorted(tables)
    sizes = [tables[i].num_rows for i in order]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    columns = manifest["columns"]

    output.mkdir(parents=True, exist_ok=True)
    progress_path = output / PROGRESS
    if (output / MANIFEST).exists():
        saved = read_manifest(output)
        diff = config_difference(saved.get("config"), out_config)
        if diff is not None:
            raise ValueError(f"output: {str(output)!r} holds another exchange ({diff}); use another folder")
    state = json.loads(progress_path.read_text()) if progress_path.exists() else None
    if state is not None and state.get("exchange") != block:
        raise ValueError(
            f"output: {progress_path} records another exchange ({state.get('exchange')}); use another folder"
        )
    N = int(offsets[-1])
    if state is None:
        state = {
            "exchange": block,
            "complete": False,
            "step": 0,  # shards solved so far, over all rounds: the clock of `changed` and `tried`
            "round": 1,
            "next_shard": 0,  # position in `order` of the next shard of this round
            "changed": [0] * N,  # per row the step its label last changed (0: the source's)
            "tried": [-1] * N,  # per row the step it was last solved from its neighbours
            "rounds": [],
            "entries": {},
        }
    last = state["rounds"][-1] if state["rounds"] else None
    if state["complete"] and last is not None and last["improved"] > 0 and last["round"] < rounds:
        state.update(complete=False, round=last["round"] + 1, next_shard=0)  # more rounds asked for
    # the current labels: the output's shards where written, else the source's. A shard is written
    # as a pending file, then listed in the progress file, then renamed: a run killed in between
    # leaves either the old shard (and a stale pending file) or a pending file the progress lists.
    current = {}
    for i in order:
        name = shard_name(i)
        final, pending = output / name, output / f".{name}.pending"
        entry = state["entries"].get(str(i))
        if entry is not None and sha256(final) != entry["sha256"]:
            if sha256(pending) != entry["sha256"]:
                raise ValueError(f"{final}: sha256 differs from {PROGRESS}'s (edited?); delete {output} to start again")
            os.replace(pending, final)
        pending.unlink(missing_ok=True)
        current[i] = pa.parquet.read_table(final) if entry is not None else tables[i]

    def gather(name):
        return np.concatenate([_column(current[i], name) for i in order])

    inputs_all = torch.as_tensor(np.stack([gather(c) for c in columns], axis=1), dtype=torch.float64)
    problems_all = ProblemBatch.from_columns(model, columns, inputs_all.to(tr.dtype))
    key = _problem_key(problems_all)
    status = torch.as_tensor(gather("status_code").astype(np.int64))
    coefficients = torch.as_tensor(gather("coefficients"), dtype=tr.dtype)
    effort = torch.as_tensor(gather("effort").astype(np.float64))
    sample = torch.as_tensor(gather("sample").astype(np.int64))
    changed = torch.tensor(state["changed"], dtype=torch.long)
    tried = torch.tensor(state["tried"], dtype=torch.long)

    def write_manifest():
        written = {int(k): v for k, v in state["entries"].items()}
        complete = len(written) == len(order) and bool(manifest.get("complete", False))
        wall = float(manifest.get("wall_time_s") or 0.0) + float(state.get("wall_time_s", 0.0))
        record = manifest_record(out_config, manifest["n_shards"], written, columns, wall, complete)
        if written:
            check_manifest(record, output / MANIFEST)
            write_json(output / MANIFEST, record)

    write_manifest()
    while not state["complete"]:
        if interrupt is not None and interrupt.is_set():
            break
        if state["next_shard"] == 0 and (not state["rounds"] or state["rounds"][-1]["round"] != state["round"]):
            state["rounds"].append({"round": state["round"], "problems": 0, "starts": 0, "improved": 0, "resolved": 0})
        pos = state["next_shard"]
        i = order[pos]
        lo, hi = int(offsets[pos]), int(offsets[pos + 1])
        table = current[i]
        rows = torch.arange(lo, hi)
        near = nearest_neighbours(key[rows], key, m, status == int(Status.CONVERGED), exclude=rows)
        offered = (near >= 0) & (changed[near.clamp(min=0)] > tried[rows, None])
        owner, slot = offered.nonzero(as_tuple=True)
        lender = near[owner, slot]
        t = time.perf_counter()
        figures = {"round": state["round"], "shard": i, "problems": int(torch.unique(owner).numel())}
        figures.update(starts=int(owner.numel()), improved=0, resolved=0)
        new_table = table
        if owner.numel():
            sub = problems_all.take(rows[owner].to(problems_all.start_position.device))
            sol = solve(tr, sub, initial=coefficients[lender], solver=solver, throw=False, interrupt=interrupt)
            if interrupt is not None and interrupt.is_set():
                break  # this shard is not written: a resumed run solves it again, whole
            score = torch.where(sol.converged.cpu(), sol.effort.detach().cpu().to(torch.float64), torch.inf)
            # per problem of the shard its best neighbour start (the lowest converged effort, first on ties)
            B = hi - lo
            best = torch.full((B,), torch.inf, dtype=torch.float64).scatter_reduce(0, owner, score, reduce="amin")
            hit = torch.isfinite(score) & (score == best[owner])
            first = torch.full((B,), owner.numel(), dtype=torch.long)
            first = first.scatter_reduce(0, owner[hit], torch.arange(owner.numel())[hit], reduce="amin")
            e0, ok0 = effort[lo:hi], status[lo:hi] == int(Status.CONVERGED)
            better = torch.isfinite(best) & (~ok0 | (best < e0 - improvement * e0.abs()))
            won = better.nonzero().squeeze(1)
            figures.update(improved=int(better.sum()), resolved=int((better & ~ok0).sum()))
            if won.numel():
                picks = first[won]
                label = table.column("start_strategy")[0].as_py()
                fresh = shard_table(
                    sol[picks], distribution, 0, label, ["exchange"] * won.numel(), sample[lender[picks]]
                ).to_pydict()
                data = table.to_pydict()
                for name in table.column_names:
                    if name not in ("sample", "shard"):  # the rows keep their place in the dataset
                        for j, r in enumerate(won.tolist()):
                            data[name][r] = fresh[name][j]
                new_table = pa.Table.from_pydict(data, schema=table.schema)
                changed[lo + won] = state["step"] + 1
                status[lo + won] = sol.status.cpu()[picks].to(torch.long)
                coefficients[lo + won] = sol.coefficients.detach()[picks.to(sol.coefficients.device)].to("cpu")
                effort[lo + won] = sol.effort.detach().cpu().to(torch.float64)[picks]
            tried[rows[torch.unique(owner)]] = state["step"] + 1
        data_bytes = parquet_bytes(new_table)
        name = shard_name(i)
        final, pending = output / name, output / f".{name}.pending"
        write_atomic(pending, data_bytes)
        codes = _column(new_table, "status_code").tolist()
        counts = Counter(Status(int(c)).name for c in codes)
        old = state["entries"].get(str(i)) or next(e for e in manifest["shards"] if int(e["index"]) == i)
        wall = time.perf_counter() - t
        state["entries"][str(i)] = {
            "index": i,
            "file": name,
            "rows": new_table.num_rows,
            "sha256": hashlib.sha256(data_bytes).hexdigest(),
            "bytes": len(data_bytes),
            "status_counts": {st.name: counts[st.name] for st in Status if counts[st.name]},
            "solve_wall_time_s": float(old["solve_wall_time_s"]) + wall,
            "wall_time_s": float(old["wall_time_s"]) + wall,
        }
        summary = state["rounds"][-1]
        for k in ("problems", "starts", "improved", "resolved"):
            summary[k] += figures[k]
        state["step"] += 1
        state["next_shard"] = pos + 1
        if state["next_shard"] == len(order):
            done = summary["improved"] == 0 or state["round"] >= rounds
            state["complete"] = done
            state["next_shard"] = 0
            state["round"] += 0 if done else 1
        state["changed"], state["tried"] = changed.tolist(), tried.tolist()
        state["wall_time_s"] = float(state.get("wall_time_s", 0.0)) + wall
        write_json(progress_path, state)
        os.replace(pending, final)
        current[i] = pa.parquet.read_table(final)
        write_manifest()
        figures["wall_s"] = wall
        log.info(
            "exchange round %d, shard %d (%d/%d): %d problems from %d neighbours' labels, %d improved, %d resolved, "
            "%.1f s",
            figures["round"],
            i,
            pos + 1,
            len(order),
            figures["problems"],
            figures["starts"],
            figures["improved"],
            figures["resolved"],
            wall,
        )
        if on_shard is not None:
            on_shard(figures)
    return state


class NearestLabels:
    """Starts for new problems from a dataset's labels: per problem the coefficients of the ``m``
    nearest converged labels (nearest in the problems' boundary values, times and parameters,
    standardised by the dataset's spread: :func:`torch_effort.search.nearest_neighbours`).

    ``te.MultiStart(k=0).search(tr, problems, NearestLabels(folder).starts(tr, problems))`` solves
    each problem from its zero start and those labels in one batch, the lowest converged kept (its
    zero start is an element of that batch, not the cold solve itself: keep the lower of it and
    ``te.solve`` where the result must never be worse than cold); the surrogate's
    ``HypothesisStart(surrogate, labels=NearestLabels(folder))`` solves them beside its hypotheses.

    Args:
        dataset: a dataset folder or a :class:`~torch_effort.datasets.SolutionDataset`.
        m: labels per problem, ``>= 1``.
        max_dense_residual: leave out labels whose dense ``max |A_p|`` between the nodes exceeds this
            (``None``: keep every converged label).

    Raises:
        ValueError: ``m < 1``; a dataset without converged labels; at :meth:`starts`, a transcription
            or model other than the dataset's.
    """

    def __init__(self, dataset: Any, m: int = 4, *, max_dense_residual: float | None = None) -> None:
        from torch_effort.datasets.reading import SolutionDataset

        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise ValueError(f"m: expected an integer >= 1, got {m!r}")
        data = dataset if isinstance(dataset, SolutionDataset) else SolutionDataset(dataset)
        config = data.manifest["config"]
        self.model = _models.from_record(config["model"])
        self.transcription_record = config["transcription"]
        self.m = m
        self.max_dense_residual = max_dense_residual
        tr = Transcription.from_record(self.model, self.transcription_record)
        pool = ProblemBatch.from_columns(self.model, data.input_names, data.inputs.to(tr.dtype))
        ok = data.status == int(Status.CONVERGED)
        if max_dense_residual is not None:
            from torch_effort.verification import dense_residual_of

            ok &= dense_residual_of(tr, pool, data.coefficients.to(tr.dtype)) <= max_dense_residual
        if not bool(ok.any()):
            raise ValueError("dataset: expected converged labels (below max_dense_residual), found none")
        self.key = _problem_key(pool)[ok]
        self.coefficients = data.coefficients[ok].to(tr.dtype)
        self.sample = data.sample[ok]

    def describe(self) -> dict[str, Any]:
        """JSON-ready: what lends the starts (for a strategy's ``describe()``)."""
        return {
            "kind": "nearest_labels",
            "m": self.m,
            "labels": int(self.coefficients.shape[0]),
            "max_dense_residual": self.max_dense_residual,
        }

    def neighbours(self, problems: ProblemBatch) -> torch.Tensor:
        """``(B, m)`` rows of the kept labels, nearest first."""
        eligible = torch.ones(self.key.shape[0], dtype=torch.bool)
        return nearest_neighbours(_problem_key(problems), self.key, self.m, eligible)

    def starts(self, transcription: Transcription, problems: ProblemBatch) -> torch.Tensor:
        """``(B, m', n)`` the labels' coefficients (``m' = min(m, labels)``), for ``problems`` of
        ``transcription``.

        Raises:
            ValueError: ``transcription`` or the problems' model is not the dataset's.
        """
        if transcription.record() != self.transcription_record:
            raise ValueError(
                f"transcription: expected the dataset's ({self.transcription_record}), got {transcription.record()}"
            )
        model = problems.model
        if type(model) is not type(self.model) or model.describe() != self.model.describe():
            raise ValueError(
                f"problems: expected problems of the dataset's {self.model.describe()}, got {model.describe()}"
            )
        near = self.neighbours(problems)
        near = near[:, : int((near >= 0).sum(dim=1).min())] if near.numel() else near
        return self.coefficients[near].to(transcription.device)
