"""Problem distributions by coordinate name: draws, seeding per shard, records and bad input."""

import json
import math

import pytest
import torch
from problems import assert_same_problems, toy2_distribution, toy2_family

import torch_effort as te
from torch_effort.sampling import Fixed, Normal, ProblemDistribution, shard_seed


def test_sample_keeps_the_toy2_family_draws():
    """Bit for bit the draws of tests/problems.py::toy2_family (and of the Hydra toy2_random)."""
    for seed in (0, 3):
        assert_same_problems(toy2_distribution().sample(64, seed), toy2_family(64, seed))


def test_shards_depend_only_on_seed_and_index():
    dist = toy2_distribution()
    a = dist.shard(5, 32, seed=7)
    assert_same_problems(a, dist.shard(5, 32, seed=7))  # regenerated alone, identically
    assert_same_problems(a, toy2_distribution().shard(5, 32, seed=7))  # by another object
    assert not torch.equal(a.t1, dist.shard(6, 32, seed=7).t1)
    assert not torch.equal(a.t1, dist.shard(5, 32, seed=8).t1)
    # a shard's first rows do not depend on the shard size
    torch.testing.assert_close(dist.shard(5, 8, seed=7).start_position, a.start_position[:8], rtol=0, atol=0)
    assert len({shard_seed(s, i) for s in range(20) for i in range(50)}) == 1000


def test_specs_draw_within_their_laws():
    model = te.models.LazyMonkey()
    dist = ProblemDistribution(
        model,
        start={"q": 0.0, "alpha": (-0.1, 0.1)},
        end={"q": math.pi, "alpha": Normal(0.0, 0.05)},
        duration=(55.0, 65.0),
        t0=Fixed(1.0),
    )
    pb = dist.sample(4000, seed=1, dtype=torch.float32)
    assert pb.start_position.dtype == torch.float32 and pb.batch_size == 4000
    assert bool((pb.start_position[:, 0] == 0).all())
    a = pb.start_position[:, 1]
    assert -0.1 <= float(a.min()) < -0.09 and 0.09 < float(a.max()) <= 0.1
    n = pb.end_position[:, 1].double()
    assert abs(float(n.mean())) < 0.005 and abs(float(n.std()) - 0.05) < 0.003
    assert bool((pb.t0 == 1.0).all())
    d = pb.t1 - pb.t0
    assert 55.0 <= float(d.min()) and float(d.max()) <= 65.0
    assert bool((pb.start_velocity == 0).all() and (pb.end_velocity == 0).all())


def test_fixing_a_coordinate_leaves_the_others_draws():
    model = te.models.SpringMasses()
    free = ProblemDistribution(model, start={"q": (0, 1), "alpha": (0, 1)}, end={"q": 0, "alpha": 1}, t1=2.0)
    fixed = ProblemDistribution(model, start={"q": 0.5, "alpha": (0, 1)}, end={"q": 0, "alpha": 1}, t1=2.0)
    a, b = free.sample(16, 0), fixed.sample(16, 0)
    assert torch.equal(a.start_position[:, 1], b.start_position[:, 1])
    assert bool((b.start_position[:, 0] == 0.5).all())


def test_record_round_trips_through_json():
    dist = toy2_distribution()
    record = json.loads(json.dumps(dist.to_dict()))
    assert record["model"] == "SpringMasses" and record["coordinates"] == ["q", "alpha"]
    again = ProblemDistribution.from_dict(te.models.SpringMasses(), record)
    assert_same_problems(again.shard(2, 16, seed=4), dist.shard(2, 16, seed=4))
    with pytest.raises(ValueError, match=r"model: the record describes a SpringMasses, got a LazyMonkey"):
        ProblemDistribution.from_dict(te.models.LazyMonkey(), record)
    with pytest.raises(ValueError, match=r"coordinates: the record names \['x', 'y'\], the model \['q', 'alpha'\]"):
        ProblemDistribution.from_dict(te.models.SpringMasses(), {**record, "coordinates": ["x", "y"]})


def test_the_solver_solves_what_is_drawn():
    tr = te.Transcription(te.models.SpringMasses(), 6, 60)
    sol = te.solve(tr, toy2_distribution().shard(0, 8, seed=0))
    assert bool(sol.converged.all())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"start": {"q": 0, "beta": 1}}, r"start: unknown coordinates \['beta'\]; the model has \['q', 'alpha'\]"),
        ({"start": {"q": 0}}, r"start: missing coordinates \['alpha'\]"),
        ({"end_velocity": {"x": 1}}, r"end_velocity: unknown coordinates \['x'\]"),
        ({"parameters": {"mass": (1, 2)}}, r"parameters: unknown names \['mass'\]; the model has \['k', 'm'\]"),
        ({"start": {"q": (1.0, 0.0), "alpha": 0}}, r"start\['q'\]: expected low <= high, got low=1.0, high=0.0"),
        ({"start": {"q": Normal(0, -1), "alpha": 0}}, r"start\['q'\].std: expected a number >= 0, got -1"),
        ({"start": {"q": float("nan"), "alpha": 0}}, r"start\['q'\].value: expected a finite number, got nan"),
        ({"start": {"q": "x", "alpha": 0}}, r"start\['q'\].value: expected a finite number, got 'x'"),
        ({"start": {"q": (0, 1, 2), "alpha": 0}}, r"start\['q'\]: expected a number, a \(low, high\) pair"),
        ({"start": {"q": {"kind": "beta", "a": 1}, "alpha": 0}}, r"start\['q'\].kind: expected one of"),
        ({"t1": None}, r"t1, duration: expected exactly one of them, got neither"),
        ({"duration": 1.0}, r"t1, duration: expected exactly one of them, got both"),
        ({"t1": None, "duration": (0.0, 1.0)}, r"duration: expected values > 0 only .* reaches 0.0"),
        ({"t1": None, "duration": Normal(2.0, 0.1)}, r"duration: expected values > 0 only .* reaches -inf"),
        ({"t1": (0.5, 2.0), "t0": (0.0, 1.0)}, r"t1: expected values above every t0 .* t1 reaches 0.5 and t0 1.0"),
    ],
)
def test_bad_distributions_name_the_field(kwargs, match):
    base = {"start": {"q": 0, "alpha": 0}, "end": {"q": 1, "alpha": 1}, "t1": 2.0}
    with pytest.raises(ValueError, match=match):
        ProblemDistribution(te.models.SpringMasses(), **{**base, **kwargs})


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda d: d.sample(0, 0), r"batch_size: expected an integer >= 1, got 0"),
        (lambda d: d.shard(0, 0, 1), r"batch_size: expected an integer >= 1, got 0"),
        (lambda d: d.shard(-1, 4, 1), r"shard: expected an integer >= 0, got -1"),
        (lambda d: d.shard(0, 4, -2), r"seed: expected an integer >= 0, got -2"),
        (lambda d: d.sample(4, 1.5), r"seed: expected an integer, got 1.5"),
    ],
)
def test_bad_draw_arguments_name_the_field(call, match):
    dist = ProblemDistribution(te.models.SpringMasses(), start={"q": 0, "alpha": 0}, end={"q": 1, "alpha": 1}, t1=2.0)
    with pytest.raises(ValueError, match=match):
        call(dist)
