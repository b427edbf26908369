import os
import sys

import pytest
import torch

# tests import the shared catalogue as `problems`
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(autouse=True)
def _float64_default():
    before = torch.get_default_dtype()
    yield
    torch.set_default_dtype(before)


@pytest.fixture(scope="session")
def monkey_handstand_solutions():
    """The hand-stand (N_a = 12, N_p = 120, Eq. 69 power) solved from zero once per test session,
    with the paper's Simpson(24) rule and with the default converged Gauss-Legendre rule."""
    import problems

    import torch_effort as te

    out = {}
    for name, quadrature in (("simpson24", te.Simpson(24)), ("gauss", None)):
        tr = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper", quadrature=quadrature)
        out[name] = te.solve(tr, problems.monkey_handstand(), throw=False)
    return out
