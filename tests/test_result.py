"""Solutions concatenate themselves: Solution.cat over every dataclass field, in a given order."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from problems import assert_same_problems, toy2_family

import torch_effort as te
from torch_effort.result import _JOIN


@pytest.fixture(scope="module")
def solved():
    """Six toy-2 problems at N_a = 3 solved with a warm start for some rows (every optional field set)."""
    tr = te.Transcription(te.models.SpringMasses(), 3)
    problems = toy2_family(6, seed=1)
    cold = te.solve(tr, problems, throw=False)
    previous = cold[torch.tensor([0, 1, 2, 3, 4, 5])]
    previous.status = previous.status.clone()
    previous.status[[1, 4]] = int(te.Status.MAX_ITERATIONS)  # rows 1 and 4 start cold
    warm = te.solve(tr, problems, warm_start=te.SolutionWarmStart(previous), throw=False)
    warm.reasons = {int(te.Status.STALLED): "a reason"}
    return warm


def assert_same_solution(a: te.Solution, b: te.Solution, wall_time: float) -> None:
    """Every dataclass field of ``a`` equals ``b``'s (a field added later is compared too)."""
    for f in dataclasses.fields(te.Solution):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "problems":
            assert_same_problems(x, y)
        elif f.name == "data":
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if isinstance(u, dict):
                    assert u.keys() == v.keys() and all(torch.equal(u[k], v[k]) for k in u), g.name
                elif u is None or v is None:  # an optional field (the constraint offset)
                    assert u is None and v is None, g.name
                else:
                    assert torch.equal(u, v), g.name
        elif f.name == "wall_time":
            assert x == pytest.approx(wall_time)
        elif isinstance(x, torch.Tensor):
            assert torch.equal(x, y), f.name
        else:
            assert x == y or x is y, f.name


def test_cat_of_pieces_in_their_order_is_the_solution(solved):
    assert solved.warm_started is not None and solved.warm_start_notes[1] != "" and solved.data is not None
    assert solved.feasibility_tolerance is not None
    rows = [torch.tensor([4, 0]), torch.tensor([5, 2, 1]), torch.tensor([3])]
    pieces = [solved[r] for r in rows]
    for p in pieces:
        p.wall_time = 0.5
    joined = te.Solution.cat(pieces, order=rows)
    assert_same_solution(joined, solved, wall_time=1.5)
    # without an order: the rows one after another
    flat = te.Solution.cat(pieces)
    assert_same_solution(flat, solved[torch.cat(rows)], wall_time=1.5)


def test_every_field_has_a_rule_or_is_a_batched_tensor(solved):
    """A field added to Solution is joined by a rule, concatenated as a tensor, or an error: never dropped."""
    for f in dataclasses.fields(te.Solution):
        value = getattr(solved, f.name)
        assert f.name in _JOIN or isinstance(value, torch.Tensor), f.name

    @dataclasses.dataclass
    class WithTensor(te.Solution):
        extra: torch.Tensor | None = None

    @dataclasses.dataclass
    class WithList(te.Solution):
        labels: list | None = None

    base = {f.name: getattr(solved, f.name) for f in dataclasses.fields(te.Solution)}
    joined = WithTensor.cat([WithTensor(**base, extra=torch.arange(6)), WithTensor(**base, extra=torch.arange(6, 12))])
    assert joined.extra.tolist() == list(range(12)) and joined.batch_size == 12
    with pytest.raises(TypeError, match="Solution.cat: no rule to join field 'labels'"):
        WithList.cat([WithList(**base, labels=["a"] * 6), WithList(**base, labels=["b"] * 6)])


def test_optional_fields_some_pieces_lack(solved):
    bare = dataclasses.replace(solved[torch.tensor([0, 1])], warm_started=None, warm_start_notes=None, data=None)
    other = solved[torch.tensor([2])]
    joined = te.Solution.cat([bare, other])
    assert joined.warm_started is None and joined.data is None
    assert joined.warm_start_notes == ["", "", other.warm_start_notes[0]]
    assert joined.reasons == solved.reasons
    # evaluation prepares the data the pieces lacked
    t = torch.linspace(0, float(joined.problems.t1.min()), 5)
    assert torch.allclose(joined.evaluate(t)["position"], solved[torch.tensor([0, 1, 2])].evaluate(t)["position"])


def test_cat_refuses_a_bad_order_and_other_transcriptions(solved):
    pieces = [solved[torch.tensor([0, 1])], solved[torch.tensor([2])]]
    with pytest.raises(ValueError, match="order: expected a permutation of 0..2"):
        te.Solution.cat(pieces, order=[torch.tensor([0, 0]), torch.tensor([2])])
    with pytest.raises(ValueError, match="order: expected one index per row"):
        te.Solution.cat(pieces, order=[torch.tensor([0, 1])])
    other = te.solve(te.Transcription(te.models.SpringMasses(), 4), toy2_family(1), throw=False)
    with pytest.raises(ValueError, match=r"pieces\[1\]: a solution of another transcription"):
        te.Solution.cat([pieces[0], other])
    with pytest.raises(ValueError, match="pieces: expected at least one Solution"):
        te.Solution.cat([])
