"""Batch-row helpers shared by the batched containers (problem data, derivatives, solver state)."""

from __future__ import annotations

import torch

__all__ = ["selects_all"]


def selects_all(index: torch.Tensor, rows: int) -> bool:
    """Whether ``index`` (integer rows or a bool mask) selects every one of ``rows`` rows in order.

    Containers' ``take`` return themselves then: gathering every row copies every tensor (measured:
    ~370 MB per iteration for the derivatives of 1024 toy-2 problems) for nothing. Callers treat what
    ``take`` returns as read-only or copy it first.
    """
    if not isinstance(index, torch.Tensor):
        return False
    if index.dtype == torch.bool:
        return index.numel() == rows and bool(index.all())
    if index.ndim != 1 or index.numel() != rows:
        return False
    return rows == 0 or bool((index == torch.arange(rows, device=index.device)).all())
