"""Lending a dataset's labels between its problems (torch_effort.datasets.exchange_labels)."""

from __future__ import annotations

import dataclasses
import json

import pyarrow.parquet as pq
import pytest
import torch

import torch_effort as te
from torch_effort.datasets import SolutionDataset, generate, read_manifest
from torch_effort.datasets.exchange import PROGRESS, exchange_labels, solver_from_record


@pytest.fixture
def capped_dataset(toy2_small_transcription, toy2_distribution, tmp_path):
    """Toy 2 (N_a = 4), 3 shards of 4, solved from zero under a cap of 4 iterations: some problems
    stop at the cap (they need 5), the others converge (7 of 12 here)."""
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=4)
    folder = tmp_path / "source"
    generate(folder, toy2_small_transcription, toy2_distribution, shard_size=4, n_shards=3, seed=3, solver=solver)
    return folder, solver


def shard_bytes(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("shard-*.parquet"))}


@pytest.mark.slow
def test_exchange_resolves_problems_from_their_neighbours_labels(capped_dataset, toy2_small_transcription, tmp_path):
    source, solver = capped_dataset
    before = SolutionDataset(source, converged_only=False)
    failed = before.status != int(te.Status.CONVERGED)
    assert 0 < int(failed.sum()) < len(before)  # the case is a mix
    state = exchange_labels(source, tmp_path / "out", m=2, rounds=3)
    after = SolutionDataset(tmp_path / "out", converged_only=False)
    assert state["complete"] and len(after) == len(before)
    assert torch.equal(after.sample, before.sample) and torch.equal(after.inputs, before.inputs)
    resolved = sum(r["resolved"] for r in state["rounds"])
    assert resolved >= 1  # from a neighbour's label some capped problems converge within the cap (2 of 5 here)
    ok_before, ok_after = before.status == 0, after.status == 0
    assert int(ok_after.sum()) == int(ok_before.sum()) + resolved and bool(ok_after[ok_before].all())
    # the converged labels had nothing lower to gain (toy 2 has one minimum), the others that stayed
    # capped nothing to take: kept, value for value
    changed = ok_after & ~ok_before
    assert torch.equal(after.coefficients[~changed], before.coefficients[~changed])
    assert torch.equal(after.effort[~changed], before.effort[~changed])
    # an exchanged row is the solve of its problem from the label of its start_from sample
    table = pq.read_table(tmp_path / "out")
    start, start_from = table.column("start").to_pylist(), table.column("start_from").to_pylist()
    model, tr = toy2_small_transcription.model, toy2_small_transcription
    for r in changed.nonzero().squeeze(1).tolist():
        assert start[r] == "exchange" and start_from[r] >= 0 and start_from[r] != int(after.sample[r])
        lender = int((before.sample == start_from[r]).nonzero())
        assert bool(ok_before[lender])
        pb = te.ProblemBatch.from_columns(model, before.input_names, before.inputs[[r]])
        again = te.solve(tr, pb, initial=before.coefficients[[lender]], solver=solver)
        assert again.effort.item() == pytest.approx(float(after.effort[r]), rel=1e-12)
    assert all(start[r] != "exchange" for r in (~changed).nonzero().squeeze(1).tolist())
    manifest = read_manifest(tmp_path / "out")
    assert manifest["config"]["exchange"]["m"] == 2 and manifest["totals"]["CONVERGED"] == int(ok_after.sum())
    assert manifest["config"]["solver"] == read_manifest(source)["config"]["solver"]
    assert solver_from_record(manifest["config"]["solver"]) == solver
    # run again: complete, nothing solved, nothing rewritten
    again_state = exchange_labels(source, tmp_path / "out", m=2, rounds=3)
    assert again_state["step"] == state["step"]
    # one round, then two more asked for: the same bytes as three at once
    exchange_labels(source, tmp_path / "one", m=2, rounds=1)
    assert len(exchange_labels(source, tmp_path / "one", m=2, rounds=3)["rounds"]) == len(state["rounds"])
    assert shard_bytes(tmp_path / "one") == shard_bytes(tmp_path / "out")


@pytest.mark.slow
def test_an_interrupted_exchange_resumes_to_the_same_bytes(capped_dataset, tmp_path):
    import threading

    source, _ = capped_dataset
    clean = tmp_path / "clean"
    exchange_labels(source, clean, m=2, rounds=2)
    cut = tmp_path / "cut"
    stop = threading.Event()
    state = exchange_labels(source, cut, m=2, rounds=2, interrupt=stop, on_shard=lambda figures: stop.set())
    assert not state["complete"] and state["step"] == 1 and len(shard_bytes(cut)) == 1
    # what a kill between writing a shard and listing it leaves: a pending file, not listed
    (cut / ".shard-00001.parquet.pending").write_bytes(b"PAR1 half a shard")
    exchange_labels(source, cut, m=2, rounds=2)
    assert shard_bytes(cut) == shard_bytes(clean)

    def listed(folder):  # the manifest's shards less their wall times
        return [{k: v for k, v in e.items() if not k.endswith("wall_time_s")} for e in read_manifest(folder)["shards"]]

    assert listed(cut) == listed(clean) and read_manifest(cut)["config"] == read_manifest(clean)["config"]
    progress = json.loads((cut / PROGRESS).read_text())
    assert progress["rounds"] == json.loads((clean / PROGRESS).read_text())["rounds"]
    assert not list(cut.glob(".*.pending"))


def test_exchange_refusals(capped_dataset, tmp_path):
    source, _ = capped_dataset
    bad = (({"m": 0}, "m: expected"), ({"rounds": 0}, "rounds: expected"), ({"improvement": -1}, "improvement"))
    for kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            exchange_labels(source, tmp_path / "x", **kwargs)
    with pytest.raises(ValueError, match="output: expected a folder other than the source"):
        exchange_labels(source, source)
    stop = __import__("threading").Event()
    stop.set()
    exchange_labels(source, tmp_path / "y", m=2, interrupt=stop)  # nothing solved, the exchange recorded
    exchange_labels(source, tmp_path / "y", m=2, rounds=1)
    with pytest.raises(ValueError, match="another exchange"):
        exchange_labels(source, tmp_path / "y", m=3)


def test_nearest_labels_are_the_closest_converged_rows(capped_dataset, toy2_small_transcription, toy2_distribution):
    from torch_effort.datasets import NearestLabels

    source, solver = capped_dataset
    data = SolutionDataset(source, converged_only=False)
    labels = NearestLabels(source, m=2)
    problems = toy2_distribution.sample(5, seed=99)
    starts = labels.starts(toy2_small_transcription, problems)
    assert starts.shape == (5, 2, toy2_small_transcription.n_variables)
    # by hand: standardised distances to every converged row
    ok = data.status == 0
    pool = te.ProblemBatch.from_columns(toy2_small_transcription.model, data.input_names, data.inputs)
    X, Y = te.search._problem_key(problems), te.search._problem_key(pool)[ok]
    spread = Y.std(dim=0)
    keep = spread > 0
    d = torch.cdist(X[:, keep] / spread[keep], Y[:, keep] / spread[keep])
    torch.testing.assert_close(starts, data.coefficients[ok][d.argsort(dim=1)[:, :2]], rtol=0, atol=0)
    assert labels.describe() == {"kind": "nearest_labels", "m": 2, "labels": int(ok.sum()), "max_dense_residual": None}
    # solved from them and zero: never worse than cold, converged where the cold solve is capped
    found = te.MultiStart(k=0).search(toy2_small_transcription, problems, starts, solver=solver, throw=False)
    cold = te.solve(toy2_small_transcription, problems, solver=solver, throw=False)
    assert int(found.solution.converged.sum()) >= int(cold.converged.sum())
    with pytest.raises(ValueError, match="m: expected"):
        NearestLabels(source, m=0)
    with pytest.raises(ValueError, match="transcription: expected the dataset's"):
        labels.starts(te.Transcription(toy2_small_transcription.model, 5), problems)


def test_a_shard_searched_by_neighbour_exchange_records_whose_label_started_a_row(
    toy2_small_transcription, toy2_distribution
):
    """te.datasets.solve_shard with NeighbourExchange (search=neighbour_exchange): the rows a
    neighbour's solution produced are labelled ``exchange`` and their ``start_from`` is that
    neighbour's sample (the shard's first sample plus its row)."""
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=4)
    problems = toy2_distribution.shard(0, 12, 3)
    strategy = te.search.NeighbourExchange(m=2, rounds=2)
    solution, start, start_from = te.datasets.solve_shard(
        toy2_small_transcription, problems, solver, strategy, first_sample=100
    )
    cold = te.solve(toy2_small_transcription, problems, solver=solver, throw=False)
    exchanged = [r for r, label in enumerate(start) if label == "exchange"]
    assert exchanged and all(not bool(cold.converged[r]) for r in exchanged)  # the capped ones it resolved
    assert int(solution.converged.sum()) == int(cold.converged.sum()) + len(exchanged)
    for r in range(12):
        if r in exchanged:
            parent = int(start_from[r]) - 100
            assert 0 <= parent < 12 and parent != r and bool(cold.converged[parent])
            again = te.solve(
                toy2_small_transcription,
                problems.take(torch.tensor([r])),
                solver=solver,
                initial=solution.coefficients[[parent]],
            )
            assert again.effort.item() == pytest.approx(float(solution.effort[r]), rel=1e-9)
        else:
            assert start[r] == "zero" and int(start_from[r]) == -1
