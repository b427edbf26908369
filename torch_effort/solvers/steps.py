"""Step computations shared by the methods: least-squares multipliers, the shifted Newton direction
on the augmented Lagrangian and the null-space factorisation of an SQP step."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torch_effort._linalg import lapack_threads, shifted_cholesky_solve

__all__ = ["ShiftSchedule", "jacobian_qr", "least_squares_multipliers", "newton_direction", "NullSpace"]


@dataclass(frozen=True)
class ShiftSchedule:
    """Inertia correction of a Hessian by ``delta * scale * I`` (IPOPT style; see
    :func:`~torch_effort._linalg.shifted_cholesky_solve`): the first shift tried, its growth per
    failed Cholesky factorisation and the number of tries."""

    first: float = 1e-8
    growth: float = 10.0
    max_tries: int = 40


def jacobian_qr(d) -> tuple[torch.Tensor, torch.Tensor]:
    """Complete QR ``J^T = Q [R; 0]`` of the Jacobian in ``d`` (a :class:`Derivatives`): ``Q (B, n, n)``,
    ``R (B, m, m)``. Computed once and kept on ``d`` (and on its ``take`` rows), so that the loop's
    stationarity test and the method's null-space step share one factorisation per iteration."""
    if d.jacobian_qr is None:
        J = d.jacobian
        B, m, n = J.shape
        with lapack_threads():
            if m:
                Qm, R = torch.linalg.qr(J.mT, mode="complete")
                R = R[:, :m, :]
            else:
                Qm, R = torch.eye(n, dtype=J.dtype, device=J.device).expand(B, n, n), J.new_zeros(B, 0, 0)
        d.jacobian_qr = (Qm, R)
    return d.jacobian_qr


def least_squares_multipliers(grad: torch.Tensor, J: torch.Tensor, qr: tuple[torch.Tensor, torch.Tensor] | None = None):
    """Multipliers minimising ``|grad + J^T lam|_2`` and the ``inf``-norm of that residual.

    By a QR factorisation ``J^T = Y R``: ``lam = -R^{-1} Y^T grad`` and the residual is the part of
    ``grad`` outside the range of ``J^T``, ``grad - Y (Y^T grad)``. Computed this way the residual's
    rounding error is about ``eps |grad|``; formed as ``grad + J^T lam`` it would be about
    ``eps |J^T| |lam|``, which in float32 exceeds any useful tolerance on the reference tasks
    (measured on toy 2, N_p = 60, at the float64 optimum rounded to float32: 2e-4..8e-4 against
    6e-3..4e-2), and normal equations (``J J^T``) square the condition number of ``J``.

    Args:
        grad: ``(B, n)`` effort gradient.
        J: ``(B, m, n)`` constraint Jacobian.
        qr: its :func:`jacobian_qr`, when already computed.

    Returns:
        ``(lam (B, m), stationarity (B,))``; ``inf`` stationarity where ``J`` is rank deficient.
    """
    m = J.shape[1]
    with lapack_threads():
        if qr is None:
            Y, R = torch.linalg.qr(J.mT, mode="reduced")
        else:
            Y, R = qr[0][:, :, :m], qr[1]
        Ytg = Y.mT @ grad[:, :, None]
        lam = -torch.linalg.solve_triangular(R, Ytg, upper=True)[..., 0]
    residual = grad - (Y @ Ytg)[..., 0]
    stat = residual.abs().amax(dim=1)
    diag = R.diagonal(dim1=1, dim2=2).abs()
    full_rank = (diag > diag.amax(dim=1, keepdim=True) * J.shape[2] * torch.finfo(J.dtype).eps).all(dim=1)
    ok = full_rank & torch.isfinite(lam).all(dim=1) & torch.isfinite(stat)
    stat = torch.where(ok, stat, torch.full_like(stat, float("inf")))
    return lam, stat


def newton_direction(HL, J, mu, grad, previous_shift, shifts: ShiftSchedule):
    """Shifted Newton direction on the augmented Lagrangian: ``(HL + mu J^T J + delta I) dx = -grad``.

    Args:
        HL: ``(B, n, n)`` Hessian of the Lagrangian at the multipliers the caller chose.
        J: ``(B, m, n)``; mu: ``(B,)`` penalty; grad: ``(B, n)`` gradient of the merit.
        previous_shift: ``(B,)`` the last relative shifts.

    Returns:
        ``(dx, shift, curvature)``: ``curvature = -grad . dx > 0`` (a non-descent direction, from
        numerical trouble, is replaced by a scaled steepest descent).
    """
    scale = torch.clamp(HL.diagonal(dim1=1, dim2=2).abs().mean(dim=1), min=1e-12)
    H = HL + mu[:, None, None] * (J.mT @ J) if J.shape[1] else HL
    dx, shift, _ = shifted_cholesky_solve(
        H, -grad, scale, previous_shift, first=shifts.first, growth=shifts.growth, max_tries=shifts.max_tries
    )
    curvature = -(grad * dx).sum(dim=1)
    bad = ~(curvature > 0)
    if bad.any():
        dx[bad] = -grad[bad] / scale[bad, None]
        curvature[bad] = -(grad[bad] * dx[bad]).sum(dim=1)
    return dx, torch.nan_to_num(shift, nan=0.0), curvature


class NullSpace:
    """Null-space factorisation of one SQP iteration: ``J^T = [Y Z] R`` (QR) and the reduced Hessian.

    The SQP step is ``dx = Y p_y + Z p_z`` with ``R^T p_y = -C`` (the minimum-norm solution of
    ``J dx = -C``) and ``(Z^T W Z + delta I) p_z = -Z^T (g + W Y p_y)``; the new multipliers are
    ``-R^{-1} Y^T (g + W dx)``.

    Args:
        d: the :class:`Derivatives` (its Jacobian ``J (B, m, n)`` and effort gradient ``g (B, n)``;
            the factorisation is :func:`jacobian_qr`'s, shared with the stationarity test).
        W: ``(B, n, n)`` Hessian of the Lagrangian.
    """

    def __init__(self, d, W: torch.Tensor) -> None:
        J, self.W, self.g = d.jacobian, W, d.effort_gradient
        self.J, self.m = J, J.shape[1]
        Qm, R = jacobian_qr(d)
        self.R = R if self.m else None
        self.Y, self.Z = Qm[:, :, : self.m], Qm[:, :, self.m :]

    def take(self, idx: torch.Tensor) -> NullSpace:
        out = object.__new__(type(self))
        out.J, out.W, out.g, out.m = self.J[idx], self.W[idx], self.g[idx], self.m
        out.R = None if self.R is None else self.R[idx]
        out.Y, out.Z = self.Y[idx], self.Z[idx]
        return out

    def range_step(self, c: torch.Tensor) -> torch.Tensor:
        """``Y p_y`` with ``R^T p_y = -c`` (the minimum-norm solution of ``J d = -c``)."""
        if not self.m:
            return torch.zeros_like(self.g)
        with lapack_threads():
            py = torch.linalg.solve_triangular(self.R.mT, -c[:, :, None], upper=False)[..., 0]
        return (self.Y @ py[:, :, None])[..., 0]

    def multipliers(self, dx: torch.Tensor) -> torch.Tensor:
        """``(B, m)`` multipliers ``-R^{-1} Y^T (g + W dx)`` of the step ``dx``."""
        if not self.m:
            return dx.new_zeros(dx.shape[0], 0)
        r = self.Y.mT @ (self.g + (self.W @ dx[:, :, None])[..., 0])[:, :, None]
        with lapack_threads():
            return -torch.linalg.solve_triangular(self.R, r, upper=True)[..., 0]

    def step(self, C: torch.Tensor, previous_shift: torch.Tensor, shifts: ShiftSchedule):
        """The SQP step.

        Returns:
            ``(dx, multipliers, shift, ok, factor, curvature)``: the step, its multipliers, the
            reduced-Hessian shift, whether a shift up to the schedule's limit made it positive
            definite, the Cholesky factor of the shifted reduced Hessian (``None`` when ``n = m``)
            and the step's curvature ``p_z^T (Z^T W Z + delta I) p_z``.
        """
        ypy = self.range_step(C)
        Z = self.Z
        k = Z.shape[2]
        B = C.shape[0]
        if k == 0:
            ok = torch.ones(B, dtype=torch.bool, device=C.device)
            return ypy, self.multipliers(ypy), C.new_zeros(B), ok, None, C.new_zeros(B)
        Hz = Z.mT @ self.W @ Z
        Hz = (Hz + Hz.mT) / 2
        rhs = -(Z.mT @ (self.g + (self.W @ ypy[:, :, None])[..., 0])[:, :, None])[..., 0]
        scale = torch.clamp(Hz.diagonal(dim1=1, dim2=2).abs().mean(dim=1), min=1e-12)
        pz, shift, ok, factor = shifted_cholesky_solve(
            Hz,
            rhs,
            scale,
            previous_shift,
            first=shifts.first,
            growth=shifts.growth,
            max_tries=shifts.max_tries,
            return_factor=True,
        )
        dx = ypy + (Z @ pz[:, :, None])[..., 0]
        curvature = (pz * rhs).sum(dim=1).clamp(min=0)
        return dx, self.multipliers(dx), shift, ok, factor, curvature

    def corrected(self, c: torch.Tensor, factor: torch.Tensor | None) -> torch.Tensor:
        """Second-order-corrected step: the same reduced system with the constraint value ``c``."""
        ypy = self.range_step(c)
        if self.Z.shape[2] == 0:
            return ypy
        rhs = -(self.Z.mT @ (self.g + (self.W @ ypy[:, :, None])[..., 0])[:, :, None])
        with lapack_threads():
            pz = torch.cholesky_solve(rhs, factor)[..., 0]
        return ypy + (self.Z @ pz[:, :, None])[..., 0]
