"""The Hydra entry point: ``python -m torch_effort [group=choice ...] [key=value ...]``.

Composes ``configs/config.yaml`` with the ``model``, ``problem``, ``transcription`` and ``solver``
groups (typed by the schemas in :mod:`torch_effort.config`), solves the batch, logs a summary table
and writes ``results.json``, ``coefficients.pt`` and what the ``outputs`` group asks for (a figure,
an animation, motion files: :func:`write_outputs`) into Hydra's output directory; a multirun over
``problem.t1`` ends with a figure of effort against duration (:class:`GatherSweep`). See
``docs/cli.md`` and ``docs/outputs.md``.

Exit codes: 0 every element converged (or ``allow_failures=true``); 1 an error (a config that does
not compose or build, a Python exception: Hydra reports it); 2 a malformed command line (Hydra's
argument parser); 3 some element did not converge (:data:`EXIT_FAILURES`; in a multirun, after every
job ran); 130 / 143 stopped by SIGINT / SIGTERM (:data:`EXIT_SIGNAL`). On the first SIGINT or SIGTERM
the solve stops at its next iteration (a ``search``: its running solve, and no other starts), the
results are saved (``results.json`` marked incomplete, the elements still running ``INTERRUPTED``; a
search's best so far per problem, its report ``interrupted``) and the process exits, ending a multirun after the
current job (``resume=true`` in the same output directory redoes only unfinished jobs); a second
signal exits at once.

Examples::

    python -m torch_effort                                   # toy 2, the paper's boundary conditions
    python -m torch_effort +experiment=handstand             # the lazy monkey's hand-stand
    python -m torch_effort +experiment=toy2_batch            # 64 random toy-2 problems
    python -m torch_effort -m +experiment=handstand,toy2_batch
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

import torch_effort as te
from torch_effort._linalg import intra_op_threads
from torch_effort.config import MOTION_FORMATS, OutputPlan, Run, build_output, build_run, choice_name, register_configs
from torch_effort.entry import CONFIG_PATH, EXIT_SIGNAL, StopOnSignal, config_path
from torch_effort.io import describe_options as _describe
from torch_effort.io import json_number as _number
from torch_effort.io import jsonable as _jsonable
from torch_effort.io import write_json
from torch_effort.progress import SolveProgress
from torch_effort.result import status_counts

__all__ = [
    "CONFIG_PATH",
    "config_path",
    "EXIT_FAILURES",
    "EXIT_SIGNAL",
    "main",
    "task",
    "run",
    "summary_table",
    "status_counts",
    "write_outputs",
    "GatherSweep",
]

log = logging.getLogger(__name__)


register_configs()

EXIT_FAILURES = 3
"""Exit code of a run in which some element did not converge (unless ``allow_failures=true``)."""

# top-level keys that change what is printed or the exit code, not what a job computes and saves:
# a resumed job compares its config with the saved one without them
_NOT_RESULTS = ("resume", "print_limit", "throw", "allow_failures", "progress")
# output directories of this process's jobs that ended with failed elements (the exit code)
_FAILED_JOBS: list[str] = []


def summary_table(solution: te.Solution, limit: int | None = None) -> str:
    """The run's summary: :meth:`Solution.format_table` with the ``time/B(s)`` column, every row
    unless ``limit`` (the rest are in results.json)."""
    return solution.format_table(limit, time_column=True, more=" in results.json")


def _problem_records(run: Run, solution: te.Solution) -> list[dict[str, Any]]:
    pb, names = solution.problems, run.model.coordinates

    def named(t: torch.Tensor, i: int) -> dict[str, float | str]:
        return {n: _number(v) for n, v in zip(names, t[i].tolist())}

    records = []
    for r in solution.summary_rows():
        i = r["element"]
        status = te.Status[r["status"]]
        records.append(
            {
                "element": i,
                "start": named(pb.start_position, i),
                "end": named(pb.end_position, i),
                "start_velocity": named(pb.start_velocity, i),
                "end_velocity": named(pb.end_velocity, i),
                "t0": _number(pb.t0[i]),
                "t1": _number(pb.t1[i]),
                "duration": _number(pb.duration[i]),
                "parameters": {k: _number(v[i]) for k, v in pb.parameters.items()},
                "status": status.name,
                "status_message": solution.reason(status),
                "effort": _number(r["effort"]),
                "effort_converged": _number(r["effort_converged"]),
                "violation": _number(r["violation"]),
                "feasibility_tolerance": _number(r["feasibility_tolerance"]),
                "stationarity": _number(r["stationarity"]),
                "iterations": r["iterations"],
                "min_reduced_eig": _number(r["min_reduced_eig"]),
                "time_share_s": _number(r["time_share_s"]),
                "coefficients": _jsonable(solution.coefficients[i]),
            }
        )
    return records


def _config_record(cfg: DictConfig) -> Any:
    return _jsonable(OmegaConf.to_container(cfg, resolve=True, enum_to_str=True))


def _same_job(saved: Any, current: Any) -> bool:
    """Whether two saved configs describe the same job (ignoring the keys in ``_NOT_RESULTS``)."""
    if not (isinstance(saved, dict) and isinstance(current, dict)):
        return False
    return {k: v for k, v in saved.items() if k not in _NOT_RESULTS} == {
        k: v for k, v in current.items() if k not in _NOT_RESULTS
    }


def _metadata(cfg: DictConfig, run: Run, solution: te.Solution, wall: float, output_dir: Path) -> dict[str, Any]:
    tr = run.transcription
    return {
        "complete": False,  # set when everything the job writes is written (see _job)
        "model": cfg.model.name,
        "model_class": type(run.model).__name__,
        "passive": list(run.model.passive),
        "active": list(run.model.active),
        "model_parameters": _jsonable(run.model.parameters),
        "N_a": tr.n_active_modes,
        "N_p": tr.n_passive_modes,
        "n_variables": tr.n_variables,
        "n_constraints": tr.n_constraints,
        "quadrature": _describe(tr.quadrature),
        "constraints": tr.constraint_kind,
        "power": choice_name(cfg.transcription.power),
        "effort_rate": _describe(tr.effort_rate),
        "dtype": str(run.dtype).removeprefix("torch."),
        "device": str(run.device),
        "solver": _jsonable(run.solver),
        "batch_size": solution.batch_size,
        "converged": int(solution.converged.sum()),
        "solve_wall_time_s": solution.wall_time,
        "wall_time_s": wall,
        "torch_version": torch.__version__,
        "torch_effort_version": te.__version__,
        "output_dir": str(output_dir),
        "config": _config_record(cfg),
    }


def _verify(solution: te.Solution):
    """``(report, None)``, or ``(None, why)`` where :func:`~torch_effort.verification.verify` refused to
    start (its estimated time or memory is above its limits)."""
    try:
        verification = importlib.import_module("torch_effort.verification")
    except ImportError as e:
        raise RuntimeError(
            f"verify=true needs torch_effort.verification.verify, which could not be imported ({e}); "
            "run with verify=false"
        ) from e
    refused = getattr(verification, "VerificationRefused", ())
    try:
        return verification.verify(solution), None
    except refused as e:
        return None, str(e)


def _write_json(path: Path, results: dict[str, Any]) -> None:
    write_json(path, results)


def _saved_results(cfg: DictConfig, output_dir: Path) -> tuple[dict[str, Any] | None, str]:
    """The complete results of this job saved in ``output_dir``, or ``None`` and why not."""
    path = output_dir / "results.json"
    if not path.exists():
        return None, f"no results.json in {output_dir}"
    try:
        saved = json.loads(path.read_text())
        meta, _ = saved["run"], saved["problems"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"{path} cannot be read ({type(e).__name__}: {e})"
    if meta.get("complete") is not True:
        return None, f"{path} is incomplete (an interrupted job)"
    if not _same_job(meta.get("config"), _config_record(cfg)):
        return None, f"{path} was written for another config"
    if cfg.save_coefficients and cfg.outputs.coefficients and not (output_dir / "coefficients.pt").exists():
        return None, f"{output_dir / 'coefficients.pt'} is missing"
    return saved, f"{path} is complete for this config"


def _failure_text(records: list[dict[str, Any]], limit: int = 10) -> str | None:
    """Which elements did not converge and why (the ``te.SolveError`` text), from result records."""
    bad = [p for p in records if p["status"] != "CONVERGED"]
    if not bad:
        return None
    lines = [f"{len(bad)} of {len(records)} problems did not converge:"]
    for p in bad[:limit]:
        lines.append(
            f"  element {p['element']}: {p['status']} ({p['status_message']}); violation={p['violation']}, "
            f"stationarity={p['stationarity']}, iterations={p['iterations']}"
        )
    if len(bad) > limit:
        lines.append(f"  ... and {len(bad) - limit} more")
    return "\n".join(lines)


def run(cfg: DictConfig, output_dir: str | os.PathLike, *, interrupt: threading.Event | None = None) -> dict[str, Any]:
    """Build, solve, report and save one composed config.

    Args:
        cfg: a config composed from ``configs/config.yaml``.
        output_dir: where ``results.json``, ``coefficients.pt`` and the ``outputs`` group's files go
            (created if absent).
        interrupt: set (e.g. by a signal handler), it stops the solve at its next iteration; the
            results are saved with the elements still running ``INTERRUPTED`` and
            ``results.json["run"]["complete"]`` false, and verification is skipped.

    Returns:
        The contents written to ``results.json`` (with ``resume=true`` and a complete saved result
        for this config, the saved contents: nothing is solved).

    Raises:
        ValueError: ``throw=true`` with ``allow_failures=true``; a key the schemas do not know; an
            ``outputs`` option that does not hold (checked before the solve:
            :func:`~torch_effort.config.build_output`).
        hydra.errors.InstantiationException: a group that does not build (wrapping a ``ValueError``).
        RuntimeError: ``verify=true`` and :mod:`torch_effort.verification` cannot be imported.
        torch_effort.SolveError: ``throw=true`` and some element of this solve did not converge
            (after saving; not for a resumed job, whose saved statuses say it).
    """
    results, solution = _job(cfg, output_dir, interrupt)
    if cfg.throw and solution is not None:
        solution.error_if_failed()
    return results


def _job(cfg: DictConfig, output_dir, interrupt) -> tuple[dict[str, Any], te.Solution | None]:
    start = time.perf_counter()
    if cfg.throw and cfg.allow_failures:
        raise ValueError(
            "throw and allow_failures: expected at most one of them true, got throw=true and allow_failures=true "
            "(throw makes a failed element an error, allow_failures makes it exit 0)"
        )
    output_dir = Path(output_dir)
    # what the run writes, checked (formats, frame rates, writable folders) before anything is solved
    plan = build_output(OmegaConf.to_container(cfg.outputs, resolve=True, enum_to_str=True), output_dir)
    if cfg.resume and not plan.results:
        raise ValueError("resume=true needs results.json: expected outputs.results=true, got false")
    if cfg.resume:
        saved, why = _saved_results(cfg, output_dir)
        if saved is not None:
            log.info("resume: %s; not solved again (resume=false to redo it)", why)
            statuses = [p["status"] for p in saved["problems"]]
            log.info("saved: converged %d/%d: %s", statuses.count("CONVERGED"), len(statuses), status_counts(statuses))
            return saved, None
        log.info("resume: %s; solving", why)
    built = build_run(cfg)
    plan = plan.for_model(built.model, built.problems)  # e.g. an animation of a model without geometry
    for note in plan.notes:  # e.g. the default figure without the plot extra
        log.warning("%s", note)
    # the solver's thread count (solver.threads) holds for the whole job, verification included
    with intra_op_threads(built.solver.threads if built.device.type == "cpu" else None):
        return _run(cfg, built, output_dir, start, interrupt, plan)


def _run(
    cfg: DictConfig, built: Run, output_dir: Path, start: float, interrupt, plan: OutputPlan
) -> tuple[dict[str, Any], te.Solution]:
    tr, pb = built.transcription, built.problems
    log.info(
        "model %s (%s), %d problem(s), N_a=%d, N_p=%d, quadrature %s, power %s, %s on %s",
        cfg.model.name,
        type(built.model).__name__,
        pb.batch_size,
        tr.n_active_modes,
        tr.n_passive_modes,
        tr.quadrature,
        choice_name(cfg.transcription.power),
        str(built.dtype).removeprefix("torch."),
        built.device,
    )
    keyboard = None
    report = None
    if built.search is not None and not isinstance(built.search, te.SingleStart):
        # a search composes several solves: the interrupt reaches each, and the search stops with its
        # best so far; progress is reported per solve (a new bar or log sequence at each solve's first pass)
        with SolveProgress(cfg.progress, interrupt=interrupt, logger=log, desc="search solve") as progress:

            def per_solve(p) -> None:
                if p.iteration == 1:
                    progress.close()
                progress(p)

            try:
                found = built.search.search(
                    tr, pb, solver=built.solver, throw=False, interrupt=interrupt, callback=per_solve
                )
            except te.search.SearchInterrupted as e:  # Ctrl-C without our signal handler: save, re-raise
                found, keyboard = e.result, e
        solution, report = found.solution, found.report
        log.info("search\n%s", report.format_table(cfg.print_limit))
    else:
        # progress: a bar on a terminal, a log line every 10 s elsewhere (closed before the summary)
        with SolveProgress(cfg.progress, interrupt=interrupt, logger=log) as progress:
            try:
                solution = te.solve(tr, pb, solver=built.solver, throw=False, interrupt=interrupt, callback=progress)
            except te.SolveInterrupted as e:  # Ctrl-C without our signal handler (run() from Python): save, re-raise
                solution, keyboard = e.solution, e
    if plan.summary:
        log.info("summary\n%s", summary_table(solution, cfg.print_limit))
    else:
        log.info(
            "converged %d/%d: %s",
            int(solution.converged.sum()),
            solution.batch_size,
            status_counts(solution.status.tolist()),
        )

    results = {
        "run": _metadata(cfg, built, solution, time.perf_counter() - start, output_dir),
        "problems": _problem_records(built, solution),
    }
    if report is not None:
        results["search"] = _jsonable(report.to_dict())
        _write_search_csv(output_dir / "search.csv", built, solution, report)
    interrupted = keyboard is not None or (interrupt is not None and interrupt.is_set())
    # coefficients.pt first: a results.json marked complete is the last thing a job writes
    if cfg.save_coefficients and plan.coefficients:
        _save_coefficients(output_dir / "coefficients.pt", built, solution)
    # figures, animation and motion files come after the solve's results are safely on disk
    pending = bool(plan.plot_formats or plan.animation_formats or plan.motion_formats) and not interrupted
    results["run"]["complete"] = not interrupted and not cfg.verify and not pending
    if plan.results:
        _write_json(output_dir / "results.json", results)
    # verification runs after the solve's results are safely on disk
    if cfg.verify and not interrupted:
        report, refused = _verify(solution)
        if refused is not None:  # too long or too large to verify (te.verify's limits): say so, keep the results
            log.error("verification refused: %s", refused)
            results["verification"] = {"refused": refused}
        else:
            log.info("verification\n%s", report.format_table())
            results["verification"] = _jsonable(report.to_dict(non_finite="keep"))
        results["run"]["complete"] = not (interrupt is not None and interrupt.is_set()) and not pending
        if plan.results:
            _write_json(output_dir / "results.json", results)
    if pending and not (interrupt is not None and interrupt.is_set()):
        written = write_outputs(plan, solution, output_dir)
        results["run"]["outputs"] = [str(p.relative_to(output_dir.resolve())) for p in written]
        results["run"]["complete"] = not (interrupt is not None and interrupt.is_set())
        if plan.results:
            _write_json(output_dir / "results.json", results)
    elif pending:
        log.warning("interrupted: figures, animation and motion files not written")
    log.info("results in %s%s", output_dir, "" if results["run"]["complete"] else " (incomplete)")
    if keyboard is not None:
        raise keyboard
    return results, solution


def write_outputs(plan: OutputPlan, solution: te.Solution, output_dir: str | os.PathLike) -> list[Path]:
    """Write the figure, animation and motion files a checked :class:`~torch_effort.config.OutputPlan`
    asks for (into ``plan.folder``): ``solution.<png|svg>`` (and ``effort_vs_duration.<png|svg>``
    when the batch is one problem at several durations), ``animation.<gif|mp4>`` and
    ``motion.<csv|glb|bvh>``.

    Args:
        plan: from :func:`~torch_effort.config.build_output` and :meth:`~torch_effort.config.OutputPlan.for_model`.
        solution: the run's solution.
        output_dir: the run directory (where the log says the files are).

    Returns:
        The paths written, in that order.
    """
    written: list[Path] = []
    folder = Path(plan.folder)
    if plan.plot_formats:
        from torch_effort.plot import is_duration_sweep, known_units, plot_solution, plot_sweep, save_figure

        fig = plot_solution(solution, elements=plan.plot_elements, n_times=plan.plot_n_times)
        for fmt in plan.plot_formats:
            written.append(save_figure(fig, folder / f"solution.{fmt}"))
        if is_duration_sweep(solution):  # one problem at several durations, in one batch
            fig = plot_sweep(solution, units=known_units(solution.transcription.model))
            for fmt in plan.plot_formats:
                written.append(save_figure(fig, folder / f"effort_vs_duration.{fmt}"))
        shown = plan.plot_elements or list(range(min(solution.batch_size, 4)))
        if len(shown) < solution.batch_size:
            log.info(
                "plot: elements %s of %d drawn (outputs.plot.elements for others)", list(shown), solution.batch_size
            )
    if plan.animation_formats:
        from torch_effort.animation import animate

        for fmt in plan.animation_formats:
            info = animate(solution, folder / f"animation.{fmt}", **plan.animation)
            log.info("animation: %s, %d frames at %.4g fps", info.path.name, info.n_frames, info.fps)
            written.append(info.path)
    if plan.motion_formats:
        from torch_effort.motion import write_motion

        for fmt in plan.motion_formats:
            path = folder / f"motion{MOTION_FORMATS[fmt]}"
            write_motion(solution, path, fmt, **plan.motion)
            written.append(path)
    if written:
        log.info("outputs: %s", ", ".join(str(p.relative_to(Path(output_dir).resolve())) for p in written))
    return written


class GatherSweep(Callback):
    """Hydra callback (``hydra.callbacks.gather_sweep`` in ``configs/config.yaml``): when a multirun
    over durations ends (one whose command line sets ``problem.t1`` or ``problem.t0``), draw the
    effort against duration over its jobs' ``results.json`` (:func:`torch_effort.plot.gather_sweep`)
    into the sweep folder, in ``outputs.plot.formats`` (``outputs.plot.sweep=false``: not drawn).
    Other multiruns can be gathered by hand: ``python -m torch_effort.plot gather <sweep dir>``."""

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        output = config.get("outputs")
        sweep_dir = Path(config.hydra.sweep.dir)
        # a duration sweep: the command line sets problem.t1 (or t0), e.g. -m problem.t1=55,60,65
        keys = {str(o).split("=", 1)[0].lstrip("+~") for o in config.hydra.overrides.task}
        if output is None or not sweep_dir.is_dir() or not keys & {"problem.t1", "problem.t0"}:
            return
        options = OmegaConf.to_container(output, resolve=True, enum_to_str=True)
        plan = build_output({**options, "folder": "."}, sweep_dir)  # the jobs' folders are theirs
        if not (plan.sweep_formats and plan.results and any(sweep_dir.glob("**/results.json"))):
            return
        from torch_effort.plot import gather_sweep

        written = gather_sweep(sweep_dir, plan.sweep_formats)
        log.info("effort against duration over the multirun: %s", ", ".join(str(p) for p in written))


SEARCH_CSV_COLUMNS = (
    "element",
    "t0",
    "t1",
    "duration",
    "status",
    "effort",
    "effort_converged",
    "distinct_minima",
    "starts",
    "converged_starts",
    "path_reached",
    "path_value",
)
"""Columns of ``search.csv`` (one row per problem of a run with a ``search`` strategy)."""


def _write_search_csv(path: Path, built: Run, solution: te.Solution, report) -> None:
    """``search.csv``: per problem its times, status, effort, minima and starts (:data:`SEARCH_CSV_COLUMNS`),
    then one ``start.<q>``, ``end.<q>`` column per coordinate and ``parameters.<p>`` per parameter."""
    import csv
    import io

    pb, names = solution.problems, built.model.coordinates
    extra = [f"start.{n}" for n in names] + [f"end.{n}" for n in names] + [f"parameters.{p}" for p in pb.parameters]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(list(SEARCH_CSV_COLUMNS) + extra)
    for i, p in enumerate(report.problems):
        path_info = p.path or {}
        writer.writerow(
            [
                i,
                repr(float(pb.t0[i])),
                repr(float(pb.t1[i])),
                repr(float(pb.duration[i])),
                p.status,
                repr(float(solution.effort[i])),
                repr(float(solution.effort_converged[i])),
                len(p.minima),
                p.starts,
                p.converged,
                "" if not path_info else str(bool(path_info.get("reached"))).lower(),
                "" if path_info.get("value") is None else repr(float(path_info["value"])),
            ]
            + [repr(float(v)) for v in pb.start_position[i].tolist() + pb.end_position[i].tolist()]
            + [repr(float(v[i])) for v in pb.parameters.values()]
        )
    tmp = path.with_suffix(".csv.tmp")
    tmp.write_text(buffer.getvalue())
    tmp.replace(path)


def _save_coefficients(path: Path, built: Run, solution: te.Solution) -> None:
    tmp = path.with_suffix(".pt.tmp")
    torch.save(
        {
            "coefficients": solution.coefficients.detach().cpu(),
            "multipliers": solution.multipliers.detach().cpu(),
            "status": solution.status.detach().cpu(),
            "effort": solution.effort.detach().cpu(),
            "coordinates": list(built.model.coordinates),
            "n_active_modes": built.transcription.n_active_modes,
            "n_passive_modes": built.transcription.n_passive_modes,
        },
        tmp,
    )
    tmp.replace(path)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def task(cfg: DictConfig) -> float | None:
    """One Hydra job: solve the composed config into Hydra's output directory.

    Stopped by SIGINT/SIGTERM, it saves what it has and raises ``SystemExit`` with the signal's
    code (Hydra lets it through, so a multirun ends after this job). A job with failed elements
    returns normally (a multirun goes on) and is counted for :func:`main`'s exit code.

    Returns:
        The mean converged-quadrature effort of the converged elements (``None`` if none converged),
        so a sweeper can minimise it.
    """
    output_dir = HydraConfig.get().runtime.output_dir
    with StopOnSignal(log) as stop:
        results, _ = _job(cfg, output_dir, stop.event)
    if stop.signum is not None:
        code = EXIT_SIGNAL[signal.Signals(stop.signum)]
        log.warning(
            "stopped by %s: results saved in %s, marked incomplete (resume=true in this directory redoes the job); "
            "exit code %d",
            signal.Signals(stop.signum).name,
            output_dir,
            code,
        )
        raise SystemExit(code)
    records = results["problems"]
    failures = _failure_text(records)
    if failures is not None:
        if cfg.throw:
            log.error("%s", failures)
        if cfg.allow_failures:
            log.warning("%d of %d elements did not converge (allow_failures=true: exit code 0)", *_count(records))
        else:
            _FAILED_JOBS.append(str(output_dir))
            log.warning(
                "%d of %d elements did not converge: exit code %d (allow_failures=true for 0)",
                *_count(records),
                EXIT_FAILURES,
            )
    efforts = [p["effort_converged"] for p in records if p["status"] == "CONVERGED"]
    efforts = [e for e in efforts if isinstance(e, float)]
    return sum(efforts) / len(efforts) if efforts else None


def _count(records) -> tuple[int, int]:
    return sum(p["status"] != "CONVERGED" for p in records), len(records)


def main() -> None:
    """``python -m torch_effort``: Hydra's command line (one job, or a multirun of jobs), then the
    exit code: :data:`EXIT_FAILURES` if a job had elements that did not converge (and not
    ``allow_failures=true``), else 0. Errors and signals exit on their own codes (module docstring)."""
    _FAILED_JOBS.clear()
    task()
    if _FAILED_JOBS:
        sys.exit(EXIT_FAILURES)
