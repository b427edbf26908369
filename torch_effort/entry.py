"""What the command-line entry points share (``python -m torch_effort``, ``python -m
torch_effort.generate``, ``python -m surrogate.train``, ``python -m surrogate.data``): where the Hydra
configs are, the exit codes of a signal, and the handler that turns the first SIGINT or SIGTERM into
an interrupt the solves see."""

from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path
from typing import Any

__all__ = ["config_path", "CONFIG_PATH", "EXIT_SIGNAL", "StopOnSignal"]

log = logging.getLogger(__name__)


def config_path() -> str:
    """The Hydra config folder of the entry points, found from this file (so they run from any folder):
    the checkout's top-level ``configs/`` when this package sits in a source checkout (editable
    install, ``PYTHONPATH``), else the copy a wheel ships as ``torch_effort/_configs`` (``setup.py``)."""
    package = Path(__file__).resolve().parent
    checkout = package.parent / "configs"
    if (checkout / "config.yaml").is_file() and (package.parent / "pyproject.toml").is_file():
        return str(checkout)
    return str(package / "_configs")


CONFIG_PATH = config_path()
"""The folder :func:`config_path` found."""

EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit codes of a run stopped by a signal: ``128 + signal number``, as a shell reports it."""


class StopOnSignal:
    """While active (in the main thread), the first SIGINT or SIGTERM sets :attr:`event` and is
    remembered in :attr:`signum`; a second one exits at once with its code. The handlers in place
    before are restored on exit.

    Args:
        logger: where the first signal is reported (default this module's).
    """

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}
        self._log = logger or log

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for signum in EXIT_SIGNAL:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, frame) -> None:
        if self.event.is_set():
            raise SystemExit(EXIT_SIGNAL[signal.Signals(signum)])
        self.signum = signum
        self.event.set()
        self._log.warning(
            "%s: stopping at the next iteration and saving (send it again to stop at once)", signal.Signals(signum).name
        )
