"""Figures of solutions, duration sweeps and searches (matplotlib, drawn off screen with Agg).

Needs the ``plot`` extra (``pip install torch-effort[plot]``: matplotlib, pillow, imageio,
imageio-ffmpeg); the rest of the library works without it, and these functions raise an
``ImportError`` naming the extra when it is missing. Figures are made with
:class:`matplotlib.figure.Figure` and an Agg canvas, so the caller's pyplot backend is never changed.

* :func:`plot_solution`: the paper's Fig. 3/5 panels for chosen elements of a solution: the
  coordinates ``Q(t)`` with the boundary conditions marked (a dot at each end and a short stroke
  with the prescribed velocity), the passive force ``A_p(t)`` (zero on a physical motion), the
  active force ``A_a(t)`` and the power ``P(t)``. A failed element is drawn (the iterate it reached)
  with its status in red in its title.
* :func:`plot_sweep`: effort against duration (one or several series), failed points drawn open
  and labelled with their status.
* :func:`plot_minima`: the distinct minima a multi-start search found, with how often each was reached.
* :func:`gather_sweep`: reads the ``results.json`` of every job of a Hydra multirun and draws the
  effort against duration (``python -m torch_effort.plot gather <sweep dir>``).

Animations of the body are in :mod:`torch_effort.animation`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from torch_effort.result import Solution, Status

__all__ = [
    "FIGURE_FORMATS",
    "QUANTITIES",
    "DEFAULT_QUANTITIES",
    "require_plotting",
    "known_units",
    "plot_solution",
    "plot_sweep",
    "plot_minima",
    "sweep_points",
    "is_duration_sweep",
    "gather_sweep",
    "save_figure",
    "main",
]

FIGURE_FORMATS = ("png", "svg")
"""File formats of figures (from the file's suffix)."""

QUANTITIES = ("position", "velocity", "acceleration", "passive_force", "active_force", "power")
"""Rows :func:`plot_solution` can draw."""
DEFAULT_QUANTITIES = ("position", "passive_force", "active_force", "power")
"""The paper's Fig. 5 quantities (q, alpha, A_p) plus the active force and the power."""

DEFAULT_ELEMENTS = 4  # columns drawn when no elements are named

_EXTRA = "pip install torch-effort[plot]"
_FAILED_COLOR = "#c0392b"


def require_plotting(*modules: str) -> None:
    """Import the plotting packages (``matplotlib`` unless others are named) or explain how to get them.

    Raises:
        ImportError: naming the missing package and ``pip install torch-effort[plot]``.
    """
    for name in modules or ("matplotlib",):
        try:
            __import__(name)
        except ImportError as e:
            raise ImportError(f"plots and animations need {name} ({e}): {_EXTRA}") from e


def _figure(width: float, height: float, dpi: float = 100.0, margins: tuple[float, float, float, float] | None = None):
    """A figure on its own Agg canvas (no pyplot, no global backend).

    ``margins``: ``(left, right, bottom, top)`` in inches for a grid of axes (fixed margins draw in
    half the time of matplotlib's constrained layout); ``None``: constrained layout.
    """
    require_plotting()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi, layout=None if margins else "constrained")
    if margins:
        left, right, bottom, top = margins
        fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height)
    FigureCanvasAgg(fig)
    return fig


def _suffix_format(path: str | os.PathLike, allowed: Sequence[str], label: str = "path") -> str:
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in allowed:
        raise ValueError(f"{label}: expected a file ending in one of {['.' + a for a in allowed]}, got {str(path)!r}")
    return fmt


def save_figure(fig, path: str | os.PathLike, *, dpi: float | None = None) -> Path:
    """Write ``fig`` as PNG or SVG (from the suffix), creating the folder.

    Raises:
        ValueError: a suffix other than ``.png`` / ``.svg``.
        OSError: the folder cannot be written.
    """
    path = Path(path)
    fmt = _suffix_format(path, FIGURE_FORMATS)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "svg":
        from matplotlib import rc_context

        # text stays text (searchable, editable); no date, so the same figure gives the same file
        with rc_context({"svg.fonttype": "none", "svg.hashsalt": "torch-effort"}):
            fig.savefig(path, format=fmt, dpi=dpi or fig.dpi, metadata={"Date": None})
    else:
        fig.savefig(path, format=fmt, dpi=dpi or fig.dpi)
    return path


# ---- units ----------------------------------------------------------------------------------------
def known_units(model) -> dict[str, str]:
    """Units of a built-in model's time and coordinates, for axis labels (``{}`` when unknown).

    ``LazyMonkey``: angles in rad and the paper's scaled time unit ``sqrt(r/3g)``; ``HangingChain``:
    angles in rad (its time unit follows the lengths and ``g`` it is given). Other models: none.
    """
    from torch_effort.models import HangingChain, LazyMonkey

    units: dict[str, str] = {}
    if isinstance(model, (LazyMonkey, HangingChain)):
        units.update({name: "rad" for name in model.coordinates})
    if isinstance(model, LazyMonkey):
        units["time"] = "√(r/3g)"
    return units


def _with_unit(text: str, unit: str | None) -> str:
    return f"{text} [{unit}]" if unit else text


# ---- one solution ---------------------------------------------------------------------------------
def _elements(solution: Solution, elements: int | Iterable[int] | None) -> list[int]:
    B = solution.batch_size
    if B == 0:
        raise ValueError("solution: expected at least one element, got an empty batch")
    if elements is None:
        return list(range(min(B, DEFAULT_ELEMENTS)))
    chosen = [elements] if isinstance(elements, int) else list(elements)
    if not chosen:
        raise ValueError("elements: expected at least one element index, got none")
    for i in chosen:
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < B:
            raise ValueError(f"elements: expected indices in 0..{B - 1}, got {i!r}")
    if len(set(chosen)) != len(chosen):
        raise ValueError(f"elements: expected distinct indices, got {chosen}")
    return chosen


def _status_title(index: int, status: Status, effort: float, duration: float) -> tuple[str, bool]:
    failed = status != Status.CONVERGED
    effort_text = f"F = {effort:.6g}" if math.isfinite(effort) else f"F = {effort}"
    return f"element {index}: {status.name}, {effort_text}, T = {duration:.4g}", failed


def plot_solution(
    solution: Solution,
    path: str | os.PathLike | None = None,
    *,
    elements: int | Iterable[int] | None = None,
    quantities: Sequence[str] = DEFAULT_QUANTITIES,
    n_times: int = 400,
    units: Mapping[str, str] | None = None,
    title: str | None = None,
):
    """The paper's Fig. 3/5 panels: one column per element, one row per quantity, against time.

    Rows (``quantities``, from :data:`QUANTITIES`): ``position`` (every coordinate, passive solid,
    active dashed, with the boundary conditions marked: a dot at ``t0`` and ``t1`` and a short
    stroke whose slope is the prescribed velocity), ``velocity``, ``acceleration``, ``passive_force``
    (``A_p``, zero on a physical motion; its largest size is in the legend), ``active_force``
    (``A_a``) and ``power`` (``P`` under the transcription's power expression). Coordinate names come
    from the model, units from ``units`` or :func:`known_units`. The effort shown is
    ``effort_converged`` (under a converged quadrature). An element that did not converge is drawn
    all the same, its status in red in its column's title.

    Args:
        solution: a :class:`~torch_effort.Solution` of ``B`` elements.
        path: where to write the figure (``.png`` or ``.svg``); ``None``: only return it.
        elements: an index or indices to draw (``None``: the first ``min(B, 4)``; the figure's title
            says how many of ``B`` are shown).
        quantities: the rows, in order.
        n_times: times per element at which the motion is evaluated (``>= 2``).
        units: ``{"time": ..., coordinate name: ...}`` overriding :func:`known_units`.
        title: the figure's title (default: the model's class name and which elements).

    Returns:
        The :class:`matplotlib.figure.Figure`.

    Raises:
        ValueError: an element index out of range or repeated, an unknown quantity, ``n_times < 2``,
            a suffix other than ``.png``/``.svg``.
        ImportError: matplotlib missing (``pip install torch-effort[plot]``).
    """
    chosen = _elements(solution, elements)
    quantities = list(quantities)
    unknown = [q for q in quantities if q not in QUANTITIES]
    if unknown or not quantities:
        raise ValueError(f"quantities: expected names from {list(QUANTITIES)}, got {quantities!r}")
    if isinstance(n_times, bool) or not isinstance(n_times, int) or n_times < 2:
        raise ValueError(f"n_times: expected an integer >= 2, got {n_times!r}")
    if path is not None:
        _suffix_format(path, FIGURE_FORMATS)
    model = solution.transcription.model
    unit = {**known_units(model), **dict(units or {})}
    names = model.coordinates
    n_passive = model.n_passive

    sub = solution[chosen]
    times = sub.grid_times(n_times)
    with torch.no_grad():
        motion = {k: v.detach().cpu().double() for k, v in sub.evaluate(times).items()}
    times = times.detach().cpu().double()
    pb = sub.problems
    # A_p at the collocation nodes, where the constraints hold (between them it is small, not zero)
    tr = solution.transcription
    nodes = None
    if "passive_force" in quantities and tr.constraint_kind == "collocation" and n_passive:
        s_c = tr.constraint_nodes.to(pb.t0)
        node_times = pb.t0[:, None] + s_c[None, :] * pb.duration[:, None]
        with torch.no_grad():
            node_force = sub.evaluate(node_times)["force"][..., :n_passive].detach().cpu().double()
        nodes = (node_times.detach().cpu().double(), node_force)
    # an element with non-finite input was not solved: its coefficients describe no motion
    unsolved = (sub.status == Status.NONFINITE_INPUT).cpu()
    for key, value in motion.items():
        value[unsolved] = math.nan
    if nodes is not None:
        nodes[1][unsolved] = math.nan

    fig = _figure(3.6 * len(chosen) + 0.8, 2.2 * len(quantities) + 0.6, margins=(0.95, 0.15, 0.5, 0.65))
    axes = fig.subplots(len(quantities), len(chosen), sharex="col", squeeze=False,
                        gridspec_kw={"wspace": 0.3, "hspace": 0.22})  # fmt: skip
    colors = [f"C{i % 10}" for i in range(len(names))]
    time_label = _with_unit("t", unit.get("time"))
    for col, index in enumerate(chosen):
        t = times[col].numpy()
        status = Status(int(sub.status[col]))
        text, failed = _status_title(index, status, float(sub.effort_converged[col]), float(pb.duration[col]))
        axes[0, col].set_title(text, color=_FAILED_COLOR if failed else "black", fontsize=9)
        for row, quantity in enumerate(quantities):
            ax = axes[row, col]
            _draw_quantity(ax, quantity, t, motion, col, names, n_passive, colors, unit, pb)
            if quantity == "passive_force" and nodes is not None:
                force = nodes[1][col]
                size = force.abs().max().item()  # NaN stays NaN
                ax.plot(nodes[0][col].numpy(), force[:, 0].numpy(), ".", color="black", ms=2,
                        label=f"at the {force.shape[0]} collocation nodes (max |·| {size:.1e})")  # fmt: skip
            low, high = ax.get_ylim()
            ax.set_ylim(low, high + 0.35 * (high - low))  # room above the curves for the legend
            ax.legend(fontsize=7, loc="best", framealpha=0.85)
            if col:  # a row is one quantity: its label once, on the left
                ax.set_ylabel("")
            ax.grid(alpha=0.3)
            if row == len(quantities) - 1:
                ax.set_xlabel(time_label)
            if not torch.isfinite(_values(quantity, motion, col, n_passive)).any():
                ax.text(0.5, 0.5, "no finite values", transform=ax.transAxes, ha="center", color=_FAILED_COLOR)
    shown = f"element {chosen[0]}" if len(chosen) == 1 else f"elements {', '.join(map(str, chosen))}"
    fig.suptitle(title or f"{type(model).__name__}: {shown} of {solution.batch_size}", fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


def _values(quantity: str, motion: dict[str, torch.Tensor], col: int, n_passive: int) -> torch.Tensor:
    if quantity == "power":
        return motion["power"][col]
    if quantity == "passive_force":
        return motion["force"][col, :, :n_passive]
    if quantity == "active_force":
        return motion["force"][col, :, n_passive:]
    return motion[quantity][col]  # position, velocity, acceleration: (N, D)


_ROW_LABELS = {
    "position": "Q",
    "velocity": "Q̇",
    "acceleration": "Q̈",
    "passive_force": "A_p (0: physical)",
    "active_force": "A_a",
    "power": "P",
}


def _draw_quantity(ax, quantity, t, motion, col, names, n_passive, colors, unit, pb) -> None:
    values = _values(quantity, motion, col, n_passive)
    if quantity == "power":
        ax.plot(t, values.numpy(), color="C7", label="P")
        ax.axhline(0.0, color="black", lw=0.5)
        ax.set_ylabel("P")
        return
    if quantity in ("passive_force", "active_force"):
        indices = range(n_passive) if quantity == "passive_force" else range(n_passive, len(names))
    else:
        indices = range(len(names))
    for k, j in enumerate(indices):
        v = values[:, k].numpy()
        label = f"A_{names[j]}" if "force" in quantity else names[j]
        if quantity == "passive_force":
            size = values[:, k].abs().max().item()  # NaN stays NaN
            label += f" (max |·| {size:.1e})"
        elif quantity == "position" and unit.get(names[j]):
            label += f" [{unit[names[j]]}]"
        ax.plot(t, v, color=colors[j], ls="-" if j < n_passive else "--", label=label)
    if quantity == "position":
        _mark_boundary_conditions(ax, t, pb, col, names, colors)
    if quantity == "passive_force":
        ax.axhline(0.0, color="black", lw=0.5)
    same = {unit.get(names[j]) for j in indices}
    ylabel = _ROW_LABELS[quantity]
    if quantity == "position" and len(same) == 1:
        ylabel = _with_unit(ylabel, same.pop())
    ax.set_ylabel(ylabel)


def _mark_boundary_conditions(ax, t, pb, col, names, colors) -> None:
    """A dot at each end and a stroke with the prescribed end velocity (its slope)."""
    t0, t1 = float(pb.t0[col]), float(pb.t1[col])
    stroke = 0.06 * (t1 - t0)
    for j in range(len(names)):
        for time, q, v, sign in (
            (t0, pb.start_position[col, j], pb.start_velocity[col, j], 1.0),
            (t1, pb.end_position[col, j], pb.end_velocity[col, j], -1.0),
        ):
            q, v = float(q), float(v)
            ax.plot([time], [q], "o", color=colors[j], mec="black", ms=5, zorder=3)
            ax.plot([time, time + sign * stroke], [q, q + sign * stroke * v], color="black", lw=1.5, zorder=3)
    ax.plot([], [], "o-", color="grey", mec="black", label="boundary conditions")


# ---- effort against duration ----------------------------------------------------------------------
def _status_of(value: Any, label: str) -> Status:
    if isinstance(value, Status):
        return value
    if isinstance(value, str) and value in Status.__members__:
        return Status[value]
    if isinstance(value, int) and not isinstance(value, bool) and value in {int(s) for s in Status}:
        return Status(value)
    raise ValueError(f"{label}: expected a te.Status, its name or its code, got {value!r}")


def is_duration_sweep(solution: Solution) -> bool:
    """Whether a batch is one problem at several durations: at least two distinct ``T = t1 - t0``
    and the same boundary values and parameters in every element."""
    pb = solution.problems
    if pb.batch_size < 2 or torch.unique(pb.duration).numel() < 2:
        return False
    same = [pb.start_position, pb.end_position, pb.start_velocity, pb.end_velocity, *pb.parameters.values()]
    return all(bool((v == v[:1]).all()) for v in same)


def sweep_points(sweep: Any, label: str = "sweep") -> list[tuple[float, float, Status]]:
    """``(duration, effort, status)`` triples from a :class:`~torch_effort.Solution` (each element,
    with ``effort_converged``), a sequence of solutions, or a sequence of ``(T, effort, status)``
    (status a :class:`~torch_effort.Status`, its name or its code).

    Raises:
        ValueError: an entry of another shape, a duration that is not a finite positive number, a
            status that is not one.
    """
    if isinstance(sweep, Solution):
        sweep = [sweep]
    points: list[tuple[float, float, Status]] = []
    for i, entry in enumerate(sweep):
        where = f"{label}[{i}]"
        if isinstance(entry, Solution):
            for T, F, st in zip(
                entry.problems.duration.tolist(), entry.effort_converged.tolist(), entry.status.tolist()
            ):
                points.append((float(T), float(F), Status(int(st))))
            continue
        if isinstance(entry, (str, bytes)) or not isinstance(entry, Sequence) or len(entry) != 3:
            raise ValueError(f"{where}: expected a Solution or (duration, effort, status), got {entry!r}")
        T, F, st = entry
        try:
            T, F = float(T), float(F)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected numbers for the duration and the effort, got {entry!r}") from None
        if not (math.isfinite(T) and T > 0):
            raise ValueError(f"{where}: expected a finite duration > 0, got {T!r}")
        points.append((T, F, _status_of(st, where)))
    if not points:
        raise ValueError(f"{label}: expected at least one point, got none")
    return points


def plot_sweep(
    sweep: Any,
    path: str | os.PathLike | None = None,
    *,
    log: bool | None = None,
    units: Mapping[str, str] | None = None,
    title: str | None = None,
):
    """Effort against duration.

    Converged points are filled and joined, in order of duration, through the lowest effort found at
    each duration (several starts per duration draw several points). Failed points are drawn open in
    red at their effort, with their status in the legend; a failed point whose effort is not finite
    is drawn at the bottom edge.

    Args:
        sweep: anything :func:`sweep_points` reads, or ``{series label: that}`` for several series.
        path: ``.png`` or ``.svg`` to write (``None``: only return the figure).
        log: a logarithmic effort axis (``None``: when the finite positive efforts span more than a
            factor 100).
        units: ``{"time": ...}`` for the duration axis.
        title: the figure's title.

    Returns:
        The :class:`matplotlib.figure.Figure`.

    Raises:
        ValueError: as :func:`sweep_points`; an empty mapping; a suffix other than ``.png``/``.svg``.
    """
    if path is not None:
        _suffix_format(path, FIGURE_FORMATS)
    if isinstance(sweep, Mapping):
        if not sweep:
            raise ValueError("sweep: expected at least one series, got an empty mapping")
        series = {str(k): sweep_points(v, f"sweep[{k!r}]") for k, v in sweep.items()}
    else:
        series = {"": sweep_points(sweep)}
    fig = _figure(6.4, 4.2)
    ax = fig.subplots()
    finite = [F for pts in series.values() for _, F, _ in pts if math.isfinite(F) and F > 0]
    if log is None:
        log = bool(finite) and max(finite) > 100 * min(finite)
    failed_labels: dict[str, int] = {}
    for k, (name, pts) in enumerate(series.items()):
        color = f"C{k % 10}"
        good = sorted((T, F) for T, F, st in pts if st == Status.CONVERGED and math.isfinite(F))
        if good:
            best: dict[float, float] = {}
            for T, F in good:
                best[T] = min(F, best.get(T, math.inf))
            xs = sorted(best)
            ax.plot(xs, [best[T] for T in xs], "-", color=color, lw=1.2)
            ax.plot([T for T, _ in good], [F for _, F in good], "o", color=color, ms=5,
                    label=f"{name + ': ' if name else ''}converged ({len(good)})")  # fmt: skip
        for T, F, st in pts:
            if st == Status.CONVERGED and math.isfinite(F):
                continue
            failed_labels[st.name] = failed_labels.get(st.name, 0) + 1
            if math.isfinite(F):
                ax.plot([T], [F], "o", mfc="none", mec=_FAILED_COLOR, ms=7)
            else:  # at the bottom edge: x in data, y in axes coordinates
                ax.plot([T], [0.02], "v", mfc="none", mec=_FAILED_COLOR, ms=7, transform=ax.get_xaxis_transform())
            ax.annotate(st.name, (T, F if math.isfinite(F) else 0.02), fontsize=6, color=_FAILED_COLOR,
                        xytext=(4, 4), textcoords="offset points",
                        xycoords="data" if math.isfinite(F) else ax.get_xaxis_transform())  # fmt: skip
    for name, count in failed_labels.items():
        ax.plot([], [], "o", mfc="none", mec=_FAILED_COLOR, label=f"failed: {name} ({count})")
    if log:
        ax.set_yscale("log")
    unit = dict(units or {})
    ax.set_xlabel(_with_unit("duration T = t1 - t0", unit.get("time")))
    ax.set_ylabel("effort F (converged quadrature)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(title or "effort against duration", fontsize=11)
    if path is not None:
        save_figure(fig, path)
    return fig


# ---- distribution of minima -----------------------------------------------------------------------
def _minima(minima: Any, rtol: float) -> list[tuple[float, int]]:
    """``[(effort, count)]`` sorted by effort, efforts within ``rtol`` of each other merged."""
    if isinstance(minima, Mapping):
        pairs = list(minima.items())
    else:
        pairs = []
        for i, entry in enumerate(minima):
            if isinstance(entry, Sequence) and not isinstance(entry, (str, bytes)):
                if len(entry) != 2:
                    raise ValueError(f"minima[{i}]: expected an effort or (effort, count), got {entry!r}")
                pairs.append(tuple(entry))
            else:
                pairs.append((entry, 1))
    out: list[tuple[float, int]] = []
    for effort, count in pairs:
        try:
            F = float(effort)
        except (TypeError, ValueError):
            raise ValueError(f"minima: expected efforts as numbers, got {effort!r}") from None
        if not math.isfinite(F):
            raise ValueError(f"minima: expected finite efforts (count failed starts in failed=), got {effort!r}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"minima: expected counts as integers >= 1, got {count!r} for effort {F}")
        out.append((F, count))
    if not out:
        raise ValueError("minima: expected at least one effort, got none")
    out.sort()
    merged = [out[0]]
    for F, n in out[1:]:
        G, m = merged[-1]
        if abs(F - G) <= rtol * max(abs(F), abs(G)):
            merged[-1] = (G, m + n)
        else:
            merged.append((F, n))
    return merged


def plot_minima(
    minima: Any,
    path: str | os.PathLike | None = None,
    *,
    failed: Mapping[str, int] | int | None = None,
    rtol: float = 1e-6,
    title: str | None = None,
):
    """The distinct local minima of a multi-start search and how many starts reached each.

    Args:
        minima: ``{effort: count}``, a sequence of efforts (one per converged start), or a sequence
            of ``(effort, count)``; efforts within ``rtol`` (relative) of each other count as one minimum.
        path: ``.png`` or ``.svg`` to write (``None``: only return the figure).
        failed: starts that did not converge, as a count or ``{status name: count}`` (shown in the title).
        rtol: relative tolerance under which two efforts are the same minimum.
        title: the figure's title.

    Returns:
        The :class:`matplotlib.figure.Figure`.

    Raises:
        ValueError: a non-finite effort, a count that is not an integer >= 1, no efforts, a negative
            ``rtol``, a suffix other than ``.png``/``.svg``.
    """
    if path is not None:
        _suffix_format(path, FIGURE_FORMATS)
    if not (isinstance(rtol, (int, float)) and math.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol: expected a finite number >= 0, got {rtol!r}")
    found = _minima(minima, float(rtol))
    if isinstance(failed, int) and not isinstance(failed, bool):
        failed = {"failed": failed} if failed else {}
    failed = dict(failed or {})
    for name, n in failed.items():
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f"failed: expected counts as integers >= 0, got {n!r} for {name!r}")
    efforts = [F for F, _ in found]
    counts = [n for _, n in found]
    fig = _figure(6.4, 4.2)
    ax = fig.subplots()
    ax.vlines(efforts, 0, counts, color="C0", lw=2)
    ax.plot(efforts, counts, "o", color="C0")
    ax.plot([efforts[0]], [counts[0]], "*", color="C3", ms=14, label=f"lowest: F = {efforts[0]:.6g}")
    for F, n in found:
        ax.annotate(f"{F:.4g}", (F, n), xytext=(0, 6), textcoords="offset points", ha="center", fontsize=7)
    positive = [F for F in efforts if F > 0]
    if len(positive) == len(efforts) and max(efforts) > 100 * min(efforts):
        ax.set_xscale("log")
    ax.set_ylim(0, max(counts) * 1.25)
    ax.set_xlabel("effort F of the minimum")
    ax.set_ylabel("starts that reached it")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    total = sum(counts)
    head = title or f"{len(found)} distinct minima from {total} converged starts"
    if failed:
        head += "\nnot converged: " + ", ".join(f"{k} {v}" for k, v in failed.items())
    ax.set_title(head, fontsize=10)
    if path is not None:
        save_figure(fig, path)
    return fig


# ---- a Hydra multirun's jobs gathered ------------------------------------------------------------
def _job_results(sweep_dir: Path) -> list[tuple[Path, dict[str, Any]]]:
    found = []
    for path in sorted(sweep_dir.glob("**/results.json")):
        try:
            record = json.loads(path.read_text())
            record["run"], record["problems"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not a torch_effort results.json ({type(e).__name__}: {e})") from None
        found.append((path, record))
    return found


def gather_sweep(
    sweep_dir: str | os.PathLike, formats: Sequence[str] = ("png",), name: str = "effort_vs_duration"
) -> list[Path]:
    """Draw effort against duration for every problem of every job of a multirun.

    Reads each ``results.json`` below ``sweep_dir`` (one per job), takes each problem's
    ``duration``, ``effort_converged`` and ``status`` (one series per model), and writes
    ``<name>.<format>`` for each format and ``<name>.json`` (the points, strict JSON, and where each
    came from) into ``sweep_dir``.

    Args:
        sweep_dir: the multirun's folder (Hydra's ``hydra.sweep.dir``).
        formats: figure formats, from :data:`FIGURE_FORMATS`.
        name: the files' stem.

    Returns:
        The paths written, the figures first.

    Raises:
        ValueError: no folder, no ``results.json`` below it, a file that is not one, an unknown format.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise ValueError(f"sweep_dir: expected a folder, got {str(sweep_dir)!r}")
    formats = list(formats)
    bad = [f for f in formats if f not in FIGURE_FORMATS]
    if bad or not formats:
        raise ValueError(f"formats: expected names from {list(FIGURE_FORMATS)}, got {formats!r}")
    jobs = _job_results(sweep_dir)
    if not jobs:
        raise ValueError(f"sweep_dir: no results.json below {str(sweep_dir)!r}")
    series: dict[str, list[tuple[float, float, str]]] = {}
    rows = []
    time_units = set()
    for path, record in jobs:
        model = str(record["run"].get("model", "?"))
        time_units.add(record["run"].get("model_class"))
        for p in record["problems"]:
            point = (float(p["duration"]), float(p["effort_converged"]), str(p["status"]))
            series.setdefault(model, []).append(point)
            rows.append(
                {
                    "model": model,
                    "job": str(path.parent.relative_to(sweep_dir)),
                    "element": p.get("element"),
                    "duration": p["duration"],
                    "effort_converged": p["effort_converged"],
                    "status": p["status"],
                }
            )
    units = {"time": "√(r/3g)"} if time_units == {"LazyMonkey"} else None
    title = f"effort against duration: {len(jobs)} job(s), {len(rows)} problem(s)"
    fig = plot_sweep(series if len(series) > 1 else next(iter(series.values())), units=units, title=title)
    written = [save_figure(fig, sweep_dir / f"{name}.{fmt}") for fmt in formats]
    from torch_effort.io import write_json

    table = sweep_dir / f"{name}.json"
    write_json(table, {"points": rows})
    return [*written, table]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m torch_effort.plot gather <sweep dir> [--format png svg]``."""
    parser = argparse.ArgumentParser(prog="python -m torch_effort.plot", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    gather = sub.add_parser("gather", help="effort against duration from a multirun's results.json files")
    gather.add_argument("sweep_dir", help="the multirun's folder (hydra.sweep.dir)")
    gather.add_argument("--format", nargs="+", default=["png"], choices=FIGURE_FORMATS, dest="formats")
    gather.add_argument("--name", default="effort_vs_duration", help="stem of the files written")
    args = parser.parse_args(argv)
    try:
        written = gather_sweep(args.sweep_dir, args.formats, args.name)
    except ValueError as e:
        parser.error(str(e))
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
