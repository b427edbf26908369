"""The files the web page (``web/``) loads: pose graphs, geometry graphs, sample motions, a manifest.

For each saved surrogate (``STEM.json`` + ``STEM.pt``, default the checked-in ``toy2`` and
``monkey_handstand`` of ``surrogate/artifacts``) this writes into ``web/models/``:

- ``STEM.pose.onnx`` (and its sidecar ``STEM.pose.onnx.json``): the pose graph,
  :func:`surrogate.export.export_pose_onnx` (problem inputs and frame times -> position, velocity);
- for a model with geometry (``model.points``, ``point_names``, ``point_parents``):
  ``STEM.points.onnx``, the model's ``points`` as an ONNX graph (:func:`export_points_onnx`:
  ``position`` ``(batch, frames, D)`` -> ``points`` ``(batch, frames, n_points, dim)``), so the page
  draws the body from the model's own geometry with nothing of it written in JavaScript; and
  ``STEM.glb``, the exact least-effort motion of the entry's default problem
  (:func:`torch_effort.solve` warm-started by the surrogate), written by
  :func:`torch_effort.motion.write_motion`;
- ``index.json``: the manifest the page reads (:data:`MANIFEST_FORMAT`): per surrogate its files, a
  label and the default problem (named inputs).

Everything is deterministic: a second run writes the same bytes on the same machine (the solve's
last bits may differ on another CPU; :func:`compare_folders` allows for that in the ``.glb`` only).
``tests/test_web.py`` checks that the checked-in files are what this script writes.

    python scripts/web_assets.py                      # rewrite web/models
    python scripts/web_assets.py --check              # exit 1 if web/models differs from a fresh run
    python scripts/web_assets.py --stems toy2 monkey_handstand path/to/other_surrogate
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import torch_effort as te  # noqa: E402
from surrogate import ARTIFACTS  # noqa: E402
from surrogate.data import model_from_record, transcription_from_record  # noqa: E402
from surrogate.export import export_pose_onnx, quiet_onnx_export  # noqa: E402
from surrogate.network import SurrogateNetwork, problem_inputs  # noqa: E402
from surrogate.warm_start import TorchWarmStart  # noqa: E402
from torch_effort import motion  # noqa: E402
from torch_effort.io import write_atomic, write_json  # noqa: E402

__all__ = [
    "DEFAULT_STEMS",
    "MANIFEST_FORMAT",
    "POINTS_OPSET",
    "compare_folders",
    "default_problem",
    "export_points_onnx",
    "main",
    "parse_args",
    "solve_default",
    "write_assets",
]

OUTPUT = REPO / "web" / "models"
DEFAULT_STEMS = ("monkey_handstand", "toy2", "monkey_posture")
"""The checked-in surrogates the page offers, in the selector's order (the first is shown first)."""
MANIFEST_FORMAT = "torch-effort-web-models"
POINTS_OPSET = 18
"""Opset of the geometry graph: the exporter's own (no conversion); the page's onnxruntime-web runs it.
Engines that need opset 15 use the pose graph, which is what :mod:`surrogate.export` checks."""
FPS = 30.0
"""Frames per model time unit of the sample motions (1801 frames for the T = 60 hand-stand)."""
_LABELS = {
    "monkey_handstand": "Lazy monkey, hand-stand (T 55-65)",
    "toy2": "Toy model 2, spring and masses",
    "monkey_posture": "Lazy monkey, posture to posture (T 20-60, hip within +-2.5 rad)",
}


def default_problem(stem: str, network: SurrogateNetwork) -> te.ProblemBatch:
    """The problem a page entry opens with: the paper's for the checked-in surrogates, else the
    middle of every training range.

    Args:
        stem: the surrogate's file stem (``toy2``, ``monkey_handstand``, ...).
        network: the surrogate (its spec gives the model and the training ranges).

    Returns:
        A one-problem float64 :class:`~torch_effort.ProblemBatch` (``t0 = 0``).

    Raises:
        ValueError: a spec without training ranges (for a surrogate other than the two checked in).
    """
    spec = network.spec
    model = model_from_record(spec["model"])
    name = Path(stem).name
    if name == "monkey_handstand":  # section XIII: hanging to upside down in T = 60
        return te.ProblemBatch(model, [0.0, 0.0], [math.pi, 0.0], t0=0.0, t1=60.0)
    if name == "toy2":  # section XII's boundary conditions
        return te.ProblemBatch(model, [0.8, 0.0], [0.27788, 2.2387], [-1.0, 1.5], [1.4205, 1.3124], t1=2.0)
    if name == "monkey_posture":  # hanging, moving a little, to nearly upside down with the hips bent
        return te.ProblemBatch(model, [0.3, -0.5], [2.8, 0.6], [0.1, -0.1], [0.0, 0.0], t0=0.0, t1=40.0)
    ranges = spec.get("training_ranges")
    if not ranges:
        raise ValueError(f"{stem}: the spec has no training_ranges, so there is no default problem")
    middle = {n: (lo + hi) / 2 for n, lo, hi in zip(spec["input_names"], ranges["min"], ranges["max"])}

    def group(g: str) -> list[float]:
        return [middle[f"{g}.{q}"] for q in model.coordinates]

    parameters = {n.split(".", 1)[1]: torch.tensor([v]) for n, v in middle.items() if n.startswith("parameters.")}
    return te.ProblemBatch(
        model,
        group("start"),
        group("end"),
        group("start_velocity"),
        group("end_velocity"),
        t0=0.0,
        t1=middle["duration"],
        parameters=parameters,
    )


def solve_default(stem: str, network: SurrogateNetwork) -> te.Solution:
    """The exact least-effort motion of :func:`default_problem`, warm-started by the surrogate (so it
    is the minimum whose neighbourhood the surrogate was trained on), with the surrogate's own
    transcription.

    Returns:
        The converged :class:`~torch_effort.Solution` of one element.

    Raises:
        torch_effort.SolveError: the solve did not converge.
    """
    model = model_from_record(network.spec["model"])
    transcription = transcription_from_record(model, network.spec["transcription"])
    problem = default_problem(stem, network)
    if network.predicts_effort:  # every hypothesis and the zero start, the lowest kept
        from surrogate.hypotheses import solve_hypotheses

        return solve_hypotheses(transcription, problem, TorchWarmStart(network)).solution
    return te.solve(transcription, problem, warm_start=TorchWarmStart(network))


class _Points(torch.nn.Module):
    """``position`` (and the varying parameters) -> the model's points."""

    def __init__(self, model: te.LagrangianModel, varying: Sequence[str]) -> None:
        super().__init__()
        self.model = model
        self.varying = list(varying)

    def forward(self, position: torch.Tensor, *parameters: torch.Tensor) -> torch.Tensor:
        values = {}
        if self.varying:
            (columns,) = parameters  # (B, P) -> each (B, 1), broadcast over the frames
            values = {name: columns[:, j : j + 1] for j, name in enumerate(self.varying)}
        return self.model.points(position, values)


def export_points_onnx(network: SurrogateNetwork, path: str | Path) -> Path:
    """Write the geometry of a surrogate's model, ``model.points``, as an ONNX graph.

    Inputs: ``position`` ``(batch, frames, D)`` (the pose graph's output, Q order) and, when the
    surrogate varies model parameters, ``parameters`` ``(batch, P)`` (the values of its inputs
    ``parameters.<p>``, in the order of ``torch_effort.parameters``). Output: ``points``
    ``(batch, frames, n_points, dim)``. The fixed parameters are constants of the graph. Metadata
    (``metadata_props``): ``torch_effort.graph`` = ``points``, ``torch_effort.model``,
    ``torch_effort.coordinates``, ``torch_effort.parameters``, ``torch_effort.model_parameters``,
    ``torch_effort.point_names``, ``torch_effort.point_parents`` (``-1`` for a root) and
    ``torch_effort.dimension``.

    Args:
        network: the surrogate (its spec names the model and its parameters).
        path: the ``.onnx`` file to write.

    Returns:
        ``path``.

    Raises:
        ValueError: a model without geometry.
    """
    import onnx

    spec = network.spec
    model = model_from_record(spec["model"])
    if not model.has_geometry:
        raise ValueError(f"{type(model).__name__} has no geometry (points(), point_names, point_parents)")
    varying = list(spec.get("varying_parameters", []))
    D = model.n_coordinates
    middle = [(lo + hi) / 2 for lo, hi in zip(spec["training_ranges"]["min"], spec["training_ranges"]["max"])]
    where = {n: j for j, n in enumerate(spec["input_names"])}
    position = torch.tensor([[middle[where[f"start.{q}"]] for q in model.coordinates]] * 5, dtype=torch.float32)
    args: tuple = (position.expand(2, 5, D).clone(),)
    batch, frames = torch.export.Dim("batch", min=1), torch.export.Dim("frames", min=1)
    shapes: dict[str, Any] = {"position": {0: batch, 1: frames}}
    names = ["position"]
    if varying:
        args += (torch.tensor([[middle[where[f"parameters.{p}"]] for p in varying]] * 2, dtype=torch.float32),)
        shapes["parameters"] = {0: batch}
        names.append("parameters")
    with torch.no_grad():
        dimension = int(model.points(position).shape[-1])
    proto = quiet_onnx_export(_Points(model, varying).eval(), args, names, ["points"], shapes, POINTS_OPSET)
    proto.producer_name = "torch-effort scripts/web_assets.py"
    proto.doc_string = (
        f"torch-effort geometry of {type(model).__name__}: position (batch, frames, {D}) -> points "
        f"(batch, frames, {len(model.point_names)}, {dimension})"
    )
    props = {
        "graph": "points",
        "model": type(model).__name__,
        "coordinates": list(model.coordinates),
        "parameters": varying,
        "model_parameters": {k: float(v) for k, v in model.parameters.items()},
        "point_names": list(model.point_names),
        "point_parents": [int(p) for p in model.point_parents],
        "dimension": dimension,
    }
    for node in proto.graph.node:  # the exporter's notes on each node name this script's module: not kept
        del node.metadata_props[:]
    del proto.metadata_props[:]
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"torch_effort.{key}", value if isinstance(value, str) else json.dumps(value)
    onnx.checker.check_model(proto, full_check=True)
    path = Path(path)
    write_atomic(path, proto.SerializeToString())
    return path


def _entry(stem: Path, network: SurrogateNetwork, output: Path) -> dict[str, Any]:
    """Write one surrogate's files into ``output`` and return its manifest entry."""
    spec = network.spec
    name = stem.name
    model = model_from_record(spec["model"])
    export_pose_onnx(network, output / f"{name}.pose.onnx")
    problem = default_problem(str(stem), network)
    values = problem_inputs(problem, spec["input_names"], dtype=torch.float64)[0].tolist()
    entry: dict[str, Any] = {
        "id": name,
        "label": _LABELS.get(name, f"{type(model).__name__} ({name})"),
        "pose": f"{name}.pose.onnx",
        "points": None,
        "problem": dict(zip(spec["input_names"], values)),
        "motions": [],
    }
    if model.has_geometry:
        export_points_onnx(network, output / f"{name}.points.onnx")
        entry["points"] = f"{name}.points.onnx"
        solution = solve_default(str(stem), network)
        motion.write_motion(solution, output / f"{name}.glb", "gltf", fps=FPS)
        effort = float(solution.effort_converged[0])
        entry["motions"].append(
            {
                "label": f"exact solve of this problem (torch_effort, warm-started by the surrogate): F = {effort:.6g}",
                "file": f"{name}.glb",
            }
        )
    return entry


def write_assets(output: str | Path = OUTPUT, stems: Sequence[str | Path] = DEFAULT_STEMS) -> Path:
    """Write the page's files for ``stems`` into ``output`` and its manifest ``index.json``.

    Args:
        output: the folder (created).
        stems: saved surrogates: a bare name is looked up in ``surrogate/artifacts``, anything else
            is a path ``STEM`` (``STEM.json`` + ``STEM.pt``).

    Returns:
        The manifest's path.

    Raises:
        FileNotFoundError, ValueError: a surrogate that cannot be read (:meth:`SurrogateNetwork.load`).
        torch_effort.SolveError: a sample motion's solve did not converge.
    """
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    entries = []
    for stem in stems:
        path = Path(stem)
        path = ARTIFACTS / path if len(path.parts) == 1 else path
        entries.append(_entry(path, SurrogateNetwork.load(path), output))
    manifest = {
        "format": MANIFEST_FORMAT,
        "format_version": 1,
        "generator": "scripts/web_assets.py",
        "surrogates": entries,
    }
    write_json(output / "index.json", manifest)
    return output / "index.json"


# ---- comparison ----------------------------------------------------------------------------------
def _glb_parts(data: bytes) -> tuple[dict, bytes]:
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or length != len(data):
        raise ValueError("not a glTF 2.0 binary file")
    size, kind = struct.unpack_from("<I4s", data, 12)
    document = json.loads(data[20 : 20 + size])
    rest = data[20 + size :]
    binary = b""
    if rest:
        bsize, _ = struct.unpack_from("<I4s", rest, 0)
        binary = rest[8 : 8 + bsize]
    return document, binary


def _close(a: Any, b: Any, where: str, relative: float) -> str | None:
    """The first place two JSON values differ (floats within ``relative``), or None."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return f"{where}: keys {sorted(set(a) ^ set(b))} differ"
        return next((d for k in a if (d := _close(a[k], b[k], f"{where}.{k}", relative))), None)
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where}: {len(a)} against {len(b)} items"
        return next((d for i, (x, y) in enumerate(zip(a, b)) if (d := _close(x, y, f"{where}[{i}]", relative))), None)
    if isinstance(a, float) and isinstance(b, float):
        return None if math.isclose(a, b, rel_tol=relative, abs_tol=relative) else f"{where}: {a!r} against {b!r}"
    return None if a == b else f"{where}: {a!r} against {b!r}"


def compare_folders(expected: str | Path, actual: str | Path) -> list[str]:
    """What differs between two folders written by :func:`write_assets`.

    ONNX files, sidecars and the manifest must be identical, except the numbers a solve gives
    (the manifest's motion labels round the effort to 6 digits); a ``.glb`` must have the same
    document (floats within 1e-9 relative: a solve's last bits may differ between CPUs) and a binary
    chunk within 1e-6 per float32 (one rounding of the quaternions).

    Returns:
        One line per difference (an empty list: the same files).
    """
    expected, actual = Path(expected), Path(actual)
    names = sorted({p.name for p in expected.iterdir()} | {p.name for p in actual.iterdir()})
    out = []
    for name in names:
        a, b = expected / name, actual / name
        if not a.is_file() or not b.is_file():
            out.append(f"{name}: only in {expected if a.is_file() else actual}")
            continue
        x, y = a.read_bytes(), b.read_bytes()
        if x == y:
            continue
        if name.endswith(".glb"):
            (doc_a, bin_a), (doc_b, bin_b) = _glb_parts(x), _glb_parts(y)
            why = _close(doc_a, doc_b, name, 1e-9)
            if why is None and len(bin_a) != len(bin_b):
                why = f"{name}: binary chunks of {len(bin_a)} and {len(bin_b)} bytes"
            if why is None:
                fa, fb = np.frombuffer(bin_a, "<f4"), np.frombuffer(bin_b, "<f4")
                worst = float(np.abs(fa.astype(np.float64) - fb).max(initial=0.0))
                why = None if worst <= 1e-6 else f"{name}: binary data differs by up to {worst:.3g}"
            if why:
                out.append(why)
        elif name == "index.json":
            why = _close(json.loads(x), json.loads(y), name, 0.0)
            out.append(why or f"{name}: differs")
        else:
            out.append(f"{name}: differs ({len(x)} against {len(y)} bytes)")
    return out


# ---- command line --------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The options of ``python scripts/web_assets.py`` (see :func:`main`)."""
    parser = argparse.ArgumentParser(
        prog="python scripts/web_assets.py",
        description="Write the web page's pose graphs, geometry graphs, sample motions and manifest.",
    )
    parser.add_argument("--output", default=str(OUTPUT), help=f"the folder (default {OUTPUT.relative_to(REPO)})")
    parser.add_argument(
        "--stems",
        nargs="+",
        default=list(DEFAULT_STEMS),
        help="saved surrogates: names in surrogate/artifacts or paths STEM (STEM.json + STEM.pt)",
    )
    parser.add_argument("--check", action="store_true", help="compare --output with a fresh run; write nothing")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Write the files (or, with ``--check``, compare them with a fresh run).

    Returns:
        0; 1 when ``--check`` finds a difference (each printed) or a surrogate cannot be read.
    """
    args = parse_args(argv)
    torch.set_num_threads(1)
    try:
        if not args.check:
            manifest = write_assets(args.output, args.stems)
            print(f"wrote {manifest.parent}: {', '.join(sorted(p.name for p in manifest.parent.iterdir()))}")
            return 0
        with tempfile.TemporaryDirectory() as fresh:
            write_assets(fresh, args.stems)
            differences = compare_folders(args.output, fresh)
    except (FileNotFoundError, ValueError) as e:
        print(f"python scripts/web_assets.py: {e}", file=sys.stderr)
        return 1
    for line in differences:
        print(line)
    print(f"{args.output}: {'differs from' if differences else 'the same as'} a fresh run")
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
