"""Files: JSON-ready values of library objects and atomic writes (shared by the CLI and datasets).

:func:`jsonable` turns tensors, numpy values, enums and dataclasses into JSON values, with non-finite
floats as the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (strict JSON, which ``float()`` reads
back); :func:`write_atomic` writes a file so that a reader, or a run killed at any moment, sees the old
contents or the new ones, never a part.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

__all__ = ["json_number", "jsonable", "describe_options", "record_differences", "ABSENT", "write_atomic", "write_json"]

ABSENT = "<absent>"
"""What :func:`record_differences` reports for a key one record lacks."""


def json_number(x: float) -> float | str:
    """``x`` as a float, or ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` when it is not finite."""
    x = float(x)
    if x == x and x not in (float("inf"), float("-inf")):
        return x
    return "NaN" if x != x else ("Infinity" if x > 0 else "-Infinity")


def jsonable(obj: Any) -> Any:
    """Tensors, numpy values, enums and dataclasses to JSON values (non-finite floats to "NaN",
    "Infinity", "-Infinity"; anything else to its ``repr``)."""
    if isinstance(obj, torch.Tensor):
        return jsonable(obj.detach().cpu().tolist())
    if hasattr(obj, "tolist") and not isinstance(obj, (list, tuple, dict, str)):
        return jsonable(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float):
        return json_number(obj)
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(dataclasses.asdict(obj))
    if hasattr(obj, "name") and hasattr(obj, "value"):  # enum
        return obj.name
    return repr(obj)


def describe_options(obj: Any) -> dict[str, Any]:
    """``{"kind": class name, **fields}`` of a frozen options dataclass (quadrature, effort rate)."""
    out: dict[str, Any] = {"kind": type(obj).__name__}
    if dataclasses.is_dataclass(obj):
        out.update(jsonable(dataclasses.asdict(obj)))
    return out


def record_differences(saved: Any, current: Any, path: str = "") -> list[tuple[str, Any, Any]]:
    """Where two JSON-like records differ: ``(dotted path, saved value, current value)`` per field,
    in the saved record's key order (then the keys only ``current`` has); a key one record lacks has
    the value :data:`ABSENT` there. Lists of equal length are compared element by element
    (``path[i]``), anything else by ``==``.

    Args:
        saved, current: the two records (dicts, lists, numbers, strings).
        path: prefix of the reported paths.

    Returns:
        The differences, empty when the records are equal.
    """
    if isinstance(saved, Mapping) and isinstance(current, Mapping):
        out = []
        for key in list(saved) + [k for k in current if k not in saved]:
            where = f"{path}.{key}" if path else str(key)
            if key not in saved or key not in current:
                out.append((where, saved.get(key, ABSENT), current.get(key, ABSENT)))
            else:
                out += record_differences(saved[key], current[key], where)
        return out
    if isinstance(saved, list) and isinstance(current, list) and len(saved) == len(current):
        return [d for i, (a, b) in enumerate(zip(saved, current)) for d in record_differences(a, b, f"{path}[{i}]")]
    return [] if saved == current else [(path, saved, current)]


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, flushed and fsynced
    before it is renamed over ``path`` (and the folder fsynced after), so that ``path`` holds the old
    bytes or the new ones whatever moment the process is killed at.

    Raises:
        OSError: the write failed (disk full, no permission); ``path`` is unchanged and the
            temporary file removed.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:  # a folder that cannot be opened (some platforms): the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_json(path: str | os.PathLike, record: Any) -> None:
    """``record`` as strict, indented JSON, written with :func:`write_atomic`."""
    write_atomic(path, (json.dumps(record, indent=2, allow_nan=False) + "\n").encode())
