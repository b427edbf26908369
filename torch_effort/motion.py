"""Motion files for other tools: CSV tables, glTF 2.0 scenes (``.glb``/``.gltf``) and BVH motion capture.

:func:`write_motion` samples one element of a :class:`~torch_effort.Solution` at a fixed frame rate
(:func:`frame_times`) and writes

* ``"csv"``: one row per frame: ``t``, the coordinates ``Q``, their rates and accelerations, the
  generalized forces ``A``, the power ``P`` and, for a model with geometry, every point's ``x`` and
  ``y``; floats as the shortest text that reads back to the same double (``repr``). ``element=None``
  writes every element into one file with an ``element`` column.
* ``"gltf"``: a glTF 2.0 scene, binary (``.glb``) or, for a path ending in ``.gltf``, JSON with the
  buffer embedded: one node per joint of the body's skeleton, a box mesh per link and one animation
  with a rotation channel (about ``z``, LINEAR) per joint, keyframe times in seconds from the first
  frame.
* ``"bvh"``: the same skeleton as a BVH hierarchy (``ROOT``/``JOINT``/``End Site``, rest offsets) and
  its ``MOTION`` (``Zrotation`` channels in degrees).

The skeleton comes from the model's geometry alone (:meth:`~torch_effort.LagrangianModel.points`,
``point_names``, ``point_parents``), so any model whose points form a planar tree can be written, not
only the built-in ones: :func:`skeleton` turns the parents into joints and :func:`pose_from_points`
turns point positions into joint angles. A joint sits at a point and turns the link from that point to
its child; its angle is the link's direction measured from straight down (``-y``), counter-clockwise
(about ``+z``), relative to the parent joint's link. For :class:`~torch_effort.models.LazyMonkey` the
joint angles are ``q`` (at the hands) and ``alpha`` (at the hips); for
:class:`~torch_effort.models.HangingChain` ``theta1`` (at the bar) then ``phi2 .. phiN``. A point with
several children gets one extra joint per child link, named ``<point>_to_<child>`` (a link rotates on
its own); a model with several roots gets one extra root ``origin`` at the origin.

Lengths are written in the model's own length unit (glTF reads it as metres) and times in its time unit
(as seconds); see docs/motion.md. :func:`read_csv`, :func:`read_gltf` (with ``pygltflib``) and
:func:`read_bvh` (with ``bvhio``) read the files back.
"""

from __future__ import annotations

import base64
import csv
import dataclasses
import importlib
import json
import math
import os
import struct
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_effort._version import __version__
from torch_effort.io import json_number, jsonable, write_atomic
from torch_effort.result import Solution, Status

__all__ = [
    "FORMATS",
    "Skeleton",
    "Pose",
    "skeleton",
    "pose_from_points",
    "frame_times",
    "check_motion_options",
    "write_motion",
    "write_csv",
    "write_gltf",
    "write_bvh",
    "read_csv",
    "read_gltf",
    "read_bvh",
]

FORMATS = ("csv", "gltf", "bvh")
# the suffixes of each format: a path ending in another format's suffix is refused (x.csv with format="gltf")
SUFFIXES = {"csv": (".csv",), "gltf": (".glb", ".gltf"), "bvh": (".bvh",)}
MAX_FRAMES = 1_000_000
"""The most frames a motion file holds per element unless told otherwise (``max_frames=``): a frame rate
of 1e9 over two time units once asked for a 160 GB allocation."""
_GENERATOR = "torch-effort"
# a link's translation is animated only when it moves by more than this (relative to the body's size):
# rounding in points() stays far below it, a link that really changes length far above
_STATIC_TOLERANCE = 1e-9
# the most a link may turn between frames before the writers warn: the shorter way round between two
# keyframes, which slerp and np.unwrap take, is the true one only below pi
_MAX_STEP = math.pi / 2


# ---- skeleton ------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Skeleton:
    """Joints of a planar tree of points, in an order where a parent comes before its children.

    Attributes:
        names: joint names (the point's name, ``<point>_to_<child>`` for the extra joint of one link
            where a point has several, ``origin`` for the extra root of several roots).
        parents: each joint's parent joint, ``-1`` for the single root (joint 0).
        points: the point each joint sits at (``-1``: the origin).
        links: the point that the joint's own link runs to; the joint turns with that link. ``-1``: the
            joint has no link of its own (a leaf, a point with several links, the origin) and keeps its
            parent's orientation.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    points: tuple[int, ...]
    links: tuple[int, ...]

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Each joint's child joints."""
        out: list[list[int]] = [[] for _ in self.names]
        for j, parent in enumerate(self.parents):
            if parent >= 0:
                out[parent].append(j)
        return tuple(tuple(c) for c in out)

    @property
    def rotating(self) -> tuple[int, ...]:
        """The joints that turn (those with a link of their own): one rotation channel each."""
        return tuple(j for j, link in enumerate(self.links) if link >= 0)


def skeleton(point_names: Sequence[str], point_parents: Sequence[int]) -> Skeleton:
    """The joints of the tree that ``point_parents`` describes (see :class:`Skeleton`).

    Args:
        point_names: ``n_points`` names.
        point_parents: each point's parent index, ``-1`` for a root; a parent comes before its child.

    Returns:
        the :class:`Skeleton`.

    Raises:
        ValueError: no points, names that repeat, lengths that differ, or a parent that is not an earlier
            point.
    """
    names, parents = tuple(point_names), tuple(int(p) for p in point_parents)
    if not names or len(parents) != len(names) or any(not -1 <= p < i for i, p in enumerate(parents)):
        raise ValueError(
            f"point_parents: expected one parent per point, each -1 or an earlier point's index, got {parents} "
            f"for points {names}"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"point_names: expected unique names, got {names}")
    kids: list[list[int]] = [[] for _ in names]
    for i, p in enumerate(parents):
        if p >= 0:
            kids[p].append(i)
    used = set(names)
    joints: list[tuple[str, int, int, int]] = []  # name, parent joint, point, link

    def fresh(name: str) -> str:
        while name in used:
            name += "_"
        used.add(name)
        return name

    roots = [i for i, p in enumerate(parents) if p < 0]
    # depth first, children in the points' order: (point, parent joint, link) where link >= 0 is the
    # extra joint at ``point`` for its link to ``link``, and -1 is the joint of ``point`` itself
    stack = [(r, -1 if len(roots) == 1 else 0, -1) for r in reversed(roots)]
    if len(roots) > 1:
        joints.append((fresh("origin"), -1, -1, -1))
    while stack:
        point, parent, link = stack.pop()
        if link >= 0:
            joints.append((fresh(f"{names[point]}_to_{names[link]}"), parent, point, link))
            stack.append((link, len(joints) - 1, -1))
            continue
        below = kids[point]
        joints.append((names[point], parent, point, below[0] if len(below) == 1 else -1))
        if len(below) == 1:
            stack.append((below[0], len(joints) - 1, -1))
        elif len(below) > 1:
            stack.extend((point, len(joints) - 1, child) for child in reversed(below))
    n, par, pts, lnk = zip(*joints)
    return Skeleton(n, par, pts, lnk)


@dataclasses.dataclass(frozen=True)
class Pose:
    """A skeleton's joints over ``N`` frames (local to each joint's parent; numpy float64).

    Attributes:
        skeleton: the joints.
        angle: ``(N, J)`` each joint's rotation about ``+z`` relative to its parent joint, radians,
            continuous in time (unwrapped) and within ``[-pi, pi]`` at the first frame; the root's is
            its absolute angle (``0`` for joints that do not turn).
        world_angle: ``(N, J)`` each joint's absolute angle, from straight down, counter-clockwise.
        translation: ``(N, J, 2)`` each joint's position in its parent joint's turned frame (the
            root's: its position in the plane).
        animated: ``(J,)`` bool: whether the translation changes over the frames (a moving root, a link
            that changes length).
    """

    skeleton: Skeleton
    angle: np.ndarray
    world_angle: np.ndarray
    translation: np.ndarray
    animated: np.ndarray


def pose_from_points(points: torch.Tensor | np.ndarray, sk: Skeleton) -> Pose:
    """Joint angles and offsets of a planar tree from its points' positions at ``N`` frames.

    A joint's absolute angle is its link's direction ``atan2(dx, -dy)`` (``0`` pointing down, positive
    counter-clockwise), unwrapped over the frames; its local angle is the difference from its
    parent's, shifted by a whole number of turns into ``[-pi, pi]`` at the first frame.

    Args:
        points: ``(N, n_points, 2)`` positions (``x`` right, ``y`` up).
        sk: the skeleton of those points (:func:`skeleton`).

    Returns:
        the :class:`Pose`.

    Raises:
        ValueError: ``points`` not ``(N, n_points, 2)`` with ``N >= 1``, or not finite.
    """
    P = points.detach().cpu().double().numpy() if isinstance(points, torch.Tensor) else np.asarray(points, float)
    n_points = 1 + max(max(sk.points), max(sk.links))
    if P.ndim != 3 or P.shape[0] < 1 or P.shape[1] < n_points or P.shape[2] != 2:
        raise ValueError(f"points: expected shape (N >= 1, {n_points}, 2), got {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError("points: expected finite positions, got NaN or infinity")
    N, J = P.shape[0], sk.n_joints
    origin = np.zeros((N, 2))
    at = np.stack([P[:, p] if p >= 0 else origin for p in sk.points], axis=1)  # (N, J, 2)
    world = np.zeros((N, J))
    for j in range(J):  # parents first: a joint without a link takes its parent's angle
        if sk.links[j] >= 0:
            d = P[:, sk.links[j]] - at[:, j]
            world[:, j] = np.unwrap(np.arctan2(d[:, 0], -d[:, 1]))
        elif sk.parents[j] >= 0:
            world[:, j] = world[:, sk.parents[j]]
    parent_world = np.stack([world[:, p] if p >= 0 else np.zeros(N) for p in sk.parents], axis=1)
    angle = world - parent_world
    angle -= 2 * math.pi * np.round(angle[:1] / (2 * math.pi))
    parent_at = np.stack([at[:, p] if p >= 0 else origin for p in sk.parents], axis=1)
    d = at - parent_at
    c, s = np.cos(parent_world), np.sin(parent_world)
    translation = np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), axis=-1)
    size = max(1.0, float(np.abs(P).max()))
    animated = np.abs(translation - translation[:1]).max(axis=(0, 2)) > _STATIC_TOLERANCE * size
    return Pose(sk, angle, world, translation, animated)


# ---- options -------------------------------------------------------------------------------------
def frame_times(start: float, end: float, fps: float) -> torch.Tensor:
    """``start + k / fps`` for ``k = 0, 1, ...`` up to ``end`` (``end`` itself when the range is a whole
    number of frames, to rounding): ``(N,)`` float64.

    Raises:
        ValueError: ``fps`` not a finite number > 0, or ``end < start``.
    """
    fps = _check_fps(fps)
    if not end >= start:
        raise ValueError(f"time_range: expected start <= end, got ({start!r}, {end!r})")
    n = math.floor((end - start) * fps * (1 + 1e-12) + 1e-9) + 1
    t = start + torch.arange(n, dtype=torch.float64) / fps
    return t.clamp(max=end)


def _check_frames(
    solution: Solution, indices: list[int], time_range: Any, fps: float, max_frames: Any, time_unit: float = 1.0
) -> None:
    """Each element's number of frames at ``fps`` (per second of the file's clock, ``time_unit`` seconds
    per model time unit) is at most ``max_frames``, before any frame is made.

    Raises:
        ValueError: naming ``fps`` (and ``max_frames``), the element and its number of frames.
    """
    if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 1:
        raise ValueError(f"max_frames: expected an integer >= 1, got {max_frames!r}")
    for i in indices:
        start, end = _range_for(solution, i, time_range)
        count = math.floor((end - start) * fps * time_unit * (1 + 1e-12) + 1e-9) + 1
        if count > max_frames:
            per = "per unit of model time" if time_unit == 1.0 else f"per second, {time_unit!r} s per model time unit"
            raise ValueError(
                f"fps: {fps!r} frames {per} over element {i}'s {end - start!r} time units is {count} frames, more "
                f"than max_frames = {max_frames}; lower fps or the time_range (or pass max_frames=)"
            )


def _check_fps(fps: Any) -> float:
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps: expected a finite frame rate > 0 (frames per unit of model time), got {fps!r}")
    return float(fps)


def _check_unit(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        what = "metres" if name == "length_unit" else "seconds"
        raise ValueError(f"{name}: expected a finite number > 0 ({what} per model unit), got {value!r}")
    return float(value)


def check_motion_options(
    format: str,
    *,
    fps: float = 30.0,
    model: Any = None,
    path: str | os.PathLike | None = None,
    length_unit: float = 1.0,
    time_unit: float = 1.0,
) -> None:
    """Check what :func:`write_motion` will be given, before a solve: the format, the frame rate, the
    units, that the model has a planar geometry where the format needs one, and that ``path`` can be
    written.

    Raises:
        ValueError: naming the option (``format``, ``fps``, ``length_unit``, ``time_unit``, ``path``) and
            what was expected.
    """
    if format not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, got {format!r}")
    _check_fps(fps)
    for name, value in (("length_unit", length_unit), ("time_unit", time_unit)):
        _check_unit(name, value)
        if format == "csv" and value != 1.0:
            raise ValueError(f"{name}: the CSV holds the model's own units (1.0), got {value!r}")
    if model is not None and format != "csv":
        _check_geometry(model, format)
    if path is not None:
        _check_path(path, format)


def _check_geometry(model: Any, format: str) -> None:
    name = type(model).__name__
    if not getattr(model, "has_geometry", False):
        raise ValueError(
            f"format={format!r}: {name} has no geometry (points(), point_names, point_parents), so there is no "
            "skeleton to write; use format='csv', or give the model points (FunctionModel: points=, point_names=)"
        )
    skeleton(model.point_names, model.point_parents)


def _check_path(path: str | os.PathLike, format: str | None = None) -> Path:
    path = Path(path)
    suffix = path.suffix.lower()
    owner = next((f for f, suffixes in SUFFIXES.items() if suffix in suffixes), None)
    if format is not None and owner is not None and owner != format:
        want = " or ".join(SUFFIXES[format])
        raise ValueError(
            f"path: {str(path)!r} ends in {suffix!r}, the suffix of format={owner!r}, but format={format!r} was asked; "
            f"name it {path.stem}{SUFFIXES[format][0]} ({want}), or ask for format={owner!r}"
        )
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise ValueError(f"path: expected a file name, got the folder {str(path)!r}")
    if not folder.is_dir():
        raise ValueError(f"path: the folder {str(folder)!r} of {str(path)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"path: {str(path)!r} cannot be written (no permission)")
    return path


def _check_element(solution: Solution, element: Any, allow_all: bool, format: str) -> list[int]:
    B = solution.batch_size
    if element is None and allow_all:
        return list(range(B))
    if isinstance(element, bool) or not isinstance(element, int) or not 0 <= element < B:
        every = " or None (every element)" if allow_all else ""
        where = "" if allow_all else f" (format={format!r} holds one element)"
        raise ValueError(f"element: expected an integer in [0, {B}){every}{where}, got {element!r}")
    return [element]


def _range_for(solution: Solution, i: int, time_range: Any) -> tuple[float, float]:
    t0, t1 = float(solution.problems.t0[i]), float(solution.problems.t1[i])
    if time_range is None:
        return t0, t1
    try:
        start, end = (float(v) for v in time_range)
    except (TypeError, ValueError):
        raise ValueError(f"time_range: expected None or (start, end), got {time_range!r}") from None
    slack = 1e-12 * max(1.0, abs(t0), abs(t1))
    if not (math.isfinite(start) and math.isfinite(end) and start < end):
        raise ValueError(f"time_range: expected finite start < end, got {time_range!r}")
    if start < t0 - slack or end > t1 + slack:
        raise ValueError(f"time_range: expected (start, end) within element {i}'s [{t0!r}, {t1!r}], got {time_range!r}")
    return max(start, t0), min(end, t1)


def _warn_unconverged(solution: Solution, indices: list[int]) -> None:
    bad = [(i, Status(int(solution.status[i])).name) for i in indices if int(solution.status[i]) != Status.CONVERGED]
    if bad:
        listed = ", ".join(f"element {i} ({name})" for i, name in bad[:5]) + (" ..." if len(bad) > 5 else "")
        warnings.warn(
            f"writing motion of {len(bad)} element(s) that did not converge: {listed}; the file holds the last "
            "iterate, not a least-effort motion",
            UserWarning,
            stacklevel=3,
        )


@dataclasses.dataclass(frozen=True)
class _Frames:
    """One element sampled at its frames: the evaluated states (numpy float64) and, with geometry, points."""

    element: int
    times: np.ndarray  # (N,)
    values: dict[str, np.ndarray]  # position/velocity/acceleration/force (N, D), power (N,)
    points: np.ndarray | None  # (N, n_points, 2|3)


def _sample(solution: Solution, indices: list[int], time_range: Any, fps: float, geometry: bool) -> list[_Frames]:
    """The elements ``indices`` at their frames, evaluated in one batch (rows padded with their last time)."""
    if not indices:
        return []
    times = [frame_times(*_range_for(solution, i, time_range), fps) for i in indices]
    width = max(len(t) for t in times)
    padded = torch.stack([torch.cat((t, t[-1:].expand(width - len(t)))) for t in times])
    part = solution[indices]
    ev = part.evaluate(padded)
    values = {k: v.detach().cpu().double().numpy() for k, v in ev.items()}
    points = None
    if geometry:
        params = {k: v[:, None] for k, v in part.problems.parameters.items()}
        points = solution.transcription.model.points(ev["position"], params).detach().cpu().double().numpy()
    return [
        _Frames(
            i,
            t.numpy(),
            {k: v[row, : len(t)] for k, v in values.items()},
            points[row, : len(t)] if points is not None else None,
        )
        for row, (i, t) in enumerate(zip(indices, times))
    ]


def _write(path: Path, data: bytes) -> Path:
    try:
        write_atomic(path, data)
    except OSError as e:
        raise ValueError(f"path: {str(path)!r} could not be written: {e}") from e
    return path


# ---- front door ----------------------------------------------------------------------------------
def write_motion(
    solution: Solution,
    path: str | os.PathLike,
    format: str,
    *,
    fps: float = 30.0,
    time_range: tuple[float, float] | None = None,
    element: int | None = 0,
    length_unit: float = 1.0,
    time_unit: float = 1.0,
    max_frames: int = MAX_FRAMES,
) -> Path:
    """Write the motion of one element (``csv``: or every element) of ``solution`` to ``path``.

    Args:
        solution: a solve's result (a failed element is written too, with a ``UserWarning``).
        path: the file to write (replaced atomically); its folder must exist.
        format: ``"csv"``, ``"gltf"`` (``.glb``, or JSON ``.gltf`` for a path with that suffix) or ``"bvh"``.
        fps: frames per unit of model time (> 0; per second of the file's clock where ``time_unit`` is
            given): frames at ``start + k / (fps * time_unit)`` in model time.
        time_range: ``(start, end)`` in model time within the element's ``[t0, t1]``; default all of it.
        element: the batch element; ``None`` for every element (CSV only, with an ``element`` column).
        length_unit: metres per model length unit (glTF and BVH; the CSV keeps the model's units).
        time_unit: seconds per model time unit (glTF and BVH), e.g. ``sqrt(r / 3 g)`` for the lazy monkey.
        max_frames: the most frames per element (default :data:`MAX_FRAMES`, a million); more is refused
            before any frame is made.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: naming the option: an unknown ``format``, ``fps <= 0`` or so large that an element
            has more than ``max_frames`` frames, a ``time_range`` outside the solution, an ``element``
            out of range, a model without geometry for ``gltf``/``bvh``, a ``path`` that cannot be
            written or whose suffix is another format's (``x.csv`` with ``format="gltf"``).
    """
    if format not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, got {format!r}")
    options = {"fps": fps, "time_range": time_range, "element": element, "max_frames": max_frames}
    if format == "csv":
        check_motion_options(format, fps=fps, length_unit=length_unit, time_unit=time_unit)
        return write_csv(solution, path, **options)
    writer = write_gltf if format == "gltf" else write_bvh
    return writer(solution, path, length_unit=length_unit, time_unit=time_unit, **options)


def write_csv(
    solution: Solution,
    path: str | os.PathLike,
    *,
    fps: float = 30.0,
    time_range: tuple[float, float] | None = None,
    element: int | None = 0,
    max_frames: int = MAX_FRAMES,
) -> Path:
    """A CSV table of the motion, one row per frame (see :func:`write_motion` for the arguments).

    Columns: ``element`` (only for ``element=None``), ``t``, then per coordinate ``c`` of the model
    ``c``, ``c_dot``, ``c_ddot``, ``A_c``, then ``P``, then for a model with geometry ``<point>_x``,
    ``<point>_y`` (and ``_z`` in space) per point, and for a planar one ``<joint>_angle`` per turning
    joint of :func:`skeleton` (radians, :func:`pose_from_points`: what the glTF and BVH files hold).
    Every float is ``repr(float)``: it reads back as the same double.

    Returns:
        ``path``.

    Raises:
        ValueError: as :func:`write_motion`.
    """
    indices = _check_element(solution, element, True, "csv")
    fps = _check_fps(fps)
    _check_frames(solution, indices, time_range, fps, max_frames)
    path = _check_path(path, "csv")
    model = solution.transcription.model
    geometry = bool(getattr(model, "has_geometry", False))
    coords = list(model.coordinates)
    header = (["element"] if element is None else []) + ["t"]
    header += coords + [f"{c}_dot" for c in coords] + [f"{c}_ddot" for c in coords] + [f"A_{c}" for c in coords]
    header.append("P")
    blocks, dim = [], 2
    sk = skeleton(model.point_names, model.point_parents) if geometry else None
    for fr in _sample(solution, indices, time_range, fps, geometry):
        i, v = fr.element, fr.values
        cols = [fr.times[:, None], v["position"], v["velocity"], v["acceleration"], v["force"], v["power"][:, None]]
        if geometry:
            dim = fr.points.shape[-1]
            cols.append(fr.points.reshape(len(fr.times), -1))
        if geometry and dim == 2:  # the joint angles the glTF and BVH files hold
            if np.isfinite(fr.points).all():
                cols.append(pose_from_points(fr.points, sk).angle[:, list(sk.rotating)])
            else:
                cols.append(np.full((len(fr.times), len(sk.rotating)), math.nan))
        block = np.concatenate(cols, axis=1)
        if element is None:
            block = np.concatenate((np.full((len(block), 1), i, dtype=float), block), axis=1)
        blocks.append(block)
    if geometry:
        header += [f"{p}_{a}" for p in model.point_names for a in "xyz"[:dim]]
        if dim == 2:
            header += [f"{sk.names[j]}_angle" for j in sk.rotating]
    if len(set(header)) != len(header):
        raise ValueError(f"CSV columns would repeat a name; the model's coordinate and point names give {header}")
    _warn_unconverged(solution, indices)
    lines = [",".join(header)]
    for block in blocks:
        for row in block.tolist():
            cells = [repr(x) for x in row]
            if element is None:
                cells[0] = str(int(row[0]))
            lines.append(",".join(cells))
    return _write(path, ("\n".join(lines) + "\n").encode())


def _planar_pose(
    solution: Solution, element: Any, time_range: Any, fps: float, format: str, length_unit: float, time_unit: float
):
    """One element's frames and pose; ``fps`` frames per second of the file, ``time_unit`` seconds per
    model time unit, translations in metres (``length_unit`` per model length unit)."""
    model = solution.transcription.model
    (i,) = _check_element(solution, element, False, format)
    fps = _check_fps(fps)
    _check_geometry(model, format)
    _range_for(solution, i, time_range)
    (fr,) = _sample(solution, [i], time_range, fps * time_unit, True)
    if fr.points.shape[-1] != 2:
        raise ValueError(
            f"format={format!r}: only planar geometry is written (points of dimension 2); "
            f"{type(model).__name__}.points gives dimension {fr.points.shape[-1]}"
        )
    if not np.isfinite(fr.points).all():
        raise ValueError(
            f"element: element {i}'s motion is not finite (status {Status(int(solution.status[i])).name}); "
            f"a {format} file cannot hold it (the CSV can)"
        )
    sk = skeleton(model.point_names, model.point_parents)
    pose = pose_from_points(fr.points, sk)
    step = np.abs(np.diff(pose.world_angle, axis=0)).max(axis=0, initial=0.0)
    if step.max(initial=0.0) > _MAX_STEP:
        j = int(step.argmax())
        warnings.warn(
            f"fps: joint {sk.names[j]!r} turns by up to {step[j]:.3g} rad between frames at fps={fps!r}; above "
            f"{_MAX_STEP:.3g} rad a viewer's interpolation (and the angles' unwrapping) may take the wrong way "
            "round: raise fps",
            UserWarning,
            stacklevel=3,
        )
    return i, fr, dataclasses.replace(pose, translation=pose.translation * length_unit)


def _metadata(
    solution: Solution, i: int, fr: _Frames, fps: float, pose: Pose, length_unit: float, time_unit: float
) -> dict[str, Any]:
    model = solution.transcription.model
    sk = pose.skeleton
    names = model.point_names
    joints = {}
    for j in sk.rotating:
        frame = f"relative to joint {sk.names[sk.parents[j]]!r}" if sk.parents[j] >= 0 else "absolute"
        joints[sk.names[j]] = (
            f"link {names[sk.points[j]]} -> {names[sk.links[j]]}: angle from straight down (-y), "
            f"counter-clockwise about +z, {frame}"
        )
    return {
        "model": type(model).__name__,
        "coordinates": list(model.coordinates),
        "parameters": {k: json_number(v[i]) for k, v in solution.problems.parameters.items()},
        "element": i,
        "status": Status(int(solution.status[i])).name,
        "effort": json_number(solution.effort[i]),
        "effort_converged": json_number(solution.effort_converged[i]),
        "time_range": [float(fr.times[0]), float(fr.times[-1])],
        "t0_t1": [float(solution.problems.t0[i]), float(solution.problems.t1[i])],
        "fps": fps,
        "frames": len(fr.times),
        "length_unit": length_unit,
        "time_unit": time_unit,
        "units": f"one model length unit is {length_unit!r} m, one model time unit {time_unit!r} s; keyframe times "
        "in seconds from the first frame; time_range and t0_t1 in model time",
        "joints": joints,
    }


# ---- glTF ----------------------------------------------------------------------------------------
_FLOAT, _USHORT = 5126, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Buffer:
    """The binary buffer of a glTF file: views and accessors appended in order, 4-byte aligned."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(self, array: np.ndarray, kind: str, target: int | None = None, bounds: bool = False) -> int:
        array = np.ascontiguousarray(array)
        component = _USHORT if array.dtype == np.uint16 else _FLOAT
        raw = array.astype("<u2" if component == _USHORT else "<f4").tobytes()
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.data.extend(raw)
        self.views.append(view)
        accessor: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(array.shape[0]),
            "type": kind,
        }
        if bounds:
            flat = array.reshape(array.shape[0], -1).astype(np.float32)
            accessor["min"] = [float(x) for x in flat.min(axis=0)]
            accessor["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _box(bottom: float, top: float, half_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box from ``y = bottom`` up to ``y = top``, ``half_width`` in ``x`` and ``z``: positions and
    normals ``(24, 3)`` (flat faces), triangle indices ``(36,)`` counter-clockwise seen from outside."""
    w = half_width
    positions, normals, indices = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u_axis, v_axis = [a for a in range(3) if a != axis]
            corners = []
            for u, v in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.zeros(3)
                p[axis] = 1 if sign > 0 else 0
                p[u_axis], p[v_axis] = u, v
                corners.append(p)
            if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), n) < 0:
                corners = corners[::-1]
            base = len(positions)
            positions.extend(corners)
            normals.extend([n] * 4)
            indices.extend([base, base + 1, base + 2, base, base + 2, base + 3])
    unit = np.array(positions)  # corners of the unit cube [0, 1]^3
    scale = np.array([2 * w, top - bottom, 2 * w])
    offset = np.array([-w, bottom, -w])
    return unit * scale + offset, np.array(normals), np.array(indices, dtype=np.uint16)


def _gltf_document(
    solution: Solution, element: Any, time_range: Any, fps: float, length_unit: float, time_unit: float
) -> tuple[dict, bytes]:
    i, fr, pose = _planar_pose(solution, element, time_range, fps, "gltf", length_unit, time_unit)
    sk = pose.skeleton
    buf = _Buffer()
    lengths = [
        float(np.hypot(*pose.translation[0, c])) if (c := _only_child(sk, j)) is not None else 0.0
        for j in range(sk.n_joints)
    ]
    half_width = 0.04 * max([x for x in lengths if x > 0] or [1.0])
    meshes, nodes = [], []
    marker = None
    for j in range(sk.n_joints):
        node: dict[str, Any] = {"name": sk.names[j]}
        x, y = pose.translation[0, j]
        if x != 0 or y != 0:
            node["translation"] = [float(x), float(y), 0.0]
        if pose.angle[0, j] != 0:
            node["rotation"] = _quaternions(pose.angle[:1, j])[0].astype(np.float32).astype(float).tolist()
        kids = sk.children[j]
        if kids:
            node["children"] = list(kids)
        if sk.links[j] >= 0 and lengths[j] > 0:
            meshes.append(_box_mesh(buf, f"link {sk.names[j]}", -lengths[j], 0.0, half_width))
            node["mesh"] = len(meshes) - 1
        elif not kids:  # an end point: a small cube marks it (and keeps the node from being empty)
            if marker is None:
                meshes.append(_box_mesh(buf, "end point", -1.5 * half_width, 1.5 * half_width, 1.5 * half_width))
                marker = len(meshes) - 1
            node["mesh"] = marker
        nodes.append(node)
    moving = np.flatnonzero(pose.animated).tolist()
    if sk.rotating or moving:  # keyframe times only where a channel uses them (an unused accessor is a warning)
        times = buf.add(((fr.times - fr.times[0]) * time_unit).astype(np.float32), "SCALAR", bounds=True)
    samplers, channels = [], []
    for j in sk.rotating:
        rotation = buf.add(_quaternions(pose.angle[:, j]), "VEC4")
        samplers.append({"input": times, "interpolation": "LINEAR", "output": rotation})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "rotation"}})
    for j in moving:
        xyz = np.concatenate((pose.translation[:, j], np.zeros((len(fr.times), 1))), axis=1)
        samplers.append({"input": times, "interpolation": "LINEAR", "output": buf.add(xyz, "VEC3")})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": j, "path": "translation"}})
    model = type(solution.transcription.model).__name__
    doc: dict[str, Any] = {
        "asset": {
            "version": "2.0",
            "generator": f"{_GENERATOR} {_version()}",
            "extras": jsonable(_metadata(solution, i, fr, fps, pose, length_unit, time_unit)),
        },
        "scene": 0,
        "scenes": [{"name": f"{model} element {i}", "nodes": [0]}],
        "nodes": nodes,
        "materials": [
            {
                "name": "link",
                "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.45, 0.2, 1.0], "metallicFactor": 0.0},
            }
        ],
        "meshes": meshes,
    }
    if channels:
        doc["animations"] = [{"name": f"{model} element {i}", "samplers": samplers, "channels": channels}]
    if not meshes:
        del doc["materials"], doc["meshes"]
    data = bytes(buf.data) + b"\0" * (-len(buf.data) % 4)
    doc["buffers"] = [{"byteLength": len(data)}]
    doc["bufferViews"] = buf.views
    doc["accessors"] = buf.accessors
    return doc, data


def _box_mesh(buf: _Buffer, name: str, bottom: float, top: float, half_width: float) -> dict[str, Any]:
    position, normal, index = _box(bottom, top, half_width)
    primitive = {
        "attributes": {
            "POSITION": buf.add(position, "VEC3", _ARRAY_BUFFER, bounds=True),
            "NORMAL": buf.add(normal, "VEC3", _ARRAY_BUFFER),
        },
        "indices": buf.add(index, "SCALAR", _ELEMENT_ARRAY_BUFFER),
        "material": 0,
    }
    return {"name": name, "primitives": [primitive]}


def _only_child(sk: Skeleton, j: int) -> int | None:
    """The child joint at the far end of joint ``j``'s link, or None when it has no link."""
    if sk.links[j] < 0:
        return None
    for c in sk.children[j]:
        if sk.points[c] == sk.links[j]:
            return c
    return None


def _quaternions(angle: np.ndarray) -> np.ndarray:
    """``(N, 4)`` float32 unit quaternions ``(x, y, z, w)`` of rotations by ``angle`` about ``+z``."""
    q = np.zeros((len(angle), 4))
    q[:, 2], q[:, 3] = np.sin(angle / 2), np.cos(angle / 2)
    q = q.astype(np.float32)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _version() -> str:
    return __version__


def write_gltf(
    solution: Solution,
    path: str | os.PathLike,
    *,
    fps: float = 30.0,
    time_range: tuple[float, float] | None = None,
    element: int = 0,
    length_unit: float = 1.0,
    time_unit: float = 1.0,
    max_frames: int = MAX_FRAMES,
) -> Path:
    """A glTF 2.0 scene of one element's motion: binary ``.glb``, or JSON ``.gltf`` (buffer embedded as a
    data URI) when ``path`` ends in ``.gltf``. See :func:`write_motion` for the arguments.

    The scene: one node per joint of :func:`skeleton` (``x``, ``y`` in the model's plane, ``z`` towards
    the viewer; glTF's ``+y`` is up, as the model's), a box mesh along each link, and an animation
    (keyframes at the frames, seconds from the first frame, LINEAR) with one rotation channel per
    turning joint (a quaternion about ``z``) and a translation channel for a moving root or a link that
    changes length. ``asset.extras`` holds the model, coordinates, parameters, element, status,
    effort, time range, frame rate and what each joint angle is.

    Returns:
        ``path``.

    Raises:
        ValueError: as :func:`write_motion`.
    """
    fps = _check_fps(fps)
    length_unit, time_unit = _check_unit("length_unit", length_unit), _check_unit("time_unit", time_unit)
    _planar_checks(solution, element, time_range, "gltf")
    _check_frames(solution, [element], time_range, fps, max_frames, time_unit)
    path_ = _check_path(path, "gltf")
    doc, data = _gltf_document(solution, element, time_range, fps, length_unit, time_unit)
    _warn_unconverged(solution, [element])
    if path_.suffix.lower() == ".gltf":
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
        return _write(path_, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    glb = struct.pack("<4sII", b"glTF", 2, total)
    glb += struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(data), b"BIN\0") + data
    return _write(path_, glb)


def _planar_checks(solution: Solution, element: Any, time_range: Any, format: str) -> None:
    """The cheap checks of :func:`_planar_pose`, before the path (the error names the first bad option)."""
    (i,) = _check_element(solution, element, False, format)
    _check_geometry(solution.transcription.model, format)
    _range_for(solution, i, time_range)


# ---- BVH -----------------------------------------------------------------------------------------
def write_bvh(
    solution: Solution,
    path: str | os.PathLike,
    *,
    fps: float = 30.0,
    time_range: tuple[float, float] | None = None,
    element: int = 0,
    length_unit: float = 1.0,
    time_unit: float = 1.0,
    max_frames: int = MAX_FRAMES,
) -> Path:
    """A BVH file of one element's motion (see :func:`write_motion` for the arguments).

    ``HIERARCHY``: the joints of :func:`skeleton` as ``ROOT``/``JOINT`` with their ``OFFSET`` at the
    first frame (model length units; ``y`` up, the model's plane is ``x``-``y``) and an ``End Site`` at
    each end point. Channels: the root ``Xposition Yposition Zposition Zrotation``; every other joint
    ``Zrotation`` (degrees, counter-clockwise about ``+z``), with ``X/Y/Zposition`` first where its
    offset changes over time. ``MOTION``: ``Frames``, ``Frame Time`` (``1 / fps``) and one line per
    frame, every number ``repr(float)``.

    Returns:
        ``path``.

    Raises:
        ValueError: as :func:`write_motion`.
    """
    fps = _check_fps(fps)
    length_unit, time_unit = _check_unit("length_unit", length_unit), _check_unit("time_unit", time_unit)
    _planar_checks(solution, element, time_range, "bvh")
    _check_frames(solution, [element], time_range, fps, max_frames, time_unit)
    path_ = _check_path(path, "bvh")
    _, fr, pose = _planar_pose(solution, element, time_range, fps, "bvh", length_unit, time_unit)
    sk = pose.skeleton
    children = sk.children
    lines = ["HIERARCHY"]
    order: list[tuple[int, bool]] = []  # joint, with position channels
    # joints that are leaves with a fixed offset become End Sites; a leaf whose offset moves is a JOINT
    end_site = [not children[j] and not pose.animated[j] and j != 0 for j in range(sk.n_joints)]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        x, y = pose.translation[0, j]
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {_num(x)} {_num(y)} 0.0")
        position = j == 0 or bool(pose.animated[j])
        channels = ["Xposition", "Yposition", "Zposition"] * position + ["Zrotation"]
        lines.append(f"{pad}  CHANNELS {len(channels)} {' '.join(channels)}")
        order.append((j, position))
        ends = [c for c in children[j] if end_site[c]]
        for c in children[j]:
            if not end_site[c]:
                emit(c, depth + 1)
        if not children[j]:
            ends_offsets = [(0.0, 0.0)]
        else:
            ends_offsets = [tuple(pose.translation[0, c]) for c in ends]
        for ex, ey in ends_offsets:
            lines.append(f"{pad}  End Site")
            lines.append(pad + "  {")
            lines.append(f"{pad}    OFFSET {_num(ex)} {_num(ey)} 0.0")
            lines.append(pad + "  }")
        lines.append(pad + "}")

    emit(0, 0)
    degrees = np.degrees(pose.angle)
    columns = []
    for j, position in order:
        if position:
            columns += [pose.translation[:, j, 0], pose.translation[:, j, 1], np.zeros(len(fr.times))]
        columns.append(degrees[:, j])
    table = np.stack(columns, axis=1)
    lines += ["MOTION", f"Frames: {len(fr.times)}", f"Frame Time: {_num(1.0 / fps)}"]
    lines += [" ".join(_num(x) for x in row) for row in table.tolist()]
    _warn_unconverged(solution, [element])
    return _write(path_, ("\n".join(lines) + "\n").encode())


def _num(x: float) -> str:
    x = float(x)
    return "0.0" if x == 0 else repr(x)  # no "-0.0" in the file


# ---- readers -------------------------------------------------------------------------------------
def _optional(module: str, function: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"{function} needs {module}: pip install 'torch-effort[motion]'") from e


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a CSV written by :func:`write_csv`: name -> ``(rows,)`` float64 array (``element``:
    int64), in file order."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    out = {}
    for k, name in enumerate(header):
        values = [r[k] for r in body]
        out[name] = np.array([int(v) for v in values]) if name == "element" else np.array([float(v) for v in values])
    return out


def read_gltf(path: str | os.PathLike) -> dict[str, Any]:
    """The first animation of a ``.glb``/``.gltf`` file, read with ``pygltflib``.

    Returns:
        dict: ``times`` ``(N,)`` keyframe times; ``angle`` joint name -> ``(N,)`` rotation about ``+z`` in
        radians from each rotation channel (unwrapped, float64 from the file's float32 quaternions);
        ``translation`` node name -> ``(N, 3)`` from each translation channel; ``rest`` node name ->
        ``(translation (3,), rotation (4,))`` as stored on the node; ``parents`` node name -> parent name
        (None for a root); ``extras`` the asset's extras; ``interpolation`` the samplers' modes.

    Raises:
        ValueError: a rotation that is not about ``z``.
    """
    pygltflib = _optional("pygltflib", "read_gltf")
    gltf = pygltflib.GLTF2().load(str(path))
    gltf.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
    blob = gltf.binary_blob()

    def read(index: int) -> np.ndarray:
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        arr = np.frombuffer(blob, dtype="<f4", count=acc.count * width, offset=start)
        return arr.reshape(acc.count, width) if width > 1 else arr.copy()

    names = [n.name for n in gltf.nodes]
    parents: dict[str, str | None] = {name: None for name in names}
    for n in gltf.nodes:
        for c in n.children or []:
            parents[names[c]] = n.name
    out: dict[str, Any] = {
        "times": None,
        "angle": {},
        "translation": {},
        "rest": {
            n.name: (np.array(n.translation or [0.0, 0.0, 0.0]), np.array(n.rotation or [0.0, 0.0, 0.0, 1.0]))
            for n in gltf.nodes
        },
        "parents": parents,
        "extras": gltf.asset.extras,
        "interpolation": set(),
    }
    animation = gltf.animations[0]
    for channel in animation.channels:
        sampler = animation.samplers[channel.sampler]
        out["times"] = read(sampler.input).astype(np.float64)
        out["interpolation"].add(sampler.interpolation)
        values = read(sampler.output).astype(np.float64)
        name = names[channel.target.node]
        if channel.target.path == "rotation":
            if np.abs(values[:, :2]).max() > 1e-7:
                raise ValueError(f"{path}: node {name!r} rotates about an axis other than z")
            out["angle"][name] = np.unwrap(2 * np.arctan2(values[:, 2], values[:, 3]))
        elif channel.target.path == "translation":
            out["translation"][name] = values
    return out


def read_bvh(path: str | os.PathLike) -> dict[str, Any]:
    """A BVH file read with ``bvhio``.

    Returns:
        dict: ``frame_time``, ``frames``; ``angle`` joint name -> ``(N,)`` rotation about ``+z`` in radians
        (from bvhio's float32 quaternions, unwrapped); ``position`` joint name -> ``(N, 3)`` (the offset
        where the joint has no position channels); ``offset`` joint name -> ``(3,)``; ``end_sites``
        joint name -> ``(3,)`` ; ``parents`` joint name -> parent name (None for the root);
        ``channels`` joint name -> channel names.
    """
    with warnings.catch_warnings():  # bvhio imports PyGLM by its old name, which PyGLM 2.8 warns about
        warnings.filterwarnings("ignore", 'Importing PyGLM via "import glm"', PendingDeprecationWarning)
        bvhio = _optional("bvhio", "read_bvh")

    container = bvhio.readAsBvh(str(path))
    out: dict[str, Any] = {
        "frame_time": container.FrameTime,
        "frames": container.FrameCount,
        "angle": {},
        "position": {},
        "offset": {},
        "end_sites": {},
        "parents": {},
        "channels": {},
    }
    stack = [(container.Root, None)]
    while stack:
        joint, parent = stack.pop()
        name = joint.Name
        out["parents"][name] = parent
        out["channels"][name] = list(joint.Channels)
        out["offset"][name] = np.array(list(joint.Offset), dtype=np.float64)
        if not joint.Children:
            out["end_sites"][name] = np.array(list(joint.EndSite), dtype=np.float64)
        quats = np.array([[k.Rotation.x, k.Rotation.y, k.Rotation.z, k.Rotation.w] for k in joint.Keyframes])
        out["angle"][name] = np.unwrap(2 * np.arctan2(quats[:, 2], quats[:, 3]))
        out["position"][name] = np.array([list(k.Position) for k in joint.Keyframes], dtype=np.float64)
        stack.extend((c, name) for c in reversed(joint.Children))
    return out
