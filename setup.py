"""Build step that ships the repository's ``configs/`` inside the package (as ``torch_effort/_configs``).

``configs/`` at the top of the repository stays the one source of the Hydra configs; a wheel (built
from the checkout or from an sdist, which carries ``configs/`` through ``MANIFEST.in``) gets a copy,
so that ``python -m torch_effort`` and ``python -m torch_effort.generate`` run from any folder after
``pip install .``. The entry points read the checkout's ``configs/`` when there is one (an editable
install, ``PYTHONPATH=.``), else this copy (``torch_effort.entry.config_path``). Everything else is in
``pyproject.toml``.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONFIGS = Path(__file__).resolve().parent / "configs"


class BuildPyWithConfigs(build_py):
    """``build_py`` that also copies ``configs/**/*.yaml`` to ``<build_lib>/torch_effort/_configs``."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):  # an editable install reads the checkout's configs/
            return
        if not (CONFIGS / "config.yaml").is_file():
            raise FileNotFoundError(f"{CONFIGS}: the Hydra configs to ship are missing (config.yaml)")
        target = Path(self.build_lib) / "torch_effort" / "_configs"
        shutil.rmtree(target, ignore_errors=True)
        for source in sorted(CONFIGS.rglob("*.yaml")):
            dest = target / source.relative_to(CONFIGS)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, dest)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs = super().get_outputs(include_bytecode)
        if getattr(self, "editable_mode", False):
            return outputs
        target = Path(self.build_lib) / "torch_effort" / "_configs"
        return outputs + [str(target / p.relative_to(CONFIGS)) for p in sorted(CONFIGS.rglob("*.yaml"))]


setup(cmdclass={"build_py": BuildPyWithConfigs})
