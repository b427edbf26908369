"""Stopping a solve early: an interrupt request (an Event the caller sets, or a KeyboardInterrupt)
and the solver's time limit. The batch is never lost: running elements get ``INTERRUPTED`` or
``TIME_LIMIT`` with the iterate they reached, and converged ones keep their status."""

from __future__ import annotations

import threading

import pytest
import torch
from problems import toy2_family

import torch_effort as te

TORCH_JIT_WARNING = "`torch.jit.script` is deprecated"
pytestmark = pytest.mark.filterwarnings(f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning")


def toy2(n_active_modes=4):
    return te.Transcription(te.models.SpringMasses(), n_active_modes)


def test_an_interrupt_request_stops_at_the_next_iteration():
    tr, pb = toy2(), toy2_family(16, seed=1)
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
    tr, pb = toy2(), toy2_family(8, seed=2)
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
    tr, pb = toy2(), toy2_family(8, seed=2)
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
    tr, pb = toy2(2), toy2_family(1)
    with pytest.raises(ValueError, match="interrupt: expected an object with is_set.. .e.g. a threading.Event., got"):
        te.solve(tr, pb, interrupt=True)
    with pytest.raises(ValueError, match="callback: expected a callable"):
        te.solve(tr, pb, callback=3)
