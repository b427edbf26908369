"""Quadrature rules: the large Gauss-Legendre rules of the converged effort."""

import numpy as np
import pytest

import torch_effort as te


@pytest.mark.parametrize("n", [1001, 1002, 1201])
def test_large_gauss_legendre_rules_match_the_eigenvalue_method(n):
    """Above 1000 nodes the rule comes from Newton's method on the recurrence (O(n^2)). Its nodes equal
    numpy's companion-matrix rule to rounding; its weights agree to numpy's own error (4e-9 relative at
    the end nodes for n = 1001, where mpmath at 40 digits puts ours within 5e-12) and integrate
    x^(2k) more exactly than numpy's (measured at n = 1001, k = 999: 8e-14 against 1.3e-10)."""
    from torch_effort.quadrature import _legendre_newton

    x, w = _legendre_newton(n)
    xr, wr = np.polynomial.legendre.leggauss(n)
    np.testing.assert_allclose(x, xr, rtol=0, atol=1e-14)
    np.testing.assert_allclose(w, wr, rtol=1e-8, atol=0)
    for k in (50, 500, n - 2):
        exact = 2 / (2 * k + 1)
        ours, theirs = abs(np.sum(w * x ** (2 * k)) - exact) / exact, abs(np.sum(wr * xr ** (2 * k)) - exact) / exact
        assert ours <= 1e-12 and ours <= theirs


def test_the_largest_rules_integrate_polynomials_exactly():
    s, w = te.GaussLegendre(6416).nodes_and_weights()  # the converged rule for N_p = 800
    assert s.shape == w.shape == (6416,) and bool(np.all(np.diff(s) > 0)) and 0 < s[0] and s[-1] < 1
    for k in (0, 1, 7, 400, 6000):
        assert abs(float(np.sum(w * s**k)) - 1 / (k + 1)) <= 1e-13 * max(1.0, 1 / (k + 1)) * 10
    np.testing.assert_allclose(s + s[::-1], 1.0, rtol=0, atol=1e-15)
