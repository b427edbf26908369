"""Verification of solutions by passive re-simulation with torchdiffeq and a dense physics residual (issue 3).

Figures measured on this machine are quoted next to the assertions; brackets are two-sided so a test
fails if the numbers move away from what the docs claim in either direction.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import problems
import pytest
import torch
from torch.func import vmap

import torch_effort as te
from torch_effort.verification import (
    Tolerances,
    _batched_passive_acceleration,
    dense_residual,
    dense_residual_of,
    passive_acceleration,
    resimulate_passive,
    verify,
)


@pytest.fixture(scope="module")
def toy2_report(toy2_paper_solution):
    return verify(toy2_paper_solution)


@pytest.fixture(scope="module")
def family_solution():
    pb = problems.toy2_family(2, seed=2)
    return te.solve(te.Transcription(pb.model, 10, 100), pb)


@pytest.fixture(scope="module")
def family_report(family_solution):
    return verify(family_solution)


@pytest.fixture(scope="module")
def monkey_solution(monkey_handstand_solutions):
    """The hand-stand from zero with the converged (default Gauss-Legendre) rule, Eq. 69 power."""
    return monkey_handstand_solutions["gauss"]


@pytest.fixture(scope="module")
def monkey_report(monkey_solution):
    return verify(monkey_solution)


@pytest.fixture(scope="module")
def monkey_simpson_report(monkey_handstand_solutions):
    """The hand-stand as the paper's code sets it up: Simpson(24)."""
    return verify(monkey_handstand_solutions["simpson24"])


# ---- toy 2: the reference figures -----------------------------------------------------------------
@pytest.mark.slow
def test_toy2_resimulates_within_tolerance(toy2_report):
    r = toy2_report
    assert r.all_passed
    # measured 6.15e-5 (max |dq|) and 5.60e-5 (end state); issue 3 quotes 6e-5 and 5e-5
    assert 3e-5 < float(r.deviation[0]) < 1e-4
    end = max(float(r.end_position_error[0]), float(r.end_velocity_error[0]))
    assert 2e-5 < end < 1e-4
    # a 2-unit horizon is a single 5-unit window: windowed == whole horizon
    assert float(r.windowed_deviation[0]) == float(r.deviation[0])


def test_toy2_dense_residual_exceeds_node_violation(toy2_report):
    """Exact at the nodes, not between them: measured 1e-11 at the nodes, 7.1e-3 in the first interval."""
    r = toy2_report
    assert float(r.node_violation[0]) < 1e-9
    assert 1e-3 < float(r.dense_residual[0]) < Tolerances().dense_residual
    assert float(r.dense_residual[0]) > 1e6 * float(r.node_violation[0])


def test_dense_residual_of_coefficients_is_the_solutions_and_sees_a_perturbed_label(family_solution):
    """The same figure from bare coefficients (a dataset's labels), in chunks or at once; a label moved
    by 1e-2 in one passive coefficient obeys Newton neither at the nodes nor between them (measured
    8.6e-3 and 8.0e-3 for the two solutions, 61.5 moved)."""
    sol = family_solution
    tr = sol.transcription
    want = dense_residual(sol)
    assert torch.equal(dense_residual_of(tr, sol.problems, sol.coefficients), want)
    torch.testing.assert_close(dense_residual_of(tr, sol.problems, sol.coefficients, chunk=1), want, rtol=1e-12, atol=0)
    assert float(want.max()) < Tolerances().dense_residual
    moved = sol.coefficients.clone()
    moved[1, 50] += 1e-2  # a passive mode's (the layout: 100 passive, then 10 active)
    got = dense_residual_of(tr, sol.problems, moved)
    assert float(got[0]) == pytest.approx(float(want[0]), rel=1e-12) and float(got[1]) > 1.0
    with pytest.raises(ValueError, match=r"coefficients: expected shape \(2, 110\) for 2 problems, got \(2, 109\)"):
        dense_residual_of(tr, sol.problems, sol.coefficients[:, 1:])
    with pytest.raises(ValueError, match="chunk: expected an integer >= 1, got 0"):
        dense_residual_of(tr, sol.problems, sol.coefficients, chunk=0)


@pytest.mark.slow
def test_resimulation_is_not_limited_by_the_integrator(toy2_paper_solution):
    """Tightening rtol by 100x changes the deviation by far less than the deviation itself."""
    loose = resimulate_passive(toy2_paper_solution, rtol=1e-8, atol=1e-10)
    tight = resimulate_passive(toy2_paper_solution, rtol=1e-10, atol=1e-12)
    assert abs(float(loose.deviation[0]) - float(tight.deviation[0])) < 1e-7
    assert tight.ode_steps > loose.ode_steps


# ---- the passive acceleration --------------------------------------------------------------------
@pytest.mark.parametrize(
    "model, limits",
    [
        (te.models.SpringMasses(m=1.3, k=0.7), None),
        (te.models.LazyMonkey(), None),
        (te.models.LazyMonkey(), {"alpha": (-2.0, 2.5)}),
        (te.models.HangingChain(3), None),
        (
            te.FunctionModel(
                ["q"],
                ["alpha"],
                kinetic_energy=lambda Q, Qd, p: 0.5 * p["m"] * (Qd**2).sum() + 0.1 * Q[0] ** 2 * Qd[1] ** 2,
                potential_energy=lambda Q, p: 0.5 * (Q[0] - Q[1]) ** 2,
                nonconservative_force=lambda Q, Qd, p: torch.stack([-0.3 * Qd[0] * (1 + Q[1] ** 2), -0.1 * Qd[1]]),
                parameters={"m": 1.2},
            ),
            None,
        ),
    ],
    ids=["toy2", "monkey", "monkey-joint-limits", "chain3", "friction"],
)
def test_passive_acceleration_solves_lagrange(model, limits):
    """The batched autograd path equals the node_physics path, and A_p(q_ddot) = 0 holds."""
    tr = te.Transcription(model, 2, 4, joint_limits=limits)
    g = torch.Generator().manual_seed(0)
    E, D, Dp = 5, model.n_coordinates, model.n_passive
    y = 0.5 * torch.randn(E, 3, D, generator=g, dtype=torch.float64)
    q, qd = y[:, 0, :Dp].clone(), y[:, 1, :Dp].clone()
    p = {k: torch.full((E,), v, dtype=torch.float64) for k, v in model.parameters.items()}
    fast = _batched_passive_acceleration(tr, y, q, qd, p)
    reference = vmap(lambda yy, a, b, pp: passive_acceleration(tr, yy, a, b, pp))(y, q, qd, p)
    assert (fast - reference).abs().max().item() < 1e-11
    state = y.clone()
    state[:, 0, :Dp], state[:, 1, :Dp], state[:, 2, :Dp] = q, qd, fast
    force = vmap(lambda yy, pp: tr.node_physics(yy, pp)[3])(state, p)
    assert force[:, :Dp].abs().max().item() < 1e-11


# ---- batches, failures and the report ------------------------------------------------------------
@pytest.mark.slow
def test_batch_equals_single_elements(family_solution, family_report):
    batch = family_report
    assert batch.all_passed
    for i in range(family_solution.batch_size):
        single = verify(family_solution[i])
        for name in ("deviation", "end_position_error", "end_velocity_error", "dense_residual", "node_violation"):
            # batch rows share one adaptive step sequence: agreement to the integrator tolerance, not bitwise
            assert abs(float(getattr(single, name)[0]) - float(getattr(batch, name)[i])) < 1e-8, name


@pytest.mark.slow
def test_perturbed_coefficients_fail(toy2_paper_solution, toy2_report):
    bad = dataclasses.replace(toy2_paper_solution, coefficients=toy2_paper_solution.coefficients + 1e-3)
    report = verify(bad)
    assert not report.all_passed
    # a 1e-3 shift of the 100th passive mode alone moves q_ddot by ~ (100 pi / 2)^2 1e-3 = 25
    assert float(report.dense_residual[0]) > 1.0
    assert float(report.node_violation[0]) > 1.0
    assert float(report.deviation[0]) > 10 * float(toy2_report.deviation[0])
    why = report.failures()[0]
    assert any(w.startswith("dense |A_p|") for w in why) and any(w.startswith("window deviation") for w in why)
    assert "dense |A_p|" in report.format_table().splitlines()[2]


@pytest.mark.slow
def test_nonfinite_element_fails_alone(family_solution, family_report):
    x = family_solution.coefficients.clone()
    x[1, 3] = math.nan
    report = verify(dataclasses.replace(family_solution, coefficients=x))
    assert report.passed.tolist() == [True, False]
    assert math.isnan(float(report.deviation[1])) and math.isnan(float(report.windowed_deviation[1]))
    assert math.isnan(float(report.dense_residual[1]))
    assert report.failures() == [[], ["not finite"]]
    assert abs(float(report.deviation[0]) - float(family_report.deviation[0])) < 1e-8


def test_report_prints_and_serialises(toy2_report):
    d = toy2_report.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["elements"][0]["deviation"] == pytest.approx(float(toy2_report.deviation[0]))
    assert d["passed"] is True and d["tolerances"] == {"deviation": 1e-4, "end_state": 1e-4, "dense_residual": 1e-2}
    assert set(d["elements"][0]) >= {"passed", "status", "dense_residual", "windowed_deviation", "end_position_error"}
    table = toy2_report.format_table()
    assert "passed 1/1" in table and "CONVERGED" in table and "6.15e-05" in table
    assert d["elements"][0]["failed"] == [] and toy2_report.failures() == [[]]


def test_nan_fields_serialise_as_null(family_solution):
    x = family_solution.coefficients.clone()
    x[0, 0] = math.nan
    d = verify(dataclasses.replace(family_solution, coefficients=x)[0]).to_dict()
    assert d["elements"][0]["deviation"] is None and d["passed"] is False
    json.dumps(d, allow_nan=False)


def test_free_mass_has_nothing_to_resimulate():
    model = te.models.FreeMass()
    sol = te.solve(te.Transcription(model, 4, 4), te.ProblemBatch(model, [0.0], [1.0], t0=0.0, t1=1.0))
    report = verify(sol)
    assert report.all_passed
    assert float(report.deviation[0]) == 0.0 and float(report.dense_residual[0]) == 0.0


def test_bad_arguments_are_errors(toy2_paper_solution):
    with pytest.raises(ValueError, match="window"):
        verify(toy2_paper_solution, window=0.0)
    with pytest.raises(ValueError, match="points_per_interval"):
        resimulate_passive(toy2_paper_solution, points_per_interval=0)


def test_dense_grid_contains_the_nodes(toy2_paper_solution):
    """With one point per interval the dense grid is exactly the collocation nodes."""
    assert float(dense_residual(toy2_paper_solution, points_per_interval=1)[0]) < 1e-9


# ---- the lazy monkey -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def monkey_swing():
    """A small rest-to-rest swing, q: 0 -> 0.1, alpha: 0 -> 0.2 in 5 time units (N_a = 8, N_p = 40)."""
    model = te.models.LazyMonkey()
    pb = te.ProblemBatch(model, [0.0, 0.0], [0.1, 0.2], t0=0.0, t1=5.0)
    return te.solve(te.Transcription(model, 8, 40), pb)


@pytest.mark.slow
def test_monkey_swing_resimulates_to_the_integrator_tolerance(monkey_swing):
    """At rest at both ends the basis' boundary jerk is the physical one (both vanish), so there is no
    boundary layer: measured dense |A_p| 7.1e-8, re-simulation 4.8e-11 (whole; velocity 4.8e-10, end
    state 1.7e-11) and 7.1e-11 (windows of 2), against 6e-5 on toy 2 whose boundary velocities move."""
    report = verify(monkey_swing, window=2.0)
    assert report.all_passed
    assert float(report.dense_residual[0]) < 1e-6
    assert float(report.deviation[0]) < 1e-8 and float(report.windowed_deviation[0]) < 1e-8
    assert float(report.velocity_deviation[0]) < 1e-8 and float(report.windowed_end_state_error[0]) < 1e-8
    assert int(resimulate_passive(monkey_swing, window=2.0).windows[0]) == 3  # 2 + 2 + 1


# ---- the monkey hand-stand -----------------------------------------------------------------------
@pytest.mark.slow
def test_monkey_handstand_whole_horizon_diverges_windows_do_not(monkey_report):
    """The hand-stand ends in an unstable equilibrium: re-simulated over 60 time units the passive angle
    ends far from pi (measured 4.73 rad on the solver's 6.856 optimum), restarted every 5 it stays
    within 2.24e-4 (IPOPT's 6.8195 optimum on the same transcription: 5.4 rad and 1.22e-4)."""
    r = monkey_report
    assert float(r.deviation[0]) > 1.0
    assert 1e-5 < float(r.windowed_deviation[0]) < 1e-3
    assert float(r.deviation[0]) > 1e3 * float(r.windowed_deviation[0])


@pytest.mark.slow
def test_monkey_handstand_fails_for_want_of_passive_modes(monkey_solution, monkey_report):
    """N_p = 120 under-resolves the passive angle, and verify says so.

    The solver's optimum (effort 6.856069) is exact at the 122 nodes (|C| 6e-13) but not between them:
    dense |A_p| 4.1e-3, largest at interval midpoints around t = 14.6, where the swing is fastest; the
    re-simulation restarted every 5 drifts by 2.24e-4 in [15, 20] (the other windows 1.9e-6 .. 6.6e-5),
    above the 1e-4 tolerance. The same optimum with more passive modes (warm start; measured effort
    6.856064 at N_p = 130, 140, 160, 200, 240) converges spectrally: dense |A_p| 1.4e-3, 6.6e-4, 1.5e-4,
    1.0e-5, 6.0e-7 and windowed deviation 1.0e-4, 2.9e-5, 1.1e-5, 7.6e-7, 1.7e-8."""
    r = monkey_report
    assert not r.all_passed
    why = r.failures()[0]
    assert any(w.startswith("window deviation") for w in why) and not any(w.startswith("dense") for w in why)
    assert float(r.node_violation[0]) < 1e-9
    assert 1e-3 < float(r.dense_residual[0]) < Tolerances().dense_residual
    assert 1e-4 < float(r.windowed_deviation[0]) < 5e-4
    # the same optimum with N_p = 160: extend the passive series by zeros and re-solve
    tr = te.Transcription(te.models.LazyMonkey(), 12, 160, power="paper")
    passive, active = monkey_solution.transcription.split(monkey_solution.coefficients)
    initial = torch.cat([torch.nn.functional.pad(passive, (0, 40)).flatten(1), active.flatten(1)], dim=1)
    finer = te.solve(tr, monkey_solution.problems, initial=initial)
    assert float(finer.effort[0]) == pytest.approx(float(monkey_solution.effort[0]), rel=1e-5)
    dense = float(dense_residual(finer)[0])
    windowed = resimulate_passive(finer, window=5.0)
    assert dense < 0.1 * float(r.dense_residual[0])  # measured 1.5e-4
    assert float(windowed.deviation[0]) < 0.2 * Tolerances().deviation  # measured 1.1e-5
    assert float(windowed.end_state_error[0]) < 0.2 * Tolerances().end_state


@pytest.mark.slow
def test_monkey_simpson24_solution_violates_physics_between_nodes(monkey_simpson_report):
    """Simpson(24) (the paper's code) samples the effort at 25 points over 60 time units; the optimum it
    finds is exact at the 122 nodes but not between them (measured 4.8 on the solver's current
    Simpson optimum): verification fails it."""
    r = monkey_simpson_report
    assert float(r.node_violation[0]) < 1e-9
    assert float(r.dense_residual[0]) > 1e-2
    assert not r.all_passed


@pytest.mark.slow
def test_shorter_windows_track_closer(monkey_solution, monkey_report):
    """Restarting every time unit tracks closer than every five (measured on the 6.856 optimum: 8.2e-5
    with windows of 1, 2.24e-4 with windows of 5)."""
    one = resimulate_passive(monkey_solution, window=1.0)
    assert int(one.windows[0]) == 60
    assert float(one.deviation[0]) < 0.9 * float(monkey_report.windowed_deviation[0])


# ---- bounded work (issue 21) --------------------------------------------------------------------
def _toy2_over(T: float) -> te.Solution:
    bc = (problems.TOY2_START, problems.TOY2_END, problems.TOY2_START_VELOCITY, problems.TOY2_END_VELOCITY)
    pb = te.ProblemBatch(te.models.SpringMasses(), *bc, t0=0.0, t1=T)
    return te.solve(te.Transcription(te.models.SpringMasses(), 10, 100), pb, throw=False)


@pytest.mark.slow
def test_a_verification_that_would_take_hours_is_refused_before_it_starts():
    """Toy 2 over T = 1e6: verify's work grows with T (1 s at T = 2, 131 s at T = 1000; about 36 h
    here) and it did not return. Now its probes estimate the time within seconds and it is refused,
    naming the estimate and the override; the memory is estimated before anything runs."""
    from torch_effort.verification import VerificationRefused

    sol = _toy2_over(1e6)
    start = time.perf_counter()
    with pytest.raises(VerificationRefused, match=r"verify: estimated .* h\) for 1 element\(s\) \(200000 windows") as e:
        verify(sol)
    assert time.perf_counter() - start < 60
    assert "exceeds max_seconds = 3600 s. Pass max_seconds=None to run it anyway" in str(e.value)
    with pytest.raises(VerificationRefused, match=r"verify: estimated memory .* GiB .* exceeds max_memory"):
        verify(sol, max_memory=1 << 20)
    assert isinstance(e.value, ValueError)


def test_time_limit_stops_the_re_simulation_and_says_so():
    """T = 100 takes about 40 s to verify here; with time_limit = 3 s it returns after about that, its
    whole-horizon re-simulation (and the windowed one, unless it finished in time) not verified (NaN,
    no element passes, the failures say why), the residuals computed."""
    sol = _toy2_over(100.0)
    report = verify(sol, time_limit=3.0)
    assert report.wall_time < 3.0 + 10.0  # the residuals and one right-hand side evaluation past the deadline
    assert "whole-horizon re-simulation" in report.unfinished
    assert set(report.unfinished) <= {"whole-horizon re-simulation", "windowed re-simulation"}
    assert not report.all_passed and math.isnan(float(report.deviation[0]))
    assert report.failures()[0][0].startswith("not verified: the ") and "time limit (3 s)" in report.failures()[0][0]
    assert math.isfinite(float(report.dense_residual[0])) and math.isfinite(float(report.node_violation[0]))
    d = report.to_dict()
    assert d["time_limit"] == 3.0 and set(d["unfinished"]) == set(report.unfinished)
    assert "stopped at the time limit" in report.format_table()


def test_a_short_verification_is_timed_by_its_probe_and_unchanged(toy2_paper_solution, toy2_report):
    """A verification shorter than its probe runs once: the estimate is its own time, and the figures
    are those of a verification without any limit."""
    from torch_effort.verification import estimate_verification

    estimate = estimate_verification(toy2_paper_solution)
    assert estimate.reached == {"whole-horizon re-simulation": 1.0} and estimate.windows == 0
    assert 0 < estimate.total_seconds() < 60 and estimate.memory_bytes > 0
    limited = verify(toy2_paper_solution, time_limit=600.0, max_seconds=600.0)
    assert limited.unfinished == () and limited.estimate.reached["whole-horizon re-simulation"] == 1.0
    for name in ("deviation", "windowed_deviation", "dense_residual"):
        torch.testing.assert_close(getattr(limited, name), getattr(toy2_report, name), rtol=0, atol=0)
