"""Animations of the body: GIF (pillow) and MP4 (imageio with imageio-ffmpeg's own ffmpeg).

The body is drawn from the model's geometry (:meth:`~torch_effort.LagrangianModel.points`,
``point_names``, ``point_parents``): each point joined to its parent, a fixed root (the bar a chain
or the monkey hangs from) drawn as a bar, a moving root as a square, and the path of each end point
traced behind it. The axes are fixed and square and hold the whole motion; every frame shows the
time and the element's effort (its status in red when it did not converge).

Needs the ``plot`` extra (``pip install torch-effort[plot]``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torch_effort.plot import _FAILED_COLOR, _figure, _suffix_format, known_units, require_plotting
from torch_effort.result import Solution, Status

__all__ = ["ANIMATION_FORMATS", "MAX_GIF_FPS", "AnimationInfo", "animation_frames", "animate"]

ANIMATION_FORMATS = ("gif", "mp4")
"""File formats of animations (from the file's suffix)."""
MAX_GIF_FPS = 50.0
"""A GIF frame lasts a whole number of centiseconds, and browsers slow frames under 2 cs down."""


@dataclass(frozen=True)
class AnimationInfo:
    """What :func:`animate` wrote.

    Attributes:
        path: the file.
        n_frames: frames in it.
        fps: frames per second as stored (for a GIF, ``100 / centiseconds`` per frame).
        frame_duration_ms: how long each frame shows (GIF: a multiple of 10 ms).
        time_range: ``(start, end)`` model times of the first and last frame.
        size: ``(width, height)`` in pixels.
    """

    path: Path
    n_frames: int
    fps: float
    frame_duration_ms: float
    time_range: tuple[float, float]
    size: tuple[int, int]


def _positive(label: str, value, *, integer: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if ok and integer:
        ok = float(value).is_integer()
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ValueError(f"{label}: expected {kind} > 0, got {value!r}")
    return float(value)


def _check(solution: Solution, element: int, fps, duration, time_range, size, fmt: str | None):
    model = solution.transcription.model
    if not model.has_geometry:
        raise ValueError(
            f"animation: model {type(model).__name__} has no geometry (points(), point_names, point_parents), "
            "so it cannot be animated; give the model a geometry (FunctionModel: points=, point_names=) "
            "or do not ask for an animation"
        )
    B = solution.batch_size
    if isinstance(element, bool) or not isinstance(element, int) or not 0 <= element < B:
        raise ValueError(f"element: expected an index in 0..{B - 1}, got {element!r}")
    if int(solution.status[element]) == Status.NONFINITE_INPUT:
        raise ValueError(
            f"element: element {element} was not solved (NONFINITE_INPUT: {Status.NONFINITE_INPUT.message}); "
            "nothing to animate"
        )
    fps = _positive("fps", fps)
    if fmt == "gif" and fps > MAX_GIF_FPS:
        raise ValueError(
            f"fps: a GIF shows at most {MAX_GIF_FPS:g} frames per second (frames last whole centiseconds, "
            f">= 2), got {fps!r}; lower fps or write an .mp4"
        )
    t0, t1 = float(solution.problems.t0[element]), float(solution.problems.t1[element])
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise ValueError(f"element: element {element} has non-finite times (t0={t0}, t1={t1}); nothing to animate")
    if time_range is None:
        start, end = t0, t1
    else:
        if len(time_range) != 2:
            raise ValueError(f"time_range: expected (start, end), got {time_range!r}")
        start, end = (float(v) for v in time_range)
        if not (t0 <= start < end <= t1):
            raise ValueError(
                f"time_range: expected t0 <= start < end <= t1 = [{t0:g}, {t1:g}] of element {element}, "
                f"got {tuple(time_range)!r}"
            )
    duration = end - start if duration is None else _positive("duration", duration)
    size = int(_positive("size", size, integer=True))
    if size < 64 or size % 16:
        # ffmpeg's encoders work on 16-pixel macro blocks; other sizes would be resized
        raise ValueError(f"size: expected a multiple of 16 >= 64 pixels, got {size!r}")
    return fps, (start, end), duration, size


def animation_frames(
    solution: Solution,
    *,
    element: int = 0,
    fps: float = 20.0,
    duration: float | None = None,
    time_range: tuple[float, float] | None = None,
    size: int = 480,
    trail: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Render the frames of one element's motion.

    ``round(duration * fps)`` frames (at least 2) at equally spaced model times from the start to
    the end of ``time_range``, so the motion plays in ``duration`` seconds.

    Args:
        solution: a :class:`~torch_effort.Solution` whose model has a geometry.
        element: which element to draw.
        fps: frames per second of the animation (``> 0``).
        duration: playback seconds (``None``: real time, one model time unit per second).
        time_range: ``(start, end)`` model times within the element's ``[t0, t1]`` (``None``: all of it).
        size: width = height in pixels, a multiple of 16 (the MP4 encoder's block).
        trail: trace the path of each end point (a point no other point hangs from).

    Returns:
        ``(frames, times)``: ``(n_frames, size, size, 3)`` uint8 RGB and ``(n_frames,)`` model times.

    Raises:
        ValueError: a model without geometry (``animation``), an element out of range, ``fps``,
            ``duration`` or ``size`` not a positive number (size: a multiple of 16 >= 64), a
            ``time_range`` outside ``[t0, t1]`` or reversed.
        ImportError: matplotlib missing (``pip install torch-effort[plot]``).
    """
    fps, (start, end), duration, size = _check(solution, element, fps, duration, time_range, size, None)
    return _render(solution, element, fps, start, end, duration, size, trail)


def _render(solution, element, fps, start, end, duration, size, trail):
    require_plotting()
    model = solution.transcription.model
    one = solution[element]
    n_frames = max(2, round(duration * fps))
    times = torch.linspace(start, end, n_frames, dtype=one.problems.t0.dtype, device=one.problems.t0.device)
    with torch.no_grad():
        Q = one.evaluate(times)["position"][0]  # (N, D)
        parameters = {k: v[0] for k, v in one.problems.parameters.items()}
        points = model.points(Q, parameters).detach().cpu().double().numpy()[..., :2]  # (N, P, 2): x, y
    parents = list(model.point_parents)
    leaves = [i for i in range(len(parents)) if i not in parents]
    roots = [i for i, p in enumerate(parents) if p < 0]

    finite = points[np.isfinite(points).all(axis=-1)]
    if finite.size == 0:
        raise ValueError(f"element: element {element}'s motion has no finite points to draw")
    low, high = finite.min(axis=0), finite.max(axis=0)
    centre = (low + high) / 2
    half = max(float((high - low).max()) / 2, 1e-9) * 1.12 + 0.05 * max(1.0, float(np.abs(finite).max()))

    dpi = 100
    scale = size / 480  # text, lines and markers keep their proportions at any size
    fig = _figure(size / dpi, size / dpi, dpi)
    fig.set_layout_engine("none")
    ax = fig.add_axes((0.04, 0.03, 0.92, 0.82))
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_alpha(0.3)
    for r in roots:
        track = points[:, r]
        if np.ptp(track, axis=0).max() <= 1e-9 * max(1.0, half):  # a fixed pivot: the bar
            ax.plot([track[0, 0] - 0.35 * half, track[0, 0] + 0.35 * half], [track[0, 1]] * 2, color="#555555",
                    lw=5 * scale, solid_capstyle="round", zorder=1)  # fmt: skip
    links = [ax.plot([], [], "-", color="#1f4e79", lw=4 * scale, solid_capstyle="round", zorder=2)[0] for _ in parents]
    joints = ax.plot([], [], "o", color="#e67e22", mec="black", ms=7 * scale, mew=scale, zorder=3)[0]
    moving_roots = ax.plot([], [], "s", color="#555555", ms=10 * scale, zorder=3)[0]
    trails = (
        [ax.plot([], [], "-", color="#2e86c1", lw=max(0.5, scale), alpha=0.4, zorder=0)[0] for _ in leaves]
        if trail
        else []
    )

    status = Status(int(one.status[0]))
    effort = float(one.effort_converged[0])
    effort_text = f"F = {effort:.6g}" if math.isfinite(effort) else f"F = {effort}"
    unit = known_units(model).get("time")
    head = f"{type(model).__name__}, element {element}: {effort_text}"
    fig.text(0.5, 0.955, head, ha="center", va="center", fontsize=11 * scale)
    fig.text(0.5, 0.905, status.name, ha="center", va="center", fontsize=10 * scale,
             color="black" if status == Status.CONVERGED else _FAILED_COLOR)  # fmt: skip
    clock = fig.text(0.05, 0.06, "", fontsize=10 * scale, family="monospace")
    T_end = float(one.problems.t1[0])

    fixed = [r for r in roots if np.ptp(points[:, r], axis=0).max() <= 1e-9 * max(1.0, half)]
    moving = [r for r in roots if r not in fixed]
    frames = np.empty((n_frames, size, size, 3), dtype=np.uint8)
    for n in range(n_frames):
        P = points[n]
        for line, (i, p) in zip(links, enumerate(parents)):
            line.set_data(*(P[[p, i]].T if p >= 0 else ([], [])))
        joints.set_data(P[[i for i in range(len(parents)) if i not in fixed], 0],
                        P[[i for i in range(len(parents)) if i not in fixed], 1])  # fmt: skip
        moving_roots.set_data(P[moving, 0], P[moving, 1])
        for line, leaf in zip(trails, leaves):
            line.set_data(points[: n + 1, leaf, 0], points[: n + 1, leaf, 1])
        clock.set_text(f"t = {float(times[n]):7.3f} / {T_end:g}" + (f" {unit}" if unit else ""))
        fig.canvas.draw()
        frames[n] = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    return frames, times.detach().cpu().double().numpy()


def animate(
    solution: Solution,
    path: str | os.PathLike,
    *,
    element: int = 0,
    fps: float = 20.0,
    duration: float | None = None,
    time_range: tuple[float, float] | None = None,
    size: int = 480,
    trail: bool = True,
) -> AnimationInfo:
    """Write an animation of one element's motion: ``.gif`` (pillow) or ``.mp4`` (H.264, imageio-ffmpeg).

    Frames as :func:`animation_frames`. A GIF frame lasts a whole number of centiseconds, so a GIF's
    frame duration is ``10 * round(100 / fps)`` ms (``fps = 30`` is stored as 30 ms, 33.3 frames per
    second; :attr:`AnimationInfo.fps` says what was stored); an MP4 keeps ``fps`` exactly.

    Args:
        solution, element, fps, duration, time_range, size, trail: as :func:`animation_frames`.
        path: the file; its suffix picks the format.

    Returns:
        :class:`AnimationInfo`.

    Raises:
        ValueError: a suffix other than ``.gif``/``.mp4``, ``fps > 50`` for a GIF, and as
            :func:`animation_frames`.
        ImportError: pillow, imageio or imageio-ffmpeg missing (``pip install torch-effort[plot]``).
        OSError: the folder cannot be written.
    """
    path = Path(path)
    fmt = _suffix_format(path, ANIMATION_FORMATS)
    fps, (start, end), duration, size = _check(solution, element, fps, duration, time_range, size, fmt)
    require_plotting("matplotlib", *(("PIL",) if fmt == "gif" else ("imageio", "imageio_ffmpeg")))
    frames, _ = _render(solution, element, fps, start, end, duration, size, trail)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp" + path.suffix)
    if fmt == "gif":
        frame_ms = 10.0 * max(2, round(100.0 / fps))
        _write_gif(tmp, frames, frame_ms)
        stored_fps = 1000.0 / frame_ms
    else:
        frame_ms, stored_fps = 1000.0 / fps, fps
        _write_mp4(tmp, frames, fps)
    tmp.replace(path)
    return AnimationInfo(path, len(frames), stored_fps, frame_ms, (start, end), (size, size))


def _write_gif(path: Path, frames: np.ndarray, frame_ms: float) -> None:
    from PIL import Image

    # one palette for every frame, from frames across the motion (the trail's colour appears late)
    sample = frames[np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int)]
    palette = Image.fromarray(np.concatenate(list(sample), axis=0)).quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=int(frame_ms), loop=0,
                   optimize=False, disposal=1)  # fmt: skip


def _write_mp4(path: Path, frames: np.ndarray, fps: float) -> None:
    import imageio.v2 as imageio

    writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                                quality=8, macro_block_size=16, ffmpeg_log_level="error")  # fmt: skip
    try:
        for frame in frames:
            writer.append_data(frame)
    finally:
        writer.close()
