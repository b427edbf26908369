"""Training a :class:`~surrogate.network.SurrogateNetwork` on a solution dataset, and its figures.

:func:`train` fits the network to the exact coefficients of a dataset folder (:mod:`surrogate.data`):
a seeded validation split, Adam on minibatches of the mean squared error in the normalised output
space, the learning rate halved when the validation loss stops falling, early stopping on it (the best
state is kept), a tqdm progress bar (silent when stderr is not a terminal). Two optional loss terms
use the transcription itself (both differentiable): ``residual_weight`` times the mean square of the
constraints ``C(x)`` at the prediction (``max |C|`` is the violation ``max |A_p|`` at the nodes), and
``effort_weight`` times the mean squared relative effort gap ``(F(x) - F*) / F*``.

:func:`evaluate` gives the figures of a run on held-out rows (:class:`Figures`): the coefficient
error, and for the raw prediction its effort gap to the exact solution and its constraint violation.

The command line (Hydra, ``configs/surrogate_train.yaml`` and the ``configs/surrogate/`` group)::

    python -m surrogate.train surrogate=toy2 data=datasets/toy2 output=surrogate/artifacts/toy2
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import torch

from surrogate.data import SurrogateData
from surrogate.network import SurrogateNetwork, make_spec

__all__ = ["TrainOptions", "Figures", "train", "evaluate", "options_from_mapping"]

log = logging.getLogger(__name__)


@dataclass
class TrainOptions:
    """What :func:`train` does.

    Attributes:
        hidden: hidden layer widths.
        activation: ``"tanh"`` or ``"sigmoid"``.
        predicts_multipliers: also train a multiplier head.
        epochs: at most this many passes over the training rows.
        batch_size: minibatch rows.
        learning_rate: Adam's initial rate.
        weight_decay: Adam's weight decay.
        patience: stop after this many epochs without a lower validation loss.
        lr_patience: halve the learning rate after this many epochs without one.
        min_learning_rate: stop once the rate falls below this.
        validation_fraction: share of rows held out for validation.
        seed: of the split, the initial weights and the minibatch order.
        residual_weight: weight of the mean squared constraint residual at the prediction.
        effort_weight: weight of the mean squared relative effort gap at the prediction.
        multiplier_weight: weight of the multipliers' normalised squared error (``predicts_multipliers``).
        hypotheses: ``K`` coefficient vectors per problem; ``K > 1`` trains them winner-takes-all
            (:mod:`surrogate.hypotheses`) and adds a value head.
        predicts_effort: a value head (a predicted effort per hypothesis); always on for ``K > 1``.
        value_weight: weight of the value head's loss (normalised ``log F``).
        relaxation: the relaxed winner-takes-all share: every hypothesis gets this share of the
            coefficient loss, the winner the rest (0: pure winner-takes-all; 1: no competition).
        diversity_weight: weight of the term that keeps hypotheses apart (a hinge on their mean
            squared distance in the normalised output space below ``diversity_margin``).
        diversity_margin: that distance.
        value_margin: a losing hypothesis is trained to predict at least the label's ``log F`` plus
            this (in normalised units), so the lowest predicted effort picks the winner.
        max_effort: leave out rows whose label effort exceeds this, before the split (``None``: keep
            all). A converged label can be a point of the transcription that is no motion a body
            makes: 20 of the first 627 `monkey_posture` rows have efforts of 1e3 to 5e10 against a
            median of 2.1, and their squared errors drown the rest (docs/families.md). The count left
            out is recorded in ``spec["training"]["dataset"]``. A blunt bound: ``max_dense_residual``
            says what is wrong with such a label.
        max_dense_residual: leave out rows whose label's ``max |A_p|`` between the nodes
            (:meth:`SurrogateData.dense_residual`) exceeds this, before the split (``None``: keep all):
            labels that obey Newton only at the collocation nodes. On ``monkey_posture`` the 847
            converged labels fall into two groups, at most 0.2 and 10 to 6e4 (the 25 outliers, all 23
            above effort 1000 among them).
        output_scale_power: how the coefficients are scaled for the loss
            (:meth:`SurrogateNetwork.set_normalisation`): 1 divides each by its own standard deviation
            (every mode counts alike), 0 by one common scale, between them the geometric blend. Measured on
            the gymnast's 416 exchanged labels (K = 4, seeds 0-2; docs/families.md, seventh session): the
            chosen hypothesis's median coefficient error 0.41 at 1, 0.29 at 0.5, and a median max|A_p|
            of 2.8 and 2.5; at 0, 0.28 but max|A_p| 38 (the small high-frequency modes, which carry the
            residual, left to chance; seed 0).
        mirror: train on every training row and its mirror image too
            (:meth:`SurrogateData.mirrored`: the boundary values, coefficients and multipliers negated),
            for a model and family symmetric under negating the coordinates (the lazy monkey posture to
            posture); the mirrored labels are checked to be exact. The validation rows are not mirrored.
        progress: ``"auto"`` (a bar on a terminal only), ``"always"`` or ``"never"``.
    """

    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    predicts_multipliers: bool = False
    epochs: int = 2000
    batch_size: int = 128
    learning_rate: float = 3e-3
    weight_decay: float = 0.0
    patience: int = 200
    lr_patience: int = 50
    min_learning_rate: float = 1e-5
    validation_fraction: float = 0.15
    seed: int = 0
    residual_weight: float = 0.0
    effort_weight: float = 0.0
    multiplier_weight: float = 1.0
    hypotheses: int = 1
    predicts_effort: bool = False
    value_weight: float = 1.0
    relaxation: float = 0.05
    diversity_weight: float = 0.1
    diversity_margin: float = 0.05
    value_margin: float = 0.1
    max_effort: float | None = None
    max_dense_residual: float | None = None
    output_scale_power: float = 1.0
    mirror: bool = False
    progress: str = "auto"

    def __post_init__(self) -> None:
        self.hidden = tuple(int(h) for h in self.hidden)
        for name in ("epochs", "batch_size", "patience", "lr_patience", "hypotheses"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
        for name in ("learning_rate", "min_learning_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a number > 0, got {getattr(self, name)!r}")
        for name in (
            "weight_decay",
            "residual_weight",
            "effort_weight",
            "multiplier_weight",
            "value_weight",
            "diversity_weight",
            "diversity_margin",
            "value_margin",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        for name in ("max_effort", "max_dense_residual"):
            v = getattr(self, name)
            if v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                    raise ValueError(f"{name}: expected a number > 0 or None, got {v!r}")
                setattr(self, name, float(v))
        v = self.output_scale_power
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
            raise ValueError(f"output_scale_power: expected a number in [0, 1], got {v!r}")
        self.output_scale_power = float(v)
        if not isinstance(self.mirror, bool):
            raise ValueError(f"mirror: expected true or false, got {self.mirror!r}")
        if not 0 <= self.relaxation <= 1:
            raise ValueError(f"relaxation: expected a number in [0, 1], got {self.relaxation!r}")
        if self.hypotheses > 1:
            self.predicts_effort = True
            if self.predicts_multipliers:
                raise ValueError(
                    f"predicts_multipliers: not with hypotheses={self.hypotheses} (multipliers are single-hypothesis)"
                )
        if self.progress not in ("auto", "always", "never"):
            raise ValueError(f"progress: expected 'auto', 'always' or 'never', got {self.progress!r}")


def options_from_mapping(values: Mapping[str, Any]) -> TrainOptions:
    """:class:`TrainOptions` from a plain mapping (a config block).

    Raises:
        ValueError: an unknown key (naming it and the known ones) or a bad value.
    """
    known = {f.name for f in fields(TrainOptions)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"training: unknown options {unknown}; expected some of {sorted(known)}")
    return TrainOptions(**dict(values))


@dataclass
class Figures:
    """Figures of a surrogate's raw predictions on held-out rows (no solve).

    Attributes:
        rows: how many rows.
        coefficient_error_median, coefficient_error_max: ``||x - x*||_2 / ||x*||_2`` per row.
        effort_gap_median, effort_gap_max: ``|F(x) - F*| / F*`` per row (the transcription's effort).
        violation_median, violation_max: ``max |C(x)|`` per row (at the collocation nodes: ``max |A_p|``).
        exact_violation_max: ``max |C(x*)|`` of the exact solutions, for scale.
    """

    rows: int
    coefficient_error_median: float
    coefficient_error_max: float
    effort_gap_median: float
    effort_gap_max: float
    violation_median: float
    violation_max: float
    exact_violation_max: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out.update(out.pop("extra"))
        return out

    def format(self) -> str:
        return (
            f"{self.rows} rows: coefficient error median {self.coefficient_error_median:.2e} max "
            f"{self.coefficient_error_max:.2e}; effort gap median {self.effort_gap_median:.2e} max "
            f"{self.effort_gap_max:.2e}; violation max|A_p| median {self.violation_median:.2e} max "
            f"{self.violation_max:.2e} (exact {self.exact_violation_max:.1e})"
        )


@torch.no_grad()
def evaluate(network: SurrogateNetwork, data: SurrogateData, index: torch.Tensor | None = None) -> Figures:
    """The figures of ``network``'s raw predictions on rows ``index`` of ``data``.

    Args:
        network: the surrogate.
        data: the dataset (its transcription measures effort and violation).
        index: 1-D row indices; default all.

    Returns:
        :class:`Figures`.
    """
    index = torch.arange(len(data)) if index is None else index
    tr = data.transcription
    pdata = tr.prepare(data.problems(index))
    exact = data.coefficients[index].to(tr.dtype)
    dtype = next(network.parameters()).dtype
    pred = network(data.inputs[index].to(dtype)).to(tr.dtype)
    err = (pred - exact).norm(dim=1) / exact.norm(dim=1).clamp(min=1e-300)
    F_exact = tr.effort(pdata, exact)
    gap = (tr.effort(pdata, pred) - F_exact).abs() / F_exact.abs().clamp(min=1e-300)
    viol = tr.constraints(pdata, pred).abs().amax(dim=1) if tr.n_constraints else pred.new_zeros(len(index))
    exact_viol = tr.constraints(pdata, exact).abs().amax(dim=1) if tr.n_constraints else viol.new_zeros(1)
    extra: dict[str, Any] = {}
    if network.predicts_effort:
        coefficients, predicted = network.hypotheses(data.inputs[index].to(dtype))
        each = (coefficients.to(tr.dtype) - exact[:, None]).norm(dim=2) / exact.norm(dim=1, keepdim=True).clamp(
            min=1e-300
        )
        winner = each.argmin(dim=1)
        chosen = predicted.argmin(dim=1)
        value_gap = (predicted.to(tr.dtype).gather(1, chosen[:, None]).squeeze(1) - F_exact).abs() / F_exact
        extra = {
            "hypotheses": network.n_hypotheses,
            "best_hypothesis_error_median": float(each.min(dim=1).values.median()),
            "best_hypothesis_error_max": float(each.min(dim=1).values.max()),
            "chosen_is_best": float((winner == chosen).double().mean()),
            "predicted_effort_gap_median": float(value_gap.median()),
            "predicted_effort_gap_max": float(value_gap.max()),
        }
    return Figures(
        rows=int(index.numel()),
        coefficient_error_median=float(err.median()),
        coefficient_error_max=float(err.max()),
        effort_gap_median=float(gap.median()),
        effort_gap_max=float(gap.max()),
        violation_median=float(viol.median()),
        violation_max=float(viol.max()),
        exact_violation_max=float(exact_viol.max()),
        extra=extra,
    )


def declared_ranges(model, input_names, inputs: torch.Tensor, distribution: Mapping[str, Any] | None):
    """The training ranges of a surrogate: per input, the range its dataset's distribution declares
    (a uniform's ``[low, high]``, a fixed value; the duration's from ``duration``, or from ``t1`` and
    ``t0``), widened to the dataset's own rows where they reach beyond it; the rows' min and max where
    the distribution declares no finite range (a normal) or there is no distribution record.

    A sample's extremes lie inside the declared range (1024 monkey hand-stands with T ~ U[55, 65]
    reach 55.0058 and 64.9981), so ranges taken from the rows alone made the family's own end points
    look untrained (the surrogate then started T = 55 and T = 65 cold).

    Args:
        model: the dataset's model.
        input_names: the surrogate's inputs (:func:`surrogate.network.input_names_for`).
        inputs: ``(N, F)`` the dataset's inputs in that layout.
        distribution: the manifest's ``config["distribution"]`` record (``None``: none).

    Returns:
        ``{"min": [...], "max": [...]}``, one entry per input.
    """
    from torch_effort.sampling import ProblemDistribution

    low, high = inputs.amin(dim=0).tolist(), inputs.amax(dim=0).tolist()
    if not distribution:
        return {"min": low, "max": high}
    dist = ProblemDistribution.from_dict(model, distribution)

    def extent(spec) -> tuple[float, float]:
        # a uniform's declared low and high, and the ends its draws reach (centre -+ half width, which
        # may differ from them in the last bit)
        low, high = spec.bounds
        return min(low, getattr(spec, "low", low)), max(high, getattr(spec, "high", high))

    def declared(name: str) -> tuple[float, float] | None:
        group, _, key = name.partition(".")
        if group in ("start", "end", "start_velocity", "end_velocity"):
            return extent(getattr(dist, group)[key])
        if name == "duration":
            if dist.duration is not None:
                return extent(dist.duration)
            (t1_low, t1_high), (t0_low, t0_high) = extent(dist.t1), extent(dist.t0)
            return t1_low - t0_high, t1_high - t0_low
        if group == "parameters" and key in dist.parameters:
            return extent(dist.parameters[key])
        return None

    for j, name in enumerate(input_names):
        bounds = declared(name)
        if bounds is not None and all(math.isfinite(b) for b in bounds):
            low[j], high[j] = min(low[j], bounds[0]), max(high[j], bounds[1])
    return {"min": low, "max": high}


def _progress(options: TrainOptions, total: int):
    from tqdm.auto import tqdm

    disable = {"auto": None, "always": False, "never": True}[options.progress]
    return tqdm(total=total, desc="training", unit="epoch", disable=disable, leave=False)


def train(data: SurrogateData, options: TrainOptions | None = None) -> tuple[SurrogateNetwork, dict[str, Any]]:
    """Fit a surrogate to ``data``.

    Args:
        data: inputs and exact coefficients (:func:`surrogate.data.load_dataset`).
        options: :class:`TrainOptions` (defaults if ``None``).

    Returns:
        The network (float32, eval mode, the best validation state; ``spec["validation"]`` holds the
        :class:`Figures` of the validation rows and ``spec["training"]`` the options, the dataset and
        the run's history), and a report dict (``validation``, ``training`` figures, ``epochs``,
        ``best_epoch``, ``wall_time_s``, ``history``).

    Raises:
        ValueError: bad options or a dataset too small to split.
    """
    options = options or TrainOptions()
    start = time.perf_counter()
    left_out = {"above_max_effort": 0, "above_max_dense_residual": 0, "left_out": 0}
    if options.max_effort is not None or options.max_dense_residual is not None:
        keep, left_out = data.label_mask(options.max_effort, options.max_dense_residual)
        if left_out["left_out"]:
            log.info(
                "left out %d of %d rows (above max_effort=%s: %d, above max_dense_residual=%s: %d)",
                left_out["left_out"],
                len(data),
                options.max_effort,
                left_out["above_max_effort"],
                options.max_dense_residual,
                left_out["above_max_dense_residual"],
            )
        data = data.rows(keep)
    torch.manual_seed(options.seed)
    train_idx, val_idx = data.split(options.validation_fraction, options.seed)
    original, original_train, mirrored = data, train_idx, 0
    if options.mirror:  # the mirror images of the training rows, after them (validation stays as it is)
        n = len(data)
        data = data.joined(data.rows(train_idx).mirrored())
        mirrored = int(train_idx.numel())
        train_idx = torch.cat([train_idx, n + torch.arange(mirrored)])
    tr = data.transcription
    spec = make_spec(
        tr,
        data.varying_parameters,
        hidden=options.hidden,
        activation=options.activation,
        predicts_multipliers=options.predicts_multipliers,
        hypotheses=options.hypotheses,
        predicts_effort=options.predicts_effort,
    )
    net = SurrogateNetwork(spec)
    if options.predicts_effort:
        net.set_effort_normalisation(data.effort[train_idx])
    net.set_normalisation(
        data.inputs[train_idx].float(),
        data.coefficients[train_idx].float(),
        data.multipliers[train_idx].float() if options.predicts_multipliers else None,
        output_scale_power=options.output_scale_power,
    )
    distribution = original.manifest["config"].get("distribution")
    net.spec["training_ranges"] = declared_ranges(tr.model, original.input_names, original.inputs, distribution)
    X = data.inputs.float()
    Y = (data.coefficients.float() - net.output_shift) / net.output_scale
    M = None
    if options.predicts_multipliers:
        M = (data.multipliers.float() - net.multiplier_shift) / net.multiplier_scale
    V = None
    if options.predicts_effort:
        V = ((data.effort.log() - float(net.effort_shift)) / float(net.effort_scale)).float()
    physics = options.residual_weight > 0 or options.effort_weight > 0
    pdata = tr.prepare(data.problems()) if physics else None
    F_exact = tr.effort(pdata, data.coefficients.to(tr.dtype)) if physics else None

    def loss_of(rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = net.features(X[rows])
        if V is not None:  # a value head, and with K > 1 winner-takes-all (surrogate.hypotheses)
            from surrogate.hypotheses import hypothesis_loss

            z = net.head(h).reshape(rows.numel(), net.n_hypotheses, net.n_variables)
            total, fit, winner = hypothesis_loss(z, Y[rows], net.effort_head(h), V[rows], options)
            z = z.gather(1, winner[:, None, None].expand(-1, 1, z.shape[2])).squeeze(1)
        else:
            z = net.head(h)
            fit = (z - Y[rows]).square().mean()
            total = fit
        if M is not None:
            total = total + options.multiplier_weight * (net.multiplier_head(h) - M[rows]).square().mean()
        if physics:
            x = (z * net.output_scale + net.output_shift).to(tr.dtype)
            d = pdata.take(rows)
            if options.residual_weight > 0 and tr.n_constraints:
                total = total + options.residual_weight * tr.constraints(d, x).square().mean().to(fit.dtype)
            if options.effort_weight > 0:
                gap = (tr.effort(d, x) - F_exact[rows]) / F_exact[rows].abs().clamp(min=1e-300)
                total = total + options.effort_weight * gap.square().mean().to(fit.dtype)
        return total, fit

    opt = torch.optim.Adam(net.parameters(), lr=options.learning_rate, weight_decay=options.weight_decay)
    g = torch.Generator().manual_seed(options.seed + 1)
    best, best_epoch, best_state = math.inf, 0, copy.deepcopy(net.state_dict())
    since_lr, history = 0, []
    bar = _progress(options, options.epochs)
    epoch = 0
    try:
        for epoch in range(1, options.epochs + 1):
            net.train()
            perm = train_idx[torch.randperm(train_idx.numel(), generator=g)]
            running = 0.0
            for rows in perm.split(options.batch_size):
                opt.zero_grad(set_to_none=True)
                total, _ = loss_of(rows)
                total.backward()
                opt.step()
                running += float(total.detach()) * rows.numel()
            net.eval()
            with torch.no_grad():
                val, val_fit = loss_of(val_idx)
            # several hypotheses: stop on the winners' fit (the value and diversity terms are
            # auxiliary, and an ambiguous family keeps the value term high whatever the fit)
            val = float(val_fit if V is not None and net.n_hypotheses > 1 else val)
            history.append({"epoch": epoch, "train_loss": running / train_idx.numel(), "validation_loss": val})
            bar.update(1)
            bar.set_postfix(train=f"{running / train_idx.numel():.2e}", val=f"{val:.2e}", refresh=False)
            if val < best * (1 - 1e-4):
                best, best_epoch, since_lr = val, epoch, 0
                best_state = copy.deepcopy(net.state_dict())
            else:
                since_lr += 1
            if epoch - best_epoch >= options.patience:
                break
            if since_lr >= options.lr_patience:
                since_lr = 0
                for group in opt.param_groups:
                    group["lr"] *= 0.5
                if opt.param_groups[0]["lr"] < options.min_learning_rate:
                    break
    finally:
        bar.close()
    net.load_state_dict(best_state)
    net.eval()
    validation = evaluate(net, data, val_idx)
    training = evaluate(net, original, original_train)
    wall = time.perf_counter() - start
    log.info("validation: %s", validation.format())
    report = {
        "validation": validation.to_dict(),
        "training": training.to_dict(),
        "epochs": epoch,
        "best_epoch": best_epoch,
        "best_validation_loss": best,
        "wall_time_s": wall,
        "rows": {
            "training": int(original_train.numel()),
            "validation": int(val_idx.numel()),
            "mirrored": mirrored,
        },
    }
    net.spec["validation"] = validation.to_dict()
    net.spec["training"] = {
        "options": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(options).items()},
        "dataset": {
            "rows": len(original),
            "rows_mirrored": mirrored,
            "rows_left_out": left_out["left_out"],
            "rows_above_max_effort": left_out["above_max_effort"],
            "rows_above_max_dense_residual": left_out["above_max_dense_residual"],
            "seed": data.manifest["config"]["seed"],
            "distribution": data.manifest["config"]["distribution"],
            "start_strategy": data.manifest["config"].get("start_strategy"),
            "anchor": data.manifest["config"].get("anchor"),
            "search": data.manifest["config"].get("search"),
            "max_iterations": (data.manifest["config"].get("solver") or {}).get("max_iterations"),
            # the whole solver record of the labels (surrogate.warm_start.SurrogateWarmStart.labels_solver)
            "solver": data.manifest["config"].get("solver"),
        },
        "training_figures": training.to_dict(),
        "epochs": epoch,
        "best_epoch": best_epoch,
        "wall_time_s": wall,
    }
    report["history"] = history
    return net, report


# ---- the command line ------------------------------------------------------------------------------
def run(
    dataset: str,
    output: str,
    options: TrainOptions,
    *,
    onnx: bool = True,
    opset: int = 15,
    config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Load ``dataset``, train, and write ``<output>.json``/``.pt`` (the network), ``<output>.onnx``
    (with its sidecar, when ``onnx``) and ``<output>.train.json`` (the report, the config).

    Returns:
        The report of :func:`train` (with ``files``).
    """
    from pathlib import Path

    from surrogate.data import load_dataset
    from torch_effort.io import write_json

    data = load_dataset(dataset)
    log.info("dataset %s: %d converged rows, inputs %s", dataset, len(data), data.input_names)
    net, report = train(data, options)
    stem = Path(output)
    files = [str(p) for p in net.save(stem)]
    if onnx:
        from surrogate.export import export_onnx

        files.append(str(export_onnx(net, stem.with_suffix(".onnx"), opset=opset).path))
    report["files"] = files
    record = {k: v for k, v in report.items() if k != "history"}
    record["history"] = report["history"][:: max(1, len(report["history"]) // 100)]  # about 100 points
    record["config"] = dict(config or {})
    write_json(stem.with_name(stem.name + ".train.json"), record)
    return report


def run_config(cfg) -> dict[str, Any]:
    """The job of ``python -m surrogate.train``: a composed ``configs/surrogate_train.yaml`` (a
    ``DictConfig``) -> :func:`run`.

    Raises:
        ValueError: an unknown top-level key or training option.
    """
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(cfg, resolve=True)
    known = {"name", "data", "output", "onnx", "opset", "training"}
    unknown = sorted(set(values) - known - {"hydra"})
    if unknown:
        raise ValueError(f"config: unknown keys {unknown}; expected {sorted(known)}")
    options = options_from_mapping(values.get("training") or {})
    report = run(values["data"], values["output"], options, onnx=values["onnx"], opset=values["opset"], config=values)
    log.info(
        "%s: %d epochs (best %d), %.1f s; validation %s; files %s",
        values["name"],
        report["epochs"],
        report["best_epoch"],
        report["wall_time_s"],
        Figures(**{k: report["validation"][k] for k in Figures.__dataclass_fields__ if k != "extra"}).format(),
        ", ".join(report["files"]),
    )
    return report


def main() -> None:
    """``python -m surrogate.train surrogate=<name> [data=<folder>] [output=<stem>] [training.<key>=...]``."""
    import hydra

    from torch_effort.entry import CONFIG_PATH

    hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="surrogate_train")(run_config)()


if __name__ == "__main__":
    main()
