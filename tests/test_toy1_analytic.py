"""Toy model 1 (section XI): the closed-form rest-to-rest arch of Eqs. 40-44 and the solver's convergence to it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import torch_effort as te
from torch_effort.reference import toy1_effort, toy1_rest_to_rest

# a move that is not the unit one, so that every scale in F* = (125/36) m^2 D^4 / T^5 is exercised
M, X0, X1, T0, T1 = 1.3, 0.2, 1.0, 0.5, 2.5


def _derivative(f, t):
    """d f / d t elementwise by autograd (f maps a 1-D tensor to one of the same shape)."""
    t = t.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(f(t).sum(), t, create_graph=True)
    return g


def test_closed_form_meets_the_boundary_conditions():
    ends = torch.tensor([T0, T1], dtype=torch.float64)
    sol = toy1_rest_to_rest(ends, T0, T1, X0, X1, M)
    assert sol["position"].tolist() == pytest.approx([X0, X1], abs=1e-14)
    assert sol["velocity"].tolist() == pytest.approx([0.0, 0.0], abs=1e-14)
    # the power is finite and non-zero at the ends (v ~ sqrt(t - t0): unbounded acceleration)
    c, tau = 5 * (X1 - X0) / (4 * (T1 - T0)), (T1 - T0) / 4
    assert sol["power"].abs().tolist() == pytest.approx([2 * M * c**2 / (3 * tau)] * 2, rel=1e-12)


def test_closed_form_solves_the_least_effort_ode():
    """Velocity and power are the derivatives of the closed form, and Eq. 40 holds: v d/dt f'(P) is constant."""
    t = torch.linspace(T0 + 0.02, T1 - 0.02, 101, dtype=torch.float64)
    t = t[(t - (T0 + T1) / 2).abs() > 1e-3]  # sign(t - t*) switches branch at the apex

    def position(s):
        return toy1_rest_to_rest(s, T0, T1, X0, X1, M)["position"]

    def velocity(s):
        return _derivative(position, s)

    sol = toy1_rest_to_rest(t, T0, T1, X0, X1, M)
    v = velocity(t)
    assert (v - sol["velocity"]).abs().max().item() < 1e-12
    acceleration = _derivative(velocity, t)
    power = M * v * acceleration  # P = m v vdot for T = m v^2 / 2, U = 0
    assert (power - sol["power"]).abs().max().item() < 1e-11

    def power_of(s):
        vv = velocity(s)
        return M * vv * _derivative(velocity, s)

    first_integral = sol["velocity"] * 2 * _derivative(power_of, t)  # v d/dt f'(P), f = P^2
    spread = (first_integral - first_integral.mean()).abs().max() / first_integral.abs().mean()
    assert spread.item() < 1e-8


def test_closed_form_effort_is_125_over_36():
    """Quadrature of P^2 on the closed form against F* = (125/36) m^2 D^4 / T^5."""
    # P^2 ~ a + b sqrt(t - t0) at the ends: substitute t - t0 = h s^2 on each half, so Gauss-Legendre
    # sees a smooth integrand
    x, w = np.polynomial.legendre.leggauss(200)
    s, w = torch.as_tensor((x + 1) / 2), torch.as_tensor(w / 2)
    half = (T1 - T0) / 2
    effort = 0.0
    for t, jac in ((T0 + half * s**2, 2 * half * s), (T1 - half * s**2, 2 * half * s)):
        P = toy1_rest_to_rest(t, T0, T1, X0, X1, M)["power"]
        effort += float((w * jac * P**2).sum())
    assert effort == pytest.approx(toy1_effort(T0, T1, X0, X1, M), rel=1e-12)
    assert toy1_effort(T0, T1, X0, X1, M) == pytest.approx(125 / 36 * M**2 * 0.8**4 / 2.0**5, rel=1e-15)


def test_solver_converges_to_the_closed_form_at_first_order():
    """Effort error ~ 1/N_a (the exact v ~ sqrt(t) is not in the smooth basis): fitted slope in [-1.2, -0.8]."""
    model = te.models.FreeMass()
    problems = te.ProblemBatch(model, [X0], [X1], t0=T0, t1=T1, parameters={"m": M})
    exact = toy1_effort(T0, T1, X0, X1, M)
    times = torch.linspace(T0, T1, 401, dtype=torch.float64)
    reference = toy1_rest_to_rest(times, T0, T1, X0, X1, M)["position"]
    modes = [16, 32, 64]
    effort_errors, position_errors = [], []
    for n in modes:
        # FreeMass has no passive coordinate, so n_passive_modes only has to be valid
        sol = te.solve(te.Transcription(model, n, n), problems)
        effort = float(sol.effort_converged[0])
        assert effort > exact  # the basis can only do worse than the true minimum
        effort_errors.append((effort - exact) / exact)
        position_errors.append(float((sol.evaluate(times)["position"][0, :, 0] - reference).abs().max()))
    # measured: 9.82%, 5.14%, 2.63%; max |alpha - alpha*| 4.9e-3, 2.6e-3, 1.3e-3
    assert effort_errors[0] == pytest.approx(0.098, abs=0.005)
    assert effort_errors[-1] == pytest.approx(0.026, abs=0.002)
    slope = np.polyfit(np.log(modes), np.log(effort_errors), 1)[0]
    assert -1.2 <= slope <= -0.8
    position_slope = np.polyfit(np.log(modes), np.log(position_errors), 1)[0]
    assert -1.2 <= position_slope <= -0.8
    assert math.isfinite(slope)
