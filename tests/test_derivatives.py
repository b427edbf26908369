"""The structured derivatives (node derivatives x basis matrices) equal plain autograd of the
effort and constraints, in float64, for every constraint kind and a joint-limited coordinate."""

import problems as P
import pytest
import torch

import torch_effort as te


def _cases():
    chain = te.models.HangingChain(3)
    chain_pb = te.ProblemBatch(
        chain, [[0.1, 0.2, 0.3], [0.0, -0.1, 0.4]], [[1.0, 0.1, -0.2], [0.5, 0.5, 0.5]], t1=torch.tensor([5.0, 4.0])
    )
    monkey = te.models.LazyMonkey()
    handstand = P.monkey_handstand(torch.tensor([30.0, 40.0]))
    polynomial = te.PowerPolynomial({2: 1.0, 3: 0.5, 4: 0.2})
    return [
        ("monkey-paper", te.Transcription(monkey, 4, 40, power="paper"), handstand),
        ("monkey-fourier", te.Transcription(monkey, 3, 30, constraints="fourier"), handstand),
        ("chain3-limits", te.Transcription(chain, 3, 12, joint_limits={"phi2": (-1.0, 1.5)}), chain_pb),
        ("toy2-polynomial", te.Transcription(te.models.SpringMasses(), 3, 9, effort_rate=polynomial), P.toy2_family(2)),
        # the mapped Chebyshev basis: end collocation nodes hold acceleration amplitudes (constraint_offset)
        ("monkey-chebyshev", te.Transcription(monkey, 4, 8, power="paper", basis="chebyshev"), handstand),
        (
            "chain3-chebyshev-limits",
            te.Transcription(chain, 3, 6, joint_limits={"phi2": (-1.0, 1.5)}, basis="chebyshev"),
            chain_pb,
        ),
        (
            "toy2-chebyshev-fourier",
            te.Transcription(te.models.SpringMasses(), 3, 6, constraints="fourier", basis="chebyshev"),
            P.toy2_family(2),
        ),
    ]


@pytest.mark.parametrize("name, tr, pb", _cases(), ids=[c[0] for c in _cases()])
def test_structured_derivatives_match_autograd(name, tr, pb):
    data = tr.prepare(pb)
    g = torch.Generator().manual_seed(0)
    B = pb.batch_size
    x = 0.05 * torch.randn(B, tr.n_variables, generator=g, dtype=torch.float64)
    nu = torch.randn(B, tr.n_constraints, generator=g, dtype=torch.float64)
    d = tr.derivatives(data, x)
    H = tr.lagrangian_hessian(data, d, nu)

    xx = x.clone().requires_grad_(True)
    F, C = tr.objective_and_constraints(data, xx)
    torch.testing.assert_close(d.effort, F.detach(), rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(d.constraints, C.detach(), rtol=1e-13, atol=1e-13)
    L = F.sum() + (nu * C).sum()
    (gL,) = torch.autograd.grad(L, xx, create_graph=True)
    (gF,) = torch.autograd.grad(F.sum(), xx, retain_graph=True)
    torch.testing.assert_close(d.effort_gradient, gF, rtol=1e-10, atol=1e-10 * float(gF.abs().max()))
    J = torch.stack([torch.autograd.grad(C[:, i].sum(), xx, retain_graph=True)[0] for i in range(C.shape[1])], dim=1)
    torch.testing.assert_close(d.jacobian, J, rtol=1e-10, atol=1e-11 * float(J.abs().max()))
    H_auto = torch.stack(
        [torch.autograd.grad(gL[:, i].sum(), xx, retain_graph=True)[0] for i in range(tr.n_variables)], dim=1
    )
    torch.testing.assert_close(H, H_auto, rtol=1e-9, atol=1e-10 * float(H_auto.abs().max()))


@pytest.mark.parametrize("name, tr, pb", _cases(), ids=[c[0] for c in _cases()])
def test_packed_hessian_assembly_equals_per_node_products(name, tr, pb, monkeypatch):
    """A coordinate's own Hessian block from the cached table of basis products (one GEMM) equals the
    per-node product path it replaced (taken when the table would be too large), and is symmetric."""
    import torch_effort.transcription as transcription

    data = tr.prepare(pb)
    g = torch.Generator().manual_seed(1)
    B = pb.batch_size
    x = 0.05 * torch.randn(B, tr.n_variables, generator=g, dtype=torch.float64)
    nu = torch.randn(B, tr.n_constraints, generator=g, dtype=torch.float64)
    d = tr.derivatives(data, x)
    packed = tr.lagrangian_hessian(data, d, nu)
    assert tr._product_cache  # the table path ran
    monkeypatch.setattr(transcription, "_PRODUCTS_LIMIT", 0)
    per_node = tr.lagrangian_hessian(data, d, nu)
    scale = float(per_node.abs().max())
    torch.testing.assert_close(packed, per_node, rtol=0, atol=1e-13 * scale)
    assert torch.equal(packed, packed.mT)


def test_chunked_derivative_pass_equals_one_pass(monkeypatch):
    """Node derivatives written chunk by chunk, with their coefficient-unit factors multiplied in as
    each chunk is written, equal one unchunked pass (the same operations per node)."""
    import torch_effort.transcription as transcription

    tr = te.Transcription(te.models.LazyMonkey(), 3, 12)
    pb = P.monkey_handstand(torch.tensor([30.0, 40.0, 50.0]))
    data = tr.prepare(pb)
    x = 0.05 * torch.randn(3, tr.n_variables, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    whole = tr.derivatives(data, x)
    monkeypatch.setattr(transcription, "_NODE_CHUNK", tr.effort_nodes.shape[0] + 1)  # one element a chunk
    chunked = tr.derivatives(data, x)
    for name, value in whole.__dict__.items():
        torch.testing.assert_close(getattr(chunked, name), value, rtol=1e-14, atol=0, msg=name)
