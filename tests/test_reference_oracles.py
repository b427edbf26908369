"""The test oracles of ``torch_effort/reference/`` (the differential form of least effort, section VIII;
the toy-2 ODE; the general least-effort system; shooting) against the variational solver (issue 3,
items 4-5), and the fence that keeps the library from importing them."""

from __future__ import annotations

import os
import subprocess
import sys

import problems
import pytest
import torch

import torch_effort as te
from torch_effort.reference import (
    LeastEffortSystem,
    Toy2LeastEffort,
    fit_initial_data,
    integrate,
    toy1_rest_to_rest,
    toy2_multiplier,
    toy2_state_derivatives,
)

# every library module except the oracles; a module whose optional dependency is missing is left out
_IMPORT_LIBRARY = """
import importlib, pkgutil, sys
import torch_effort
packages = [torch_effort]
while packages:  # not pkgutil.walk_packages: it imports every sub-package, reference/ included
    package = packages.pop()
    for info in pkgutil.iter_modules(package.__path__, package.__name__ + "."):
        if info.name == "torch_effort.reference":
            continue
        try:
            module = importlib.import_module(info.name)
        except ModuleNotFoundError as error:
            if error.name.startswith("torch_effort"):
                raise
            continue
        if info.ispkg:
            packages.append(module)
print(sorted(m for m in sys.modules if m.startswith("torch_effort.reference")))
"""


@pytest.mark.slow
def test_library_does_not_import_the_reference_package():
    """``torch_effort.reference`` holds test oracles: no library module imports it (a fresh interpreter)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this checkout's package, not an installed one
    run = subprocess.run([sys.executable, "-c", _IMPORT_LIBRARY], capture_output=True, text=True, check=True, cwd=root)
    assert run.stdout.strip() == "[]"


ONE = torch.ones(1, dtype=torch.float64)
# (q, q_dot, alpha, alpha_dot) at t0: the paper's boundary conditions
(_Q0, _A0), (_QD0, _AD0) = problems.TOY2_START, problems.TOY2_START_VELOCITY
TOY2_START_STATE = [_Q0, _QD0, _A0, _AD0]


@pytest.fixture(scope="module")
def toy2_fine():
    """The variational solution the ODE is fitted to: paper boundary conditions, N_a = 20, N_p = 200."""
    pb = problems.toy2_problem()
    return te.solve(te.Transcription(pb.model, 20, 200), pb)


def _toy2_fit(solution, form, guess, horizon, samples=41):
    times = torch.linspace(0.0, horizon, samples, dtype=torch.float64)
    target = solution.evaluate(times)["position"][0][:, None, :]  # (N, 1, [q, alpha])

    def build(theta, index):
        # positions and velocities at t0 are the boundary conditions; (P, P_dot, P_ddot, C) are free
        base = torch.tensor(TOY2_START_STATE, dtype=torch.float64).expand(theta.shape[0], 4)
        return torch.cat([base, theta, theta.new_zeros(theta.shape[0], 1)], dim=1)

    return fit_initial_data(
        lambda index: Toy2LeastEffort(1.0, 1.0, form), build, lambda z: z[..., [0, 2]], times, target, guess
    )


@pytest.fixture(scope="module")
def toy2_fits(toy2_fine):
    """Least-squares initial data (P, P_dot, P_ddot, C) for both forms of Eq. 59 over [0, 2].

    Continuation over [0, 0.5], [0, 1], [0, 2] from P(t0) of the solution and zeros (no derivative of
    the variational solution is taken at the end point). The printed form starts from the corrected
    form's optimum, the best start it can have.
    """
    p0 = float(toy2_fine.evaluate(torch.zeros(1, dtype=torch.float64))["power"][0, 0])
    guess = torch.tensor([[p0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    for horizon in (0.5, 1.0, 2.0):
        corrected = _toy2_fit(toy2_fine, "corrected", guess, horizon)
        guess = corrected.parameters
    printed = _toy2_fit(toy2_fine, "printed", corrected.parameters, 2.0)
    return corrected, printed


# ---- item 4: toy 2 --------------------------------------------------------------------------------
@pytest.mark.slow
def test_corrected_first_integral_fits_the_variational_solution(toy2_fits):
    """Measured: corrected form 1.83e-5, printed Eq. 59 1.77e-3 (max |dq|, |dalpha| over [0, 2])."""
    corrected, printed = toy2_fits
    assert float(corrected.max_error[0]) < 1e-4
    assert float(printed.max_error[0]) > 1e-3
    assert float(printed.max_error[0]) > 30 * float(corrected.max_error[0])
    # the fitted data: P = 0.0898, P_dot = -0.532, P_ddot = 1.67, C = -0.877
    P, Pd, Pdd, C = corrected.parameters[0].tolist()
    assert P == pytest.approx(0.0898, abs=2e-3) and Pd == pytest.approx(-0.532, abs=2e-2)
    assert Pdd == pytest.approx(1.67, abs=0.1) and C == pytest.approx(-0.877, abs=0.05)


@pytest.mark.slow
def test_fitted_ode_has_the_variational_effort(toy2_fits, toy2_fine):
    corrected, _ = toy2_fits
    effort = float(corrected.trajectory[-1, 0, 8])  # accumulated int P^2 dt
    # measured 5.82131 (ODE) against 5.81983 (N_a = 20) and 5.82049 (N_a = 10): the basis converges from below
    assert effort == pytest.approx(float(toy2_fine.effort_converged[0]), rel=1e-3)


@pytest.mark.slow
def test_toy2_multiplier_matches_the_solver_multipliers(toy2_fits, toy2_fine):
    """Lambda from the alpha equation along the fitted ODE against the solver's multipliers / node spacing."""
    corrected, _ = toy2_fits
    Np = toy2_fine.transcription.n_passive_modes
    nodes = torch.linspace(0.0, 2.0, Np + 2, dtype=torch.float64)
    path = integrate(Toy2LeastEffort(), corrected.initial_state, nodes)
    lam, _ = toy2_multiplier(path[:, 0], ONE, ONE)
    estimate = toy2_fine.multipliers[0] / (2.0 / (Np + 1))  # nu_i ~ Lambda(t_i) dt (trapezoid)
    interior = slice(Np // 10, Np - Np // 10)
    scale = lam[interior].abs().max()
    # measured 4e-3 relative to max |Lambda| (= 14.6)
    assert ((estimate[interior] - lam[interior]).abs().max() / scale).item() < 2e-2


def test_shoot_then_solve_recovers_the_shot():
    """Item 4 (b): integrate from chosen initial data, solve the boundary-value problem of the shot's end
    state, recover the trajectory and the effort."""
    z0 = torch.tensor([[0.3, 0.5, 0.0, 1.0, 0.2, 0.1, -0.2, 0.3, 0.0]], dtype=torch.float64)
    times = torch.linspace(0.0, 2.0, 201, dtype=torch.float64)
    shot = integrate(Toy2LeastEffort(), z0, times)[:, 0]
    assert shot[:, 3].min() > 0.5  # alpha_dot stays away from the ODE's singularity at alpha_dot = 0
    end = shot[-1]
    pb = te.ProblemBatch(te.models.SpringMasses(), z0[0, [0, 2]], end[[0, 2]], z0[0, [1, 3]], end[[1, 3]], t1=2.0)
    sol = te.solve(te.Transcription(pb.model, 20, 200), pb)
    out = sol.evaluate(times)
    dq = (out["position"][0, :, 0] - shot[:, 0]).abs().max().item()
    da = (out["position"][0, :, 1] - shot[:, 2]).abs().max().item()
    # measured 2.7e-6 and 1.6e-5 (1.2e-5, 8.3e-5 at N_a = 10); effort 0.1626870 against 0.1626822
    assert dq < 1e-5 and da < 5e-5
    assert float(sol.effort_converged[0]) == pytest.approx(float(end[8]), rel=1e-4)


# ---- item 5: the general system ---------------------------------------------------------------------
def _toy2_general_state(z4):
    """Item-4 state -> item-5 state (Q, Qd, Qdd, Q3, Lambda, Lambda_dot) for m = k = 1, full power."""
    d = toy2_state_derivatives(z4, 1.0, 1.0)
    lam, lam_rate = toy2_multiplier(z4, ONE.expand(z4.shape[0]), ONE.expand(z4.shape[0]))
    cols = [z4[:, 0], z4[:, 2], z4[:, 1], z4[:, 3], d["qdd"], d["add"], d["qddd"], d["addd"], lam, lam_rate]
    return torch.stack(cols, dim=1)


@pytest.mark.slow
def test_general_system_reproduces_the_toy2_ode():
    """Eq. 29 + Eq. 10 by autograd, from the same initial data as the item-4 ODE (no fitting)."""
    z4 = torch.tensor([[0.8, -1.0, 0.0, 1.5, 0.0898, -0.532, 1.669, -0.877, 0.0]], dtype=torch.float64)
    tr = te.Transcription(te.models.SpringMasses(), 2, 2)  # power "full", f = P^2
    system = LeastEffortSystem(tr, {"m": ONE, "k": ONE})
    z5 = _toy2_general_state(z4)
    assert system.invariants(z5).abs().max().item() < 1e-14
    times = torch.linspace(0.0, 0.5, 11, dtype=torch.float64)
    general = integrate(system, z5, times)[:, 0]
    reduced = integrate(Toy2LeastEffort(), z4, times)[:, 0]
    # measured 7e-12
    assert (general[:, 0] - reduced[:, 0]).abs().max().item() < 1e-9
    assert (general[:, 1] - reduced[:, 2]).abs().max().item() < 1e-9
    assert system.invariants(general[-1:]).abs().max().item() < 1e-10  # A_p, dA_p/dt do not drift


@pytest.mark.parametrize("power", ["full", "paper"])
def test_autograd_and_functorch_equations_agree(power):
    """The fast batched right-hand side equals the nested torch.func reference on the monkey."""
    tr = te.Transcription(te.models.LazyMonkey(), 2, 2, power=power)
    system = LeastEffortSystem(tr, {})
    z = torch.tensor(
        [[0.3, 0.2, 0.1, 0.8, 0.05, -0.1, 0.2, 0.1, 0.5, -0.2], [-0.4, 0.9, 0.3, -1.2, 0.1, 0.2, -0.3, 0.4, -1.0, 0.3]],
        dtype=torch.float64,
    )
    fast = system(torch.zeros(()), z)[:, 6:8]
    reference = system.reference_derivatives(z)[:, :2]
    assert (fast - reference).abs().max().item() < 1e-10 * (1 + reference.abs().max().item())


@pytest.mark.slow
def test_general_system_on_toy1_follows_the_closed_form():
    """No passive coordinate: Eq. 29 alone is the 4th-order Eq. 39; from the closed form's jet at t = 1.0
    it follows the arch (v ~ sqrt near the ends, so stay in the interior)."""
    m, t0, t1, x0, x1 = 1.3, 0.5, 2.5, 0.2, 1.0

    def position(t):
        return toy1_rest_to_rest(t, t0, t1, x0, x1, m)["position"]

    start = torch.tensor([1.0], dtype=torch.float64)
    jet, f = [], position
    for _ in range(4):
        jet.append(f(start))
        f = (lambda g: lambda s: torch.func.jvp(g, (s,), (torch.ones_like(s),))[1])(f)
    system = LeastEffortSystem(te.Transcription(te.models.FreeMass(), 2, 2), {"m": torch.tensor([m])})
    z0 = torch.stack(jet, dim=1).to(torch.float64)  # (1, 4): alpha, v, a, jerk
    times = torch.linspace(1.0, 1.4, 9, dtype=torch.float64)
    path = integrate(system, z0, times)[:, 0, 0]
    assert (path - position(times)).abs().max().item() < 1e-9


def test_general_system_is_singular_for_two_active_coordinates():
    """D_a = 2 (three-link chain): psi_QddQdd = f'' u u^T has rank one, the highest derivatives are not
    determined; D_a = 1 (monkey) is regular away from alpha_dot = 0."""
    g = torch.Generator().manual_seed(1)
    chain = LeastEffortSystem(te.Transcription(te.models.HangingChain(3), 2, 2), {})
    p = {k: torch.full((3,), v, dtype=torch.float64) for k, v in chain.model.parameters.items()}
    chain.parameters = p
    z = 0.5 * torch.randn(3, chain.state_size, generator=g, dtype=torch.float64)
    assert chain.regularity(z).max().item() < 1e-12
    monkey = LeastEffortSystem(te.Transcription(te.models.LazyMonkey(), 2, 2), {})
    zm = 0.5 * torch.randn(3, monkey.state_size, generator=g, dtype=torch.float64)
    zm[:, 3] = torch.tensor([0.8, -1.1, 0.6])  # alpha_dot
    assert monkey.regularity(zm).min().item() > 1e-6
    zm[:, 3] = 0.0
    assert monkey.regularity(zm).max().item() < 1e-12


@pytest.mark.slow
def test_general_system_fits_a_monkey_solution_in_a_window():
    """Item 5 on the monkey: a one-unit arc of a least-effort swing (boundary states taken from a
    rest-to-rest swing at t = 0.5 and 1.5, so alpha_dot stays in [0.69, 1.5]) solved with N_a = 10; the
    general system's free initial data (alpha_ddot, alpha''', Lambda, Lambda_dot) at t = 0.25 are fitted
    over [0.25, 0.75], starting from the basis and the solver's multipliers.

    Measured (this code and 07be1af alike; the figures in 07be1af's message, 1.6e-3, 6.6e-6, Lambda 20.3
    against 21.5, came from an earlier script and are not reproduced): the first estimate tracks to
    8.6e-4, the fit (5 Levenberg-Marquardt iterations, ~13 s) to 3.7e-6; fitted Lambda 17.39 against
    17.68 from the multipliers (1.7%); Lambda_dot is weakly determined by one window (-94 fitted, -116
    estimated), so it is not asserted; min regularity along the fit 0.117."""
    model = te.models.LazyMonkey()
    pb = te.ProblemBatch(
        model, [-0.15372, 0.49728], [-0.41161, 1.49775], [-0.39116, 1.29381], [-0.12215, 0.69379], t1=1.0
    )
    tr = te.Transcription(model, 10, 50)
    sol = te.solve(tr, pb)
    ta, width, h = 0.25, 0.5, 1e-3
    state = sol.evaluate(torch.tensor([ta - h, ta, ta + h], dtype=torch.float64))
    Q, Qd = state["position"][:, 1], state["velocity"][:, 1]
    acceleration = state["acceleration"][0]
    jerk = (acceleration[2] - acceleration[0]) / (2 * h)  # interior: the basis is smooth here
    # Lambda(t_i) ~ nu_i / dt at the collocation nodes; a quadratic through the nearby nodes
    Np = tr.n_passive_modes
    nodes = torch.linspace(0.0, 1.0, Np + 2, dtype=torch.float64)
    near = (nodes - ta).abs() < 0.15
    lam_nodes = sol.multipliers[0] / (1.0 / (Np + 1))
    X = torch.stack([torch.ones_like(nodes[near]), nodes[near] - ta, (nodes[near] - ta) ** 2], dim=1)
    coefficients = torch.linalg.lstsq(X, lam_nodes[near][:, None]).solution[:, 0]
    guess = torch.stack([acceleration[1, 1], jerk[1], coefficients[0], coefficients[1]])[None]

    system = LeastEffortSystem(tr, {})

    def build(theta, index):
        R = theta.shape[0]
        return system.initial_state(
            Q.expand(R, -1), Qd.expand(R, -1), theta[:, 0:1], theta[:, 1:2], theta[:, 2:3], theta[:, 3:4]
        )

    times = ta + torch.linspace(0.0, width, 11, dtype=torch.float64)
    target = sol.evaluate(times)["position"][0][:, None, :]
    first = integrate(system, build(guess, None), times, rtol=1e-8, atol=1e-10)
    first_error = (first[..., :2] - target).abs().max().item()
    fit = fit_initial_data(
        lambda index: system,
        build,
        lambda z: z[..., :2],
        times,
        target,
        guess,
        rtol=1e-8,
        atol=1e-10,
        max_iterations=5,
    )
    error = float(fit.max_error[0])
    assert error < 3e-5
    assert first_error > 30 * error
    assert float(fit.parameters[0, 2]) == pytest.approx(float(guess[0, 2]), rel=0.05)
    assert system.regularity(fit.trajectory[:, 0]).min().item() > 1e-4
