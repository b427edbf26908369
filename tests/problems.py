"""Shared catalogue of problems with known answers (reference values measured with IPOPT and with the
paper's own code; see issue 2). Tests import from here rather than re-typing boundary conditions."""

from __future__ import annotations

import math

import torch

import torch_effort as te

# Toy model 2 with the paper's boundary conditions (Fig. 3), m = k = 1.
TOY2_START = [0.8, 0.0]
TOY2_END = [0.27788, 2.2386683154980482]
TOY2_START_VELOCITY = [-1.0, 1.5]
TOY2_END_VELOCITY = [1.4204653029035241, 1.3124052038675633]
TOY2_T1 = 2.0
TOY2_EFFORT_PAPER_SIMPSON20 = 5.8172937  # +-2e-6
TOY2_EFFORT_PAPER_GL = 5.8204603  # +-2e-7
TOY2_EFFORT_FULL_GL = 5.8204870  # +-2e-7

# Lazy monkey hand-stand: q 0 -> pi, alpha 0 -> 0, at rest, t in [0, 60], N_a = 12, N_p = 120.
MONKEY_T1 = 60.0
MONKEY_SIMPSON24_BOUND = 2.4086
MONKEY_GL_BOUND = 9.46


def toy2_problem(dtype=torch.float64, device=None) -> te.ProblemBatch:
    return te.ProblemBatch(
        te.models.SpringMasses(),
        TOY2_START,
        TOY2_END,
        TOY2_START_VELOCITY,
        TOY2_END_VELOCITY,
        t0=0.0,
        t1=TOY2_T1,
        dtype=dtype,
        device=device,
    )


def toy2_family(batch: int, seed: int = 0, dtype=torch.float64) -> te.ProblemBatch:
    """``batch`` toy-2 problems with boundary conditions, durations, m and k perturbed around the paper's."""
    g = torch.Generator().manual_seed(seed)

    def jitter(base, scale):
        base = torch.as_tensor(base, dtype=dtype)
        return base + scale * (2 * torch.rand(batch, *base.shape, generator=g, dtype=dtype) - 1)

    return te.ProblemBatch(
        te.models.SpringMasses(),
        jitter(TOY2_START, 0.2),
        jitter(TOY2_END, 0.2),
        jitter(TOY2_START_VELOCITY, 0.2),
        jitter(TOY2_END_VELOCITY, 0.2),
        t0=0.0,
        t1=jitter(TOY2_T1, 0.2),
        parameters={"m": jitter(1.0, 0.2), "k": jitter(1.0, 0.2)},
        dtype=dtype,
    )


def monkey_handstand(t1=MONKEY_T1, dtype=torch.float64, model=None) -> te.ProblemBatch:
    model = model if model is not None else te.models.LazyMonkey()
    t1 = torch.as_tensor(t1, dtype=dtype)
    B = t1.numel()
    zeros = torch.zeros(B, 2, dtype=dtype)
    end = zeros.clone()
    end[:, 0] = math.pi
    return te.ProblemBatch(model, zeros, end, t0=0.0, t1=t1.reshape(-1) if t1.ndim else t1, dtype=dtype)


def cart_pole_problem(friction: float = 0.0, start_velocity=None) -> te.ProblemBatch:
    """Issue 19's cart-pole (``te.models.CartPole`` with friction ``c``): theta 0 -> 0.3, x 0 -> 1 in
    T = 3, from rest or from ``start_velocity = (theta_dot, x_dot)``."""
    velocity = None if start_velocity is None else dict(zip(("theta", "x"), start_velocity))
    return te.ProblemBatch.from_named(
        te.models.CartPole(c=friction),
        start={"theta": 0.0, "x": 0.0},
        end={"theta": 0.3, "x": 1.0},
        start_velocity=velocity,
        t1=3.0,
    )


def toy2_distribution(model=None):
    """The tests' toy-2 family: every boundary value, t1, m and k within +-0.2 of the paper's."""
    model = model or te.models.SpringMasses()

    def around(values):
        return {n: te.sampling.Uniform.around(v, 0.2) for n, v in zip(model.coordinates, values)}

    return te.ProblemDistribution(
        model,
        start=around(TOY2_START),
        end=around(TOY2_END),
        start_velocity=around(TOY2_START_VELOCITY),
        end_velocity=around(TOY2_END_VELOCITY),
        t1=te.sampling.Uniform.around(TOY2_T1, 0.2),
        parameters={"m": te.sampling.Uniform.around(1.0, 0.2), "k": te.sampling.Uniform.around(1.0, 0.2)},
    )


def assert_same_problems(a: te.ProblemBatch, b: te.ProblemBatch):
    for name in ("start_position", "end_position", "start_velocity", "end_velocity", "t0", "t1"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert a.parameters.keys() == b.parameters.keys()
    for k in a.parameters:
        assert torch.equal(a.parameters[k], b.parameters[k]), k
