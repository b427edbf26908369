"""The pose graph: problem inputs and frame times -> ``Q(t)`` and ``Qdot(t)``, the basis inside.

A game engine that animates a body needs the coordinates at its frame times, not basis
coefficients. :class:`PoseGraph` wraps a surrogate network (raw problem inputs -> coefficients,
:mod:`surrogate.network`) and evaluates the Appendix A expansion (:mod:`torch_effort.basis`) in
the same module, so that its exported ONNX file (:func:`surrogate.export.export_pose_onnx`) takes
the problem and the frame times and returns the pose, with no knowledge of the basis outside it.

Every coordinate is ``x(s) = sum_c a_c f_c(s) + sum_k b_k sin(pi s) sin(k pi s)`` in normalised
time ``s = t / T`` (``t`` measured from the start of the motion, ``T`` the duration), with the
boundary coefficients ``a_c`` linear in the boundary values and in the velocities times ``T``
(:func:`torch_effort.basis.boundary_coefficients`). The graph lays out one column per boundary
term ``(c, d)`` and one per coefficient ``b`` (the transcription's layout), so that with constant
vectors of frequencies ``omega`` and phases ``phi`` (a quarter turn for the cosines) and 0/1 matrices
``E_boundary``, ``E_mode`` that sum each coordinate's columns::

    w     = [a, b]                                     (B, 1, L) weights of the L = 4D + n columns
    angle = s * omega + phi                            (B, F, L)
    value = sin(angle) * w                             the boundary functions, and sin(k pi s) b_k
    Q     = value @ E_boundary + sin(pi s) * (value @ E_mode)                   (B, F, D)

and ``dQ/ds`` by the product rule (``cos(angle) * omega * w`` for the columns, ``pi cos(pi s)`` for the
modes' common factor), divided by ``T``. Only ``MatMul``, ``Mul``, ``Add``, ``Div``, ``Sin``, ``Cos``,
``Unsqueeze`` and ``Concat`` appear besides the network's own (no ``Einsum``, no ``Gather``): every
backend of Unity's Inference Engine runs them. Joint limits of the transcription
(``alpha = lower + (upper - lower) cos^2 x``, section XIII) add ``Clip``, ``Sqrt`` and ``Acos`` for
the boundary values and ``cos^2``/``sin 2x`` for the outputs, as
:meth:`torch_effort.Transcription.to_physical` does.

A surrogate on the mapped Chebyshev basis (``spec["transcription"]["basis"]``,
:class:`torch_effort.Chebyshev`) gets its expansion instead. With ``tau`` the angle of
``s = (1 - cos(pi tau)) / 2`` (``Acos`` of ``sqrt(s)`` near the start and of ``sqrt((T - t) / T)``
near the end, so that float32 resolves both ends) and ``z = 2 tau - 1 = cos(theta)``: the boundary
functions ``1, s - s^2/2, s^2/2`` and the displacement shape, the mode positions
``sum_j C_jk cos(j theta)`` (the basis's own Chebyshev series, a constant ``J x n`` table) and the
mode velocities ``(1 - z^2) (cos(k theta) - beta_k)``; times outside ``[0, T]`` are held at the
ends. The same operators, no others (``Acos``, ``Sqrt``, ``Cos``, ``Clip``, ``MatMul``, ``Mul``,
``Add``, ``Sub``, ``Div``, ``Concat``, ``Unsqueeze``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch

from torch_effort.transcription import Layout

__all__ = ["PoseGraph", "pose_layout"]

_GROUPS = ("start", "end", "start_velocity", "end_velocity")
# the four boundary functions of Eq. A1 in s: 1, cos(pi s), sin(pi s / 2), cos(pi s / 2)
_BOUNDARY_FREQUENCY = (0.0, math.pi, math.pi / 2, math.pi / 2)
_BOUNDARY_IS_SINE = (False, False, True, False)
_BASES = ("appendix_a", "chebyshev")


def pose_layout(spec: Mapping[str, Any]) -> dict[str, Any]:
    """What a pose graph reads from a surrogate spec, checked.

    Args:
        spec: a surrogate network's ``spec`` (``coordinates`` ``{"passive", "active"}``, ``N_p``,
            ``N_a``, ``n_variables``, ``input_names``, ``transcription`` with ``joint_limits``).

    Returns:
        dict with ``coordinates`` (Q order), ``n_passive``, ``modes`` (per coordinate),
        ``columns``: for each of ``start``, ``end``, ``start_velocity``, ``end_velocity`` the input
        column of every coordinate, ``duration`` (its input column), ``joint_limits``
        ``{coordinate index: (lower, upper)}`` and ``basis`` (``"appendix_a"`` or ``"chebyshev"``).

    Raises:
        ValueError: a missing field, an input the pose needs that is not among ``input_names``
            (naming it), ``n_variables`` that does not match the mode counts, bad joint limits, a
            basis the graph does not lay out.
    """
    for key in ("coordinates", "N_p", "N_a", "n_variables", "input_names"):
        if key not in spec:
            raise ValueError(f"spec: missing field {key!r} (a surrogate spec, surrogate.network.make_spec)")
    coordinates = spec["coordinates"]
    if not isinstance(coordinates, Mapping) or not {"passive", "active"} <= set(coordinates):
        raise ValueError(f"spec.coordinates: expected {{'passive': [...], 'active': [...]}}, got {coordinates!r}")
    passive, active = list(coordinates["passive"]), list(coordinates["active"])
    names = passive + active
    layout = Layout(passive, active, int(spec["N_p"]), int(spec["N_a"]))
    modes = [block.modes for block in layout.blocks]
    if layout.n_variables != int(spec["n_variables"]):
        raise ValueError(
            f"spec.n_variables: expected D_p N_p + D_a N_a = {len(passive)}*{layout.n_passive_modes} + "
            f"{len(active)}*{layout.n_active_modes} = {layout.n_variables}, got {spec['n_variables']!r}"
        )
    inputs = list(spec["input_names"])
    where = {name: j for j, name in enumerate(inputs)}

    def column(name: str) -> int:
        if name not in where:
            raise ValueError(f"spec.input_names: the pose needs input {name!r}; the inputs are {inputs}")
        return where[name]

    columns = {group: [column(f"{group}.{q}") for q in names] for group in _GROUPS}
    columns["duration"] = column("duration")
    limits = {}
    record = spec.get("transcription") or {}
    basis = record.get("basis")  # absent: Appendix A (the records of the older files)
    basis_name = "appendix_a" if basis is None else basis.get("name") if isinstance(basis, Mapping) else None
    if basis_name not in _BASES:
        # the graph lays out one of these expansions: any other basis would give a wrong motion
        raise ValueError(f"spec.transcription.basis: the pose graph evaluates the bases {list(_BASES)}, got {basis!r}")
    for name, bounds in (record.get("joint_limits") or {}).items():
        if name not in active:
            raise ValueError(f"spec.transcription.joint_limits: {name!r} is not an active coordinate of {active}")
        lower, upper = (float(b) for b in bounds)
        if not lower < upper:
            raise ValueError(f"spec.transcription.joint_limits[{name!r}]: expected lower < upper, got {bounds!r}")
        limits[names.index(name)] = (lower, upper)
    return {
        "coordinates": names,
        "n_passive": len(passive),
        "modes": modes,
        "columns": columns,
        "joint_limits": limits,
        "n_inputs": len(inputs),
        "basis": basis_name,
    }


class PoseGraph(torch.nn.Module):
    """Problem inputs and frame times -> positions and velocities of every coordinate.

    Args:
        network: a module mapping ``(B, n_inputs)`` raw problem inputs to ``(B, n_variables)``
            coefficients in the transcription's layout, with a ``spec`` dict
            (:class:`surrogate.network.SurrogateNetwork`). It is held, not copied.
        spec: the spec to read the layout from; default ``network.spec``.
        dtype: of the constant tables (buffers), computed in float64 and rounded once: float32 for
            export (the default), float64 for reference computations (with a float64 network).
        hypotheses: with a network that predicts efforts (``spec["predicts_effort"]``), return every
            hypothesis's motion (``(B, K, F, D)``) and predicted effort (``(B, K)``) instead of the
            motion of the lowest predicted effort (``(B, F, D)``) and its effort (``(B,)``).

    Raises:
        ValueError: a spec without what the pose needs (:func:`pose_layout`); ``hypotheses`` for a
            network without a value head.
    """

    def __init__(
        self,
        network: torch.nn.Module,
        spec: Mapping[str, Any] | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        hypotheses: bool = False,
    ) -> None:
        super().__init__()
        spec = getattr(network, "spec", None) if spec is None else spec
        if not isinstance(spec, Mapping):
            raise ValueError(f"network.spec: expected a dict describing the surrogate, got {type(spec).__name__}")
        self.network = network
        self.predicts_effort = bool(spec.get("predicts_effort", False))
        if hypotheses and not self.predicts_effort:
            raise ValueError("hypotheses: the network has no value head (spec.predicts_effort is false)")
        self.all_hypotheses = bool(hypotheses)
        layout = pose_layout(spec)
        self.layout = layout
        self.coordinates: list[str] = layout["coordinates"]
        D = len(self.coordinates)
        n_in = layout["n_inputs"]
        modes: Sequence[int] = layout["modes"]
        n = sum(modes)
        f64 = torch.float64

        def select(groups: Sequence[str]) -> torch.Tensor:
            # (n_in, len(groups) D): inputs @ S picks the groups' columns (one 1 per column: exact)
            S = torch.zeros(n_in, len(groups) * D, dtype=f64)
            for g, group in enumerate(groups):
                for d, j in enumerate(layout["columns"][group]):
                    S[j, g * D + d] = 1.0
            return S

        duration = torch.zeros(n_in, 1, dtype=f64)
        duration[layout["columns"]["duration"], 0] = 1.0
        # boundary_coefficients as two linear maps: a (B, 4D), column c D + d, from the positions
        # [x0, x1] and from the s-velocities [u0, u1] = T [v0, v1]
        eye = torch.eye(D, dtype=f64)
        half, pi = 0.5 * eye, math.pi
        zero = torch.zeros(D, D, dtype=f64)
        from_position = torch.cat(
            [torch.cat([half, half, zero, zero], dim=1), torch.cat([half, -half, zero, zero], dim=1)], dim=0
        )
        from_velocity = torch.cat(
            [
                torch.cat([-eye / pi, eye / pi, 2 * eye / pi, zero], dim=1),
                torch.cat([eye / pi, eye / pi, zero, -2 * eye / pi], dim=1),
            ],
            dim=0,
        )
        # the L = 4D + n columns: boundary term (c, d), then every coefficient in layout order
        frequency, is_sine, is_mode, coordinate = [], [], [], []
        for c in range(4):
            for d in range(D):
                frequency.append(_BOUNDARY_FREQUENCY[c])
                is_sine.append(_BOUNDARY_IS_SINE[c])
                is_mode.append(False)
                coordinate.append(d)
        for d, K in enumerate(modes):
            for k in range(1, K + 1):
                frequency.append(k * math.pi)
                is_sine.append(True)
                is_mode.append(True)
                coordinate.append(d)
        # a cosine column is the sine a quarter turn on: sin(w s + pi/2) = cos(w s), exactly at w = 0
        phase = (1 - torch.tensor(is_sine, dtype=f64)) * (math.pi / 2)
        mode = torch.tensor(is_mode, dtype=f64)
        to_coordinate = torch.zeros(4 * D + n, D, dtype=f64)
        to_coordinate[torch.arange(4 * D + n), torch.tensor(coordinate)] = 1.0
        tables = {
            "select_position": select(("start", "end")),
            "select_velocity": select(("start_velocity", "end_velocity")),
            "select_duration": duration,
            "from_position": from_position,
            "from_velocity": from_velocity,
            "frequency": torch.tensor(frequency, dtype=f64),
            "phase": phase,
            "boundary_to_coordinate": to_coordinate * (1 - mode)[:, None],
            "mode_to_coordinate": to_coordinate * mode[:, None],
        }
        self.basis = layout["basis"]
        if self.basis == "chebyshev":  # its own columns: 4D boundary terms, n modes (no frequencies)
            del tables["frequency"], tables["phase"]
            tables.update(self._chebyshev_tables(modes, D))
        limits = layout["joint_limits"]
        self.has_joint_limits = bool(limits)
        if limits:
            # per coordinate (D,): limited or not, lower, span (1 where not limited)
            limited = torch.zeros(D, dtype=f64)
            lower = torch.zeros(D, dtype=f64)
            span = torch.ones(D, dtype=f64)
            for i, (lo, hi) in limits.items():
                limited[i], lower[i], span[i] = 1.0, lo, hi - lo
            tables.update(limited=limited, lower=lower, span=span)
        for name, value in tables.items():
            self.register_buffer(name, value.to(dtype))

    @staticmethod
    def _chebyshev_tables(modes: Sequence[int], D: int) -> dict[str, torch.Tensor]:
        """The constant tables of the mapped Chebyshev expansion (:class:`torch_effort.Chebyshev`), in
        float64: the boundary coefficients ``[x0, u0, u1, x1 - x0 - (u0 + u1) / 2]`` as maps from the
        positions and the ``s``-velocities (columns ``c D + d``), the expansion of the four boundary
        functions to those columns, the ``cos(j theta)`` orders, and per coefficient column its mode
        position's Chebyshev series (``J x n``), the order of its velocity polynomial (a 0/1 column) and
        its displacement constant ``beta``."""
        from torch_effort.basis import Chebyshev

        basis, f64 = Chebyshev(), torch.float64
        eye, zero = torch.eye(D, dtype=f64), torch.zeros(D, D, dtype=f64)
        from_position = torch.cat(
            [torch.cat([eye, zero, zero, -eye], dim=1), torch.cat([zero, zero, zero, eye], dim=1)], dim=0
        )
        from_velocity = torch.cat(
            [torch.cat([zero, eye, zero, -eye / 2], dim=1), torch.cat([zero, zero, eye, -eye / 2], dim=1)], dim=0
        )
        expand = torch.zeros(4, 4 * D, dtype=f64)
        for c in range(4):
            expand[c, c * D : (c + 1) * D] = 1.0
        n = sum(modes)
        J = max([basis.position_coefficients(K).shape[0] for K in modes if K] or [1])
        position = torch.zeros(J, n, dtype=f64)
        order = torch.zeros(J, n, dtype=f64)
        beta = torch.zeros(n, dtype=f64)
        start = 0
        for K in modes:
            if K:
                C = basis.position_coefficients(K)
                position[: C.shape[0], start : start + K] = C
                order[torch.arange(1, K + 1), torch.arange(start, start + K)] = 1.0
                beta[start : start + K] = basis.displacements(K)
            start += K
        mode_to_coordinate = torch.zeros(n, D, dtype=f64)
        mode_to_coordinate[torch.arange(n), torch.repeat_interleave(torch.arange(D), torch.tensor(list(modes)))] = 1.0
        return {
            "from_position": from_position,
            "from_velocity": from_velocity,
            "boundary_expand": expand,
            "boundary_to_coordinate": eye.repeat(4, 1),  # column c D + d -> coordinate d
            "mode_to_coordinate": mode_to_coordinate,
            "orders": torch.arange(J, dtype=f64),
            "mode_position": position,
            "mode_order": order,
            "mode_beta": beta,
        }

    def _chebyshev_columns(self, s: torch.Tensor, rest: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """At ``s`` ``(..., F, 1)`` in ``[0, 1]`` and ``rest = 1 - s`` (computed as ``(T - t) / T``: near
        the end, where the motion's velocity goes like ``sqrt(1 - s)``, ``1 - s`` rounded from a float32
        ``s`` would be off by 6e-8 absolute and the velocity by up to 1e-5): the boundary functions and
        their ``s``-derivatives on the ``4D`` boundary columns, and every mode's position and
        ``s``-velocity on the ``n`` coefficient columns (``(..., F, 4D)`` twice, ``(..., F, n)`` twice).

        The angle ``tau`` of ``s = (1 - cos(pi tau)) / 2`` is ``1 - (2 / pi) acos(sqrt(s))``, or
        ``(2 / pi) acos(sqrt(1 - s))`` for ``s > 1/2`` (each accurate near its own end, where the
        other's argument is close to 1; the switch is a ``Clip`` of ``(s - 1/2) 1e30``: no ``Where``);
        ``z = 2 tau - 1 = cos(theta)``, and the modes are polynomials in ``z`` evaluated as
        ``cos(j theta)``."""
        pi = math.pi
        root, root_rest = torch.sqrt(s), torch.sqrt(rest)
        upper = torch.clamp((s - 0.5) * 1e30, 0.0, 1.0)
        tau = (1 - upper) * (1 - (2 / pi) * torch.acos(root)) + upper * ((2 / pi) * torch.acos(root_rest))
        z = 2 * tau - 1
        e = 4 * tau * (1 - tau)  # 1 - z^2
        cos_j = torch.cos(torch.acos(torch.clamp(z, -1.0, 1.0)) * self.orders)  # (..., F, J)
        # integral_0^tau (1 - z^2) ds, with cos(pi tau) = 1 - 2 s and sin(pi tau) = 2 sqrt(s (1 - s))
        shape = -0.5 * e * (1 - 2 * s) + (4 - 8 * tau) * (root * root_rest) / pi + (8 / pi**2) * s
        i0 = 8 / pi**2
        zeros = 0 * s  # (no ones_like: that is Shape and Expand in ONNX)
        values = torch.cat([zeros + 1, s - s * s / 2, s * s / 2, shape / i0], dim=-1) @ self.boundary_expand
        slopes = torch.cat([zeros, rest, s, e / i0], dim=-1) @ self.boundary_expand
        mode_values = cos_j @ self.mode_position
        mode_slopes = e * (cos_j @ self.mode_order - self.mode_beta)
        return values, slopes, mode_values, mode_slopes

    def _chebyshev_motion(self, boundary, coefficients, duration, times):
        """Solver-coordinate positions and velocities of the Chebyshev expansion: ``boundary``
        ``(..., 1, 4D)``, ``coefficients`` ``(..., 1, n)``, ``duration`` and ``times`` ``(..., F, 1)``
        broadcastable (times outside ``[0, T]`` are held at the ends)."""
        s = torch.clamp(times / duration, 0.0, 1.0)
        rest = torch.clamp((duration - times) / duration, 0.0, 1.0)
        values, slopes, mode_values, mode_slopes = self._chebyshev_columns(s, rest)
        X = (values * boundary) @ self.boundary_to_coordinate + (mode_values * coefficients) @ self.mode_to_coordinate
        U = (slopes * boundary) @ self.boundary_to_coordinate + (mode_slopes * coefficients) @ self.mode_to_coordinate
        return X, U / duration

    def _to_model(self, X: torch.Tensor, Xdot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Solver to model coordinates (joint limits, as :meth:`torch_effort.Transcription.to_physical`)."""
        if not self.has_joint_limits:
            return X, Xdot
        lower, span, limited = self.lower, self.span, self.limited
        cos_x = torch.cos(X)
        Q = lower + span * cos_x * cos_x
        Qdot = -span * torch.sin(2 * X) * Xdot
        return limited * Q + (1 - limited) * X, limited * Qdot + (1 - limited) * Xdot

    def forward(self, inputs: torch.Tensor, times: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions and velocities at frame times.

        Args:
            inputs: ``(B, n_inputs)`` raw problem inputs in the layout ``spec["input_names"]``.
            times: ``(B, F)`` frame times measured from the start of each motion (``t - t0``), in
                the model's time unit; the expansion holds on ``[0, duration]`` (outside it the
                basis is extrapolated and means nothing).

        Returns:
            ``position`` and ``velocity``, each ``(B, F, D)`` in model coordinates, Q order
            (passive then active); with a value head also ``effort`` ``(B,)``, the predicted effort of
            the hypothesis shown; with ``hypotheses=True`` ``(B, K, F, D)`` each and ``(B, K)``.
        """
        if not self.predicts_effort:
            return self._motion(inputs, self.network(inputs), times)
        chosen, chosen_effort, coefficients, effort = self.network.predicted(inputs)
        if self.all_hypotheses:
            return (*self._motions(inputs, coefficients, times), effort)
        return (*self._motion(inputs, chosen, times), chosen_effort)

    def _boundary(self, inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 4D)`` boundary weights (solver coordinates) and ``(B, 1)`` durations."""
        duration = inputs @ self.select_duration  # (B, 1)
        position = inputs @ self.select_position  # (B, 2D): [x0, x1], model coordinates
        velocity = inputs @ self.select_velocity  # (B, 2D): [v0, v1]
        if self.has_joint_limits:  # to solver coordinates, as Transcription._boundary_to_solver
            limited = torch.cat([self.limited, self.limited])
            lower = torch.cat([self.lower, self.lower])
            span = torch.cat([self.span, self.span])
            fraction = torch.clamp((position - lower) / span, 0.0, 1.0)
            solver = torch.acos(torch.sqrt(fraction))
            position = limited * solver + (1 - limited) * position
            velocity = velocity / (limited * (-span * torch.sin(2 * solver)) + (1 - limited))
        return position @ self.from_position + (velocity * duration) @ self.from_velocity, duration

    def _motions(self, inputs: torch.Tensor, coefficients: torch.Tensor, times: torch.Tensor):
        """Every hypothesis's motion: ``(B, K, n)`` coefficients -> ``(B, K, F, D)`` positions and
        velocities (the algebra of :meth:`_motion` with a hypothesis axis; no reshape of a dynamic axis)."""
        boundary, duration = self._boundary(inputs)
        if self.basis == "chebyshev":
            t = times.unsqueeze(-1).unsqueeze(1)  # (B, 1, F, 1)
            b = boundary.unsqueeze(1).unsqueeze(1)  # (B, 1, 1, 4D)
            X, Xdot = self._chebyshev_motion(b, coefficients.unsqueeze(2), duration.unsqueeze(-1).unsqueeze(-1), t)
            return self._to_model(X, Xdot)
        K = coefficients.shape[1]
        ones = torch.ones(1, K, 1, dtype=boundary.dtype, device=boundary.device)
        weights = torch.cat([boundary.unsqueeze(1) * ones, coefficients], dim=2).unsqueeze(2)  # (B, K, 1, L)
        s = (times / duration).unsqueeze(-1).unsqueeze(1)  # (B, 1, F, 1)
        angle = s * self.frequency + self.phase  # (B, 1, F, L)
        value = torch.sin(angle) * weights  # (B, K, F, L)
        slope = torch.cos(angle) * (self.frequency * weights)
        envelope, envelope_slope = torch.sin(math.pi * s), math.pi * torch.cos(math.pi * s)
        modes = value @ self.mode_to_coordinate  # (B, K, F, D)
        X = value @ self.boundary_to_coordinate + envelope * modes
        Xdot = slope @ self.boundary_to_coordinate + envelope * (slope @ self.mode_to_coordinate)
        Xdot = (Xdot + envelope_slope * modes) / duration.unsqueeze(-1).unsqueeze(-1)
        return self._to_model(X, Xdot)

    def _motion(self, inputs: torch.Tensor, coefficients: torch.Tensor, times: torch.Tensor):
        """``(B, n)`` coefficients -> ``(B, F, D)`` positions and velocities (the module docstring)."""
        boundary, duration = self._boundary(inputs)  # (B, 4D) solver coordinates, (B, 1)
        if self.basis == "chebyshev":
            t = times.unsqueeze(-1)  # (B, F, 1)
            b, x = boundary.unsqueeze(1), coefficients.unsqueeze(1)  # (B, 1, 4D), (B, 1, n)
            X, Xdot = self._chebyshev_motion(b, x, duration.unsqueeze(-1), t)
            return self._to_model(X, Xdot)
        weights = torch.cat([boundary, coefficients], dim=1).unsqueeze(1)  # (B, 1, L)
        s = (times / duration).unsqueeze(-1)  # (B, F, 1)
        angle = s * self.frequency + self.phase  # (B, F, L)
        value = torch.sin(angle) * weights  # h_j(s) w_j: boundary functions, and sin(k pi s) b_k
        slope = torch.cos(angle) * (self.frequency * weights)  # h_j'(s) w_j
        # the modes' common factor sin(pi s) (B, F, 1) multiplies after the sums over columns
        envelope, envelope_slope = torch.sin(math.pi * s), math.pi * torch.cos(math.pi * s)
        modes = value @ self.mode_to_coordinate  # (B, F, D)
        X = value @ self.boundary_to_coordinate + envelope * modes  # solver coordinates
        Xdot = slope @ self.boundary_to_coordinate + envelope * (slope @ self.mode_to_coordinate)
        Xdot = (Xdot + envelope_slope * modes) / duration.unsqueeze(-1)
        return self._to_model(X, Xdot)
