"""Power expressions and effort rates.

The effort is ``F = integral f dt`` (Eq. 5). Here the effort rate is a function of the power ``P``
and, optionally, of the generalized force ``A`` (the breaking-strength term of section XIV).

Power (what ``P`` means at a node), chosen by ``Transcription(power=...)``:

* ``"full"`` (default): ``P = Qdot . A`` over all coordinates (Eq. 26). For a conservative model this
  is ``dE/dt`` identically (Appendix C).
* ``"active"``: ``P = alpha_dot . A_a``, equal to the above wherever ``A_p = 0`` (e.g. Eq. 69).
* ``"paper"``: the model's own expression from the paper (Eq. 54 for toy 2, Eq. 69 for the monkey).
  Off the collocation nodes these forms differ; the paper's numbers need its form.
* :class:`WeightedPower`: ``P = Qdot . W . A`` with a diagonal weight per coordinate (section XIV).
* any callable ``power(Q, Qdot, Qddot, A, p) -> 0-d tensor``.

Effort rates: :class:`PowerSquared` (``f = P^2``, Eq. 38, default), :class:`PowerPolynomial`
(asymmetric ``c2 P^2 + c3 P^3 + c4 P^4``, section X), :class:`BreakingStrength` (adds
``(A . B . A)^n``), and :class:`CallableRate` for any ``f(P)``.

The paper requires (Eqs. 7-8) ``f(0) = 0``, ``f(P) > 0`` for ``P != 0``, and ``f'(P)`` with the sign
of ``P``; the solver (a Newton method on the node Hessians of ``f``) also needs ``f`` twice continuously
differentiable (no kink such as ``|P|`` at 0). :meth:`EffortRate.check_properties` tests these on a
grid of powers, and ``f(P, A) > 0`` for ``P != 0`` on a grid of generalized forces too (a rate with a
force term, such as :class:`BreakingStrength`, must not turn negative where ``A != 0``), at the model's
parameter values; :meth:`EffortRate.check_elements` checks what depends on each element's parameters
(a :class:`BreakingStrength` whose strengths name model parameters) in every solve.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import torch

from torch_effort.model import LagrangianModel, Params, check_transformable

__all__ = [
    "Power",
    "FullPower",
    "ActivePower",
    "PaperPower",
    "WeightedPower",
    "CallablePower",
    "make_power",
    "EffortRate",
    "PowerSquared",
    "PowerPolynomial",
    "BreakingStrength",
    "CallableRate",
]


# ---- power --------------------------------------------------------------------------------
class Power:
    """How the power ``P`` is computed at one node; subclasses implement :meth:`__call__`."""

    def bind(self, model: LagrangianModel) -> Power:
        """Check the expression against ``model``; return the object to use."""
        return self

    def __call__(self, Q, Qdot, Qddot, A, p: Params) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class FullPower(Power):
    """``P = Qdot . A`` (Eq. 26)."""

    def __call__(self, Q, Qdot, Qddot, A, p):
        return (Qdot * A).sum()


@dataclass
class ActivePower(Power):
    """``P = alpha_dot . A_a``: only the active coordinates (equal to Eq. 26 on physical paths)."""

    n_passive: int = 0

    def bind(self, model):
        return ActivePower(model.n_passive)

    def __call__(self, Q, Qdot, Qddot, A, p):
        return (Qdot[self.n_passive :] * A[self.n_passive :]).sum()


@dataclass
class PaperPower(Power):
    """The model's :meth:`~torch_effort.LagrangianModel.paper_power` (Eq. 54 / Eq. 69)."""

    model: LagrangianModel | None = None

    def bind(self, model):
        if type(model).paper_power is LagrangianModel.paper_power:
            raise ValueError(f"power: 'paper' needs a model with a paper expression; {type(model).__name__} has none")
        return PaperPower(model)

    def __call__(self, Q, Qdot, Qddot, A, p):
        return self.model.paper_power(Q, Qdot, Qddot, A, p)


@dataclass
class WeightedPower(Power):
    """``P = Qdot . W . A`` with diagonal ``W`` (section XIV).

    Args:
        weights: a mapping coordinate name -> weight (others 1), or a sequence of ``D`` weights.
    """

    weights: Mapping[str, float] | Sequence[float]
    _vector: tuple[float, ...] = field(default=(), repr=False)

    def bind(self, model):
        if isinstance(self.weights, Mapping):
            vec = [1.0] * model.n_coordinates
            for name, w in self.weights.items():
                vec[model.index(name)] = float(w)
        else:
            vec = [float(w) for w in self.weights]
            if len(vec) != model.n_coordinates:
                raise ValueError(f"WeightedPower.weights: expected {model.n_coordinates} weights, got {len(vec)}")
        return WeightedPower(self.weights, tuple(vec))

    def __call__(self, Q, Qdot, Qddot, A, p):
        w = torch.tensor(self._vector, dtype=Qdot.dtype, device=Qdot.device)
        return (Qdot * w * A).sum()


@dataclass
class CallablePower(Power):
    """A user expression ``fn(Q, Qdot, Qddot, A, p) -> 0-d tensor``."""

    fn: Callable[..., torch.Tensor]

    def __call__(self, Q, Qdot, Qddot, A, p):
        return self.fn(Q, Qdot, Qddot, A, p)


_POWERS = {"full": FullPower, "active": ActivePower, "paper": PaperPower}


def make_power(power: str | Power | Callable, model: LagrangianModel) -> Power:
    """Resolve a ``power`` argument for ``model``.

    Raises:
        ValueError: unknown name, or ``"paper"`` for a model without a paper expression.
    """
    if isinstance(power, str):
        try:
            power = _POWERS[power]()
        except KeyError:
            raise ValueError(
                f"power: expected one of {sorted(_POWERS)}, a Power or a callable; got {power!r}"
            ) from None
    elif not isinstance(power, Power):
        if not callable(power):
            raise ValueError(f"power: expected a name, a Power or a callable; got {power!r}")
        power = CallablePower(power)
    return power.bind(model)


# ---- effort rates -------------------------------------------------------------------------
class EffortRate:
    """An effort rate ``f(P, A, p)``; subclasses implement :meth:`__call__`."""

    def __call__(self, P: torch.Tensor, A: torch.Tensor, p: Params) -> torch.Tensor:  # pragma: no cover
        raise NotImplementedError

    def check_properties(
        self,
        powers: torch.Tensor | None = None,
        force_dim: int = 1,
        parameters: Mapping[str, float | torch.Tensor] | None = None,
    ) -> None:
        """Check Eqs. 7-8 on a grid of powers (with ``A = 0``), and ``f(P, A) > 0`` for ``P != 0`` on a
        grid of non-zero generalized forces.

        Args:
            powers: 1-D powers to test; default 0 and 200 log-spaced magnitudes in ``[1e-3, 10]`` of
                each sign.
            force_dim: size of the generalized force passed to the rate (the model's ``D``).
            parameters: the model's parameter values (name -> number or 0-d tensor) the rate is called
                with; default none.

        Raises:
            ValueError: naming the first power where ``f(0) != 0``, ``f(P) <= 0`` or ``f'(P)`` has the
                wrong sign, the first power and force where ``f(P, A) <= 0`` for ``P != 0`` (or
                ``f(0, A) < 0``; forces ``+-c e_i`` and ``+-c (1, ..., 1)`` for ``c`` in 1e-2, 1, 1e2),
                or where ``f`` is not twice continuously differentiable: ``f''`` is not finite, or
                ``f'`` changes between neighbouring grid powers by other than the integral of ``f''``
                (Simpson's rule, to 1e-3 relative), which a kink or a jump of ``f''`` breaks.
        """
        if powers is None:
            mags = torch.logspace(-3, 1, 200, dtype=torch.float64)
            powers = torch.cat([-mags.flip(0), mags.new_zeros(1), mags])
        params = {k: torch.as_tensor(v, dtype=powers.dtype) for k, v in (parameters or {}).items()}
        zero_force = torch.zeros(force_dim, dtype=powers.dtype)
        # first under the transforms the transcription takes (a clear error for an `if` or `.item()`),
        # with the parameters batched per node as the transcription batches them
        sample = (
            powers[powers != 0][:2],
            zero_force.expand(2, -1) + 0.1,
            {k: v.expand(2) for k, v in params.items()},
        )
        check_transformable(f"effort_rate {type(self).__name__}", self._rate_of, sample, (0, 1))

        def rate(P):
            return self(P, zero_force, params)

        values = torch.func.vmap(rate)(powers)
        slopes = torch.func.vmap(torch.func.grad(rate))(powers)
        f0 = rate(powers.new_zeros(()))
        if abs(float(f0)) > 1e-14:
            raise ValueError(f"{type(self).__name__}: f(0) must be 0 (Eq. 7), got {float(f0)!r}")
        nonzero = powers != 0
        bad = nonzero & ~(values > 0)
        if bad.any():
            P = float(powers[bad][0])
            raise ValueError(
                f"{type(self).__name__}: f(P) must be > 0 for P != 0 (Eq. 7); f({P}) = {float(values[bad][0])}"
            )
        bad = nonzero & ~(slopes * torch.sign(powers) > 0)
        if bad.any():
            P = float(powers[bad][0])
            raise ValueError(
                f"{type(self).__name__}: f'(P) must have the sign of P (Eq. 8); f'({P}) = {float(slopes[bad][0])}"
            )
        self._check_smooth(rate, powers.sort().values)
        self._check_with_forces(powers, force_dim, params)

    def check_elements(self, parameters: Mapping[str, torch.Tensor], force_dim: int) -> None:
        """Check what depends on each element's parameter values (:meth:`Transcription.prepare
        <torch_effort.Transcription.prepare>` calls it for every batch it solves); nothing for a rate
        that does not read them.

        Args:
            parameters: name -> ``(B,)`` values of the batch.
            force_dim: the model's ``D``.

        Raises:
            ValueError: naming the element, the parameter and its value, where the rate would break Eq. 7.
        """

    def _rate_of(self, P, A, p):
        return self(P, A, p)

    def _check_with_forces(self, powers: torch.Tensor, force_dim: int, params) -> None:
        """``f(P, A) > 0`` for ``P != 0`` (and ``>= 0`` at ``P = 0``) on forces ``+-c e_i``, ``+-c 1``."""
        if force_dim < 1:
            return
        eye = torch.eye(force_dim, dtype=powers.dtype)
        ones = torch.ones(1, force_dim, dtype=powers.dtype)
        directions = torch.cat([eye, -eye, ones, -ones])
        scales = torch.tensor([1e-2, 1.0, 1e2], dtype=powers.dtype)
        forces = (scales[:, None, None] * directions[None]).reshape(-1, force_dim)  # (K, D)

        def at_force(A):
            return torch.func.vmap(lambda P: self(P, A, params))(powers)

        values = torch.func.vmap(at_force)(forces)  # (K, N)
        zero = (powers == 0)[None, :]
        bad = torch.where(zero, ~(values >= 0), ~(values > 0))
        if bad.any():
            k, j = (int(i) for i in bad.nonzero()[0])
            P, A = float(powers[j]), [float(a) for a in forces[k]]
            want = "f(0, A) must be >= 0" if P == 0 else "f(P, A) must be > 0 for P != 0"
            raise ValueError(
                f"{type(self).__name__}: {want} (Eq. 7, whatever the generalized force A); "
                f"f({P:.4g}, A={A}) = {float(values[k, j])!r}"
            )

    def _check_smooth(self, rate, powers: torch.Tensor) -> None:
        """``f'(b) - f'(a) = integral_a^b f''`` between neighbouring powers (see :meth:`check_properties`)."""
        curvature = torch.func.vmap(torch.func.grad(torch.func.grad(rate)))
        a, b = powers[:-1], powers[1:]
        slope = torch.func.vmap(torch.func.grad(rate))
        fa, fb, fm = curvature(a), curvature(b), curvature((a + b) / 2)
        change = slope(b) - slope(a)
        simpson = (b - a) / 6 * (fa + 4 * fm + fb)
        scale = slope(a).abs() + slope(b).abs() + (b - a) * (fa.abs() + fm.abs() + fb.abs())
        finite = torch.isfinite(fa) & torch.isfinite(fb) & torch.isfinite(fm)
        bad = ~finite | ~((change - simpson).abs() <= 1e-3 * scale + 1e-300)
        if bad.any():
            i = int(bad.nonzero()[0])
            raise ValueError(
                f"{type(self).__name__}: the effort rate must be smooth, twice continuously differentiable in P, "
                f"because the solver uses its Hessian; between P = {float(a[i]):.3g} and {float(b[i]):.3g} "
                f"f' changes by {float(change[i]):.6g} but the integral of f'' is {float(simpson[i]):.6g} "
                "(a kink such as abs(P) at 0, or a jump of f''); use e.g. P**2, a polynomial, or a smooth "
                "approximation such as sqrt(P**2 + eps**2) - eps"
            )


@dataclass(frozen=True)
class PowerSquared(EffortRate):
    """``f = P^2`` (Eq. 38)."""

    def __call__(self, P, A, p):
        return P * P


@dataclass(frozen=True)
class PowerPolynomial(EffortRate):
    """``f = sum_n c_n P^n`` over ``coefficients = {n: c_n}``, e.g. ``{2: 1, 3: 1, 4: 1}`` (section X).

    Raises:
        ValueError: for a power ``n < 2`` (it would break Eq. 7 or 8 at ``P = 0``).
    """

    coefficients: Mapping[int, float] = field(default_factory=lambda: {2: 1.0})

    def __post_init__(self):
        for n in self.coefficients:
            if int(n) != n or n < 2:
                raise ValueError(f"PowerPolynomial.coefficients: powers must be integers >= 2, got {n!r}")

    def __call__(self, P, A, p):
        total = P * 0.0
        for n, c in self.coefficients.items():
            total = total + float(c) * P ** int(n)
        return total


@dataclass(frozen=True)
class BreakingStrength(EffortRate):
    """``f = base(P) + (A . B . A)^n`` (section XIV) with diagonal ``B``.

    Args:
        strengths: ``D`` diagonal entries of ``B``, one per coordinate in ``Q`` order: each a number
            ``>= 0`` or the name of a model parameter, whose value then comes from each problem
            (``ProblemBatch(parameters=...)``), so that strengths may differ per batch element.
        exponent: ``n > 0``; ``n >= 1`` keeps the rate twice differentiable at ``A = 0``.
        base: the power-dependent part (default :class:`PowerSquared`).

    A negative strength would make ``f`` negative wherever its force component is large (against
    Eq. 7, and the minimiser would seek large forces): numbers are checked here, named strengths
    against the model's values when a transcription is built and against every element's values in
    every solve (:meth:`check_elements`).

    Raises:
        ValueError: an exponent ``<= 0``; a strength that is neither a finite number ``>= 0`` nor a name.
    """

    strengths: Sequence[float | str]
    exponent: float = 1.0
    base: EffortRate = field(default_factory=PowerSquared)

    def __post_init__(self):
        if not self.exponent > 0:
            raise ValueError(f"BreakingStrength.exponent: expected > 0, got {self.exponent!r}")
        entries = self.strengths.tolist() if isinstance(self.strengths, torch.Tensor) else self.strengths
        if isinstance(entries, (str, bytes)) or not isinstance(entries, Sequence):
            raise ValueError(f"BreakingStrength.strengths: expected a sequence of D strengths, got {self.strengths!r}")
        for i, value in enumerate(entries):
            if isinstance(value, str):
                continue
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"BreakingStrength.strengths[{i}]: expected a finite number >= 0 (or a model parameter's "
                    f"name), got {value!r}; a negative strength makes the effort rate negative for large forces, "
                    "against Eq. 7 (f > 0 for P != 0)"
                )
        object.__setattr__(self, "strengths", tuple(entries))

    def _diagonal(self, A, p):
        values = [p[s].to(A.dtype) if isinstance(s, str) else A.new_tensor(float(s)) for s in self.strengths]
        return torch.stack(values)

    def __call__(self, P, A, p):
        if len(self.strengths) != A.shape[0]:
            raise ValueError(f"BreakingStrength.strengths: expected {A.shape[0]} entries, got {len(self.strengths)}")
        b = self._diagonal(A, p)
        return self.base(P, A, p) + ((A * b * A).sum()) ** self.exponent

    def check_properties(self, powers=None, force_dim=None, parameters=None):
        """As :meth:`EffortRate.check_properties`, after checking the strengths against the model.

        Raises:
            ValueError: ``force_dim`` (the model's ``D``) other than the number of strengths; a named
                strength that is not one of ``parameters`` or whose value there is negative.
        """
        n = len(self.strengths)
        if force_dim is not None and force_dim != n:
            raise ValueError(
                f"BreakingStrength.strengths: expected {force_dim} entries (one per coordinate of the model), got {n}"
            )
        params = dict(parameters or {})
        for i, name in enumerate(self.strengths):
            if not isinstance(name, str):
                continue
            if name not in params:
                raise ValueError(
                    f"BreakingStrength.strengths[{i}]: {name!r} is not a parameter of the model; expected a number "
                    f">= 0 or one of {sorted(params)}"
                )
            if not float(params[name]) >= 0:
                raise ValueError(
                    f"BreakingStrength.strengths[{i}] = parameter {name!r}: expected a value >= 0 (a negative strength "
                    f"makes the effort rate negative, against Eq. 7), got the model's value {float(params[name])!r}"
                )
        super().check_properties(powers, force_dim=n, parameters=params)

    def check_elements(self, parameters, force_dim):
        """Every element's value of each named strength is a finite number ``>= 0``.

        Raises:
            ValueError: naming the strength, the parameter, the first element below 0 and its value.
        """
        for i, name in enumerate(self.strengths):
            if not isinstance(name, str) or name not in parameters:
                continue
            values = torch.as_tensor(parameters[name]).reshape(-1)
            # a non-finite value is the solver's NONFINITE_INPUT, not solved; anything else must be >= 0
            bad = torch.isfinite(values) & ~(values >= 0)
            if bad.any():
                j = int(bad.nonzero()[0])
                raise ValueError(
                    f"BreakingStrength.strengths[{i}] = parameter {name!r}: expected values >= 0 (a negative strength "
                    f"makes the effort rate negative, against Eq. 7), got {float(values[j])!r} in element {j}"
                )


@dataclass(frozen=True)
class CallableRate(EffortRate):
    """Any effort rate of the power alone, ``f = fn(P)``, written with torch operations.

    Args:
        fn: ``fn(P) -> f`` with ``P`` a 0-d tensor (the power at one node; the transcription batches
            it with ``torch.func.vmap``) and ``f`` a 0-d tensor. It must satisfy Eqs. 7-8 (``f(0) = 0``,
            ``f > 0`` elsewhere, ``f'`` with the sign of ``P``) and be smooth, twice continuously
            differentiable, since the solver uses its Hessian: ``lambda P: P**2 + P**4`` works,
            ``lambda P: P.abs()`` does not. Checked when a transcription is built.

    Raises:
        TypeError: if ``fn`` cannot be called as ``fn(P)`` with one 0-d tensor.
        ValueError: if ``fn(P)`` is not a 0-d tensor.
    """

    fn: Callable[[torch.Tensor], torch.Tensor]

    def __post_init__(self):
        sample = torch.tensor(0.5, dtype=torch.float64)
        try:
            value = self.fn(sample)
        except TypeError as error:
            raise TypeError(
                f"CallableRate.fn: expected fn(P) -> f, called with one 0-d tensor, the power at a node; "
                f"calling {self.fn!r} so raised TypeError: {error}"
            ) from error
        if not isinstance(value, torch.Tensor) or value.shape != ():
            shown = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            raise ValueError(f"CallableRate.fn: expected fn(P) to return a 0-d tensor, got {shown}")

    def __call__(self, P, A, p):
        return self.fn(P)
