"""The surrogate network: raw problem inputs -> basis coefficients (and optionally multipliers).

A :class:`SurrogateNetwork` is a small MLP with its normalisation inside the module, so that the
exported graph takes the raw inputs of :func:`problem_inputs` and returns coefficients in the
transcription's layout (passive coordinates first, each its ``N_p`` coefficients, then the active
ones, each its ``N_a``)::

    inputs (B, F) --Sub/Div--> Gemm -> Tanh -> ... -> Gemm --Mul/Add--> coefficients (B, n)

The exported graphs take :meth:`SurrogateNetwork.folded`: the same function with the scalings
folded into the first and last layers (``Sub -> Gemm -> Tanh -> ... -> Gemm``: at batch 1 every node
costs an engine about a microsecond, whatever its size). Only ``Sub``, ``Gemm``/``MatMul``, ``Add``, ``Mul``, ``Tanh``
and, with a value head, ``Exp`` and ``Clip`` appear (no ``Einsum``), which every backend of Unity's
Inference Engine runs. The :attr:`SurrogateNetwork.spec` dict (JSON-able)
says what the network is for: the model, its coordinates and parameters, the input layout, the
transcription record (as :mod:`torch_effort.datasets` writes it in a manifest), the training ranges
and the validation figures. :meth:`SurrogateNetwork.save` writes ``<stem>.json`` (the spec) and
``<stem>.pt`` (the tensors only, read back with ``torch.load(weights_only=True)``; no code is
pickled).

Several hypotheses (``spec["hypotheses"] = K > 1``, with ``spec["predicts_effort"]``): the head gives
``K`` coefficient vectors and a value head ``K`` predicted efforts (:meth:`SurrogateNetwork.hypotheses`);
``forward`` returns the hypothesis with the lowest predicted effort (:func:`select_lowest`, plain
arithmetic: ``Sub``, ``Mul``, ``Add``, ``Clip``, ``MatMul``, no ``ArgMin``). Such a spec has ``format_version``
2; a single-hypothesis network without a value head is today's format, version 1, unchanged
(:mod:`surrogate.hypotheses` trains and warm-starts with several).
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

import torch_effort as te
from torch_effort._version import __version__
from torch_effort.io import write_json
from torch_effort.problem import BOUNDARY_GROUPS, column_names, parse_column

__all__ = [
    "family_of",
    "FORMAT",
    "FORMAT_VERSION",
    "FORMAT_VERSIONS",
    "select_lowest",
    "log_effort_to_effort",
    "INPUT_GROUPS",
    "SurrogateNetwork",
    "input_names_for",
    "mirror_signs",
    "problem_inputs",
    "check_spec",
    "inputs_in_range",
    "make_spec",
]

FORMAT = "torch-effort-surrogate"
FORMAT_VERSION = 1
"""The version of a single-hypothesis spec without a value head (the files written before issue 22)."""
FORMAT_VERSIONS = (1, 2)
"""Versions :func:`check_spec` reads: 2 is a spec with ``hypotheses`` and ``predicts_effort``."""
EFFORT_MARGIN = 2.0
"""The predicted effort is ``exp(l)`` of the value head's ``l = log F``, with ``l`` clipped to the
training range of ``log F`` widened by this much on each side (so that a value head far outside its
training never overflows float32)."""
_VERSION = __version__  # the surrogate package's version (surrogate.__version__): the distribution's
INPUT_GROUPS = tuple(BOUNDARY_GROUPS)
"""The per-coordinate input groups, in layout order; each has one column per coordinate (Q order)."""

_REQUIRED = (
    "format",
    "format_version",
    "model",
    "coordinates",
    "varying_parameters",
    "input_names",
    "n_variables",
    "n_constraints",
    "N_a",
    "N_p",
    "transcription",
    "hidden",
    "activation",
    "predicts_multipliers",
)


def input_names_for(coordinates: Sequence[str], varying_parameters: Sequence[str] = ()) -> list[str]:
    """The ordered input layout of a surrogate.

    ``start.<q>`` for every coordinate ``q`` (Q order: passive then active), then ``end.<q>``,
    ``start_velocity.<q>``, ``end_velocity.<q>``, then ``duration`` (``t1 - t0``; the models are
    autonomous, so ``t0`` itself does not change the coefficients), then ``parameters.<p>`` for each
    varying model parameter in the model's order.

    Args:
        coordinates: the model's coordinate names in Q order.
        varying_parameters: the model parameters that vary over the training distribution.

    Returns:
        ``4 D + 1 + P`` names.
    """
    return column_names(coordinates, varying_parameters, times=("duration",))


def problem_inputs(problems: te.ProblemBatch, input_names: Sequence[str], dtype: torch.dtype = torch.float32):
    """A :class:`~torch_effort.ProblemBatch` as the ``(B, F)`` raw input tensor of a surrogate.

    Args:
        problems: ``B`` problems.
        input_names: the surrogate's ``spec["input_names"]`` (see :func:`input_names_for`); ``t0`` and
            ``t1`` are accepted too.
        dtype: of the result.

    Returns:
        ``(B, F)`` tensor, column ``j`` the value named ``input_names[j]``.

    Raises:
        ValueError: a name that is not an input of ``problems`` (unknown group, coordinate or parameter).
    """
    for name in input_names:
        parse_column(problems.model, name, "input_names")
    return problems.columns(list(input_names)).to(dtype)


def mirror_signs(names: Sequence[str], dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(F,)`` ``-1`` for the columns that are boundary values (posture and velocity at either end),
    ``+1`` for the rest (times, parameters): columns times these signs are the mirror image's, every
    coordinate negated (:meth:`surrogate.data.SurrogateData.mirrored`,
    :func:`surrogate.hypotheses.solve_hypotheses` with ``mirror``)."""
    flags = [name.partition(".")[0] in BOUNDARY_GROUPS for name in names]
    return 1.0 - 2.0 * torch.tensor(flags, dtype=dtype)


def check_spec(spec: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` naming the first missing or malformed field of a surrogate spec."""
    if not isinstance(spec, Mapping):
        raise ValueError(f"spec: expected a dict, got {type(spec).__name__}")
    if spec.get("format") != FORMAT:
        raise ValueError(f"spec.format: expected {FORMAT!r}, got {spec.get('format')!r}")
    missing = [k for k in _REQUIRED if k not in spec]
    if missing:
        raise ValueError(f"spec: missing fields {missing}")
    if spec["format_version"] not in FORMAT_VERSIONS:
        versions = list(FORMAT_VERSIONS)
        raise ValueError(f"spec.format_version: expected one of {versions}, got {spec['format_version']!r}")
    K, value = spec.get("hypotheses", 1), spec.get("predicts_effort", False)
    if isinstance(K, bool) or not isinstance(K, int) or K < 1:
        raise ValueError(f"spec.hypotheses: expected an integer >= 1, got {K!r}")
    if not isinstance(value, bool):
        raise ValueError(f"spec.predicts_effort: expected true or false, got {value!r}")
    want = 1 if (K == 1 and not value) else 2
    if spec["format_version"] != want:
        raise ValueError(
            f"spec.format_version: expected {want} for hypotheses={K}, predicts_effort={value}, "
            f"got {spec['format_version']!r}"
        )
    if K > 1 and not value:
        raise ValueError(
            f"spec.predicts_effort: {K} hypotheses need a value head (predicts_effort: true) to choose one"
        )
    if K > 1 and spec["predicts_multipliers"]:
        raise ValueError(f"spec.predicts_multipliers: not with {K} hypotheses (multipliers are single-hypothesis)")
    if spec["activation"] not in _ACTIVATIONS:
        raise ValueError(f"spec.activation: expected one of {sorted(_ACTIVATIONS)}, got {spec['activation']!r}")
    for key in ("n_variables", "n_constraints", "N_a", "N_p"):
        v = spec[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"spec.{key}: expected an integer >= 0, got {v!r}")
    hidden = spec["hidden"]
    if not isinstance(hidden, (list, tuple)) or not all(isinstance(h, int) and h >= 1 for h in hidden):
        raise ValueError(f"spec.hidden: expected a list of positive layer widths, got {hidden!r}")


_ACTIVATIONS = {"tanh": torch.nn.Tanh, "sigmoid": torch.nn.Sigmoid}


def select_lowest(values: torch.Tensor, items: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The item with the lowest value per row, by arithmetic an engine runs on any backend.

    Hypothesis ``k`` wins when every ``j < k`` has a strictly higher value and every ``j > k`` a value
    at least as high (the first lowest, as ``argmin``): ``m_jk = clip((v_j - v_k) 1e30 + [j > k], 0,
    1)`` (for ``j < k``: 1 when ``v_j > v_k``; for ``j > k``: 1 when ``v_j >= v_k``; 0 on the diagonal)
    and ``w_k = clip(sum_j m_jk - (K - 2), 0, 1)``. For values that differ by more than ``1e-30`` the
    weights are exactly one-hot, so the result is the winning item itself, not a blend. Eleven nodes
    in an exported graph (``Unsqueeze``, ``Sub``, ``Mul``, ``Add``, ``Clip``, ``MatMul``, ``Squeeze``).

    Args:
        values: ``(B, K)``.
        items: ``(B, K, n)``.

    Returns:
        ``(B, n)`` the winning items and ``(B, K)`` the one-hot weights.
    """
    K = values.shape[-1]
    if K == 1:  # Squeeze and arithmetic (items[:, 0] and ones_like would export as Gather and Expand)
        return items.squeeze(1), values * 0.0 + 1.0
    index = torch.arange(K)
    later = (index[:, None] > index[None, :]).to(values.dtype)  # [j, k]: j > k
    difference = values.unsqueeze(2) - values.unsqueeze(1)  # [b, j, k] = v_j - v_k
    agree = torch.clamp(difference * 1e30 + later, 0.0, 1.0)  # (B, K, K)
    weights = torch.clamp(torch.ones(1, K, dtype=values.dtype) @ agree - (K - 2), 0.0, 1.0)  # (B, 1, K)
    return (weights @ items).squeeze(1), weights.squeeze(1)


def log_effort_to_effort(log_effort: torch.Tensor, low: float, high: float) -> torch.Tensor:
    """``exp(clip(l, low, high))``: ``Clip`` and ``Exp`` in an exported graph.

    Args:
        log_effort: any shape.
        low, high: the clip range (the training range of ``log F`` widened by :data:`EFFORT_MARGIN`).

    Returns:
        Tensor of the same shape.
    """
    return torch.exp(torch.clamp(log_effort, low, high))


class SurrogateNetwork(torch.nn.Module):
    """An MLP from raw problem inputs to basis coefficients, normalisation inside.

    Args:
        spec: what the network is for (see the module docstring and :meth:`describe`): at least
            ``format``, ``format_version``, ``model`` (``{"class", "parameters"}``), ``coordinates``
            (``{"passive", "active"}``), ``varying_parameters``, ``input_names``, ``n_variables``,
            ``n_constraints``, ``N_a``, ``N_p``, ``transcription``, ``hidden`` (layer widths),
            ``activation`` (``"tanh"`` or ``"sigmoid"``), ``predicts_multipliers``; usually also
            ``training_ranges`` (``{"min": [...], "max": [...]}`` per input), ``validation`` and
            ``version``. Kept (a copy) as :attr:`spec`.
        dtype: of the parameters and buffers (float32 for export).

    Buffers ``input_shift``/``input_scale`` ``(F,)`` and ``output_shift``/``output_scale`` ``(n,)`` (and
    ``multiplier_shift``/``multiplier_scale`` ``(m,)`` with ``predicts_multipliers``) start at 0 and 1;
    :meth:`set_normalisation` sets them from training data.

    Raises:
        ValueError: a malformed spec (:func:`check_spec`).
    """

    def __init__(self, spec: Mapping[str, Any], *, dtype: torch.dtype = torch.float32) -> None:
        super().__init__()
        check_spec(spec)
        self.spec: dict[str, Any] = json.loads(json.dumps(spec))  # a JSON-able copy
        self.is_folded = False  # True for folded(): the scalings are inside the layers' weights
        n_in = len(self.spec["input_names"])
        n_out = self.spec["n_variables"]
        K = self.n_hypotheses
        widths = [n_in, *self.spec["hidden"]]
        layers: list[torch.nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            layers += [torch.nn.Linear(a, b, dtype=dtype), _ACTIVATIONS[self.spec["activation"]]()]
        self.body = torch.nn.Sequential(*layers)
        self.head = torch.nn.Linear(widths[-1], K * n_out, dtype=dtype)  # hypothesis k: columns k n .. k n + n - 1
        self.effort_head: torch.nn.Linear | None = None
        if self.predicts_effort:
            self.effort_head = torch.nn.Linear(widths[-1], K, dtype=dtype)  # normalised log F per hypothesis
            # log F = z * scale + shift (buffers (1,) each), clipped to spec["effort_range"]["log_clip"]
            # (plain numbers, constants of an exported graph) before exp
            self.register_buffer("effort_shift", torch.zeros(1, dtype=dtype))
            self.register_buffer("effort_scale", torch.ones(1, dtype=dtype))
        self.register_buffer("input_shift", torch.zeros(n_in, dtype=dtype))
        self.register_buffer("input_scale", torch.ones(n_in, dtype=dtype))
        self.register_buffer("output_shift", torch.zeros(n_out, dtype=dtype))
        self.register_buffer("output_scale", torch.ones(n_out, dtype=dtype))
        self.multiplier_head: torch.nn.Linear | None = None
        if self.spec["predicts_multipliers"]:
            m = self.spec["n_constraints"]
            self.multiplier_head = torch.nn.Linear(widths[-1], m, dtype=dtype)
            self.register_buffer("multiplier_shift", torch.zeros(m, dtype=dtype))
            self.register_buffer("multiplier_scale", torch.ones(m, dtype=dtype))

    # ---- shapes -------------------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return len(self.spec["input_names"])

    @property
    def n_variables(self) -> int:
        return int(self.spec["n_variables"])

    @property
    def input_names(self) -> list[str]:
        return list(self.spec["input_names"])

    @property
    def n_hypotheses(self) -> int:
        """``K``: coefficient vectors per problem (1 for a single-hypothesis surrogate)."""
        return int(self.spec.get("hypotheses", 1))

    @property
    def predicts_effort(self) -> bool:
        """Whether the network has a value head (a predicted effort per hypothesis)."""
        return bool(self.spec.get("predicts_effort", False))

    # ---- the graph ----------------------------------------------------------------------------
    def features(self, inputs: torch.Tensor) -> torch.Tensor:
        """``(B, F)`` raw inputs -> ``(B, H)`` last hidden layer."""
        if self.is_folded:
            return self.body(inputs - self.input_shift)
        return self.body((inputs - self.input_shift) / self.input_scale)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """Coefficients from raw inputs: with several hypotheses, the one of lowest predicted effort.

        Args:
            inputs: ``(B, F)`` raw (un-normalised) inputs in the layout ``spec["input_names"]``.

        Returns:
            ``(B, n_variables)`` coefficients in the transcription's layout.
        """
        if self.n_hypotheses == 1:
            return self._scaled(self.head(self.features(inputs)), self.output_scale, self.output_shift)
        coefficients, _, log_effort = self._hypotheses(self.features(inputs))
        return select_lowest(log_effort, coefficients)[0]

    def _hypotheses(self, h: torch.Tensor):
        """``(B, K, n)`` coefficients, ``(B, K)`` normalised log-effort outputs and ``(B, K)`` log F (or ``None``)."""
        z = self.head(h).reshape(-1, self.n_hypotheses, self.n_variables)
        coefficients = self._scaled(z, self.output_scale, self.output_shift)
        if self.effort_head is None:
            return coefficients, None, None
        value = self.effort_head(h)
        return coefficients, value, self._scaled(value, self.effort_scale, self.effort_shift)

    def _scaled(self, z: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        """``z * scale + shift``, or ``z`` itself in a folded network (the weights hold the scaling)."""
        return z if self.is_folded else z * scale + shift

    def hypotheses(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Every hypothesis and its predicted effort.

        Args:
            inputs: ``(B, F)`` raw inputs.

        Returns:
            ``(B, K, n)`` coefficients and ``(B, K)`` predicted efforts (``None`` without a value head).
        """
        coefficients, _, log_effort = self._hypotheses(self.features(inputs))
        if log_effort is None:
            return coefficients, None
        return coefficients, self.effort_of(log_effort)

    def log_effort(self, inputs: torch.Tensor) -> torch.Tensor:
        """``(B, K)`` the value head's ``log F`` (what :func:`select_lowest` ranks).

        Raises:
            ValueError: a network without a value head.
        """
        if self.effort_head is None:
            raise ValueError("log_effort: this network has no value head (spec.predicts_effort is false)")
        return self._hypotheses(self.features(inputs))[2]

    def effort_of(self, log_effort: torch.Tensor) -> torch.Tensor:
        """Predicted efforts from the value head's ``log F`` (:func:`log_effort_to_effort`)."""
        low, high = (self.spec.get("effort_range") or {}).get("log_clip", (-30.0, 30.0))
        return log_effort_to_effort(log_effort, float(low), float(high))

    def predicted(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the exported coefficient graph of a value-head network returns.

        Returns:
            ``(B, n)`` the coefficients of the lowest predicted effort and ``(B,)`` that effort,
            ``(B, K, n)`` all hypotheses and ``(B, K)`` their predicted efforts.

        Raises:
            ValueError: a network without a value head.
        """
        if self.effort_head is None:
            raise ValueError("predicted: this network has no value head (spec.predicts_effort is false)")
        coefficients, _, log_effort = self._hypotheses(self.features(inputs))
        effort = self.effort_of(log_effort)
        chosen, weights = select_lowest(log_effort, coefficients)
        chosen_effort = (weights.unsqueeze(1) @ effort.unsqueeze(2)).reshape(-1)  # a MatMul, not a ReduceSum
        return chosen, chosen_effort, coefficients, effort

    def predict(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Coefficients and (with ``predicts_multipliers``) multipliers from raw inputs.

        Args:
            inputs: ``(B, F)`` raw inputs.

        Returns:
            ``(B, n)`` coefficients and ``(B, m)`` multipliers or ``None``.
        """
        if self.n_hypotheses > 1:
            return self(inputs), None
        h = self.features(inputs)
        coefficients = self._scaled(self.head(h), self.output_scale, self.output_shift)
        if self.multiplier_head is None:
            return coefficients, None
        return coefficients, self._scaled(self.multiplier_head(h), self.multiplier_scale, self.multiplier_shift)

    @torch.no_grad()
    def folded(self, dtype: torch.dtype = torch.float32) -> SurrogateNetwork:
        """A copy in ``dtype`` that computes the same function with the scalings folded into the
        weights (what the ONNX export writes): the first layer takes the centred inputs
        ``inputs - m_in`` (weights ``W / s_in``), the heads give raw coefficients, log-efforts and
        multipliers (``s_out W``, ``s_out b + m_out``). The input shift stays a subtraction: folded
        into the bias it would cancel in float32 where the inputs vary little about a large mean
        (the hand-stand surrogate's +-0.02 rad around pi/2: 9.9e-6 off instead of 1.9e-6). Folded in
        float64, then rounded once to ``dtype``. This network is not changed; a folded network is not
        trained further (its scale buffers are 1, the output shifts 0, and they are no longer used).
        """
        out = copy.deepcopy(self).to(torch.float64)
        if self.is_folded:
            return out.to(dtype)
        first = out.body[0]
        first.weight.copy_(first.weight / out.input_scale[None, :])  # the shift stays a Sub (see above)
        K = self.n_hypotheses
        heads = [(out.head, out.output_scale.repeat(K), out.output_shift.repeat(K))]
        if out.effort_head is not None:
            heads.append((out.effort_head, out.effort_scale.expand(K), out.effort_shift.expand(K)))
        if out.multiplier_head is not None:
            heads.append((out.multiplier_head, out.multiplier_scale, out.multiplier_shift))
        for layer, s, m in heads:
            layer.weight.copy_(layer.weight * s[:, None])
            layer.bias.copy_(layer.bias * s + m)
        for name, buffer in out.named_buffers():
            if name != "input_shift":
                buffer.fill_(1.0 if name.endswith("scale") else 0.0)
        out.is_folded = True
        return out.to(dtype)

    # ---- normalisation ------------------------------------------------------------------------
    @torch.no_grad()
    def set_effort_normalisation(self, effort: torch.Tensor) -> None:
        """Set the value head's ``log F`` shift/scale to the mean and standard deviation of the
        training efforts' logarithms, and its clip range to their span widened by :data:`EFFORT_MARGIN`
        (recorded as ``spec["effort_range"]``).

        Args:
            effort: ``(N,)`` positive efforts.

        Raises:
            ValueError: a network without a value head, or efforts that are not finite and positive.
        """
        if self.effort_head is None:
            raise ValueError("set_effort_normalisation: this network has no value head")
        effort = effort.to(torch.float64)
        if effort.numel() == 0 or not bool((torch.isfinite(effort) & (effort > 0)).all()):
            raise ValueError("effort: expected finite positive efforts")
        log = effort.log()
        std = float(log.std(unbiased=False)) if log.numel() > 1 else 0.0
        self.effort_shift.fill_(float(log.mean()))
        self.effort_scale.fill_(std if std > 1e-9 else 1.0)
        low, high = float(log.min()) - EFFORT_MARGIN, float(log.max()) + EFFORT_MARGIN
        self.spec["effort_range"] = {"min": float(effort.min()), "max": float(effort.max()), "log_clip": [low, high]}

    @torch.no_grad()
    def set_normalisation(
        self,
        inputs: torch.Tensor,
        coefficients: torch.Tensor,
        multipliers: torch.Tensor | None = None,
        *,
        output_scale_power: float = 1.0,
    ) -> None:
        """Set the shift/scale buffers to the mean and standard deviation of training data (a column
        that does not vary gets scale 1) and record the inputs' min/max as ``spec["training_ranges"]``.

        The coefficients' scales are ``s_i^p r^(1 - p)`` with ``s_i`` a column's standard deviation,
        ``r`` the root mean square of the ``s_i`` and ``p = output_scale_power``: ``p = 1`` makes every
        coefficient count alike in the normalised squared error a network is trained on (the small,
        high-frequency modes as much as the large ones), ``p = 0`` gives one common scale (the squared
        error of the coefficients themselves, the large modes dominating), ``p = 1/2`` between the two.

        Args:
            inputs: ``(N, F)`` raw inputs.
            coefficients: ``(N, n)`` target coefficients.
            multipliers: ``(N, m)`` target multipliers (used with ``predicts_multipliers``).
            output_scale_power: ``p`` above, in ``[0, 1]``.

        Raises:
            ValueError: shapes that do not match the network, a power outside ``[0, 1]``.
        """
        if isinstance(output_scale_power, bool) or not 0.0 <= float(output_scale_power) <= 1.0:
            raise ValueError(f"output_scale_power: expected a number in [0, 1], got {output_scale_power!r}")
        if inputs.ndim != 2 or inputs.shape[1] != self.n_inputs:
            raise ValueError(f"inputs: expected shape (N, {self.n_inputs}), got {tuple(inputs.shape)}")
        if coefficients.shape != (inputs.shape[0], self.n_variables):
            raise ValueError(
                f"coefficients: expected shape ({inputs.shape[0]}, {self.n_variables}), got {tuple(coefficients.shape)}"
            )
        pairs = [(inputs, self.input_shift, self.input_scale), (coefficients, self.output_shift, self.output_scale)]
        if self.multiplier_head is not None:
            if multipliers is None or multipliers.shape != (inputs.shape[0], self.spec["n_constraints"]):
                got = None if multipliers is None else tuple(multipliers.shape)
                raise ValueError(
                    f"multipliers: expected shape ({inputs.shape[0]}, {self.spec['n_constraints']}), got {got}"
                )
            pairs.append((multipliers, self.multiplier_shift, self.multiplier_scale))
        for data, shift, scale in pairs:
            data = data.to(torch.float64)
            mean = data.mean(dim=0)
            std = data.std(dim=0, unbiased=False) if data.shape[0] > 1 else torch.zeros_like(mean)
            level = max(float(std.abs().max()) if std.numel() else 0.0, 1e-300)
            std = torch.where(std > 1e-9 * level, std, torch.ones_like(std))
            if scale is self.output_scale and float(output_scale_power) != 1.0:
                p = float(output_scale_power)
                std = std**p * float(std.square().mean().sqrt()) ** (1.0 - p)
            shift.copy_(mean.to(shift.dtype))
            scale.copy_(std.to(scale.dtype))
        x = inputs.to(torch.float64)
        self.spec["training_ranges"] = {"min": x.amin(dim=0).tolist(), "max": x.amax(dim=0).tolist()}

    # ---- ranges -------------------------------------------------------------------------------
    def in_range(self, inputs: torch.Tensor, margin: float = 0.0) -> tuple[torch.Tensor, list[str]]:
        """Which rows of ``inputs`` lie inside the training ranges (widened by ``margin`` times each
        range's width; a fixed input must match to rounding).

        Args:
            inputs: ``(B, F)`` raw inputs.
            margin: relative widening of each ``[min, max]``.

        Returns:
            ``(B,)`` bool mask and, per row, ``""`` or the first input outside its range with its value.
        """
        return inputs_in_range(self.spec, inputs, margin)

    # ---- files --------------------------------------------------------------------------------
    def save(self, stem: str | os.PathLike) -> tuple[Path, Path]:
        """Write ``<stem>.json`` (the spec) and ``<stem>.pt`` (the state dict: tensors only).

        Returns:
            The two paths.

        Raises:
            ValueError: a folded network (:meth:`folded`: its file would read back as unfolded).
        """
        if self.is_folded:
            raise ValueError("save: this network is folded() (an export copy); save the network it was folded from")
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        json_path, weights_path = stem.with_suffix(".json"), stem.with_suffix(".pt")
        write_json(json_path, self.spec)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        tmp = weights_path.with_name(f".{weights_path.name}.tmp")
        torch.save(state, tmp)
        os.replace(tmp, weights_path)
        return json_path, weights_path

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], state: Mapping[str, torch.Tensor] | None = None) -> SurrogateNetwork:
        """A network built from ``spec``, with the tensors of ``state`` if given (their dtype is kept).

        Raises:
            ValueError: a malformed spec, or a state dict that does not fit it (naming the tensor).
        """
        dtype = torch.float32
        if state:
            dtype = next(iter(state.values())).dtype
        net = cls(spec, dtype=dtype)
        if state is not None:
            own = net.state_dict()
            for key, value in own.items():
                if key not in state:
                    raise ValueError(f"state: missing tensor {key!r} for this spec")
                if tuple(state[key].shape) != tuple(value.shape):
                    raise ValueError(
                        f"state[{key!r}]: expected shape {tuple(value.shape)}, got {tuple(state[key].shape)}"
                    )
            extra = sorted(set(state) - set(own))
            if extra:
                raise ValueError(f"state: tensors {extra} are not part of this spec's network")
            net.load_state_dict(dict(state))
        return net

    @classmethod
    def load(cls, stem: str | os.PathLike) -> SurrogateNetwork:
        """Read a network written by :meth:`save` (``<stem>.json`` and ``<stem>.pt``; ``stem`` may name
        either file).

        Raises:
            FileNotFoundError: a file is missing.
            ValueError: not a surrogate spec, or weights that do not fit it.
        """
        stem = Path(stem)
        if stem.suffix in (".json", ".pt"):
            stem = stem.with_suffix("")
        json_path, weights_path = stem.with_suffix(".json"), stem.with_suffix(".pt")
        try:
            spec = json.loads(json_path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{json_path}: not a JSON surrogate spec ({e})") from None
        try:
            state = torch.load(weights_path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as e:  # truncated or not a torch file
            raise ValueError(f"{weights_path}: not a readable weights file ({type(e).__name__}: {e})") from None
        if not isinstance(state, Mapping):
            raise ValueError(f"{weights_path}: expected a dict of tensors, got {type(state).__name__}")
        net = cls.from_spec(spec, state)
        net.eval()
        return net


def inputs_in_range(spec: Mapping[str, Any], inputs: torch.Tensor, margin: float = 0.0):
    """Rows of ``inputs`` inside ``spec["training_ranges"]`` (see :meth:`SurrogateNetwork.in_range`).

    Returns:
        ``(B,)`` bool mask, and per row ``""`` or why it is outside (the first input out of range).

    Raises:
        ValueError: ``inputs`` of the wrong width, or a spec without ``training_ranges``.
    """
    names = list(spec["input_names"])
    if inputs.ndim != 2 or inputs.shape[1] != len(names):
        raise ValueError(f"inputs: expected shape (B, {len(names)}), got {tuple(inputs.shape)}")
    ranges = spec.get("training_ranges")
    if not ranges:
        raise ValueError("spec.training_ranges: absent (set by SurrogateNetwork.set_normalisation)")
    x = inputs.to(torch.float64)
    lo = torch.tensor(ranges["min"], dtype=torch.float64)
    hi = torch.tensor(ranges["max"], dtype=torch.float64)
    width = hi - lo
    slack = margin * width + 1e-9 * torch.clamp(torch.maximum(lo.abs(), hi.abs()), min=1.0)
    outside = (x < lo - slack) | (x > hi + slack) | ~torch.isfinite(x)
    ok = ~outside.any(dim=1)
    reasons = [""] * x.shape[0]
    for i in (~ok).nonzero().squeeze(1).tolist():  # only the flagged rows, for the message
        j = int(outside[i].nonzero()[0])
        bounds = f"[{float(lo[j]):.6g}, {float(hi[j]):.6g}]"
        reasons[i] = f"{names[j]}={float(x[i, j]):.6g} outside the training range {bounds}"
    return ok, reasons


def make_spec(
    transcription: te.Transcription,
    varying_parameters: Sequence[str] = (),
    *,
    hidden: Sequence[int] = (64, 64),
    activation: str = "tanh",
    predicts_multipliers: bool = False,
    hypotheses: int = 1,
    predicts_effort: bool = False,
) -> dict[str, Any]:
    """The spec of a surrogate for ``transcription`` (its model, coordinates, layout and record).

    Args:
        transcription: the transcription whose coefficients the network predicts.
        varying_parameters: model parameters that are inputs (those the training distribution varies).
        hidden: hidden layer widths.
        activation: ``"tanh"`` or ``"sigmoid"``.
        predicts_multipliers: add a head for the ``(B, m)`` multipliers.
        hypotheses: ``K``, coefficient vectors per problem (``K > 1`` needs ``predicts_effort``).
        predicts_effort: add a value head (a predicted effort per hypothesis).

    Returns:
        A JSON-able spec (without ``training_ranges`` and ``validation``, which training adds); format
        version 1 for one hypothesis without a value head (today's files), else 2 with ``hypotheses``
        and ``predicts_effort``.

    Raises:
        ValueError: an unknown parameter name, and what :func:`check_spec` rejects.
    """
    model = transcription.model
    unknown = [p for p in varying_parameters if p not in model.parameters]
    if unknown:
        raise ValueError(
            f"varying_parameters: unknown names {unknown} for {type(model).__name__}; expected some of "
            f"{list(model.parameters)}"
        )
    varying = [p for p in model.parameters if p in varying_parameters]  # the model's order
    described, layout = model.describe(), transcription.layout
    spec = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION if (hypotheses == 1 and not predicts_effort) else 2,
        "model": {"class": described["class"], "parameters": described["parameters"]},
        "coordinates": {"passive": list(layout.passive), "active": list(layout.active)},
        "varying_parameters": varying,
        "input_names": input_names_for(model.coordinates, varying),
        "n_variables": layout.n_variables,
        "n_constraints": layout.n_constraints,
        "N_a": layout.n_active_modes,
        "N_p": layout.n_passive_modes,
        "transcription": transcription.record(),
        "hidden": [int(h) for h in hidden],
        "activation": activation,
        "predicts_multipliers": bool(predicts_multipliers),
        "version": {"surrogate": _VERSION, "torch_effort": __version__, "torch": torch.__version__},
    }
    if spec["format_version"] == 2:
        spec["hypotheses"], spec["predicts_effort"] = hypotheses, bool(predicts_effort)
    check_spec(spec)
    return spec


def family_of(spec: Mapping[str, Any]) -> tuple[te.LagrangianModel, te.Transcription, te.ProblemDistribution, int]:
    """The family a trained surrogate's spec describes: its model, its transcription, the distribution
    of its training problems and the labels' iteration cap (the solver's default, 1000, where the
    dataset record has none): what the measurement scripts draw held-out problems from and solve with.

    Raises:
        KeyError: a spec without a training record (``spec["training"]["dataset"]``).
    """
    model = te.models.from_record(spec["model"])
    transcription = te.Transcription.from_record(model, spec["transcription"])
    dataset = spec["training"]["dataset"]
    distribution = te.ProblemDistribution.from_dict(model, dataset["distribution"])
    return model, transcription, distribution, int(dataset.get("max_iterations") or 1000)
