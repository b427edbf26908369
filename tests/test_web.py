"""The web page (web/) in a real browser: Debian's Chromium, headless, driven by Playwright for Python.

The page is served from web/ by an ``http.server`` thread on a free localhost port; every request
it makes must go there (nothing is fetched from outside). One browser serves the whole module. What
the page computed is read from ``window.effortPage`` and checked against onnxruntime in Python (the
pose), ``Solution.evaluate`` (the glTF animation's joint rotations) and ``model.points`` (the
geometry graph); the canvas is checked on screenshots, which are written to
``$TORCH_EFFORT_WEB_ARTIFACTS`` (or pytest's temporary folder, printed).

Without playwright, Chromium or the npm packages these tests skip with what to install, except
where ``TORCH_EFFORT_REQUIRE_BROWSER=1`` (``.ci/run`` sets it): there they fail.
"""

from __future__ import annotations

import functools
import http.server
import io
import json
import math
import os
import shutil
import struct
import sys
import threading
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
WEB = REPO / "web"
MODELS = WEB / "models"
sys.path.insert(0, str(REPO / "scripts"))

import web_assets  # noqa: E402

ort = pytest.importorskip("onnxruntime")

TOLERANCE = 1e-5
BROWSER_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    # WebGL 2 on the CPU (SwiftShader through ANGLE), asked for explicitly rather than as a fallback
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 800}


def _unavailable(why: str):
    """Skip, or fail where the browser tests must run (CI sets TORCH_EFFORT_REQUIRE_BROWSER=1)."""
    if os.environ.get("TORCH_EFFORT_REQUIRE_BROWSER") == "1":
        pytest.fail(f"{why} (TORCH_EFFORT_REQUIRE_BROWSER=1: the browser tests must run here)")
    pytest.skip(why)


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    _unavailable(
        "no Chromium found: install one with `apt-get install chromium` (Debian; `chromium-browser` on Ubuntu), "
        "then rerun; the page itself runs in any browser (docs/surrogate-engines.md)"
    )


def _session(path: Path):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def _manifest() -> dict:
    return json.loads((MODELS / "index.json").read_text())


def _entry(entry_id: str) -> dict:
    return next(e for e in _manifest()["surrogates"] if e["id"] == entry_id)


# ---- the files, without a browser ---------------------------------------------------------------
@pytest.mark.slow
def test_checked_in_files_are_what_the_script_writes(tmp_path):
    """web/models is what scripts/web_assets.py writes now (rerun it after changing the surrogates,
    the export or the solver: `python scripts/web_assets.py`)."""
    web_assets.write_assets(tmp_path, web_assets.DEFAULT_STEMS)
    assert web_assets.compare_folders(MODELS, tmp_path) == []


def test_comparison_finds_a_changed_motion_and_manifest(tmp_path):
    """compare_folders reports a moved quaternion in a .glb and an edited manifest (it can fail)."""
    shutil.copytree(MODELS, tmp_path / "models")
    glb = tmp_path / "models" / "monkey_handstand.glb"
    data = bytearray(glb.read_bytes())
    size = struct.unpack_from("<I", data, 12)[0]
    at = 20 + size + 8 + len(data[20 + size + 8 :]) // 2 // 4 * 4  # a float in the middle of the binary chunk
    struct.pack_into("<f", data, at, struct.unpack_from("<f", data, at)[0] + 1e-3)
    glb.write_bytes(bytes(data))
    manifest = json.loads((tmp_path / "models" / "index.json").read_text())
    manifest["surrogates"][0]["problem"]["duration"] = 61.0
    (tmp_path / "models" / "index.json").write_text(json.dumps(manifest, indent=2))
    (tmp_path / "models" / "extra.onnx").write_bytes(b"x")
    found = web_assets.compare_folders(MODELS, tmp_path / "models")
    assert len(found) == 3, found
    assert any("monkey_handstand.glb: binary data differs by up to 0.001" in line for line in found)
    assert any("index.json.surrogates[0].problem.duration: 60.0 against 61.0" in line for line in found)
    assert any(line.startswith("extra.onnx: only in") for line in found)


def test_geometry_graph_is_the_models_points():
    """monkey_handstand.points.onnx (scripts/web_assets.py) gives LazyMonkey.points for random poses."""
    import torch_effort as te

    model = te.models.LazyMonkey()
    Q = torch.randn(3, 7, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 2
    (points,) = _session(MODELS / "monkey_handstand.points.onnx").run(None, {"position": Q.float().numpy()})
    assert points.shape == (3, 7, 3, 2)
    assert np.abs(points - model.points(Q).numpy()).max() <= TOLERANCE


# ---- the browser ------------------------------------------------------------------------------
class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # the tests' output is not the place for an access log
        pass


@pytest.fixture(scope="module")
def server():
    if not (WEB / "node_modules" / "three").is_dir() or not (WEB / "node_modules" / "onnxruntime-web").is_dir():
        _unavailable("web/node_modules is missing: run scripts/install.sh (npm install in web/)")
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(WEB)))
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed: pip install -e '.[web]' (scripts/install.sh installs it)")
    executable = _chromium()
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=executable,
            headless=True,
            args=BROWSER_ARGS,
            viewport=VIEWPORT,
        )
        yield context
        context.close()


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    folder = os.environ.get("TORCH_EFFORT_WEB_ARTIFACTS")
    path = Path(folder) if folder else tmp_path_factory.mktemp("web-screenshots")
    path.mkdir(parents=True, exist_ok=True)
    print(f"\nweb page screenshots: {path}")
    return path


class _Page:
    """One loaded page, with what it logged and every request it made."""

    def __init__(self, context, url: str) -> None:
        self.page = context.new_page()
        self.console_errors: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.console_errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.console_errors.append(f"uncaught: {e}"))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(f"{url}/index.html")
        self.page.wait_for_function("window.effortPage && window.effortPage.ready", timeout=60_000)

    def js(self, expression: str, arg=None):
        return self.page.evaluate(expression, arg)

    def select(self, entry_id: str, *, through_the_menu: bool = False) -> None:
        """Select a surrogate (through the page's menu, or its API, which also resets the controls to
        the entry's problem when it is already selected) and wait until it is loaded."""
        if through_the_menu:
            self.page.select_option("#surrogate-select", entry_id)
        else:
            self.js("id => window.effortPage.select(id)", entry_id)
        self.page.wait_for_function(
            "id => window.effortPage.entry === id && window.effortPage.motion && !window.effortPage.busy",
            arg=entry_id,
            timeout=30_000,
        )
        self.js("window.effortPage.settle()")

    def fill(self, values: dict[str, str]) -> None:
        for name, text in values.items():
            self.page.fill(f'#controls input.value[data-name="{name}"]', text)

    def compute(self) -> None:
        """Press "Pose it" and wait until the page has computed the motion, refused the inputs or failed."""
        done = "(p => p.computed + p.refused + p.failed)(window.effortPage)"
        before = self.js(done)
        self.page.click("#compute")
        self.page.wait_for_function(f"b => {done} > b", arg=before, timeout=30_000)
        self.js("window.effortPage.settle()")


@pytest.fixture(scope="module")
def page(browser, server):
    loaded = _Page(browser, server)
    yield loaded
    loaded.page.close()


@pytest.fixture(autouse=True)
def _no_console_errors(request):
    """Every browser test ends with no console error and no request that left the local server."""
    yield
    if "page" not in request.fixturenames:
        return
    loaded = request.getfixturevalue("page")
    errors, loaded.console_errors[:] = list(loaded.console_errors), []
    assert errors == [], f"console errors: {errors}"
    outside = [
        u for u in loaded.requests if urlparse(u).scheme not in ("data", "blob") and urlparse(u).hostname != "127.0.0.1"
    ]
    assert outside == [], f"requests outside the local server: {outside}"


def _inside(entry: dict, fraction: float) -> dict[str, str]:
    """Inputs a fraction of the way through every training range (fixed ones at their value), as text."""
    metadata = json.loads((MODELS / f"{entry['pose']}.json").read_text())["metadata"]
    names = json.loads(metadata["torch_effort.input_names"])
    ranges = json.loads(metadata["torch_effort.training_ranges"])
    return {n: repr(lo + fraction * (hi - lo)) for n, lo, hi in zip(names, ranges["min"], ranges["max"])}


def _pose(entry: dict, inputs, times):
    session = _session(MODELS / entry["pose"])
    return session.run(
        ["position", "velocity"],
        {"inputs": np.asarray(inputs, dtype=np.float32)[None], "times": np.asarray(times, dtype=np.float32)[None]},
    )


def test_page_reads_the_layout_from_the_files(page):
    """The page lists the manifest's surrogates and reads each pose graph's metadata from the .onnx
    itself: the same as the export's sidecar."""
    listed = page.js("[...document.querySelectorAll('#surrogate-select option')].map(o => o.value)")
    assert listed == [e["id"] for e in _manifest()["surrogates"]] == ["monkey_handstand", "toy2", "monkey_posture"]
    for entry_id in listed:
        page.select(entry_id, through_the_menu=True)
        layout = page.js("window.effortPage.layout")
        assert layout["metadata"] == json.loads((MODELS / f"{entry_id}.pose.onnx.json").read_text())["metadata"]
        assert layout["coordinates"] == ["q", "alpha"]
        assert page.js("window.effortPage.messages") == []
    page.select("toy2")
    assert page.js("window.effortPage.geometry") is None  # toy 2: SpringMasses has no points
    assert "SpringMasses has no geometry" in page.page.inner_text("#no-body")
    page.select("monkey_handstand")
    assert page.js("window.effortPage.geometry") == {
        "file": "monkey_handstand.points.onnx",
        "pointNames": ["hands", "hips", "feet"],
        "parents": [-1, 0, 1],
        "dimension": 2,
    }


@pytest.mark.parametrize("entry_id", ["monkey_handstand", "toy2"])
def test_pose_matches_onnxruntime(page, entry_id):
    """Controls set through the page; its pose (601 frames, and one frame at a scrubbed time) equals
    onnxruntime in Python on the same inputs and times, and the body its geometry graph drew equals
    model.points."""
    entry = _entry(entry_id)
    page.select(entry_id)
    typed = _inside(entry, 0.3)
    page.fill(typed)
    page.compute()
    assert page.js("window.effortPage.messages") == []
    motion = page.js("window.effortPage.motion")
    names = list(typed)
    assert motion["inputs"] == [float(np.float32(float(typed[n]))) for n in names]
    assert motion["dims"] == [1, 601, 2]
    duration = float(typed["duration"])
    assert motion["times"][0] == 0 and motion["times"][-1] == float(np.float32(duration))
    position, velocity = _pose(entry, motion["inputs"], motion["times"])
    assert np.abs(np.array(motion["position"]).reshape(1, 601, 2) - position).max() <= TOLERANCE
    assert np.abs(np.array(motion["velocity"]).reshape(1, 601, 2) - velocity).max() <= TOLERANCE
    t = 0.37 * duration
    page.js("t => window.effortPage.seek(t)", t)
    last = page.js("window.effortPage.lastPose")
    assert last["times"] == [float(np.float32(t))]
    position_t, _ = _pose(entry, last["inputs"], last["times"])
    assert np.abs(np.array(last["position"]) - position_t.ravel()).max() <= TOLERANCE
    if entry["points"]:
        import torch_effort as te

        model = te.models.LazyMonkey()
        want = model.points(torch.as_tensor(position, dtype=torch.float64)).numpy()  # (1, 601, 3, 2)
        got = np.array(motion["points"]["data"]).reshape(motion["points"]["dims"])
        assert np.abs(got - want).max() <= TOLERANCE
        now = np.array(last["points"]["data"]).reshape(last["points"]["dims"])
        assert np.abs(now - model.points(torch.as_tensor(position_t, dtype=torch.float64)).numpy()).max() <= TOLERANCE


@pytest.fixture(scope="module")
def handstand_solution():
    """The solve behind web/models/monkey_handstand.glb (scripts/web_assets.py)."""
    from surrogate import ARTIFACTS
    from surrogate.network import SurrogateNetwork

    network = SurrogateNetwork.load(ARTIFACTS / "monkey_handstand")
    return web_assets.solve_default(str(ARTIFACTS / "monkey_handstand"), network)


def _angle_error(got, want) -> float:
    """Largest difference of angles, modulo 2 pi (a rotation is one)."""
    difference = np.asarray(got, dtype=np.float64) - np.asarray(want, dtype=np.float64)
    return float(np.abs((difference + math.pi) % (2 * math.pi) - math.pi).max())


def _sampled(page, seconds):
    return page.js("s => window.effortPage.sampleGltf(s)", list(seconds))


def test_gltf_rotations_match_solution(page, handstand_solution):
    """The sample .glb, loaded by GLTFLoader and played by an AnimationMixer in the page: the joints'
    rotations at keyframe times equal Solution.evaluate (hands: q, hips: alpha)."""
    page.select("monkey_handstand")
    gltf = page.js("window.effortPage.gltf")
    assert gltf["name"] == "monkey_handstand.glb" and gltf["joints"] == ["hands", "hips"]
    assert gltf["extras"]["status"] == "CONVERGED" and gltf["extras"]["frames"] == 1801
    assert gltf["duration"] == pytest.approx(60.0, abs=1e-5)
    frames = np.array([0, 1, 77, 450, 901, 1357, 1799, 1800])
    seconds = frames / 30.0
    angles = _sampled(page, seconds)
    Q = handstand_solution.evaluate(torch.as_tensor(seconds, dtype=torch.float64))["position"][0].numpy()
    assert _angle_error(angles["hands"], Q[:, 0]) <= TOLERANCE
    assert _angle_error(angles["hips"], Q[:, 1]) <= TOLERANCE
    assert abs(gltf["extras"]["effort_converged"] - float(handstand_solution.effort_converged[0])) <= 1e-9


def test_gltf_opened_from_disk(page, tmp_path):
    """A .glb a user opens from disk (written here by write_motion from another solve) plays too."""
    import torch_effort as te
    from torch_effort import motion

    model = te.models.LazyMonkey()
    problem = te.ProblemBatch(model, [0.0, 0.0], [math.pi, 0.0], t0=0.0, t1=20.0)
    solution = te.solve(te.Transcription(model, 4, 40, power="paper"), problem)
    path = tmp_path / "my_handstand.glb"
    motion.write_motion(solution, path, "gltf", fps=24.0)
    page.select("monkey_handstand")
    page.page.set_input_files("#open-motion", str(path))
    page.page.wait_for_function("window.effortPage.gltf && window.effortPage.gltf.name === 'my_handstand.glb'")
    assert page.js("window.effortPage.messages") == []
    assert page.js("window.effortPage.gltf.duration") == pytest.approx(20.0, abs=1e-5)
    seconds = np.array([0, 5, 233, 480]) / 24.0
    angles = _sampled(page, seconds)
    Q = solution.evaluate(torch.as_tensor(seconds, dtype=torch.float64))["position"][0].numpy()
    assert _angle_error(angles["hands"], Q[:, 0]) <= TOLERANCE
    assert _angle_error(angles["hips"], Q[:, 1]) <= TOLERANCE
    page.page.select_option("#motion-select", "none")
    page.page.wait_for_function("window.effortPage.gltf === null")
    # the same file dropped on the view
    page.js(
        """async bytes => {
            const transfer = new DataTransfer();
            transfer.items.add(new File([new Uint8Array(bytes)], "dropped.glb"));
            const drop = new DragEvent("drop", { dataTransfer: transfer, bubbles: true });
            document.getElementById("view-box").dispatchEvent(drop);
        }""",
        list(path.read_bytes()),
    )
    page.page.wait_for_function("window.effortPage.gltf && window.effortPage.gltf.name === 'dropped.glb'")
    assert _angle_error(_sampled(page, seconds)["hips"], Q[:, 1]) <= TOLERANCE


def test_transport_keyboard_and_layout(page):
    """Play and pause (button and space bar), the scrub bar, the arrow keys, and the glTF placed on the
    body instead of beside it."""
    page.select("monkey_handstand")
    page.page.click("#play")
    page.page.wait_for_function("window.effortPage.playing && window.effortPage.time > 0")
    page.page.click("#play")
    assert not page.js("window.effortPage.playing")
    page.page.locator("#scrub").evaluate("el => { el.value = '500'; el.dispatchEvent(new Event('input')); }")
    page.page.wait_for_function("window.effortPage.lastPose && Math.abs(window.effortPage.lastPose.time - 30) < 1e-6")
    page.page.locator("body").press("ArrowRight")
    page.page.wait_for_function("Math.abs(window.effortPage.time - 30.1) < 1e-9")
    page.page.locator("body").press("Space")
    page.page.wait_for_function("window.effortPage.playing")
    page.page.locator("body").press("Space")
    assert not page.js("window.effortPage.playing")
    assert "right, glTF monkey_handstand.glb" in page.page.inner_text("#overlay")
    page.page.select_option("#layout", "overlay")
    page.page.wait_for_function("document.getElementById('overlay').textContent.includes('overlaid, glTF')")
    page.page.select_option("#layout", "side")


def _png(data: bytes) -> np.ndarray:
    image = pytest.importorskip("PIL.Image")
    return np.asarray(image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)


def _drawn(pixels: np.ndarray) -> int:
    """How many distinct colours a screenshot has (a blank canvas has one)."""
    return len(np.unique(pixels.reshape(-1, 3), axis=0))


def test_canvas_is_drawn_and_moves(page, artifacts):
    """Screenshots of the three.js canvas at two times: drawn (many colours, not the background
    alone) and different; the whole page is written beside them (docs/images/web-page.png is one)."""
    page.select("monkey_handstand")
    page.page.select_option("#motion-select", "0")
    page.page.wait_for_function("window.effortPage.gltf && window.effortPage.gltf.name === 'monkey_handstand.glb'")
    shots = {}
    for name, t in (("start", 0.0), ("middle", 30.0)):
        page.js("t => window.effortPage.seek(t)", t)
        page.page.wait_for_timeout(100)  # the composited frame after the render
        shots[name] = page.page.locator("#view").screenshot(path=str(artifacts / f"view-monkey-{name}.png"))
    page.js("document.getElementById('panel').scrollTop = 0")
    page.page.screenshot(path=str(artifacts / "page-monkey-middle.png"))
    start, middle = _png(shots["start"]), _png(shots["middle"])
    assert start.shape[0] > 300 and start.shape[1] > 600
    assert _drawn(start) > 50 and _drawn(middle) > 50
    background = np.array([0xF7, 0xF7, 0xF4])
    assert (np.abs(middle - background).sum(axis=-1) > 30).mean() > 0.01  # more than 1% of the pixels drawn
    moved = (np.abs(start - middle).sum(axis=-1) > 30).mean()
    assert moved > 0.005, f"only {moved:.4f} of the pixels changed between t = 0 and t = 30"
    page.select("toy2")
    page.js("window.effortPage.seek(1.0)")
    page.page.wait_for_timeout(100)
    toy = _png(page.page.locator("#view").screenshot(path=str(artifacts / "view-toy2.png")))
    assert _drawn(toy) > 20
    page.js("document.getElementById('panel').scrollTop = 0")
    page.page.screenshot(path=str(artifacts / "page-toy2.png"))


REFUSED = [
    ("duration", "100", "duration: 100 is outside what the surrogate was trained on (the training range is [55, 65])"),
    ("duration", "abc", 'duration: "abc" is not a number'),
    ("duration", "", "duration: empty: expected a number"),
    ("start.q", "nan", 'start.q: "nan" is not a number'),
    ("start.q", "1e999", 'start.q: "1e999" is not a finite number'),
    ("end.q", "0x10", 'end.q: "0x10" is not a number'),
    ("end.q", "3", "end.q: 3 is outside what the surrogate was trained on (the training range is [3.12"),
    ("start_velocity.q", "0.1", "start_velocity.q: 0.1 is outside what the surrogate was trained on (fixed at 0 in "),
]


@pytest.mark.parametrize("name, text, message", REFUSED, ids=[f"{n}={t!r}" for n, t, _ in REFUSED])
def test_bad_inputs_are_refused_with_a_message(page, name, text, message):
    """An out-of-range or malformed value: a visible message naming the input and why, the field
    marked, the motion unchanged (no NaN drawn); a good value clears it."""
    page.select("monkey_handstand")
    before = page.js("window.effortPage.motion")
    page.fill({name: text})
    page.compute()
    shown = page.page.locator("#messages")
    assert shown.is_visible()
    assert message in shown.inner_text(), shown.inner_text()
    assert page.page.get_attribute(f'#controls input.value[data-name="{name}"]', "aria-invalid") == "true"
    after = page.js("window.effortPage.motion")
    assert after["inputs"] == before["inputs"] and after["position"] == before["position"]
    assert all(math.isfinite(v) for v in after["position"])
    page.fill({name: {"duration": "60", "start.q": "0", "end.q": "3.14", "start_velocity.q": "0"}[name]})
    page.compute()
    assert not shown.is_visible()
    assert page.js("window.effortPage.messages") == []


def test_bad_files_are_refused_with_a_message(page, tmp_path):
    """A file that is not glTF, and one that is not ONNX, opened from disk: a message, nothing changed."""
    page.select("monkey_handstand")
    (tmp_path / "broken.glb").write_bytes(b"glTF\x02\x00\x00\x00not really")
    page.page.set_input_files("#open-motion", str(tmp_path / "broken.glb"))
    page.page.wait_for_function("window.effortPage.messages.length > 0")
    assert "broken.glb: not a readable glTF file" in page.page.inner_text("#messages")
    (tmp_path / "broken.onnx").write_bytes(b"\x08\x08\x12\x03abc\xff\xff")
    page.page.set_input_files("#open-surrogate", str(tmp_path / "broken.onnx"))
    page.page.wait_for_function("window.effortPage.messages.some(m => m.includes('broken.onnx'))")
    assert "broken.onnx: not an ONNX model" in page.page.inner_text("#messages")
    assert page.js("window.effortPage.entry") == "monkey_handstand"
    page.select("toy2")  # a good selection clears the messages
    assert page.js("window.effortPage.messages") == []


def _hypotheses_graph(path: Path, K: int = 3) -> np.ndarray:
    """The monkey's pose graph grown into K hypotheses with predicted efforts, as a posture-to-posture
    surrogate would be: position and velocity (batch, K, frames, D), hypothesis k scaled by 1 + k/10,
    and effort (batch, K) = inputs @ W. Returns W."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    model = onnx.load(str(MODELS / "monkey_handstand.pose.onnx"))
    graph = model.graph
    renamed = {"position": "position_one", "velocity": "velocity_one"}
    for node in graph.node:
        node.input[:] = [renamed.get(i, i) for i in node.input]
        node.output[:] = [renamed.get(o, o) for o in node.output]
    n_inputs = graph.input[0].type.tensor_type.shape.dim[1].dim_value
    weights = np.linspace(0.01, 0.05, n_inputs * K, dtype=np.float32).reshape(n_inputs, K)
    graph.initializer.extend(
        [
            numpy_helper.from_array(weights, "effort_weights"),
            numpy_helper.from_array(np.array([1], dtype=np.int64), "hypothesis_axis"),
            *[numpy_helper.from_array(np.array(1 + k / 10, dtype=np.float32), f"scale_{k}") for k in range(K)],
        ]
    )
    for name in ("position", "velocity"):
        parts = []
        for k in range(K):
            graph.node.append(helper.make_node("Mul", [f"{name}_one", f"scale_{k}"], [f"{name}_{k}"]))
            graph.node.append(helper.make_node("Unsqueeze", [f"{name}_{k}", "hypothesis_axis"], [f"{name}_{k}_"]))
            parts.append(f"{name}_{k}_")
        graph.node.append(helper.make_node("Concat", parts, [name], axis=1))
    graph.node.append(helper.make_node("MatMul", ["inputs", "effort_weights"], ["effort"]))
    del graph.output[:]
    shape = ["batch", K, "frames", 2]
    graph.output.extend(
        [
            helper.make_tensor_value_info("position", TensorProto.FLOAT, shape),
            helper.make_tensor_value_info("velocity", TensorProto.FLOAT, shape),
            helper.make_tensor_value_info("effort", TensorProto.FLOAT, ["batch", K]),
        ]
    )
    entry = model.metadata_props.add()
    entry.key, entry.value = "torch_effort.hypotheses", str(K)
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))
    return weights


def test_hypotheses_and_predicted_effort(page, tmp_path, artifacts):
    """A pose graph with K hypotheses and an effort output, opened from disk, is one more surrogate:
    K bodies (the geometry of its model found among the page's), one effort per hypothesis in the
    table, all equal to onnxruntime in Python."""
    path = tmp_path / "monkey_hypotheses.pose.onnx"
    weights = _hypotheses_graph(path)
    page.page.set_input_files("#open-surrogate", str(path))
    page.page.wait_for_function(
        "window.effortPage.entry === 'file:monkey_hypotheses.pose.onnx' && window.effortPage.motion", timeout=30_000
    )
    page.js("window.effortPage.settle()")
    assert page.js("window.effortPage.messages") == []
    assert page.js("window.effortPage.geometry.file") == "monkey_handstand.points.onnx"
    motion = page.js("window.effortPage.motion")
    assert motion["dims"] == [3, 601, 2]
    inputs = np.asarray(motion["inputs"], dtype=np.float32)[None]
    times = np.asarray(motion["times"], dtype=np.float32)[None]
    position, effort = _session(path).run(["position", "effort"], {"inputs": inputs, "times": times})
    assert np.abs(np.array(motion["position"]).reshape(3, 601, 2) - position[0]).max() <= TOLERANCE
    assert np.abs(np.array(motion["effort"]) - effort[0]).max() <= TOLERANCE * max(1.0, float(np.abs(effort).max()))
    assert np.allclose(effort[0], inputs[0].astype(np.float64) @ weights, rtol=1e-5)
    rows = page.page.locator("#effort-rows tr")
    assert rows.count() == 3
    shown = [float(rows.nth(k).locator("td").nth(1).inner_text()) for k in range(3)]
    assert np.allclose(shown, effort[0], rtol=1e-3)
    rows.nth(2).click()
    assert page.page.get_attribute("#effort-rows tr:nth-child(3)", "class") == "selected"
    assert "hypothesis 3 of 3" in page.page.inner_text("#overlay")
    page.js("window.effortPage.seek(40)")
    page.page.wait_for_timeout(100)
    page.page.screenshot(path=str(artifacts / "page-hypotheses.png"))


def test_frame_cost(page, artifacts):
    """Prints the per-frame cost in this headless run: one pose evaluation (batch 1, 60 frames) and
    frames per second while the animation plays (a measurement, not a timing assertion)."""
    page.select("monkey_handstand")
    page.page.select_option("#motion-select", "0")
    page.page.wait_for_function("window.effortPage.gltf !== null")
    cost = page.js("window.effortPage.benchmark({frames: 60, repeats: 200, rounds: 5})")
    page.js("window.effortPage.play()")
    page.page.wait_for_timeout(3000)
    timings = page.js("window.effortPage.timings")
    page.js("window.effortPage.pause()")
    assert cost["pose_best_ms"] > 0 and math.isfinite(cost["pose_median_ms"])
    assert timings["fps"] is not None and timings["fps"] > 0
    report = {"pose_60_frames": cost, "animating": timings, "load_average": os.getloadavg()}
    (artifacts / "frame-cost.json").write_text(json.dumps(report, indent=2))
    print(
        f"\npose graph, batch 1, 60 frames: best {cost['pose_best_ms']:.3f} ms, median {cost['pose_median_ms']:.3f} ms "
        f"per run (rounds of 200); geometry graph {cost['points_best_ms']:.3f} ms; animating: {timings['fps']:.1f} "
        f"frames/s, {timings['updatesPerSecond']:.1f} pose updates/s, per-frame pose {timings['poseMedianMs']} ms "
        f"(timer 0.1 ms); load average {os.getloadavg()[0]:.2f}"
    )


def test_non_finite_pose_is_refused(page, tmp_path):
    """A pose graph that gives NaN (here the hand-stand's with its positions times NaN) is refused
    with a message, not drawn."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load(str(MODELS / "monkey_handstand.pose.onnx"))
    for node in model.graph.node:
        node.input[:] = ["position_one" if i == "position" else i for i in node.input]
        node.output[:] = ["position_one" if o == "position" else o for o in node.output]
    model.graph.initializer.append(numpy_helper.from_array(np.array(np.nan, dtype=np.float32), "not_a_number"))
    model.graph.node.append(helper.make_node("Mul", ["position_one", "not_a_number"], ["position"]))
    onnx.checker.check_model(model, full_check=True)
    path = tmp_path / "nan.pose.onnx"
    onnx.save(model, str(path))
    failed = page.js("window.effortPage.failed")
    page.page.set_input_files("#open-surrogate", str(path))
    page.page.wait_for_function("f => window.effortPage.failed > f", arg=failed, timeout=30_000)
    assert (
        "nan.pose.onnx: the pose graph gave a non-finite position (element 0); nothing drawn"
        in page.page.inner_text("#messages")
    )
    assert page.js("window.effortPage.motion") is None
