"""Figures, animations and the ``outputs`` config group (issue 12): the files written are opened and
checked (PNG size and pixels, SVG text, GIF frames and delays, MP4 frames), the drawn data is
compared with ``Solution.evaluate`` and ``model.points``, and every bad input is an error that names it."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException

import torch_effort as te

pytest.importorskip("matplotlib")
pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

from torch_effort.animation import animate, animation_frames  # noqa: E402
from torch_effort.cli import CONFIG_PATH, run  # noqa: E402
from torch_effort.plot import gather_sweep, main, plot_minima, plot_solution, plot_sweep, sweep_points  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TORCH_JIT_WARNING = "`torch.jit.script` is deprecated"
pytestmark = pytest.mark.filterwarnings(f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning")
FAILED_RED = (0xC0, 0x39, 0x2B)


@pytest.fixture(scope="module")
def swing():
    """Two lazy-monkey swings (q 0 -> 0.5, alpha 0 -> 0.3 in T = 3), the second with a NaN start
    (status NONFINITE_INPUT), at N_a = 3, N_p = 30: solved in well under a second."""
    model = te.models.LazyMonkey()
    start = torch.tensor([[0.0, 0.0], [float("nan"), 0.0]], dtype=torch.float64)
    pb = te.ProblemBatch(model, start, [0.5, 0.3], start_velocity=[0.2, 0.0], t1=3.0)
    solution = te.solve(te.Transcription(model, 3, 30), pb, throw=False)
    assert [s.name for s in solution.statuses()] == ["CONVERGED", "NONFINITE_INPUT"]
    return solution


@pytest.fixture(scope="module")
def toy2_tiny_solution():
    """A toy-2 solution at ``N_a = 2`` (a model without geometry, for the figures)."""
    model = te.models.SpringMasses()
    return te.solve(te.Transcription(model, 2), te.ProblemBatch(model, [0.8, 0.0], [0.3, 2.2], t1=2.0))


def pixels(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


# ---- figures ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_solution_png_draws_the_solution_and_the_failed_element(swing, tmp_path):
    fig = plot_solution(swing, tmp_path / "s.png", elements=[0, 1], n_times=50)
    rgb = pixels(tmp_path / "s.png")
    assert rgb.shape == (940, 800, 3)  # (2.2 * 4 rows + 0.6) x (3.6 * 2 columns + 0.8) inches at 100 dpi
    assert (rgb < 250).any(axis=-1).mean() > 0.03  # not blank
    assert (np.abs(rgb.astype(int) - FAILED_RED).sum(axis=-1) < 30).sum() > 50  # the failed title in red
    axes = np.array(fig.axes).reshape(4, 2)
    assert axes[0, 0].get_title().startswith("element 0: CONVERGED, F = ")
    assert axes[0, 1].get_title().startswith("element 1: NONFINITE_INPUT")
    assert axes[0, 1].title.get_color() == "#c0392b"
    # the curves are Solution.evaluate at the element's uniform times; A_p is ~0 at the nodes only
    times = swing.uniform_times(50)[:1]
    motion = swing[0].evaluate(times)
    q, alpha = axes[0, 0].lines[0], axes[0, 0].lines[1]
    np.testing.assert_allclose(q.get_xdata(), times[0].numpy(), rtol=0, atol=0)
    np.testing.assert_allclose(q.get_ydata(), motion["position"][0, :, 0].numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(alpha.get_ydata(), motion["position"][0, :, 1].numpy(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(axes[3, 0].lines[0].get_ydata(), motion["power"][0].numpy(), rtol=0, atol=1e-12)
    assert [ln.get_label() for ln in axes[0, 0].lines[:2]] == ["q [rad]", "alpha [rad]"]
    assert axes[3, 0].get_xlabel() == "t [√(r/3g)]"
    # boundary conditions: a dot at (t0, q0) and a stroke with slope q'(t0) = 0.2
    dot, stroke = axes[0, 0].lines[2], axes[0, 0].lines[3]
    assert (dot.get_xdata()[0], dot.get_ydata()[0]) == (0.0, 0.0)
    (x0, x1), (y0, y1) = stroke.get_xdata(), stroke.get_ydata()
    assert (y1 - y0) / (x1 - x0) == pytest.approx(0.2, rel=1e-12)
    assert "max |·|" in axes[1, 0].lines[0].get_label()
    # A_p at the N_p + 2 = 32 collocation nodes: the constraints the solve satisfied
    (at_nodes,) = [ln for ln in axes[1, 0].lines if ln.get_label().startswith("at the 32 collocation nodes")]
    np.testing.assert_allclose(at_nodes.get_xdata(), np.linspace(0.0, 3.0, 32), rtol=0, atol=1e-14)
    assert np.abs(at_nodes.get_ydata()).max() <= 1e-10  # the solver's constraint tolerance


def test_svg_parses_and_keeps_its_text(swing, tmp_path):
    plot_solution(swing, tmp_path / "s.svg", elements=1, quantities=["position", "velocity"], n_times=20)
    root = ET.parse(tmp_path / "s.svg").getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    text = " ".join(t.text or "" for t in root.iter("{http://www.w3.org/2000/svg}text"))
    assert "NONFINITE_INPUT" in text and "no finite values" in text


def test_sweep_plot_from_points_and_from_a_solution(toy2_tiny_solution, tmp_path):
    points = [(2.0, 5.8, "CONVERGED"), (1.0, 40.0, te.Status.CONVERGED), (2.0, 5.5, 0), (3.0, float("nan"), "STALLED")]
    fig = plot_sweep(points, tmp_path / "sweep.png")
    (ax,) = fig.axes
    best = ax.lines[0]  # through the lowest effort at each duration, in order of duration
    assert list(best.get_xdata()) == [1.0, 2.0] and list(best.get_ydata()) == [40.0, 5.5]
    assert sorted(ax.lines[1].get_ydata()) == [5.5, 5.8, 40.0]
    labels = ax.get_legend_handles_labels()[1]
    assert "converged (3)" in labels and "failed: STALLED (1)" in labels
    assert pixels(tmp_path / "sweep.png").shape == (420, 640, 3)
    assert sweep_points(toy2_tiny_solution) == [
        (2.0, float(toy2_tiny_solution.effort_converged[0]), te.Status.CONVERGED)
    ]
    fig = plot_sweep({"a": toy2_tiny_solution, "b": points}, log=True)
    assert fig.axes[0].get_yscale() == "log"


def test_minima_are_merged_and_counted(tmp_path):
    fig = plot_minima([5.0, 1.0, 1.0 + 1e-9, 2.0, (2.0, 3)], tmp_path / "m.png", failed={"MAX_ITERATIONS": 2})
    ax = fig.axes[0]
    stems = ax.lines[0]
    assert list(stems.get_xdata()) == [1.0, 2.0, 5.0] and list(stems.get_ydata()) == [2, 4, 1]
    assert "3 distinct minima from 7 converged starts" in ax.get_title() and "MAX_ITERATIONS 2" in ax.get_title()
    assert ax.get_legend_handles_labels()[1] == ["lowest: F = 1"]
    assert (pixels(tmp_path / "m.png") < 250).any(axis=-1).mean() > 0.01
    assert list(plot_minima({6.8: 2, 3.6: 1}).axes[0].lines[0].get_xdata()) == [3.6, 6.8]


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda s: plot_solution(s, "x.jpg"),
            r"path: expected a file ending in one of \['.png', '.svg'\], got 'x.jpg'",
        ),
        (lambda s: plot_solution(s, elements=[2]), r"elements: expected indices in 0..1, got 2"),
        (lambda s: plot_solution(s, elements=[0, 0]), r"elements: expected distinct indices, got \[0, 0\]"),
        (lambda s: plot_solution(s, elements=[]), "elements: expected at least one element index"),
        (lambda s: plot_solution(s, quantities=["speed"]), r"quantities: expected names from \['position'"),
        (lambda s: plot_solution(s, n_times=1), "n_times: expected an integer >= 2, got 1"),
        (lambda s: plot_sweep([]), "sweep: expected at least one point, got none"),
        (lambda s: plot_sweep([(1.0, 2.0)]), r"sweep\[0\]: expected a Solution or \(duration, effort, status\)"),
        (lambda s: plot_sweep([(0.0, 2.0, "CONVERGED")]), r"sweep\[0\]: expected a finite duration > 0, got 0.0"),
        (lambda s: plot_sweep([(1.0, 2.0, "FINE")]), r"sweep\[0\]: expected a te.Status, its name or its code"),
        (lambda s: plot_sweep({}), "sweep: expected at least one series"),
        (lambda s: plot_minima([float("nan")]), "minima: expected finite efforts"),
        (lambda s: plot_minima({1.0: 0}), "minima: expected counts as integers >= 1, got 0"),
        (lambda s: plot_minima([]), "minima: expected at least one effort"),
        (lambda s: plot_minima([1.0], rtol=-1), "rtol: expected a finite number >= 0, got -1"),
        (lambda s: animate(s, "a.gif", fps=0), "fps: expected a finite number > 0, got 0"),
        (lambda s: animate(s, "a.mp4", fps=float("nan")), "fps: expected a finite number > 0, got nan"),
        (lambda s: animate(s, "a.gif", fps=60), "fps: a GIF shows at most 50 frames per second"),
        (lambda s: animate(s, "a.gif", duration=-1.0), "duration: expected a finite number > 0, got -1.0"),
        (lambda s: animate(s, "a.gif", time_range=(1.0, 4.0)), r"time_range: expected t0 <= start < end <= t1"),
        (lambda s: animate(s, "a.gif", time_range=(2.0, 1.0)), r"time_range: expected t0 <= start < end <= t1"),
        (lambda s: animate(s, "a.gif", size=100), "size: expected a multiple of 16 >= 64 pixels, got 100"),
        (lambda s: animate(s, "a.gif", element=2), "element: expected an index in 0..1, got 2"),
        (lambda s: animate(s, "a.gif", element=1), "element: element 1 was not solved \\(NONFINITE_INPUT"),
        (lambda s: animate(s, "a.avi"), r"path: expected a file ending in one of \['.gif', '.mp4'\], got 'a.avi'"),
    ],
)
def test_bad_input_is_an_error_naming_it(swing, tmp_path, monkeypatch, call, message):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=message):
        call(swing)
    assert not list(tmp_path.iterdir())  # nothing written


def test_an_animation_of_a_model_without_geometry_names_the_option(toy2_tiny_solution, tmp_path):
    with pytest.raises(ValueError, match="animation: model SpringMasses has no geometry"):
        animate(toy2_tiny_solution, tmp_path / "a.gif")
    with pytest.raises(ValueError, match="animation: model SpringMasses has no geometry"):
        animation_frames(toy2_tiny_solution)


def test_missing_matplotlib_names_the_extra(swing, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImportError, match=r"pip install torch-effort\[plot\]"):
        plot_solution(swing)


# ---- animations ------------------------------------------------------------------------------------
def test_gif_frames_and_delays(swing, tmp_path):
    info = animate(swing, tmp_path / "a.gif", fps=25, duration=0.8, size=128)
    assert (info.n_frames, info.frame_duration_ms, info.fps, info.size) == (20, 40.0, 25.0, (128, 128))
    with Image.open(tmp_path / "a.gif") as im:
        assert (im.n_frames, im.size) == (20, (128, 128))
        delays, first, last = [], None, None
        for n in range(im.n_frames):
            im.seek(n)
            delays.append(im.info["duration"])
            frame = np.asarray(im.convert("RGB"))
            first = frame if n == 0 else first
            last = frame
    assert delays == [40] * 20
    assert (first < 250).any(axis=-1).mean() > 0.02 and (first != last).any()  # drawn, and it moves
    # 30 fps is not a whole number of centiseconds: stored as 30 ms (33.3 fps), and said so
    info = animate(swing, tmp_path / "b.gif", fps=30, duration=0.2, size=64, time_range=(1.0, 2.0))
    assert (info.n_frames, info.frame_duration_ms, info.fps, info.time_range) == (6, 30.0, 1000 / 30, (1.0, 2.0))


def test_mp4_is_readable_with_its_frame_count(swing, tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    info = animate(swing, tmp_path / "a.mp4", fps=12, duration=1.0, size=96)
    assert info.n_frames == 12
    reader = imageio.get_reader(tmp_path / "a.mp4", format="FFMPEG")
    try:
        assert reader.count_frames() == 12 and reader.get_meta_data()["fps"] == 12.0
        assert reader.get_data(0).shape == (96, 96, 3)
    finally:
        reader.close()


def test_frames_follow_the_model_points(swing):
    frames, times = animation_frames(swing, fps=10, duration=0.5, size=64)
    assert frames.shape == (5, 64, 64, 3) and frames.dtype == np.uint8
    np.testing.assert_allclose(times, np.linspace(0.0, 3.0, 5), rtol=0, atol=1e-15)
    # real time by default: one model time unit per second
    assert animation_frames(swing, fps=2, size=64)[0].shape[0] == 6
    # the hips' path drawn on a fixed square frame: the image is the same when the body is the same
    again, _ = animation_frames(swing, fps=10, duration=0.5, size=64)
    assert np.array_equal(frames, again)


# ---- gather a multirun -----------------------------------------------------------------------------
def write_results(folder: Path, model: str, points) -> None:
    folder.mkdir(parents=True)
    problems = [
        {"element": i, "duration": T, "effort_converged": F, "status": st} for i, (T, F, st) in enumerate(points)
    ]
    (folder / "results.json").write_text(json.dumps({"run": {"model": model, "model_class": "LazyMonkey"},
                                                     "problems": problems}))  # fmt: skip


def test_gather_reads_every_job(tmp_path, capsys):
    write_results(tmp_path / "0", "lazy_monkey", [(55.0, 7.1, "CONVERGED")])
    write_results(tmp_path / "1", "lazy_monkey", [(60.0, 6.8, "CONVERGED"), (65.0, "NaN", "MAX_ITERATIONS")])
    assert main(["gather", str(tmp_path), "--format", "png", "svg"]) == 0
    assert capsys.readouterr().out.split() == [
        str(tmp_path / f"effort_vs_duration.{f}") for f in ("png", "svg", "json")
    ]
    rows = json.loads((tmp_path / "effort_vs_duration.json").read_text())["points"]
    assert [(r["job"], r["duration"], r["effort_converged"], r["status"]) for r in rows] == [
        ("0", 55.0, 7.1, "CONVERGED"),
        ("1", 60.0, 6.8, "CONVERGED"),
        ("1", 65.0, "NaN", "MAX_ITERATIONS"),
    ]
    assert pixels(tmp_path / "effort_vs_duration.png").shape == (420, 640, 3)
    with pytest.raises(ValueError, match="sweep_dir: expected a folder, got"):
        gather_sweep(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="sweep_dir: no results.json below"):
        gather_sweep(tmp_path / "empty")
    with pytest.raises(ValueError, match=r"formats: expected names from \['png', 'svg'\], got \['pdf'\]"):
        gather_sweep(tmp_path, ["pdf"])


# ---- the entry point ---------------------------------------------------------------------------------
MONKEY = [
    "model=lazy_monkey",
    "problem=explicit",
    "problem.start={q:0.0,alpha:0.0}",
    "problem.end={q:0.5,alpha:0.3}",
    "problem.start_velocity={q:0.2,alpha:0.0}",
    "problem.t1=3.0",
    "transcription.n_active_modes=3",
]


def compose_config(overrides=()):
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_plot"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.mark.slow
def test_cli_writes_every_output_it_is_asked_for(tmp_path):
    small = ["outputs.animation.duration=0.5", "outputs.animation.size=64", "outputs.plot.n_times=20"]
    results = run(compose_config([*MONKEY, "outputs=all", "outputs.motion.formats=[]", *small]), tmp_path)
    outputs = ["solution.png", "solution.svg", "animation.gif", "animation.mp4"]
    assert results["run"]["outputs"] == outputs and results["run"]["complete"] is True
    assert results["problems"][0]["status"] == "CONVERGED"
    assert json.loads((tmp_path / "results.json").read_text())["run"]["outputs"] == outputs
    assert pixels(tmp_path / "solution.png").shape == (940, 440, 3)
    with Image.open(tmp_path / "animation.gif") as im:
        assert (im.n_frames, im.size, im.info["duration"]) == (10, (64, 64), 50)
    assert (tmp_path / "coefficients.pt").exists()


@pytest.mark.slow
def test_the_default_outputs_without_the_plot_extra_write_the_rest_and_say_so(tmp_path, monkeypatch, caplog):
    """The base install (no matplotlib, pillow, imageio): the default run writes its results and says in
    one line that the figure and the animation need the plot extra (it once failed before the solve).
    Asking for figures explicitly (outputs.plot.enabled=true, outputs=all, animation.when=always) is
    still an error before the solve."""
    for module in ("matplotlib", "PIL", "imageio", "imageio_ffmpeg"):
        monkeypatch.setitem(sys.modules, module, None)  # not installed
    caplog.set_level("WARNING", logger="torch_effort.cli")
    results = run(compose_config(MONKEY), tmp_path / "default")
    assert results["run"]["complete"] and results["problems"][0]["status"] == "CONVERGED"
    assert "outputs" not in results["run"]
    assert sorted(p.name for p in (tmp_path / "default").iterdir()) == ["coefficients.pt", "results.json"]
    notes = [r.getMessage() for r in caplog.records if "not written" in r.getMessage()]
    assert len(notes) == 1 and notes[0].startswith("solution.png, animation.gif not written: plots and animations")
    assert "pip install torch-effort[plot]" in notes[0]
    for overrides, label in (
        (["outputs.plot.enabled=true"], "outputs.plot"),
        (["outputs=all", "outputs.motion.formats=[]"], "outputs.plot"),
        (["outputs.plot.enabled=false", "outputs.animation.when=always"], "outputs.animation"),
    ):
        with pytest.raises(ValueError, match=rf"^{label}: plots and animations need matplotlib"):
            run(compose_config([*MONKEY, *overrides]), tmp_path / "asked")
        assert not (tmp_path / "asked" / "results.json").exists()
    with pytest.raises(ValueError, match=r"outputs.plot.enabled: expected true, false or auto, got 'sometimes'"):
        run(compose_config([*MONKEY, "outputs.plot.enabled=sometimes"]), tmp_path / "bad")


@pytest.mark.slow
def test_cli_a_batch_of_durations_draws_effort_against_duration(tmp_path):
    overrides = ["transcription.n_active_modes=2", "problem.t1=[1.5,2.0,2.5]", "outputs.plot.n_times=20"]
    results = run(compose_config(overrides), tmp_path)
    assert results["run"]["outputs"] == ["solution.png", "effort_vs_duration.png"]
    assert pixels(tmp_path / "effort_vs_duration.png").shape == (420, 640, 3)
    from torch_effort.plot import is_duration_sweep

    random = te.solve(te.Transcription(te.models.SpringMasses(), 2), te.sampling.ProblemDistribution(
        te.models.SpringMasses(), start={"q": [0, 1], "alpha": 0.0}, end={"q": 0.3, "alpha": 2.2}, t1=[1.5, 2.5]
    ).sample(3, 0))  # fmt: skip
    assert not is_duration_sweep(random)  # other boundary values differ too: not one problem's sweep


@pytest.mark.slow
def test_cli_default_output_without_geometry_and_minimal(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative run directory, as Hydra may give
    results = run(compose_config(["transcription.n_active_modes=2", "outputs.plot.n_times=20"]), "a")
    assert results["run"]["outputs"] == ["solution.png"]  # toy 2 has no geometry: no animation (when=auto)
    results = run(compose_config(["transcription.n_active_modes=2", "outputs=minimal"]), tmp_path / "b")
    assert "outputs" not in results["run"] and results["run"]["complete"] is True
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["results.json"]
    figures = ["outputs.plot.formats=[svg]", "outputs.folder=figures", "outputs.animation.when=never"]
    run(compose_config([*MONKEY, *figures]), tmp_path / "c")
    assert (tmp_path / "c" / "figures" / "solution.svg").exists()


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["outputs.animation.when=always"], "outputs.animation.when=always: model SpringMasses has no geometry"),
        (["outputs.animation.fps=0"], "outputs.animation.fps: expected a number > 0, got 0"),
        (["outputs.motion.fps=-30"], "outputs.motion.fps: expected a number > 0, got -30"),
        (["outputs.animation.fps=60"], "outputs.animation.fps: a GIF shows at most 50 frames per second"),
        (["outputs.animation.formats=[avi]"], r"outputs.animation.formats: unknown formats \['avi'\]"),
        (["outputs.plot.formats=[jpg]"], r"outputs.plot.formats: unknown formats \['jpg'\]"),
        (["outputs.motion.formats=[fbx]"], r"outputs.motion.formats: unknown formats \['fbx'\]"),
        (["outputs.animation.size=100"], "outputs.animation.size: expected a multiple of 16 >= 64"),
        (["outputs.animation.time_range=[2,1]"], r"outputs.animation.time_range: expected start < end, got \[2, 1\]"),
        (["outputs.plot.elements=[3]"], r"outputs.plot.elements: expected indices in 0..0 \(the batch\), got \[3\]"),
        (
            [*MONKEY, "outputs.animation.time_range=[1,4]"],
            r"outputs.animation.time_range: expected \[start, end\] within element 0's \[t0, t1\] = \[0, 3\]",
        ),
        (
            ["outputs.motion.formats=[csv]", "outputs.motion.fps=1e9"],
            r"outputs.motion.fps: 1000000000.0 frames per unit of model time over element 0's 2 time units is "
            r"2000000001 frames, more than 1000000",
        ),
        (["outputs.folder=../elsewhere"], "outputs.folder: expected a folder inside the run directory"),
        (["outputs.folder=blocked"], "outputs.folder: cannot write to"),
        (["outputs.results=false", "resume=true"], "resume=true needs results.json"),
    ],
)
def test_cli_bad_output_is_an_error_before_the_solve(tmp_path, overrides, message):
    (tmp_path / "blocked").write_text("a file where the folder should be")
    with pytest.raises(ValueError, match=message):
        run(compose_config(["transcription.n_active_modes=2", *overrides]), tmp_path)
    assert not (tmp_path / "results.json").exists()


def test_cli_unwritable_run_directory_and_unknown_output_name(tmp_path):
    (tmp_path / "run").write_text("a file where the run directory should be")
    with pytest.raises(ValueError, match=r"hydra.run.dir \(the run directory\): cannot write to"):
        run(compose_config(["transcription.n_active_modes=2"]), tmp_path / "run")
    with pytest.raises(ConfigCompositionException, match="Could not find 'outputs/fancy'"):
        compose_config(["outputs=fancy"])


def test_cli_motion_files_need_the_motion_module(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch_effort.motion", None)  # import fails
    with pytest.raises(ValueError, match=r"outputs.motion.formats: \['csv'\] need torch_effort.motion"):
        run(compose_config(["transcription.n_active_modes=2", "outputs.motion.formats=[csv]"]), tmp_path)
    assert not (tmp_path / "results.json").exists()


def test_cli_motion_files_call_write_motion(tmp_path, monkeypatch):
    # the wiring, with a stand-in torch_effort.motion (the real module is another branch's)
    calls = []

    def write_motion(solution, path, format, *, fps=30.0, time_range=None, element=0):
        calls.append((solution.batch_size, Path(path).name, format, fps, time_range, element))
        Path(path).write_text(format)

    monkeypatch.setitem(sys.modules, "torch_effort.motion", types.SimpleNamespace(write_motion=write_motion))
    overrides = [*MONKEY, "outputs=all", "outputs.plot.enabled=false", "outputs.animation.when=never",
                 "outputs.motion.fps=24", "outputs.motion.time_range=[0.5,2.5]"]  # fmt: skip
    results = run(compose_config(overrides), tmp_path)
    assert calls == [
        (1, "motion.csv", "csv", 24.0, (0.5, 2.5), 0),
        (1, "motion.glb", "gltf", 24.0, (0.5, 2.5), 0),
        (1, "motion.bvh", "bvh", 24.0, (0.5, 2.5), 0),
    ]
    assert results["run"]["outputs"] == ["motion.csv", "motion.glb", "motion.bvh"]
    with pytest.raises(ValueError, match=r"outputs.motion.formats: \['gltf', 'bvh'\] need a model with geometry"):
        run(compose_config(["transcription.n_active_modes=2", "outputs=all"]), tmp_path / "toy2")


@pytest.mark.slow
def test_a_duration_sweep_gathers_its_jobs(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-W", f"ignore:{TORCH_JIT_WARNING}:DeprecationWarning", "-m", "torch_effort", "-m",
           "problem.t1=1.5,2.5", "transcription.n_active_modes=2", "outputs.plot.enabled=false",
           f"hydra.sweep.dir={sweep}"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads((sweep / "effort_vs_duration.json").read_text())["points"]
    jobs = [json.loads((sweep / str(i) / "results.json").read_text())["problems"][0] for i in (0, 1)]
    assert [(r["duration"], r["effort_converged"]) for r in rows] == [(1.5, jobs[0]["effort_converged"]),
                                                                       (2.5, jobs[1]["effort_converged"])]  # fmt: skip
    assert all(math.isfinite(r["effort_converged"]) and r["status"] == "CONVERGED" for r in rows)
    assert pixels(sweep / "effort_vs_duration.png").shape == (420, 640, 3)
    assert not (sweep / "0" / "solution.png").exists()  # outputs.plot.enabled=false: no per-job figure
