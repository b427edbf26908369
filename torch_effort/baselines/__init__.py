"""Reference solvers on the *same* transcription as :func:`torch_effort.solve`, for benchmarks.

* :class:`SLSQPBaseline` — the paper's method: ``scipy.optimize.minimize(method="SLSQP")`` with exact
  gradients and Jacobians, one problem at a time (needs scipy).
* :class:`IpoptBaseline` — CasADi + IPOPT with exact Hessians; one symbolic graph per transcription,
  built once, with boundary coefficients, duration and model parameters as NLP parameters
  (needs ``casadi``: ``pip install torch-effort[baselines]``).

Both take a :class:`~torch_effort.Transcription` (basis, mode counts, collocation times, quadrature
nodes and weights, power expression) and solve :class:`~torch_effort.ProblemBatch` objects, returning a
:class:`BaselineResult`. They are not part of the front door: the optional dependencies are imported
only when a baseline is built.
"""

from __future__ import annotations

from torch_effort.baselines.result import BaselineResult

__all__ = ["BaselineResult", "SLSQPBaseline", "IpoptBaseline"]


def __getattr__(name: str):
    # lazy: importing this package must not need scipy or casadi
    if name == "SLSQPBaseline":
        from torch_effort.baselines.slsqp import SLSQPBaseline

        return SLSQPBaseline
    if name == "IpoptBaseline":
        from torch_effort.baselines.ipopt import IpoptBaseline

        return IpoptBaseline
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
