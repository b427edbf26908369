"""The installable package (issue 12 item 6): an sdist and a wheel built from the sources carry the
Hydra configs, and, installed into a fresh virtual environment (not editable), both entry points run
from a folder that is not the checkout. About 30 s: marked slow (still part of CI).

Offline: the wheel is built with ``pip wheel --no-build-isolation --no-index`` (setuptools from the
running environment), and the fresh venv reaches torch and the other dependencies through a ``.pth``
line naming this environment's site-packages (a plain path: the ``.pth`` files there, such as an
editable install's finder, are not run, so ``torch_effort`` comes from the wheel).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import zipfile
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SOURCES = ["pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "torch_effort", "configs"]

pytestmark = pytest.mark.slow


def _run(args, cwd, env=None, timeout=300) -> subprocess.CompletedProcess:
    out = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{args} exited {out.returncode}:\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
    return out


def _clean_env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)  # the installed package, not the checkout
    env.pop("HYDRA_FULL_ERROR", None)
    return env


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(sdist, wheel): the sdist built from a copy of the sources, the wheel built from the sdist."""
    tmp = tmp_path_factory.mktemp("package")
    src = tmp / "src"
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "_configs"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(path, src / name)
    script = "import sys; from setuptools import build_meta; print(build_meta.build_sdist(sys.argv[1]))"
    name = _run([sys.executable, "-c", script, str(tmp / "sdist")], src).stdout.strip().splitlines()[-1]
    sdist = tmp / "sdist" / name
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", str(tmp / "wheel"), str(sdist)], tmp)
    (wheel,) = (tmp / "wheel").glob("torch_effort-*.whl")
    return sdist, wheel


def _yaml_files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*.yaml"))}


def test_the_sdist_and_the_wheel_carry_the_configs(built):
    sdist, wheel = built
    configs = _yaml_files(REPO / "configs")
    assert {"config.yaml", "generate.yaml", "dataset/toy2.yaml", "model/lazy_monkey.yaml"} <= set(configs)
    with tarfile.open(sdist) as tar:
        root = tar.getnames()[0].split("/")[0]
        in_sdist = {n[len(root) + 1 :] for n in tar.getnames()}
    assert {f"configs/{name}" for name in configs} <= in_sdist and "setup.py" in in_sdist
    with zipfile.ZipFile(wheel) as whl:
        shipped = {n.removeprefix("torch_effort/_configs/"): whl.read(n) for n in whl.namelist() if "/_configs/" in n}
        names = whl.namelist()
    assert shipped == configs  # the same files, byte for byte
    assert not [n for n in names if n.startswith(("configs/", "conf/", "torch_effort/conf/"))]
    assert "torch_effort/cli.py" in names and "torch_effort/progress.py" in names


def test_the_installed_wheel_runs_both_entry_points_from_any_folder(built, tmp_path):
    _, wheel = built
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    purelib = Path(
        _run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp_path).stdout.strip()
    )
    # torch, hydra and the rest from this environment (a plain path line: its .pth files are not run)
    (purelib / "_outer_site_packages.pth").write_text(
        f"{Path(torch.__file__).parents[1]}\n{sysconfig.get_path('purelib')}\n"
    )
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--python", str(python)]
    _run([*pip, "install", "--no-deps", "--no-index", str(wheel)], tmp_path)

    anywhere = tmp_path / "anywhere"
    anywhere.mkdir()
    env = _clean_env()
    where = _run(
        [str(python), "-c", "import torch_effort.cli as c; print(c.__file__); print(c.CONFIG_PATH)"], anywhere, env
    )
    module, configs = where.stdout.split()
    assert Path(module).is_relative_to(venv) and Path(configs) == Path(module).parent / "_configs"

    _run([str(python), "-m", "torch_effort", "transcription.n_active_modes=4", "hydra.run.dir=run"], anywhere, env)
    results = json.loads((anywhere / "run" / "results.json").read_text())
    assert results["run"]["complete"] and results["run"]["converged"] == 1 and results["run"]["N_a"] == 4

    words = ["+dataset=toy2", "n_shards=2", "shard_size=3", "transcription.n_active_modes=4", "output=ds"]
    out = _run([str(python), "-m", "torch_effort.generate", *words, "hydra.run.dir=gen"], anywhere, env)
    assert "2 shards, 6 problems, converged" in out.stdout + out.stderr
    manifest = json.loads((anywhere / "ds" / "_manifest.json").read_text())
    assert manifest["complete"] and manifest["rows"] == 6 and manifest["config"]["transcription"]["N_a"] == 4


def test_the_wheel_without_extras_runs_the_default_job(built, tmp_path):
    """``pip install torch-effort`` (the wheel and its base dependencies, no extras) in a fresh virtual
    environment, then ``python -m torch_effort``: the default run writes its results and says in one
    line that the figure needs the plot extra (it once failed: the default outputs needed matplotlib).
    The venv gets torch 2.13.0 and the base dependencies through pip's own configuration, as a user's
    install would (this machine's wheel cache and index)."""
    _, wheel = built
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    pip = [str(python), "-m", "pip", "--disable-pip-version-check", "install", "--quiet"]
    _run([*pip, f"torch=={torch.__version__.split('+')[0]}"], tmp_path, timeout=900)
    _run([*pip, str(wheel)], tmp_path, timeout=900)
    env = _clean_env()
    probe = "import importlib.util as u; print([m for m in ('matplotlib', 'PIL', 'imageio') if u.find_spec(m)])"
    assert _run([str(python), "-c", probe], tmp_path, env).stdout.strip() == "[]"  # no plotting packages
    anywhere = tmp_path / "anywhere"
    anywhere.mkdir()
    job = [str(python), "-m", "torch_effort", "transcription.n_active_modes=4", "hydra.run.dir=run"]
    out = _run(job, anywhere, env)
    log = out.stdout + out.stderr
    results = json.loads((anywhere / "run" / "results.json").read_text())
    assert results["run"]["complete"] and results["run"]["converged"] == 1
    assert sorted(p.name for p in (anywhere / "run").iterdir() if p.is_file()) == [
        "coefficients.pt",
        "results.json",
        "torch_effort.log",
    ]
    assert "solution.png not written: plots and animations need matplotlib" in log
    assert "pip install torch-effort[plot]" in log and "Traceback" not in log
