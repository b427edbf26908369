"""Every code block in README.md and docs/*.md runs (or, for hours-long commands, parses) in a test.

Blocks are found by their fences; each must be handled by a rule below, so a new block without a
rule fails here instead of rotting. Python blocks run as scripts in a fresh process (they must print
something); ``python -m torch_effort ...`` lines run as commands into a temporary Hydra directory;
benchmark command lines are parsed by the script's own argument parser (the full runs take minutes
to hours; ``--quick`` runs in test_baselines); directory trees name files that exist. JavaScript
blocks are made of the lines of the tested Node.js/web consumer (surrogate/node); C# and C++ engine
snippets use only the exported files' value names (and listed engine identifiers) as strings.
"""

from __future__ import annotations

import json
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
    ("cluster.md", "te.datasets.generate_ray("): "tests/test_cluster.py runs generate_ray on a local Ray instance",
}


# a block that starts a process (a Python script, a run of an entry point) takes seconds to a minute:
# marked slow (the quick loop, ``pytest -m "not slow"``, keeps the trees and the engine snippets)
RUNS = re.compile(r"-m (torch_effort|surrogate\.(train|data))\b|scripts/install\.sh")


def _blocks():
    for path in DOCS:
        text = path.read_text()
        for m in FENCE.finditer(text):
            line = text[: m.start()].count("\n") + 1
            lang, body = m.group(1), m.group(2)
            slow = lang in ("python", "yaml") or (lang == "bash" and RUNS.search(body) is not None)
            marks = (pytest.mark.slow,) if slow else ()
            yield pytest.param(path, lang, body, id=f"{path.name}:{line}", marks=marks)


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


def _compose_multirun(words: list[str]) -> None:
    """A multirun through a Hydra launcher (SLURM, a Ray cluster, local processes): its config is
    composed with the first value of each sweep, the launcher's options included, and the job's
    objects built; tests/test_cluster.py runs the joblib and submitit_local launchers themselves."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from torch_effort.cli import CONFIG_PATH
    from torch_effort.config import build_generation

    parser, overrides = OverridesParser.create(), []
    for word in words:
        if word not in ("-m", "--multirun"):
            o = parser.parse_override(word)
            first = next(iter(o.sweep_string_iterator())) if o.is_sweep_override() else None
            overrides.append(word if first is None else f"{word.split('=', 1)[0]}={first}")
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_docs"):
        launcher = compose(config_name="generate", overrides=overrides, return_hydra_config=True).hydra.launcher
        job = compose(config_name="generate", overrides=overrides)
    assert launcher._target_.startswith("hydra_plugins.")
    te.datasets.shard_range(job.shards, job.n_shards, job.part, job.parts)
    build_generation(job)


# many-minima family datasets whose label search (a multi-start, a tree, another multi-start) takes
# minutes under load even at 2 x 4 problems: composed and built here; tests/test_configs.py builds them
# and tests/test_datasets.py kills and resumes a generator with the label search
COMPOSED_ONLY = ("+dataset=monkey_posture", "+dataset=gymnast")


def _generate(words: list[str], tmp: Path) -> None:
    """``python -m torch_effort.generate ...`` as documented but small (2 shards of 4 problems at
    N_a = 4; the documented sizes are measured in docs/datasets.md), its dataset read back."""
    if any(w.startswith("hydra/launcher=") for w in words):
        return _compose_multirun(words)
    if any(w in COMPOSED_ONLY for w in words):
        from hydra import compose, initialize_config_dir

        from torch_effort.cli import CONFIG_PATH
        from torch_effort.config import build_generation

        with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_docs"):
            job = compose(config_name="generate", overrides=words)
        built = build_generation(job)
        assert job.output.startswith("/work/data/")
        if "search=hypotheses" in words:  # the surrogate's own label search (configs/search/hypotheses.yaml)
            from surrogate.hypotheses import HypothesisStart

            assert isinstance(built.search, te.BasinHopping) and isinstance(built.search.first, HypothesisStart)
        else:
            assert isinstance(built.search, te.Then)
        return None
    small = ["n_shards=2", "shard_size=4", "transcription.n_active_modes=4", "transcription.n_passive_modes=40"]
    # an absolute output folder (a dataset outside the tree, /work/data/<family>) goes to tmp instead
    words = [f"output={tmp / 'data'}" if w.startswith("output=/") else w for w in words]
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


def _surrogate_export(words: list[str]) -> None:
    """``python -m surrogate.export ...``: its own parser checks the options (a run needs a trained
    surrogate; tests/test_surrogate_export.py runs the command line on one)."""
    from surrogate.export import parse_args

    try:
        args = parse_args(words)
    except SystemExit as e:
        pytest.fail(f"python -m surrogate.export {shlex.join(words)}: its parser refused the documented options ({e})")
    assert args.stem


# JavaScript blocks show the tested consumer (surrogate/node, run by tests/test_surrogate_export.py under
# onnxruntime-node and onnxruntime-web): every statement of a block is a line of one of its modules,
# and every import names one of its npm dependencies or one of its modules.
NODE = REPO / "surrogate" / "node"
# string literals of the C#/C++ engine snippets that are engine identifiers, not names of the files' values
ENGINE_IDENTIFIERS = {"NNERuntimeORTCpu"}


def _javascript(body: str) -> None:
    program = {line.strip() for path in NODE.glob("*.mjs") for line in path.read_text().splitlines()}
    dependencies = set(json.loads((NODE / "package.json").read_text())["dependencies"])
    checked = 0
    for raw in body.splitlines():
        line = raw.strip()
        if not line or line.startswith("//"):
            continue
        imported = re.search(r"""(?:from|import\()\s*["']([^"']+)["']""", line)
        if line.startswith("import ") or imported:
            assert imported, f"an import without a module name: {line!r}"
            name = imported.group(1)
            assert name in dependencies or (NODE / name).is_file(), f"{name!r} is not a dependency or module of {NODE}"
            if not line.startswith("import "):
                assert line in program, f"{line!r} is not a line of surrogate/node/*.mjs"
        else:
            assert line in program, f"{line!r} is not a line of surrogate/node/*.mjs"
        checked += 1
    assert checked >= 2


def _engine_snippet(body: str) -> None:
    """A C# (Unity) or C++ (Unreal) block: every string literal outside an ``#include`` names a value of
    the exported files (inputs, outputs) or is a listed engine identifier, and it uses at least one name."""
    from surrogate.export import COEFFICIENT_INPUTS, COEFFICIENT_OUTPUTS, POSE_INPUTS, POSE_OUTPUTS

    names = {*COEFFICIENT_INPUTS, *COEFFICIENT_OUTPUTS, "multipliers", *POSE_INPUTS, *POSE_OUTPUTS}
    code = "\n".join(line for line in body.splitlines() if not line.lstrip().startswith("#include"))
    literals = re.findall(r'"([^"\\]*)"', code)
    unknown = [lit for lit in literals if lit not in names | ENGINE_IDENTIFIERS]
    assert not unknown, f"string literals {unknown}: neither value names {sorted(names)} nor engine identifiers"
    assert any(re.search(rf"\b{n}\b", code) for n in names), "the snippet names none of the files' values"


def _surrogate_job(module: str, words: list[str], tmp: Path) -> None:
    """``python -m surrogate.train|surrogate.data ...``: the documented config composes (in-process, as
    the entry point composes it); the runs take minutes (docs/surrogate.md has their figures;
    tests/test_surrogate.py runs the training job small)."""
    from hydra import compose, initialize_config_dir

    from torch_effort.cli import CONFIG_PATH
    from torch_effort.config import register_configs

    register_configs()
    name = {"surrogate.train": "surrogate_train", "surrogate.data": "generate"}[module]
    overrides = [w for w in words if not w.startswith("anchor_durations=")]  # surrogate.data's own option
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
        cfg = compose(name, overrides=overrides)
    assert cfg.output


def _surrogate_benchmark(words: list[str]) -> None:
    """``scripts/surrogate_benchmark.py ...``: its parser accepts the options, the surrogate exists."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        args = __import__("surrogate_benchmark").parse_args(words)
    finally:
        sys.path.pop(0)
    assert (REPO / f"{args.stem}.json").is_file(), args.stem


def _script(name: str):
    """The module of ``scripts/<name>.py`` (imported with scripts/ on the path for the import)."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        return __import__(name)
    finally:
        sys.path.pop(0)


def _family_script(script: str, words: list[str]) -> None:
    """``scripts/label_quality.py``, ``family_benchmark.py``, ``learning_curve.py``, ``warm_iterations.py``,
    ``exchange_labels.py``, ``hypothesis_budget.py``, ``hypothesis_pruning.py``, ``surrogate_labels.py``:
    their parsers accept the documented options and the files they name in the checkout exist (the runs
    take hours on the datasets outside the tree, /work/data; docs/families.md has their figures)."""
    module = _script(script)
    try:
        args = module.parse_args(words)
    except SystemExit as e:
        pytest.fail(f"scripts/{script}.py {shlex.join(words)}: its parser refused the documented options ({e})")
    stems = [*getattr(args, "stems", []), *([args.stem] if getattr(args, "stem", None) else [])]
    for stem in stems:  # build/curves/...: made by the learning curve documented beside
        assert stem.startswith("build/") or (REPO / f"{stem}.json").is_file(), stem
    if getattr(args, "config", None):
        assert (REPO / args.config).is_file(), args.config


def _held_out(words: list[str]) -> None:
    """``scripts/held_out.py run|pool ...``: its parser accepts the options; for ``run``, the benchmark's
    parser accepts those after ``--`` (the surrogates exist); for ``pool``, the folder is in the checkout
    with its settings (the sets take hours; docs/families.md has their figures)."""
    held_out = _script("held_out")
    try:
        args, passed = held_out.parse_args(words)
    except SystemExit as e:
        pytest.fail(f"scripts/held_out.py {shlex.join(words)}: its parser refused the documented options ({e})")
    if args.command == "run":
        _family_script("family_benchmark", passed)
    else:
        assert (REPO / args.folder / held_out.SETTINGS).is_file(), f"{args.folder}: no sets to pool"


def _fallback_study(words: list[str]) -> None:
    """``scripts/fallback_study.py FOLDER ...``: its parser accepts the options and the folder is in the
    checkout with its settings and sets (the replay takes minutes a set; docs/families.md has its
    figures; tests/test_surrogate.py checks what it adds to a set)."""
    study = _script("fallback_study")
    try:
        args = study.parse_args(words)
    except SystemExit as e:
        pytest.fail(f"scripts/fallback_study.py {shlex.join(words)}: its parser refused the documented options ({e})")
    assert (REPO / args.folder / "settings.json").is_file(), f"{args.folder}: no held-out sets"
    assert study.held_out.read_folder(REPO / args.folder), f"{args.folder}: no held-out sets"


def _static_server(words: list[str]) -> None:
    """``python -m http.server PORT --directory web``: the folder it serves has the page."""
    folder = words[words.index("--directory") + 1] if "--directory" in words else "."
    assert (REPO / folder / "index.html").is_file(), f"{folder}/index.html: no page to serve"


def _bash_line(line: str, tmp: Path) -> None:
    words = shlex.split(line)
    while words and "=" in words[0] and not words[0].startswith("-"):  # VAR=value prefixes
        words = words[1:]
    if words[:1] == ["nice"]:  # nice -n N command: the command
        words = words[3:] if words[1:2] == ["-n"] else words[1:]
        return _bash_line(shlex.join(words), tmp)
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
    if words and words[0].endswith("python") and words[1:3] == ["-m", "surrogate.export"]:
        return _surrogate_export(words[3:])
    if words and words[0].endswith("python") and words[1:3] in (["-m", "surrogate.train"], ["-m", "surrogate.data"]):
        return _surrogate_job(words[2], words[3:], tmp)
    if words and words[0].endswith("python") and words[1:2] == ["scripts/surrogate_benchmark.py"]:
        return _surrogate_benchmark(words[2:])
    if (
        words
        and words[0].endswith("python")
        and words[1:2]
        in (
            ["scripts/label_quality.py"],
            ["scripts/family_benchmark.py"],
            ["scripts/learning_curve.py"],
            ["scripts/warm_iterations.py"],
            ["scripts/exchange_labels.py"],
            ["scripts/hypothesis_budget.py"],
            ["scripts/hypothesis_pruning.py"],
            ["scripts/surrogate_labels.py"],
        )
    ):
        return _family_script(words[1][len("scripts/") : -len(".py")], words[2:])
    if words and words[0].endswith("python") and words[1:2] == ["scripts/held_out.py"]:
        return _held_out(words[2:])
    if words and words[0].endswith("python") and words[1:2] == ["scripts/fallback_study.py"]:
        return _fallback_study(words[2:])
    if words and words[0].endswith("python") and words[1:3] == ["-m", "http.server"]:
        return _static_server(words[3:])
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
            ["scripts/basis_study.py"],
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
    elif lang in ("js", "javascript"):
        _javascript(body)
    elif lang in ("csharp", "cpp"):
        _engine_snippet(body)
    else:
        pytest.fail(f"{path.name}: no rule for a {lang!r} block")


def test_every_documented_block_is_collected():
    """The fence pattern finds the blocks (a change of style must not silently skip them all)."""
    found = list(_blocks())
    assert len(found) >= 15
    assert sum(1 for p in found if p.values[1] == "python") >= 5
