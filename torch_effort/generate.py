"""The Hydra entry point of solution datasets: ``python -m torch_effort.generate +dataset=<name> ...``.

Composes ``configs/generate.yaml`` (the ``model``, ``transcription`` and ``solver`` groups of the main
entry point, a ``dataset`` file for the distribution), builds it (:func:`torch_effort.config.build_generation`)
and calls :func:`torch_effort.datasets.generate` into ``output``. All the logic is in the library; see
``docs/datasets.md``.

Exit codes: 0 every shard written (failed problems are kept in the dataset with their status, not an
error); 1 an error (a config that does not compose or build, bad input, an unwritable folder, a folder
of another config: Hydra reports it); 2 a malformed command line; 130 / 143 stopped by SIGINT /
SIGTERM: the shard in flight is dropped, the shards before it are kept and a re-run resumes.

Examples::

    python -m torch_effort.generate +dataset=toy2 output=datasets/toy2
    python -m torch_effort.generate +dataset=monkey_handstand n_shards=16 seed=1
"""

from __future__ import annotations

import logging
import signal

import hydra
from omegaconf import DictConfig

from torch_effort._linalg import intra_op_threads
from torch_effort.cli import CONFIG_PATH, EXIT_SIGNAL, _StopOnSignal
from torch_effort.config import build_generation, register_configs
from torch_effort.datasets import generate
from torch_effort.result import Status

__all__ = ["task", "main"]

log = logging.getLogger(__name__)

register_configs()


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="generate")
def task(cfg: DictConfig) -> None:
    """Generate (or resume) the dataset ``cfg`` describes into ``cfg.output``."""
    built = build_generation(cfg)
    tr = built.transcription
    log.info(
        "dataset %s: %d shards of %d %s problems, N_a=%d, N_p=%d, seed %d, into %s",
        cfg.name,
        cfg.n_shards,
        cfg.shard_size,
        type(built.model).__name__,
        tr.n_active_modes,
        tr.n_passive_modes,
        cfg.seed,
        cfg.output,
    )
    threads = built.solver.threads if tr.device.type == "cpu" else None
    with intra_op_threads(threads), _StopOnSignal() as stop:
        manifest = generate(
            cfg.output,
            tr,
            built.distribution,
            cfg.shard_size,
            cfg.n_shards,
            cfg.seed,
            built.solver,
            start_strategy=cfg.start_strategy,
            start_options=dict(cfg.start_options) if cfg.get("start_options") else None,
            interrupt=stop.event,
        )
    totals = manifest["totals"]
    log.info(
        "%s: %d shards, %d problems, converged %d/%d (%s), %.1f s of generation in all",
        cfg.output,
        len(manifest["shards"]),
        manifest["rows"],
        totals.get(Status.CONVERGED.name, 0),
        manifest["rows"],
        ", ".join(f"{k} {v}" for k, v in totals.items()) or "none",
        manifest["wall_time_s"],
    )
    if stop.signum is not None:
        code = EXIT_SIGNAL[signal.Signals(stop.signum)]
        log.warning(
            "stopped by %s: %d of %d shards written in %s (the same command resumes); exit code %d",
            signal.Signals(stop.signum).name,
            len(manifest["shards"]),
            cfg.n_shards,
            cfg.output,
            code,
        )
        raise SystemExit(code)


def main() -> None:
    """``python -m torch_effort.generate``: Hydra's command line, one job (or a multirun of jobs)."""
    task()


if __name__ == "__main__":
    main()
