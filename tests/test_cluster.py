"""Datasets past one process (issue 10 item 7): shard ranges, the locked manifest merge, Ray tasks,
Hydra's joblib, submitit and Ray launchers, and Hugging Face ``datasets`` reading a dataset.

Every multi-process run is compared with serial generation of the same config: the same shard bytes
(sha256) and the same manifest entries. The reference is 4 shards of 4 toy-2 problems at N_a = 4,
N_p = 40 (about 1 s); each launcher run costs its processes' start-up (imports), 20-40 s here.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

import torch_effort as te
from torch_effort import datasets
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_generation
from torch_effort.datasets import LOCK, MANIFEST, generate, read_manifest, read_table, shard_range

REPO = Path(__file__).resolve().parents[1]
WORDS = ["+dataset=toy2", "n_shards=4", "shard_size=4", "transcription.n_active_modes=4"]
WORDS += ["transcription.n_passive_modes=40", "progress=none"]


def shard_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("shard-*.parquet"))}


def entries(folder: Path) -> list[tuple]:
    """The manifest's shard entries without the timings (which differ between runs)."""
    return [(s["index"], s["file"], s["rows"], s["sha256"], s["bytes"]) for s in read_manifest(folder)["shards"]]


@pytest.fixture(scope="module")
def built():
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_cluster"):
        cfg = compose(config_name="generate", overrides=[*WORDS, "output=unused"])
    return build_generation(cfg)


@pytest.fixture(scope="module")
def serial(built, tmp_path_factory):
    """The reference: the 4 shards generated serially in this process."""
    folder = tmp_path_factory.mktemp("serial")
    manifest = generate(folder, built.transcription, built.distribution, 4, 4, 0, built.solver)
    assert manifest["complete"] and manifest["rows"] == 16 and len(shard_bytes(folder)) == 4
    return folder


def args(built, folder):
    return folder, built.transcription, built.distribution, 4, 4, 0, built.solver


# ---- shard ranges -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "shards, part, parts, expected",
    [
        (None, 0, 1, range(0, 10)),
        ("2:5", 0, 1, range(2, 5)),
        (":3", 0, 1, range(0, 3)),
        ("7:", 0, 1, range(7, 10)),
        ((4, 6), 0, 1, range(4, 6)),
        (range(1, 9), 0, 1, range(1, 9)),
        (None, 0, 3, range(0, 4)),  # 10 = 4 + 3 + 3
        (None, 1, 3, range(4, 7)),
        (None, 2, 3, range(7, 10)),
        ("2:4", 1, 2, range(3, 4)),
        ("2:4", 2, 4, range(4, 4)),  # more parts than shards: an empty block
    ],
)
def test_shard_range(shards, part, parts, expected):
    assert shard_range(shards, 10, part, parts) == expected


def test_the_parts_of_a_range_cover_it_once():
    for parts in (1, 2, 3, 7, 16, 25):
        covered = [i for part in range(parts) for i in shard_range("3:19", 20, part, parts)]
        assert covered == list(range(3, 19))


@pytest.mark.parametrize(
    "shards, part, parts, message",
    [
        ("5:3", 0, 1, r"shards: expected 0 <= start < stop <= n_shards = 10, got '5:3'"),
        ("0:11", 0, 1, r"shards: expected 0 <= start < stop <= n_shards = 10, got '0:11'"),
        ("3", 0, 1, r"shards: expected null, \"start:stop\", \[start, stop\] or a range of step 1, got '3'"),
        ("a:b", 0, 1, r"shards: expected null, .* got 'a:b'"),
        (range(0, 6, 2), 0, 1, r"shards: expected null, .* got range\(0, 6, 2\)"),
        (None, 2, 2, r"part: expected an integer in \[0, parts = 2\), got 2"),
        (None, 0, 0, r"parts: expected an integer >= 1, got 0"),
        (None, -1, 2, r"part: expected an integer >= 0, got -1"),
    ],
)
def test_a_bad_shard_range_names_the_option(shards, part, parts, message):
    with pytest.raises(ValueError, match=message):
        shard_range(shards, 10, part, parts)


@pytest.mark.slow
def test_slices_written_one_after_the_other_equal_serial(built, serial, tmp_path, monkeypatch):
    """Two jobs' slices into one folder: the same shards and manifest as one serial run; a job checks
    and redoes only its own slice (a damaged shard of the other slice is left to that job)."""
    first = generate(*args(built, tmp_path), shards="2:4")
    assert not first["complete"] and [s["index"] for s in first["shards"]] == [2, 3]
    (tmp_path / datasets.shard_name(2)).write_bytes(b"PAR1 damaged")
    manifest = generate(*args(built, tmp_path), shards="0:2")  # no warning: shard 2 is not its slice
    assert manifest["complete"] and manifest["rows"] == 16
    assert [s["index"] for s in manifest["shards"]] == [0, 1, 2, 3]
    with pytest.warns(UserWarning, match="shard-00002.parquet does not have the sha256"):
        generate(*args(built, tmp_path), shards="2:3")
    assert shard_bytes(tmp_path) == shard_bytes(serial) and entries(tmp_path) == entries(serial)
    monkeypatch.setattr(te.Solver, "solve", lambda *a, **k: pytest.fail("solved, but every shard is listed"))
    assert generate(*args(built, tmp_path))["complete"]


@pytest.mark.slow
def test_the_manifest_is_updated_under_the_lock(built, serial, tmp_path):
    """While another process holds the manifest's lock, a generation waits before writing it."""
    generate(*args(built, tmp_path), shards="0:1")
    before = (tmp_path / MANIFEST).read_bytes()
    fd = os.open(tmp_path / LOCK, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)  # another file description: flock excludes it as it would a process
    done = []
    worker = threading.Thread(target=lambda: done.append(generate(*args(built, tmp_path), shards="1:2")))
    try:
        worker.start()
        time.sleep(3.0)  # solving one shard of 4 takes well under a second; then it waits for the lock
        assert not done and (tmp_path / MANIFEST).read_bytes() == before
    finally:
        os.close(fd)
        worker.join(timeout=60)
    assert [s["index"] for s in done[0]["shards"]] == [0, 1]


# ---- Ray -------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_ray_tasks_equal_serial(built, serial, tmp_path):
    """``generate_ray`` on a local Ray instance (2 CPUs): one task per shard, the same bytes."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        manifest = datasets.generate_ray(*args(built, tmp_path / "all"))
        assert manifest["complete"] and ray.is_initialized()  # an instance it did not start stays up
        half = datasets.generate_ray(*args(built, tmp_path / "half"), shards="1:3", max_in_flight=1)
        assert [s["index"] for s in half["shards"]] == [1, 2]
    finally:
        ray.shutdown()
    assert shard_bytes(tmp_path / "all") == shard_bytes(serial) and entries(tmp_path / "all") == entries(serial)
    reference = shard_bytes(serial)
    assert shard_bytes(tmp_path / "half") == {
        name: reference[name] for name in ("shard-00001.parquet", "shard-00002.parquet")
    }


# ---- Hydra launchers ---------------------------------------------------------------------------------
def multirun(tmp_path: Path, *words: str) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    env["OMP_NUM_THREADS"] = "1"
    cmd = [sys.executable, "-m", "torch_effort.generate", "-m", *WORDS, *words, f"hydra.sweep.dir={tmp_path / 'sw'}"]
    out = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"exit {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout + out.stderr


@pytest.mark.slow
def test_a_joblib_multirun_of_parts_equals_serial(serial, tmp_path):
    """Two local processes at once (``hydra/launcher=joblib``), each a half, into one relative folder."""
    log = multirun(tmp_path, "output=ds", "parts=2", "part=range(2)", "hydra/launcher=joblib")
    assert "4 shards, 16 problems, converged 16/16" in log  # the job that finished last saw both halves
    folder = tmp_path / "ds"  # relative to where the command started, not to the job's directory
    assert read_manifest(folder)["complete"]
    assert shard_bytes(folder) == shard_bytes(serial) and entries(folder) == entries(serial)


@pytest.mark.slow
def test_a_submitit_local_multirun_of_slices_equals_serial(serial, tmp_path):
    """``hydra/launcher=submitit_local`` (what ``submitit_slurm`` runs on a cluster), two slices."""
    multirun(tmp_path, f"output={tmp_path / 'ds'}", "shards=0:2,2:4", "hydra/launcher=submitit_local")
    folder = tmp_path / "ds"
    assert read_manifest(folder)["complete"]
    assert shard_bytes(folder) == shard_bytes(serial) and entries(folder) == entries(serial)


@pytest.mark.slow
def test_a_ray_launcher_multirun_of_parts_equals_serial(serial, tmp_path):
    """``hydra/launcher=ray`` (hydra-ray-launcher): each job a Ray task on a local instance it starts."""
    words = ["output=ds", "parts=2", "part=range(2)", "hydra/launcher=ray", "+hydra.launcher.ray.init.num_cpus=2"]
    multirun(tmp_path, *words, "+hydra.launcher.ray.init.include_dashboard=false")
    folder = tmp_path / "ds"
    assert read_manifest(folder)["complete"]
    assert shard_bytes(folder) == shard_bytes(serial) and entries(folder) == entries(serial)


# ---- other readers -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_hugging_face_datasets_reads_a_dataset(serial, tmp_path):
    hf = __import__("datasets")  # Hugging Face's, not torch_effort.datasets
    data = hf.load_dataset(
        "parquet", data_files=str(serial / "shard-*.parquet"), split="train", cache_dir=str(tmp_path / "hf")
    )
    table = read_table(serial)
    assert data.num_rows == table.num_rows == 16
    assert data.column_names == table.column_names
    assert data["effort"] == table.column("effort").to_pylist()
    assert data["coefficients"] == table.column("coefficients").to_pylist()
    assert data["status"] == ["CONVERGED"] * 16


@pytest.mark.slow
def test_the_shard_cost_script_measures_a_shard(tmp_path):
    """scripts/shard_cost.py (docs/cluster.md's recipe for 10^6 samples) at 4 problems."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("shard_cost", REPO / "scripts" / "shard_cost.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    record = script.main(["toy2", "4", str(tmp_path / "ds")])
    (shard,) = read_manifest(tmp_path / "ds")["shards"]
    assert record["bytes"] == shard["bytes"] == (tmp_path / "ds" / "shard-00000.parquet").stat().st_size
    assert record["bytes_per_problem"] == round(shard["bytes"] / 4) and record["status_counts"] == {"CONVERGED": 4}
    assert 0 < record["cpu_s"] and record["cpu_per_problem_s"] == pytest.approx(record["cpu_s"] / 4, abs=0.0013)


def test_without_flock_a_warning_and_the_same_dataset(built, serial, tmp_path, monkeypatch):
    """A file system without flock (here: no fcntl): one warning, the manifest written through a
    private temporary name (no shared one for unlocked writers to clash on), the same dataset."""
    monkeypatch.setattr(datasets.generation, "fcntl", None)
    monkeypatch.setattr(datasets.generation, "_warned_no_lock", False)
    with pytest.warns(UserWarning, match=r"_manifest.lock: cannot lock it \(no fcntl on this platform\)") as caught:
        manifest = generate(*args(built, tmp_path))
    assert len(caught) == 1 and manifest["complete"]
    assert shard_bytes(tmp_path) == shard_bytes(serial) and entries(tmp_path) == entries(serial)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in serial.iterdir())


def test_an_empty_part_solves_nothing_and_a_range_past_n_shards_is_refused(built, tmp_path, monkeypatch):
    monkeypatch.setattr(te.Solver, "solve", lambda *a, **k: pytest.fail("solved, but the part is empty"))
    manifest = generate(*args(built, tmp_path), shards=shard_range(None, 4, part=5, parts=6))
    assert manifest["shards"] == [] and not manifest["complete"]
    with pytest.raises(ValueError, match=r"shards: expected 0 <= start < stop <= n_shards = 4, got range\(0, 9\)"):
        generate(*args(built, tmp_path), shards=range(0, 9))
