"""The paper's method: sequential least squares (scipy SLSQP) with exact first derivatives.

Written for this project (the paper's published code is not used): each problem is solved on its
own by ``scipy.optimize.minimize(method="SLSQP")``, with the effort, its gradient, the constraints
and their Jacobian taken from :meth:`Transcription.objective_and_constraints` and
:meth:`Transcription.derivatives` at batch size one. The finite problem is therefore exactly the
one :func:`torch_effort.solve` sees.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from torch_effort.baselines.result import BaselineResult
from torch_effort.problem import ProblemBatch
from torch_effort.transcription import Transcription

__all__ = ["SLSQPBaseline"]


class _Evaluator:
    """NumPy views of one problem's effort and constraints, caching the last point evaluated.

    SLSQP asks for the objective, the constraints and their derivatives in separate calls at the same
    point; one derivative evaluation answers all four.

    Args:
        values: ``x -> (F, C)``.
        derivatives: ``x -> (F, grad F, C, dC/dx)``.
    """

    def __init__(self, values, derivatives) -> None:
        self._value_fn, self._derivative_fn = values, derivatives
        self._key_values: bytes | None = None
        self._key_derivs: bytes | None = None
        self.n_value_calls = 0
        self.n_derivative_calls = 0

    def _values(self, x: np.ndarray) -> None:
        key = np.asarray(x, dtype=np.float64).tobytes()
        if key in (self._key_values, self._key_derivs):
            return
        self.F, self.C = self._value_fn(x)
        self._key_values = key
        self.n_value_calls += 1

    def _derivatives(self, x: np.ndarray) -> None:
        key = np.asarray(x, dtype=np.float64).tobytes()
        if key == self._key_derivs:
            return
        F, self.gradient, C, self.jacobian = self._derivative_fn(x)
        self.derivative_values = (F, C)
        self._key_derivs = key
        self.n_derivative_calls += 1

    def effort(self, x: np.ndarray) -> float:
        if np.asarray(x, dtype=np.float64).tobytes() == self._key_derivs:
            return self.derivative_values[0]
        self._values(x)
        return self.F

    def constraints(self, x: np.ndarray) -> np.ndarray:
        if np.asarray(x, dtype=np.float64).tobytes() == self._key_derivs:
            return self.derivative_values[1]
        self._values(x)
        return self.C

    def effort_gradient(self, x: np.ndarray) -> np.ndarray:
        self._derivatives(x)
        return self.gradient

    def constraint_jacobian(self, x: np.ndarray) -> np.ndarray:
        self._derivatives(x)
        return self.jacobian


def _torch_functions(tr: Transcription, problem: ProblemBatch):
    """``(values, derivatives)`` of one problem through the transcription itself (batch of one)."""
    data = tr.prepare(problem)

    def as_x(x):
        return torch.as_tensor(np.asarray(x, dtype=np.float64), dtype=tr.dtype, device=tr.device)[None]

    def values(x):
        F, C = tr.objective_and_constraints(data, as_x(x))
        return float(F[0]), C[0].double().cpu().numpy()

    def derivatives(x):
        d = tr.derivatives(data, as_x(x))
        return (
            float(d.effort[0]),
            d.effort_gradient[0].double().cpu().numpy(),
            d.constraints[0].double().cpu().numpy(),
            d.jacobian[0].double().cpu().numpy(),
        )

    return values, derivatives


def _casadi_functions(graph, parameters: np.ndarray):
    """``(values, derivatives)`` of one problem through the CasADi graph of the IPOPT baseline."""

    def values(x):
        F, C = graph.effort_and_constraints(x, parameters)
        return float(F), np.asarray(C).reshape(-1)

    def derivatives(x):
        F, g, C, J = graph.derivatives(x, parameters)
        return float(F), np.asarray(g).reshape(-1), np.asarray(C).reshape(-1), np.asarray(J).reshape(C.shape[0], -1)

    return values, derivatives


class SLSQPBaseline:
    """scipy SLSQP on one problem at a time, with exact gradients and constraint Jacobians.

    Args:
        transcription: the finite problem shared with :func:`torch_effort.solve`.
        derivatives: where the values and first derivatives come from: ``"transcription"`` (the
            transcription's own torch code at batch size one; needs nothing else) or ``"casadi"``
            (the graph of :class:`~torch_effort.baselines.ipopt.CasadiTranscription`, the same
            numbers far faster at batch size one; needs casadi).
        ftol: SLSQP's precision goal on the objective (scipy default 1e-6; 1e-12 here so the effort
            is resolved to the digits the references quote).
        max_iterations: SLSQP ``maxiter``.
        feasibility: a problem counts as converged only if SLSQP reports success and
            ``max |C| <= feasibility`` (SLSQP has no separate constraint tolerance).
        graph: an existing ``CasadiTranscription`` of ``transcription`` to reuse (``"casadi"`` only).

    Attributes:
        setup_time: seconds to build the CasADi graph (0 for ``"transcription"``).

    Raises:
        ImportError: scipy missing, or casadi missing with ``derivatives="casadi"``.
        ValueError: unknown ``derivatives``.
    """

    method = "slsqp"

    def __init__(
        self,
        transcription: Transcription,
        *,
        derivatives: str = "transcription",
        ftol: float = 1e-12,
        max_iterations: int = 1000,
        feasibility: float = 1e-8,
        graph=None,
    ) -> None:
        try:
            from scipy.optimize import minimize
        except ImportError as err:  # pragma: no cover - scipy is a dev dependency
            raise ImportError(
                "SLSQPBaseline needs scipy: pip install scipy (or pip install 'torch-effort[baselines]')"
            ) from err
        if derivatives not in ("transcription", "casadi"):
            raise ValueError(f"derivatives: expected 'transcription' or 'casadi', got {derivatives!r}")
        self._minimize = minimize
        self.transcription = transcription
        self.derivative_source = derivatives
        self.ftol = float(ftol)
        self.max_iterations = int(max_iterations)
        self.feasibility = float(feasibility)
        self.graph = None
        self.setup_time = 0.0
        if derivatives == "casadi":
            from torch_effort.baselines.ipopt import CasadiTranscription

            self.graph = graph if graph is not None else CasadiTranscription(transcription)
            self.setup_time = 0.0 if graph is not None else self.graph.build_time

    @property
    def settings(self) -> dict:
        return {
            "method": "scipy SLSQP",
            "ftol": self.ftol,
            "maxiter": self.max_iterations,
            "feasibility": self.feasibility,
            "derivatives": f"exact gradient and Jacobian from {self.derivative_source}",
        }

    def solve(self, problems: ProblemBatch, initial: np.ndarray | None = None) -> BaselineResult:
        """Solve each problem of ``problems`` in turn.

        Args:
            problems: ``B`` problems for the transcription's model.
            initial: ``(B, n)`` starting coefficients; default zero (as :func:`torch_effort.solve`).

        Returns:
            :class:`BaselineResult`.
        """
        tr = self.transcription
        B, n = problems.batch_size, tr.n_variables
        x0 = np.zeros((B, n)) if initial is None else np.asarray(initial, dtype=np.float64).reshape(B, n)
        out = {k: np.zeros(B) for k in ("effort", "violation", "iterations", "times")}
        coefficients = np.zeros((B, n))
        converged = np.zeros(B, dtype=bool)
        messages = []
        parameters = self.graph.parameters(problems) if self.graph is not None else None
        for i in range(B):
            start = time.perf_counter()
            if self.graph is None:
                ev = _Evaluator(*_torch_functions(tr, problems.take(torch.tensor([i]))))
            else:
                ev = _Evaluator(*_casadi_functions(self.graph, parameters[i]))
            constraints = []
            if tr.n_constraints:
                constraints = [{"type": "eq", "fun": ev.constraints, "jac": ev.constraint_jacobian}]
            res = self._minimize(
                ev.effort,
                x0[i],
                jac=ev.effort_gradient,
                constraints=constraints,
                method="SLSQP",
                options={"ftol": self.ftol, "maxiter": self.max_iterations},
            )
            out["times"][i] = time.perf_counter() - start
            coefficients[i] = res.x
            out["effort"][i] = ev.effort(res.x)
            viol = float(np.abs(ev.constraints(res.x)).max()) if tr.n_constraints else 0.0
            out["violation"][i] = viol
            out["iterations"][i] = res.nit
            converged[i] = bool(res.success) and viol <= self.feasibility and np.isfinite(out["effort"][i])
            messages.append(str(res.message))
        return BaselineResult(
            method=self.method,
            coefficients=coefficients,
            effort=out["effort"],
            constraint_violation=out["violation"],
            iterations=out["iterations"].astype(int),
            converged=converged,
            messages=messages,
            times=out["times"],
            setup_time=self.setup_time,
            settings=self.settings,
        )
