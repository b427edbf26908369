"""Bad input gives a ValueError naming the field, the expected and the given value."""

import math

import pytest
import torch

import torch_effort as te


def test_wrong_shapes(toy2_model):
    shapes = r"\(2,\) or \(1, 2\) or \(3, 2\)"
    with pytest.raises(ValueError, match=rf"start_position: expected shape {shapes}, got \(3, 3\)"):
        te.ProblemBatch(toy2_model, torch.zeros(3, 3), torch.zeros(3, 2))
    with pytest.raises(ValueError, match=r"end_position: expected shape \(2,\) or \(1, 2\), got \(3,\)"):
        te.ProblemBatch(toy2_model, torch.zeros(2), torch.zeros(3))
    with pytest.raises(ValueError, match=r"batch sizes disagree.*\(2: end_position; 3: start_position\)"):
        te.ProblemBatch(toy2_model, torch.zeros(3, 2), torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r"batch sizes disagree.*\(2: t1; 3: start_position, end_position\)"):
        te.ProblemBatch(toy2_model, torch.zeros(3, 2), torch.zeros(3, 2), t1=torch.ones(2))
    with pytest.raises(ValueError, match=r"batch sizes disagree.*4: parameters\['m'\]"):
        te.ProblemBatch(toy2_model, torch.zeros(3, 2), torch.zeros(3, 2), parameters={"m": torch.ones(4)})
    with pytest.raises(ValueError, match=r"t1: expected a scalar or shape \(3,\), got \(3, 1\)"):
        te.ProblemBatch(toy2_model, torch.zeros(3, 2), torch.zeros(3, 2), t1=torch.ones(3, 1))


def test_non_numeric_values_name_the_argument(toy2_model):
    with pytest.raises(ValueError, match=r"t1: expected a number, a sequence of numbers or a tensor, got 'abc'"):
        te.ProblemBatch(toy2_model, [0.0, 0.0], [1.0, 1.0], t1="abc")
    with pytest.raises(ValueError, match=r"start_velocity: expected a number.*got \[0.0, 'x'\]"):
        te.ProblemBatch(toy2_model, [0.0, 0.0], [1.0, 1.0], start_velocity=[0.0, "x"])
    with pytest.raises(ValueError, match=r"parameters\['k'\]: expected a number"):
        te.ProblemBatch(toy2_model, [0.0, 0.0], [1.0, 1.0], parameters={"k": "stiff"})


def test_single_postures_broadcast_along_batched_durations_and_parameters(toy2_model):
    """The README's form: a (D,) start and end with a (B,) duration is B problems (issue 9)."""
    pb = te.ProblemBatch(toy2_model, [0.0, 0.0], [math.pi, 0.0], t0=0.0, t1=torch.tensor([58.0, 60.0, 62.0]))
    assert pb.batch_size == 3
    assert pb.start_position.shape == pb.end_position.shape == pb.start_velocity.shape == (3, 2)
    torch.testing.assert_close(pb.end_position[:, 0], torch.full((3,), math.pi, dtype=torch.float64))
    torch.testing.assert_close(pb.t0, torch.zeros(3, dtype=torch.float64))
    torch.testing.assert_close(pb.parameters["m"], torch.ones(3, dtype=torch.float64))
    # the rows are independent tensors (writing one element leaves the others)
    pb.end_position[0, 0] = 1.0
    assert float(pb.end_position[1, 0]) == pytest.approx(math.pi)
    # a (B,) parameter alone sets B; a (1, D) row broadcasts like a (D,) one
    pb = te.ProblemBatch(toy2_model, torch.zeros(1, 2), [1.0, 1.0], parameters={"k": torch.tensor([1.0, 2.0])}, t1=2.0)
    assert pb.batch_size == 2 and pb.t1.tolist() == [2.0, 2.0]
    # nothing batched: a batch of one
    assert te.ProblemBatch(toy2_model, [0.0, 0.0], [1.0, 1.0]).batch_size == 1


def test_times_must_increase(toy2_model):
    with pytest.raises(ValueError, match=r"t1: expected t1 > t0 .* t0=1.0, t1=1.0 at element 1"):
        te.ProblemBatch(toy2_model, torch.zeros(2, 2), torch.zeros(2, 2), t0=1.0, t1=torch.tensor([2.0, 1.0]))


def test_unknown_names(toy2_model):
    with pytest.raises(ValueError, match=r"parameters: unknown names \['mass'\]"):
        te.ProblemBatch(toy2_model, torch.zeros(1, 2), torch.zeros(1, 2), parameters={"mass": 1.0})
    with pytest.raises(ValueError, match=r"start: unknown coordinates \['beta'\]"):
        te.ProblemBatch.from_named(toy2_model, start={"q": 0, "alpha": 0, "beta": 1}, end={"q": 0, "alpha": 1})
    with pytest.raises(ValueError, match=r"end: missing coordinates \['alpha'\]"):
        te.ProblemBatch.from_named(toy2_model, start={"q": 0, "alpha": 0}, end={"q": 0})
    with pytest.raises(ValueError, match=r"joint_limits\[|unknown coordinate 'beta'"):
        te.Transcription(toy2_model, 2, 4, joint_limits={"beta": (0, 1)})


def test_mode_counts(toy2_model):
    with pytest.raises(ValueError, match="n_active_modes: expected an integer >= 1, got 0"):
        te.Transcription(toy2_model, 0)
    with pytest.raises(ValueError, match="n_passive_modes: expected an integer >= n_active_modes = 5, got 3"):
        te.Transcription(toy2_model, 5, 3)
    with pytest.raises(ValueError, match="constraints: expected 'collocation' or 'fourier', got 'delta'"):
        te.Transcription(toy2_model, 2, 4, constraints="delta")
    with pytest.raises(ValueError, match="power: expected one of"):
        te.Transcription(toy2_model, 2, 4, power="kinetic")
    with pytest.raises(ValueError, match="Simpson.intervals: expected an even integer >= 2, got 5"):
        te.Simpson(5)


def test_nonfinite_input_is_a_value_error_by_default(toy2_model):
    pb = te.ProblemBatch(toy2_model, [[0.0, 0.0], [math.nan, 0.0]], [[1.0, 1.0], [1.0, 1.0]])
    tr = te.Transcription(toy2_model, 2, 4)
    with pytest.raises(ValueError, match=r"problems: expected finite .* elements \[1\]"):
        te.solve(tr, pb)


def test_warm_start_shape_is_checked(toy2_model):
    pb = te.ProblemBatch(toy2_model, [0.0, 0.0], [1.0, 1.0])
    tr = te.Transcription(toy2_model, 2, 4)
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


def test_from_named_broadcasts_scalars(toy2_model):
    pb = te.ProblemBatch.from_named(
        toy2_model, start={"q": [0.0, 0.1, 0.2], "alpha": 0.0}, end={"q": 1.0, "alpha": 1.0}, t1=2.0
    )
    assert pb.start_position.shape == (3, 2)
    torch.testing.assert_close(pb.start_position[:, 0], torch.tensor([0.0, 0.1, 0.2], dtype=torch.float64))
    torch.testing.assert_close(pb.end_velocity, torch.zeros(3, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="share one batch size"):
        te.ProblemBatch.from_named(
            toy2_model, start={"q": [0.0, 0.1], "alpha": [0.0, 0.1, 0.2]}, end={"q": 1, "alpha": 1}
        )


# ---- issue 21: a device this machine lacks is named, with what is missing --------------------------
def test_a_device_this_machine_lacks_is_a_clear_error():
    """``device='cuda'`` without CUDA ended in ``AssertionError('Torch not compiled with CUDA enabled')``
    from a tensor built deep in the transcription; it is a ValueError naming the argument and what is
    missing, from the transcription and from a problem batch."""
    from torch_effort._device import check_device

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA (test_a_cuda_index_beyond_the_devices_is_a_clear_error runs)")
    assert check_device("cpu") == torch.device("cpu")
    why = "needs a CUDA build of torch" if torch.version.cuda is None else "needs a CUDA device, and none is visible"
    with pytest.raises(ValueError, match=rf"^device: 'cuda' {why}"):
        te.Transcription(te.models.SpringMasses(), 2, 4, device="cuda")
    with pytest.raises(ValueError, match=rf"^device: 'cuda:1' {why}"):
        te.ProblemBatch(te.models.SpringMasses(), [0.0, 0.0], [1.0, 1.0], t0=0.0, t1=1.0, device="cuda:1")
    with pytest.raises(ValueError, match=r"solver.device: expected a device such as 'cpu' or 'cuda', got 'gpu'"):
        check_device("gpu", "solver.device")


def test_a_cuda_index_beyond_the_devices_is_a_clear_error():
    from torch_effort._device import check_device

    if not torch.cuda.is_available():
        pytest.skip("no CUDA here (test_a_device_this_machine_lacks_is_a_clear_error runs)")
    count = torch.cuda.device_count()
    with pytest.raises(ValueError, match=rf"device: 'cuda:{count}' asks for CUDA device {count}, but {count}"):
        te.Transcription(te.models.SpringMasses(), 2, 4, device=f"cuda:{count}")
    assert check_device("cuda") == torch.device("cuda")
