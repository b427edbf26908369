"""Stopping a solve early: an interrupt request (an Event the caller sets, or a KeyboardInterrupt)
and the solver's time limit. The batch is never lost: running elements get ``INTERRUPTED`` or
``TIME_LIMIT`` with the iterate they reached, and converged ones keep their status."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch
from problems import toy2_family

import torch_effort as te

TORCH_JIT_WARNING = "`torch.jit.script` is deprecated"
pytestmark = pytest.mark.filterwarnings(f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning")


def _toy2_transcription(n_active_modes=4):
    """A toy-2 transcription (quick: ``N_a = 4`` by default)."""
    return te.Transcription(te.models.SpringMasses(), n_active_modes)


@pytest.mark.slow
def test_an_interrupt_request_stops_at_the_next_iteration():
    tr, pb = _toy2_transcription(), toy2_family(16, seed=1)
    full = te.solve(tr, pb, throw=False)
    iterations = full.iterations.tolist()
    assert bool(full.converged.all()) and min(iterations) < max(iterations)  # a mix, to stop in between
    stop_after = min(iterations)
    event, passes = threading.Event(), []

    def callback(done, status):
        passes.append(done)
        if done == stop_after:
            event.set()

    sol = te.solve(tr, pb, throw=False, interrupt=event, callback=callback)
    # the next pass evaluates every running element at its iterate, and none takes a step
    assert passes == list(range(1, stop_after + 2))
    status = sol.statuses()
    assert set(status) == {te.Status.CONVERGED, te.Status.INTERRUPTED}
    for i, s in enumerate(status):
        if iterations[i] <= stop_after:  # converged by then: the same result as the full solve
            assert s == te.Status.CONVERGED
            torch.testing.assert_close(sol.coefficients[i], full.coefficients[i], rtol=0, atol=0)
            assert sol.effort[i] == full.effort[i]
        else:  # the iterate reached is kept, with its own figures
            assert s == te.Status.INTERRUPTED and sol.iterations[i] == stop_after
    # the figures of an interrupted element are those of its iterate: as if stopped by the iteration limit
    limited = te.solve(tr, pb, throw=False, solver=te.Solver(max_iterations=stop_after))
    stopped = sol.status == te.Status.INTERRUPTED
    for name in ("coefficients", "effort", "constraint_violation", "stationarity"):
        torch.testing.assert_close(getattr(sol, name)[stopped], getattr(limited, name)[stopped], rtol=0, atol=0)
    with pytest.raises(te.SolveError, match="INTERRUPTED") as caught:
        te.solve(tr, pb, interrupt=event)  # already set: no step at all
    assert caught.value.solution.statuses() == [te.Status.INTERRUPTED] * 16
    assert caught.value.solution.iterations.tolist() == [0] * 16


def test_a_keyboard_interrupt_keeps_the_batch():
    # Ctrl-C (in a notebook, or a script) inside an iteration: that iteration is discarded, the
    # batch is returned on SolveInterrupted (a KeyboardInterrupt, so a script still stops)
    tr, pb = _toy2_transcription(), toy2_family(8, seed=2)
    calls = []
    real = tr.derivatives

    def derivatives(data, x):
        calls.append(1)
        if len(calls) == 3:  # inside the third iteration, after two full ones
            raise KeyboardInterrupt
        return real(data, x)

    tr.derivatives = derivatives
    with pytest.raises(te.SolveInterrupted) as caught:
        te.solve(tr, pb, throw=False)
    assert isinstance(caught.value, KeyboardInterrupt)
    sol = caught.value.solution
    assert sol.statuses() == [te.Status.INTERRUPTED] * 8
    assert sol.iterations.tolist() == [2] * 8  # the interrupted third iteration left no trace
    tr.derivatives = real
    two = te.solve(tr, pb, throw=False, solver=te.Solver(max_iterations=2))
    for name in ("coefficients", "effort", "constraint_violation", "stationarity"):
        torch.testing.assert_close(getattr(sol, name), getattr(two, name), rtol=0, atol=0)


def test_time_limit():
    tr, pb = _toy2_transcription(), toy2_family(8, seed=2)
    clock = {"now": 0.0}
    solver = te.Solver(time_limit=10.0)
    with pytest.MonkeyPatch.context() as mp:
        # a fake clock: every pass of the loop takes 4 s, so the limit falls after the third pass
        mp.setattr("torch_effort.solvers.loop.time.perf_counter", lambda: clock["now"])
        sol = te.solve(tr, pb, throw=False, solver=solver, callback=lambda *_: clock.update(now=clock["now"] + 4))
    assert sol.statuses() == [te.Status.TIME_LIMIT] * 8 and sol.iterations.tolist() == [3] * 8
    assert "time limit" in sol.reason(te.Status.TIME_LIMIT)
    assert te.Solver().time_limit is None
    assert bool(te.solve(tr, pb, solver=te.Solver(time_limit=600.0)).converged.all())


@pytest.mark.parametrize("value", [0, -1.0, float("nan"), "10", True])
def test_time_limit_is_checked(value):
    with pytest.raises(ValueError, match=f"Solver.time_limit: expected None or a number > 0 .seconds., got {value!r}"):
        te.Solver(time_limit=value)


def test_interrupt_and_callback_are_checked():
    tr, pb = _toy2_transcription(2), toy2_family(1)
    with pytest.raises(ValueError, match="interrupt: expected an object with is_set.. .e.g. a threading.Event., got"):
        te.solve(tr, pb, interrupt=True)
    with pytest.raises(ValueError, match="callback: expected a callable"):
        te.solve(tr, pb, callback=3)


# ---- the command line, with real signals -----------------------------------------------------------
REPO = Path(__file__).resolve().parents[1]
SLOW_BATCH = ["+experiment=toy2_batch", "problem.batch_size=256"]  # about 10 iterations of a few 0.1 s


class Job:
    """``python -m torch_effort ...`` in a subprocess whose output lines are collected as they come."""

    def __init__(self, cwd: Path, *overrides: str) -> None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
        cmd = [sys.executable, "-W", f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning", "-m", "torch_effort"]
        self.proc = subprocess.Popen(
            [*cmd, *overrides], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True)
        self._reader.start()

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_for(self, text: str, timeout: float = 300.0) -> None:
        deadline = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"no line with {text!r} (exit code {self.proc.poll()}):\n{self.output[-3000:]}")
            time.sleep(0.02)

    def signal_and_wait(self, signum: int) -> float:
        """Send ``signum``; the seconds until the process exits."""
        sent = time.monotonic()
        self.proc.send_signal(signum)
        self.proc.wait(timeout=120)
        return time.monotonic() - sent

    def finish(self) -> int:
        code = self.proc.wait(timeout=600)
        self._reader.join(timeout=10)
        return code

    def close(self) -> None:
        if self.proc.poll() is None:  # a test that failed early: do not leave it running
            self.proc.kill()
            self.proc.wait(timeout=60)
        self._reader.join(timeout=10)
        self.proc.stdout.close()


@pytest.fixture
def start(tmp_path):
    started = []

    def start(*overrides):
        started.append(Job(tmp_path, *overrides))
        return started[-1]

    yield start
    for job in started:
        job.close()


def load_results(directory: Path) -> dict:
    return json.loads((directory / "results.json").read_text(), parse_constant=pytest.fail)


def check_interrupted(directory: Path) -> None:
    results = load_results(directory)
    statuses = [p["status"] for p in results["problems"]]
    assert results["run"]["complete"] is False
    assert "INTERRUPTED" in statuses and set(statuses) <= {"INTERRUPTED", "CONVERGED"}, statuses
    saved = torch.load(directory / "coefficients.pt")
    assert saved["coefficients"].shape == (256, 110)
    assert saved["status"].tolist() == [int(te.Status[s]) for s in statuses]
    assert saved["coefficients"][0].tolist() == results["problems"][0]["coefficients"]


@pytest.mark.slow
def test_sigint_saves_the_batch_and_exits_130(tmp_path, start):
    out = tmp_path / "out"
    job = start(*SLOW_BATCH, f"hydra.run.dir={out}")
    job.wait_for("iteration 1:")  # it is iterating
    seconds = job.signal_and_wait(signal.SIGINT)
    assert job.finish() == 130, job.output[-3000:]
    assert seconds < 20, seconds  # measured 2.1-2.6 s on 2 shared cores, ~1.7 s of it the interpreter's exit
    check_interrupted(out)
    assert "stopped by SIGINT" in job.output and "Traceback" not in job.output


@pytest.mark.slow
def test_sigterm_ends_a_multirun_and_resume_redoes_only_unfinished_jobs(tmp_path, start):
    # three jobs, the middle one slow: SIGTERM during it saves it and ends the sweep
    sweep = tmp_path / "sweep"
    jobs = [*SLOW_BATCH, "transcription.n_active_modes=10", "problem.batch_size=2,256,3", f"hydra.sweep.dir={sweep}"]
    job = start("-m", *jobs)
    job.wait_for("256 problem(s)")
    job.wait_for("iteration 1: RUNNING 256")
    job.signal_and_wait(signal.SIGTERM)
    assert job.finish() == 143, job.output[-3000:]
    assert load_results(sweep / "0")["run"]["complete"] is True
    check_interrupted(sweep / "1")
    assert not (sweep / "2").exists()  # the sweep stopped after the interrupted job
    first = (sweep / "0" / "results.json").stat().st_mtime_ns

    job = start("-m", *jobs, "resume=true")
    assert job.finish() == 0, job.output[-3000:]
    assert job.output.count("not solved again") == 1 and "is incomplete (an interrupted job); solving" in job.output
    assert (sweep / "0" / "results.json").stat().st_mtime_ns == first  # job 0 was not redone
    for i, size in enumerate((2, 256, 3)):
        results = load_results(sweep / str(i))
        assert results["run"]["complete"] is True and results["run"]["batch_size"] == size
        assert all(p["status"] == "CONVERGED" for p in results["problems"])


@pytest.mark.slow
def test_sigterm_stops_a_search_and_saves_its_best_so_far(tmp_path, start):
    # a continuation over the spring constant k: every round is a solve, and the signal reaches the one running
    out = tmp_path / "out"
    search = ["search=continuation", "search.field=parameters.k", "search.start=0.2", "search.step=0.1"]
    job = start(*SLOW_BATCH, *search, "search.grow=1.0", f"hydra.run.dir={out}")
    job.wait_for("continuation round 1:")  # the first solve and one round are done: the next round is solving
    seconds = job.signal_and_wait(signal.SIGTERM)
    assert job.finish() == 143, job.output[-3000:]
    assert seconds < 20, seconds
    assert "stopped by SIGTERM" in job.output and "Traceback" not in job.output
    results = load_results(out)
    assert results["run"]["complete"] is False and results["search"]["interrupted"] is True
    statuses = [p["status"] for p in results["problems"]]
    assert len(statuses) == 256 and set(statuses) <= {"INTERRUPTED", "CONVERGED"} and "INTERRUPTED" in statuses
    searched = results["search"]["problems"]
    assert [p["status"] for p in searched] == statuses
    assert all(p["interrupted"] for p, s in zip(searched, statuses) if s == "INTERRUPTED")
    rows = (out / "search.csv").read_text().splitlines()
    assert len(rows) == 257 and rows[0].startswith("element,t0,t1,duration,status")
    saved = torch.load(out / "coefficients.pt")
    assert saved["status"].tolist() == [int(te.Status[s]) for s in statuses]
