"""Motion files (CSV, glTF 2.0, BVH) read back and compared with Solution.evaluate and the model's points;
the Khronos glTF validator on what is written; bad options."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import problems
import pytest
import torch

import torch_effort as te
from torch_effort import motion

REPO = Path(__file__).resolve().parents[1]
VALIDATOR = REPO / "tools" / "gltf"
ANGLE_TOLERANCE = 1e-6  # glTF and bvhio hold rotations in float32 (about 1e-7 rad); the CSV and BVH text are exact
FPS = 30.0


def needs(*modules):
    """Skip unless the readers' libraries (the ``motion`` extra, which scripts/install.sh installs) are there
    (looked up, not imported: bvhio's import warns, which motion.read_bvh silences where it imports it)."""
    for module in modules:
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed (pip install '.[motion]')")


# ---- the motions -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def handstand():
    """The lazy monkey's hand-stand (q 0 -> pi, alpha 0 -> 0, at rest) over T = 20, solved small (N_a = 4)."""
    tr = te.Transcription(te.models.LazyMonkey(), 4, 40, power="paper")
    solution = te.solve(tr, problems.monkey_handstand(t1=20.0))
    return solution


@pytest.fixture(scope="module")
def chain_swing():
    """A three-link hanging chain moved between two postures at rest over T = 3 (N_a = 4)."""
    chain = te.models.HangingChain(3, length2=0.7, length3=1.3)
    batch = te.ProblemBatch(chain, [0.3, 0.2, -0.1], [1.0, -0.5, 0.4], t0=0.0, t1=3.0)
    return te.solve(te.Transcription(chain, 4, 40), batch)


def branching_points(Q, p):
    """A cart at (x, 0) with two arms of absolute angles a and b (from straight down), a forearm on the
    first at relative angle b, and the second arm telescoping: length 1.5 + 0.5 sin(b)."""
    x, a, b = Q[..., 0], Q[..., 1], Q[..., 2]
    cart = torch.stack((x, torch.zeros_like(x)), dim=-1)
    left = cart + p["arm"][..., None] * torch.stack((torch.sin(a), -torch.cos(a)), dim=-1)
    hand = left + torch.stack((torch.sin(a + b), -torch.cos(a + b)), dim=-1)
    reach = 1.5 + 0.5 * torch.sin(b)
    right = cart + torch.stack((reach * torch.sin(b), -reach * torch.cos(b)), dim=-1)
    return torch.stack((cart, left, hand, right), dim=-2)


BRANCHING = te.FunctionModel(
    ["x"],
    ["a", "b"],
    kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
    potential_energy=lambda Q, p: -torch.cos(Q[1]) - torch.cos(Q[2]),
    parameters={"arm": 2.0},
    points=branching_points,
    point_names=["cart", "left", "hand", "right"],
    point_parents=[-1, 0, 1, 0],
)


def made_up_solution(model, t1, seed=0, scale=0.4, status=te.Status.CONVERGED):
    """A solution built by hand from random coefficients (no solve): any coefficients are a motion, and
    the writers only read the motion. ``t1``: one duration per element."""
    t1 = torch.as_tensor(t1, dtype=torch.float64).reshape(-1)
    B, D = len(t1), model.n_coordinates
    batch = te.ProblemBatch(model, torch.zeros(B, D), torch.zeros(B, D), t0=torch.zeros(B), t1=t1)
    tr = te.Transcription(model, 3, 30)
    g = torch.Generator().manual_seed(seed)
    x = scale * torch.randn(B, tr.n_variables, generator=g, dtype=torch.float64)
    zeros = torch.zeros(B, dtype=torch.float64)
    return te.Solution(
        tr,
        batch,
        x,
        torch.zeros(B, tr.n_constraints, dtype=torch.float64),
        zeros + 1.25,
        zeros + 1.25,
        zeros,
        zeros,
        torch.zeros(B, dtype=torch.long),
        torch.full((B,), int(status)),
        zeros,
        zeros,
    )


def expected(solution, times, element=0):
    """Positions (N, D) and points (N, n_points, 2) of one element at ``times``, from Solution.evaluate."""
    one = solution[element]
    Q = one.evaluate(torch.as_tensor(times))["position"][0]
    params = {k: v[0] for k, v in one.problems.parameters.items()}
    return Q.numpy(), solution.transcription.model.points(Q, params).numpy()


def forward_kinematics(parents, translation, angle):
    """World positions of a planar node tree: ``translation[name]`` ``(N, 2)`` in the parent's turned frame,
    ``angle[name]`` ``(N,)`` about +z; parents before children in ``parents``' order."""
    position, heading = {}, {}
    for name, parent in parents.items():
        t = translation[name][:, :2]
        if parent is None:
            position[name], heading[name] = t, angle[name]
            continue
        c, s = np.cos(heading[parent]), np.sin(heading[parent])
        position[name] = position[parent] + np.stack((c * t[:, 0] - s * t[:, 1], s * t[:, 0] + c * t[:, 1]), axis=1)
        heading[name] = heading[parent] + angle[name]
    return position, heading


def gltf_world(read):
    """Forward kinematics of a glTF read back (:func:`motion.read_gltf`): node name -> ``(N, 2)``."""
    n = len(read["times"])
    translation = {k: read["translation"].get(k, np.tile(rest[0], (n, 1))) for k, rest in read["rest"].items()}
    angle = {}
    for k, (_, quaternion) in read["rest"].items():
        angle[k] = read["angle"].get(k, np.full(n, 2 * math.atan2(quaternion[2], quaternion[3])))
    return forward_kinematics(read["parents"], translation, angle)[0]


# ---- CSV ----------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_csv_holds_evaluate_exactly(handstand, tmp_path):
    path = motion.write_motion(handstand, tmp_path / "handstand.csv", "csv")
    table = motion.read_csv(path)
    coords = ["q", "alpha"]
    assert list(table) == [
        "t",
        *coords,
        "q_dot",
        "alpha_dot",
        "q_ddot",
        "alpha_ddot",
        "A_q",
        "A_alpha",
        "P",
        *(f"{p}_{a}" for p in ("hands", "hips", "feet") for a in "xy"),
        "hands_angle",
        "hips_angle",
    ]
    times = torch.arange(601, dtype=torch.float64) / FPS  # T = 20 at 30 frames per unit: 601 frames, both ends
    np.testing.assert_array_equal(table["t"], times.numpy())
    ev = {k: v[0].numpy() for k, v in handstand.evaluate(times).items()}
    for k, name in enumerate(coords):  # repr round-trips: the very doubles evaluate gives
        np.testing.assert_array_equal(table[name], ev["position"][:, k])
        np.testing.assert_array_equal(table[f"{name}_dot"], ev["velocity"][:, k])
        np.testing.assert_array_equal(table[f"{name}_ddot"], ev["acceleration"][:, k])
        np.testing.assert_array_equal(table[f"A_{name}"], ev["force"][:, k])
    np.testing.assert_array_equal(table["P"], ev["power"])
    _, points = expected(handstand, times)
    np.testing.assert_array_equal(table["feet_y"], points[:, 2, 1])
    np.testing.assert_allclose(table["hands_angle"], ev["position"][:, 0], rtol=0, atol=1e-12)  # q, from points
    np.testing.assert_allclose(table["hips_angle"], ev["position"][:, 1], rtol=0, atol=1e-12)  # alpha
    assert (table["q"][0], table["alpha"][0]) == (0.0, 0.0)
    assert abs(table["q"][-1] - math.pi) < 1e-9 and abs(table["feet_y"][-1] - 2.0) < 1e-9  # upside down


def test_csv_every_element_with_frame_rate_and_time_range(tmp_path):
    solution = made_up_solution(BRANCHING, [4.0, 3.0], seed=1)
    path = motion.write_csv(solution, tmp_path / "both.csv", element=None, fps=7.5, time_range=(1.0, 2.9))
    table = motion.read_csv(path)
    assert list(table)[:2] == ["element", "t"] and table["element"].dtype.kind == "i"
    frames = 1 + math.floor(1.9 * 7.5)  # 1.0 + k / 7.5 up to 2.9 (not a whole number of frames: 2.8667 is last)
    np.testing.assert_array_equal(table["element"], np.repeat([0, 1], frames))
    times = 1.0 + np.arange(frames) / 7.5
    for i in range(2):
        rows = table["element"] == i
        np.testing.assert_allclose(table["t"][rows], times, rtol=0, atol=1e-15)
        Q, points = expected(solution, table["t"][rows], element=i)  # one element alone: equal to rounding
        np.testing.assert_allclose(table["b"][rows], Q[:, 2], rtol=0, atol=1e-13)
        np.testing.assert_allclose(table["right_x"][rows], points[:, 3, 0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(table["cart_to_left_angle"][rows], Q[:, 1], rtol=0, atol=1e-12)  # a
        np.testing.assert_allclose(table["left_angle"][rows], Q[:, 2], rtol=0, atol=1e-12)  # b, relative
    assert not np.array_equal(table["a"][table["element"] == 0], table["a"][table["element"] == 1])


def test_csv_of_a_model_without_geometry(tmp_path):
    solution = made_up_solution(te.models.SpringMasses(), [2.0])
    table = motion.read_csv(motion.write_motion(solution, tmp_path / "toy2.csv", "csv", fps=10))
    assert list(table) == ["t", "q", "alpha", "q_dot", "alpha_dot", "q_ddot", "alpha_ddot", "A_q", "A_alpha", "P"]
    assert len(table["t"]) == 21
    np.testing.assert_array_equal(table["alpha"], expected_positions(solution, table["t"])[:, 1])


def expected_positions(solution, times):
    return solution.evaluate(torch.as_tensor(times))["position"][0].numpy()


# ---- glTF ---------------------------------------------------------------------------------------------
def test_gltf_angles_times_and_metadata_of_the_handstand(handstand, tmp_path):
    needs("pygltflib")
    read = motion.read_gltf(motion.write_motion(handstand, tmp_path / "handstand.glb", "gltf"))
    times = np.arange(601) / FPS
    np.testing.assert_allclose(read["times"], times, rtol=1e-7, atol=0)  # float32 keyframe times, seconds
    assert read["interpolation"] == {"LINEAR"}
    assert read["parents"] == {"hands": None, "hips": "hands", "feet": "hips"}
    assert sorted(read["angle"]) == ["hands", "hips"] and not read["translation"]  # the hands stay on the bar
    np.testing.assert_allclose(read["rest"]["hips"][0], [0.0, -1.0, 0.0], atol=1e-15)  # rods of length 1, hanging
    np.testing.assert_allclose(read["rest"]["feet"][0], [0.0, -1.0, 0.0], atol=1e-15)
    Q, points = expected(handstand, times)
    np.testing.assert_allclose(read["angle"]["hands"], Q[:, 0], rtol=0, atol=ANGLE_TOLERANCE)  # q
    np.testing.assert_allclose(read["angle"]["hips"], Q[:, 1], rtol=0, atol=ANGLE_TOLERANCE)  # alpha
    world = gltf_world(read)
    for k, name in enumerate(("hands", "hips", "feet")):
        np.testing.assert_allclose(world[name], points[:, k], rtol=0, atol=2 * ANGLE_TOLERANCE)
    extras = read["extras"]
    assert extras["model"] == "LazyMonkey" and extras["status"] == "CONVERGED" and extras["frames"] == 601
    assert extras["effort"] == float(handstand.effort[0]) and extras["time_range"] == [0.0, 20.0]
    assert extras["coordinates"] == ["q", "alpha"] and set(extras["joints"]) == {"hands", "hips"}


@pytest.mark.slow
def test_gltf_of_the_chain_reads_back_as_its_angles(chain_swing, tmp_path):
    needs("pygltflib")
    read = motion.read_gltf(motion.write_gltf(chain_swing, tmp_path / "chain.gltf", fps=20.0, time_range=(0.5, 2.5)))
    times = 0.5 + np.arange(41) / 20.0
    np.testing.assert_allclose(read["times"], times - 0.5, rtol=1e-7, atol=1e-12)
    Q, points = expected(chain_swing, times)
    for k, name in enumerate(("bar", "joint2", "joint3")):  # theta1, phi2, phi3
        np.testing.assert_allclose(read["angle"][name], Q[:, k], rtol=0, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(read["rest"]["joint3"][0], [0.0, -0.7, 0.0], atol=1e-15)
    np.testing.assert_allclose(read["rest"]["end"][0], [0.0, -1.3, 0.0], atol=1e-15)
    world = gltf_world(read)
    for k, name in enumerate(("bar", "joint2", "joint3", "end")):
        np.testing.assert_allclose(world[name], points[:, k], rtol=0, atol=3 * ANGLE_TOLERANCE)


def test_skeleton_of_a_branching_tree():
    sk = motion.skeleton(BRANCHING.point_names, BRANCHING.point_parents)
    assert sk.names == ("cart", "cart_to_left", "left", "hand", "cart_to_right", "right")
    assert sk.parents == (-1, 0, 1, 2, 0, 4)
    assert sk.links == (-1, 1, 2, -1, 3, -1) and sk.rotating == (1, 2, 4)
    two_roots = motion.skeleton(["a", "b", "c"], [-1, 0, -1])
    assert two_roots.names == ("origin", "a", "b", "c") and two_roots.parents == (-1, 0, 1, 0)
    with pytest.raises(ValueError, match="point_parents"):
        motion.skeleton(["a", "b"], [-1, 1])


def test_gltf_of_a_function_model_with_its_own_points(tmp_path):
    """Angles derived from points alone: the arms' absolute angles a and b, the forearm's relative b, a
    root that moves (translation channel) and an arm that changes length (translation channel)."""
    needs("pygltflib")
    solution = made_up_solution(BRANCHING, [2.0], seed=2)
    read = motion.read_gltf(motion.write_motion(solution, tmp_path / "branching.glb", "gltf", fps=25))
    times = np.arange(51) / 25
    Q, points = expected(solution, times)
    x, a, b = Q.T
    np.testing.assert_allclose(read["angle"]["cart_to_left"], a, rtol=0, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(read["angle"]["left"], b, rtol=0, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(read["angle"]["cart_to_right"], b, rtol=0, atol=ANGLE_TOLERANCE)
    assert sorted(read["translation"]) == ["cart", "right"]
    np.testing.assert_allclose(read["translation"]["cart"][:, 0], x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(read["translation"]["right"][:, 1], -(1.5 + 0.5 * np.sin(b)), rtol=0, atol=1e-6)
    np.testing.assert_allclose(read["rest"]["hand"][0], [0.0, -1.0, 0.0], atol=1e-12)
    world = gltf_world(read)
    for k, name in enumerate(BRANCHING.point_names):
        np.testing.assert_allclose(world[name], points[:, k], rtol=0, atol=1e-5)


def test_units_scale_lengths_and_keyframe_times(handstand, tmp_path):
    """A monkey of rods r = 0.5 m under g = 9.81 m/s^2: the model's time unit is sqrt(r / 3 g) s; at 30 frames
    per second of that clock the frames are 1 / (30 unit) apart in model time, the angles unchanged."""
    needs("pygltflib", "bvhio")
    unit = math.sqrt(0.5 / (3 * 9.81))
    options = {"fps": 30.0, "length_unit": 0.5, "time_unit": unit}
    read = motion.read_gltf(motion.write_motion(handstand, tmp_path / "metres.glb", "gltf", **options))
    frames = 1 + math.floor(20.0 * unit * 30.0)  # 20 model units = 2.61 s: 79 frames
    assert len(read["times"]) == frames == 79
    np.testing.assert_allclose(read["times"], np.arange(frames) / 30.0, rtol=1e-6, atol=0)
    np.testing.assert_allclose(read["rest"]["hips"][0], [0.0, -0.5, 0.0], atol=1e-15)
    Q, _ = expected(handstand, np.arange(frames) / (30.0 * unit))
    np.testing.assert_allclose(read["angle"]["hips"], Q[:, 1], rtol=0, atol=ANGLE_TOLERANCE)
    assert (read["extras"]["length_unit"], read["extras"]["time_unit"]) == (0.5, unit)
    bvh = motion.read_bvh(motion.write_motion(handstand, tmp_path / "metres.bvh", "bvh", **options))
    assert bvh["frames"] == 79 and bvh["frame_time"] == pytest.approx(1 / 30.0, rel=1e-7)
    np.testing.assert_allclose(bvh["end_sites"]["hips"], [0.0, -0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(bvh["angle"]["hips"], Q[:, 1], rtol=0, atol=ANGLE_TOLERANCE)


def run_validator(paths):
    if shutil.which("node") is None:
        pytest.skip("node is not installed (the Khronos glTF validator runs on node)")
    if not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        if shutil.which("npm") is None:
            pytest.skip("npm is not installed: cannot install the glTF validator (scripts/install.sh does)")
        install = ["npm", "install", "--prefix", str(VALIDATOR), "--no-audit", "--no-fund", "--loglevel=error"]
        done = subprocess.run(install, capture_output=True, text=True, timeout=300)
        if done.returncode != 0:
            pytest.skip(f"npm could not install the glTF validator: {done.stderr[-500:]}")
    args = ["node", str(VALIDATOR / "validate.mjs"), *map(str, paths)]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert out.returncode in (0, 1), out.stderr
    return json.loads(out.stdout)


def test_gltf_files_pass_the_khronos_validator(handstand, chain_swing, tmp_path):
    paths = [
        motion.write_motion(handstand, tmp_path / "handstand.glb", "gltf"),
        motion.write_motion(handstand, tmp_path / "handstand.gltf", "gltf", fps=12),
        motion.write_motion(chain_swing, tmp_path / "chain.glb", "gltf"),
        motion.write_motion(made_up_solution(BRANCHING, [2.0], seed=3), tmp_path / "branching.glb", "gltf"),
        motion.write_gltf(made_up_solution(BRANCHING, [2.0], seed=3), tmp_path / "one_frame.glb", fps=0.4),
    ]
    reports = run_validator(paths)
    assert len(reports) == len(paths)
    for path, report in zip(paths, reports):
        issues = report["issues"]
        messages = [(m["code"], m.get("pointer")) for m in issues["messages"]]
        assert issues["numErrors"] == 0, (path.name, messages)
        assert issues["numWarnings"] == 0 and issues["numInfos"] == 0, (path.name, messages)  # none today
        assert report["info"]["animationCount"] == 1 and report["info"]["generator"].startswith("torch-effort")
    assert reports[0]["info"]["drawCallCount"] == 3  # two rods and the feet's marker


def test_a_failed_element_is_written_with_a_warning_and_its_status(tmp_path):
    needs("pygltflib")
    solution = made_up_solution(BRANCHING, [2.0], seed=4, status=te.Status.MAX_ITERATIONS)
    with pytest.warns(UserWarning, match=r"did not converge: element 0 \(MAX_ITERATIONS\)"):
        path = motion.write_motion(solution, tmp_path / "failed.glb", "gltf")
    assert motion.read_gltf(path)["extras"]["status"] == "MAX_ITERATIONS"


def test_coarse_frames_warn_and_a_non_finite_motion_is_refused(tmp_path):
    fast = made_up_solution(BRANCHING, [2.0], seed=0, scale=3.0)  # the forearm turns 3.1 rad in half a unit
    with pytest.warns(UserWarning, match=r"^fps: joint 'left' turns by up to 3.\d+ rad between frames at fps=2.0"):
        motion.write_gltf(fast, tmp_path / "coarse.glb", fps=2.0)
    motion.write_gltf(fast, tmp_path / "fine.glb", fps=30.0)  # 0.2 rad a frame: no warning (warnings are errors)
    fast.coefficients[0, 3] = float("nan")
    for format in ("gltf", "bvh"):
        with pytest.raises(ValueError, match=rf"^element: element 0's motion is not finite .* a {format} file"):
            motion.write_motion(fast, tmp_path / f"nan.{format}", format)
    assert np.isnan(motion.read_csv(motion.write_csv(fast, tmp_path / "nan.csv"))["x"]).all()


# ---- BVH ----------------------------------------------------------------------------------------------
def bvh_motion_table(path):
    """The MOTION numbers of a BVH file as text gives them (doubles), without bvhio: ``(frames, channels)``."""
    lines = Path(path).read_text().splitlines()
    start = lines.index("MOTION") + 3
    return np.array([[float(v) for v in line.split()] for line in lines[start:]])


def test_bvh_of_the_handstand_parses_back_with_bvhio(handstand, tmp_path):
    needs("bvhio")
    path = motion.write_motion(handstand, tmp_path / "handstand.bvh", "bvh", fps=15)
    read = motion.read_bvh(path)
    assert read["frames"] == 301 and read["frame_time"] == pytest.approx(1 / 15, rel=1e-7)
    assert read["parents"] == {"hands": None, "hips": "hands"}
    assert read["channels"] == {"hands": ["Xposition", "Yposition", "Zposition", "Zrotation"], "hips": ["Zrotation"]}
    np.testing.assert_allclose(read["offset"]["hips"], [0.0, -1.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(read["end_sites"]["hips"], [0.0, -1.0, 0.0], atol=1e-7)  # the feet
    times = np.arange(301) / 15
    Q, _ = expected(handstand, times)
    np.testing.assert_allclose(read["angle"]["hands"], Q[:, 0], rtol=0, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(read["angle"]["hips"], Q[:, 1], rtol=0, atol=ANGLE_TOLERANCE)
    table = bvh_motion_table(path)  # degrees as text: exact to rounding
    assert table.shape == (301, 5)
    np.testing.assert_allclose(np.radians(table[:, 3:]), Q, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(table[:, :3], 0.0)


def test_bvh_of_a_chain_and_of_a_branching_model(chain_swing, tmp_path):
    needs("bvhio")
    read = motion.read_bvh(motion.write_bvh(chain_swing, tmp_path / "chain.bvh", time_range=(1.0, 3.0)))
    times = 1.0 + np.arange(61) / FPS
    Q, points = expected(chain_swing, times)
    assert read["parents"] == {"bar": None, "joint2": "bar", "joint3": "joint2"}
    for k, name in enumerate(("bar", "joint2", "joint3")):
        np.testing.assert_allclose(read["angle"][name], Q[:, k], rtol=0, atol=ANGLE_TOLERANCE)
    np.testing.assert_allclose(read["end_sites"]["joint3"], [0.0, -1.3, 0.0], atol=1e-7)

    solution = made_up_solution(BRANCHING, [2.0], seed=5)
    path = motion.write_bvh(solution, tmp_path / "branching.bvh", fps=10)
    read = motion.read_bvh(path)
    Q, points = expected(solution, np.arange(21) / 10)
    assert read["parents"] == {
        "cart": None,
        "cart_to_left": "cart",
        "left": "cart_to_left",
        "cart_to_right": "cart",
        "right": "cart_to_right",
    }
    assert read["channels"]["right"] == ["Xposition", "Yposition", "Zposition", "Zrotation"]  # it telescopes
    position, heading = forward_kinematics(read["parents"], read["position"], read["angle"])
    np.testing.assert_allclose(position["cart"], points[:, 0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(position["left"], points[:, 1], rtol=0, atol=1e-5)
    np.testing.assert_allclose(position["right"], points[:, 3], rtol=0, atol=1e-5)
    c, s = np.cos(heading["left"]), np.sin(heading["left"])
    end = read["end_sites"]["left"]
    hand = position["left"] + np.stack((c * end[0] - s * end[1], s * end[0] + c * end[1]), axis=1)
    np.testing.assert_allclose(hand, points[:, 2], rtol=0, atol=1e-5)


# ---- bad options ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("format", motion.FORMATS)
def test_bad_options_name_the_option(format, tmp_path):
    solution = made_up_solution(BRANCHING, [2.0, 3.0], seed=6)
    path = tmp_path / f"out.{format}"
    for fps in (0, -1.0, float("nan"), float("inf"), "30"):
        with pytest.raises(ValueError, match=r"^fps: expected a finite frame rate > 0"):
            motion.write_motion(solution, path, format, fps=fps)
    for time_range in ((-1.0, 1.0), (1.0, 2.5), (1.5, 1.0), (1.0, 1.0), 3.0):
        with pytest.raises(ValueError, match=r"^time_range: expected"):
            motion.write_motion(solution, path, format, time_range=time_range)
    for element in (2, -1, 1.0):
        with pytest.raises(ValueError, match=r"^element: expected an integer in \[0, 2\)"):
            motion.write_motion(solution, path, format, element=element)
    with pytest.raises(ValueError, match=r"^path: the folder .*missing.* does not exist"):
        motion.write_motion(solution, tmp_path / "missing" / "out", format)
    with pytest.raises(ValueError, match=r"^path: expected a file name, got the folder"):
        motion.write_motion(solution, tmp_path, format)
    for unit in ("length_unit", "time_unit"):
        with pytest.raises(ValueError, match=rf"^{unit}: expected a finite number > 0"):
            motion.write_motion(solution, path, format, **{unit: -2.0})
        if format == "csv":
            with pytest.raises(ValueError, match=rf"^{unit}: the CSV holds the model's own units"):
                motion.write_motion(solution, path, format, **{unit: 2.0})
    with pytest.raises(ValueError, match=r"^format: expected one of \('csv', 'gltf', 'bvh'\), got 'fbx'"):
        motion.write_motion(solution, path, "fbx")
    assert not path.exists()
    if format != "csv":
        with pytest.raises(ValueError, match=r"^element: .*holds one element"):
            motion.write_motion(solution, path, format, element=None)
        no_geometry = made_up_solution(te.models.SpringMasses(), [2.0])
        with pytest.raises(ValueError, match=rf"^format='{format}': SpringMasses has no geometry"):
            motion.write_motion(no_geometry, path, format)
        with pytest.raises(ValueError, match=rf"^format='{format}': SpringMasses has no geometry"):
            motion.check_motion_options(format, model=te.models.SpringMasses())
    motion.check_motion_options(format, fps=24, model=BRANCHING, path=path)
    assert not path.exists()


@pytest.mark.parametrize("format", motion.FORMATS)
def test_too_many_frames_and_another_formats_suffix_are_refused(format, tmp_path):
    """fps=1e9 over two time units once asked for a 160 GB allocation: it is refused before any frame
    is made, naming fps and max_frames; and a path ending in another format's suffix (x.csv with
    format="gltf" once silently got binary glTF) is refused, naming the path and both formats."""
    solution = made_up_solution(BRANCHING, [2.0, 3.0], seed=6)
    path = tmp_path / f"out{motion.SUFFIXES[format][0]}"
    with pytest.raises(ValueError, match=r"^fps: 1000000000.0 frames per unit of model time over element 0's 2.0 "
                       r"time units is 2000000001 frames, more than max_frames = 1000000"):  # fmt: skip
        motion.write_motion(solution, path, format, fps=1e9)
    with pytest.raises(ValueError, match=r"^fps: 30.0 frames .* is 61 frames, more than max_frames = 60"):
        motion.write_motion(solution, path, format, max_frames=60)
    with pytest.raises(ValueError, match=r"^max_frames: expected an integer >= 1, got 0"):
        motion.write_motion(solution, path, format, max_frames=0)
    if format != "csv":
        with pytest.raises(ValueError, match=r"^fps: 30.0 frames per second, 2.0 s per model time unit .* 121 frames"):
            motion.write_motion(solution, path, format, time_unit=2.0, max_frames=120)
    assert not path.exists()
    motion.write_motion(solution, path, format, max_frames=61)  # exactly as many frames as allowed
    for other, suffixes in motion.SUFFIXES.items():
        if other == format:
            continue
        wrong = tmp_path / f"wrong{suffixes[0]}"
        message = rf"^path: .*wrong\{suffixes[0]}' ends in '\{suffixes[0]}', the suffix of format='{other}', but "
        with pytest.raises(ValueError, match=message + rf"format='{format}' was asked; name it wrong\{path.suffix}"):
            motion.write_motion(solution, wrong, format)
        with pytest.raises(ValueError, match=message):
            motion.check_motion_options(format, model=BRANCHING, path=wrong)
        assert not wrong.exists()


def test_frame_times():
    np.testing.assert_array_equal(motion.frame_times(0.0, 60.0, 30.0).numpy(), np.arange(1801) / 30.0)
    assert motion.frame_times(0.0, 0.1 * 3, 10.0).tolist()[-1] == pytest.approx(0.3, abs=1e-15)  # 0.30000000000000004
    assert len(motion.frame_times(0.0, 1.05, 10.0)) == 11 and len(motion.frame_times(2.0, 2.0, 10.0)) == 1
