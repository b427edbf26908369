"""Model checks (issue 9, "tried as a new user would"): a non-physical or untransformable model, a
transcription of another model, a non-smooth effort rate and an oversized transcription are errors
that name the argument, what was expected and what was given."""

from __future__ import annotations

import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import InstantiationException

import torch_effort as te
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_run


# ---- parameter domains -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: te.models.SpringMasses(m=-1), r"SpringMasses: parameter 'm': expected > 0 .*got -1\.0"),
        (lambda: te.models.SpringMasses(m=0.0), r"parameter 'm': expected > 0 .*got 0\.0"),
        (lambda: te.models.SpringMasses(k=-1), r"parameter 'k': expected >= 0 .*got -1\.0"),
        (lambda: te.models.FreeMass(m=-2.0), r"FreeMass: parameter 'm': expected > 0 .*got -2\.0"),
        (lambda: te.models.HangingChain(3, length2=-1.0), r"HangingChain: parameter 'length2': expected > 0"),
        (lambda: te.models.HangingChain(3, length1=0.0), r"parameter 'length1': expected > 0 .*got 0\.0"),
        (lambda: te.models.HangingChain(2, mass2=-6.0), r"parameter 'mass2': expected > 0 .*got -6\.0"),
        (lambda: te.models.HangingChain(2, g=-1.0), r"parameter 'g': expected >= 0 .*got -1\.0"),
    ],
)
def test_built_in_parameters_outside_their_domain(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_zero_spring_and_zero_gravity_are_physical():
    te.models.SpringMasses(k=0.0)
    te.models.HangingChain(2, g=0.0)


def test_per_problem_parameters_are_checked():
    model = te.models.SpringMasses()
    m = torch.tensor([1.0, 2.0, -3.0])
    with pytest.raises(ValueError, match=r"parameters\['m'\] \(element 2\): expected > 0 .*got -3\.0"):
        te.ProblemBatch(model, torch.zeros(3, 2), torch.ones(3, 2), parameters={"m": m})
    with pytest.raises(ValueError, match=r"parameters\['k'\]: expected >= 0 .*got -1\.0"):
        te.ProblemBatch(model, [0.0, 0.0], [1.0, 1.0], parameters={"k": -1.0})
    # a non-finite value is non-finite input (its own status), not a domain error
    pb = te.ProblemBatch(model, torch.zeros(2, 2), torch.ones(2, 2), parameters={"m": torch.tensor([1.0, math.nan])})
    assert pb.finite.tolist() == [True, False]


def test_function_model_declares_domains():
    def kinetic(Q, Qd, p):
        return 0.5 * p["m"] * (Qd**2).sum()

    def model(m, domains):
        return te.FunctionModel(["q"], ["a"], kinetic_energy=kinetic, parameters={"m": m}, parameter_domains=domains)

    with pytest.raises(ValueError, match=r"FunctionModel: parameter 'm': expected > 0 .*got -1\.0"):
        model(-1.0, {"m": "positive"})
    with pytest.raises(ValueError, match=r"parameter_domains\['m'\]: expected one of .*got 'strictly positive'"):
        model(1.0, {"m": "strictly positive"})
    with pytest.raises(ValueError, match=r"parameter_domains: unknown parameter 'mass'"):
        model(1.0, {"mass": "positive"})
    assert model(-1.0, None).parameters == {"m": -1.0}  # undeclared: any real value


def _compose(overrides):
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_model_checks"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["model.m=-1"], r"parameter 'm': expected > 0 .*got -1\.0"),
        (["model.k=-1"], r"parameter 'k': expected >= 0 .*got -1\.0"),
        (["model=hanging_chain", "model.parameters={length2:0.0}", "problem=explicit"], r"'length2': expected > 0"),
    ],
)
def test_cli_rejects_non_physical_parameters(overrides, match):
    with pytest.raises(InstantiationException, match=match):
        build_run(_compose(overrides))


# ---- the mass matrix -----------------------------------------------------------------------------------
def _spring(kinetic, **kwargs):
    return te.FunctionModel(
        ["q"], ["alpha"], kinetic_energy=kinetic, potential_energy=lambda Q, p: 0.5 * (Q[0] - Q[1]) ** 2, **kwargs
    )


def test_indefinite_kinetic_energy_is_refused_before_solving():
    model = _spring(lambda Q, Qd, p: 0.5 * (Qd[1] ** 2 - Qd[0] ** 2))  # converged with effort 55681 before
    tr = te.Transcription(model, 4)
    pb = te.ProblemBatch(model, [[0.0, 0.0], [0.1, 0.0]], [[1.0, 1.0], [1.0, 1.0]])
    with pytest.raises(
        ValueError,
        match=r"problems: mass matrix d\^2L/dQdot\^2 not positive definite \(eigenvalue -1\) along coordinate 'q' "
        r"at the start state of element 0",
    ):
        te.solve(tr, pb, throw=False)


def test_massless_passive_coordinate_is_a_clear_error():
    # m = 0 ended NONFINITE without saying why; a built-in model refuses it as a parameter, a
    # FunctionModel at the boundary states
    model = _spring(
        lambda Q, Qd, p: 0.5 * p["m"] * Qd[1] ** 2 + 0.5 * p["mq"] * Qd[0] ** 2, parameters={"m": 1, "mq": 1}
    )
    tr = te.Transcription(model, 4)
    pb = te.ProblemBatch(model, [[0.0, 0.0]] * 3, [[1.0, 1.0]] * 3, parameters={"mq": torch.tensor([1.0, 1.0, 0.0])})
    with pytest.raises(ValueError, match=r"singular .* along coordinate 'q' at the start state of element 2"):
        te.solve(tr, pb)
    with pytest.raises(ValueError, match=r"parameters\['m'\] \(element 1\): expected > 0"):
        te.ProblemBatch(te.models.SpringMasses(), torch.zeros(2, 2), torch.ones(2, 2), parameters={"m": [1.0, 0.0]})


def test_mass_matrix_indefinite_along_the_motion_is_a_status():
    # M = 1 - 8 alpha (1 - alpha): positive at alpha = 0 and 1, -1 at alpha = 1/2; the solve converges
    model = te.FunctionModel(
        [], ["alpha"], kinetic_energy=lambda Q, Qd, p: 0.5 * (1 - 8 * Q[0] * (1 - Q[0])) * Qd[0] ** 2
    )
    tr = te.Transcription(model, 4)
    pb = te.ProblemBatch(model, [[0.0], [0.0]], [[1.0], [0.1]])
    sol = te.solve(tr, pb, throw=False)
    assert sol.statuses() == [te.Status.INDEFINITE_MASS, te.Status.CONVERGED]
    reason = sol.reason(te.Status.INDEFINITE_MASS)
    assert "element 0: mass matrix" in reason and "along coordinate 'alpha' at t0 + 0.5" in reason
    with pytest.raises(te.SolveError, match=r"element 0: INDEFINITE_MASS"):
        sol.error_if_failed()


def test_mass_matrix_check_is_batched():
    model = te.models.SpringMasses()
    Q = torch.zeros(4, 2, dtype=torch.float64)
    p = {"m": torch.tensor([1.0, 0.0, -1.0, math.nan], dtype=torch.float64), "k": torch.ones(4, dtype=torch.float64)}
    check = model.mass_matrix_check(Q, Q, p)
    assert check.bad.tolist() == [False, True, True, True]
    assert check.eigenvalue[1:3].tolist() == [0.0, -1.0]
    assert math.isnan(check.eigenvalue[0]) and math.isnan(check.eigenvalue[3])  # not computed; not finite
    torch.testing.assert_close(check.share[:3], torch.tensor([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]], dtype=torch.float64))


# ---- a transcription of another model -----------------------------------------------------------------
def test_problems_of_another_model_are_refused():
    one = te.FunctionModel(["q"], ["alpha"], kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum())
    other = te.FunctionModel(["q"], ["alpha"], kinetic_energy=lambda Q, Qd, p: 2.0 * (Qd**2).sum())
    with pytest.raises(ValueError, match=r"problems.model: expected the transcription's model .*\(kinetic_energy: "):
        te.solve(te.Transcription(one, 3), te.ProblemBatch(other, [0.0, 0.0], [1.0, 1.0]))
    with pytest.raises(ValueError, match=r"\(active coordinates: \('phi2', 'phi3'\) against \('phi2',\)\)"):
        te.Transcription(te.models.HangingChain(3), 3).prepare(
            te.ProblemBatch(te.models.HangingChain(2), [0, 0], [1, 1])
        )
    with pytest.raises(ValueError, match=r"\(class: SpringMasses against FreeMass\)"):
        te.Transcription(te.models.SpringMasses(), 3).prepare(te.ProblemBatch(te.models.FreeMass(), [0.0], [1.0]))


def test_parameter_values_come_from_the_problems():
    """Another instance with other parameter values is the same model; the problems' values are used."""
    heavy = te.ProblemBatch(te.models.SpringMasses(m=5.0), [0.0, 0.0], [1.0, 1.0])
    data = te.Transcription(te.models.SpringMasses(m=1.0), 3).prepare(heavy)
    assert data.parameters["m"].tolist() == [5.0]


# ---- effort rates -----------------------------------------------------------------------------------
def test_callable_rate_must_be_smooth():
    model = te.models.SpringMasses()
    with pytest.raises(ValueError, match=r"must be smooth, twice continuously differentiable .* uses its Hessian"):
        te.Transcription(model, 3, effort_rate=te.CallableRate(lambda P: P.abs()))  # stalled 181 s before
    with pytest.raises(ValueError, match=r"twice continuously differentiable"):
        te.Transcription(model, 3, effort_rate=te.CallableRate(lambda P: torch.where(P > 0, P**2, 2 * P**2)))
    te.Transcription(model, 3, effort_rate=te.CallableRate(lambda P: P**2 + P**4))
    te.Transcription(model, 3, effort_rate=te.CallableRate(lambda P: torch.sqrt(P**2 + 1e-4) - 1e-2))


def test_callable_rate_signature_is_explained():
    with pytest.raises(TypeError, match=r"CallableRate.fn: expected fn\(P\) -> f, called with one 0-d tensor"):
        te.CallableRate(lambda P, A: P**2)
    with pytest.raises(ValueError, match=r"CallableRate.fn: expected fn\(P\) to return a 0-d tensor, got float"):
        te.CallableRate(lambda P: 0.0)


# ---- functions that torch.func cannot transform ----------------------------------------------------
def _branching_kinetic(Q, Qd, p):
    if Q[0] > 0:  # data-dependent control flow
        return 0.5 * (Qd**2).sum()
    return (Qd**2).sum()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kinetic_energy": _branching_kinetic}, r"FunctionModel.kinetic_energy: .*data-dependent Python control flow"),
        (
            {
                "kinetic_energy": lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
                "potential_energy": lambda Q, p: float(Q[0]) * Q[1],
            },
            r"FunctionModel.potential_energy: .*\.item\(\)/float\(\)/int\(\) on a tensor",
        ),
        ({"lagrangian": lambda Q, Qd, p: Qd[0].item() * (Qd**2).sum()}, r"FunctionModel.lagrangian: .*\.item\(\)"),
        (
            {
                "kinetic_energy": lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
                "nonconservative_force": lambda Q, Qd, p: -Qd if Qd[0] > 0 else Qd,
            },
            r"FunctionModel.nonconservative_force: .*control flow",
        ),
    ],
)
def test_untransformable_model_functions_fail_at_construction(kwargs, match):
    model = te.FunctionModel(["q"], ["alpha"], **kwargs)
    with pytest.raises(ValueError, match=match) as info:
        te.Transcription(model, 3)
    assert isinstance(info.value.__cause__, RuntimeError)  # the original error, chained


def test_untransformable_power_and_rate_fail_at_construction():
    model = te.models.SpringMasses()
    with pytest.raises(ValueError, match=r"power CallablePower.*control flow"):
        te.Transcription(model, 3, power=lambda Q, Qd, Qdd, A, p: (Qd * A).sum() if Q[0] > 0 else (Qd * A).sum())
    with pytest.raises(ValueError, match=r"effort_rate CallableRate: .*\.item\(\)"):
        te.Transcription(model, 3, effort_rate=te.CallableRate(lambda P: P**2 * (1 + 0 * P.item())))


class _BranchingSubclass(te.LagrangianModel):
    passive, active = ("q",), ("alpha",)

    def kinetic_energy(self, Q, Qd, p):
        return 0.5 * (Qd**2).sum() * (2.0 if float(Qd[0]) > 0 else 1.0)


def test_untransformable_subclass_fails_at_construction():
    with pytest.raises(ValueError, match=r"_BranchingSubclass.kinetic_energy: .*\.item\(\)"):
        te.Transcription(_BranchingSubclass(), 3)


# ---- size ------------------------------------------------------------------------------------------
def test_oversized_transcription_is_refused_before_building():
    """N_a = 500 built for 155 s and 3.9 GB, then did not solve in 300 s; now refused at once."""
    with pytest.raises(
        ValueError,
        match=r"Transcription\(n_active_modes=500, n_passive_modes=5000\): estimated memory .* GiB .* operations .* "
        r"exceeds max_memory = 4.00 GiB\. Use fewer modes, or pass max_memory=<bytes> \(None: no limit\)",
    ):
        te.Transcription(te.models.SpringMasses(), 500)
    tr = te.Transcription(te.models.SpringMasses(), 3)
    assert 0 < tr.size.per_element < tr.size.tables < 128 << 20
    with pytest.raises(ValueError, match=r"exceeds max_memory = 0.00 GiB"):
        te.Transcription(te.models.SpringMasses(), 3, max_memory=1000)
    te.Transcription(te.models.SpringMasses(), 3, max_memory=None)
