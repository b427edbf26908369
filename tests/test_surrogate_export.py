"""ONNX export of surrogates: the coefficient graph and the pose graph, checked as engines see them.

The files obey the rules of :mod:`surrogate.export` (float32, a ``batch`` axis, one file, opset 15/17,
IR <= 9, an operator allow-list, metadata and sidecar, ``check_model(full_check=True)``); onnxruntime,
tract (an independent engine) and onnxruntime-node (the Node.js program in surrogate/node) give the
torch module's numbers to 1e-5; and the pose graph's positions and velocities equal the library's
own evaluator (:meth:`torch_effort.Transcription.evaluate`, which :meth:`torch_effort.Solution.evaluate`
calls) in float64, fed the same coefficients, to 1e-5.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import onnx
import problems as P
import pytest
import torch

import torch_effort as te
from surrogate.export import (
    ALLOWED_OPERATORS,
    SIDECAR_FORMAT,
    export_onnx,
    export_pose_onnx,
    main,
    metadata,
    sidecar_path,
    time_graphs,
    verify_export,
)
from surrogate.network import SurrogateNetwork, make_spec, problem_inputs
from surrogate.pose import PoseGraph, pose_layout

ort = pytest.importorskip("onnxruntime")

REPO = Path(__file__).resolve().parents[1]
NODE_PROGRAM = REPO / "surrogate" / "node" / "animate.mjs"
TOLERANCE = 1e-5
FRAMES = 9


# ---- networks ---------------------------------------------------------------------------------------
def _network(tr, varying, inputs, coefficients, seed: int = 0, multipliers=None):
    """An untrained surrogate whose output normalisation comes from real or realistic coefficients,
    so that its outputs have a solution's magnitudes (training is the surrogate tests' business)."""
    torch.manual_seed(seed)
    net = SurrogateNetwork(make_spec(tr, varying, predicts_multipliers=multipliers is not None))
    net.set_normalisation(inputs, coefficients, multipliers)
    net.spec["validation"] = {"note": "untrained test network"}
    return net.eval()


def _toy2():
    """Toy model 2 at N_a = 10, normalised on 16 exact solutions; held-out problems to evaluate."""
    tr = te.Transcription(te.models.SpringMasses(), 10)
    train = P.toy2_family(16, seed=3)
    solution = te.solve(tr, train)
    spec = make_spec(tr, ["m", "k"])
    net = _network(tr, ["m", "k"], problem_inputs(train, spec["input_names"]), solution.coefficients)
    return tr, net, P.toy2_family(5, seed=11)


def _toy2_limits():
    """Toy model 2 with joint limits on alpha (the cos^2 map of section XIII inside the pose graph),
    predicting multipliers too (a second output of the coefficient graph)."""
    tr = te.Transcription(te.models.SpringMasses(), 6, joint_limits={"alpha": (-1.0, 3.0)})
    train = P.toy2_family(16, seed=4)
    g = torch.Generator().manual_seed(5)
    coefficients = (
        0.3 * torch.randn(16, tr.n_variables, generator=g, dtype=torch.float64) / tr.layout.mode_numbers() ** 2
    )
    multipliers = torch.randn(16, tr.n_constraints, generator=g, dtype=torch.float64)
    spec = make_spec(tr, ["m", "k"])
    inputs = problem_inputs(train, spec["input_names"])
    net = _network(tr, ["m", "k"], inputs, coefficients, seed=1, multipliers=multipliers)
    return tr, net, P.toy2_family(5, seed=12)


def _monkey():
    """The lazy monkey's hand-stand at N_a = 12, N_p = 120 (modes up to 120 pi s: the float32
    conditioning of the basis is at its worst), coefficients decaying only as 1/k."""
    tr = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper")
    g = torch.Generator().manual_seed(6)
    train = P.monkey_handstand(55 + 10 * torch.rand(16, generator=g, dtype=torch.float64))
    coefficients = 0.5 * torch.randn(16, tr.n_variables, generator=g, dtype=torch.float64) / tr.layout.mode_numbers()
    spec = make_spec(tr, [])
    net = _network(tr, [], problem_inputs(train, spec["input_names"]), coefficients, seed=2)
    return tr, net, P.monkey_handstand(torch.tensor([55.5, 60.0, 64.5], dtype=torch.float64))


BUILDERS = {"toy2": _toy2, "toy2_limits": _toy2_limits, "monkey": _monkey}


@pytest.fixture(scope="module")
def toy2_surrogate():
    """``(transcription, network, held-out problems)`` of :func:`_toy2`."""
    return _toy2()


@pytest.fixture(scope="module")
def toy2_limits_surrogate():
    """``(transcription, network, held-out problems)`` of :func:`_toy2_limits`."""
    return _toy2_limits()


@pytest.fixture(scope="module")
def monkey():
    return _monkey()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``(name, network, opset) -> (coefficient graph, pose graph)``, each pair exported once, in a
    folder of its own (``<name>.onnx``, ``<name>.pose.onnx`` and their sidecars)."""
    done = {}

    def export(name: str, net, opset: int = 15):
        if (name, opset) not in done:
            folder = tmp_path_factory.mktemp(f"{name}-{opset}")
            done[name, opset] = (
                export_onnx(net, folder / f"{name}.onnx", opset=opset),
                export_pose_onnx(net, folder / f"{name}.pose.onnx", opset=opset),
            )
        return done[name, opset]

    return export


@pytest.fixture(scope="module", params=["toy2", "toy2_limits", pytest.param("monkey", marks=pytest.mark.slow)])
def case(request, exported):
    """A surrogate, its two graphs exported at opset 15, and held-out inputs and frame times."""
    fixture = {"toy2": "toy2_surrogate", "toy2_limits": "toy2_limits_surrogate"}.get(request.param, request.param)
    tr, net, held_out = request.getfixturevalue(fixture)
    return _make_case(tr, net, held_out, exported(request.param, net))


def _make_case(tr, net, held_out, graphs) -> dict:
    inputs = problem_inputs(held_out, net.spec["input_names"])
    duration = inputs[:, net.spec["input_names"].index("duration")]
    # every element its own frames: both ends, and points in between
    g = torch.Generator().manual_seed(7)
    fraction = torch.sort(torch.rand(inputs.shape[0], FRAMES, generator=g), dim=1).values
    fraction[:, 0], fraction[:, -1] = 0.0, 1.0
    times = (fraction * duration[:, None]).to(torch.float32)
    return {"transcription": tr, "network": net, "graphs": graphs, "inputs": inputs, "times": times}


def _session(path: Path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _torch_outputs(case):
    with torch.no_grad():
        coefficients = case["network"](case["inputs"])
        position, velocity = PoseGraph(case["network"])(case["inputs"], case["times"])
    return coefficients.numpy(), position.numpy(), velocity.numpy()


def _onnxruntime_outputs(case, inputs=None, times=None):
    inputs = case["inputs"].numpy() if inputs is None else inputs
    times = case["times"].numpy() if times is None else times
    coefficients = _session(case["graphs"][0].path).run(["coefficients"], {"inputs": inputs})[0]
    position, velocity = _session(case["graphs"][1].path).run(None, {"inputs": inputs, "times": times})
    return coefficients, position, velocity


def _tract_outputs(tract, case):
    inputs, times = case["inputs"].numpy(), case["times"].numpy()
    coefficient_graph = tract.onnx().load(str(case["graphs"][0].path)).into_model().into_runnable()
    pose_graph = tract.onnx().load(str(case["graphs"][1].path)).into_model().into_runnable()
    coefficients = coefficient_graph.run([inputs])[0].to_numpy()
    position, velocity = [t.to_numpy() for t in pose_graph.run([inputs, times])]
    return coefficients, position, velocity


def _reference_pose(case, coefficients: np.ndarray):
    """Positions and velocities from torch_effort in float64 for the graph's float32 inputs, times
    and the given coefficients: Transcription.evaluate at s = t / T (what Solution.evaluate does)."""
    tr, names = case["transcription"], case["network"].spec["input_names"]
    x = case["inputs"].to(torch.float64)
    model = tr.model
    D = model.n_coordinates

    def group(name):
        return torch.stack([x[:, names.index(f"{name}.{q}")] for q in model.coordinates], dim=1)

    duration = x[:, names.index("duration")]
    parameters = {p[len("parameters.") :]: x[:, j] for j, p in enumerate(names) if p.startswith("parameters.")}
    problems = te.ProblemBatch(
        model,
        group("start"),
        group("end"),
        group("start_velocity"),
        group("end_velocity"),
        t0=0.0,
        t1=duration,
        parameters=parameters,
    )
    assert problems.start_position.shape[1] == D
    s = case["times"].to(torch.float64) / duration[:, None]
    out = tr.evaluate(tr.prepare(problems), torch.as_tensor(coefficients, dtype=torch.float64), s)
    return out["position"].numpy(), out["velocity"].numpy()


def _max_error(a, b) -> float:
    return float(np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)).max())


# ---- the files --------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("opset", [15, 17])
def test_files_follow_the_engine_rules(toy2_surrogate, exported, opset):
    """float32, batch axis, one file, the opset asked for, IR <= 9, allowed operators only, metadata
    and sidecar equal to the spec, the full checker passes."""
    _, net, _ = toy2_surrogate
    graphs = exported("toy2", net, opset)
    # one file each, plus its sidecar: no external .data file
    assert sorted(p.name for p in graphs[0].path.parent.iterdir()) == [
        "toy2.onnx",
        "toy2.onnx.json",
        "toy2.pose.onnx",
        "toy2.pose.onnx.json",
    ]
    n_inputs, n = len(net.spec["input_names"]), net.spec["n_variables"]
    shapes = {
        "coefficients": ({"inputs": ["batch", n_inputs]}, {"coefficients": ["batch", n]}),
        "pose": (
            {"inputs": ["batch", n_inputs], "times": ["batch", "frames"]},
            {"position": ["batch", "frames", 2], "velocity": ["batch", "frames", 2]},
        ),
    }
    for graph, kind in zip(graphs, ("coefficients", "pose")):
        model = onnx.load(str(graph.path), load_external_data=False)
        onnx.checker.check_model(model, full_check=True)
        assert [(o.domain, o.version) for o in model.opset_import] == [("", opset)]
        assert model.ir_version == graph.ir_version == 8  # the lowest the opset allows; the exporter wrote 10
        assert (model.producer_name, model.producer_version) == ("torch-effort surrogate.export", "0.1.0")
        assert all(t.data_location != onnx.TensorProto.EXTERNAL for t in model.graph.initializer)
        operators = {node.op_type for node in model.graph.node}
        assert operators <= ALLOWED_OPERATORS, operators - ALLOWED_OPERATORS
        assert "Einsum" not in operators and tuple(sorted(operators)) == graph.operators
        expected_inputs, expected_outputs = shapes[kind]

        def layout(values):
            return {v.name: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim] for v in values}, {
                v.type.tensor_type.elem_type for v in values
            }

        got_inputs, input_types = layout(model.graph.input)
        got_outputs, output_types = layout(model.graph.output)
        assert (got_inputs, got_outputs) == (expected_inputs, expected_outputs)
        assert input_types == output_types == {onnx.TensorProto.FLOAT}
        initializer_types = {t.data_type for t in model.graph.initializer}
        assert initializer_types <= {onnx.TensorProto.FLOAT, onnx.TensorProto.INT64}, initializer_types
        props = {p.key: p.value for p in model.metadata_props}
        assert props == metadata(net.spec, kind)
        assert json.loads(props["torch_effort.spec"]) == net.spec
        assert json.loads(props["torch_effort.coordinates"]) == ["q", "alpha"]
        assert json.loads(props["torch_effort.input_names"]) == net.spec["input_names"]
        assert json.loads(props["torch_effort.N_a"]) == 10 and json.loads(props["torch_effort.N_p"]) == 100
        ranges = json.loads(props["torch_effort.training_ranges"])
        assert len(ranges["min"]) == len(ranges["max"]) == n_inputs
        assert json.loads(props["torch_effort.transcription"])["n_variables"] == n
        side = json.loads(sidecar_path(graph.path).read_text())
        data = graph.path.read_bytes()
        assert side["format"] == SIDECAR_FORMAT and side["graph"] == kind
        assert side["sha256"] == graph.sha256 == __import__("hashlib").sha256(data).hexdigest()
        assert side["size_bytes"] == len(data) and side["opset"] == opset and side["ir_version"] == 8
        assert side["metadata"] == props and side["spec"] == net.spec
        assert {i["name"]: i["shape"] for i in side["inputs"]} == expected_inputs
        assert side["inputs"][0]["last_axis"] == net.spec["input_names"]
        assert len(data) < 1 << 20


@pytest.mark.slow
@pytest.mark.parametrize("opset", [15, 17])
def test_both_opsets_run(toy2_surrogate, exported, opset):
    """The files of either opset give the torch modules' numbers under onnxruntime and under tract."""
    case = _make_case(*toy2_surrogate, exported("toy2", toy2_surrogate[1], opset))
    want = _torch_outputs(case)
    assert max(_max_error(g, w) for g, w in zip(_onnxruntime_outputs(case), want)) <= TOLERANCE
    tract = pytest.importorskip("tract")
    assert max(_max_error(g, w) for g, w in zip(_tract_outputs(tract, case), want)) <= TOLERANCE


@pytest.mark.slow
def test_predicted_multipliers_are_a_second_output(toy2_limits_surrogate, exported):
    _, net, held_out = toy2_limits_surrogate
    graph, _ = exported("toy2_limits", net)
    x = problem_inputs(held_out, net.spec["input_names"])
    session = _session(graph.path)
    assert [o.name for o in session.get_outputs()] == ["coefficients", "multipliers"]
    coefficients, multipliers = session.run(None, {"inputs": x.numpy()})
    with torch.no_grad():
        want_c, want_m = net.predict(x)
    assert multipliers.shape == (held_out.batch_size, net.spec["n_constraints"])
    assert _max_error(coefficients, want_c) <= TOLERANCE and _max_error(multipliers, want_m) <= TOLERANCE


# ---- the numbers ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_onnxruntime_equals_torch(case):
    """Both graphs under onnxruntime equal the float32 torch modules, for the held-out batch and for
    batch 1 with one frame (dynamic axes)."""
    want = _torch_outputs(case)
    got = _onnxruntime_outputs(case)
    for w, g in zip(want, got):
        assert g.shape == w.shape and g.dtype == np.float32
        assert _max_error(g, w) <= TOLERANCE
    one = _onnxruntime_outputs(case, case["inputs"][:1].numpy(), case["times"][:1, -1:].numpy())
    assert one[1].shape == (1, 1, case["transcription"].n_coordinates)
    assert _max_error(one[1], want[1][:1, -1:]) <= TOLERANCE and _max_error(one[0], want[0][:1]) <= TOLERANCE


def test_pose_graph_equals_the_library_evaluator(case):
    """Q(t) and Qdot(t) of the exported pose graph equal torch_effort's float64 evaluation of the same
    coefficients (the coefficient graph's) at the same times; the ends match the boundary conditions."""
    coefficients, position, velocity = _onnxruntime_outputs(case)
    want_position, want_velocity = _reference_pose(case, coefficients)
    assert _max_error(position, want_position) <= TOLERANCE
    assert _max_error(velocity, want_velocity) <= TOLERANCE
    names, x = case["network"].spec["input_names"], case["inputs"].numpy()
    coordinates = case["transcription"].model.coordinates
    for end, frame in (("start", 0), ("end", -1)):
        columns = [names.index(f"{end}.{q}") for q in coordinates]
        velocity_columns = [names.index(f"{end}_velocity.{q}") for q in coordinates]
        assert _max_error(position[:, frame], x[:, columns]) <= TOLERANCE
        assert _max_error(velocity[:, frame], x[:, velocity_columns]) <= TOLERANCE


class _Fixed(torch.nn.Module):
    """A stand-in network that returns given coefficients (one row per problem of a fixed batch)."""

    def __init__(self, coefficients: torch.Tensor, spec: dict) -> None:
        super().__init__()
        self.register_buffer("coefficients", coefficients)
        self.spec = spec

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.coefficients.to(inputs.dtype)


@pytest.mark.parametrize("basis", ["appendix_a", "chebyshev"])
@pytest.mark.parametrize("limits", [None, {"alpha": (-1.0, 3.0)}], ids=["toy2", "toy2_limits"])
def test_pose_module_in_float64_equals_solution_evaluate(limits, basis):
    """The pose module's algebra, in float64 with an exact solution's coefficients, equals
    Solution.evaluate at the same physical times to 1e-12, for motions that start at t0 = 0.7
    (the pose's times are measured from each start), on both bases, near the ends too (where the
    Chebyshev motion's velocity goes like the square root of the time from the end)."""
    tr = te.Transcription(te.models.SpringMasses(), 6, joint_limits=limits, basis=basis)
    base = P.toy2_family(3, seed=21)
    problems = te.ProblemBatch(
        base.model,
        base.start_position,
        base.end_position,
        base.start_velocity,
        base.end_velocity,
        t0=0.7,
        t1=0.7 + base.duration,
        parameters=base.parameters,
    )
    solution = te.solve(tr, problems)
    spec = make_spec(tr, ["m", "k"])
    pose = PoseGraph(_Fixed(solution.coefficients, spec), dtype=torch.float64)
    assert pose.basis == basis
    ends = torch.tensor([1e-6, 1e-3, 1 - 1e-3, 1 - 1e-6], dtype=torch.float64)
    fraction = torch.cat([torch.linspace(0, 1, 11, dtype=torch.float64), ends])
    since_start = problems.duration[:, None] * fraction
    position, velocity = pose(problem_inputs(problems, spec["input_names"], torch.float64), since_start)
    want = solution.evaluate(problems.t0[:, None] + since_start)
    torch.testing.assert_close(position, want["position"], rtol=0, atol=1e-12)
    torch.testing.assert_close(velocity, want["velocity"], rtol=0, atol=1e-12)


def test_tract_equals_torch(case):
    """tract, an ONNX engine independent of onnxruntime, runs both files and gives the same numbers."""
    tract = pytest.importorskip("tract")
    want = _torch_outputs(case)
    for w, g in zip(want, _tract_outputs(tract, case)):
        assert g.shape == w.shape
        assert _max_error(g, w) <= TOLERANCE


@pytest.mark.parametrize("runtime", ["node", "web"])
def test_node_program_equals_python(case, tmp_path, runtime):
    """The JavaScript consumer (surrogate/node: surrogate.mjs, run by animate.mjs) reads the layout from
    the sidecar, builds the inputs from named values and gives Python's numbers, under onnxruntime-node
    and under onnxruntime-web's WebAssembly backend (the one browsers run)."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (CI has it: scripts/install.sh installs the npm package)")
    if not (REPO / "surrogate" / "node" / "node_modules" / f"onnxruntime-{runtime}").is_dir():
        pytest.fail(f"onnxruntime-{runtime} is not installed: run scripts/install.sh (npm install in surrogate/node)")
    result, got = _run_javascript(node, runtime, case, tmp_path)
    names = case["network"].spec["input_names"]
    assert result["runtime"] == runtime and result["input_names"] == names
    assert result["coordinates"] == list(case["transcription"].model.coordinates)
    python = _onnxruntime_outputs(case)
    for g, want in zip(got, python):
        assert g.shape == want.shape
        assert _max_error(g, want) <= TOLERANCE
    reference = _reference_pose(case, python[0])
    assert _max_error(got[1], reference[0]) <= TOLERANCE


def test_node_program_names_a_missing_input(toy2_surrogate, exported, tmp_path):
    """A problem without one of the inputs is refused, naming it and the layout (no silent zero)."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (CI has it: scripts/install.sh installs the npm package)")
    _, net, _ = toy2_surrogate
    graphs = exported("toy2", net)
    problem = {name: 1.0 for name in net.spec["input_names"] if name != "parameters.k"}
    (tmp_path / "request.json").write_text(json.dumps({"problems": [problem], "times": [[0.0, 1.0]]}))
    paths = [str(g.path) for g in graphs]
    out = subprocess.run(
        [node, str(NODE_PROGRAM), *paths, str(tmp_path / "request.json")], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1 and out.stdout == ""
    assert 'problems[0]: missing input "parameters.k"; the inputs are start.q, start.alpha' in out.stderr


def _run_javascript(node: str, runtime: str, case, folder: Path):
    """animate.mjs on the case's problems (as named values) and times: its JSON, and its coefficients,
    position and velocity as arrays."""
    names = case["network"].spec["input_names"]
    x = case["inputs"].to(torch.float64)
    request = {
        "problems": [{name: float(x[b, j]) for j, name in enumerate(names)} for b in range(x.shape[0])],
        "times": case["times"].to(torch.float64).tolist(),
    }
    (folder / "request.json").write_text(json.dumps(request))
    paths = [str(g.path) for g in case["graphs"]]
    out = subprocess.run(
        [node, str(NODE_PROGRAM), "--runtime", runtime, *paths, str(folder / "request.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    keys = ("coefficients", "position", "velocity")
    arrays = [np.asarray(result[k]["data"]).reshape(result[k]["dims"]) for k in keys]
    return result, arrays


# ---- refusals ---------------------------------------------------------------------------------------
def test_refusals(toy2_surrogate, tmp_path, capsys):
    _, net, _ = toy2_surrogate
    with pytest.raises(ValueError, match=r"network.spec: expected a dict"):
        export_onnx(torch.nn.Linear(3, 2), tmp_path / "a.onnx")
    for opset in (14, 18, "15", True):
        with pytest.raises(ValueError, match=rf"opset: expected one of \(15, 16, 17\), got {opset!r}"):
            export_onnx(net, tmp_path / "a.onnx", opset=opset)
    spec = dict(net.spec, input_names=[n for n in net.spec["input_names"] if n != "duration"])
    with pytest.raises(ValueError, match=r"spec.input_names: the pose needs input 'duration'"):
        pose_layout(spec)
    with pytest.raises(ValueError, match=r"spec.n_variables: expected D_p N_p \+ D_a N_a = 1\*100 \+ 1\*10 = 110"):
        pose_layout(dict(net.spec, n_variables=111))
    limits = dict(net.spec["transcription"], joint_limits={"q": [0.0, 1.0]})
    with pytest.raises(ValueError, match=r"joint_limits: 'q' is not an active coordinate"):
        pose_layout(dict(net.spec, transcription=limits))
    with pytest.raises(ValueError, match=r"graph: expected 'coefficients' or 'pose'"):
        metadata(net.spec, "poses")
    # a basis the pose graph does not lay out: refused by name, before anything is written
    unknown = dict(net.spec, transcription=dict(net.spec["transcription"], basis={"name": "bspline"}))
    with pytest.raises(ValueError, match=r"spec.transcription.basis: the pose graph evaluates the bases"):
        pose_layout(unknown)
    other = SurrogateNetwork(unknown)
    other.load_state_dict(net.state_dict())
    with pytest.raises(ValueError, match=r"got \{'name': 'bspline'\}"):
        export_pose_onnx(other, tmp_path / "c.pose.onnx")
    assert not list(tmp_path.iterdir())  # nothing written by a refused export
    other.save(tmp_path / "saved" / "c")
    assert main([str(tmp_path / "saved" / "c"), "--output", str(tmp_path / "out")]) == 1
    assert "spec.transcription.basis" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_an_operator_outside_the_allow_list_is_refused(toy2_surrogate, tmp_path):
    """A network whose graph needs an operator Unity's GPUPixel backend lacks (here Einsum, from a
    batched diagonal product written as einsum) is not written."""

    class Einsum(torch.nn.Module):
        def __init__(self, network):
            super().__init__()
            self.network, self.spec = network, network.spec
            self.weight = torch.nn.Parameter(torch.ones(3, network.spec["n_variables"]))

        def forward(self, inputs):
            c = self.network(inputs)
            return torch.einsum("bn,kn,bn->bn", c, self.weight, c)

    _, net, _ = toy2_surrogate
    with pytest.raises(RuntimeError, match=r"operators \['Einsum'\] outside ALLOWED_OPERATORS"):
        export_onnx(Einsum(net), tmp_path / "e.onnx")
    assert not (tmp_path / "e.onnx").exists()


def test_pose_layout_reads_the_spec(toy2_limits_surrogate):
    """The layout the pose graph reads from a spec: coordinates, modes, input columns, limits."""
    _, net, _ = toy2_limits_surrogate
    layout = pose_layout(net.spec)
    assert layout["coordinates"] == ["q", "alpha"] and layout["modes"] == [60, 6]
    assert layout["columns"]["start"] == [0, 1] and layout["columns"]["end_velocity"] == [6, 7]
    assert layout["columns"]["duration"] == 8 and layout["joint_limits"] == {1: (-1.0, 3.0)}
    assert math.isclose(float(PoseGraph(net).frequency[-1]), 6 * math.pi, rel_tol=1e-7)


# ---- the checked-in surrogates ---------------------------------------------------------------------
ARTIFACTS = REPO / "surrogate" / "artifacts"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["toy2", "monkey_handstand"])
def test_checked_in_surrogates(name, tmp_path):
    """The trained surrogates shipped in surrogate/artifacts: their ONNX file follows the engine rules
    and gives the torch network's coefficients; their pose graph (exported here) verifies within 1e-5
    against torch and against torch_effort in float64."""
    net = SurrogateNetwork.load(ARTIFACTS / name)
    shipped = ARTIFACTS / f"{name}.onnx"
    model = onnx.load(str(shipped), load_external_data=False)
    onnx.checker.check_model(model, full_check=True)
    assert [(o.domain, o.version) for o in model.opset_import] == [("", 15)] and model.ir_version <= 9
    assert {node.op_type for node in model.graph.node} <= ALLOWED_OPERATORS
    assert json.loads({p.key: p.value for p in model.metadata_props}["torch_effort.spec"]) == net.spec
    pose = export_pose_onnx(net, tmp_path / f"{name}.pose.onnx")
    errors = verify_export(net, shipped, pose.path)
    assert set(errors) >= {"onnxruntime.coefficients", "tract.position", "reference.position", "reference.velocity"}
    assert max(errors.values()) <= TOLERANCE, errors


# ---- the command line and its verification ---------------------------------------------------------
@pytest.mark.slow
def test_command_line_writes_and_verifies(toy2_surrogate, tmp_path, capsys):
    """``python -m surrogate.export STEM --verify`` from a saved surrogate, at opset 16: both files, and
    every engine within 1e-5 of torch and torch_effort."""
    tr, net, _ = toy2_surrogate
    net.save(tmp_path / "toy2")
    assert main([str(tmp_path / "toy2.json"), "--output", str(tmp_path / "out"), "--opset", "16", "--verify"]) == 0
    printed = capsys.readouterr().out
    assert "opset 16, IR 8" in printed and "within the tolerance 1e-05" in printed
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["toy2.onnx", "toy2.onnx.json", "toy2.pose.onnx", "toy2.pose.onnx.json"]
    errors = verify_export(net, tmp_path / "out" / "toy2.onnx", tmp_path / "out" / "toy2.pose.onnx", transcription=tr)
    assert set(errors) >= {"onnxruntime.position", "tract.velocity", "reference.position", "reference.velocity"}
    assert max(errors.values()) <= TOLERANCE
    seconds = time_graphs(tmp_path / "out" / "toy2.onnx", tmp_path / "out" / "toy2.pose.onnx", net.spec, repeats=3)
    assert list(seconds) == ["coefficients", "pose@1", "pose@60"]
    assert all(0 < v < 1 for v in seconds.values())


def test_command_line_names_a_missing_surrogate(tmp_path, capsys):
    assert main([str(tmp_path / "nothing.json")]) == 1
    assert f"python -m surrogate.export: {tmp_path / 'nothing.json'}: no such file" in capsys.readouterr().err
    (tmp_path / "broken.json").write_text("{not json")
    (tmp_path / "broken.pt").write_bytes(b"")
    assert main([str(tmp_path / "broken")]) == 1
    assert "broken.json: not a JSON surrogate spec" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.onnx"))


# ---- files that carry nothing of their builder (issue 21) -------------------------------------------
def _checkout(root: Path) -> Path:
    """A copy of the packages the export needs (torch_effort, surrogate) and the toy-2 surrogate's
    files, under ``root``: a checkout in another folder."""
    root.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "node", "artifacts", "_configs")
    for package in ("torch_effort", "surrogate"):
        shutil.copytree(REPO / package, root / package, ignore=ignore)
    for suffix in (".json", ".pt"):
        shutil.copy2(ARTIFACTS / f"toy2{suffix}", root / f"toy2{suffix}")
    return root


@pytest.mark.slow
def test_exports_from_two_checkouts_are_byte_identical_and_name_no_path(tmp_path):
    """``python -m surrogate.export`` of the same network from two checkouts in different folders gives
    byte-identical files (both graphs and their sidecars), equal to the checked-in toy2.onnx and its
    sidecar, and no file names a folder of either checkout, of this repository, of the Python
    installation or of the home folder, nor holds a stack trace (the exporter's per-node records once
    named 27 absolute paths in toy2.onnx, 61 in the pose graph)."""
    import os
    import site
    import sys

    outputs = []
    for root in (tmp_path / "one" / "checkout", tmp_path / "two" / "somewhere" / "else"):
        checkout = _checkout(root)
        env = dict(os.environ, PYTHONPATH=str(checkout), OMP_NUM_THREADS="1")
        cmd = [sys.executable, "-m", "surrogate.export", "toy2", "--output", "out"]
        proc = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        outputs.append({p.name: p.read_bytes() for p in sorted((checkout / "out").iterdir())})
    first, second = outputs
    assert sorted(first) == ["toy2.onnx", "toy2.onnx.json", "toy2.pose.onnx", "toy2.pose.onnx.json"]
    assert first == second
    assert first["toy2.onnx"] == (ARTIFACTS / "toy2.onnx").read_bytes()
    assert first["toy2.onnx.json"] == (ARTIFACTS / "toy2.onnx.json").read_bytes()
    folders = {tmp_path, REPO, Path(sys.prefix), Path(sys.base_prefix), Path.home(), *map(Path, site.getsitepackages())}
    for name, data in first.items():
        for folder in folders:
            assert str(folder).encode() not in data, (name, folder)
        assert b"site-packages" not in data and b'File "' not in data and b'.py"' not in data, name
        assert b"pkg.torch.onnx" not in data and b"namespace" not in data, name


@pytest.mark.slow
def test_the_command_line_writes_beside_the_stem_only_when_asked_and_never_replaces_a_file(
    toy2_surrogate, tmp_path, capsys, monkeypatch
):
    """Without --output or --beside the files go to the current folder; --beside writes next to the
    stem; a file that exists (a checked-in artefact, say) is not replaced without --overwrite, and
    nothing is written then."""
    _, net, _ = toy2_surrogate
    net.save(tmp_path / "stem" / "toy2")
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    assert main([str(tmp_path / "stem" / "toy2")]) == 0
    assert sorted(p.name for p in here.iterdir()) == [
        "toy2.onnx",
        "toy2.onnx.json",
        "toy2.pose.onnx",
        "toy2.pose.onnx.json",
    ]
    assert sorted(p.name for p in (tmp_path / "stem").iterdir()) == ["toy2.json", "toy2.pt"]
    assert main([str(tmp_path / "stem" / "toy2"), "--beside"]) == 0
    beside = tmp_path / "stem" / "toy2.onnx"
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "stem").iterdir()}
    capsys.readouterr()
    assert main([str(tmp_path / "stem" / "toy2"), "--beside"]) == 1
    err = capsys.readouterr().err
    assert f"{beside}" in err and "exist; not replaced (pass --overwrite to replace them" in err
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "stem").iterdir()} == before
    assert main([str(tmp_path / "stem" / "toy2"), "--beside", "--overwrite"]) == 0
    with pytest.raises(SystemExit):
        main([str(tmp_path / "stem" / "toy2"), "--beside", "--output", str(here)])


def test_a_checked_in_artefact_is_not_replaced_by_default(capsys, monkeypatch, tmp_path):
    """``python -m surrogate.export surrogate/artifacts/toy2 --beside`` once rewrote the checked-in
    toy2.onnx; it now refuses, saying the file is tracked by git, and leaves it as it is."""
    shipped = ARTIFACTS / "toy2.onnx"
    data = shipped.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main([str(ARTIFACTS / "toy2"), "--beside"]) == 1
    err = capsys.readouterr().err
    assert f"{shipped}" in err and "not replaced" in err
    if shutil.which("git") and (REPO / ".git").exists():
        assert f"{shipped} (tracked by git)" in err
    assert shipped.read_bytes() == data and not list(tmp_path.iterdir())


def test_verification_catches_a_changed_file(case, tmp_path):
    """A pose file whose weights were changed by 1e-3 (relative) fails verify_export's comparison."""
    model = onnx.load(str(case["graphs"][1].path))
    weight = max(model.graph.initializer, key=lambda t: int(np.prod(t.dims)))  # the largest: a layer's weights
    values = onnx.numpy_helper.to_array(weight) * np.float32(1.001)
    weight.CopyFrom(onnx.numpy_helper.from_array(values, weight.name))
    onnx.save(model, str(tmp_path / "changed.onnx"))
    errors = verify_export(
        case["network"], case["graphs"][0].path, tmp_path / "changed.onnx", transcription=case["transcription"]
    )
    assert errors["onnxruntime.coefficients"] <= TOLERANCE
    assert errors["onnxruntime.position"] > TOLERANCE and errors["reference.position"] > TOLERANCE


if __name__ == "__main__":
    # The figures of docs/surrogate-engines.md: the largest differences the tests above assert on, for
    # the three surrogates at opset 15 (PYTHONPATH=. python tests/test_surrogate_export.py).
    import tempfile

    import tract

    folder = Path(tempfile.mkdtemp())
    node = shutil.which("node")
    for name, build in BUILDERS.items():
        tr, net, held_out = build()
        graphs = export_onnx(net, folder / f"{name}.onnx"), export_pose_onnx(net, folder / f"{name}.pose.onnx")
        case = _make_case(tr, net, held_out, graphs)
        want, python = _torch_outputs(case), _onnxruntime_outputs(case)
        rows = {"onnxruntime vs torch": python, "tract vs torch": _tract_outputs(tract, case)}
        figures = {label: max(_max_error(g, w) for g, w in zip(got, want)) for label, got in rows.items()}
        for runtime in ("node", "web") if node else ():
            _, got = _run_javascript(node, runtime, case, folder)
            figures[f"{runtime} vs Python"] = max(_max_error(g, w) for g, w in zip(got, python))
        position, velocity = _reference_pose(case, python[0])
        figures["pose vs torch_effort: position"] = _max_error(python[1], position)
        figures["pose vs torch_effort: velocity"] = _max_error(python[2], velocity)
        sizes = f"{graphs[0].size_bytes} / {graphs[1].size_bytes} bytes"
        print(f"{name} ({sizes}): " + "; ".join(f"{k} {v:.1e}" for k, v in figures.items()))
