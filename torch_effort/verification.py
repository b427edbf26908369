"""Independent verification of a least-effort solution (issue 3).

A solution is only worth having if it obeys Newton *between* the collocation points too. Three checks,
all independent of the numbers the solver reports about itself:

* **Passive re-simulation.** The active trajectory ``alpha(t)`` (with ``alpha_dot``, ``alpha_ddot``) is
  taken from the basis as prescribed, and Lagrange's equations of the passive coordinates,
  ``A_p(q, q_dot, q_ddot; alpha, alpha_dot, alpha_ddot) = 0`` (Eq. 10), are integrated from the
  solution's initial passive state with torchdiffeq (adaptive Dormand-Prince, float64). ``A`` (from
  autograd of the model's Lagrangian) is affine in the accelerations for a Lagrangian ``L(Q, Qdot)``, so
  ``q_ddot = -M_pp^{-1} A_p(q_ddot = 0)`` with ``M_pp = dA_p/dq_ddot``; no model-specific code.
* **Windowed re-simulation.** The same, restarted from the solution's own passive state at the start of
  every window (default 5 time units). A trajectory through an unstable equilibrium (the monkey
  hand-stand) amplifies any error exponentially, so over the whole horizon it tests the physics'
  conditioning as much as the solution; the windowed figure is the one that gates ``passed``.
* **Dense residual.** ``max |A_p(t)|`` on a grid of ``points_per_interval`` points per collocation
  interval, next to the at-node violation ``max |C|`` (recomputed here from the coefficients).

:func:`verify` returns a :class:`VerificationReport` with per-element tensors, pass/fail against
:class:`Tolerances`, a readable :meth:`~VerificationReport.format_table` and a JSON-serialisable
:meth:`~VerificationReport.to_dict`. Lower-level pieces (:func:`resimulate_passive`,
:func:`dense_residual`, :func:`node_violation`) are public for tests and studies. All of them evaluate
the trajectory with :meth:`Transcription.states_at <torch_effort.Transcription.states_at>` and use the
solution's prepared data (``Solution.data``) rather than preparing the problems again.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import torch
from torch.func import vmap
from torchdiffeq import odeint

from torch_effort._linalg import lapack_threads
from torch_effort.problem import ProblemBatch
from torch_effort.result import Solution, Status
from torch_effort.transcription import DEFAULT_MAX_MEMORY, ProblemData, Transcription

__all__ = [
    "Tolerances",
    "Resimulation",
    "VerificationReport",
    "VerificationEstimate",
    "VerificationTimeout",
    "VerificationRefused",
    "DEFAULT_MAX_SECONDS",
    "PROBE_SECONDS",
    "verify",
    "estimate_verification",
    "resimulate_passive",
    "dense_residual",
    "dense_residual_of",
    "node_violation",
    "passive_acceleration",
]


DEFAULT_MAX_SECONDS = 3600.0
"""The estimated time above which :func:`verify` refuses to start (``max_seconds``; ``None``: no limit)."""

PROBE_SECONDS = 5.0
"""How long :func:`verify` runs each re-simulation before it extrapolates the time it would take."""


class VerificationRefused(ValueError):
    """:func:`verify` refused to start: the estimated memory or time is above its limit (the message
    gives the estimate and how to override the limit)."""


class VerificationTimeout(TimeoutError):
    """A re-simulation stopped at its deadline (:func:`resimulate_passive`'s ``time_limit``).

    Attributes:
        fraction: the share of the integration's span reached, in ``[0, 1]`` (its last right-hand side
            evaluation: the same share of every row, which share one time variable).
        elapsed: seconds it ran.
        total: the seconds the whole integration would take, extrapolated: ``elapsed`` plus the rest of
            the span at the pace of the second half of the run (its start, with the set-up and the first
            calls, is slower); ``inf`` when it reached nothing.
    """

    def __init__(self, message: str, fraction: float, elapsed: float, total: float = math.inf) -> None:
        super().__init__(message)
        self.fraction = fraction
        self.elapsed = elapsed
        self.total = total


@dataclass(frozen=True)
class Tolerances:
    """Default pass tolerances of :func:`verify` (absolute, in the model's units).

    Args:
        deviation: largest ``|q_resimulated - q_solution|`` within any window (issue 3: 1e-4). The
            monkey hand-stand at ``N_a = 12`` with the default ``N_p = 120`` fails it (measured 2.24e-4
            in windows of 5, |C| at the nodes 6e-13): the passive series under-resolves the fast
            part of the swing between the nodes; the same optimum passes from ``N_p = 130`` on
            (140: 2.9e-5, 160: 1.1e-5, 240: 1.7e-8; docs/verification.md).
        end_state: largest error of the re-simulated passive position or velocity at the end of any
            window (1e-4).
        dense_residual: largest ``|A_p|`` on the dense grid (1e-2). Measured on toy 2 with the paper's
            boundary conditions (``N_p = 100``): 1e-11 at the nodes but 7.1e-3 in the first collocation
            interval (every ``b_k`` mode has zero odd derivatives at the ends, so ``dA_p/dt`` there is fixed
            by the boundary data, whatever the coefficients); a coefficient perturbation of 1e-3 gives
            ``O(10)``.
    """

    deviation: float = 1e-4
    end_state: float = 1e-4
    dense_residual: float = 1e-2


@dataclass
class Resimulation:
    """Per-element result of :func:`resimulate_passive` (all ``(B,)`` tensors).

    Attributes:
        deviation: ``max_t |q_sim(t) - q(t)|`` over the passive coordinates and the output grid.
        velocity_deviation: the same for ``q_dot``.
        end_position_error: ``|q_sim - q|`` at the end of a window, largest over windows.
        end_velocity_error: the same for ``q_dot``.
        windows: number of windows the element was split into.
        ode_steps: right-hand-side evaluations of the whole batched integration (shared by all rows).
    """

    deviation: torch.Tensor
    velocity_deviation: torch.Tensor
    end_position_error: torch.Tensor
    end_velocity_error: torch.Tensor
    windows: torch.Tensor
    ode_steps: int = 0

    @property
    def end_state_error(self) -> torch.Tensor:
        """``(B,)`` ``max(end_position_error, end_velocity_error)``."""
        return torch.maximum(self.end_position_error, self.end_velocity_error)


# ---- the passive equations -------------------------------------------------------------------
def passive_acceleration(
    transcription: Transcription, y: torch.Tensor, q: torch.Tensor, q_dot: torch.Tensor, p: dict[str, torch.Tensor]
) -> torch.Tensor:
    """``q_ddot`` solving ``A_p = 0`` at one configuration (vmap it for a batch).

    Args:
        transcription: supplies the model (and the coordinate map of any joint limits).
        y: ``(3, D)`` solver-coordinate state; only its active columns are used.
        q, q_dot: ``(D_p,)`` passive position and velocity.
        p: parameters of this element (0-d tensors).

    Returns:
        ``(D_p,)`` passive accelerations ``-M_pp^{-1} A_p(q_ddot = 0)`` with ``M_pp = dA_p / dq_ddot``.
        ``A`` is affine in the accelerations for a Lagrangian ``L(Q, Qdot)``, so the forces at
        ``q_ddot = 0`` and at the ``D_p`` unit accelerations give ``M_pp`` exactly (to rounding), in one
        vmapped call (cheaper per call than ``jacfwd``, which matters inside an ODE right-hand side).
    """
    Dp = transcription.n_passive
    probes = torch.cat([torch.zeros_like(q)[None], torch.eye(Dp, dtype=q.dtype, device=q.device)])  # (Dp+1, Dp)

    def force(qdd: torch.Tensor) -> torch.Tensor:
        state = torch.stack([torch.cat([q, y[0, Dp:]]), torch.cat([q_dot, y[1, Dp:]]), torch.cat([qdd, y[2, Dp:]])])
        return transcription.node_physics(state, p)[3][:Dp]

    forces = vmap(force)(probes)  # (Dp+1, Dp): A_p(0), A_p(e_1), ...
    mass = (forces[1:] - forces[:1]).mT  # column j: dA_p / dqdd_j
    return -torch.linalg.solve(mass, forces[0])


def _batched_passive_acceleration(
    transcription: Transcription, y: torch.Tensor, q: torch.Tensor, q_dot: torch.Tensor, p: dict[str, torch.Tensor]
) -> torch.Tensor:
    """:func:`passive_acceleration` for a batch ``y (E, 3, D)``, ``q, q_dot (E, D_p)``, by plain autograd.

    Same equations (Eqs. 10, 30), from the model's batched form
    (:meth:`~torch_effort.LagrangianModel.batched_passive_force`: ``A_p`` at ``q_ddot = 0`` and
    ``M_pp``, ``1 + D_p`` backward passes over the batch) so that an ODE right-hand side stays cheap,
    instead of the nested functorch transforms of ``generalized_force`` (measured 6.7 ms per call on
    toy 2, mostly transform overhead). Tests check it against :func:`passive_acceleration`.
    """
    tr, Dp = transcription, transcription.n_passive
    # active columns in model coordinates (identity unless the transcription has joint limits)
    Y = torch.cat([torch.stack([q, q_dot, torch.zeros_like(q)], dim=1), y[:, :, Dp:]], dim=2)
    Q, Qd, Qdd = tr.to_physical(Y[:, 0], Y[:, 1], Y[:, 2])
    force0, mass = tr.model.batched_passive_force(Q, Qd, Qdd, p)  # A_p(q_ddot = 0), dA_p/dq_ddot
    return -torch.linalg.solve(mass, force0)


class _PassiveDynamics(torch.nn.Module):
    """Right-hand side in window time ``u in [0, 1]``: grid variable ``g = g_start + u g_len`` of the
    basis (:meth:`~torch_effort.basis.Basis.grid_variable`; ``g = s`` for Appendix A), ``t = t0 + T s(g)``.

    In the angle variable of the Chebyshev basis the equations are smooth although the accelerations
    are unbounded at a rest end (``dt/dg`` vanishes there as ``1 / q_ddot`` grows); ``g`` is kept
    ``basis.end_margin`` from the ends, where the prescribed acceleration itself is not finite.
    """

    def __init__(
        self, transcription: Transcription, data: ProblemData, x, g_start, g_len, time_limit=None, probe=None
    ) -> None:
        super().__init__()
        self.tr, self.data, self.x = transcription, data, x
        self.g_start, self.g_len = g_start, g_len
        self.margin = transcription.basis.end_margin
        self.calls = 0
        self.started = time.perf_counter()
        self.deadline = None if time_limit is None else self.started + time_limit
        # (seconds, callback(elapsed, fraction, total)): called once, that many seconds in (it may raise)
        self.probe_at = None if probe is None else self.started + probe[0]
        self.on_probe = None if probe is None else probe[1]
        self.reached = 0.0  # the largest u evaluated so far
        self.pace: list[tuple[float, float]] = []  # (seconds, u) at each call, with a deadline or a probe

    def _total(self, elapsed: float) -> float:
        """Seconds for the whole span: ``elapsed`` plus the rest at the pace of the run's second half."""
        if not self.pace or self.reached <= 0:
            return math.inf
        half = next((p for p in self.pace if p[0] >= elapsed / 2), self.pace[0])
        last = self.pace[-1]
        if last[0] > half[0] and last[1] > half[1]:
            rate = (last[1] - half[1]) / (last[0] - half[0])
        else:
            rate = self.reached / elapsed
        return elapsed + (1.0 - self.reached) / rate

    def forward(self, u: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        if self.deadline is not None or self.probe_at is not None:
            now = time.perf_counter()
            if self.probe_at is not None and now >= self.probe_at:
                self.probe_at = None
                elapsed = now - self.started
                self.on_probe(elapsed, self.reached, self._total(elapsed))
            if self.deadline is not None and now >= self.deadline:
                elapsed = now - self.started
                raise VerificationTimeout(
                    f"re-simulation stopped at its time limit ({elapsed:.3g} s) at {self.reached:.3g} of its span",
                    self.reached,
                    elapsed,
                    self._total(elapsed),
                )
            self.reached = max(self.reached, float(u))
            self.pace.append((now - self.started, self.reached))
        Dp = self.tr.n_passive
        g = (self.g_start + u * self.g_len).clamp(self.margin, 1.0 - self.margin)
        s, ds = self.tr.basis.grid_time(g)
        # the prescribed active motion; the passive columns of y are not used
        y = self.tr.states_at(self.data, self.x, s[:, None])[:, 0]  # (E, 3, D)
        q, qd = state[:, :Dp], state[:, Dp:]
        qdd = _batched_passive_acceleration(self.tr, y, q, qd, self.data.parameters)
        rate = (self.data.duration * ds * self.g_len)[:, None]  # dt/du
        return torch.cat([qd, qdd], dim=1) * rate


def _windows(duration: torch.Tensor, window: float | None):
    """Rows ``(element, s_start, s_len)`` splitting each element into windows of at most ``window``."""
    elem, start, length = [], [], []
    for b, T in enumerate(duration.tolist()):
        n = 1 if window is None or not math.isfinite(T) else max(1, math.ceil(T / window - 1e-9))
        edges = [min(1.0, k * (window / T)) if window is not None else k for k in range(n)] + [1.0]
        for k in range(n):
            elem.append(b)
            start.append(edges[k])
            length.append(edges[k + 1] - edges[k])
    return elem, start, length


def _finite_elements(solution: Solution) -> torch.Tensor:
    ok = torch.isfinite(solution.coefficients).all(dim=1) & solution.problems.finite.to(solution.coefficients.device)
    return ok


def resimulate_passive(
    solution: Solution,
    *,
    window: float | None = None,
    points_per_interval: int = 20,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
    time_limit: float | None = None,
    _rows: int | None = None,
    _probe=None,
) -> Resimulation:
    """Integrate Lagrange's equations of the passive coordinates under the solution's active motion.

    Args:
        solution: a solved batch.
        window: ``None`` integrates each element over its whole ``[t0, t1]``; a length (time units)
            restarts from the solution's own passive state every ``window``.
        points_per_interval: output points per collocation interval (``N_p + 1`` intervals per horizon),
            where the deviation is measured.
        rtol, atol: torchdiffeq tolerances; the error norm is the max norm over the whole batch, so the
            worst element controls the step.
        method: a torchdiffeq adaptive method.
        time_limit: seconds the integration may run (checked at each right-hand side evaluation);
            ``None``: no limit.

    Returns:
        :class:`Resimulation`; elements with non-finite coefficients or inputs get NaN. A model without
        passive coordinates gets zeros (nothing to simulate).

    Raises:
        ValueError: on ``window <= 0`` or ``points_per_interval < 1``.
        VerificationTimeout: the integration ran past ``time_limit`` (with the share of its span reached).
    """
    if window is not None and not window > 0:
        raise ValueError(f"window: expected a positive length or None, got {window!r}")
    if points_per_interval < 1:
        raise ValueError(f"points_per_interval: expected >= 1, got {points_per_interval!r}")
    tr = solution.transcription
    B, Dp = solution.batch_size, tr.n_passive
    x_all = solution.coefficients.to(tr.dtype)
    nan = torch.full((B,), math.nan, dtype=tr.dtype, device=x_all.device)
    if Dp == 0:
        zero = torch.zeros_like(nan)
        return Resimulation(zero, zero.clone(), zero.clone(), zero.clone(), torch.ones(B, dtype=torch.long))
    data_all = solution.problem_data()
    ok = _finite_elements(solution)
    elem, s0, sl = _windows(data_all.duration, window)
    windows = torch.bincount(torch.tensor(elem), minlength=B)
    keep = [i for i, b in enumerate(elem) if bool(ok[b])]
    if _rows is not None:  # a probe of the first rows only (verify's estimate; the figures are partial)
        keep = keep[:_rows]
    if not keep:
        return Resimulation(nan, nan.clone(), nan.clone(), nan.clone(), windows)
    idx = torch.tensor([elem[i] for i in keep], device=x_all.device)
    s_start = torch.tensor([s0[i] for i in keep], dtype=tr.dtype, device=x_all.device)
    s_end = (s_start + torch.tensor([sl[i] for i in keep], dtype=tr.dtype, device=x_all.device)).clamp(max=1.0)
    # windows are even in time; each is integrated in the basis's grid variable
    g_start, g_end = tr.basis.grid_variable(s_start), tr.basis.grid_variable(s_end)
    g_len = g_end - g_start
    data, x = data_all.take(idx), x_all[idx]

    n_dense = points_per_interval * (tr.n_passive_modes + 1)
    n_out = max(2, math.ceil(n_dense * float(g_len.max())) + 1)
    u = torch.linspace(0.0, 1.0, n_out, dtype=tr.dtype, device=x.device)
    s_grid = tr.basis.grid_time((g_start[:, None] + u[None, :] * g_len[:, None]).clamp(0.0, 1.0))[0]
    reference = tr.states_at(data, x, s_grid)  # (E, n_out, 3, D): positions and velocities finite everywhere
    y0 = torch.cat([reference[:, 0, 0, :Dp], reference[:, 0, 1, :Dp]], dim=1)
    rhs = _PassiveDynamics(tr, data, x, g_start, g_len, time_limit, _probe)
    # one intra-op thread: the right-hand-side tensors are tiny, and on a busy machine the thread pool
    # hand-offs cost milliseconds per elementwise op (measured: torch.cos on 100 doubles, 4.5 ms with 2
    # threads on a loaded 2-core machine, 1 us with one); lapack_threads() pins one thread and restores
    with torch.no_grad(), lapack_threads():
        path = odeint(
            rhs, y0, u, rtol=rtol, atol=atol, method=method, options={"norm": lambda e: e.abs().max()}
        )  # (n_out, E, 2 Dp)
    q_sim, qd_sim = path[..., :Dp].transpose(0, 1), path[..., Dp:].transpose(0, 1)
    dq = (q_sim - reference[:, :, 0, :Dp]).abs()
    dqd = (qd_sim - reference[:, :, 1, :Dp]).abs()

    def per_element(v: torch.Tensor) -> torch.Tensor:
        out = nan.clone()
        out[ok] = -math.inf
        return out.scatter_reduce(0, idx, v, reduce="amax")

    return Resimulation(
        deviation=per_element(dq.amax(dim=(1, 2))),
        velocity_deviation=per_element(dqd.amax(dim=(1, 2))),
        end_position_error=per_element(dq[:, -1].amax(dim=1)),
        end_velocity_error=per_element(dqd[:, -1].amax(dim=1)),
        windows=windows,
        ode_steps=rhs.calls,
    )


# ---- residuals -------------------------------------------------------------------------------
def dense_residual(solution: Solution, points_per_interval: int = 20) -> torch.Tensor:
    """``(B,)`` ``max |A_p(t)|`` on ``points_per_interval`` points per collocation interval.

    The grid (:meth:`Basis.dense_grid <torch_effort.basis.Basis.dense_grid>`) has
    ``points_per_interval * (N_p + 1) + 1`` times even in the basis's grid variable: for Appendix A
    equally spaced times from ``t0`` to ``t1``, which contain the collocation nodes of
    ``constraints="collocation"``; for the Chebyshev basis the midpoints of as many equal intervals
    of its angle variable (``A_p`` is not finite at a rest end itself, where the accelerations are
    unbounded). Zero for a model without passive coordinates.
    """
    tr, data = solution.transcription, solution.problem_data()
    return dense_residual_of(tr, data, solution.coefficients, points_per_interval)


def dense_residual_of(
    transcription: Transcription,
    problems: ProblemBatch | ProblemData,
    coefficients: torch.Tensor,
    points_per_interval: int = 20,
    *,
    chunk: int = 1024,
) -> torch.Tensor:
    """:func:`dense_residual` of coefficients that are not a solve's: dataset labels, a network's output.

    Args:
        transcription: the transcription the coefficients belong to.
        problems: their problems (``B`` rows), or the transcription's prepared data of them.
        coefficients: ``(B, n)``.
        points_per_interval: as :func:`dense_residual`.
        chunk: rows evaluated at a time (the grid of ``B`` rows at once can take gigabytes).

    Returns:
        ``(B,)`` ``max |A_p|`` on the dense grid, in the transcription's dtype.

    Raises:
        ValueError: ``coefficients`` not ``(B, n)`` for the problems' ``B`` and the transcription's ``n``;
            ``chunk`` not an integer >= 1.
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk: expected an integer >= 1, got {chunk!r}")
    tr = transcription
    data = problems if isinstance(problems, ProblemData) else tr.prepare(problems)
    B = data.batch_size
    if coefficients.dim() != 2 or tuple(coefficients.shape) != (B, tr.n_variables):
        raise ValueError(
            f"coefficients: expected shape ({B}, {tr.n_variables}) for {B} problems, got {tuple(coefficients.shape)}"
        )
    if tr.n_passive == 0:
        return torch.zeros(B, dtype=tr.dtype, device=tr.device)
    s = tr.basis.dense_grid(points_per_interval * (tr.n_passive_modes + 1), dtype=tr.dtype, device=tr.device)
    x = coefficients.to(dtype=tr.dtype, device=tr.device)
    out = []
    for lo in range(0, B, chunk):
        rows = torch.arange(lo, min(B, lo + chunk), device=tr.device)
        force = tr.evaluate(data.take(rows), x[lo : lo + chunk], s)["force"][..., : tr.n_passive]
        out.append(force.abs().amax(dim=(1, 2)))
    return torch.cat(out) if out else torch.zeros(0, dtype=tr.dtype, device=tr.device)


def node_violation(solution: Solution) -> torch.Tensor:
    """``(B,)`` ``max |C|`` recomputed from the coefficients (the constraints the solver imposed)."""
    tr = solution.transcription
    if tr.n_constraints == 0:
        return torch.zeros(solution.batch_size, dtype=tr.dtype)
    c = tr.constraints(solution.problem_data(), solution.coefficients.to(tr.dtype))
    return c.abs().amax(dim=1)


# ---- the budget ------------------------------------------------------------------------------
_WHOLE = "whole-horizon re-simulation"
_PROBE_ROWS = 256  # windows the windowed re-simulation's probe integrates at most
_WINDOWED = "windowed re-simulation"


@dataclass(frozen=True)
class VerificationEstimate:
    """What verifying a solution is expected to cost, measured before the bulk of the work
    (:func:`estimate_verification`; :func:`verify` refuses above its limits).

    Attributes:
        elements: ``B``.
        windows: rows of the windowed re-simulation (``ceil(T / window)`` per element; 0 when no
            element is longer than one window, and the whole-horizon figures serve).
        grid_points: dense-grid points per element, ``points_per_interval (N_p + 1) + 1``.
        memory_bytes: the largest working set expected: basis matrices and states on the
            re-simulations' output grids, or the dense grid's node physics, whichever is larger.
        seconds: per check (``"whole-horizon re-simulation"``, ``"windowed re-simulation"``): seconds it
            took where it finished within its probe, else the probe's seconds plus the rest of the span
            at the pace of the probe's second half (the re-simulation's cost grows with its span: about
            linear in the duration). The windowed re-simulation's probe integrates at most 256 windows
            (or ``B``), and its time is scaled by the number of windows.
        reached: per check, the share of its work its probe did (1.0: finished within the probe).
        probe_seconds: how long each probe could run.
    """

    elements: int
    windows: int
    grid_points: int
    memory_bytes: int
    seconds: dict[str, float]
    reached: dict[str, float]
    probe_seconds: float

    def total_seconds(self) -> float:
        """The estimated seconds of the re-simulations (the residuals are cheap beside them)."""
        return float(sum(self.seconds.values()))

    def describe(self) -> str:
        """``"estimated 1.3e+05 s (36.0 h): whole-horizon re-simulation 1.3e+05 s (its probe reached 7.7e-06
        of the span in 1.0 s), ...; memory 1.2 MiB"``."""
        parts = []
        for name, sec in self.seconds.items():
            reached = self.reached[name]
            how = "finished within its probe" if reached >= 1 else f"its probe did {reached:.2g} of it"
            parts.append(f"{name} {_duration(sec)} ({how})")
        total = self.total_seconds()
        return (
            f"estimated {_duration(total)} for {self.elements} element(s) ({self.windows} windows, "
            f"{self.grid_points} dense points each): {'; '.join(parts) or 'nothing to re-simulate'}; "
            f"memory {self.memory_bytes / (1 << 20):.3g} MiB"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "elements": self.elements,
            "windows": self.windows,
            "grid_points": self.grid_points,
            "memory_bytes": self.memory_bytes,
            "seconds": dict(self.seconds),
            "reached": dict(self.reached),
            "probe_seconds": self.probe_seconds,
        }


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return f"{seconds} s"
    if seconds >= 3600:
        return f"{seconds:.3g} s ({seconds / 3600:.3g} h)"
    return f"{seconds:.3g} s"


def _memory_estimate(solution: Solution, window: float | None, points_per_interval: int) -> tuple[int, int, int]:
    """``(memory_bytes, windows, grid_points)`` of verifying ``solution`` (see :class:`VerificationEstimate`)."""
    tr = solution.transcription
    B, D = solution.batch_size, tr.n_coordinates
    K = max(tr.n_passive_modes, tr.n_active_modes)
    n_dense = points_per_interval * (tr.n_passive_modes + 1)
    grid = n_dense + 1
    duration = solution.problems.duration.detach().double().cpu()
    finite = torch.isfinite(duration)
    windows = 0
    if window is not None and B and bool(finite.any()) and float(duration[finite].max()) > window:
        windows = int(torch.ceil(duration[finite] / window - 1e-9).clamp(min=1).sum())
    if tr.n_passive == 0:
        return 0, windows, grid
    # one point of a per-row output grid: basis (K) and boundary (4) matrices, the states and their parts
    per_point = 8 * 3 * (K + 4 + 3 * D)
    whole = B * grid * per_point
    windowed = 0
    if windows:
        longest = float(duration[finite].max())
        n_out = max(2, math.ceil(n_dense * min(1.0, window / longest)) + 1)
        windowed = windows * n_out * per_point
    # the dense grid: shared basis matrices, then the node physics (states, forces and their autograd
    # intermediates, about 16 D^2 numbers a node)
    dense = grid * 3 * (K + 4) * 8 + B * grid * 8 * (10 * D + 1 + 16 * D * D)
    return int(max(whole, windowed, dense)), windows, grid


def _nan_resimulation(B: int, dtype, device) -> Resimulation:
    nan = torch.full((B,), math.nan, dtype=dtype, device=device)
    return Resimulation(nan, nan.clone(), nan.clone(), nan.clone(), torch.zeros(B, dtype=torch.long))


class _Refused(Exception):
    """Raised from inside a probe to stop the work (:class:`_Budget`)."""


class _Budget:
    """The probes and the estimate of one verification (see :func:`verify`).

    ``windowed()`` probes the windowed re-simulation first (on at most ``_PROBE_ROWS`` windows, or all of
    it when there are no more), then ``whole()`` runs the whole-horizon re-simulation with a probe that
    estimates its time ``probe`` seconds in and either refuses (``max_seconds``) or lets it go on: the
    probe costs nothing when the work goes ahead.
    """

    def __init__(self, solution, window, points_per_interval, opts, probe, max_memory, max_seconds, stop_after_probe):
        memory, windows, grid = _memory_estimate(solution, window, points_per_interval)
        if max_memory is not None and memory > max_memory:
            raise VerificationRefused(
                f"verify: estimated memory {memory / (1 << 30):.3g} GiB for {solution.batch_size} element(s) "
                f"({windows} windows, {grid} dense points each) exceeds max_memory = "
                f"{max_memory / (1 << 30):.3g} GiB; verify fewer elements at once, fewer points_per_interval, or pass "
                "max_memory=<bytes> (None: no limit)"
            )
        self.solution, self.window, self.opts, self.probe = solution, window, opts, probe
        self.max_seconds, self.stop_after_probe = max_seconds, stop_after_probe
        self.memory, self.windows, self.grid = memory, windows, grid
        self.seconds: dict[str, float] = {}
        self.reached: dict[str, float] = {}

    def estimate(self) -> VerificationEstimate:
        return VerificationEstimate(
            self.solution.batch_size,
            self.windows,
            self.grid,
            self.memory,
            dict(self.seconds),
            dict(self.reached),
            self.probe,
        )

    def _check(self) -> None:
        if self.max_seconds is not None and self.estimate().total_seconds() > self.max_seconds:
            raise VerificationRefused(
                f"verify: {self.estimate().describe()}; exceeds max_seconds = {self.max_seconds:g} s. Pass "
                "max_seconds=None to run it anyway (with time_limit=<seconds> to stop it at a deadline), or verify "
                "fewer or shorter elements"
            )

    def windowed(self, time_limit) -> Resimulation | None:
        """Probe the windowed re-simulation; return it where the probe did all of it."""
        if not self.windows:
            return None
        rows = max(_PROBE_ROWS, self.solution.batch_size)
        subset = rows if self.windows > rows else None
        scale = 1.0 if subset is None else self.windows / subset
        limit = self.probe if time_limit is None else min(self.probe, time_limit)
        start = time.perf_counter()
        try:
            done = resimulate_passive(self.solution, window=self.window, time_limit=limit, _rows=subset, **self.opts)
        except VerificationTimeout as e:
            self.seconds[_WINDOWED], self.reached[_WINDOWED] = e.total * scale, e.fraction / scale
            done = None
        else:
            self.seconds[_WINDOWED] = (time.perf_counter() - start) * scale
            self.reached[_WINDOWED] = 1.0 / scale
            done = done if subset is None else None
        self._check()
        return done

    def whole(self, time_limit) -> Resimulation:
        """The whole-horizon re-simulation, refused ``probe`` seconds in if the estimate is too long."""

        def decide(elapsed: float, fraction: float, total: float) -> None:
            self.seconds[_WHOLE], self.reached[_WHOLE] = total, fraction
            self._check()
            if self.stop_after_probe:
                raise _Refused

        start = time.perf_counter()
        done = resimulate_passive(
            self.solution, window=None, time_limit=time_limit, _probe=(self.probe, decide), **self.opts
        )
        if _WHOLE not in self.reached:  # finished before its probe
            self.seconds[_WHOLE], self.reached[_WHOLE] = time.perf_counter() - start, 1.0
        return done


def estimate_verification(
    solution: Solution,
    *,
    window: float | None = 5.0,
    points_per_interval: int = 20,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
    probe: float = PROBE_SECONDS,
) -> VerificationEstimate:
    """What :func:`verify` with these settings would cost, from probes of at most ``probe`` seconds of
    each re-simulation (see :class:`VerificationEstimate`; a re-simulation shorter than its probe is
    simply timed).

    Raises:
        ValueError: bad ``window``, ``points_per_interval`` or ``probe``.
    """
    if window is not None and not window > 0:
        raise ValueError(f"window: expected a positive length or None, got {window!r}")
    if isinstance(probe, bool) or not (isinstance(probe, (int, float)) and probe > 0):
        raise ValueError(f"probe: expected a number of seconds > 0, got {probe!r}")
    if solution.data is None:
        solution = replace(solution, data=solution.problem_data())
    opts = {"points_per_interval": points_per_interval, "rtol": rtol, "atol": atol, "method": method}
    budget = _Budget(solution, window, points_per_interval, opts, float(probe), None, None, True)
    budget.windowed(None)
    try:
        budget.whole(None)
    except _Refused:
        pass
    return budget.estimate()


# ---- the report ------------------------------------------------------------------------------
_FIELDS = (
    "node_violation",
    "dense_residual",
    "deviation",
    "velocity_deviation",
    "end_position_error",
    "end_velocity_error",
    "windowed_deviation",
    "windowed_end_state_error",
)


@dataclass
class VerificationReport:
    """Per-element verification figures (``(B,)`` tensors) and the pass/fail verdict.

    Attributes:
        node_violation: ``max |C|`` at the solver's constraint nodes, recomputed.
        dense_residual: ``max |A_p|`` on the dense grid.
        deviation, velocity_deviation: whole-horizon re-simulation, ``max |dq|`` and ``max |dq_dot|``.
        end_position_error, end_velocity_error: whole-horizon re-simulation at ``t1``.
        windowed_deviation: ``max |dq|`` with a restart every ``window`` time units.
        windowed_end_state_error: largest position or velocity error at the end of any window.
        passed: ``windowed_deviation <= tolerances.deviation``, ``windowed_end_state_error <=
            tolerances.end_state`` and ``dense_residual <= tolerances.dense_residual``, all finite
            (:meth:`failures` says which check an element fails).
        status: the solver's status codes, for the table.
        window, points_per_interval, tolerances, rtol, atol: how the report was made.
        wall_time: seconds spent verifying the batch.
        unfinished: the checks stopped at ``time_limit`` (their figures are NaN and no element passes).
        time_limit: the ``time_limit`` :func:`verify` was given (``None``: none).
        estimate: the :class:`VerificationEstimate` made before the work (``None`` for a report built
            by hand).
    """

    node_violation: torch.Tensor
    dense_residual: torch.Tensor
    deviation: torch.Tensor
    velocity_deviation: torch.Tensor
    end_position_error: torch.Tensor
    end_velocity_error: torch.Tensor
    windowed_deviation: torch.Tensor
    windowed_end_state_error: torch.Tensor
    passed: torch.Tensor
    status: torch.Tensor
    window: float | None
    points_per_interval: int
    tolerances: Tolerances = field(default_factory=Tolerances)
    rtol: float = 1e-10
    atol: float = 1e-12
    wall_time: float = 0.0
    unfinished: tuple[str, ...] = ()
    time_limit: float | None = None
    estimate: VerificationEstimate | None = None

    @property
    def batch_size(self) -> int:
        return self.passed.shape[0]

    @property
    def all_passed(self) -> bool:
        return bool(self.passed.all())

    def failures(self) -> list[list[str]]:
        """Per element, the checks it fails, each as ``"<check> <value> > <tolerance>"`` (empty: passed).

        Checks: ``window deviation``, ``window end state``, ``dense |A_p|`` (with the at-node ``|C|``
        next to it, which tells a solution exact at the nodes but not between them from one that is
        infeasible), ``not finite`` (NaN or infinite figures, e.g. non-finite coefficients) and ``not
        verified`` (a re-simulation stopped at ``time_limit``).
        """
        tol = self.tolerances
        out = []
        stopped = ""
        if self.unfinished:
            limit = "" if self.time_limit is None else f" ({self.time_limit:g} s)"
            stopped = f"not verified: the {' and the '.join(self.unfinished)} stopped at the time limit{limit}"
        for i in range(self.batch_size):
            dev, end = float(self.windowed_deviation[i]), float(self.windowed_end_state_error[i])
            dense, nodes = float(self.dense_residual[i]), float(self.node_violation[i])
            why = [stopped] if stopped else []
            if stopped:
                dev = end = 0.0  # not computed: said above
            if not all(math.isfinite(v) for v in (dev, end, dense, nodes)):
                why.append("not finite")
            if dev > tol.deviation:
                why.append(f"window deviation {dev:.2e} > {tol.deviation:.0e}")
            if end > tol.end_state:
                why.append(f"window end state {end:.2e} > {tol.end_state:.0e}")
            if dense > tol.dense_residual:
                why.append(f"dense |A_p| {dense:.2e} > {tol.dense_residual:.0e} (|C| at the nodes {nodes:.1e})")
            out.append(why)
        return out

    def rows(self) -> list[dict[str, Any]]:
        """One dict per element (plain Python floats; NaN where not computable; ``failed``: :meth:`failures`)."""
        out = []
        for i, why in enumerate(self.failures()):
            row: dict[str, Any] = {"element": i, "passed": bool(self.passed[i])}
            row["status"] = Status(int(self.status[i])).name
            for name in _FIELDS:
                row[name] = float(getattr(self, name)[i])
            row["failed"] = why
            out.append(row)
        return out

    def to_dict(self, non_finite: str = "null") -> dict[str, Any]:
        """Summary: settings, tolerances and one entry per element.

        Args:
            non_finite: ``"null"`` writes non-finite figures as ``None`` (strict JSON as it is);
                ``"keep"`` leaves them as float NaN/inf for a writer that keeps them apart (the
                command line's results.json writes them as "NaN", "Infinity", "-Infinity").
        """
        if non_finite not in ("null", "keep"):
            raise ValueError(f"non_finite: expected 'null' or 'keep', got {non_finite!r}")

        def clean(v):
            drop = non_finite == "null" and isinstance(v, float) and not math.isfinite(v)
            return None if drop else v

        return {
            "passed": self.all_passed,
            "n_passed": int(self.passed.sum()),
            "batch_size": self.batch_size,
            "window": self.window,
            "points_per_interval": self.points_per_interval,
            "rtol": self.rtol,
            "atol": self.atol,
            "tolerances": asdict(self.tolerances),
            "wall_time_s": self.wall_time,
            "time_limit": self.time_limit,
            "unfinished": list(self.unfinished),
            "estimate": None if self.estimate is None else self.estimate.to_dict(),
            "elements": [{k: clean(v) for k, v in r.items()} for r in self.rows()],
        }

    def format_table(self, limit: int | None = 50) -> str:
        """Plain-text table: one row per element (first ``limit``), the failed checks, a verdict line."""
        tol = self.tolerances
        head = (
            f"{'#':>5} {'pass':<5} {'status':<14} {'|C| nodes':>10} {'|A_p| dense':>11} {'dev whole':>10} "
            f"{'end whole':>10} {'dev window':>10} {'end window':>10}  failed"
        )
        lines = [head, "-" * len(head)]
        rows = self.rows()
        for r in rows[:limit] if limit else rows:
            end_whole = max(r["end_position_error"], r["end_velocity_error"])
            line = (
                f"{r['element']:>5} {('yes' if r['passed'] else 'NO'):<5} {r['status']:<14} "
                f"{r['node_violation']:>10.2e} {r['dense_residual']:>11.2e} {r['deviation']:>10.2e} {end_whole:>10.2e} "
                f"{r['windowed_deviation']:>10.2e} {r['windowed_end_state_error']:>10.2e}  "
            )
            lines.append((line + "; ".join(r["failed"])).rstrip())
        if limit and len(rows) > limit:
            lines.append(f"... {len(rows) - limit} more rows")
        window = "whole horizon" if self.window is None else f"{self.window:g} time units"
        stopped = f"; stopped at the time limit: {', '.join(self.unfinished)}" if self.unfinished else ""
        lines.append(
            f"passed {int(self.passed.sum())}/{self.batch_size} (window {window}; tolerances: deviation "
            f"{tol.deviation:.0e}, end state {tol.end_state:.0e}, dense |A_p| {tol.dense_residual:.0e}); "
            f"{self.wall_time:.2f} s{stopped}"
        )
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format_table()


def verify(
    solution: Solution,
    *,
    window: float | None = 5.0,
    points_per_interval: int = 20,
    tolerances: Tolerances | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    method: str = "dopri5",
    max_seconds: float | None = DEFAULT_MAX_SECONDS,
    time_limit: float | None = None,
    max_memory: float | None = DEFAULT_MAX_MEMORY,
) -> VerificationReport:
    """Verify a solution against Newton between the nodes, by re-simulation and a dense residual.

    The work is bounded. Before anything else the memory of the grids is estimated, and a solution
    above ``max_memory`` is refused. Then the windowed re-simulation is probed (at most
    :data:`PROBE_SECONDS` on at most 256 windows), and the whole-horizon re-simulation starts;
    :data:`PROBE_SECONDS` in, the time of both is extrapolated (:class:`VerificationEstimate`, kept in
    the report) and, above ``max_seconds``, the verification is refused; otherwise it goes on (the probe
    costs nothing then). ``time_limit`` stops the work at a deadline: a re-simulation not finished by
    then is reported ``not verified`` (NaN figures, no element passes); the residuals are still
    computed.

    Args:
        solution: the result of :func:`torch_effort.solve` (any status; non-finite elements fail).
        window: restart length for the windowed re-simulation (time units); ``None``: whole horizon
            only. An element shorter than ``window`` is one window, equal to the whole horizon.
        points_per_interval: dense-grid points per collocation interval, for the residual and for the
            re-simulation deviations.
        tolerances: pass tolerances; default :class:`Tolerances`.
        rtol, atol, method: torchdiffeq settings of the re-simulation (float64).
        max_seconds: refuse a verification estimated to take longer (default :data:`DEFAULT_MAX_SECONDS`,
            one hour); ``None``: no limit.
        time_limit: seconds after which the re-simulations stop (above); ``None``: none.
        max_memory: bytes; refuse a verification whose grids are estimated to need more (default 4 GiB,
            as :class:`~torch_effort.Transcription`); ``None``: no limit.

    Returns:
        :class:`VerificationReport`.

    Raises:
        ValueError: bad ``window``, ``points_per_interval``, ``max_seconds``, ``time_limit``;
            ``solution.data`` without one row per element.
        VerificationRefused: a ``ValueError``: an estimated memory above ``max_memory`` or time above
            ``max_seconds`` (naming the estimate and how to override the limit).
    """
    start = time.perf_counter()
    if window is not None and not window > 0:
        raise ValueError(f"window: expected a positive length or None, got {window!r}")
    for name, value in (("max_seconds", max_seconds), ("time_limit", time_limit)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0):
            raise ValueError(f"{name}: expected None or a number of seconds > 0, got {value!r}")
    tol = tolerances if tolerances is not None else Tolerances()
    if solution.data is None:  # a solution built by hand: prepare once for every check below
        solution = replace(solution, data=solution.problem_data())
    opts = {"points_per_interval": points_per_interval, "rtol": rtol, "atol": atol, "method": method}
    budget = _Budget(solution, window, points_per_interval, opts, PROBE_SECONDS, max_memory, max_seconds, False)
    unfinished = []

    def left() -> float | None:
        return None if time_limit is None else max(0.0, time_limit - (time.perf_counter() - start))

    def stopped(name: str) -> Resimulation:
        unfinished.append(name)
        return _nan_resimulation(solution.batch_size, solution.transcription.dtype, solution.coefficients.device)

    try:
        windowed = budget.windowed(left())
    except VerificationTimeout:  # its probe was cut short by time_limit: no estimate, and no time left
        windowed = None
    try:
        whole = budget.whole(left())
    except VerificationTimeout:
        whole = stopped(_WHOLE)
    if not budget.windows:
        windowed = whole
    elif windowed is None:
        try:
            windowed = resimulate_passive(solution, window=window, time_limit=left(), **opts)
        except VerificationTimeout:
            windowed = stopped(_WINDOWED)
    estimate = budget.estimate()
    residual = dense_residual(solution, points_per_interval)
    violation = node_violation(solution)
    w_dev, w_end = windowed.deviation, windowed.end_state_error
    passed = (w_dev <= tol.deviation) & (w_end <= tol.end_state) & (residual <= tol.dense_residual)
    passed &= torch.isfinite(violation)
    if unfinished:
        passed &= False
    return VerificationReport(
        node_violation=violation,
        dense_residual=residual,
        deviation=whole.deviation,
        velocity_deviation=whole.velocity_deviation,
        end_position_error=whole.end_position_error,
        end_velocity_error=whole.end_velocity_error,
        windowed_deviation=w_dev,
        windowed_end_state_error=w_end,
        passed=passed.cpu(),
        status=solution.status.cpu(),
        window=window,
        points_per_interval=points_per_interval,
        tolerances=tol,
        rtol=rtol,
        atol=atol,
        wall_time=time.perf_counter() - start,
        unfinished=tuple(unfinished),
        time_limit=time_limit,
        estimate=estimate,
    )
