"""Solution datasets: shards read back as solved, resume, SIGKILL, corruption, other configs, bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

import torch_effort as te
from torch_effort import datasets
from torch_effort.datasets import MANIFEST, SolutionDataset, generate, generation, read_manifest, shard_name

REPO = Path(__file__).resolve().parents[1]
N_A = 4


@pytest.fixture
def toy2_generation(toy2_small_transcription, toy2_distribution):
    """``(transcription, distribution)``: conftest's quick toy-2 transcription (``N_a = 4``) and family."""
    return toy2_small_transcription, toy2_distribution


def shard_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("shard-*.parquet"))}


def no_solve(*args, **kwargs):
    raise AssertionError("solved, but nothing should have been")


def forbid_solves(monkeypatch):
    """Every solve (of any strategy) raises: the code under test must not solve."""
    monkeypatch.setattr(te.Solver, "solve", no_solve)


def test_shards_read_back_as_a_direct_solve(toy2_generation, tmp_path):
    tr, dist = toy2_generation
    manifest = generate(tmp_path, tr, dist, shard_size=6, n_shards=2, seed=3)
    assert manifest["complete"] and manifest["rows"] == 12 and manifest["n_shards"] == 2
    assert sum(manifest["totals"].values()) == 12
    config = manifest["config"]
    assert config["model"] == {
        "class": "SpringMasses",
        "coordinates": ["q", "alpha"],
        "parameters": {"m": 1.0, "k": 1.0},
    }
    assert config["layout"]["n"] == tr.n_variables and config["layout"]["m"] == tr.n_constraints
    assert config["layout"]["blocks"][1] == {"coordinate": "alpha", "start": 10 * N_A, "stop": 11 * N_A}
    assert config["transcription"]["N_a"] == N_A and config["transcription"]["quadrature"]["kind"] == "GaussLegendre"
    assert config["distribution"] == dist.to_dict() and (config["seed"], config["shard_size"]) == (3, 6)
    assert read_manifest(tmp_path) == manifest

    data = SolutionDataset(tmp_path)
    assert len(data) == 12 and data.inputs.shape == (12, len(data.input_names))
    table = pq.read_table(tmp_path)  # the folder without this package
    assert table.num_rows == 12
    import pandas  # the dev extra installs it: people open datasets with it

    frame = pandas.read_parquet(tmp_path)
    assert len(frame) == 12 and list(frame["status"]) == table.column("status").to_pylist()
    assert list(frame["coefficients"].iloc[0]) == table.column("coefficients")[0].as_py()
    for i in range(2):
        sol = te.solve(tr, dist.shard(i, 6, seed=3), throw=False)
        rows = slice(6 * i, 6 * i + 6)
        for name, expected in (
            ("coefficients", sol.coefficients),
            ("multipliers", sol.multipliers),
            ("effort", sol.effort),
            ("effort_converged", sol.effort_converged),
            ("violation", sol.constraint_violation),
            ("stationarity", sol.stationarity),
            ("reduced_hessian_min_eigenvalue", sol.reduced_hessian_min_eigenvalue),
        ):
            assert torch.equal(getattr(data, name)[rows], expected), name
        assert torch.equal(data.status[rows], sol.status) and torch.equal(data.iterations[rows], sol.iterations)
        pb = sol.problems
        named = dict(zip(data.input_names, data.inputs[rows].T))
        assert torch.equal(named["start.q"], pb.start_position[:, 0])
        assert torch.equal(named["end_velocity.alpha"], pb.end_velocity[:, 1])
        assert torch.equal(named["duration"], pb.duration) and torch.equal(named["parameters.k"], pb.parameters["k"])
        shard = pq.read_table(tmp_path / shard_name(i))
        assert shard.column("status").to_pylist() == [s.name for s in sol.statuses()]
        assert set(shard.column("start_strategy").to_pylist()) == {"zero"}
        assert np.array_equal(shard.column("sample").to_numpy(), np.arange(6 * i, 6 * i + 6))
    # a DataLoader batches the rows
    batch = next(iter(torch.utils.data.DataLoader(data, batch_size=5)))
    assert batch["coefficients"].shape == (5, tr.n_variables) and batch["status"].shape == (5,)
    converged = SolutionDataset(tmp_path, converged_only=True)
    assert len(converged) == manifest["totals"].get("CONVERGED", 0)


def test_a_failed_sample_is_kept_with_its_status(toy2_generation, tmp_path):
    tr, dist = toy2_generation
    solver = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=2)
    manifest = generate(tmp_path, tr, dist, shard_size=4, n_shards=1, seed=0, solver=solver)
    assert manifest["rows"] == 4 and manifest["totals"] == {"MAX_ITERATIONS": 4}
    assert pq.read_table(tmp_path).column("status").to_pylist() == ["MAX_ITERATIONS"] * 4
    assert SolutionDataset(tmp_path).status.tolist() == [int(te.Status.MAX_ITERATIONS)] * 4


def test_resume_skips_complete_shards_and_extends(toy2_generation, tmp_path, monkeypatch):
    tr, dist = toy2_generation
    generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=1)
    before = shard_bytes(tmp_path)
    forbid_solves(monkeypatch)
    manifest = generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=1)
    assert manifest["complete"] and shard_bytes(tmp_path) == before
    monkeypatch.undo()
    solved = []
    real = te.Solver.solve

    def counting_solve(self, transcription, problems, *args, **kwargs):
        solved.append(problems.batch_size)
        return real(self, transcription, problems, *args, **kwargs)

    monkeypatch.setattr(te.Solver, "solve", counting_solve)
    manifest = generate(tmp_path, tr, dist, shard_size=4, n_shards=3, seed=1)  # one more shard: only it is solved
    assert solved == [4] and manifest["complete"] and manifest["rows"] == 12
    assert {k: v for k, v in shard_bytes(tmp_path).items() if k in before} == before


def test_deterministic_parquet(toy2_generation, tmp_path):
    """The same shard written in two folders gives the same bytes (no timestamps in the file)."""
    tr, dist = toy2_generation
    for name in ("a", "b"):
        generate(tmp_path / name, tr, dist, shard_size=4, n_shards=1, seed=5)
    assert shard_bytes(tmp_path / "a") == shard_bytes(tmp_path / "b")
    assert set(pq.read_metadata(tmp_path / "a" / shard_name(0)).metadata) == {b"ARROW:schema"}


GENERATOR = textwrap.dedent(
    """
    import sys
    import torch
    import torch_effort as te
    from problems import toy2_distribution
    distribution = toy2_distribution()
    transcription = te.Transcription(distribution.model, {n_a})
    start = {start}
    te.datasets.generate(sys.argv[1], transcription, distribution, shard_size=8, n_shards={n_shards}, seed=11, **start)
    """
)
# the starts a killed generation is resumed with (the older names' are tested per shard below)
STARTS = {
    "zero": "{}",
    "strategy": "dict(search=te.search.NeighbourContinuation(root=te.MultiStart(k=1, scale=0.3)))",
    "warm_start": "dict(warm_start=te.warm_start.AnchorWarmStart(0.01 * torch.ones(transcription.n_variables)))",
    # the family datasets' label search (configs/search/labels.yaml), small
    "labels": "dict(search=te.Then(te.search.NeighbourContinuation(root=te.MultiStart(k=1, scale=0.3)), "
    "te.MultiStart(k=1, scale=0.3)))",
}


def run_generator(folder: Path, n_shards: int, kill_after_first_shard: bool = False, start: str = "zero") -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests")]), OMP_NUM_THREADS="1")
    script = GENERATOR.format(n_a=N_A + 2, n_shards=n_shards, start=STARTS[start])
    proc = subprocess.Popen([sys.executable, "-c", script, str(folder)], env=env, stderr=subprocess.PIPE, text=True)
    if not kill_after_first_shard:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        return
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if read_manifest(folder)["shards"]:
                    break
            except (FileNotFoundError, ValueError):
                pass
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the generator ended before it was killed"


@pytest.mark.slow
@pytest.mark.parametrize("start", list(STARTS))
def test_sigkill_then_rerun_equals_an_uninterrupted_run(tmp_path, start):
    n_shards = 6
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    run_generator(killed, n_shards, kill_after_first_shard=True, start=start)
    listed = read_manifest(killed)["shards"]
    assert 1 <= len(listed) < n_shards and not read_manifest(killed)["complete"]
    # what a kill at another moment leaves: a half-written temporary, a renamed shard not yet in the manifest
    (killed / f".{shard_name(n_shards - 2)}.tmp").write_bytes(b"PAR1 half a shard")
    (killed / shard_name(n_shards - 1)).write_bytes(b"PAR1 a shard the manifest does not list")
    run_generator(killed, n_shards, start=start)
    run_generator(clean, n_shards, start=start)
    assert read_manifest(killed)["complete"] and len(shard_bytes(clean)) == n_shards
    assert read_manifest(killed)["config"] == read_manifest(clean)["config"]
    assert shard_bytes(killed) == shard_bytes(clean)
    assert sorted(p.name for p in killed.iterdir()) == sorted(p.name for p in clean.iterdir())
    assert [s["sha256"] for s in read_manifest(killed)["shards"]] == [
        s["sha256"] for s in read_manifest(clean)["shards"]
    ]


@pytest.mark.parametrize("damage", ["truncate", "edit", "delete"])
def test_a_damaged_shard_is_regenerated_with_a_warning(toy2_generation, tmp_path, damage):
    tr, dist = toy2_generation
    generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=2)
    before = shard_bytes(tmp_path)
    path = tmp_path / shard_name(1)
    if damage == "truncate":
        path.write_bytes(before[path.name][:-100])
    elif damage == "edit":
        data = bytearray(before[path.name])
        data[200] ^= 0xFF
        path.write_bytes(bytes(data))
    else:
        path.unlink()
    with pytest.raises(ValueError, match="shard-00001.parquet: sha256 differs"):
        SolutionDataset(tmp_path)
    with pytest.warns(UserWarning, match="shard-00001.parquet (is missing|does not have the sha256)"):
        manifest = generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=2)
    assert manifest["complete"] and shard_bytes(tmp_path) == before


@pytest.mark.parametrize(
    "change, field",
    [
        ({"seed": 4}, "seed (there 2, here 4)"),
        ({"shard_size": 5}, "shard_size (there 4, here 5)"),
        ({"n_active_modes": N_A + 1}, "layout.n (there 44, here 55)"),
        ({"t1": (1.5, 2.5)}, "distribution.t1"),
        ({"max_iterations": 7}, "solver.max_iterations (there 1000, here 7)"),
    ],
)
def test_a_folder_of_another_config_is_refused(toy2_generation, tmp_path, monkeypatch, change, field):
    tr, dist = toy2_generation
    generate(tmp_path, tr, dist, shard_size=4, n_shards=1, seed=2)
    before = shard_bytes(tmp_path)
    kwargs = dict(shard_size=4, n_shards=1, seed=2)
    if "n_active_modes" in change:
        tr = te.Transcription(dist.model, change["n_active_modes"])
    elif "t1" in change:
        record = dist.to_dict()
        record["t1"] = {"kind": "uniform", "low": 1.5, "high": 2.5}
        dist = te.ProblemDistribution.from_dict(dist.model, record)
    elif "max_iterations" in change:
        kwargs["solver"] = dataclasses.replace(te.Solver.for_dtype(torch.float64), max_iterations=7)
    else:
        kwargs.update(change)
    forbid_solves(monkeypatch)
    with pytest.raises(ValueError, match="holds a dataset made with another config: " + re.escape(field)):
        generate(tmp_path, tr, dist, **kwargs)
    assert shard_bytes(tmp_path) == before
    # the solver's thread count does not change what is computed: the same config
    threads = dataclasses.replace(te.Solver.for_dtype(torch.float64), threads=2)
    assert generate(tmp_path, *toy2_generation, shard_size=4, n_shards=1, seed=2, solver=threads)["complete"]


def test_a_folder_of_another_basis_is_refused_by_name(toy2_generation, tmp_path, monkeypatch):
    """A transcription block without a basis (every file before bases were recorded) is an Appendix A one."""
    from torch_effort.basis import AppendixA

    class RenamedBasis(AppendixA):
        name = "renamed_for_test"

    tr, dist = toy2_generation
    generate(tmp_path, tr, dist, shard_size=4, n_shards=1, seed=2)
    assert "basis" not in read_manifest(tmp_path)["config"]["transcription"]
    other = te.Transcription(tr.model, tr.n_active_modes, basis=RenamedBasis())
    forbid_solves(monkeypatch)
    with pytest.raises(ValueError, match=r"another config: transcription.basis \(there 'appendix_a', here 'renamed"):
        generate(tmp_path, other, dist, shard_size=4, n_shards=1, seed=2)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_shards": 0}, "n_shards: expected an integer >= 1, got 0"),
        ({"shard_size": 0}, "shard_size: expected an integer >= 1, got 0"),
        ({"seed": -1}, "seed: expected an integer >= 0, got -1"),
        ({"shard_size": 2.5}, "shard_size: expected an integer >= 1, got 2.5"),
        (
            {"start_strategy": "best"},
            "start_strategy: expected one of \\['zero', 'best_of_k', 'continuation'\\], got 'best'",
        ),
        ({"start_strategy": "best_of_k", "start_options": {"kk": 2}}, "start_options: unknown options \\['kk'\\]"),
        ({"start_strategy": "best_of_k", "start_options": {"k": -1}}, "k: expected an integer >= 0, got -1"),
    ],
)
def test_bad_input_names_the_field_before_any_solve(toy2_generation, tmp_path, monkeypatch, kwargs, message):
    tr, dist = toy2_generation
    forbid_solves(monkeypatch)
    args = {"shard_size": 4, "n_shards": 1, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=message):
        generate(tmp_path / "out", tr, dist, **args)
    assert not (tmp_path / "out").exists()


def test_a_distribution_of_another_model_is_refused(toy2_generation, tmp_path):
    tr, _ = toy2_generation
    monkey = te.ProblemDistribution(
        te.models.LazyMonkey(), start={"q": 0.0, "alpha": 0.0}, end={"q": 3.14, "alpha": 0.0}, t1=60.0
    )
    with pytest.raises(ValueError, match="distribution: drawn for a LazyMonkey"):
        generate(tmp_path, tr, monkey, shard_size=4, n_shards=1, seed=0)


def test_an_unwritable_folder_is_an_error_before_solving(toy2_generation, tmp_path, monkeypatch):
    tr, dist = toy2_generation
    forbid_solves(monkeypatch)
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(OSError, match="a_file/data'?: cannot write a dataset there"):
        generate(tmp_path / "a_file" / "data", tr, dist, shard_size=4, n_shards=1, seed=0)


def test_an_interrupt_stops_without_writing_the_shard_in_flight(toy2_generation, tmp_path):
    tr, dist = toy2_generation
    stop = threading.Event()
    stop.set()
    manifest = generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=0, interrupt=stop)
    assert not manifest["complete"] and manifest["shards"] == [] and not list(tmp_path.glob("*.parquet"))
    assert json.loads((tmp_path / MANIFEST).read_text())["complete"] is False
    assert generate(tmp_path, tr, dist, shard_size=4, n_shards=2, seed=0)["complete"]


# ---- the Hydra entry point -------------------------------------------------------------------------
def compose_generate(overrides=()):
    from hydra import compose, initialize_config_dir

    from torch_effort.cli import CONFIG_PATH

    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_datasets"):
        return compose(config_name="generate", overrides=list(overrides))


SMALL = ["n_shards=2", "shard_size=4", "transcription.n_active_modes=4"]


@pytest.mark.slow
def test_the_entry_point_writes_what_the_library_writes(tmp_path):
    """``python -m torch_effort.generate +dataset=toy2_generation`` (a process, as documented) and
    ``datasets.generate`` of the same composed config give the same shards."""
    from torch_effort.config import build_generation

    cli, library = tmp_path / "cli", tmp_path / "library"
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    words = ["+dataset=toy2", *SMALL, f"output={cli}", f"hydra.run.dir={tmp_path / 'run'}"]
    out = subprocess.run(
        [sys.executable, "-m", "torch_effort.generate", *words], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "2 shards, 8 problems, converged" in out.stdout + out.stderr
    cfg = compose_generate(["+dataset=toy2", *SMALL, f"output={library}"])
    built = build_generation(cfg)
    assert type(built.model) is te.models.SpringMasses and built.transcription.n_active_modes == 4
    generate(library, built.transcription, built.distribution, 4, 2, 0, built.solver)
    assert shard_bytes(cli) == shard_bytes(library) and len(shard_bytes(cli)) == 2
    assert read_manifest(cli)["config"] == read_manifest(library)["config"]


def test_the_monkey_handstand_config_builds_its_family():
    from torch_effort.config import build_generation

    cfg = compose_generate(["+dataset=monkey_handstand"])
    assert cfg.output == "datasets/monkey_handstand" and (cfg.shard_size, cfg.n_shards) == (16, 4)
    built = build_generation(cfg)
    tr = built.transcription
    assert type(built.model) is te.models.LazyMonkey and (tr.n_active_modes, tr.n_passive_modes) == (12, 120)
    pb = built.distribution.shard(0, 256, seed=0)
    duration = pb.duration
    assert 55.0 <= float(duration.min()) < 56.0 and 64.0 < float(duration.max()) <= 65.0
    assert float((pb.end_position[:, 0] - torch.pi).abs().max()) <= 0.02 + 1e-12
    assert float(pb.start_position.abs().max()) <= 0.02 and bool((pb.start_velocity == 0).all())


@pytest.mark.parametrize(
    "override, message",
    [
        ("+distribution.start.x=1.0", "distribution.start: unknown coordinates \\['x'\\]"),
        ("distribution.end.q=[0.5,0.4]", "distribution.end\\['q'\\]: expected low <= high, got low=0.5, high=0.4"),
        ("distribution.t1=[-1.0,2.0]", "distribution.t1: expected values above every t0"),
        ("+distribution.strat=1", "distribution: unknown keys \\['strat'\\]"),
    ],
)
def test_a_bad_dataset_config_names_the_field(override, message):
    from hydra.errors import InstantiationException

    from torch_effort.config import build_generation

    cfg = compose_generate(["+dataset=toy2", override])
    with pytest.raises((ValueError, InstantiationException), match=message):
        build_generation(cfg)


def test_a_failed_write_keeps_the_shards_before_it(toy2_generation, tmp_path, monkeypatch):
    """Disk full while writing shard 1: an OSError naming it; shard 0 intact and listed; a re-run finishes."""
    import errno

    tr, dist = toy2_generation
    real = generation.write_atomic

    def full_disk(path, data):
        if Path(path).name == shard_name(1):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)

    monkeypatch.setattr(generation, "write_atomic", full_disk)
    with pytest.raises(OSError, match="shard-00001.parquet: could not be written \\(No space left on device\\)"):
        generate(tmp_path, tr, dist, shard_size=4, n_shards=3, seed=0)
    manifest = read_manifest(tmp_path)
    assert [s["file"] for s in manifest["shards"]] == [shard_name(0)] and not manifest["complete"]
    monkeypatch.undo()
    assert generate(tmp_path, tr, dist, shard_size=4, n_shards=3, seed=0)["complete"]


@pytest.mark.slow
def test_the_throughput_benchmark_runs(tmp_path):
    """scripts/dataset_benchmark.py (issue 10, item 8) at its smallest: both paths solve the same shards."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "dataset_benchmark", Path(__file__).parents[1] / "scripts/dataset_benchmark.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "b.json"
    (r,) = bench.main(["--cases", "toy2", "--shards", "2", "--shard-size", "4", "--repeats", "1", "--output", str(out)])
    assert r["problems"] == 8 and r["ratio"] > 0 and r["disk_bytes_per_problem"] > 0
    assert r["outside_solve_s"][0] >= 0 and json.loads(out.read_text())[0]["case"] == "toy2"


# ---- start strategies (issue 10, item 5) ----------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["best_of_k", "continuation"])
def test_start_strategies_are_deterministic_per_shard_and_record_their_starts(toy2_generation, tmp_path, strategy):
    tr, dist = toy2_generation
    options = {"k": 2, "scale": 0.5}
    manifest = generate(tmp_path / "a", tr, dist, 5, 2, 4, start_strategy=strategy, start_options=options)
    assert manifest["config"]["start_strategy"] == strategy
    assert manifest["config"]["start_options"]["k"] == 2 and manifest["config"]["start_options"]["scale"] == 0.5
    # shard 0 again, in another folder: the same bytes (a shard depends only on (seed, shard))
    alone = tmp_path / "b"
    generate(alone, tr, dist, 5, 1, 4, start_strategy=strategy, start_options=options)
    assert shard_bytes(alone) == {shard_name(0): shard_bytes(tmp_path / "a")[shard_name(0)]}
    table = pq.read_table(tmp_path / "a" / shard_name(1))
    starts, origins = table.column("start").to_pylist(), table.column("start_from").to_pylist()
    assert set(table.column("start_strategy").to_pylist()) == {strategy}
    problems = dist.shard(1, 5, seed=4)
    effort = torch.tensor(table.column("effort").to_pylist(), dtype=torch.float64)
    if strategy == "best_of_k":
        assert all(s == "zero" or re.fullmatch(r"random:[12]", s) for s in starts) and origins == [-1] * 5
        # never above the zero start's effort where that converged
        zero = te.solve(tr, problems, throw=False)
        assert bool((effort[zero.converged] <= zero.effort[zero.converged] * (1 + 1e-12)).all())
    else:
        assert starts.count("random:1") + starts.count("random:2") + starts.count("zero") == 1  # the root
        assert sorted(o for o in origins if o >= 0) and all(5 <= o < 10 for o in origins if o >= 0)
        # each warm-started row is the solve of its problem from its neighbour's stored solution
        coefficients = torch.tensor(table.column("coefficients").to_pylist(), dtype=torch.float64)
        row = next(i for i, s in enumerate(starts) if s == "neighbour")
        initial = coefficients[origins[row] - 5][None]
        again = te.solve(tr, problems.take(torch.tensor([row])), initial=initial, throw=False)
        assert again.effort.item() == pytest.approx(effort[row].item(), rel=1e-12)


def test_neighbour_tree_is_a_spanning_tree_grown_from_the_centre():
    x = torch.tensor([[0.0], [1.0], [2.0], [3.0], [10.0]], dtype=torch.float64)
    parent, depth = datasets.neighbour_tree(x)
    # standardised, the row nearest the mean (3.2) is 3; the chain runs 3 -> 2 -> 1 -> 0 and 3 -> 4
    assert parent.tolist() == [1, 2, 3, -1, 3] and depth.tolist() == [3, 2, 1, 0, 1]


def test_the_monkey_handstand_family_defaults_to_the_smoothest_start_strategy():
    """The search group chooses a dataset's start; the manifest records it as the older name did."""
    from torch_effort.config import build_generation
    from torch_effort.datasets.starts import start_record

    cfg = compose_generate(["+dataset=monkey_handstand"])
    assert cfg.search.kind == "neighbour_continuation" and dict(cfg.search.root) == {"kind": "multi_start", "k": 3}
    built = build_generation(cfg)
    assert built.search == te.search.NeighbourContinuation(root=te.MultiStart(k=3))
    older = {"root": "best_of_k", "k": 3, "scale": 1.0, "decay": 1.0}
    assert datasets.start_options_of("continuation", {"root": "best_of_k", "k": 3}) == older
    assert start_record(**built.start()) == {"start_strategy": "continuation", "start_options": older}


@pytest.mark.parametrize(
    "overrides, record",
    [
        (["search=multi_start", "search.k=3"], {"start_strategy": "best_of_k", "start_options": {"k": 3}}),
        (
            ["start_strategy=best_of_k", "start_options={k:3}"],
            {"start_strategy": "best_of_k", "start_options": {"k": 3}},
        ),
        (["search=neighbour_continuation", "search.root=null"], {"start_strategy": "continuation"}),
        (["search=continuation", "search.start=1.5"], {"start_strategy": "search"}),
        ([], {"start_strategy": "zero"}),
    ],
)
def test_the_search_group_and_the_older_spelling_choose_the_start(overrides, record):
    from torch_effort.config import build_generation
    from torch_effort.datasets.starts import start_record

    written = start_record(**build_generation(compose_generate(["+dataset=toy2", *overrides])).start())
    assert written["start_strategy"] == record["start_strategy"]
    for key, value in record.get("start_options", {}).items():
        assert written["start_options"][key] == value
    if record["start_strategy"] == "search":
        assert written["search"]["kind"] == "continuation" and written["search"]["start"] == 1.5


def test_both_spellings_of_the_start_are_refused_naming_the_new_one():
    from torch_effort.config import build_generation

    cfg = compose_generate(["+dataset=monkey_handstand", "start_strategy=zero"])
    with pytest.raises(ValueError, match="start_strategy=zero: the older spelling of search=; .* search=zero for zero"):
        build_generation(cfg)


# ---- strategy objects and warm starts (issue 18, item 3) -------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize(
    "older, options, strategy",
    [
        ("best_of_k", {"k": 2, "scale": 0.5}, te.MultiStart(k=2, scale=0.5, seed=99)),
        ("continuation", {"k": 2, "scale": 0.5}, te.search.NeighbourContinuation(root=te.MultiStart(k=2, scale=0.5))),
        ("continuation", {"root": "zero"}, te.search.NeighbourContinuation(root=None)),
        ("zero", None, te.SingleStart()),
    ],
)
def test_a_strategy_object_writes_what_its_older_name_wrote(
    toy2_generation, tmp_path, monkeypatch, older, options, strategy
):
    """Byte for byte: a folder the older spelling made is the one the strategy object makes, and resumes
    under it without a solve (the object's own seed is replaced by the shard's)."""
    tr, dist = toy2_generation
    by_name = generate(tmp_path / "name", tr, dist, 4, 2, 7, start_strategy=older, start_options=options)
    by_object = generate(tmp_path / "object", tr, dist, 4, 2, 7, search=strategy)
    assert shard_bytes(tmp_path / "name") == shard_bytes(tmp_path / "object")
    assert by_name["config"] == by_object["config"] and by_name["config"]["start_strategy"] == older
    forbid_solves(monkeypatch)
    assert generate(tmp_path / "name", tr, dist, 4, 2, 7, search=strategy)["complete"]
    with pytest.raises(ValueError, match="not both"):
        generate(tmp_path / "name", tr, dist, 4, 2, 7, search=strategy, start_strategy="best_of_k")


@pytest.mark.slow
def test_another_strategy_is_recorded_by_its_description_and_depends_only_on_the_shard(toy2_generation, tmp_path):
    tr, dist = toy2_generation
    strategy = te.Then(te.MultiStart(k=1, seed=5), te.BasinHopping(rounds=1, k=1, scale=0.1, seed=6))
    manifest = generate(tmp_path / "a", tr, dist, 3, 2, 1, search=strategy)
    config = manifest["config"]
    assert config["start_strategy"] == "search" and config["search"]["kind"] == "then"
    assert "seed" not in config["search"]["first"] and "seed" not in config["search"]["second"]  # seeds: per shard
    assert "start_options" not in config
    generate(tmp_path / "b", tr, dist, 3, 1, 1, search=strategy)
    assert shard_bytes(tmp_path / "b") == {shard_name(0): shard_bytes(tmp_path / "a")[shard_name(0)]}
    table = pq.read_table(tmp_path / "a" / shard_name(1))
    assert set(table.column("start_strategy").to_pylist()) == {"search"}
    assert set(table.column("start").to_pylist()) == {"then"}
    # the rows are the strategy's search of the shard, seeded by the shard's seed
    problems = dist.shard(1, 3, seed=1)
    again = te.search.reseeded(strategy, te.sampling.shard_seed(1, 1)).search(tr, problems, throw=False)
    assert torch.equal(torch.tensor(table.column("effort").to_pylist(), dtype=torch.float64), again.solution.effort)


@pytest.mark.slow
def test_an_anchor_warm_start_starts_every_problem_from_it(toy2_generation, tmp_path):
    tr, dist = toy2_generation
    anchor = te.solve(tr, dist.shard(0, 1, seed=9)).coefficients[0]
    warm = te.warm_start.AnchorWarmStart(anchor, "one solved problem")
    manifest = generate(tmp_path, tr, dist, 4, 2, 3, warm_start=warm)
    config = manifest["config"]
    assert config["start_strategy"] == "anchor" and config["anchor"]["description"] == "one solved problem"
    assert config["anchor"]["coefficients"] == anchor.tolist() and list(config)[-2:] == ["start_strategy", "anchor"]
    table = pq.read_table(tmp_path / shard_name(1))
    assert set(table.column("start").to_pylist()) == {"anchor"} and set(table.column("start_from").to_pylist()) == {-1}
    direct = te.solve(tr, dist.shard(1, 4, seed=3), initial=anchor.expand(4, -1), throw=False)
    assert torch.equal(torch.tensor(table.column("effort").to_pylist(), dtype=torch.float64), direct.effort)
    # with a strategy, the warm start's proposal is one of its starts
    multi = generate(tmp_path / "multi", tr, dist, 4, 1, 3, search=te.MultiStart(k=1), warm_start=warm)
    assert multi["config"]["start_strategy"] == "best_of_k" and multi["config"]["warm_start"]["kind"] == "anchor"
    starts = set(pq.read_table(tmp_path / "multi" / shard_name(0)).column("start").to_pylist())
    assert starts <= {"zero", "warm", "random:1"}


def test_a_warm_start_the_manifest_cannot_record_is_refused_before_any_solve(toy2_generation, tmp_path, monkeypatch):
    tr, dist = toy2_generation
    forbid_solves(monkeypatch)
    previous = te.SolutionWarmStart(None)
    with pytest.raises(ValueError, match=r"warm_start: expected a warm start with describe\(\)"):
        generate(tmp_path / "out", tr, dist, 4, 1, 0, warm_start=previous)
    assert not (tmp_path / "out").exists()


# ---- a manifest is checked field by field; a shard file against its entry ---------------------------
@pytest.fixture(scope="module")
def made_dataset(tmp_path_factory, toy2_small_transcription, toy2_distribution):
    """A real dataset of 2 shards of 3 toy-2 problems (generated once; tests edit copies)."""
    folder = tmp_path_factory.mktemp("made") / "ds"
    generate(folder, toy2_small_transcription, toy2_distribution, shard_size=3, n_shards=2, seed=5)
    return folder


def copy_of(made: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(made, tmp_path / "ds"))


def edit_manifest(folder: Path, edit) -> None:
    record = json.loads((folder / MANIFEST).read_text())
    edit(record)
    (folder / MANIFEST).write_text(json.dumps(record, indent=2))


def fix_up(record: dict, index: int, path: Path) -> None:
    """Make shard ``index``'s entry record ``path``'s sha256 and size (what a careful hand-editor does)."""
    import hashlib

    entry = record["shards"][index]
    entry["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    entry["bytes"] = path.stat().st_size


def refused_everywhere(folder: Path, toy2, monkeypatch, match: str) -> None:
    """The reader (both ways, with and without sha256 checks) and ``generate`` raise ``ValueError``
    matching ``match``; ``generate`` solves nothing and leaves the manifest as it was."""
    tr, dist = toy2
    for read in (SolutionDataset, datasets.read_table, lambda f: SolutionDataset(f, verify=False)):
        with pytest.raises(ValueError, match=match):
            read(folder)
    before = (folder / MANIFEST).read_bytes()
    forbid_solves(monkeypatch)
    with pytest.raises(ValueError, match=match):
        generate(folder, tr, dist, shard_size=3, n_shards=2, seed=5)
    monkeypatch.undo()
    assert (folder / MANIFEST).read_bytes() == before


@pytest.mark.parametrize("where", ["parent", "absolute", "other_shard"])
def test_a_shard_file_is_the_name_of_its_index_inside_the_folder(
    made_dataset, toy2_generation, tmp_path, monkeypatch, where
):
    folder = copy_of(made_dataset, tmp_path)
    outside = tmp_path / "x.parquet"  # a real shard file, outside the folder
    outside.write_bytes((folder / shard_name(0)).read_bytes())
    name = {"parent": "../x.parquet", "absolute": str(outside), "other_shard": shard_name(0)}[where]

    def point_elsewhere(record):
        record["shards"][1]["file"] = name
        fix_up(record, 1, outside)

    edit_manifest(folder, point_elsewhere)
    opened = []
    real_sha256 = datasets.format.sha256
    monkeypatch.setattr(datasets.reading, "sha256", lambda p: opened.append(p) or real_sha256(p))
    match = (
        re.escape(f"{folder / MANIFEST}: shard 1 (shards[1]), field 'file': expected 'shard-00001.parquet'")
        + ".*"
        + re.escape(repr(name))
    )
    refused_everywhere(folder, toy2_generation, monkeypatch, match)
    assert opened == []  # refused before any file is hashed or opened


@pytest.mark.parametrize("copy", ["whole_file", "sample_column"])
def test_a_shard_files_rows_are_its_own(made_dataset, toy2_generation, tmp_path, monkeypatch, copy):
    folder = copy_of(made_dataset, tmp_path)
    target = folder / shard_name(1)
    if copy == "whole_file":  # shard 0's file under shard 1's name, the manifest fixed up
        target.write_bytes((folder / shard_name(0)).read_bytes())
        match = r"shard-00001\.parquet: column 'shard' holds \[0\], but the file is shard 1 of .*_manifest\.json"
    else:  # shard 1's rows with shard 0's sample ids
        table = pq.read_table(target)
        samples = pq.read_table(folder / shard_name(0)).column("sample")
        table = table.set_column(table.column_names.index("sample"), "sample", samples)
        target.write_bytes(datasets.format.parquet_bytes(table))
        match = r"shard-00001\.parquet: column 'sample' is not 3 \.\. 5 \(shard 1 of .*_manifest\.json"
    edit_manifest(folder, lambda record: fix_up(record, 1, target))
    refused_everywhere(folder, toy2_generation, monkeypatch, match)


DROP = object()


def manifest_leaves(record, prefix=()):
    """``(path, value)`` of every leaf of a manifest; lists of strings are leaves."""
    items = record.items() if isinstance(record, dict) else enumerate(record)
    for key, value in items:
        path = (*prefix, key)
        if isinstance(value, dict) and value or isinstance(value, list) and value and not isinstance(value[0], str):
            yield from manifest_leaves(value, path)
        else:
            yield path, value


def described(path) -> bool:
    """The config's descriptive fields, which the reader does not use (``generate`` refuses an edit of
    one as another config), and ``versions``."""
    if path[:2] == ("config", "transcription"):
        return path[2] not in ("n_variables", "n_constraints", "N_a", "N_p")
    if path[:2] == ("config", "model"):
        return path[2] != "coordinates"
    return (
        path[:2] in (("config", "distribution"), ("config", "solver"))
        or path[:3] == ("config", "layout", "order")
        or (path[0] == "versions")
    )


def named(path) -> list[str]:
    """What the error must name for an edit of ``path``, after the manifest's path: the shard (by its
    place in ``shards``) and the field, up to its first list index."""
    if path[0] == "shards":
        return [f"shards[{path[1]}]), field '{path[2]}", f"shards[{path[1]}], field '{path[2]}"]  # (the index)
    dotted = []
    for key in path:
        if isinstance(key, int) or key in te.Status.__members__:  # a list index, or a count of totals
            break
        dotted.append(key)
    return ["field '" + ".".join(dotted)]


def config_path(path) -> str:
    """``path`` below ``config`` as config_difference spells it (``solver.method.memory``, ``a[0]``)."""
    return "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path[1:])[1:]


def set_at(record, path, value) -> None:
    *head, last = path
    for key in head:
        record = record[key]
    if value is DROP:
        del record[last]
    else:
        record[last] = value


@pytest.mark.parametrize("edit", ["delete", "retype"])
def test_every_field_of_a_hand_edited_manifest_is_refused_by_name(
    made_dataset, toy2_generation, tmp_path, monkeypatch, edit
):
    """Each leaf of a real manifest, deleted or given a value of the wrong type: the reader raises a
    ValueError naming _manifest.json, the shard (where there is one) and the field (and so does
    generate); a descriptive config field is refused by generate as another config."""
    tr, dist = toy2_generation
    folder = copy_of(made_dataset, tmp_path)
    original = (folder / MANIFEST).read_text()
    leaves = list(manifest_leaves(json.loads(original)))
    assert len(leaves) > 80  # every field of config, shards, totals, ... (not a handful)
    wrong = []
    forbid_solves(monkeypatch)
    for path, value in leaves:
        record = json.loads(original)
        new = DROP if edit == "delete" else ("x" if not isinstance(value, str) else 7)
        set_at(record, path, new)
        (folder / MANIFEST).write_text(json.dumps(record))
        if described(path) and path[0] == "config":
            try:
                generate(folder, tr, dist, shard_size=3, n_shards=2, seed=5)
                wrong.append((path, "generate accepted it"))
            except ValueError as e:
                # another config, or a field the reader checks with others (config.model.parameters: the columns)
                fine = [f"another config: {config_path(path)} (there ", f"'config.{path[1]}.{path[2]}'"]
                if not any(n in str(e) for n in fine):
                    wrong.append((path, str(e)))
            continue
        if described(path):  # versions: not checked against anything
            continue
        for read in (SolutionDataset, lambda f: generate(f, tr, dist, shard_size=3, n_shards=2, seed=5)):
            try:
                read(folder)
                wrong.append((path, "accepted"))
            except ValueError as e:
                if not str(e).startswith(f"{folder / MANIFEST}: ") or not any(n in str(e) for n in named(path)):
                    wrong.append((path, str(e)))
            except Exception as e:  # a raw KeyError, TypeError, reshape or pyarrow error
                wrong.append((path, f"{type(e).__name__}: {e}"))
    assert wrong == [], "\n".join(f"{p}: {w}" for p, w in wrong)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda r: r["shards"][1].update(index="1"), r"shards\[1\], field 'index': expected an integer >= 0, got '1'"),
        (
            lambda r: r["shards"][1].pop("sha256"),
            r"shard 1 \(shards\[1\]\), field 'sha256': expected a string, got no such field",
        ),
        (
            lambda r: r["config"]["layout"].update(n=r["config"]["layout"]["n"] + 1),
            r"field 'config.layout.n': expected 44 \(the blocks' end",
        ),
        (
            lambda r: r["columns"].append("parameters.x"),
            r"field 'columns' = \[.*'parameters.x'\] disagrees with fields 'config.model.coordinates'",
        ),
        (
            lambda r: r["shards"][1].update(index=0, file=shard_name(0)),
            r"field 'shards\[1\].index': expected an index above the previous shard's \(0\)",
        ),
        (
            lambda r: r["shards"][1].update(rows=4),
            r"shard 1 \(shards\[1\]\), field 'rows': expected config.shard_size = 3, got 4",
        ),
        (lambda r: r.update(rows=7), r"field 'rows': expected 6 \(the shards' rows summed\), got 7"),
        (lambda r: r.update(n_shards=3), r"field 'complete': expected False"),
        (lambda r: r.update(complete=False), r"field 'complete': expected True"),
        (lambda r: r["shards"].pop(), r"field 'rows': expected 3"),
        (lambda r: r["totals"].update(CONVERGED=5), r"field 'totals': expected"),
        (
            lambda r: r["shards"][1]["status_counts"].update(CONVERGED=2, FAILED=1),
            r"field 'status_counts.FAILED': expected a te.Status name",
        ),
        (
            lambda r: (
                r["shards"][1]["status_counts"].update(CONVERGED=2, MAX_ITERATIONS=1),
                r["totals"].update(CONVERGED=5, MAX_ITERATIONS=1),
            ),
            r"shard-00001.parquet: statuses \{'CONVERGED': 3\}, but shard 1 of .*_manifest.json "
            r"has field 'status_counts'",
        ),
        (lambda r: r["config"].update(format_version=2), r"field 'config.format_version': expected 1"),
        (
            lambda r: r["config"].update(shard_size=4),
            r"shard 0 \(shards\[0\]\), field 'rows': expected config.shard_size = 4, got 3",
        ),
        (
            lambda r: r["shards"][1].update(bytes=r["shards"][1]["bytes"] + 1),
            r"shard 1 \(shards\[1\]\), field 'bytes': expected the file's size",
        ),
        (
            lambda r: r["config"]["transcription"].update(n_variables=45),
            r"field 'config.layout.n' = 44 disagrees with field 'config.transcription.n_variables' = 45",
        ),
        (
            lambda r: (
                r["config"]["layout"].update(n=45, N_a=5),
                r["config"]["layout"]["blocks"][1].update(stop=45),
                r["config"]["transcription"].update(n_variables=45, N_a=5),
            ),
            r"shard-00000.parquet: column 'coefficients' is fixed_size_list<element: double>\[44\], "
            r"but shard 0 of .*_manifest.json needs .*\[45\] \(field 'config.layout.n'\)",
        ),
        (
            lambda r: r["config"]["distribution"].update(parameters={}),
            r"'config.distribution.parameters', whose input columns are \[.*'duration'\]$",
        ),
        (
            lambda r: r.update(format="torch-effort"),
            r"_manifest.json: not a torch-effort-solutions manifest "
            r"\(field 'format': expected 'torch-effort-solutions', got 'torch-effort'\)",
        ),
        (
            lambda r: r.update(wall_time_s=float("nan")),
            r"field 'wall_time_s': expected a finite number of seconds >= 0, got nan",
        ),
    ],
    ids=[
        "index_a_string",
        "sha256_missing",
        "layout_n_edited",
        "an_extra_column",
        "a_shard_listed_twice",
        "shard_rows",
        "rows",
        "n_shards_above_the_listed",
        "complete_false",
        "a_shard_dropped",
        "totals",
        "an_unknown_status",
        "status_counts_against_the_file",
        "format_version",
        "shard_size",
        "bytes",
        "transcription_n_variables",
        "layout_n_blocks_and_transcription_edited_together",
        "distribution_parameters",
        "format",
        "wall_time_nan",
    ],
)
def test_a_hand_edited_value_is_refused_by_name(made_dataset, tmp_path, edit, message):
    folder = copy_of(made_dataset, tmp_path)
    edit_manifest(folder, edit)
    with pytest.raises(ValueError, match=message):
        SolutionDataset(folder)


def test_a_rerun_with_nothing_to_solve_removes_leftover_temporaries(
    made_dataset, toy2_generation, tmp_path, monkeypatch
):
    tr, dist = toy2_generation
    folder = copy_of(made_dataset, tmp_path)
    before = shard_bytes(folder)
    for i in (0, 1):
        (folder / f".{shard_name(i)}.tmp").write_bytes(b"PAR1 cut short")
    forbid_solves(monkeypatch)
    manifest = generate(folder, tr, dist, shard_size=3, n_shards=2, seed=5)
    assert manifest["complete"] and shard_bytes(folder) == before
    assert not list(folder.glob(".*.tmp"))


def test_the_generate_log_names_the_shards_to_solve(made_dataset, toy2_generation, tmp_path, monkeypatch, caplog):
    tr, dist = toy2_generation
    folder = copy_of(made_dataset, tmp_path)
    forbid_solves(monkeypatch)
    caplog.set_level("INFO", logger="torch_effort.datasets")
    for shards in (None, "1:2", range(2, 2)):
        generate(folder, tr, dist, shard_size=3, n_shards=2, seed=5, shards=shards)
    lines = [r.getMessage() for r in caplog.records if "to solve" in r.getMessage()]
    assert lines == [
        f"{folder}: 0 of the 2 shards 0 .. 1 to solve (the dataset has 2 shards of 3 problems)",
        f"{folder}: 0 of shard 1 to solve (the dataset has 2 shards of 3 problems)",
        f"{folder}: 0 of an empty block of shards to solve (the dataset has 2 shards of 3 problems)",
    ]
