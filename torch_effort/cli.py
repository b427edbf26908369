"""The Hydra entry point: ``python -m torch_effort [group=choice ...] [key=value ...]``.

Composes ``configs/config.yaml`` with the ``model``, ``problem``, ``transcription`` and ``solver``
groups (typed by the schemas in :mod:`torch_effort.config`), solves the batch, logs a summary table
and writes ``results.json`` and ``coefficients.pt`` into Hydra's output directory. See ``docs/cli.md``.

Examples::

    python -m torch_effort                                   # toy 2, the paper's boundary conditions
    python -m torch_effort +experiment=handstand             # the lazy monkey's hand-stand
    python -m torch_effort +experiment=toy2_batch            # 64 random toy-2 problems
    python -m torch_effort -m +experiment=handstand,toy2_batch
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import torch_effort as te
from torch_effort._linalg import intra_op_threads
from torch_effort.config import Run, build_run, choice_name, register_configs

__all__ = ["CONFIG_PATH", "main", "run", "summary_table"]

log = logging.getLogger(__name__)

# The repository's configs/, found from this file so the entry point works from any directory.
CONFIG_PATH = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "configs"))

register_configs()


def _finite(x: float) -> float | None:
    # results.json is strict JSON (no NaN/Infinity): a non-finite number is written as null
    x = float(x)
    return x if x == x and abs(x) != float("inf") else None


def _jsonable(obj: Any) -> Any:
    """Tensors, numpy values, enums and dataclasses to JSON values (non-finite floats to null)."""
    if isinstance(obj, torch.Tensor):
        return _jsonable(obj.detach().cpu().tolist())
    if hasattr(obj, "tolist") and not isinstance(obj, (list, tuple, dict, str)):
        return _jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return _finite(obj)
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(dataclasses.asdict(obj))
    if hasattr(obj, "name") and hasattr(obj, "value"):  # enum
        return obj.name
    return repr(obj)


def _describe(obj: Any) -> dict[str, Any]:
    """``{"kind": class name, **fields}`` of a frozen options dataclass (quadrature, effort rate)."""
    out: dict[str, Any] = {"kind": type(obj).__name__}
    if dataclasses.is_dataclass(obj):
        out.update(_jsonable(dataclasses.asdict(obj)))
    return out


def summary_table(solution: te.Solution, limit: int | None = None) -> str:
    """One row per problem: status, effort, converged effort, violation, iterations and time.

    ``time`` is the batch's wall time divided by ``B``: a batched solve has no per-element clock.
    """
    rows = solution.summary_rows()
    head = (
        f"{'#':>5} {'status':<15} {'effort':>15} {'effort(conv)':>15} {'violation':>10} "
        f"{'stationar.':>10} {'iter':>5} {'time(s)':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in rows if limit is None else rows[:limit]:
        lines.append(
            f"{r['element']:>5} {r['status']:<15} {r['effort']:>15.9f} {r['effort_converged']:>15.9f} "
            f"{r['violation']:>10.2e} {r['stationarity']:>10.2e} {r['iterations']:>5} {r['time_share_s']:>8.3f}"
        )
    if limit is not None and len(rows) > limit:
        lines.append(f"... {len(rows) - limit} more rows in results.json")
    n_ok = int(solution.converged.sum())
    lines.append(f"converged {n_ok}/{solution.batch_size}; wall time {solution.wall_time:.2f} s for the batch")
    return "\n".join(lines)


def _problem_records(run: Run, solution: te.Solution) -> list[dict[str, Any]]:
    pb, names = solution.problems, run.model.coordinates

    def named(t: torch.Tensor, i: int) -> dict[str, float | None]:
        return {n: _finite(v) for n, v in zip(names, t[i].tolist())}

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
                "t0": _finite(pb.t0[i]),
                "t1": _finite(pb.t1[i]),
                "duration": _finite(pb.duration[i]),
                "parameters": {k: _finite(v[i]) for k, v in pb.parameters.items()},
                "status": status.name,
                "status_message": status.message,
                "effort": _finite(r["effort"]),
                "effort_converged": _finite(r["effort_converged"]),
                "violation": _finite(r["violation"]),
                "stationarity": _finite(r["stationarity"]),
                "iterations": r["iterations"],
                "min_reduced_eig": _finite(r["min_reduced_eig"]),
                "time_share_s": r["time_share_s"],
                "coefficients": _jsonable(solution.coefficients[i]),
            }
        )
    return records


def _metadata(cfg: DictConfig, run: Run, solution: te.Solution, wall: float, output_dir: Path) -> dict[str, Any]:
    tr = run.transcription
    return {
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
        "config": _jsonable(OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)),
    }


def _verify(solution: te.Solution):
    try:
        from torch_effort.verification import verify
    except ImportError as e:
        raise RuntimeError(
            f"verify=true needs torch_effort.verification.verify, which could not be imported ({e}); "
            "run with verify=false"
        ) from e
    return verify(solution)


def _write_json(path: Path, results: dict[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


def run(cfg: DictConfig, output_dir: str | os.PathLike) -> dict[str, Any]:
    """Build, solve, report and save one composed config.

    Args:
        cfg: a config composed from ``configs/config.yaml``.
        output_dir: where ``results.json`` and ``coefficients.pt`` go (created if absent).

    Returns:
        The contents written to ``results.json``.

    Raises:
        hydra.errors.InstantiationException: a group that does not build (wrapping a ``ValueError``).
        RuntimeError: ``verify=true`` and :mod:`torch_effort.verification` cannot be imported.
        torch_effort.SolveError: ``throw=true`` and some element did not converge (after saving).
    """
    start = time.perf_counter()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    built = build_run(cfg)
    # the solver's thread count (solver.threads) holds for the whole job, verification included
    with intra_op_threads(built.solver.threads if built.device.type == "cpu" else None):
        return _run(cfg, built, output_dir, start)


def _run(cfg: DictConfig, built: Run, output_dir: Path, start: float) -> dict[str, Any]:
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
    solution = te.solve(tr, pb, solver=built.solver, throw=False)
    log.info("summary\n%s", summary_table(solution, cfg.print_limit))

    results = {
        "run": _metadata(cfg, built, solution, time.perf_counter() - start, output_dir),
        "problems": _problem_records(built, solution),
    }
    _write_json(output_dir / "results.json", results)
    if cfg.save_coefficients:
        torch.save(
            {
                "coefficients": solution.coefficients.detach().cpu(),
                "multipliers": solution.multipliers.detach().cpu(),
                "status": solution.status.detach().cpu(),
                "effort": solution.effort.detach().cpu(),
                "coordinates": list(built.model.coordinates),
                "n_active_modes": tr.n_active_modes,
                "n_passive_modes": tr.n_passive_modes,
            },
            output_dir / "coefficients.pt",
        )
    # verification runs after the solve's results are safely on disk
    if cfg.verify:
        report = _verify(solution)
        log.info("verification\n%s", report.format_table())
        results["verification"] = _jsonable(report.to_dict())
        _write_json(output_dir / "results.json", results)
    log.info("results in %s", output_dir)
    if cfg.throw:
        solution.error_if_failed()
    return results


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="config")
def main(cfg: DictConfig) -> float | None:
    """Hydra main: solve the composed config into Hydra's output directory.

    Returns:
        The mean converged-quadrature effort of the converged elements (``None`` if none converged),
        so a sweeper can minimise it.
    """
    results = run(cfg, HydraConfig.get().runtime.output_dir)
    efforts = [p["effort_converged"] for p in results["problems"] if p["status"] == "CONVERGED"]
    efforts = [e for e in efforts if e is not None]
    return sum(efforts) / len(efforts) if efforts else None
