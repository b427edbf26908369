"""Progress (issue 12 item 5, issue 10 item 6): the solver's per-pass te.Progress, the bar and log
reporters, the entry points' ``progress=`` option, and generation's closing summary table."""

from __future__ import annotations

import io
import logging
import math

import pytest
import torch

import torch_effort as te
from torch_effort.datasets import generate, summary_table
from torch_effort.progress import GenerationProgress, SolveProgress, format_duration, resolve_mode


@pytest.fixture(scope="module")
def toy2_shard(toy2_small_transcription, toy2_distribution):
    """``(transcription, distribution, 12 of its problems)``: conftest's quick toy-2 transcription and family."""
    return toy2_small_transcription, toy2_distribution, toy2_distribution.shard(0, 12, 0)


def test_the_callback_gets_the_solves_progress(toy2_shard):
    tr, _, pb = toy2_shard
    seen: list[te.Progress] = []
    sol = te.solve(tr, pb, throw=False, callback=seen.append)
    assert [p.iteration for p in seen] == list(range(1, len(seen) + 1))
    assert all(p.batch_size == 12 and p.running + p.converged + p.failed == 12 for p in seen)
    assert all(a.done <= b.done and a.elapsed_s <= b.elapsed_s for a, b in zip(seen, seen[1:]))
    last = seen[-1]
    assert last.running == 0 and math.isnan(last.worst_violation)
    assert last.converged == int((sol.status == te.Status.CONVERGED).sum()) == 12
    assert len(seen) == int(sol.iterations.max()) + 1  # the last pass evaluates the final iterates
    # pass 1 evaluates every element at its start (then steps it): the worst violation there is that
    # of a solve stopped at the start
    start = te.solve(tr, pb, throw=False, solver=te.Solver(max_iterations=0))
    assert seen[0].running == 12 and seen[0].worst_violation == float(start.constraint_violation.max()) > 1e-3


def test_the_progress_has_every_elements_effort_and_violation(toy2_shard):
    """Per pass the (B,) effort and max |C| of each element at its last evaluation: at the first pass
    those of the starts, at the last those of the solution."""
    tr, _, pb = toy2_shard
    trace = []
    sol = te.solve(tr, pb, callback=lambda p: trace.append((p.effort.clone(), p.violation.clone(), p.status.clone())))
    start = te.solve(tr, pb, throw=False, solver=te.Solver(max_iterations=0))
    assert torch.equal(trace[0][1], start.constraint_violation) and torch.equal(trace[0][0], start.effort)
    effort, violation, status = trace[-1]
    assert torch.equal(status, sol.status)
    assert torch.allclose(effort, sol.effort, rtol=1e-12, atol=0) and torch.equal(violation, sol.constraint_violation)
    assert any(not torch.equal(a[0], b[0]) for a, b in zip(trace, trace[1:]))  # it moves between passes


def test_an_old_two_argument_callback_gets_passes_and_status(toy2_shard):
    tr, _, pb = toy2_shard
    calls = []
    te.solve(tr, pb, callback=lambda passes, status: calls.append((passes, status.clone())))
    assert [c[0] for c in calls] == list(range(1, len(calls) + 1))
    assert torch.equal(calls[-1][1], torch.full((12,), int(te.Status.CONVERGED)))


def test_a_callback_of_three_arguments_is_refused(toy2_shard):
    tr, _, pb = toy2_shard
    with pytest.raises(ValueError, match=r"callback: expected a callable callback\(progress\)"):
        te.solve(tr, pb, callback=lambda a, b, c: None)


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_auto_is_a_bar_on_a_terminal_and_log_lines_elsewhere():
    assert resolve_mode("auto", Terminal()) == "bar"
    assert resolve_mode("auto", io.StringIO()) == "log"
    assert resolve_mode("none", Terminal()) == "none"
    with pytest.raises(ValueError, match=r"progress: expected one of \['auto', 'bar', 'log', 'none'\], got 'fancy'"):
        resolve_mode("fancy")


def test_the_solve_bar_counts_the_elements(toy2_shard):
    tr, _, pb = toy2_shard
    stream = Terminal()
    with SolveProgress("auto", stream=stream) as progress:
        te.solve(tr, pb, callback=progress)
    text = stream.getvalue()
    assert "solve: 100%" in text and "12/12" in text and "converged 12, failed 0" in text


def test_solve_log_lines_come_every_so_often(toy2_shard, caplog):
    tr, _, pb = toy2_shard
    logger = logging.getLogger("test_progress")
    with caplog.at_level(logging.INFO, logger="test_progress"):
        te.solve(tr, pb, callback=SolveProgress("log", logger=logger, every=3600))
    (line,) = [r.getMessage() for r in caplog.records]  # only the first pass within the hour
    assert line.startswith("iteration 1: RUNNING 12; worst violation ")
    with caplog.at_level(logging.INFO, logger="test_progress"):
        te.solve(tr, pb, callback=SolveProgress("none", logger=logger))
    assert len(caplog.records) == 1


def test_generation_bar_and_log_lines(toy2_shard, tmp_path, caplog):
    tr, dist, _ = toy2_shard
    stream = Terminal()
    report = GenerationProgress("bar", stream=stream)
    manifest = generate(tmp_path / "bar", tr, dist, 4, 3, 0, progress=report)
    assert (report.shards, report.problems, report.converged) == (3, 12, 12) and report.n_shards == 3
    text = stream.getvalue()
    assert "generate: 100%" in text and "12/12" in text and "shards 3/3, converged 100.0%" in text
    with caplog.at_level(logging.INFO, logger="torch_effort.datasets"):
        generate(tmp_path / "log", tr, dist, 4, 3, 0, progress="log")
    lines = [r.getMessage() for r in caplog.records if "ETA" in r.getMessage()]
    assert lines[0].startswith("shard-00000.parquet: shards 1/3, problems 4/12, converged 4 (100.0%)")
    assert lines[-1].startswith("shard-00002.parquet: shards 3/3, problems 12/12, converged 12 (100.0%)")
    assert lines[-1].endswith("ETA 0 s")
    with pytest.raises(ValueError, match="progress: expected one of"):
        generate(tmp_path / "bad", tr, dist, 4, 3, 0, progress="loud")
    assert manifest["complete"]


def test_the_summary_table(toy2_shard, tmp_path):
    tr, dist, _ = toy2_shard
    report = GenerationProgress("none")
    manifest = generate(tmp_path, tr, dist, 4, 2, 0, progress=report)
    disk = sum(s["bytes"] for s in manifest["shards"])
    lines = summary_table(manifest, report).splitlines()
    assert lines[0].split() == ["shards", "problems", "converged", "problems/s", "time", "disk"]
    run, dataset = lines[2].split(), lines[3].split()
    assert run[:5] == ["this", "run", "2", "8", "8"] and float(run[6]) == pytest.approx(8 / report.elapsed_s, rel=0.05)
    assert dataset[:5] == ["dataset", "2/2", "8", "8", "(100.0%)"]
    assert f"({disk / 8:.0f} B/problem)" in lines[3] and f"{disk / 1e3:.1f} kB" in lines[3]
    assert summary_table(manifest).splitlines()[2].startswith("dataset")


@pytest.mark.parametrize(
    "seconds, text",
    [(4.4, "4 s"), (200, "3 min 20 s"), (5 * 3600 + 7 * 60, "5 h 07 min"), (2 * 86400 + 4 * 3600, "2 d 04 h")],
)
def test_format_duration(seconds, text):
    assert format_duration(seconds) == text
    assert format_duration(math.inf) == "?"
