"""Bad input gives a ValueError naming the field, the expected and the given value."""

import math

import pytest
import torch

import torch_effort as te


@pytest.fixture
def toy2():
    return te.models.SpringMasses()


def test_wrong_shapes(toy2):
    with pytest.raises(ValueError, match=r"start_position: expected shape \(B, 2\), got \(3, 3\)"):
        te.ProblemBatch(toy2, torch.zeros(3, 3), torch.zeros(3, 2))
    with pytest.raises(ValueError, match=r"end_position: expected shape \(3, 2\), got \(2, 2\)"):
        te.ProblemBatch(toy2, torch.zeros(3, 2), torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r"t1: expected a scalar or shape \(3,\), got \(2,\)"):
        te.ProblemBatch(toy2, torch.zeros(3, 2), torch.zeros(3, 2), t1=torch.ones(2))
    with pytest.raises(ValueError, match=r"parameters\['m'\]: expected a scalar or shape \(3,\)"):
        te.ProblemBatch(toy2, torch.zeros(3, 2), torch.zeros(3, 2), parameters={"m": torch.ones(4)})


def test_times_must_increase(toy2):
    with pytest.raises(ValueError, match=r"t1: expected t1 > t0 .* t0=1.0, t1=1.0 at element 1"):
        te.ProblemBatch(toy2, torch.zeros(2, 2), torch.zeros(2, 2), t0=1.0, t1=torch.tensor([2.0, 1.0]))


def test_unknown_names(toy2):
    with pytest.raises(ValueError, match=r"parameters: unknown names \['mass'\]"):
        te.ProblemBatch(toy2, torch.zeros(1, 2), torch.zeros(1, 2), parameters={"mass": 1.0})
    with pytest.raises(ValueError, match=r"start: unknown coordinates \['beta'\]"):
        te.ProblemBatch.from_named(toy2, start={"q": 0, "alpha": 0, "beta": 1}, end={"q": 0, "alpha": 1})
    with pytest.raises(ValueError, match=r"end: missing coordinates \['alpha'\]"):
        te.ProblemBatch.from_named(toy2, start={"q": 0, "alpha": 0}, end={"q": 0})
    with pytest.raises(ValueError, match=r"joint_limits\[|unknown coordinate 'beta'"):
        te.Transcription(toy2, 2, 4, joint_limits={"beta": (0, 1)})


def test_mode_counts(toy2):
    with pytest.raises(ValueError, match="n_active_modes: expected an integer >= 1, got 0"):
        te.Transcription(toy2, 0)
    with pytest.raises(ValueError, match="n_passive_modes: expected an integer >= n_active_modes = 5, got 3"):
        te.Transcription(toy2, 5, 3)
    with pytest.raises(ValueError, match="constraints: expected 'collocation' or 'fourier', got 'delta'"):
        te.Transcription(toy2, 2, 4, constraints="delta")
    with pytest.raises(ValueError, match="power: expected one of"):
        te.Transcription(toy2, 2, 4, power="kinetic")
    with pytest.raises(ValueError, match="Simpson.intervals: expected an even integer >= 2, got 5"):
        te.Simpson(5)


def test_nonfinite_input_is_a_value_error_by_default(toy2):
    pb = te.ProblemBatch(toy2, [[0.0, 0.0], [math.nan, 0.0]], [[1.0, 1.0], [1.0, 1.0]])
    tr = te.Transcription(toy2, 2, 4)
    with pytest.raises(ValueError, match=r"problems: expected finite .* elements \[1\]"):
        te.solve(tr, pb)


def test_warm_start_shape_is_checked(toy2):
    pb = te.ProblemBatch(toy2, [0.0, 0.0], [1.0, 1.0])
    tr = te.Transcription(toy2, 2, 4)
    with pytest.raises(ValueError, match=r"initial: expected shape \(1, 6\), got \(1, 9\)"):
        te.solve(tr, pb, initial=torch.zeros(1, 9))
    with pytest.raises(ValueError, match=r"multipliers: expected shape \(1, 6\), got \(6,\)"):
        te.solve(tr, pb, multipliers=torch.zeros(6))


def test_joint_limit_boundary_values_must_be_inside():
    model = te.models.LazyMonkey()
    tr = te.Transcription(model, 3, 6, joint_limits={"alpha": (-1.0, 1.0)})
    pb = te.ProblemBatch(model, [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(
        ValueError,
        match=r"end_position\[0, 'alpha'\]: expected strictly inside the joint limits \(-1.0, 1.0\), got 1.0",
    ):
        te.solve(tr, pb)
    with pytest.raises(ValueError, match="joint_limits: 'q' is passive"):
        te.Transcription(model, 3, 6, joint_limits={"q": (-1.0, 1.0)})
    with pytest.raises(ValueError, match=r"joint_limits\['alpha'\]: expected lower < upper, got \(1.0, 0.0\)"):
        te.Transcription(model, 3, 6, joint_limits={"alpha": (1.0, 0.0)})


def test_from_named_broadcasts_scalars(toy2):
    pb = te.ProblemBatch.from_named(
        toy2, start={"q": [0.0, 0.1, 0.2], "alpha": 0.0}, end={"q": 1.0, "alpha": 1.0}, t1=2.0
    )
    assert pb.start_position.shape == (3, 2)
    torch.testing.assert_close(pb.start_position[:, 0], torch.tensor([0.0, 0.1, 0.2], dtype=torch.float64))
    torch.testing.assert_close(pb.end_velocity, torch.zeros(3, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="share one batch size"):
        te.ProblemBatch.from_named(toy2, start={"q": [0.0, 0.1], "alpha": [0.0, 0.1, 0.2]}, end={"q": 1, "alpha": 1})
