"""ONNX export of a surrogate for game engines: the coefficient graph and the pose graph.

:func:`export_onnx` writes a surrogate network (raw problem inputs -> coefficients,
:mod:`surrogate.network`) as one ONNX file that Unity's Inference Engine (formerly Sentis), Unreal's
NNE, onnxruntime (native, Node.js, web) and tract load; :func:`export_pose_onnx` writes the pose graph
(:class:`surrogate.pose.PoseGraph`: problem inputs and frame times -> positions and velocities).

What every file is (checked before it is written; docs/surrogate-engines.md for the engines):

- float32 throughout; dimension 0 of every input and output is dynamic and named ``batch`` (the
  pose graph's frame dimension is named ``frames``); inputs and outputs carry the names of
  :data:`COEFFICIENT_INPUTS`/:data:`COEFFICIENT_OUTPUTS` and :data:`POSE_INPUTS`/:data:`POSE_OUTPUTS`;
- one file: the weights are inside it (no external ``.data`` file);
- opset 15 by default (Unity's Inference Engine reads opsets 7-15 and recommends 15), any of
  :data:`SUPPORTED_OPSETS` on request; IR version the lowest that the opset allows (8 for opsets
  15-17), since the exporter writes IR 10, which older runtimes refuse;
- only operators of :data:`ALLOWED_OPERATORS`, chosen from those Unity's Inference Engine lists for
  all of its backends (CPU, GPUCompute, GPUPixel); in particular no ``Einsum`` (not on GPUPixel);
- ``onnx.checker.check_model(full_check=True)`` passes (with shape inference);
- ``metadata_props`` with the surrogate's spec (:func:`metadata`), and a JSON sidecar
  ``<file>.json`` (``surrogate.onnx`` -> ``surrogate.onnx.json``) with the same record plus the
  input/output layout, the operators and the file's sha256;
- nothing else of the machine that built it: the exporter's own per-node and per-value records
  (``namespace``, ``pkg.torch.onnx.*``: stack traces naming the checkout's and the virtual
  environment's files, class paths, FX node text) and doc strings are removed, and the file is refused
  if a path of this checkout, of the Python installation or of the home folder is left in it. So the
  same network exported from two checkouts in different folders gives byte-identical files.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import logging
import os
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from surrogate.pose import PoseGraph, pose_layout

__all__ = [
    "ALLOWED_OPERATORS",
    "COEFFICIENT_INPUTS",
    "COEFFICIENT_OUTPUTS",
    "HYPOTHESIS_OUTPUTS",
    "POSE_INPUTS",
    "POSE_OUTPUTS",
    "SIDECAR_FORMAT",
    "SUPPORTED_OPSETS",
    "ExportedGraph",
    "export_onnx",
    "export_pose_onnx",
    "main",
    "metadata",
    "parse_args",
    "quiet_onnx_export",
    "sidecar_path",
    "time_graphs",
    "verify_export",
]

SUPPORTED_OPSETS = (15, 16, 17)
"""Opsets the exporter writes (Unity's Inference Engine: 7-15, 15 recommended; 17 tested too)."""

ALLOWED_OPERATORS = frozenset(
    {
        # the network: normalisation, layers, activations
        "Gemm",
        "MatMul",
        "Add",
        "Sub",
        "Mul",
        "Div",
        "Tanh",
        "Sigmoid",
        "Exp",  # the value head's predicted effort
        # the pose graph: the basis, joint limits
        "Sin",
        "Cos",
        "Sqrt",
        "Acos",
        "Clip",
        # shapes
        "Unsqueeze",
        "Squeeze",
        "Reshape",
        "Transpose",
        "Concat",
        "Identity",
        "Constant",
    }
)
"""ONNX operators an exported graph may contain, chosen from the Unity Inference Engine's
supported-operator tables (float data on its CPU, GPUCompute and GPUPixel backends); not ``Einsum``,
which GPUPixel lacks."""

COEFFICIENT_INPUTS = ("inputs",)
"""Input of the coefficient graph: ``inputs`` ``(batch, n_inputs)`` raw problem inputs."""
COEFFICIENT_OUTPUTS = ("coefficients",)
"""Output of the coefficient graph: ``coefficients`` ``(batch, n_variables)`` (plus ``multipliers``
``(batch, n_constraints)`` for a network with ``spec["predicts_multipliers"]``; for one with a value
head, ``coefficients`` is the hypothesis of lowest predicted effort, plus :data:`HYPOTHESIS_OUTPUTS`)."""
HYPOTHESIS_OUTPUTS = ("hypotheses", "effort")
"""Extra outputs of a value-head network's coefficient graph: ``hypotheses`` ``(batch, K, n_variables)``
and ``effort`` ``(batch, K)``, the predicted effort of each (``K`` is ``torch_effort.hypotheses``)."""
POSE_INPUTS = ("inputs", "times")
"""Inputs of the pose graph: ``inputs`` ``(batch, n_inputs)``, ``times`` ``(batch, frames)``."""
POSE_OUTPUTS = ("position", "velocity")
"""Outputs of the pose graph: ``position``, ``velocity`` ``(batch, frames, n_coordinates)``."""

SIDECAR_FORMAT = "torch-effort-surrogate-onnx"
_PRODUCER = "torch-effort surrogate.export"


@dataclass(frozen=True)
class ExportedGraph:
    """What :func:`export_onnx` / :func:`export_pose_onnx` wrote.

    Attributes:
        path: the ONNX file.
        sidecar: its JSON sidecar (:func:`sidecar_path`).
        opset: the default-domain opset.
        ir_version: the file's IR version.
        operators: the operator types in the graph, sorted.
        size_bytes: the file's size.
        sha256: the file's sha256 (hex).
    """

    path: Path
    sidecar: Path
    opset: int
    ir_version: int
    operators: tuple[str, ...]
    size_bytes: int
    sha256: str


def sidecar_path(path: str | os.PathLike) -> Path:
    """The JSON sidecar of an ONNX file: ``<path>.json`` (``a/toy2.onnx`` -> ``a/toy2.onnx.json``)."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def metadata(spec: Mapping[str, Any], graph: str) -> dict[str, str]:
    """The ``metadata_props`` of an exported graph: string keys and values (JSON for structures).

    Args:
        spec: the surrogate's spec (:func:`surrogate.network.make_spec`, plus ``training_ranges`` and
            ``validation`` after training).
        graph: ``"coefficients"`` or ``"pose"``.

    Returns:
        ``torch_effort.graph`` (the graph kind), ``torch_effort.model`` (model class),
        ``torch_effort.coordinates`` (Q order), ``torch_effort.passive``, ``torch_effort.active``,
        ``torch_effort.parameters`` (the varying parameters, as inputs), ``torch_effort.input_names``,
        ``torch_effort.N_a``, ``torch_effort.N_p``, ``torch_effort.n_variables``,
        ``torch_effort.transcription`` (the record of :mod:`torch_effort.datasets`: rule, constraints,
        power, effort rate, joint limits), ``torch_effort.training_ranges`` (``{"min": [...],
        "max": [...]}`` per input), ``torch_effort.validation``, ``torch_effort.version``,
        ``torch_effort.time_unit`` and ``torch_effort.spec`` (the whole spec).

    Raises:
        ValueError: ``graph`` not one of the two kinds, or a spec without ``coordinates`` or ``input_names``.
    """
    if graph not in ("coefficients", "pose"):
        raise ValueError(f"graph: expected 'coefficients' or 'pose', got {graph!r}")
    for key in ("coordinates", "input_names"):
        if key not in spec:
            raise ValueError(f"spec: missing field {key!r}")
    coordinates = spec["coordinates"]
    passive, active = list(coordinates.get("passive", [])), list(coordinates.get("active", []))
    model = spec.get("model")
    model_name = model.get("class") if isinstance(model, Mapping) else model
    fields: dict[str, Any] = {
        "graph": graph,
        "model": model_name,
        "coordinates": passive + active,
        "passive": passive,
        "active": active,
        "parameters": list(spec.get("varying_parameters", [])),
        "input_names": list(spec["input_names"]),
        "N_a": spec.get("N_a"),
        "N_p": spec.get("N_p"),
        "n_variables": spec.get("n_variables"),
        "transcription": spec.get("transcription"),
        "training_ranges": spec.get("training_ranges"),
        "validation": spec.get("validation"),
        "version": spec.get("version"),
        "time_unit": "the model's time unit; times are measured from the start of the motion (t - t0)",
        "spec": dict(spec),
    }
    if spec.get("format_version") == 2:  # several hypotheses and a value head (no key in older files)
        fields["hypotheses"] = int(spec.get("hypotheses", 1))
    return {
        f"torch_effort.{key}": value if isinstance(value, str) else json.dumps(value, allow_nan=False)
        for key, value in fields.items()
    }


class _Coefficients(torch.nn.Module):
    """The network's coefficients (and multipliers) as named outputs of a float32 graph."""

    def __init__(self, network: torch.nn.Module, multipliers: bool) -> None:
        super().__init__()
        self.network = network
        self.multipliers = multipliers

    def forward(self, inputs: torch.Tensor):
        if getattr(self.network, "predicts_effort", False):
            chosen, _, hypotheses, effort = self.network.predicted(inputs)
            return chosen, hypotheses, effort
        if self.multipliers:
            return self.network.predict(inputs)
        return self.network(inputs)


def _spec_of(network: torch.nn.Module) -> dict[str, Any]:
    spec = getattr(network, "spec", None)
    if not isinstance(spec, Mapping):
        raise ValueError(
            f"network.spec: expected a dict describing the surrogate (surrogate.network.make_spec), "
            f"got {type(spec).__name__}"
        )
    if "input_names" not in spec:
        raise ValueError("network.spec: missing field 'input_names'")
    return json.loads(json.dumps(spec))  # a JSON-able copy (raises on anything else)


def _version(spec: Mapping[str, Any]) -> str:
    """The surrogate package's version in a spec (``spec["version"]["surrogate"]``), else ``""``."""
    version = spec.get("version")
    return str(version.get("surrogate", "")) if isinstance(version, Mapping) else str(version or "")


def _check_opset(opset: int) -> int:
    if isinstance(opset, bool) or not isinstance(opset, int) or opset not in SUPPORTED_OPSETS:
        raise ValueError(f"opset: expected one of {SUPPORTED_OPSETS}, got {opset!r}")
    return opset


def _example_inputs(spec: Mapping[str, Any], batch: int) -> torch.Tensor:
    """``(batch, n_inputs)`` float32 inputs inside the training ranges (their midpoints), for tracing."""
    n = len(spec["input_names"])
    ranges = spec.get("training_ranges") or {}
    if ranges.get("min") is not None and ranges.get("max") is not None:
        mid = (torch.tensor(ranges["min"], dtype=torch.float64) + torch.tensor(ranges["max"], dtype=torch.float64)) / 2
    else:
        mid = torch.ones(n, dtype=torch.float64)
    return mid.to(torch.float32).expand(batch, n).clone()


def quiet_onnx_export(module, args, input_names, output_names, dynamic_shapes, opset):
    """``torch.onnx.export`` (the dynamo exporter) to an in-memory ``ModelProto``, quietly.

    The exporter logs that it builds opset 18 and converts down, and torch's pytree warns about a
    deprecated spec class inside the exporter itself; neither is about this graph, so both are
    silenced here (the conversion is checked below: the opset actually written is verified), as is
    its note that an axis shared by two inputs is named once (the names are checked too).
    """
    loggers = [logging.getLogger(name) for name in ("torch.onnx", "torch.export", "onnxscript")]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*LeafSpec.*", category=FutureWarning)
            warnings.filterwarnings("ignore", message=r".*LeafSpec.*", category=DeprecationWarning)
            # two inputs sharing the batch Dim: the exporter notes that it names the axis once
            warnings.filterwarnings("ignore", message=r"# The axis name: .* will not be used", category=UserWarning)
            program = torch.onnx.export(
                module,
                args,
                input_names=list(input_names),
                output_names=list(output_names),
                dynamic_shapes=dynamic_shapes,
                opset_version=opset,
                dynamo=True,
                external_data=False,
                optimize=True,
                verbose=False,
            )
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)
    return program.model_proto


def _finish(model, *, opset: int, props: Mapping[str, str], doc: str, version: str):
    """Lower the IR version, drop unused functions, set names and metadata, check the graph."""
    import onnx

    opsets = {entry.domain or "": entry.version for entry in model.opset_import}
    if opsets.get("", None) != opset:
        raise RuntimeError(f"the exporter wrote opset {opsets.get('')}, not the requested {opset} (opsets {opsets})")
    used_domains = {node.domain or "" for node in model.graph.node}
    if used_domains - {""}:
        raise RuntimeError(f"the exported graph uses operators outside the ONNX domain: {sorted(used_domains - {''})}")
    del model.functions[:]  # library functions the optimiser inlined (none is called)
    keep = [entry for entry in model.opset_import if (entry.domain or "") == ""]
    del model.opset_import[:]
    model.opset_import.extend(keep)
    model.ir_version = onnx.helper.find_min_ir_version_for(list(model.opset_import))
    model.producer_name = _PRODUCER
    model.producer_version = version
    model.doc_string = doc
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    _strip_builder_records(model)
    operators = sorted({node.op_type for node in model.graph.node})
    outside = [op for op in operators if op not in ALLOWED_OPERATORS]
    if outside:
        raise RuntimeError(
            f"the exported graph uses operators {outside} outside ALLOWED_OPERATORS (those every backend of "
            f"Unity's Inference Engine runs: {sorted(ALLOWED_OPERATORS)})"
        )
    for value in list(model.graph.input) + list(model.graph.output):
        kind = value.type.tensor_type.elem_type
        if kind != onnx.TensorProto.FLOAT:
            name = onnx.TensorProto.DataType.Name(kind)
            raise RuntimeError(f"graph value {value.name!r}: expected float32, got {name}")
        dims = value.type.tensor_type.shape.dim
        if not dims or dims[0].dim_param != "batch":
            raise RuntimeError(f"graph value {value.name!r}: expected a dynamic first axis named 'batch', got {dims}")
    onnx.checker.check_model(model, full_check=True)
    _refuse_builder_paths(model.SerializeToString())
    return model, operators


def _strip_builder_records(model) -> None:
    """Remove what the exporter records of the machine and the Python process that built the graph:
    ``metadata_props`` and doc strings of the graph, its nodes, values and initializers (stack traces
    with absolute paths, class paths, FX node text, torch.export signatures). The model's own
    ``metadata_props`` (:func:`metadata`, set by :func:`_finish`) are kept."""
    graph = model.graph
    for item in [graph, *graph.node, *graph.input, *graph.output, *graph.value_info, *graph.initializer]:
        item.ClearField("doc_string")  # absent, not an empty string (which would still be written)
        item.ClearField("metadata_props")


def _builder_paths() -> list[str]:
    """Absolute folders whose names must not appear in an exported file: this checkout, the Python
    installation and environment, the home folder."""
    import site

    folders = {Path(__file__).resolve().parents[1], Path(sys.prefix), Path(sys.base_prefix), Path.home()}
    for extra in (*site.getsitepackages(), site.getusersitepackages()):
        folders.add(Path(extra))
    return sorted({str(f) for f in folders if len(f.parts) > 2})  # not "/" or "/usr"-like roots alone


def _refuse_builder_paths(data: bytes) -> None:
    """Raise if the serialised file names a folder of :func:`_builder_paths` (or holds a stack trace)."""
    found = [path for path in _builder_paths() if path.encode() in data]
    if b'File "' in data:
        found.append('File "... (a stack trace)')
    if found:
        raise RuntimeError(
            f"the exported graph still names {found}: the exporter recorded something of this machine that "
            "_strip_builder_records does not remove"
        )


def _layout(values, names_by_axis: Mapping[str, Sequence[str]] | None = None) -> list[dict[str, Any]]:
    out = []
    for value in values:
        dims = [d.dim_param if d.dim_param else int(d.dim_value) for d in value.type.tensor_type.shape.dim]
        entry = {"name": value.name, "shape": dims, "dtype": "float32"}
        if names_by_axis and value.name in names_by_axis:
            entry["last_axis"] = list(names_by_axis[value.name])
        out.append(entry)
    return out


def _write(model, path: Path, record: dict[str, Any], operators: Sequence[str], opset: int) -> ExportedGraph:
    from torch_effort.io import write_atomic, write_json

    data = model.SerializeToString()
    write_atomic(path, data)
    digest = hashlib.sha256(data).hexdigest()
    side = sidecar_path(path)
    record = {
        "format": SIDECAR_FORMAT,
        "file": path.name,
        "sha256": digest,
        "size_bytes": len(data),
        "opset": opset,
        "ir_version": int(model.ir_version),
        "operators": list(operators),
        **record,
    }
    write_json(side, record)
    return ExportedGraph(path, side, opset, int(model.ir_version), tuple(operators), len(data), digest)


def _export_copy(network: torch.nn.Module) -> torch.nn.Module:
    """The float32 copy an export traces: a :class:`~surrogate.network.SurrogateNetwork` folded
    (its scalings inside the first and last layers' weights: 3 fewer nodes), another module as
    it is."""
    folded = getattr(network, "folded", None)
    module = folded(torch.float32) if callable(folded) else copy.deepcopy(network).to(torch.float32)
    return module.eval()


def export_onnx(network: torch.nn.Module, path: str | os.PathLike, *, opset: int = 15) -> ExportedGraph:
    """Write a surrogate network as one engine-ready ONNX file, with its JSON sidecar.

    Args:
        network: raw inputs ``(B, n_inputs)`` -> coefficients ``(B, n_variables)``, with a ``spec``
            dict (:class:`surrogate.network.SurrogateNetwork`); with ``spec["predicts_multipliers"]``
            its ``predict`` gives the multipliers as a second output. A float32 copy is exported; the
            network itself is not changed.
        path: the ``.onnx`` file to write (atomically); the sidecar goes to :func:`sidecar_path`.
        opset: one of :data:`SUPPORTED_OPSETS` (default 15).

    Returns:
        :class:`ExportedGraph`.

    Raises:
        ValueError: a network without a spec, an opset outside :data:`SUPPORTED_OPSETS`.
        RuntimeError: the exported graph breaks one of the rules in the module docstring (an operator
            outside :data:`ALLOWED_OPERATORS`, another opset, a non-float32 value).
        onnx.checker.ValidationError: the graph fails ``check_model(full_check=True)``.
    """
    opset = _check_opset(opset)
    spec = _spec_of(network)
    module = _export_copy(network)
    multipliers = bool(spec.get("predicts_multipliers")) and hasattr(module, "predict")
    outputs = list(COEFFICIENT_OUTPUTS) + (["multipliers"] if multipliers else [])
    if spec.get("predicts_effort"):
        outputs += list(HYPOTHESIS_OUTPUTS)
    batch = torch.export.Dim("batch", min=1)
    model = quiet_onnx_export(
        _Coefficients(module, multipliers).eval(),
        (_example_inputs(spec, 3),),
        COEFFICIENT_INPUTS,
        outputs,
        {"inputs": {0: batch}},
        opset,
    )
    doc = "torch-effort surrogate: raw problem inputs (batch, n_inputs) -> basis coefficients (batch, n_variables)"
    props = metadata(spec, "coefficients")
    model, operators = _finish(model, opset=opset, props=props, doc=doc, version=_version(spec))
    record = {
        "graph": "coefficients",
        "inputs": _layout(model.graph.input, {"inputs": spec["input_names"]}),
        "outputs": _layout(model.graph.output),
        "metadata": props,
        "spec": spec,
    }
    return _write(model, Path(path), record, operators, opset)


def export_pose_onnx(
    network: torch.nn.Module, path: str | os.PathLike, *, opset: int = 15, hypotheses: bool = False
) -> ExportedGraph:
    """Write the pose graph of a surrogate (:class:`surrogate.pose.PoseGraph`) as one ONNX file.

    Inputs ``inputs`` ``(batch, n_inputs)`` (the coefficient graph's) and ``times`` ``(batch, frames)``
    (from the start of each motion); outputs ``position`` and ``velocity`` ``(batch, frames,
    n_coordinates)`` in Q order. Same rules, metadata and sidecar as :func:`export_onnx`. A network
    with a value head adds ``effort`` ``(batch,)``: the motion is that of the hypothesis of lowest
    predicted effort, and this its effort; with ``hypotheses=True`` every hypothesis instead:
    ``position``, ``velocity`` ``(batch, K, frames, n_coordinates)`` and ``effort`` ``(batch, K)``
    (the web page's interface, docs/surrogate-engines.md).

    Args:
        network: as for :func:`export_onnx`.
        path: the ``.onnx`` file to write.
        opset: one of :data:`SUPPORTED_OPSETS` (default 15).
        hypotheses: all ``K`` motions (a network with a value head only).

    Returns:
        :class:`ExportedGraph`.

    Raises:
        ValueError: as :func:`export_onnx`, and a spec without what the pose needs
            (:func:`surrogate.pose.pose_layout`).
        RuntimeError, onnx.checker.ValidationError: as :func:`export_onnx`.
    """
    opset = _check_opset(opset)
    spec = _spec_of(network)
    module = PoseGraph(_export_copy(network), spec, hypotheses=hypotheses).eval()
    inputs = _example_inputs(spec, 3)
    duration = inputs[:, module.layout["columns"]["duration"]]
    times = duration[:, None] * torch.linspace(0, 1, 5)[None, :]
    batch, frames = torch.export.Dim("batch", min=1), torch.export.Dim("frames", min=1)
    outputs = list(POSE_OUTPUTS) + (["effort"] if module.predicts_effort else [])
    model = quiet_onnx_export(
        module,
        (inputs, times),
        POSE_INPUTS,
        outputs,
        {"inputs": {0: batch}, "times": {0: batch, 1: frames}},
        opset,
    )
    doc = (
        "torch-effort surrogate pose: raw problem inputs (batch, n_inputs) and frame times (batch, frames) -> "
        "position and velocity (batch, frames, n_coordinates)"
    )
    props = metadata(spec, "pose")
    model, operators = _finish(model, opset=opset, props=props, doc=doc, version=_version(spec))
    names = module.coordinates
    record = {
        "graph": "pose",
        "inputs": _layout(model.graph.input, {"inputs": spec["input_names"]}),
        "outputs": _layout(model.graph.output, {"position": names, "velocity": names}),
        "metadata": props,
        "spec": spec,
    }
    return _write(model, Path(path), record, operators, opset)


# ---- verification ---------------------------------------------------------------------------------
def _problems_from_inputs(model, input_names: Sequence[str], inputs: torch.Tensor):
    """The float64 :class:`~torch_effort.ProblemBatch` whose surrogate inputs are ``inputs`` (t0 = 0)."""
    import torch_effort as te

    return te.ProblemBatch.from_columns(model, input_names, inputs.to(torch.float64))


def verify_export(
    network: torch.nn.Module,
    coefficient_path: str | os.PathLike,
    pose_path: str | os.PathLike,
    *,
    transcription: Any = None,
    batch: int = 16,
    frames: int = 9,
    seed: int = 0,
    hypotheses_pose_path: str | os.PathLike | None = None,
) -> dict[str, float]:
    """Run both exported files and measure them against torch and torch_effort.

    Inputs are drawn uniformly within the spec's training ranges (seeded), frame times over each
    duration with both ends; the coefficient graph's output feeds torch_effort's own evaluator
    (:meth:`torch_effort.Transcription.evaluate`, what :meth:`torch_effort.Solution.evaluate` calls) in
    float64.

    Args:
        network: the exported network (its float32 copy is the torch reference).
        coefficient_path, pose_path: the files of :func:`export_onnx` and :func:`export_pose_onnx`.
        transcription: the surrogate's transcription; default rebuilt from the spec
            (:meth:`torch_effort.Transcription.from_record`, built-in models only).
        batch, frames: problems and frames per problem.
        seed: of the draws.
        hypotheses_pose_path: for a network with a value head, its all-hypotheses pose graph
            (``export_pose_onnx(..., hypotheses=True)``), checked too.

    Returns:
        Largest differences (absolute, or relative to the output's largest magnitude where that
        exceeds 1): ``onnxruntime.<output>`` and (when the ``tract`` package is
        installed) ``tract.<output>`` against the torch modules, for ``coefficients``, ``position``,
        ``velocity``; ``reference.position``, ``reference.velocity``: the pose graph under onnxruntime
        against torch_effort in float64. With a value head also ``hypotheses``, ``effort`` (relative),
        the pose graph's ``effort`` and, with ``hypotheses_pose_path``, its outputs.

    Raises:
        ValueError: a spec without training ranges.
    """
    import numpy as np
    import onnxruntime as ort

    spec = _spec_of(network)
    ranges = spec.get("training_ranges")
    if not ranges:
        raise ValueError("network.spec.training_ranges: absent (set by training); inputs are drawn within them")
    if transcription is None:
        import torch_effort as te

        transcription = te.Transcription.from_record(te.models.from_record(spec["model"]), spec["transcription"])
    module = copy.deepcopy(network).to(torch.float32).eval()
    g = torch.Generator().manual_seed(seed)
    low = torch.tensor(ranges["min"], dtype=torch.float64)
    high = torch.tensor(ranges["max"], dtype=torch.float64)
    inputs = (low + (high - low) * torch.rand(batch, low.numel(), generator=g, dtype=torch.float64)).float()
    duration = inputs[:, spec["input_names"].index("duration")]
    fraction = torch.sort(torch.rand(batch, frames, generator=g), dim=1).values
    fraction[:, 0], fraction[:, -1] = 0.0, 1.0
    times = (fraction * duration[:, None]).to(torch.float32)
    with torch.no_grad():
        want = [module(inputs), *PoseGraph(module, spec)(inputs, times)]
    want = [w.numpy() for w in want]
    names = ("coefficients", "position", "velocity")

    def error(a, b) -> float:
        # absolute, or relative to the output's largest magnitude where that exceeds 1: float32 resolves
        # 6e-8 of a value, so a motion of velocities near 100 (toy 2 wide) differs by 1e-5 in rounding
        b = np.asarray(b, dtype=np.float64)
        scale = max(1.0, float(np.abs(b).max()))
        return float(np.abs(np.asarray(a, dtype=np.float64) - b).max()) / scale

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    paths = (coefficient_path, pose_path)
    sessions = [ort.InferenceSession(str(p), options, providers=["CPUExecutionProvider"]) for p in paths]
    got = [sessions[0].run(["coefficients"], {"inputs": inputs.numpy()})[0]]
    got += sessions[1].run(["position", "velocity"], {"inputs": inputs.numpy(), "times": times.numpy()})
    out = {f"onnxruntime.{n}": error(a, b) for n, a, b in zip(names, got, want)}
    try:
        import tract
    except ImportError:
        tract = None
    if tract is not None:
        runnable = [tract.onnx().load(str(p)).into_model().into_runnable() for p in paths]
        tracted = [runnable[0].run([inputs.numpy()])[0].to_numpy()]
        tracted += [t.to_numpy() for t in runnable[1].run([inputs.numpy(), times.numpy()])]
        out.update({f"tract.{n}": error(a, b) for n, a, b in zip(names, tracted, want)})
    problems = _problems_from_inputs(transcription.model, spec["input_names"], inputs)
    s = times.to(torch.float64) / problems.duration[:, None]
    reference = transcription.evaluate(transcription.prepare(problems), torch.as_tensor(got[0], dtype=torch.float64), s)
    out["reference.position"] = error(got[1], reference["position"].numpy())
    out["reference.velocity"] = error(got[2], reference["velocity"].numpy())
    if spec.get("predicts_effort"):
        out.update(_verify_hypotheses(module, spec, sessions, inputs, times, hypotheses_pose_path, transcription))
    return out


def _verify_hypotheses(module, spec, sessions, inputs, times, pose_path, transcription) -> dict[str, float]:
    """The value head's outputs: ``hypotheses`` (absolute) and ``effort`` (relative: efforts span
    decades) of the coefficient graph, the pose graph's ``effort``, and the all-hypotheses pose graph
    against torch and against torch_effort for every hypothesis."""
    import numpy as np
    import onnxruntime as ort

    def error(a, b, relative=False) -> float:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        scale = np.abs(b) if relative else max(1.0, float(np.abs(b).max()))  # as verify_export's
        return float((np.abs(a - b) / scale).max())

    with torch.no_grad():
        _, chosen_effort, hypotheses, effort = module.predicted(inputs)
    got = sessions[0].run(list(HYPOTHESIS_OUTPUTS), {"inputs": inputs.numpy()})
    pose_effort = sessions[1].run(["effort"], {"inputs": inputs.numpy(), "times": times.numpy()})[0]
    out = {
        "onnxruntime.hypotheses": error(got[0], hypotheses.numpy()),
        "onnxruntime.effort (relative)": error(got[1], effort.numpy(), True),
        "onnxruntime.pose effort (relative)": error(pose_effort, chosen_effort.numpy(), True),
    }
    if pose_path is None:
        return out
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    session = ort.InferenceSession(str(pose_path), options, providers=["CPUExecutionProvider"])
    position, velocity, all_effort = session.run(
        ["position", "velocity", "effort"], {"inputs": inputs.numpy(), "times": times.numpy()}
    )
    with torch.no_grad():
        want = PoseGraph(module, spec, hypotheses=True)(inputs, times)
    out["onnxruntime.hypotheses position"] = error(position, want[0].numpy())
    out["onnxruntime.hypotheses velocity"] = error(velocity, want[1].numpy())
    out["onnxruntime.hypotheses effort (relative)"] = error(all_effort, want[2].numpy(), True)
    problems = _problems_from_inputs(transcription.model, spec["input_names"], inputs)
    s = times.to(torch.float64) / problems.duration[:, None]
    prepared = transcription.prepare(problems)
    worst = 0.0
    for k in range(hypotheses.shape[1]):
        x = torch.as_tensor(got[0][:, k], dtype=torch.float64)
        reference = transcription.evaluate(prepared, x, s)
        worst = max(worst, error(position[:, k], reference["position"].numpy()))
    out["reference.hypotheses position"] = worst
    return out


# ---- command line ---------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The options of ``python -m surrogate.export`` (see :func:`main`)."""
    parser = argparse.ArgumentParser(
        prog="python -m surrogate.export",
        description="Write STEM.onnx and STEM.pose.onnx (and their sidecars) from a saved surrogate.",
    )
    parser.add_argument("stem", help="the saved surrogate: STEM.json and STEM.pt (either file may be named)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--output", help="folder for the files (default: the current folder)")
    where.add_argument("--beside", action="store_true", help="write the files beside the stem, in its folder")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace files that exist (default: refuse, naming them)"
    )
    parser.add_argument("--opset", type=int, default=15, choices=SUPPORTED_OPSETS, help="ONNX opset (default 15)")
    parser.add_argument("--verify", action="store_true", help="run the files and compare with torch and torch_effort")
    parser.add_argument("--tolerance", type=float, default=1e-5, help="largest difference --verify accepts (1e-5)")
    parser.add_argument(
        "--timing", action="store_true", help="time batch-1 onnxruntime runs on one thread (pose: 1 and 60 frames)"
    )
    return parser.parse_args(argv)


def time_graphs(
    coefficient_path, pose_path, spec: Mapping[str, Any], *, frames: Sequence[int] = (1, 60), repeats: int = 2000
):
    """Seconds per onnxruntime ``run`` of each graph for one problem (one thread, sequential execution):
    the best of 5 rounds of ``repeats`` runs (as ``timeit`` reports), after 200 warm-up runs.

    Args:
        coefficient_path, pose_path: the two files.
        spec: the surrogate's spec (the inputs are the midpoints of its training ranges).
        frames: frame counts of the pose graph's runs.
        repeats: runs per round.

    Returns:
        ``{"coefficients": seconds, "pose@<frames>": seconds, ...}``.
    """
    import time

    import numpy as np
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    inputs = _example_inputs(spec, 1).numpy()
    duration = inputs[:, spec["input_names"].index("duration")]
    runs = [("coefficients", coefficient_path, {"inputs": inputs})]
    for count in frames:
        times = (duration[:, None] * np.linspace(0, 1, count)).astype(np.float32)
        runs.append((f"pose@{count}", pose_path, {"inputs": inputs, "times": times}))
    out = {}
    for name, path, feeds in runs:
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        for _ in range(200):
            session.run(None, feeds)
        rounds = []
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(repeats):
                session.run(None, feeds)
            rounds.append((time.perf_counter() - start) / repeats)
        out[name] = min(rounds)
    return out


def _tracked(path: Path) -> bool:
    """Whether ``path`` is a file git tracks in its checkout (``False`` without git or a checkout)."""
    import subprocess

    try:
        out = subprocess.run(
            ["git", "ls-files", "--error-unmatch", path.name],
            cwd=path.parent,
            capture_output=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0


def _existing(paths: Sequence[Path]) -> list[str]:
    """The files of ``paths`` that exist, each as ``"<path>"`` or ``"<path> (tracked by git)"``."""
    return [f"{p}{' (tracked by git)' if _tracked(p) else ''}" for p in paths if p.exists()]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m surrogate.export STEM``: write ``STEM.onnx`` and ``STEM.pose.onnx`` (and sidecars)
    from a saved surrogate (``STEM.json`` + ``STEM.pt``, :meth:`SurrogateNetwork.save`).

    The files go to ``--output`` (default: the current folder), or beside the stem with ``--beside``;
    a file that exists there (a checked-in artefact, say) is never replaced without ``--overwrite``.

    Returns:
        0; 1 when the surrogate cannot be read (a missing or malformed file, named on stderr), when a
        file to write exists and ``--overwrite`` is not given (named on stderr, nothing written), or
        when ``--verify`` measures a difference above ``--tolerance``.
    """
    from surrogate.network import SurrogateNetwork

    args = parse_args(argv)
    stem = Path(args.stem)
    if stem.suffix in (".json", ".pt"):
        stem = stem.with_suffix("")
    try:
        network = SurrogateNetwork.load(stem)
    except FileNotFoundError as e:
        why = "no such file (a saved surrogate is STEM.json and STEM.pt)"
        print(f"python -m surrogate.export: {e.filename}: {why}", file=sys.stderr)
        return 1
    except ValueError as e:  # a truncated or foreign file, named in the message
        print(f"python -m surrogate.export: {e}", file=sys.stderr)
        return 1
    try:  # the pose graph's layout (Appendix A only), checked before anything is written
        pose_layout(network.spec)
    except ValueError as e:
        why = "the command writes both graphs; export_onnx(network, path) writes the coefficient graph alone"
        print(f"python -m surrogate.export: {stem}: {e}; {why}", file=sys.stderr)
        return 1
    folder = stem.parent if args.beside else Path(args.output) if args.output else Path.cwd()
    targets = [folder / f"{stem.name}.onnx", folder / f"{stem.name}.pose.onnx"]
    exist = _existing([p for t in targets for p in (t, sidecar_path(t))])
    if exist and not args.overwrite:
        print(
            f"python -m surrogate.export: {', '.join(exist)} exist; not replaced (pass --overwrite to replace them, "
            "or --output FOLDER to write elsewhere)",
            file=sys.stderr,
        )
        return 1
    folder.mkdir(parents=True, exist_ok=True)
    graphs = [
        export_onnx(network, folder / f"{stem.name}.onnx", opset=args.opset),
        export_pose_onnx(network, folder / f"{stem.name}.pose.onnx", opset=args.opset),
    ]
    if network.predicts_effort:  # every hypothesis's motion, for a page that shows them all
        path = folder / f"{stem.name}.hypotheses.pose.onnx"
        graphs.append(export_pose_onnx(network, path, opset=args.opset, hypotheses=True))
    for graph in graphs:
        print(
            f"{graph.path}: {graph.size_bytes} bytes, opset {graph.opset}, IR {graph.ir_version}, "
            f"operators {', '.join(graph.operators)}"
        )
    if args.timing:
        seconds = time_graphs(graphs[0].path, graphs[1].path, network.spec)
        timings = ", ".join(f"{name} {value * 1e6:.1f} us" for name, value in seconds.items())
        print(f"onnxruntime, one thread, batch 1 (pose@F: F frames): {timings}")
    if not args.verify:
        return 0
    errors = verify_export(
        network, graphs[0].path, graphs[1].path, hypotheses_pose_path=graphs[2].path if len(graphs) > 2 else None
    )
    worst = max(errors.values())
    for key, value in errors.items():
        print(f"  {key:<28} {value:.2e}")
    verdict = "within" if worst <= args.tolerance else "ABOVE"
    print(f"largest difference {worst:.2e}: {verdict} the tolerance {args.tolerance:g}")
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
