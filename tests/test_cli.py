"""The entry point end to end: tiny CPU solves of the real configs into tmp_path, with the numbers
checked in results.json (lightning-hydra-template's test_train.py / test_sweeps.py, for our run)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from problems import TOY2_EFFORT_FULL_GL, TOY2_END, TOY2_START

import torch_effort as te
from torch_effort.cli import CONFIG_PATH, run

REPO = Path(__file__).resolve().parents[1]

# torch 2.13 warns once per process from inside its forward-mode AD decompositions (the first
# torch.func.jvp, in the model's generalized force); not ours to fix, so ignored for this message only.
TORCH_JIT_WARNING = "`torch.jit.script` is deprecated"
pytestmark = pytest.mark.filterwarnings(f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning")


def compose_config(overrides=()):
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_cli"):
        return compose(config_name="config", overrides=list(overrides))


def load_results(directory: Path) -> dict:
    # strict JSON: a NaN or Infinity in the file would fail here
    return json.loads((directory / "results.json").read_text(), parse_constant=pytest.fail)


def test_toy2_paper_reference_effort(tmp_path, caplog):
    caplog.set_level("INFO", logger="torch_effort.cli")
    cfg = compose_config(["problem=toy2_paper", "transcription.power=full"])  # N_a = 10, N_p = 100, GL default
    returned = run(cfg, tmp_path)
    results = load_results(tmp_path)
    assert results == json.loads(json.dumps(returned))
    meta = results["run"]
    assert (meta["model"], meta["N_a"], meta["N_p"], meta["power"]) == ("spring_masses", 10, 100, "full")
    assert meta["quadrature"] == {"kind": "GaussLegendre", "nodes": 204}
    assert (meta["dtype"], meta["device"], meta["batch_size"], meta["converged"]) == ("float64", "cpu", 1, 1)
    assert meta["wall_time_s"] >= meta["solve_wall_time_s"] > 0
    assert meta["config"]["problem"]["t1"] == 2.0
    (p,) = results["problems"]
    assert p["status"] == "CONVERGED"
    assert abs(p["effort"] - TOY2_EFFORT_FULL_GL) <= 2e-7
    assert abs(p["effort_converged"] - TOY2_EFFORT_FULL_GL) <= 2e-7
    assert p["violation"] <= 1e-10 and p["stationarity"] <= 1e-8 * p["effort"]
    assert p["iterations"] >= 1 and len(p["coefficients"]) == 100 + 10
    assert [p["start"]["q"], p["start"]["alpha"]] == TOY2_START
    assert [p["end"]["q"], p["end"]["alpha"]] == TOY2_END
    assert (p["t0"], p["t1"], p["duration"], p["parameters"]) == (0.0, 2.0, 2.0, {"m": 1.0, "k": 1.0})
    saved = torch.load(tmp_path / "coefficients.pt")
    assert saved["coefficients"].shape == (1, 110) and saved["multipliers"].shape == (1, 102)
    assert saved["coefficients"].dtype == torch.float64
    assert saved["coefficients"][0].tolist() == p["coefficients"]
    assert "CONVERGED" in caplog.text and "effort(conv)" in caplog.text
    # the time column says it is the batch's time divided by B, and a footnote explains it
    assert "time/B(s)" in caplog.text and "time/B(s): the batch's wall time divided by B" in caplog.text
    assert "converged 1/1: CONVERGED 1" in caplog.text
    assert meta["complete"] is True


def test_batch_with_a_poisoned_element(tmp_path):
    # explicit problems broadcast over a batch of 3; the NaN one gets its status, JSON stays strict
    cfg = compose_config(
        [
            "problem=explicit",
            "problem.start={q:[0.8,nan,0.7],alpha:0.0}",
            "problem.end={q:0.3,alpha:2.2}",
            "problem.t1=2.0",
            "transcription.n_active_modes=2",
        ]
    )
    results = load_results(run(cfg, tmp_path) and tmp_path)
    statuses = [p["status"] for p in results["problems"]]
    assert statuses == ["CONVERGED", "NONFINITE_INPUT", "CONVERGED"]
    # non-finite numbers are strings that say which (strict JSON still), and float() reads them back
    assert results["problems"][1]["start"]["q"] == "NaN" and results["run"]["converged"] == 2
    assert math.isnan(float(results["problems"][1]["start"]["q"]))
    assert all(isinstance(p["effort"], float) for i, p in enumerate(results["problems"]) if i != 1)


def test_throw_after_saving(tmp_path):
    # N_a = 4: two degrees of freedom (n - m = 2), so one SQP step cannot solve it (at N_a = 2, n = m)
    cfg = compose_config(["solver.max_iterations=1", "transcription.n_active_modes=4", "throw=true"])
    with pytest.raises(te.SolveError, match="MAX_ITERATIONS"):
        run(cfg, tmp_path)
    assert load_results(tmp_path)["problems"][0]["status"] == "MAX_ITERATIONS"


def test_verify_adds_the_report(tmp_path, monkeypatch, caplog):
    # the wiring, with a stand-in verification module (the real one is exercised below when present)
    seen = []

    class Report:
        def to_dict(self):
            return {
                "max_residual": torch.tensor([1e-9, float("inf"), -float("inf")], dtype=torch.float64),
                "worst": float("nan"),
                "ok": True,
            }

        def format_table(self):
            return "stand-in verification table"

    fake = types.ModuleType("torch_effort.verification")
    fake.verify = lambda solution: seen.append(solution) or Report()
    monkeypatch.setitem(sys.modules, "torch_effort.verification", fake)
    caplog.set_level("INFO", logger="torch_effort.cli")
    run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    assert isinstance(seen[0], te.Solution) and seen[0].batch_size == 1
    verification = {"max_residual": [1e-9, "Infinity", "-Infinity"], "worst": "NaN", "ok": True}
    assert load_results(tmp_path)["verification"] == verification
    assert "stand-in verification table" in caplog.text


def test_verify_without_the_module_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch_effort.verification", None)  # import fails
    with pytest.raises(RuntimeError, match="verify=true needs torch_effort.verification"):
        run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    assert load_results(tmp_path)["problems"][0]["status"] == "CONVERGED"  # the solve was saved first


def test_verify_with_the_real_module(tmp_path):
    pytest.importorskip("torch_effort.verification")
    results = run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    assert isinstance(results["verification"], dict) and "verification" in load_results(tmp_path)


def test_python_dash_m_from_another_directory(tmp_path):
    # the real entry point, started away from the repository (configs found from the package file)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-W",
        "error::DeprecationWarning",  # e.g. from hydra.main
        "-W",
        f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning",
        "-m",
        "torch_effort",
        "problem=toy2_random",
        "problem.batch_size=4",
        "transcription.n_active_modes=2",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = load_results(out)
    assert [p["status"] for p in results["problems"]] == ["CONVERGED"] * 4
    assert all(p["effort"] > 0 and p["effort_converged"] > 0 for p in results["problems"])
    assert len({p["t1"] for p in results["problems"]}) == 4  # perturbed durations
    assert (out / "coefficients.pt").exists() and (out / ".hydra" / "config.yaml").exists()
    assert (out / "torch_effort.log").exists()
    assert "converged 4/4" in proc.stdout + proc.stderr
    assert not (tmp_path / "outputs").exists()


def test_solver_threads_option(tmp_path):
    """``solver.threads`` reaches the solver (default 1) and is checked."""
    assert build_solver_threads([]) == 1
    assert build_solver_threads(["solver.threads=2"]) == 2
    assert build_solver_threads(["solver.threads=null"]) is None
    with pytest.raises(Exception, match="Solver.threads: expected None or an integer >= 1, got 0"):
        build_solver_threads(["solver.threads=0"])
    before = torch.get_num_threads()
    results = run(compose_config(["solver.threads=2"]), tmp_path)
    assert results["run"]["solver"]["threads"] == 2
    assert torch.get_num_threads() == before


def build_solver_threads(overrides):
    from torch_effort.config import build_run

    return build_run(compose_config(overrides)).solver.threads
