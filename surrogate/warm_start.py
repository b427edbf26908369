"""Surrogate warm starts for ``te.solve(..., warm_start=...)``: an ONNX file or a torch module.

Both follow the :class:`torch_effort.warm_start.WarmStarter` protocol, ``(transcription, problems)
-> WarmStart``. Per element the raw inputs (:func:`surrogate.network.problem_inputs`) are checked
against the surrogate's training ranges (widened by ``margin`` times each range's width); an element
outside them, or whose fixed model parameters differ from those the surrogate was trained with,
starts cold, and ``WarmStart.reasons`` (``Solution.warm_start_notes``) says why. A surrogate for
another model, other coordinate names, another ``N_a``/``N_p`` or another transcription is refused
with a ``ValueError`` naming the field, before any prediction.

Example::

    warm = surrogate.OnnxWarmStart("surrogate/artifacts/toy2.onnx")
    solution = te.solve(transcription, problems, warm_start=warm)
    solution.warm_started        # (B,) bool
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

import torch_effort as te
from surrogate.network import SurrogateNetwork, check_spec, inputs_in_range, problem_inputs
from torch_effort.datasets.exchange import solver_from_record
from torch_effort.io import jsonable
from torch_effort.transcription import compare_records
from torch_effort.warm_start import WarmStart

__all__ = ["SurrogateWarmStart", "TorchWarmStart", "OnnxWarmStart", "check_compatible", "SPEC_METADATA_KEY"]

SPEC_METADATA_KEY = "torch_effort.spec"
"""The ONNX ``metadata_props`` key whose value is the surrogate's spec as JSON."""

# transcription fields that do not change the coefficients a surrogate predicts
_NOT_LAYOUT = ("dtype",)


def check_compatible(spec: Mapping[str, Any], transcription: te.Transcription) -> None:
    """Refuse a surrogate that was not trained for ``transcription``.

    Compares, in this order: the model class, its fixed parameters (those not among the surrogate's
    inputs), the passive and active coordinate names, ``N_a``, ``N_p``, ``n_variables``,
    ``n_constraints`` and the transcription record (basis, quadrature, constraints, power, effort
    rate, joint limits; not the dtype; :func:`torch_effort.transcription.compare_records`).

    Raises:
        ValueError: naming the first mismatching field with both values.
    """
    model = transcription.model

    def refuse(name: str, trained: Any, here: Any) -> None:
        raise ValueError(
            f"surrogate: {name} differs: the surrogate was trained with {trained!r}, the transcription has {here!r}"
        )

    if spec["model"]["class"] != type(model).__name__:
        refuse("model", spec["model"]["class"], type(model).__name__)
    varying = set(spec.get("varying_parameters", []))
    trained_params = {k: v for k, v in dict(spec["model"].get("parameters", {})).items() if k not in varying}
    here_params = {k: v for k, v in jsonable(dict(model.parameters)).items() if k not in varying}
    if trained_params != here_params:
        refuse("model.parameters", trained_params, here_params)
    coords = spec["coordinates"]
    if list(coords["passive"]) != list(model.passive):
        refuse("coordinates.passive", list(coords["passive"]), list(model.passive))
    if list(coords["active"]) != list(model.active):
        refuse("coordinates.active", list(coords["active"]), list(model.active))
    layout = transcription.layout
    for key, here in (
        ("N_a", layout.n_active_modes),
        ("N_p", layout.n_passive_modes),
        ("n_variables", layout.n_variables),
        ("n_constraints", layout.n_constraints),
    ):
        if spec[key] != here:
            refuse(key, spec[key], here)
    diff = compare_records(
        spec["transcription"],
        transcription.record(),
        saved_name="the surrogate",
        current_name="the transcription",
        ignore=_NOT_LAYOUT,
    )
    if diff:
        raise ValueError(f"surrogate: transcription differs at {diff[0]}")


class SurrogateWarmStart:
    """The shared part of the surrogate warm starts: checks, inputs, training ranges.

    Subclasses implement :meth:`predict` (``(B, F)`` float32 inputs -> coefficients, multipliers or
    ``None``).

    Args:
        spec: the surrogate's spec (:class:`surrogate.network.SurrogateNetwork`).
        margin: widen each training range by this share of its width before flagging an input.

    Raises:
        ValueError: a malformed spec, a spec without training ranges, a negative margin.
    """

    def __init__(self, spec: Mapping[str, Any], *, margin: float = 0.0) -> None:
        check_spec(spec)
        if not spec.get("training_ranges"):
            raise ValueError(
                "spec.training_ranges: absent; a surrogate needs them to flag inputs it was not trained on"
            )
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin: expected a finite number >= 0, got {margin!r}")
        self.spec = dict(spec)
        self.margin = float(margin)

    def predict(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:  # pragma: no cover
        raise NotImplementedError

    kind = "surrogate"

    def fingerprint(self) -> str:  # pragma: no cover - every subclass has one
        """The sha256 (hex) of what makes the predictions: see the subclasses."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """The record of this warm start in a dataset manifest (``te.datasets.generate(warm_start=...)``,
        and :class:`surrogate.hypotheses.HypothesisStart`'s): ``{"kind", "model", "input_names",
        "hypotheses", "margin", "sha256"}``. The sha256 (:meth:`fingerprint`) tells one network from
        another, so a folder generated with one refuses to resume with another; no path is recorded."""
        return {
            "kind": self.kind,
            "model": self.spec["model"]["class"],
            "input_names": list(self.spec["input_names"]),
            "hypotheses": int(self.spec.get("hypotheses", 1)),
            "margin": self.margin,
            "sha256": self.fingerprint(),
        }

    def labels_solver(self, dtype: torch.dtype | None = None) -> te.Solver:
        """The :class:`~torch_effort.Solver` the surrogate's training labels were solved with.

        Solving with it (``te.solve(..., warm_start=warm, solver=warm.labels_solver())``, or
        ``solver=`` of :func:`surrogate.hypotheses.solve_hypotheses`) gives the statuses and the
        iteration cap the labels had: on the many-minima families a dense bound
        (``max_dense_residual``) that makes a point obeying Newton only at the nodes ``UNRESOLVED``,
        and the cap that bounds a batch's cost. The record is the dataset manifest's
        ``config.solver`` (every field, nested method options too), kept by training in
        ``spec["training"]["dataset"]["solver"]``.

        Args:
            dtype: the tolerances' dtype (:meth:`torch_effort.Solver.for_dtype`) under the recorded
                fields; default the surrogate's transcription dtype.

        Raises:
            ValueError: a spec without the record: not trained by :func:`surrogate.train.train`, or
                trained before the record was kept (it may record ``max_iterations`` alone, which is
                not the whole solver: pass ``solver=`` yourself).
        """
        dataset = (self.spec.get("training") or {}).get("dataset") or {}
        record = dataset.get("solver")
        if not isinstance(record, Mapping):
            cap = dataset.get("max_iterations")
            known = "" if cap is None else f" (it records max_iterations={cap} only)"
            raise ValueError(
                "spec.training.dataset.solver: absent: this surrogate does not record the solver of its labels"
                f"{known}; pass solver=te.Solver(...) yourself (docs/families.md gives the checked-in surrogates')"
            )
        if dtype is None:
            dtype = getattr(torch, str(self.spec["transcription"].get("dtype", "float64")))
        return solver_from_record(record, dtype)

    def predict_hypotheses(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, F)`` raw inputs -> ``(B, K, n)`` every hypothesis and ``(B, K)`` predicted efforts
        (``None`` without a value head); a single-hypothesis surrogate gives ``K = 1``."""
        coefficients, _ = self.predict(inputs)
        return coefficients[:, None], None

    def inputs(self, problems: te.ProblemBatch) -> torch.Tensor:
        """``(B, F)`` float32 raw inputs of ``problems`` in the surrogate's layout."""
        return problem_inputs(problems, self.spec["input_names"], torch.float32)

    def raw_inputs(self, problems: te.ProblemBatch) -> torch.Tensor:
        """``(B, F)`` float64 raw inputs of ``problems`` in the surrogate's layout."""
        return problem_inputs(problems, self.spec["input_names"], torch.float64)

    def usable(self, problems: te.ProblemBatch, raw: torch.Tensor) -> tuple[torch.Tensor, list[str]]:
        """Which problems the surrogate may start: inside the training ranges (widened by ``margin``)
        and with the fixed model parameters it was trained with.

        Returns:
            ``(B,)`` bool and per problem ``""`` or why not.
        """
        used, reasons = inputs_in_range(self.spec, raw, self.margin)
        varying = set(self.spec["varying_parameters"])
        for name, trained in dict(self.spec["model"].get("parameters", {})).items():
            if name in varying or name not in problems.parameters:
                continue
            differs = (problems.parameters[name].to(torch.float64).cpu() - float(trained)).abs() > 1e-12 * max(
                1.0, abs(float(trained))
            )
            for i in (differs & used).nonzero().squeeze(1).tolist():
                reasons[i] = (
                    f"parameters.{name}={float(problems.parameters[name][i]):.6g} differs from the trained {trained}"
                )
            used &= ~differs
        return used, reasons

    def __call__(self, transcription: te.Transcription, problems: te.ProblemBatch) -> WarmStart:
        """Predicted starts for ``problems`` (with several hypotheses, the one of lowest predicted
        effort; :class:`surrogate.hypotheses.HypothesisStart` solves them all); elements outside the
        training ranges start cold.

        Raises:
            ValueError: a transcription the surrogate was not trained for (:func:`check_compatible`).
        """
        check_compatible(self.spec, transcription)
        raw = self.raw_inputs(problems)
        used, reasons = self.usable(problems, raw)
        coefficients, multipliers = self.predict(raw.to(torch.float32))
        coefficients = coefficients.to(transcription.dtype)
        finite = torch.isfinite(coefficients).all(dim=1)
        if multipliers is not None:
            multipliers = multipliers.to(transcription.dtype)
            finite &= torch.isfinite(multipliers).all(dim=1)
        for i in (used & ~finite).nonzero().squeeze(1).tolist():
            reasons[i] = "the surrogate's prediction is not finite"
        used = used & finite
        device = transcription.device
        return WarmStart(
            coefficients.to(device),
            multipliers.to(device) if multipliers is not None else None,
            used.to(device),
            reasons,
        )


class TorchWarmStart(SurrogateWarmStart):
    """A warm start from a :class:`~surrogate.network.SurrogateNetwork` in this process.

    Args:
        network: the trained network (its ``spec`` must have training ranges).
        margin: see :class:`SurrogateWarmStart`.
    """

    def __init__(self, network: SurrogateNetwork, *, margin: float = 0.0) -> None:
        if not isinstance(network, SurrogateNetwork):
            raise ValueError(f"network: expected a SurrogateNetwork, got {type(network).__name__}")
        super().__init__(network.spec, margin=margin)
        self.network = network.eval()

    kind = "torch_surrogate"

    def fingerprint(self) -> str:
        """sha256 of the network's spec (canonical JSON) and of every tensor of its state dict (name,
        dtype, shape and bytes, in order): the same for the same weights in any process or file."""
        digest = hashlib.sha256(json.dumps(jsonable(self.network.spec), sort_keys=True).encode())
        for name, tensor in self.network.state_dict().items():
            t = tensor.detach().cpu().contiguous()
            digest.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
            digest.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        return digest.hexdigest()

    @classmethod
    def load(cls, stem: str | os.PathLike, *, margin: float = 0.0) -> TorchWarmStart:
        """From the files of :meth:`SurrogateNetwork.save` (``<stem>.json``, ``<stem>.pt``)."""
        return cls(SurrogateNetwork.load(stem), margin=margin)

    @torch.no_grad()
    def predict(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, F)`` raw inputs -> ``(B, n)`` coefficients and ``(B, m)`` multipliers or ``None``."""
        dtype = next(self.network.parameters()).dtype
        return self.network.predict(inputs.to(dtype))

    @torch.no_grad()
    def predict_hypotheses(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """See :meth:`SurrogateWarmStart.predict_hypotheses`."""
        dtype = next(self.network.parameters()).dtype
        return self.network.hypotheses(inputs.to(dtype))


class OnnxWarmStart(SurrogateWarmStart):
    """A warm start from an exported ONNX surrogate, run with onnxruntime on the CPU.

    The spec is read from the file's ``metadata_props`` (:data:`SPEC_METADATA_KEY`), or else from the
    JSON sidecar ``<path>.json`` (its ``spec`` field).

    Args:
        path: the ``.onnx`` file (:func:`surrogate.export.export_onnx`).
        intra_op_num_threads: onnxruntime's threads within an operator (default 1).
        margin: see :class:`SurrogateWarmStart`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a file that is not a loadable ONNX model (truncated, another format), one without a
            surrogate spec, or with inputs/outputs that do not fit the spec.
        ImportError: onnxruntime is not installed (the ``surrogate`` extra).
    """

    def __init__(self, path: str | os.PathLike, *, intra_op_num_threads: int = 1, margin: float = 0.0) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:  # pragma: no cover - in the surrogate extra
            raise ImportError("OnnxWarmStart needs onnxruntime: pip install 'torch-effort[surrogate]'") from e
        if (
            isinstance(intra_op_num_threads, bool)
            or not isinstance(intra_op_num_threads, int)
            or intra_op_num_threads < 0
        ):
            raise ValueError(
                "intra_op_num_threads: expected an integer >= 0 (0: onnxruntime's default), "
                f"got {intra_op_num_threads!r}"
            )
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such ONNX surrogate file")
        options = ort.SessionOptions()
        options.intra_op_num_threads = intra_op_num_threads
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types for a bad file
            raise ValueError(
                f"{path}: not a loadable ONNX model (truncated, or another format?): {type(e).__name__}: {e}"
            ) from None
        spec = self._read_spec(path, session)
        super().__init__(spec, margin=margin)
        self.path = path
        self._sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        self.session = session
        inputs = session.get_inputs()
        if len(inputs) != 1:
            raise ValueError(f"{path}: expected one input (batch, n_inputs), got {[i.name for i in inputs]}")
        self._input = inputs[0].name
        width = inputs[0].shape[1] if len(inputs[0].shape) == 2 else None
        if width != len(self.spec["input_names"]):
            raise ValueError(
                f"{path}: input {self._input!r} has shape {inputs[0].shape}, "
                f"expected (batch, {len(self.spec['input_names'])})"
            )
        names = [o.name for o in session.get_outputs()]
        K = int(self.spec.get("hypotheses", 1))
        self._hypotheses = ["hypotheses", "effort"] if {"hypotheses", "effort"} <= set(names) else None
        if K > 1 and self._hypotheses is None:
            raise ValueError(
                f"{path}: a surrogate of {K} hypotheses needs the outputs 'hypotheses' and 'effort', got {names}"
            )
        if self._hypotheses is not None:
            shape = next(o.shape for o in session.get_outputs() if o.name == "hypotheses")
            if len(shape) != 3 or shape[1] != K:
                raise ValueError(f"{path}: output 'hypotheses' has shape {shape}, expected (batch, {K}, n) (K = {K})")
        self._outputs = ["coefficients"] if "coefficients" in names else names[:1]
        if self.spec["predicts_multipliers"] and "multipliers" in names:
            self._outputs.append("multipliers")

    kind = "onnx_surrogate"

    def fingerprint(self) -> str:
        """sha256 of the ONNX file's bytes (read when the warm start was made; the file's sidecar gives
        the same figure, ``sha256``)."""
        return self._sha256

    @staticmethod
    def _read_spec(path: Path, session) -> dict[str, Any]:
        meta = session.get_modelmeta().custom_metadata_map
        text = meta.get(SPEC_METADATA_KEY)
        where = f"{path} metadata_props[{SPEC_METADATA_KEY!r}]"
        if text is None:
            sidecar = path.with_name(path.name + ".json")
            if not sidecar.is_file():
                raise ValueError(
                    f"{path}: no surrogate spec (neither metadata_props[{SPEC_METADATA_KEY!r}] "
                    f"nor a sidecar {sidecar.name})"
                )
            where = str(sidecar)
            text = sidecar.read_text()
        try:
            record = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"{where}: not JSON ({e})") from None
        spec = record.get("spec", record) if isinstance(record, dict) and "format" not in record else record
        try:
            check_spec(spec)
        except ValueError as e:
            raise ValueError(f"{where}: not a surrogate spec ({e})") from None
        return spec

    def predict(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(B, F)`` raw inputs -> ``(B, n)`` coefficients and ``(B, m)`` multipliers or ``None``."""
        x = inputs.detach().to(torch.float32).cpu().numpy()
        out = self.session.run(self._outputs, {self._input: x})
        coefficients = torch.from_numpy(out[0])
        multipliers = torch.from_numpy(out[1]) if len(out) > 1 else None
        return coefficients, multipliers

    def predict_hypotheses(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """See :meth:`SurrogateWarmStart.predict_hypotheses` (the outputs ``hypotheses`` and ``effort``)."""
        if self._hypotheses is None:
            return super().predict_hypotheses(inputs)
        x = inputs.detach().to(torch.float32).cpu().numpy()
        coefficients, effort = self.session.run(self._hypotheses, {self._input: x})
        return torch.from_numpy(coefficients), torch.from_numpy(effort)
