"""The entry point end to end: tiny CPU solves of the real configs into tmp_path, with the numbers
checked in results.json (lightning-hydra-template's test_train.py / test_sweeps.py, for our run)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import threading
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
        def to_dict(self, non_finite="null"):
            assert non_finite == "keep"  # the CLI asks for the raw floats and writes them as strings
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


def test_a_refused_verification_is_recorded_and_the_results_kept(tmp_path, monkeypatch, caplog):
    """verify=true on a solution te.verify refuses (its estimated time above its limit): the job logs the
    refusal, records it as results.json["verification"]["refused"] and keeps the solve's results."""
    fake = types.ModuleType("torch_effort.verification")

    class VerificationRefused(ValueError):
        pass

    def verify(solution):
        raise VerificationRefused("verify: estimated 1.3e+05 s (36 h) ...; exceeds max_seconds = 3600 s")

    fake.VerificationRefused, fake.verify = VerificationRefused, verify
    monkeypatch.setitem(sys.modules, "torch_effort.verification", fake)
    run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    saved = load_results(tmp_path)
    assert saved["verification"] == {"refused": "verify: estimated 1.3e+05 s (36 h) ...; exceeds max_seconds = 3600 s"}
    assert saved["problems"][0]["status"] == "CONVERGED" and saved["run"]["complete"]
    assert "verification refused: verify: estimated" in caplog.text


def test_verify_without_the_module_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch_effort.verification", None)  # import fails
    with pytest.raises(RuntimeError, match="verify=true needs torch_effort.verification"):
        run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    assert load_results(tmp_path)["problems"][0]["status"] == "CONVERGED"  # the solve was saved first


def test_verify_with_the_real_module(tmp_path):
    pytest.importorskip("torch_effort.verification")
    results = run(compose_config(["verify=true", "transcription.n_active_modes=2"]), tmp_path)
    assert isinstance(results["verification"], dict) and "verification" in load_results(tmp_path)


@pytest.mark.slow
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


@pytest.mark.slow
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


# ---- issue 9 item 8: output and exit codes ----------------------------------------------------------
def cli(tmp_path, *overrides):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-W", f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning", "-m", "torch_effort", *overrides]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    return proc.returncode, proc.stdout + proc.stderr


FAILING = ["solver.max_iterations=1", "transcription.n_active_modes=4"]  # one SQP step cannot solve it


@pytest.mark.slow
def test_exit_code_3_when_elements_fail_and_a_multirun_goes_on(tmp_path):
    code, output = cli(tmp_path, "-m", "transcription.n_active_modes=4", "solver.max_iterations=1,1000",
                       f"hydra.sweep.dir={tmp_path / 'sweep'}")  # fmt: skip
    assert code == 3, output[-3000:]
    assert "converged 0/1: MAX_ITERATIONS 1" in output and "exit code 3" in output
    # the failing job 0 did not stop job 1
    assert load_results(tmp_path / "sweep" / "0")["problems"][0]["status"] == "MAX_ITERATIONS"
    assert load_results(tmp_path / "sweep" / "1")["problems"][0]["status"] == "CONVERGED"


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides, want, text",
    [
        (["allow_failures=true"], 0, "allow_failures=true: exit code 0"),
        # the SolveError text, not a traceback
        (["throw=true"], 3, "element 0: MAX_ITERATIONS (stopped at the iteration limit (1) before converging)"),
        (["throw=true", "allow_failures=true"], 1, "throw and allow_failures: expected at most one of them true"),
        (["problem.t1=abc"], 1, "problem.t1: expected a number or a list of numbers, got 'abc'"),  # a config error
    ],
)
def test_exit_codes(tmp_path, overrides, want, text):
    code, output = cli(tmp_path, *FAILING, *overrides, f"hydra.run.dir={tmp_path / 'out'}")
    assert code == want, output[-3000:]
    assert text in output
    if "throw=true" in overrides and want == 3:
        assert "Traceback" not in output and (tmp_path / "out" / "results.json").exists()


def test_summary_table_keeps_its_columns(tmp_path):
    from torch_effort.cli import summary_table

    tr = te.Transcription(te.models.SpringMasses(), 2)
    pb = te.ProblemBatch(te.models.SpringMasses(), [[0.8, 0.0]] * 5, [[0.3, 2.2]] * 5, t1=2.0)
    sol = te.solve(tr, pb)
    efforts = torch.tensor([5.820486993, 1e80, -3.2e9, float("nan"), 1.5e-7], dtype=torch.float64)
    sol = dataclasses.replace(sol, effort=efforts, effort_converged=efforts.flip(0))
    lines = summary_table(sol).splitlines()
    rows = lines[2:7]
    assert {len(line) for line in rows} == {len(lines[0])}  # every row as wide as the head
    assert "5.820486993" in rows[0] and "1e+80" in rows[1] and "-3.2e+09" in rows[2] and "nan" in rows[3]
    assert "1.5e-07" in rows[4]
    assert lines[7].startswith("time/B(s): the batch's wall time divided by B")
    assert lines[8] == "converged 5/5: CONVERGED 5"


@pytest.mark.slow
def test_an_interrupted_run_is_saved_incomplete_and_resume_redoes_it(tmp_path, caplog):
    caplog.set_level("INFO", logger="torch_effort.cli")
    overrides = ["transcription.n_active_modes=2", "problem=toy2_random", "problem.batch_size=3"]
    stop = threading.Event()
    stop.set()  # before the first iteration
    results = run(compose_config(overrides), tmp_path, interrupt=stop)
    assert results["run"]["complete"] is False and load_results(tmp_path) == json.loads(json.dumps(results))
    assert [p["status"] for p in results["problems"]] == ["INTERRUPTED"] * 3
    assert torch.load(tmp_path / "coefficients.pt")["status"].tolist() == [int(te.Status.INTERRUPTED)] * 3

    resumed = compose_config([*overrides, "resume=true"])
    assert [p["status"] for p in run(resumed, tmp_path)["problems"]] == ["CONVERGED"] * 3
    assert "is incomplete (an interrupted job); solving" in caplog.text
    caplog.clear()
    saved = (tmp_path / "results.json").read_text()
    assert run(resumed, tmp_path) == json.loads(saved) and "not solved again" in caplog.text
    assert (tmp_path / "results.json").read_text() == saved
    # another config in the same directory is solved again
    caplog.clear()
    run(compose_config([*overrides, "resume=true", "problem.seed=1"]), tmp_path)
    assert "was written for another config; solving" in caplog.text


def test_verification_block_keeps_nan_and_infinity_apart():
    """results.json["verification"] writes NaN and inf as "NaN" and "Infinity", not both as null."""
    from torch_effort.io import jsonable as _jsonable
    from torch_effort.verification import _FIELDS, verify

    model = te.models.SpringMasses()
    sol = te.solve(te.Transcription(model, 4, 40), te.ProblemBatch(model, [0.0, 0.0], [1.0, 1.0], t1=2.0))
    report = verify(sol)
    nan_field, inf_field = _FIELDS[0], _FIELDS[1]
    getattr(report, nan_field)[0] = float("nan")
    getattr(report, inf_field)[0] = float("inf")
    strict = report.to_dict()["elements"][0]
    assert strict[nan_field] is None and strict[inf_field] is None
    kept = _jsonable(report.to_dict(non_finite="keep"))["elements"][0]
    assert (kept[nan_field], kept[inf_field]) == ("NaN", "Infinity")
    with pytest.raises(ValueError, match="non_finite: expected 'null' or 'keep', got 'drop'"):
        report.to_dict(non_finite="drop")


# ---- issue 21: one clear error, not a traceback ---------------------------------------------------
@pytest.mark.parametrize(
    "overrides, text",
    [
        (["problem=explicit"], "problem.end, problem.start, problem.t1: required by the chosen configs but not given"),
        (["solver.device=cuda:0"], "solver.device: 'cuda:0' needs a CUDA"),
    ],
)
@pytest.mark.slow
def test_a_config_that_cannot_run_is_one_error(tmp_path, overrides, text):
    """``problem=explicit`` without a start was a 25-line traceback ending in omegaconf's
    MissingMandatoryValue; ``solver.device=cuda`` on a machine without CUDA an AssertionError from a
    builder. Each is one message naming the key and what is missing, exit code 1."""
    import torch

    if "solver.device=cuda:0" in overrides and torch.cuda.is_available():
        pytest.skip("this machine has CUDA: solver.device=cuda:0 runs")
    code, output = cli(tmp_path, *overrides, "outputs=minimal", f"hydra.run.dir={tmp_path / 'out'}")
    assert code == 1, output[-3000:]
    assert text in output and "Traceback" not in output, output[-3000:]


@pytest.mark.parametrize("module", ["torch_effort", "torch_effort.generate"])
def test_help_lists_the_choices_without_the_schemas(tmp_path, module):
    """``--help`` listed ``model: free_mass, free_mass_schema, ...`` as if a user should pick the
    schemas (they type the groups' files); now the choices only, every group still there."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-W", f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning", "-m", module, "--help"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    groups = proc.stdout.split("== Configuration groups ==")[1].split("== Config ==")[0]
    assert "_schema" not in groups
    lines = {
        line.split(": ", 1)[0]: set(line.split(": ", 1)[1].split(", ")) for line in groups.splitlines() if ": " in line
    }
    assert {"free_mass", "hanging_chain", "lazy_monkey", "spring_masses", "cart_pole"} == lines["model"]
    assert {"basin_hopping", "continuation", "multi_start", "zero"} <= lines["search"]
    assert lines["outputs"] == {"all", "default", "minimal"}
    assert {"monkey_handstand", "toy2", "monkey_posture", "toy2_wide", "gymnast"} <= lines["dataset"]
