"""How the house is built: one version, no module importing the front door or its own package's
``__init__`` back, and entry points sharing helpers through ``torch_effort.entry`` (issue 18, item 4)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import torch_effort as te
from torch_effort import _version

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "torch_effort"
# the command-line edge: these build the library from configs and may use the front door
ENTRY_POINTS = {"cli.py", "config.py", "generate.py", "__main__.py"}


def _imports(path: Path):
    """``(module, names)`` of every import statement in ``path`` (function bodies included)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module, tuple(alias.name for alias in node.names)


def test_one_version():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+ (the package supports 3.10)
    assert te.__version__ == _version.__version__
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "version" not in pyproject["project"] and "version" in pyproject["project"]["dynamic"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "torch_effort._version.__version__"}
    written = []
    for path in [*PACKAGE.rglob("*.py"), *(REPO / "surrogate").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__version__" for t in node.targets):
                if isinstance(node.value, ast.Constant):
                    written.append(path.relative_to(REPO).as_posix())
    assert written == ["torch_effort/_version.py"]


def test_no_module_imports_the_front_door_or_its_own_package_back():
    submodules = {p.stem for p in PACKAGE.glob("*.py")} | {p.name for p in PACKAGE.iterdir() if p.is_dir()}
    found = []
    for path in PACKAGE.rglob("*.py"):
        where = path.relative_to(PACKAGE)
        if where.name == "__init__.py" and len(where.parts) == 1 or where.name in ENTRY_POINTS:
            continue
        own = "torch_effort." + ".".join(where.parts[:-1]) if len(where.parts) > 1 else None
        for module, names in _imports(path):
            if module == "torch_effort" and (not names or set(names) - submodules):
                found.append(f"{where}: the front door ({module} {names})")
            if own and module == own and where.name != "__init__.py":
                found.append(f"{where}: its own package's __init__ ({module} {names})")
    assert found == []


def test_entry_points_share_helpers_through_torch_effort_entry():
    users = [PACKAGE / "generate.py", *(REPO / "surrogate").glob("*.py")]
    for path in users:
        for module, names in _imports(path):
            assert module != "torch_effort.cli", f"{path.name} imports {names} from torch_effort.cli"
    from torch_effort import cli, entry

    assert cli.CONFIG_PATH == entry.CONFIG_PATH and cli.EXIT_SIGNAL is entry.EXIT_SIGNAL
