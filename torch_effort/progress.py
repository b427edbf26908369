"""Progress people can read: a tqdm bar on a terminal, plain periodic log lines elsewhere.

Two reporters, both driven by the solver's per-pass :class:`~torch_effort.Progress`:

* :class:`SolveProgress`, a ``callback`` for :func:`torch_effort.solve`: a bar over the batch's
  elements (done = converged or failed) with the iteration, the converged count and the worst
  violation among the running elements; or a log line every ``every`` seconds
  (``iteration 1: RUNNING 64; worst violation 1.4e+00; 3 s``: the status counts as
  :func:`~torch_effort.result.status_counts` writes them).
* :class:`GenerationProgress`, for :func:`torch_effort.datasets.generate`: a bar over the problems of
  the shards to solve, moving within a shard as its elements finish, with the shards written, the
  converged fraction and tqdm's ETA; or a log line per shard (at most one every ``every`` seconds,
  and always the last) with the same figures and an ETA.

A ``mode`` is ``"bar"``, ``"log"``, ``"none"`` or ``"auto"`` (:data:`MODES`): ``auto`` draws a bar when
the stream (default ``sys.stderr``) is a terminal and writes log lines otherwise (a CI log, a
redirected file, a test's captured output). The bar is written to the stream; log lines go to a
:mod:`logging` logger (the entry points' Hydra log).
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

from torch_effort.result import status_counts
from torch_effort.solvers import Progress

__all__ = ["MODES", "resolve_mode", "SolveProgress", "GenerationProgress", "format_duration"]

MODES = ("auto", "bar", "log", "none")
"""The ``progress`` options of the entry points: see the module docstring."""

_log = logging.getLogger(__name__)


def resolve_mode(mode: str, stream: TextIO | None = None) -> str:
    """``mode`` with ``auto`` resolved: ``bar`` if ``stream`` (default ``sys.stderr``) is a terminal,
    else ``log``.

    Raises:
        ValueError: ``mode`` is not one of :data:`MODES`.
    """
    if mode not in MODES:
        raise ValueError(f"progress: expected one of {list(MODES)}, got {mode!r}")
    if mode != "auto":
        return mode
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    try:
        return "bar" if callable(isatty) and isatty() else "log"
    except ValueError:  # a closed stream
        return "log"


def format_duration(seconds: float) -> str:
    """``seconds`` as ``"42 s"``, ``"3 min 20 s"``, ``"5 h 07 min"`` or ``"2 d 04 h"`` (``"?"`` if not finite)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    if s < 86400:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    return f"{s // 86400} d {s % 86400 // 3600:02d} h"


def _bar(total: int, desc: str, unit: str, stream: TextIO | None):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr if stream is None else stream, dynamic_ncols=True)


class _BarOwner:
    """What both progress reporters share: the tqdm bar they may own, closed on ``close()`` or on
    leaving a ``with`` block."""

    _bar = None

    def close(self) -> None:
        """Close the bar (if one was drawn)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SolveProgress(_BarOwner):
    """A ``callback`` for :func:`torch_effort.solve` that shows how the solve goes.

    Args:
        mode: ``bar``, ``log``, ``none`` or ``auto`` (:func:`resolve_mode`).
        every: seconds between log lines (the first pass is always logged).
        interrupt: an object with ``is_set()``: once set, nothing more is reported (the entry point
            is saving and exiting).
        logger: where log lines go (default this module's).
        stream: the bar's stream (default ``sys.stderr``).

    Use it as a context manager (or call :meth:`close`) so the bar is closed before what is printed
    next. Calling it costs nothing beyond the solver's :class:`~torch_effort.Progress` in modes
    ``none`` and ``log`` (between log lines), and a tqdm update in mode ``bar``.

    Raises:
        ValueError: an unknown ``mode`` or ``every <= 0``.
    """

    def __init__(
        self,
        mode: str = "auto",
        *,
        every: float = 10.0,
        interrupt: Any = None,
        logger: logging.Logger | None = None,
        stream: TextIO | None = None,
        desc: str = "solve",
    ) -> None:
        if not (isinstance(every, (int, float)) and every > 0):
            raise ValueError(f"every: expected a number of seconds > 0, got {every!r}")
        self.mode = resolve_mode(mode, stream)
        self.every = float(every)
        self.interrupt = interrupt
        self.logger = logger if logger is not None else _log
        self.stream = stream
        self.desc = desc
        self.last: Progress | None = None
        self._bar = None
        self._logged = -math.inf

    def __call__(self, progress: Progress) -> None:
        self.last = progress
        if self.mode == "none" or (self.interrupt is not None and self.interrupt.is_set()):
            return
        if self.mode == "bar":
            if self._bar is None:
                self._bar = _bar(progress.batch_size, self.desc, "element", self.stream)
            self._bar.set_postfix_str(self._postfix(progress), refresh=False)
            self._bar.update(progress.done - self._bar.n)
            return
        now = time.perf_counter()
        if now - self._logged >= self.every:
            self._logged = now
            self.logger.info(
                "iteration %d: %s; worst violation %s; %s",
                progress.iteration,
                status_counts(progress.status.tolist()),
                _violation(progress),
                format_duration(progress.elapsed_s),
            )

    @staticmethod
    def _postfix(p: Progress) -> str:
        return f"it {p.iteration}, converged {p.converged}, failed {p.failed}, worst violation {_violation(p)}"


def _violation(p: Progress) -> str:
    return "-" if math.isnan(p.worst_violation) else f"{p.worst_violation:.1e}"


class GenerationProgress(_BarOwner):
    """What :func:`torch_effort.datasets.generate` reports as it solves shards.

    :func:`~torch_effort.datasets.generate` makes one from its ``progress`` mode, or takes one made by
    the caller (who reads the counts afterwards, e.g. for :func:`~torch_effort.datasets.summary_table`),
    and calls :meth:`start` once it knows the shards to solve.

    Args:
        mode: ``bar``, ``log``, ``none`` or ``auto`` (:func:`resolve_mode`).
        every: at most one log line every ``every`` seconds (the last shard is always logged).
        logger: where log lines go (default this module's).
        stream: the bar's stream (default ``sys.stderr``).

    Attributes:
        n_shards, shard_size: the shards this run solves and their size (set by :meth:`start`).
        shards, problems, converged: written by this run so far.
        elapsed_s: seconds since :meth:`start` (or construction).

    Raises:
        ValueError: an unknown ``mode`` or ``every <= 0``.
    """

    def __init__(
        self,
        mode: str = "auto",
        *,
        every: float = 10.0,
        logger: logging.Logger | None = None,
        stream: TextIO | None = None,
    ) -> None:
        if not (isinstance(every, (int, float)) and every > 0):
            raise ValueError(f"every: expected a number of seconds > 0, got {every!r}")
        self.mode = resolve_mode(mode, stream)
        self.every = float(every)
        self.logger = logger if logger is not None else _log
        self.stream = stream
        self.n_shards = self.shard_size = 0
        self.shards = self.problems = self.converged = 0
        self._start = time.perf_counter()
        self._logged = -math.inf
        self._bar = None

    def start(self, n_shards: int, shard_size: int) -> GenerationProgress:
        """Begin a run of ``n_shards`` shards of ``shard_size`` problems (draws the bar); returns itself."""
        self.n_shards, self.shard_size = int(n_shards), int(shard_size)
        self._start = time.perf_counter()
        if self.mode == "bar" and self._bar is None:
            self._bar = _bar(self.n_shards * self.shard_size, "generate", "problem", self.stream)
            self._bar.set_postfix_str(self._postfix(), refresh=False)
        return self

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self._start

    def solve_callback(self) -> Callable[[Progress], None] | None:
        """A ``callback`` for the solve of the next shard (moves the bar within the shard), or ``None``
        when there is no bar (no cost to the solve)."""
        if self._bar is None:
            return None
        bar, base = self._bar, self.problems

        def callback(progress: Progress) -> None:
            bar.update(base + progress.done - bar.n)

        return callback

    def shard_done(self, record: Mapping[str, Any]) -> None:
        """Count a written shard (its manifest entry: ``file``, ``rows``, ``status_counts``)."""
        self.shards += 1
        self.problems += int(record["rows"])
        self.converged += int(record["status_counts"].get("CONVERGED", 0))
        if self._bar is not None:
            self._bar.set_postfix_str(self._postfix(), refresh=False)
            self._bar.update(self.problems - self._bar.n)
            self._bar.refresh()
            return
        if self.mode != "log":
            return
        now = time.perf_counter()
        if now - self._logged < self.every and self.shards < self.n_shards:
            return
        self._logged = now
        elapsed = self.elapsed_s
        rate = self.problems / elapsed if elapsed > 0 else math.inf
        left = (self.n_shards - self.shards) * self.shard_size
        self.logger.info(
            "%s: shards %d/%d, problems %d/%d, converged %d (%.1f%%), %.2f problems/s, %s elapsed, ETA %s",
            record["file"],
            self.shards,
            self.n_shards,
            self.problems,
            self.n_shards * self.shard_size,
            self.converged,
            100.0 * self.converged / max(1, self.problems),
            rate,
            format_duration(elapsed),
            format_duration(left / rate if rate > 0 else math.inf),
        )

    def _postfix(self) -> str:
        share = f"{100.0 * self.converged / self.problems:.1f}%" if self.problems else "-"
        return f"shards {self.shards}/{self.n_shards}, converged {share}"
