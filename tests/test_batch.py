"""Batches: B problems at once equal B single solves; one bad element never corrupts the others."""

import math

import problems as P
import pytest
import torch

import torch_effort as te


@pytest.fixture(scope="module")
def poisoned_batch():
    """256 perturbed toy-2 problems; element 17 poisoned with a NaN boundary value."""
    clean = P.toy2_family(256, seed=1)
    start = clean.start_position.clone()
    start[17, 0] = math.nan
    bad = te.ProblemBatch(
        clean.model,
        start,
        clean.end_position,
        clean.start_velocity,
        clean.end_velocity,
        clean.t0,
        clean.t1,
        clean.parameters,
    )
    return clean, bad


@pytest.fixture(scope="module")
def poisoned_solutions(toy2_transcription, poisoned_batch):
    clean, bad = poisoned_batch
    return te.solve(toy2_transcription, clean, throw=False), te.solve(toy2_transcription, bad, throw=False)


@pytest.mark.slow
def test_poisoned_element_gets_nonfinite_status(poisoned_solutions):
    clean_sol, bad_sol = poisoned_solutions
    statuses = bad_sol.statuses()
    assert statuses[17] == te.Status.NONFINITE_INPUT
    others = [s for i, s in enumerate(statuses) if i != 17]
    assert all(s == te.Status.CONVERGED for s in others)
    assert "NONFINITE_INPUT" in bad_sol.failure_message()


@pytest.mark.slow
def test_poison_leaves_the_others_identical(poisoned_solutions):
    clean_sol, bad_sol = poisoned_solutions
    keep = torch.tensor([i for i in range(256) if i != 17])
    torch.testing.assert_close(bad_sol.effort[keep], clean_sol.effort[keep], rtol=1e-12, atol=0)
    torch.testing.assert_close(bad_sol.coefficients[keep], clean_sol.coefficients[keep], rtol=1e-9, atol=1e-12)
    assert torch.equal(bad_sol.iterations[keep], clean_sol.iterations[keep])


@pytest.mark.slow
def test_batch_equals_single_solves(toy2_transcription, poisoned_batch, poisoned_solutions):
    """The batch's efforts match single solves (<= 1e-9 relative); a spread of 12 elements is re-solved
    alone (the other 243 are covered by the clean-vs-poisoned comparison above)."""
    clean, _ = poisoned_batch
    _, bad_sol = poisoned_solutions
    for i in range(3, 256, 23):
        if i == 17:
            continue
        single = te.solve(toy2_transcription, clean.take(torch.tensor([i])))
        assert abs(float(single.effort[0] / bad_sol.effort[i]) - 1) <= 1e-9, i


@pytest.mark.slow
def test_infeasible_element_in_a_batch():
    """A hand-stand in T = 3 (impossible) next to a feasible swing: only the first fails."""
    model = te.models.LazyMonkey()
    tr = te.Transcription(model, 6, 60, power="paper")
    batch = te.ProblemBatch(
        model, [[0.0, 0.0], [0.0, 0.3]], [[math.pi, 0.0], [0.8, -0.3]], t1=torch.tensor([3.0, 12.0])
    )
    solver = te.AugmentedLagrangian(max_iterations=200)
    sol = te.solve(tr, batch, solver=solver, throw=False)
    assert sol.statuses()[0] != te.Status.CONVERGED
    assert sol.statuses()[1] == te.Status.CONVERGED
    with pytest.raises(te.SolveError, match=r"1 of 2 problems did not converge:\n  element 0"):
        sol.error_if_failed()
    alone = te.solve(tr, batch.take(torch.tensor([1])), solver=solver)
    assert abs(float(alone.effort[0] / sol.effort[1]) - 1) <= 1e-9


class _CountingSprings(te.models.SpringMasses):
    calls = 0

    def kinetic_energy(self, Q, Qdot, p):
        type(self).calls += 1
        return super().kinetic_energy(Q, Qdot, p)


def test_model_is_evaluated_once_per_pass_whatever_the_batch_size():
    """No Python loop over elements or nodes: the model function is traced the same number of times
    for a batch of 1 and a batch of 16 over the same iterations."""
    model = _CountingSprings()
    tr = te.Transcription(model, 4, 40)
    counts = []
    for B in (1, 16):
        base = P.toy2_family(B, seed=2)
        pb = te.ProblemBatch(
            model, base.start_position, base.end_position, base.start_velocity, base.end_velocity, 0.0, 2.0
        )
        data = tr.prepare(pb)
        x = torch.zeros(B, tr.n_variables, dtype=torch.float64)
        _CountingSprings.calls = 0
        tr.derivatives(data, x)
        tr.objective_and_constraints(data, x)
        counts.append(_CountingSprings.calls)
    assert counts[0] == counts[1] > 0


def test_failure_is_loud_by_default_and_readable_with_throw_false():
    tr = te.Transcription(te.models.SpringMasses(), 4, 40)
    pb = P.toy2_family(3, seed=4)
    solver = te.AugmentedLagrangian(max_iterations=2)
    with pytest.raises(te.SolveError, match=r"3 of 3 problems did not converge:\n  element 0: MAX_ITERATIONS") as err:
        te.solve(tr, pb, solver=solver)
    assert err.value.solution.statuses() == [te.Status.MAX_ITERATIONS] * 3
    sol = te.solve(tr, pb, solver=solver, throw=False)
    assert sol.iterations.tolist() == [2, 2, 2]
    assert te.Status.MAX_ITERATIONS.message.startswith("stopped at the iteration limit")
