"""A solution dataset folder (``python -m torch_effort.generate``) as surrogate inputs and targets.

:func:`load_dataset` reads the folder with :class:`torch_effort.datasets.SolutionDataset` and returns
a :class:`SurrogateData`: the ``(N, F)`` inputs in the surrogate layout
(:func:`surrogate.network.input_names_for`)::

    start.<q>..., end.<q>..., start_velocity.<q>..., end_velocity.<q>..., duration, parameters.<p>...

(coordinates in Q order, passive first; ``parameters.<p>`` for the parameters the dataset's
distribution varies), the ``(N, n)`` coefficients and ``(N, m)`` multipliers, and the transcription
the dataset was solved with, rebuilt from the manifest's record (and checked against it), so that the
training can measure a prediction's effort and constraint violation.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import torch

import torch_effort as te
from surrogate.network import input_names_for, mirror_signs
from torch_effort.datasets import SolutionDataset
from torch_effort.transcription import compare_records

__all__ = [
    "SurrogateData",
    "load_dataset",
    "model_from_record",
    "transcription_from_record",
    "continuation_anchor",
    "generate_anchored",
]


def model_from_record(record: Mapping[str, Any]) -> te.LagrangianModel:
    """A built-in model from a manifest's ``config.model`` block: :func:`torch_effort.models.from_record`
    (the older name)."""
    return te.models.from_record(record)


def transcription_from_record(model: te.LagrangianModel, record: Mapping[str, Any]) -> te.Transcription:
    """The transcription a manifest's ``config.transcription`` record describes:
    :meth:`torch_effort.Transcription.from_record` (the older name)."""
    return te.Transcription.from_record(model, record)


_PER_ROW = ("inputs", "coefficients", "multipliers", "effort", "iterations", "sample", "table_inputs")


@dataclass
class SurrogateData:
    """Inputs and targets of a surrogate, from one dataset folder (all tensors float64, ``N`` rows).

    Attributes:
        inputs: ``(N, F)`` raw inputs in the layout :attr:`input_names`.
        coefficients: ``(N, n)`` exact solutions' coefficients (the targets).
        multipliers: ``(N, m)`` their multipliers (optional targets).
        effort: ``(N,)`` their efforts.
        iterations: ``(N,)`` iterations of the dataset's solve (its start strategy).
        sample: ``(N,)`` sample indices in the dataset.
        input_names: ``F`` names (:func:`surrogate.network.input_names_for`).
        varying_parameters: the model parameters the distribution varies (inputs ``parameters.<p>``).
        transcription: the transcription the dataset was solved with.
        manifest: the folder's manifest.
        table_inputs: ``(N, G)`` the dataset's own input columns (``t0`` and ``t1`` included), named by
            ``manifest["columns"]``: :meth:`problems` rebuilds the exact problems from them.
    """

    inputs: torch.Tensor
    coefficients: torch.Tensor
    multipliers: torch.Tensor
    effort: torch.Tensor
    iterations: torch.Tensor
    sample: torch.Tensor
    input_names: list[str]
    varying_parameters: list[str]
    transcription: te.Transcription
    manifest: dict[str, Any]
    table_inputs: torch.Tensor

    def __len__(self) -> int:
        return int(self.inputs.shape[0])

    def rows(self, index: torch.Tensor) -> SurrogateData:
        """The rows ``index`` (a 1-D index or boolean mask), every per-row field taken alike."""
        return replace(self, **{name: getattr(self, name)[index] for name in _PER_ROW})

    def dense_residual(self, points_per_interval: int = 20) -> torch.Tensor:
        """``(N,)`` each label's ``max |A_p|`` between the collocation nodes
        (:func:`torch_effort.verification.dense_residual_of` on :meth:`problems`): how far the labelled
        motion is from obeying Newton where the solver did not impose it. A converged label can be a
        point of the transcription that obeys Newton only at the nodes (docs/families.md: 25 of 847
        ``monkey_posture`` labels have 10 to 6e4, the other 822 at most 0.2)."""
        return te.verification.dense_residual_of(
            self.transcription, self.problems(), self.coefficients, points_per_interval
        )

    def label_mask(
        self, max_effort: float | None = None, max_dense_residual: float | None = None
    ) -> tuple[torch.Tensor, dict[str, int]]:
        """The rows whose labels pass both bounds (``None``: no bound), and how many each bound left out.

        Returns:
            ``(keep, counts)``: a ``(N,)`` bool mask and ``{"above_max_effort": .., "above_max_dense_residual":
            .., "left_out": ..}`` (a row above both counts in both, once in ``left_out``).
        """
        keep = torch.ones(len(self), dtype=torch.bool)
        counts = {"above_max_effort": 0, "above_max_dense_residual": 0}
        if max_effort is not None:
            above = ~(self.effort <= max_effort)
            counts["above_max_effort"] = int(above.sum())
            keep &= ~above
        if max_dense_residual is not None:
            above = ~(self.dense_residual().to(torch.float64).cpu() <= max_dense_residual)
            counts["above_max_dense_residual"] = int(above.sum())
            keep &= ~above
        counts["left_out"] = len(self) - int(keep.sum())
        return keep, counts

    def problems(self, index: torch.Tensor | None = None) -> te.ProblemBatch:
        """The problems of rows ``index`` (all rows by default), exactly as the dataset stored them.

        Args:
            index: 1-D index tensor or ``None``.

        Returns:
            A :class:`~torch_effort.ProblemBatch` for :attr:`transcription`'s model.
        """
        x = self.table_inputs if index is None else self.table_inputs[index]
        tr = self.transcription
        return te.ProblemBatch.from_columns(tr.model, self.manifest["columns"], x, dtype=tr.dtype)

    def mirrored(self, *, check: bool = True) -> SurrogateData:
        """The mirror images of the rows: every boundary value (posture and velocity, every coordinate)
        and every coefficient and multiplier negated; durations, parameters and efforts as they are.

        A model whose Lagrangian and power are even in the coordinates (the lazy monkey: gravity and the
        kinetic energy depend on ``cos`` of the angles, the power on torque times rate) maps each exact
        solution to the exact solution of the mirrored problem: the constraints are odd in the
        coefficients, the effort even. With a symmetric joint limit (``[-a, a]``, the transcription's
        ``cos^2`` map) the mapped variable's mirror is ``pi/2 - x``, which the boundary interpolation
        carries, so the coefficients still just change sign (measured on `monkey_posture`: the
        mirrored labels' ``max|C|`` and efforts equal the originals' to rounding).

        Args:
            check: evaluate the mirrored labels and refuse a model that is not so symmetric.

        Raises:
            ValueError: with ``check``, a mirrored label whose constraint violation exceeds 10 times the
                label's plus ``1e-8``, or whose effort differs by more than ``1e-8`` relative (naming the
                row and both figures).
        """
        out = replace(
            self,
            inputs=self.inputs * mirror_signs(self.input_names, self.inputs.dtype),
            table_inputs=self.table_inputs * mirror_signs(self.manifest["columns"], self.table_inputs.dtype),
            coefficients=-self.coefficients,
            multipliers=-self.multipliers,
        )
        if check and len(self):
            tr = self.transcription
            pairs = []
            for data in (self, out):
                prepared = tr.prepare(data.problems())
                x = data.coefficients.to(tr.dtype)
                violation = tr.constraints(prepared, x).abs().amax(dim=1) if tr.n_constraints else None
                pairs.append((violation, tr.effort(prepared, x)))
            (v0, f0), (v1, f1) = pairs
            checks = [(~((f1 - f0).abs() <= 1e-8 * f0.abs()), "effort", f1, f0, "")]
            if v0 is not None:
                checks.insert(0, (~(v1 <= 10 * v0 + 1e-8), "max|C| =", v1, v0, ".3e"))
            for bad, what, mirrored, label, fmt in checks:
                if bool(bad.any()):
                    i = int(bad.nonzero()[0])
                    raise ValueError(
                        f"mirror: {type(tr.model).__name__} is not symmetric under negating its coordinates: the "
                        f"mirrored label of row {i} (sample {int(self.sample[i])}) has {what} "
                        f"{float(mirrored[i]):{fmt}}, the label {float(label[i]):{fmt}}"
                    )
        return out

    def joined(self, other: SurrogateData) -> SurrogateData:
        """These rows, then ``other``'s (the same dataset's fields, e.g. :meth:`mirrored` rows)."""
        return replace(self, **{name: torch.cat([getattr(self, name), getattr(other, name)]) for name in _PER_ROW})

    def split(self, validation_fraction: float, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
        """A seeded random split into training and validation rows.

        Args:
            validation_fraction: share of rows for validation, in ``(0, 1)``.
            seed: of the permutation.

        Returns:
            ``(train_index, validation_index)``, 1-D int64 tensors (at least one row each).

        Raises:
            ValueError: a fraction outside ``(0, 1)`` or fewer than 2 rows.
        """
        if not 0 < validation_fraction < 1:
            raise ValueError(f"validation_fraction: expected a number in (0, 1), got {validation_fraction!r}")
        N = len(self)
        if N < 2:
            raise ValueError(f"dataset: expected at least 2 rows to split, got {N}")
        g = torch.Generator().manual_seed(seed)
        perm = torch.randperm(N, generator=g)
        n_val = min(N - 1, max(1, round(validation_fraction * N)))
        return perm[n_val:], perm[:n_val]


def load_dataset(
    folder: str | os.PathLike, *, transcription: te.Transcription | None = None, converged_only: bool = True
) -> SurrogateData:
    """A dataset folder as surrogate inputs and targets.

    Args:
        folder: a folder written by :func:`torch_effort.datasets.generate`.
        transcription: the dataset's transcription; default rebuilt from the manifest
            (:func:`transcription_from_record`). One given is checked against the manifest.
        converged_only: keep only the rows whose solve converged (the targets).

    Returns:
        :class:`SurrogateData`.

    Raises:
        ValueError: a folder that is not a dataset, a transcription that is not the dataset's (naming the
            first differing field), or no rows left.
    """
    ds = SolutionDataset(folder, converged_only=converged_only)
    config = ds.manifest["config"]
    if transcription is None:
        transcription = te.Transcription.from_record(te.models.from_record(config["model"]), config["transcription"])
    else:
        diff = compare_records(config["transcription"], transcription.record(), saved_name="the dataset")
        if diff:
            raise ValueError(f"transcription: not the dataset's transcription, it differs at {diff[0]}")
        model, want = transcription.model, config["model"]
        if type(model).__name__ != want["class"] or list(model.coordinates) != want["coordinates"]:
            raise ValueError(
                f"transcription.model: expected the dataset's {config['model']['class']} "
                f"{config['model']['coordinates']}, got {type(model).__name__} {list(model.coordinates)}"
            )
    if len(ds) == 0:
        raise ValueError(f"{folder}: no {'converged ' if converged_only else ''}rows to train on")
    model = transcription.model
    columns = list(ds.input_names)
    varying = [p for p in model.parameters if f"parameters.{p}" in columns]
    names = input_names_for(model.coordinates, varying)
    where = {name: j for j, name in enumerate(columns)}
    inputs = ds.inputs[:, [where[name] for name in names]]
    return SurrogateData(
        inputs=inputs,
        coefficients=ds.coefficients,
        multipliers=ds.multipliers,
        effort=ds.effort,
        iterations=ds.iterations,
        sample=ds.sample,
        input_names=names,
        varying_parameters=varying,
        transcription=transcription,
        manifest=ds.manifest,
        table_inputs=ds.inputs,
    )


# ---- one branch: a dataset whose every problem starts from one anchor solution -------------------
def continuation_anchor(
    transcription: te.Transcription, problem: te.ProblemBatch, durations: Sequence[float], solver=None
) -> te.Solution:
    """A duration continuation of one problem: solve it at ``durations[0]`` from zero, then at each
    next duration from the previous solution's coefficients (the coefficients live on ``s = (t -
    t0) / T`` in ``[0, 1]``, so they carry over between durations).

    Args:
        transcription: the transcription.
        problem: one problem (batch size 1); its ``t1`` is replaced by ``t0 + duration`` at each step.
        durations: the durations to step through; the last is the anchor's.
        solver: default :meth:`~torch_effort.Solver.for_dtype`.

    Returns:
        The solution at the last duration.

    Raises:
        ValueError: ``problem`` not of batch size 1, no durations, or a step that does not converge.
    """
    if problem.batch_size != 1:
        raise ValueError(f"problem: expected batch size 1, got {problem.batch_size}")
    if not durations:
        raise ValueError("durations: expected at least one duration, got none")
    x, solution = None, None
    for T in durations:
        step = replace(problem, t1=problem.t0 + float(T))
        solution = te.solve(transcription, step, initial=x, solver=solver, throw=False)
        if not bool(solution.converged.all()):
            raise ValueError(
                f"durations: the continuation step at T={T} did not converge ({solution.statuses()[0].name})"
            )
        x = solution.coefficients
    return solution


def generate_anchored(
    folder: str | os.PathLike,
    transcription: te.Transcription,
    distribution: te.ProblemDistribution,
    shard_size: int,
    n_shards: int,
    seed: int,
    anchor: torch.Tensor,
    solver=None,
    *,
    anchor_description: str = "",
) -> dict[str, Any]:
    """A solution dataset whose every problem starts from the coefficients ``anchor`` (and
    least-squares multipliers), so that the solves stay on the branch of minima the anchor lies on
    instead of landing where a zero start falls: ``te.datasets.generate(..., warm_start=
    te.warm_start.AnchorWarmStart(anchor, anchor_description))``.

    Shard ``i`` is ``distribution.shard(i, shard_size, seed)`` as in ``generate``; the manifest's
    ``config.start_strategy`` is ``"anchor"`` and ``config.anchor`` records the anchor (its
    ``description`` and ``coefficients``). Resumable as every dataset (a re-run with the same anchor
    skips the shards written).

    Returns:
        The manifest.

    Raises:
        ValueError: an anchor of the wrong shape, bad sizes (as ``generate``).
    """
    anchor = torch.as_tensor(anchor, dtype=transcription.dtype).reshape(-1)
    if anchor.numel() != transcription.n_variables:
        raise ValueError(f"anchor: expected {transcription.n_variables} coefficients, got {anchor.numel()}")
    warm = te.warm_start.AnchorWarmStart(anchor, anchor_description)
    return te.datasets.generate(
        folder, transcription, distribution, shard_size, n_shards, seed, solver, warm_start=warm
    )


def distribution_centre(distribution: te.ProblemDistribution, dtype: torch.dtype = torch.float64) -> te.ProblemBatch:
    """The one problem at the centre of ``distribution``: every range's midpoint (a normal's mean)."""

    def centre(spec) -> float:
        lo, hi = spec.bounds
        if math.isfinite(lo) and math.isfinite(hi):
            return 0.5 * (lo + hi)
        return float(spec.mean)

    model = distribution.model
    groups = {g: {q: centre(s) for q, s in getattr(distribution, g).items()} for g in _GROUPS}
    t0 = centre(distribution.t0)
    t1 = centre(distribution.t1) if distribution.t1 is not None else t0 + centre(distribution.duration)
    params = {p: centre(s) for p, s in distribution.parameters.items()}
    return te.ProblemBatch.from_named(
        model,
        groups["start"],
        groups["end"],
        groups["start_velocity"],
        groups["end_velocity"],
        t0=t0,
        t1=t1,
        parameters=params,
        dtype=dtype,
    )


_GROUPS = ("start", "end", "start_velocity", "end_velocity")


def main() -> None:
    """``python -m surrogate.data +dataset=<name> output=<folder> [n_shards=...] [shard_size=...]
    [seed=...] anchor_durations=[20,30,40,50]``: the config tree of ``python -m torch_effort.generate``;
    the anchor is the distribution's centre problem solved by a duration continuation through
    ``anchor_durations`` and then its own duration (:func:`continuation_anchor`); every problem of
    the dataset starts from it (:func:`generate_anchored`)."""
    import logging
    import sys

    import hydra
    from omegaconf import DictConfig

    from torch_effort.config import build_generation, register_configs
    from torch_effort.entry import CONFIG_PATH

    log = logging.getLogger("surrogate.data")
    durations: list[float] = []
    for arg in list(sys.argv[1:]):
        if arg.startswith("anchor_durations="):
            text = arg.split("=", 1)[1].strip("[]")
            durations = [float(v) for v in text.split(",") if v.strip()]
            sys.argv.remove(arg)
    register_configs()

    @hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="generate")
    def task(cfg: DictConfig) -> None:
        built = build_generation(cfg)
        tr = built.transcription
        problem = distribution_centre(built.distribution, tr.dtype)
        steps = [*durations, float(problem.duration[0])]
        anchor = continuation_anchor(tr, problem, steps, built.solver)
        description = (
            f"the centre of the distribution, duration continuation {steps} from zero; effort "
            f"{float(anchor.effort[0]):.9g}"
        )
        log.info("anchor: %s", description)
        manifest = generate_anchored(
            cfg.output,
            tr,
            built.distribution,
            cfg.shard_size,
            cfg.n_shards,
            cfg.seed,
            anchor.coefficients[0],
            built.solver,
            anchor_description=description,
        )
        log.info("%s: %d rows, %s, %.1f s", cfg.output, manifest["rows"], manifest["totals"], manifest["wall_time_s"])

    task()


if __name__ == "__main__":
    main()
