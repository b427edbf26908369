"""Batched linear algebra used by the solver.

Workaround, kept inside the library: batched LAPACK calls through oneMKL have been seen to print
"oneMKL ERROR: Parameter 6 was incorrect on entry to DLASWP" and hang with 2 threads (LU with row
pivoting). The solver therefore never uses LU: it factorises with Cholesky (no pivoting), and every
LAPACK call runs under :func:`lapack_threads`, which pins the thread count to one for the duration
(matrix products elsewhere keep all threads). Each factorised matrix is small, so one thread per call
costs little.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["intra_op_threads", "lapack_threads", "shifted_cholesky_solve", "reduced_hessian_min_eigenvalue"]


@contextlib.contextmanager
def intra_op_threads(threads: int | None):
    """Run the block with torch's intra-op thread count set to ``threads`` (``None``: unchanged),
    restoring the caller's setting afterwards. The setting is process-wide: two Python threads that
    solve at once with different counts race on it."""
    before = torch.get_num_threads()
    if threads is None or threads == before:
        yield
        return
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def lapack_threads():
    """Run LAPACK calls with one thread, restoring the caller's setting afterwards."""
    return intra_op_threads(1)


def shifted_cholesky_solve(
    H: torch.Tensor,
    rhs: torch.Tensor,
    scale: torch.Tensor,
    previous: torch.Tensor,
    *,
    first: float = 1e-8,
    growth: float = 10.0,
    max_tries: int = 40,
    return_factor: bool = False,
):
    """Solve ``(H + delta * scale * I) dx = rhs`` with the smallest tried ``delta`` making it positive definite.

    Inertia correction in the style of IPOPT: start from ``delta = 0`` when the previous solve needed
    no shift, else from a third of the previous shift; multiply by ``growth`` until the Cholesky
    factorisation succeeds. Elements are independent.

    Args:
        H: ``(B, n, n)`` symmetric matrices.
        rhs: ``(B, n)``.
        scale: ``(B,)`` positive size of ``H`` the shift is relative to.
        previous: ``(B,)`` relative shifts used last time (0 for none).

    Returns:
        ``(dx (B, n), delta (B,), ok (B,) bool)``; where no shift up to ``first * growth**max_tries``
        works, ``ok`` is False and ``dx = rhs / scale`` (a scaled gradient step). With
        ``return_factor``, also the Cholesky factors ``(B, n, n)`` of the shifted matrices (identity
        where ``ok`` is False), for further solves with the same matrix.
    """
    B, n = rhs.shape
    eye = torch.eye(n, dtype=H.dtype, device=H.device)
    # start from a third of the last shift; below the first tried shift, start from none
    delta = torch.where(previous / 3 >= first, previous / 3, torch.zeros_like(previous))
    dx = rhs / scale[:, None]
    ok = torch.zeros(B, dtype=torch.bool, device=H.device)
    todo = torch.arange(B, device=H.device)
    factor = eye.expand(B, n, n).clone() if return_factor else None
    with lapack_threads():
        for _ in range(max_tries + 1):
            M = H[todo] + (delta[todo] * scale[todo])[:, None, None] * eye
            L, info = torch.linalg.cholesky_ex(M)
            good = info == 0
            if good.any():
                gi = todo[good]
                dx[gi] = torch.cholesky_solve(rhs[gi, :, None], L[good])[..., 0]
                ok[gi] = True
                if return_factor:
                    factor[gi] = L[good]
            todo = todo[~good]
            if todo.numel() == 0:
                break
            delta[todo] = torch.where(delta[todo] > 0, delta[todo] * growth, torch.full_like(delta[todo], first))
    delta = torch.where(ok, delta, torch.full_like(delta, float("nan")))
    if return_factor:
        return dx, delta, ok, factor
    return dx, delta, ok


def reduced_hessian_min_eigenvalue(H: torch.Tensor, J: torch.Tensor) -> torch.Tensor:
    """Smallest eigenvalue of ``Z^T H Z`` with ``Z`` an orthonormal basis of the null space of ``J``.

    Args:
        H: ``(B, n, n)`` Hessian of the Lagrangian.
        J: ``(B, m, n)`` constraint Jacobian (assumed of full row rank).

    Returns:
        ``(B,)``; NaN where ``n <= m`` or the input is not finite.
    """
    B, m, n = J.shape
    out = H.new_full((B,), float("nan"))
    if n <= m:
        return out
    finite = torch.isfinite(H).flatten(1).all(1) & torch.isfinite(J).flatten(1).all(1)
    idx = finite.nonzero().squeeze(1)
    if idx.numel() == 0:
        return out
    with lapack_threads():
        if m == 0:
            Hz = H[idx]
        else:
            Qm, _ = torch.linalg.qr(J[idx].mT, mode="complete")
            Z = Qm[:, :, m:]
            Hz = Z.mT @ H[idx] @ Z
        eig = torch.linalg.eigvalsh((Hz + Hz.mT) / 2)
    out[idx] = eig[:, 0]
    return out
