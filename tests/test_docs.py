"""Every code block in README.md and docs/*.md runs (or, for hours-long commands, parses) in a test.

Blocks are found by their fences; each must be handled by a rule below, so a new block without a
rule fails here instead of rotting. Python blocks run as scripts in a fresh process (they must print
something); ``python -m torch_effort ...`` lines run as commands into a temporary Hydra directory;
benchmark command lines are parsed by the script's own argument parser (the full runs take minutes
to hours; ``--quick`` runs in test_baselines); directory trees name files that exist.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import torch_effort as te

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
# blocks that take too long for the suite; each entry says what covers it instead
LONG = {
    ("verification.md", "for Np in (130, 140, 160, 200, 240)"): "the verification tests check these figures",
}


def _blocks():
    for path in DOCS:
        text = path.read_text()
        for m in FENCE.finditer(text):
            line = text[: m.start()].count("\n") + 1
            yield pytest.param(path, m.group(1), m.group(2), id=f"{path.name}:{line}")


def _commands(body: str) -> list[str]:
    """Shell lines of a bash block: continuations joined, comments dropped."""
    joined = body.replace("\\\n", "")  # as bash: a backslash-newline vanishes, in quotes too
    lines = []
    for raw in joined.splitlines():
        line = re.sub(r"(^|\s)#.*$", "", raw).strip()
        if line:
            lines.append(line)
    return lines


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests")]), OMP_NUM_THREADS="1")
    env.pop("HYDRA_FULL_ERROR", None)
    return env


def _run(args: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    out = subprocess.run(args, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)
    tail = f"{out.stdout[-2000:]}\n{out.stderr[-3000:]}"
    assert out.returncode == 0, f"{shlex.join(args)} exited {out.returncode}:\n{tail}"
    return out


def _torch_effort(words: list[str], tmp: Path) -> None:
    """``python -m torch_effort ...`` as documented, its outputs under ``tmp``."""
    multirun = "-m" in words or "--multirun" in words
    info = any(w in ("--help", "--cfg", "-c", "--info") for w in words)
    extra = [] if info else [f"hydra.sweep.dir={tmp / 'sweep'}" if multirun else f"hydra.run.dir={tmp / 'run'}"]
    out = _run([sys.executable, "-m", "torch_effort", *words, *extra], tmp)
    if not info:
        assert "converged" in (out.stdout + out.stderr)


def _generate(words: list[str], tmp: Path) -> None:
    """``python -m torch_effort.generate ...`` as documented but small (2 shards of 4 problems at
    N_a = 4; the documented sizes are measured in docs/datasets.md), its dataset read back."""
    small = ["n_shards=2", "shard_size=4", "transcription.n_active_modes=4", "transcription.n_passive_modes=40"]
    out = _run([sys.executable, "-m", "torch_effort.generate", *words, *small, f"hydra.run.dir={tmp / 'run'}"], tmp)
    assert "2 shards, 8 problems, converged" in (out.stdout + out.stderr)
    (manifest,) = [p.parent for p in tmp.glob("**/_manifest.json")]
    assert len(te.datasets.SolutionDataset(manifest)) == 8
    shutil.rmtree(manifest)  # the next documented command may name the same folder


def _benchmark(script: str, words: list[str]) -> None:
    """A benchmark script's own parser checks the options (for scripts/benchmark.py: the method
    specs and the case names); the runs themselves take minutes to hours."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        module = __import__(script)
    finally:
        sys.path.pop(0)
    try:
        args = module.parse_args(words)
    except SystemExit as e:
        pytest.fail(f"scripts/{script}.py {shlex.join(words)}: its parser refused the documented options ({e})")
    assert args.cases


def _bash_line(line: str, tmp: Path) -> None:
    words = shlex.split(line)
    while words and "=" in words[0] and not words[0].startswith("-"):  # VAR=value prefixes
        words = words[1:]
    if words[:1] in (["cd"], ["."], ["source"], ["git"]):
        return  # set-up lines and records of how a benchmark's "before" tree was made
    if words[:2] == ["bash", "scripts/install.sh"]:
        assert (REPO / "scripts" / "install.sh").is_file()
        rest = line.split("&&", 1)[1].strip() if "&&" in line else ""
        return _bash_line(rest, tmp) if rest else None
    if words and words[0].endswith("python") and words[1:3] == ["-m", "torch_effort"]:
        return _torch_effort(words[3:], tmp)
    if words and words[0].endswith("python") and words[1:3] == ["-m", "torch_effort.generate"]:
        return _generate(words[3:], tmp)
    if words and words[0].endswith("python") and words[1:3] == ["-m", "pytest"]:
        files = [w for w in words[3:] if w.endswith(".py")]
        assert all((REPO / f).is_file() for f in files), files
        return None  # the suite itself (CI runs it); the named files exist
    if (
        words
        and words[0].endswith("python")
        and words[1:2]
        in (
            ["scripts/benchmark.py"],
            ["scripts/dataset_benchmark.py"],
            ["scripts/search_benchmark.py"],
            ["scripts/dataset_smoothness.py"],
        )
    ):
        return _benchmark(words[1][len("scripts/") : -len(".py")], words[2:])
    pytest.fail(f"no rule for the documented command {line!r}: add one to tests/test_docs.py")


def _tree(body: str) -> None:
    """A directory tree: every ``name.py``/``name.yaml``/``name/`` entry exists under its parents."""
    stack: list[tuple[int, str]] = []
    checked = 0
    for raw in body.splitlines():
        m = re.match(r"^([\s│├└─]*)([\w./-]+)", raw)
        if not m or not re.search(r"(\.py|\.yaml|/)$", m.group(2)):
            continue
        depth = len(m.group(1))
        while stack and stack[-1][0] >= depth:
            stack.pop()
        path = "/".join([s for _, s in stack] + [m.group(2).rstrip("/")])
        assert (REPO / path).exists(), f"{path} is in a documented tree but not in the repository"
        checked += 1
        if m.group(2).endswith("/"):
            stack.append((depth, m.group(2).rstrip("/")))
    assert checked >= 5


@pytest.mark.parametrize("path, lang, body", list(_blocks()))
def test_documented_code_runs(path, lang, body, tmp_path):
    long = [why for (name, marker), why in LONG.items() if name == path.name and marker in body]
    if lang == "python":
        if long:
            compile(body, str(path), "exec")  # at least it parses; what covers it is in LONG
            return
        out = _run([sys.executable, "-c", body], tmp_path, timeout=600)
        assert out.stdout.strip(), f"the {path.name} example prints nothing"
    elif lang == "bash":
        for line in _commands(body):
            _bash_line(line, tmp_path)
    elif lang == "yaml":
        # the "Adding configs" example: a problem file, used as the text after it says
        assert "chain_swing.yaml" in path.read_text()
        group = tmp_path / "extra" / "problem"
        group.mkdir(parents=True)
        (group / "chain_swing.yaml").write_text(body)
        _torch_effort(
            ["model=hanging_chain", "problem=chain_swing", f"hydra.searchpath=[file://{tmp_path / 'extra'}]"], tmp_path
        )
    elif lang == "":
        _tree(body)
    else:
        pytest.fail(f"{path.name}: no rule for a {lang!r} block")


def test_every_documented_block_is_collected():
    """The fence pattern finds the blocks (a change of style must not silently skip them all)."""
    found = list(_blocks())
    assert len(found) >= 15
    assert sum(1 for p in found if p.values[1] == "python") >= 5
