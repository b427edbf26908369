"""Effort rates (Eqs. 7-8), power variants and quadrature rules."""

import math

import pytest
import torch

import torch_effort as te


def test_builtin_rates_satisfy_eqs_7_8():
    te.PowerSquared().check_properties()
    te.PowerPolynomial({2: 1.0, 3: 1.0, 4: 1.0}).check_properties()
    te.BreakingStrength([1.0, 2.0], exponent=1.5).check_properties()
    te.CallableRate(lambda P: torch.log(torch.cosh(P))).check_properties()


@pytest.mark.parametrize(
    "fn, message",
    [
        (lambda P: P**2 + 1.0, r"f\(0\) must be 0"),
        (lambda P: P**3, r"f\(P\) must be > 0"),
        (lambda P: P**2 * (P - 3) ** 2, r"f'\(P\) must have the sign of P"),
    ],
)
def test_rates_breaking_eqs_7_8_are_rejected(fn, message):
    with pytest.raises(ValueError, match=message):
        te.CallableRate(fn).check_properties()
    with pytest.raises(ValueError, match=message):
        te.Transcription(te.models.SpringMasses(), 2, 4, effort_rate=te.CallableRate(fn))


def test_polynomial_rate_values_and_validation():
    rate = te.PowerPolynomial({2: 1.0, 3: 0.5, 4: 0.25})
    P = torch.tensor(2.0, dtype=torch.float64)
    assert float(rate(P, torch.zeros(1), {})) == pytest.approx(4 + 4 + 4)
    with pytest.raises(ValueError, match="integers >= 2"):
        te.PowerPolynomial({1: 1.0})


def test_breaking_strength_adds_force_term():
    rate = te.BreakingStrength([2.0, 0.5], exponent=2.0)
    A = torch.tensor([1.0, 2.0], dtype=torch.float64)
    P = torch.tensor(0.5, dtype=torch.float64)
    assert float(rate(P, A, {})) == pytest.approx(0.25 + (2.0 * 1 + 0.5 * 4) ** 2)


def test_power_variants_agree_on_shell_and_differ_off_shell():
    """On a physical node (A_p = 0) full, active and paper power agree (Eqs. 54, 69)."""
    model = te.models.SpringMasses(m=1.5, k=0.8)
    p = {k: torch.tensor(v, dtype=torch.float64) for k, v in model.parameters.items()}
    Q = torch.tensor([0.3, -0.2], dtype=torch.float64)
    Qd = torch.tensor([0.7, 1.1], dtype=torch.float64)
    add = torch.tensor(0.4, dtype=torch.float64)
    qdd_phys = 0.8 / 1.5 * (Q[1] - Q[0])  # Eq. 53
    powers = {}
    for name in ("full", "active", "paper"):
        tr = te.Transcription(model, 2, 4, power=name)
        for label, qdd in (("on", qdd_phys), ("off", qdd_phys + 0.5)):
            y = torch.stack([Q, Qd, torch.stack([qdd, add])])
            powers[name, label] = float(tr.node_physics(y, p)[-1])
    assert powers["full", "on"] == pytest.approx(powers["active", "on"], abs=1e-14)
    assert powers["full", "on"] == pytest.approx(powers["paper", "on"], abs=1e-14)
    assert abs(powers["full", "off"] - powers["paper", "off"]) > 1e-3
    weighted = te.Transcription(model, 2, 4, power=te.WeightedPower({"alpha": 2.0}))
    y = torch.stack([Q, Qd, torch.stack([qdd_phys, add])])
    assert float(weighted.node_physics(y, p)[-1]) == pytest.approx(2 * powers["active", "on"], abs=1e-14)


def test_paper_power_requires_a_paper_expression():
    with pytest.raises(ValueError, match="power: 'paper' needs a model with a paper expression; HangingChain has none"):
        te.Transcription(te.models.HangingChain(3), 2, 4, power="paper")


def test_quadrature_rules():
    s, w = te.GaussLegendre(5).nodes_and_weights()
    assert w.sum() == pytest.approx(1.0)
    assert float((w * s**9).sum()) == pytest.approx(0.1, abs=1e-14)  # exact to degree 9
    s, w = te.Simpson(8).nodes_and_weights()
    assert float((w * s**3).sum()) == pytest.approx(0.25, abs=1e-14)  # exact for cubics
    assert float((w * torch.sin(math.pi * torch.as_tensor(s)).numpy()).sum()) == pytest.approx(2 / math.pi, abs=1e-3)


# ---- Eq. 7 for the strengths given (issue 21) ----------------------------------------------------
@pytest.mark.parametrize("strengths", [[-10.0, -10.0], [-1.0, 1.0], [1.0, float("nan")], [True, 1.0]])
def test_a_breaking_strength_that_can_make_the_rate_negative_is_refused(strengths):
    """A negative strength makes f = P^2 + (A . B . A)^n negative for large forces (toy 2 once
    'converged' to an effort of -7436 with strengths -10); refused when built, naming the entry."""
    with pytest.raises(ValueError, match=r"BreakingStrength.strengths\[[01]\]: expected a finite number >= 0"):
        te.BreakingStrength(strengths)


def test_breaking_strengths_must_match_the_model():
    model = te.models.SpringMasses()
    with pytest.raises(ValueError, match=r"expected 2 entries \(one per coordinate of the model\), got 3"):
        te.Transcription(model, 2, 4, effort_rate=te.BreakingStrength([1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"strengths\[0\]: 'stiffness' is not a parameter of the model"):
        te.Transcription(model, 2, 4, effort_rate=te.BreakingStrength(["stiffness", 1.0]))


def _strength_model(strength: float = 1.0) -> te.FunctionModel:
    """Toy 2 written out with a real-valued parameter ``b`` that only the effort rate reads."""

    def kinetic(Q, Qd, p):
        return 0.5 * p["m"] * (Qd**2).sum()

    def potential(Q, p):
        return 0.5 * p["k"] * (Q[0] - Q[1]) ** 2

    return te.FunctionModel(
        passive=["q"],
        active=["alpha"],
        kinetic_energy=kinetic,
        potential_energy=potential,
        parameters={"m": 1.0, "k": 1.0, "b": strength},
    )


def test_named_strengths_are_checked_per_element_and_solve_as_numbers():
    """A strength named by a model parameter varies per element: each element solves as the same
    problem with that number as its strength, and an element whose value is negative is refused,
    naming the element (the model's own value too, when the transcription is built)."""
    import problems as P

    model = _strength_model()
    rate = te.BreakingStrength(["b", 0.5], exponent=1.0)
    tr = te.Transcription(model, 6, 30, effort_rate=rate)
    b = torch.tensor([0.0, 0.3, 2.0], dtype=torch.float64)
    bc = (P.TOY2_START, P.TOY2_END, P.TOY2_START_VELOCITY, P.TOY2_END_VELOCITY)
    batch = te.ProblemBatch(model, *bc, t0=0.0, t1=2.0, parameters={"b": b})
    sol = te.solve(tr, batch)
    for i, value in enumerate(b.tolist()):
        alone = te.Transcription(model, 6, 30, effort_rate=te.BreakingStrength([value, 0.5]))
        one = te.solve(alone, te.ProblemBatch(model, *bc, t0=0.0, t1=2.0))
        assert float(sol.effort[i]) == pytest.approx(float(one.effort[0]), rel=1e-9)
    assert float(sol.effort[2]) > float(sol.effort[1]) > float(sol.effort[0]) > 0
    bad = te.ProblemBatch(model, *bc, t0=0.0, t1=2.0, parameters={"b": torch.tensor([1.0, -0.5, 2.0])})
    with pytest.raises(ValueError, match=r"parameter 'b': expected values >= 0 .*got -0.5 in element 1"):
        te.solve(tr, bad)
    with pytest.raises(ValueError, match=r"parameter 'b': expected a value >= 0 .*the model's value -1.0"):
        te.Transcription(_strength_model(-1.0), 6, 30, effort_rate=rate)


def test_a_rate_negative_at_a_non_zero_force_is_refused():
    """Eq. 7 holds whatever the generalized force: a user's rate with a negative force term is refused."""

    class Negative(te.effort.EffortRate):
        def __call__(self, P, A, p):
            return P * P - 1e-3 * (A * A).sum()

    with pytest.raises(ValueError, match=r"Negative: f\(0, A\) must be >= 0 .*f\(0, A=\[0.01, 0.0\]\) = -1"):
        te.Transcription(te.models.SpringMasses(), 2, 4, effort_rate=Negative())
