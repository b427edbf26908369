"""Problems by column name: one layout (column, columns, with_column, from_columns, cat), one validator."""

from __future__ import annotations

import pytest
import torch
from problems import TOY2_END, TOY2_START, assert_same_problems, toy2_family

import torch_effort as te
from torch_effort.problem import check_names, column_names, parse_column


@pytest.fixture
def family():
    return toy2_family(5, seed=3)


def test_columns_are_the_problem_fields(family):
    names = column_names(family.model.coordinates, ["m", "k"])
    assert names == [
        "start.q",
        "start.alpha",
        "end.q",
        "end.alpha",
        "start_velocity.q",
        "start_velocity.alpha",
        "end_velocity.q",
        "end_velocity.alpha",
        "t0",
        "t1",
        "duration",
        "parameters.m",
        "parameters.k",
    ]
    x = family.columns(names)
    assert x.shape == (5, 13) and x.dtype == torch.float64
    assert torch.equal(x[:, 1], family.start_position[:, 1]) and torch.equal(x[:, 6], family.end_velocity[:, 0])
    assert torch.equal(x[:, 10], family.t1 - family.t0) and torch.equal(x[:, 12], family.parameters["k"])
    assert torch.equal(family.column("end.alpha"), family.end_position[:, 1])
    assert family.columns([]).shape == (5, 0)


def test_from_columns_writes_back_what_columns_reads(family):
    model = family.model
    for times in (("t0", "t1", "duration"), ("duration",), ("t1",)):
        names = column_names(model.coordinates, ["m", "k"], times=times)
        again = te.ProblemBatch.from_columns(model, names, family.columns(names))
        assert_same_problems(again, family)
    # missing velocities are at rest, missing parameters the model's, a missing t0 is 0
    names = ["end.q", "start.q", "end.alpha", "start.alpha", "duration"]
    rebuilt = te.ProblemBatch.from_columns(model, names, family.columns(names), dtype=torch.float32)
    assert rebuilt.dtype == torch.float32 and bool((rebuilt.start_velocity == 0).all())
    assert torch.equal(rebuilt.start_position, family.start_position.float()) and bool((rebuilt.t0 == 0).all())
    assert rebuilt.parameters["m"].tolist() == [1.0] * 5


def test_with_column_keeps_unchanged_elements_bit_for_bit(family):
    duration = family.duration.clone()
    duration[2] = 1.25
    moved = family.with_column("duration", duration)
    assert torch.equal(moved.t1[[0, 1, 3, 4]], family.t1[[0, 1, 3, 4]])  # not recomputed as t0 + duration
    assert float(moved.t1[2]) == 1.25 and torch.equal(moved.t0, family.t0)
    assert torch.equal(family.with_column("parameters.m", 2.0).parameters["m"], torch.full((5,), 2.0))
    assert float(family.with_column("start_velocity.alpha", 0.5).start_velocity[3, 1]) == 0.5
    with pytest.raises(ValueError, match="t1: expected t1 > t0"):
        family.with_column("t1", -1.0)


def test_one_validator_names_the_column():
    model = te.models.SpringMasses()
    assert parse_column(model, "start.alpha") == ("start", "alpha")
    assert parse_column(model, "parameters.k") == ("parameters", "k")
    for bad in ("start.beta", "parameters.g", "speed", "start"):
        with pytest.raises(ValueError, match=f"inputs: '{bad}' is not an input of a SpringMasses problem"):
            parse_column(model, bad, "inputs")
    pb = te.ProblemBatch(model, TOY2_START, TOY2_END)
    with pytest.raises(ValueError, match="column: 'end.x' is not an input"):
        pb.column("end.x")
    with pytest.raises(ValueError, match=r"start: unknown coordinates \['beta'\]; the model has \['q', 'alpha'\]"):
        check_names(model, "start", {"q": 0, "alpha": 0, "beta": 1}, required=True)
    with pytest.raises(ValueError, match=r"end: missing coordinates \['alpha'\]"):
        check_names(model, "end", {"q": 0}, required=True)
    check_names(model, "start_velocity", {"q": 0})  # velocities may be left out
    with pytest.raises(ValueError, match=r"parameters: unknown names \['mass'\]; the model has \['k', 'm'\]"):
        check_names(model, "parameters", {"mass": 1.0}, kind="parameters")


def test_from_columns_refuses_incomplete_or_malformed_columns():
    model = te.models.SpringMasses()
    start_end = ["start.q", "start.alpha", "end.q", "end.alpha"]
    ok = torch.ones(2, 5, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"names: missing columns \['end.alpha'\]"):
        te.ProblemBatch.from_columns(model, ["start.q", "start.alpha", "end.q", "t1"], ok[:, :4])
    with pytest.raises(ValueError, match="names: expected a t1 or a duration column, got neither"):
        te.ProblemBatch.from_columns(model, start_end, ok[:, :4])
    with pytest.raises(ValueError, match="names: 'end.q' is given twice"):
        te.ProblemBatch.from_columns(model, [*start_end[:3], "end.q", "t1"], ok)
    with pytest.raises(ValueError, match=r"matrix: expected shape \(B, 5\) for 5 names, got \(2, 4\)"):
        te.ProblemBatch.from_columns(model, [*start_end, "t1"], ok[:, :4])
    with pytest.raises(ValueError, match="names: 'end.beta' is not an input"):
        te.ProblemBatch.from_columns(model, [*start_end[:3], "end.beta", "t1"], ok)


def test_cat_joins_batches_in_order(family):
    a, b = family.take(torch.tensor([0, 1])), family.take(torch.tensor([2, 3, 4]))
    assert_same_problems(te.ProblemBatch.cat([a, b]), family)
    assert_same_problems(te.ProblemBatch.cat([family]), family)
    monkey = te.ProblemBatch(te.models.LazyMonkey(), [0.0, 0.0], [3.0, 0.0], t1=60.0)
    with pytest.raises(ValueError, match="batches\\[1\\]: a problem of another model than batches\\[0\\]'s"):
        te.ProblemBatch.cat([a, monkey])
    with pytest.raises(ValueError, match="batches: expected at least one ProblemBatch"):
        te.ProblemBatch.cat([])
