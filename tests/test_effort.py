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
