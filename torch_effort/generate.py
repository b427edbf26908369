"""The Hydra entry point of solution datasets: ``python -m torch_effort.generate +dataset=<name> ...``.

Composes ``configs/generate.yaml`` (the ``model``, ``transcription`` and ``solver`` groups of the main
entry point, a ``dataset`` file for the distribution), builds it (:func:`torch_effort.config.build_generation`)
and calls :func:`torch_effort.datasets.generate` (``engine=local``) or
:func:`torch_effort.datasets.generate_ray` (``engine=ray``) into ``output``, for the shards
``shards`` / ``part`` / ``parts`` select, with a progress bar (``progress=auto``: on a terminal; log
lines otherwise) and a closing summary table. All the logic is in the library; see
``docs/datasets.md`` and, for many processes or machines, ``docs/cluster.md``.

A relative ``output`` is relative to the directory the command was started in (also for jobs that
Hydra's launchers run elsewhere), so every job of a multirun writes the same folder.

Exit codes: 0 every shard of the job written (failed problems are kept in the dataset with their
status, not an error); 1 an error (a config that does not compose or build, bad input, an unwritable
folder, a folder of another config: Hydra reports it); 2 a malformed command line; 130 / 143 stopped
by SIGINT / SIGTERM: the shard in flight is dropped, the shards before it are kept and a re-run resumes.

Examples::

    python -m torch_effort.generate +dataset=toy2 output=datasets/toy2
    python -m torch_effort.generate +dataset=monkey_handstand n_shards=16 seed=1
    python -m torch_effort.generate -m +dataset=toy2 n_shards=8 parts=4 part=range(4) hydra/launcher=joblib
"""

from __future__ import annotations

import logging
import os
import signal

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torch_effort._linalg import intra_op_threads
from torch_effort.config import build_generation, register_configs
from torch_effort.datasets import generate, generate_ray, shard_range, summary_table
from torch_effort.entry import CONFIG_PATH, EXIT_SIGNAL, StopOnSignal
from torch_effort.progress import GenerationProgress, resolve_mode
from torch_effort.result import Status

__all__ = ["ENGINES", "task", "main"]

log = logging.getLogger(__name__)

ENGINES = ("local", "ray")
"""``engine=``: ``local`` solves in this process, ``ray`` in one Ray task per shard."""

register_configs()


def _output(cfg: DictConfig) -> str:
    """``cfg.output``, a relative path taken from the directory the command was started in."""
    output = os.path.expanduser(str(cfg.output))
    if os.path.isabs(output):
        return output
    try:
        cwd = HydraConfig.get().runtime.cwd
    except ValueError:  # not inside a Hydra app (a composed config): this process's directory
        cwd = os.getcwd()
    return os.path.join(cwd, output)


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="generate")
def task(cfg: DictConfig) -> None:
    """Generate (or resume) the shards of the dataset ``cfg`` describes into ``cfg.output``."""
    if cfg.engine not in ENGINES:
        raise ValueError(f"engine: expected one of {list(ENGINES)}, got {cfg.engine!r}")
    mode = resolve_mode(cfg.progress)
    shards = shard_range(cfg.shards, cfg.n_shards, cfg.part, cfg.parts)
    built = build_generation(cfg)
    tr = built.transcription
    output = _output(cfg)
    log.info(
        "dataset %s: shards [%d, %d) of %d, %d %s problems each, N_a=%d, N_p=%d, seed %d, %s engine, into %s",
        cfg.name,
        shards.start,
        shards.stop,
        cfg.n_shards,
        cfg.shard_size,
        type(built.model).__name__,
        tr.n_active_modes,
        tr.n_passive_modes,
        cfg.seed,
        cfg.engine,
        output,
    )
    args = (output, tr, built.distribution, cfg.shard_size, cfg.n_shards, cfg.seed, built.solver)
    report = GenerationProgress(mode, logger=log)
    threads = built.solver.threads if tr.device.type == "cpu" else None
    with intra_op_threads(threads), StopOnSignal(log) as stop:
        if not len(shards):
            log.warning("part %d of %d: no shards to do (more parts than shards)", cfg.part, cfg.parts)
        common = dict(**built.start(), shards=shards, interrupt=stop.event)
        if cfg.engine == "ray":
            manifest = generate_ray(*args, **common, progress=report, address=cfg.ray_address)
        else:
            manifest = generate(*args, **common, progress=report)
    totals = manifest["totals"]
    log.info(
        "%s: %d shards, %d problems, converged %d/%d (%s), %.1f s of generation in all",
        output,
        len(manifest["shards"]),
        manifest["rows"],
        totals.get(Status.CONVERGED.name, 0),
        manifest["rows"],
        ", ".join(f"{k} {v}" for k, v in totals.items()) or "none",
        manifest["wall_time_s"],
    )
    log.info("summary\n%s", summary_table(manifest, report))
    if stop.signum is not None:
        code = EXIT_SIGNAL[signal.Signals(stop.signum)]
        log.warning(
            "stopped by %s: %d of %d shards written in %s (the same command resumes); exit code %d",
            signal.Signals(stop.signum).name,
            len(manifest["shards"]),
            cfg.n_shards,
            output,
            code,
        )
        raise SystemExit(code)


def main() -> None:
    """``python -m torch_effort.generate``: Hydra's command line, one job (or a multirun of jobs)."""
    task()


if __name__ == "__main__":
    main()
