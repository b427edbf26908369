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
