"""A device that this torch and this machine can use, or an error that says what is missing."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["check_device"]


def check_device(device: Any, argument: str = "device") -> torch.device:
    """``device`` as a :class:`torch.device`, once checked that a tensor can live there.

    Args:
        device: a device or its name (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...).
        argument: the argument's name, for the message (e.g. ``"solver.device"``).

    Returns:
        The :class:`torch.device`.

    Raises:
        ValueError: naming ``argument``, the device asked for and what is missing: a torch built
            without CUDA, no visible CUDA device, an index beyond the devices there are, or any other
            failure to place a tensor there (with torch's own message).
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"{argument}: expected a device such as 'cpu' or 'cuda', got {device!r} ({e})") from None
    if dev.type == "cpu":
        return dev
    if dev.type == "cuda":
        if torch.version.cuda is None and torch.version.hip is None:
            raise ValueError(
                f"{argument}: {str(dev)!r} needs a CUDA build of torch; this one ({torch.__version__}) has no CUDA "
                "support. Install a CUDA build (https://pytorch.org/get-started/locally/) or use 'cpu'"
            )
        count = torch.cuda.device_count()
        if count == 0:
            raise ValueError(
                f"{argument}: {str(dev)!r} needs a CUDA device, and none is visible to this torch "
                f"({torch.__version__}, CUDA {torch.version.cuda}): no GPU, no driver, or CUDA_VISIBLE_DEVICES "
                "hides them; use 'cpu'"
            )
        if dev.index is not None and dev.index >= count:
            raise ValueError(
                f"{argument}: {str(dev)!r} asks for CUDA device {dev.index}, but {count} device(s) are visible "
                f"(cuda:0 to cuda:{count - 1})"
            )
        return dev
    try:
        torch.empty(1, device=dev)
    except (RuntimeError, AssertionError) as e:  # torch asserts for a device type it was not built for
        raise ValueError(f"{argument}: no tensor can be placed on {str(dev)!r} here ({type(e).__name__}: {e})") from e
    return dev
