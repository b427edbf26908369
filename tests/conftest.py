import os
import sys

# One thread for everything the tests run (torch, OpenMP, BLAS, subprocesses that inherit the
# environment), set before torch loads: on a shared 2-core machine two threads per operator made the
# suite 5x slower under contention (issue 9). The solver's own default is one thread too; tests that
# need more ask for them.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

# tests import the shared catalogue as `problems`
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(autouse=True)
def _float64_default():
    before = torch.get_default_dtype()
    yield
    torch.set_default_dtype(before)


# ---- the toy-2 vocabulary: one name per thing, shared by every test file ---------------------------
@pytest.fixture(scope="session")
def toy2_model():
    """Toy model 2 (section XII, ``SpringMasses``) at the paper's ``m = k = 1``."""
    import torch_effort as te

    return te.models.SpringMasses()


@pytest.fixture(scope="session")
def toy2_distribution():
    """The tests' toy-2 family (``problems.toy2_distribution``): every boundary value, t1, m and k
    within +-0.2 of the paper's."""
    import problems

    return problems.toy2_distribution()


@pytest.fixture(scope="session")
def toy2_transcription(toy2_model):
    """The paper's toy-2 transcription: ``N_a = 10``, ``N_p = 100``."""
    import torch_effort as te

    return te.Transcription(toy2_model, 10, 100)


@pytest.fixture(scope="session")
def toy2_small_transcription(toy2_model):
    """A quick toy-2 transcription: ``N_a = 4``, ``N_p = 40`` (datasets, progress, interrupts)."""
    import torch_effort as te

    return te.Transcription(toy2_model, 4)


@pytest.fixture(scope="session")
def toy2_paper_solution(toy2_transcription):
    """The paper's toy-2 problem (Fig. 3, ``problems.toy2_problem``) solved at ``N_a = 10``, ``N_p = 100``."""
    import problems

    import torch_effort as te

    return te.solve(toy2_transcription, problems.toy2_problem())


@pytest.fixture(scope="session")
def monkey_handstand_solutions():
    """The hand-stand (N_a = 12, N_p = 120, Eq. 69 power) solved from zero once per test session,
    with the paper's Simpson(24) rule and with the default converged Gauss-Legendre rule.

    The problem has many local minima, and which one a solver reaches from zero depends on its path.
    These two are solved with the augmented-Lagrangian method ``PrimalDualNewton``, which
    reaches the optima the verification figures (docs/verification.md) were measured on: 6.856069
    (Gauss-Legendre) and 1.5247 (Simpson-24). ``"default"`` is the default method
    (``AugmentedLagrangianSQP``: the same 6.856069 optimum, measured in 37 iterations);
    ``"filter_sqp"`` is ``FilterSQP``, whose path reaches a lower minimum (measured 5.195169 in
    168 iterations)."""
    import problems

    import torch_effort as te

    pinned = te.Solver(method=te.PrimalDualNewton())
    out = {}
    for name, quadrature in (("simpson24", te.Simpson(24)), ("gauss", None)):
        tr = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper", quadrature=quadrature)
        out[name] = te.solve(tr, problems.monkey_handstand(), throw=False, solver=pinned)
    tr = te.Transcription(te.models.LazyMonkey(), 12, 120, power="paper")
    out["default"] = te.solve(tr, problems.monkey_handstand(), throw=False)
    out["filter_sqp"] = te.solve(tr, problems.monkey_handstand(), throw=False, solver=te.Solver(method=te.FilterSQP()))
    return out
