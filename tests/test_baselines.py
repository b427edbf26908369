"""The benchmark baselines solve the same finite problem as our solver and reproduce the references.

Toy 2 with the paper's boundary conditions (``problems.toy2_problem``), N_a = 10, N_p = 100, under
three transcriptions: the paper's power with Simpson(20) (the paper's code), the paper's power with
the default Gauss-Legendre rule, and the full power ``Qdot . A`` with Gauss-Legendre.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from problems import (
    TOY2_EFFORT_FULL_GL,
    TOY2_EFFORT_PAPER_GL,
    TOY2_EFFORT_PAPER_SIMPSON20,
    toy2_family,
    toy2_problem,
)

import torch_effort as te
from torch_effort.baselines import BaselineResult, SLSQPBaseline

REPO = Path(__file__).resolve().parents[1]

# (id, power, quadrature, reference effort, tolerance)
REFERENCES = [
    ("paper-simpson20", "paper", te.Simpson(20), TOY2_EFFORT_PAPER_SIMPSON20, 2e-6),
    ("paper-gl", "paper", None, TOY2_EFFORT_PAPER_GL, 2e-7),
    ("full-gl", "full", None, TOY2_EFFORT_FULL_GL, 2e-7),
]
IDS = [r[0] for r in REFERENCES]


def _casadi():
    try:
        import casadi  # noqa: F401
    except ImportError:
        pytest.skip("casadi is not installed (optional: pip install casadi)")


@pytest.fixture(scope="module")
def transcriptions():
    model = te.models.SpringMasses()
    return {
        key: te.Transcription(model, 10, 100, power=power, quadrature=quadrature)
        for key, power, quadrature, _, _ in REFERENCES
    }


@pytest.fixture(scope="module")
def ours(transcriptions):
    """Our solver's efforts on the paper's toy-2 problem, per transcription (solved once)."""
    problem = toy2_problem()
    return {key: float(te.solve(tr, problem).effort[0]) for key, tr in transcriptions.items()}


@pytest.fixture(scope="module")
def ipopt_solvers(transcriptions):
    _casadi()
    from torch_effort.baselines.ipopt import IpoptBaseline

    return {key: IpoptBaseline(tr) for key, tr in transcriptions.items()}


@pytest.mark.slow
@pytest.mark.parametrize("key,power,quadrature,reference,tolerance", REFERENCES, ids=IDS)
def test_ipopt_reproduces_reference(ipopt_solvers, ours, key, power, quadrature, reference, tolerance):
    res = ipopt_solvers[key].solve(toy2_problem())
    assert isinstance(res, BaselineResult)
    assert res.converged.all(), res.messages
    assert res.constraint_violation[0] <= 1e-10
    assert abs(res.effort[0] - reference) <= tolerance
    assert abs(res.effort[0] - ours[key]) <= 1e-8 * max(1.0, abs(reference))


@pytest.mark.parametrize("key,power,quadrature,reference,tolerance", REFERENCES, ids=IDS)
def test_slsqp_reproduces_reference(ipopt_solvers, ours, key, power, quadrature, reference, tolerance):
    # derivatives from the CasADi graph: the same numbers as the transcription's, ~20x faster at B = 1
    solver = SLSQPBaseline(ipopt_solvers[key].transcription, derivatives="casadi", graph=ipopt_solvers[key].graph)
    res = solver.solve(toy2_problem())
    assert res.converged.all(), res.messages
    assert abs(res.effort[0] - reference) <= tolerance
    assert abs(res.effort[0] - ours[key]) <= 1e-8 * max(1.0, abs(reference))


def test_slsqp_with_transcription_derivatives(transcriptions, ours):
    """The no-extra-dependency path: gradient and Jacobian from ``Transcription.derivatives``."""
    key = "paper-simpson20"
    res = SLSQPBaseline(transcriptions[key]).solve(toy2_problem())
    assert res.converged.all(), res.messages
    assert abs(res.effort[0] - TOY2_EFFORT_PAPER_SIMPSON20) <= 2e-6
    assert abs(res.effort[0] - ours[key]) <= 1e-8 * TOY2_EFFORT_PAPER_SIMPSON20


@pytest.mark.parametrize("model", ["toy2", "monkey", "chain"])
def test_casadi_graph_equals_transcription(model):
    """Effort and constraints of the CasADi graph equal the transcription's at random coefficients."""
    _casadi()
    from torch_effort.baselines.ipopt import CasadiTranscription

    g = torch.Generator().manual_seed(1)

    def rand(*shape):
        return torch.rand(*shape, generator=g, dtype=torch.float64)

    if model == "toy2":
        tr = te.Transcription(te.models.SpringMasses(), 4, 40)
        problems = toy2_family(3, seed=2)
    elif model == "monkey":
        tr = te.Transcription(te.models.LazyMonkey(), 4, 40, power="paper")
        problems = te.ProblemBatch(tr.model, rand(3, 2), rand(3, 2), rand(3, 2), t0=0.0, t1=5.0)
    else:
        tr = te.Transcription(te.models.HangingChain(3, mass2=0.7, length3=1.3), 3, 30, constraints="fourier")
        problems = te.ProblemBatch(tr.model, rand(3, 3), rand(3, 3), t0=0.0, t1=torch.tensor([2.0, 3, 4]))
    graph = CasadiTranscription(tr)
    params = graph.parameters(problems)
    x = 0.3 * torch.randn(3, tr.n_variables, generator=g, dtype=torch.float64)
    F, C = tr.objective_and_constraints(tr.prepare(problems), x)
    for i in range(3):
        Fc, Cc = graph.effort_and_constraints(x[i].numpy(), params[i])
        assert float(Fc) == pytest.approx(float(F[i]), rel=1e-12, abs=1e-12)
        scale = C[i].abs().max().item()
        np.testing.assert_allclose(np.asarray(Cc).ravel(), C[i].numpy(), rtol=1e-11, atol=1e-11 * scale)


def test_ipopt_import_error_is_clear(monkeypatch):
    from torch_effort.baselines import ipopt

    monkeypatch.setitem(sys.modules, "casadi", None)  # makes `import casadi` raise ImportError
    with pytest.raises(ImportError, match="pip install casadi"):
        ipopt.import_casadi()


@pytest.mark.slow
def test_benchmark_quick_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, str(REPO / "scripts" / "benchmark.py"), "--quick", "--cases", "toy2"]
    cmd += ["--batch-sizes", "1,2", "--sample", "1", "--no-op-profile", "--output", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(out.read_text())
    case = result["cases"]["toy2"]
    assert [r["batch"] for r in case["ours"]] == [1, 2]
    for r in case["ours"]:
        assert 0.0 <= r["fraction_converged"] <= 1.0
        assert r["iterations"]["n"] == r["problems"]
        assert "derivatives" in r["profile"] and "other" in r["profile"]
    assert "ipopt" in case["baselines"] and "slsqp" in case["baselines"]
    assert case["where_the_time_goes"]["matmul"]["square_mm_1024_gflops"] > 0
    assert result["machine"]["threads"]["torch"] == 2
    assert "wall s" in proc.stdout  # the printed table


@pytest.mark.slow
def test_gpu_benchmark_runs_on_cpu(tmp_path):
    """The prepared accelerator script, run on the CPU with tiny sizes (it needs only torch and numpy)."""
    out = tmp_path / "gpu.json"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, str(REPO / "scripts" / "gpu_benchmark.py"), "--device", "cpu", "--quick"]
    cmd += ["--cases", "toy2", "--batch-sizes", "2", "--warmup", "1", "--output", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert [(r["dtype"], r["batch"]) for r in result["runs"]] == [("float32", 2), ("float64", 2)]
    for r in result["runs"]:  # convergence itself is the solver tests' business; here: the record
        assert 0 <= r["converged"] <= 2 and r["wall_s"] > 0 and r["iterations_max"] >= r["iterations_median"]
    comparison = result["float32_vs_float64"][0]
    assert comparison["batch"] == 2 and "median_relative_difference" in comparison
    assert "conv/s" in proc.stdout
