"""The one trajectory evaluator (Transcription.states_at / evaluate, shared or per-element times), and
the prepared problem data a Solution carries, which verification and evaluation reuse."""

from __future__ import annotations

import dataclasses

import problems
import pytest
import torch

import torch_effort as te
from torch_effort.verification import dense_residual, node_violation, resimulate_passive, verify


@pytest.fixture(scope="module")
def family():
    """Three toy-2 problems with different durations, small transcription (fast)."""
    pb = problems.toy2_family(3, seed=4)
    return te.solve(te.Transcription(pb.model, 4, 16), pb)


def _per_element_times(B, N, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, N, generator=g, dtype=torch.float64).sort(dim=1).values


@pytest.mark.parametrize("limits", [None, {"alpha": (-2.0, 2.5)}], ids=["plain", "joint-limits"])
def test_per_element_times_equal_single_element_evaluations(limits):
    model = te.models.LazyMonkey()
    tr = te.Transcription(model, 3, 9, joint_limits=limits)
    B = 4
    g = torch.Generator().manual_seed(3)
    start = 0.3 * torch.randn(B, 2, generator=g, dtype=torch.float64)
    pb = te.ProblemBatch(model, start, start + 0.2, t0=0.0, t1=torch.tensor([1.0, 2.0, 3.0, 4.0]))
    data = tr.prepare(pb)
    x = 0.1 * torch.randn(B, tr.n_variables, generator=g, dtype=torch.float64)
    s = _per_element_times(B, 6, seed=5)
    states = tr.states_at(data, x, s)
    quantities = tr.evaluate(data, x, s)
    assert states.shape == (B, 6, 3, model.n_coordinates)
    for b in range(B):
        row = torch.tensor([b])
        torch.testing.assert_close(states[b], tr.states_at(data.take(row), x[row], s[b])[0], rtol=1e-13, atol=1e-13)
        single = tr.evaluate(data.take(row), x[row], s[b])
        for name, value in quantities.items():
            torch.testing.assert_close(value[b], single[name][0], rtol=1e-13, atol=1e-13, msg=name)
    # the same times in every row give the shared-times result
    shared = tr.states_at(data, x, s[0])
    torch.testing.assert_close(tr.states_at(data, x, s[:1].expand(B, -1)), shared, rtol=1e-13, atol=1e-13)


def test_states_at_rejects_bad_time_shapes(family):
    tr, data, x = family.transcription, family.data, family.coefficients
    with pytest.raises(ValueError, match=r"expected shape \(N,\) or \(3, N\)"):
        tr.states_at(data, x, torch.zeros(2, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match="expected shape"):
        tr.evaluate(data, x, torch.zeros(3, 5, 1, dtype=torch.float64))


def test_solution_evaluate_takes_per_element_times_in_one_pass(family, monkeypatch):
    """(B, N) physical times: one batched evaluation, equal to each element's own evaluation."""
    tr = family.transcription
    times = family.problems.t0[:, None] + family.problems.duration[:, None] * _per_element_times(3, 7, seed=6)
    calls = []
    evaluate = tr.evaluate
    monkeypatch.setattr(tr, "evaluate", lambda *args: calls.append(1) or evaluate(*args))
    out = family.evaluate(times)
    assert len(calls) == 1
    monkeypatch.undo()
    for b in range(family.batch_size):
        single = family[b].evaluate(times[b])
        for name, value in out.items():
            torch.testing.assert_close(value[b], single[name][0], rtol=1e-13, atol=1e-13, msg=name)


def test_indexing_keeps_the_prepared_data(family):
    tr = family.transcription
    for index in (1, [2, 0], slice(1, 3)):
        sub = family[index]
        fresh = tr.prepare(sub.problems)
        for name in ("duration", "scales", "boundary", "base_effort", "base_constraint"):
            torch.testing.assert_close(getattr(sub.data, name), getattr(fresh, name), rtol=0, atol=0, msg=name)
        assert sub.data.parameters.keys() == fresh.parameters.keys()
        for name, value in fresh.parameters.items():
            torch.testing.assert_close(sub.data.parameters[name], value, rtol=0, atol=0)


def _count_prepare(monkeypatch, transcription):
    calls = []
    prepare = transcription.prepare
    monkeypatch.setattr(transcription, "prepare", lambda problems: calls.append(1) or prepare(problems))
    return calls


@pytest.mark.slow
def test_verify_reuses_the_solution_data(family, monkeypatch):
    """verify and its pieces use Solution.data; a solution without data is prepared once."""
    calls = _count_prepare(monkeypatch, family.transcription)
    report = verify(family, window=1.0)
    resimulate_passive(family)
    dense_residual(family)
    node_violation(family)
    family.evaluate(torch.zeros(1, dtype=torch.float64))
    assert calls == []
    bare = dataclasses.replace(family, data=None)
    again = verify(bare, window=1.0)
    assert len(calls) == 1
    for name in ("node_violation", "dense_residual", "deviation", "windowed_deviation", "windowed_end_state_error"):
        torch.testing.assert_close(getattr(again, name), getattr(report, name), rtol=0, atol=0, msg=name)
    with pytest.raises(ValueError, match="one per element"):
        verify(dataclasses.replace(family, data=family.data.take(torch.tensor([0, 1]))))
