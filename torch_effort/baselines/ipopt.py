"""CasADi + IPOPT on the same transcription, with exact Hessians and one graph per transcription.

The finite problem is rebuilt symbolically in CasADi ``SX``: the coefficients ``x`` are the NLP
variables and everything that changes from problem to problem (the Eq. A1 boundary coefficients,
the duration and the model parameters) is an NLP *parameter*, so one graph and one IPOPT solver
object serve a whole family. The basis enters as the same numeric matrices
(:func:`~torch_effort.basis.mode_matrices`, :func:`~torch_effort.basis.boundary_matrices`) at the same
quadrature and collocation nodes that the :class:`~torch_effort.Transcription` holds, and the
generalized force is formed from a CasADi Lagrangian the same way the models form it with autograd::

    A = d/dt dL/dQdot - dL/dQ = (dL/dQdot)_Q Qdot + (dL/dQdot)_Qdot Qddot - dL/dQ

The Lagrangians of the built-in models are written here in CasADi (:data:`LAGRANGIANS`); another model
can be added with :func:`register_lagrangian`. IPOPT then takes exact first and second derivatives
of this graph from CasADi's automatic differentiation.

casadi is optional (``pip install casadi`` or ``pip install torch-effort[baselines]``); it is imported
when a :class:`CasadiTranscription` is built.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from torch_effort.baselines.result import BaselineResult
from torch_effort.effort import ActivePower, FullPower, PaperPower, PowerSquared, WeightedPower
from torch_effort.model import LagrangianModel
from torch_effort.models import FreeMass, HangingChain, LazyMonkey, SpringMasses
from torch_effort.problem import ProblemBatch
from torch_effort.transcription import Transcription

__all__ = [
    "CasadiTranscription",
    "IpoptBaseline",
    "LAGRANGIANS",
    "PAPER_POWERS",
    "register_lagrangian",
    "import_casadi",
]


def import_casadi():
    """Import casadi, or raise an ImportError that says how to install it."""
    try:
        import casadi
    except ImportError as err:
        raise ImportError(
            "the IPOPT baseline needs CasADi, an optional dependency: pip install casadi "
            "(or pip install 'torch-effort[baselines]')"
        ) from err
    return casadi


# ---- model Lagrangians in CasADi (one configuration: Q, Qdot are SX column vectors) -------------
def _free_mass(ca, model, Q, Qd, p):
    return 0.5 * p["m"] * ca.sumsqr(Qd)


def _spring_masses(ca, model, Q, Qd, p):
    return 0.5 * p["m"] * ca.sumsqr(Qd) - 0.5 * p["k"] * (Q[0] - Q[1]) ** 2


def _lazy_monkey(ca, model, Q, Qd, p):  # Eqs. 66-67
    q, a, qd, ad = Q[0], Q[1], Qd[0], Qd[1]
    kinetic = 5 * qd**2 + 2 * qd * ad + ad**2 + 3 * qd * (qd + ad) * ca.cos(a)
    potential = -3 * ca.cos(q) - ca.cos(q + a)
    return kinetic - potential


def _hanging_chain(ca, model, Q, Qd, p):
    angle = rate = 0
    vx = vy = y = 0
    kinetic = potential = 0
    for i in range(model.n_links):
        angle = angle + Q[i]
        rate = rate + Qd[i]
        length, mass = p[f"length{i + 1}"], p[f"mass{i + 1}"]
        c, s = ca.cos(angle), ca.sin(angle)
        cx = vx + 0.5 * length * c * rate
        cy = vy + 0.5 * length * s * rate
        kinetic = kinetic + 0.5 * mass * (cx**2 + cy**2) + mass * length**2 * rate**2 / 24
        potential = potential + mass * p["g"] * (y - 0.5 * length * c)
        vx = vx + length * c * rate
        vy = vy + length * s * rate
        y = y - length * c
    return kinetic - potential


LAGRANGIANS: dict[type, Callable] = {
    FreeMass: _free_mass,
    SpringMasses: _spring_masses,
    LazyMonkey: _lazy_monkey,
    HangingChain: _hanging_chain,
}
"""Model class -> ``fn(casadi, model, Q, Qdot, params) -> L``, mirroring the torch models."""

PAPER_POWERS: dict[type, Callable] = {
    SpringMasses: lambda ca, model, Q, Qd, Qdd, A, p: p["m"] * Qd[1] * (Qdd[0] + Qdd[1]),  # Eq. 54
    LazyMonkey: lambda ca, model, Q, Qd, Qdd, A, p: Qd[1] * A[1],  # Eq. 69
}
"""Model class -> the paper's power expression in CasADi (``power="paper"``)."""


def register_lagrangian(model_type: type, lagrangian: Callable, paper_power: Callable | None = None) -> None:
    """Teach the baseline a model: ``lagrangian(casadi, model, Q, Qdot, params) -> L`` in CasADi ops.

    Args:
        model_type: the :class:`~torch_effort.LagrangianModel` subclass.
        lagrangian: must equal the model's :meth:`~torch_effort.LagrangianModel.lagrangian`.
        paper_power: optional ``fn(casadi, model, Q, Qdot, Qddot, A, params) -> P``.
    """
    LAGRANGIANS[model_type] = lagrangian
    if paper_power is not None:
        PAPER_POWERS[model_type] = paper_power


def _lookup(table: dict, model: LagrangianModel, what: str):
    for cls in type(model).__mro__:
        if cls in table:
            return table[cls]
    raise NotImplementedError(
        f"IPOPT baseline: no CasADi {what} for {type(model).__name__}; add one with "
        "torch_effort.baselines.ipopt.register_lagrangian"
    )


class CasadiTranscription:
    """The transcription's effort and constraints as CasADi functions of ``(x, p)``.

    ``x`` has the transcription's coefficient layout; ``p`` packs, per problem, the ``(4, D)``
    boundary coefficients (row-major), the duration, then the model parameters in the model's order
    (:meth:`parameters` builds it from a :class:`~torch_effort.ProblemBatch`).

    Args:
        transcription: a float64 transcription without joint limits whose effort rate is ``P^2`` and
            whose power is full, active, paper or weighted.

    Attributes:
        effort_and_constraints: ``Function(x, p) -> (F, C)``.
        derivatives: ``Function(x, p) -> (F, grad F, C, dC/dx)`` (dense).
        node: ``Function(Q, Qdot, Qddot, p) -> (A, P)`` for one node (SX).
        variables, parameters_symbol, effort, constraints: the NLP's MX expressions.
        build_time: seconds to build the expressions and functions.

    Raises:
        ImportError: casadi missing.
        NotImplementedError: a model, power, effort rate or joint limits the baseline does not mirror.
    """

    def __init__(self, transcription: Transcription) -> None:
        ca = import_casadi()
        self.ca = ca
        start = time.perf_counter()
        tr = transcription
        if tr.joint_limits:
            raise NotImplementedError("IPOPT baseline: joint limits are not mirrored")
        if type(tr.effort_rate) is not PowerSquared:
            raise NotImplementedError(f"IPOPT baseline: only the P^2 effort rate, got {tr.effort_rate!r}")
        self.transcription = tr
        model = tr.model
        lagrangian = _lookup(LAGRANGIANS, model, "Lagrangian")
        D, Dp = tr.n_coordinates, tr.n_passive
        names = list(model.parameters)
        self.parameter_names = names
        n = tr.n_variables
        n_p = 4 * D + 1 + len(names)
        # one node, in SX: the generalized force and power from the Lagrangian
        Q, Qd, Qdd = ca.SX.sym("Q", D), ca.SX.sym("Qd", D), ca.SX.sym("Qdd", D)
        theta = ca.SX.sym("p", n_p)
        node_params = {name: theta[4 * D + 1 + i] for i, name in enumerate(names)}
        L = lagrangian(ca, model, Q, Qd, node_params)
        momentum = ca.gradient(L, Qd)
        A = ca.jtimes(momentum, Q, Qd) + ca.jtimes(momentum, Qd, Qdd) - ca.gradient(L, Q)
        P = self._power(ca, tr.power, model, Q, Qd, Qdd, A, node_params)
        self.node = ca.Function("node", [Q, Qd, Qdd, theta], [A, P], ["Q", "Qdot", "Qddot", "p"], ["A", "P"])

        # the NLP, in MX: basis products are dense matrix-vector nodes, the node physics is mapped
        # over the nodes (measured: setup ~30x faster than an all-SX graph, Hessians as fast or faster)
        x = ca.MX.sym("x", n)
        p = ca.MX.sym("p", n_p)
        boundary = ca.reshape(p[: 4 * D], D, 4).T  # (4, D): p is row-major (c, d)
        T = p[4 * D]
        coords = []  # coordinate d uses K_d modes at offset off_d of x
        for d, block in enumerate(tr.layout.blocks):
            coords.append((d, block.modes, block.start))

        def numpy(t: torch.Tensor) -> np.ndarray:
            return t.detach().double().cpu().numpy()

        def states(phi: np.ndarray, psi: np.ndarray):
            """(Q, Qdot, Qddot) at the nodes, each (D, N), in physical time units."""
            out = []
            for r in range(3):
                rows = [None] * D
                for d, K, off in coords:
                    fixed = ca.mtimes(ca.DM(psi[:, r, :]), boundary[:, d])
                    rows[d] = (fixed + ca.mtimes(ca.DM(phi[:, r, :K]), x[off : off + K])).T / T**r
                out.append(ca.vertcat(*rows))
            return out

        w = numpy(tr.effort_weights)
        Ne = w.shape[0]
        Qe = states(numpy(tr.phi_effort), numpy(tr.psi_effort))
        _, Pe = self.node.map(Ne)(Qe[0], Qe[1], Qe[2], ca.repmat(p, 1, Ne))
        F = T * ca.mtimes(Pe**2, ca.DM(w))
        if tr.n_constraints:
            Nc = tr.constraint_nodes.shape[0]
            Qc = states(numpy(tr.phi_constraint), numpy(tr.psi_constraint))
            Ac, _ = self.node.map(Nc)(Qc[0], Qc[1], Qc[2], ca.repmat(p, 1, Nc))
            Ap = Ac[:Dp, :]  # (Dp, Nc)
            flags = numpy(tr.amplitude_nodes.double())
            if flags.any():  # Transcription's constraint_offset: A_p there without its amplitude part
                A0, _ = self.node.map(Nc)(Qc[0], Qc[1], ca.DM.zeros(D, Nc), ca.repmat(p, 1, Nc))
                Ap = Ap - A0[:Dp, :] * ca.repmat(ca.DM(flags).T, Dp, 1)
            if tr.constraint_matrix is not None:
                Ap = ca.mtimes(Ap, ca.DM(numpy(tr.constraint_matrix)).T)  # (Dp, n_functions)
            C = ca.vec(Ap)  # node-major: index i * Dp + p, as Transcription.constraints
        else:
            C = ca.MX(0, 1)
        self.variables, self.parameters_symbol, self.effort, self.constraints = x, p, F, C
        self.effort_and_constraints = ca.Function("effort_and_constraints", [x, p], [F, C])
        self.derivatives = ca.Function("derivatives", [x, p], [F, ca.gradient(F, x), C, ca.jacobian(C, x)])
        self.build_time = time.perf_counter() - start

    @staticmethod
    def _power(ca, power, model, Q, Qd, Qdd, A, params):
        if isinstance(power, FullPower):
            return ca.dot(Qd, A)
        if isinstance(power, ActivePower):
            k = power.n_passive
            return ca.dot(Qd[k:], A[k:])
        if isinstance(power, WeightedPower):
            return ca.dot(Qd * ca.DM(list(power._vector)), A)
        if isinstance(power, PaperPower):
            return _lookup(PAPER_POWERS, model, "paper power")(ca, model, Q, Qd, Qdd, A, params)
        raise NotImplementedError(f"IPOPT baseline: power {power!r} is not mirrored")

    def parameters(self, problems: ProblemBatch) -> np.ndarray:
        """``(B, len(p))`` parameter vectors for ``problems`` (via :meth:`Transcription.prepare`)."""
        data = self.transcription.prepare(problems)
        B = data.batch_size
        cols = [
            data.boundary.reshape(B, -1),
            data.duration[:, None],
            *[data.parameters[name][:, None] for name in self.parameter_names],
        ]
        return torch.cat(cols, dim=1).double().cpu().numpy()


class IpoptBaseline:
    """CasADi + IPOPT, exact Hessians, one solver object reused for every problem.

    Args:
        transcription: the finite problem shared with :func:`torch_effort.solve`.
        tol: IPOPT ``tol`` (default 1e-10).
        max_iterations: IPOPT ``max_iter``.
        feasibility: a problem counts as converged only if IPOPT returns ``Solve_Succeeded`` and
            ``max |C| <= feasibility``.
        options: extra IPOPT options (``{"mu_strategy": "adaptive"}`` ...), merged last.
        expand: expand the MX graph to SX before IPOPT takes its derivatives (CasADi's ``expand``).
            Measured on toy 2 with the paper's power it makes the exact Hessian ~3x faster, with the
            full power and on the monkey ~1.2-1.7x slower, and its set-up takes 10-60 s; off by default.
        jit: compile the graph to C with CasADi's JIT (needs a C compiler); off by default.

    Attributes:
        setup_time: seconds to build the graph and the solver (excluded from per-problem times).

    Raises:
        ImportError: casadi missing.
    """

    method = "ipopt"

    def __init__(
        self,
        transcription: Transcription,
        *,
        tol: float = 1e-10,
        max_iterations: int = 3000,
        feasibility: float = 1e-8,
        options: dict | None = None,
        expand: bool = False,
        jit: bool = False,
    ) -> None:
        start = time.perf_counter()
        self.graph = CasadiTranscription(transcription)
        ca = self.graph.ca
        self.transcription = transcription
        self.tol = float(tol)
        self.max_iterations = int(max_iterations)
        self.feasibility = float(feasibility)
        self.ipopt_options = {"tol": self.tol, "max_iter": self.max_iterations, "print_level": 0, "sb": "yes"}
        self.ipopt_options.update(options or {})
        opts = {"ipopt": dict(self.ipopt_options), "print_time": False, "expand": bool(expand)}
        if jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"]}})
        g = self.graph
        nlp = {"x": g.variables, "p": g.parameters_symbol, "f": g.effort, "g": g.constraints}
        self.solver = ca.nlpsol("ipopt_baseline", "ipopt", nlp, opts)
        self.jit = jit
        self.expand = bool(expand)
        self.setup_time = time.perf_counter() - start

    @property
    def settings(self) -> dict:
        return {
            "method": "CasADi + IPOPT",
            "casadi": self.graph.ca.__version__,
            "ipopt": self.ipopt_options,
            "hessian": "exact (CasADi AD)",
            "linear_solver": self.ipopt_options.get("linear_solver", "mumps"),
            "feasibility": self.feasibility,
            "graph": "SX (expanded)" if self.expand else "MX with mapped SX node function",
            "jit": self.jit,
            "graph_build_s": self.graph.build_time,
            "setup_s": self.setup_time,
        }

    def hessian_time(self, problems: ProblemBatch, repeats: int = 3) -> float:
        """Seconds per evaluation of IPOPT's exact Hessian of the Lagrangian at ``x = 0`` for the
        first problem (to compare graph forms)."""
        hess = self.solver.get_function("nlp_hess_l")
        tr = self.transcription
        args = [np.zeros(tr.n_variables), self.graph.parameters(problems.take(torch.tensor([0])))[0], 1.0]
        args.append(np.ones(tr.n_constraints))
        hess(*args)
        start = time.perf_counter()
        for _ in range(repeats):
            hess(*args)
        return (time.perf_counter() - start) / repeats

    def solve(self, problems: ProblemBatch, initial: np.ndarray | None = None) -> BaselineResult:
        """Solve each problem with the shared solver object.

        Args:
            problems: ``B`` problems for the transcription's model.
            initial: ``(B, n)`` starting coefficients; default zero (as :func:`torch_effort.solve`).

        Returns:
            :class:`BaselineResult`; ``setup_time`` is the one-off graph and solver construction.
        """
        tr = self.transcription
        B, n, m = problems.batch_size, tr.n_variables, tr.n_constraints
        params = self.graph.parameters(problems)
        x0 = np.zeros((B, n)) if initial is None else np.asarray(initial, dtype=np.float64).reshape(B, n)
        coefficients = np.zeros((B, n))
        effort, violation, times = np.zeros(B), np.zeros(B), np.zeros(B)
        iterations = np.zeros(B, dtype=int)
        converged = np.zeros(B, dtype=bool)
        messages = []
        for i in range(B):
            start = time.perf_counter()
            res = self.solver(x0=x0[i], p=params[i], lbg=0.0, ubg=0.0)
            times[i] = time.perf_counter() - start
            stats = self.solver.stats()
            x = np.asarray(res["x"]).reshape(-1)
            coefficients[i] = x
            effort[i] = float(res["f"])
            violation[i] = float(np.abs(np.asarray(res["g"])).max()) if m else 0.0
            iterations[i] = int(stats.get("iter_count", -1))
            status = str(stats.get("return_status", ""))
            messages.append(status)
            converged[i] = status == "Solve_Succeeded" and violation[i] <= self.feasibility and np.isfinite(effort[i])
        return BaselineResult(
            method=self.method,
            coefficients=coefficients,
            effort=effort,
            constraint_violation=violation,
            iterations=iterations,
            converged=converged,
            messages=messages,
            times=times,
            setup_time=self.setup_time,
            settings=self.settings,
        )
