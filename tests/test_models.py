"""Models: autograd generalized forces against the paper's hand-derived expressions."""

import math

import pytest
import torch
from torch.func import vmap

import torch_effort as te


def _random_states(n, D, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(n, D, generator=g, dtype=torch.float64) for _ in range(3)]


def _forces(model, Q, Qd, Qdd, params=None):
    p = {k: torch.tensor(v, dtype=torch.float64) for k, v in model.parameters.items()}
    if params:
        p.update(params)
    return vmap(lambda a, b, c: model.generalized_force(a, b, c, p))(Q, Qd, Qdd)


def test_toy2_force_is_eq52():
    model = te.models.SpringMasses(m=1.3, k=0.7)
    Q, Qd, Qdd = _random_states(50, 2)
    A = _forces(model, Q, Qd, Qdd)
    q, a = Q[:, 0], Q[:, 1]
    m, k = 1.3, 0.7
    expected = torch.stack([k * (q - a) + m * Qdd[:, 0], k * (a - q) + m * Qdd[:, 1]], dim=1)
    torch.testing.assert_close(A, expected, rtol=0, atol=1e-13)


def test_monkey_force_is_eq68_with_corrected_second_component():
    model = te.models.LazyMonkey()
    Q, Qd, Qdd = _random_states(50, 2, seed=1)
    A = _forces(model, Q, Qd, Qdd)
    q, a = Q[:, 0], Q[:, 1]
    qd, ad = Qd[:, 0], Qd[:, 1]
    qdd, add = Qdd[:, 0], Qdd[:, 1]
    A1 = torch.sin(q + a) + 3 * torch.sin(q) - 3 * ad * (2 * qd + ad) * torch.sin(a) + 10 * qdd + 2 * add
    A1 = A1 + 3 * (2 * qdd + add) * torch.cos(a)
    # derived from Eqs. 66-67: d/dt(dT/d alpha_dot) contributes 2 alpha_ddot (the printed Eq. 68 has alpha_ddot)
    A2 = torch.sin(q + a) + 3 * qd**2 * torch.sin(a) + 2 * qdd + 2 * add + 3 * qdd * torch.cos(a)
    torch.testing.assert_close(A[:, 0], A1, rtol=0, atol=1e-12)
    torch.testing.assert_close(A[:, 1], A2, rtol=0, atol=1e-12)
    printed_A2 = torch.sin(q + a) + 3 * qd**2 * torch.sin(a) + 2 * qdd + add + 3 * qdd * torch.cos(a)
    assert (A[:, 1] - printed_A2).abs().max() > 1e-2  # the printed form is really different


def test_monkey_is_the_two_link_chain():
    monkey = te.models.LazyMonkey()
    chain = te.models.HangingChain(2, length1=1.0, length2=1.0, mass1=6.0, mass2=6.0, g=1 / 3)
    Q, Qd, Qdd = _random_states(40, 2, seed=2)
    pc = {k: torch.tensor(v, dtype=torch.float64) for k, v in chain.parameters.items()}
    T1 = vmap(lambda a, b: monkey.kinetic_energy(a, b, {}))(Q, Qd)
    T2 = vmap(lambda a, b: chain.kinetic_energy(a, b, pc))(Q, Qd)
    U1 = vmap(lambda a: monkey.potential_energy(a, {}))(Q)
    U2 = vmap(lambda a: chain.potential_energy(a, pc))(Q)
    torch.testing.assert_close(T1, T2, rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(U1, U2, rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(_forces(monkey, Q, Qd, Qdd), _forces(chain, Q, Qd, Qdd), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "model",
    [te.models.SpringMasses(m=2.0, k=3.0), te.models.LazyMonkey(), te.models.HangingChain(4, g=9.81, length3=0.5)],
)
def test_power_is_energy_rate_for_conservative_models(model):
    """Appendix C: P = Qdot . A equals dE/dt identically (off-shell too)."""
    D = model.n_coordinates
    Q, Qd, Qdd = _random_states(30, D, seed=3)
    p = {k: torch.tensor(v, dtype=torch.float64) for k, v in model.parameters.items()}
    A = _forces(model, Q, Qd, Qdd)
    P = (Qd * A).sum(dim=1)

    def energy_rate(q, qd, qdd):
        _, dE = torch.func.jvp(lambda a, b: model.energy(a, b, p), (q, qd), (qd, qdd))
        return dE

    torch.testing.assert_close(P, vmap(energy_rate)(Q, Qd, Qdd), rtol=1e-11, atol=1e-10)


def test_friction_enters_as_minus_g():
    """Section XIV: A = A_other - g; the power then differs from dE/dt by -Qdot . g."""
    c = 0.3
    damped = te.FunctionModel(
        ["q"],
        ["alpha"],
        kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
        potential_energy=lambda Q, p: 0.5 * (Q[0] - Q[1]) ** 2,
        nonconservative_force=lambda Q, Qd, p: torch.stack([-c * Qd[0], torch.zeros_like(Qd[0])]),
    )
    plain = te.models.SpringMasses()
    Q, Qd, Qdd = _random_states(20, 2, seed=4)
    diff = _forces(damped, Q, Qd, Qdd) - _forces(plain, Q, Qd, Qdd)
    torch.testing.assert_close(diff[:, 0], c * Qd[:, 0], rtol=0, atol=1e-14)
    torch.testing.assert_close(diff[:, 1], torch.zeros(20, dtype=torch.float64), rtol=0, atol=1e-14)


def test_lagrangian_only_model_matches_energies():
    via_L = te.FunctionModel(
        ["q"], ["alpha"], lagrangian=lambda Q, Qd, p: 0.5 * (Qd**2).sum() - 0.5 * (Q[0] - Q[1]) ** 2
    )
    Q, Qd, Qdd = _random_states(10, 2, seed=5)
    torch.testing.assert_close(_forces(via_L, Q, Qd, Qdd), _forces(te.models.SpringMasses(), Q, Qd, Qdd))


def test_model_errors_name_the_field():
    with pytest.raises(ValueError, match="unknown parameter 'mass'"):
        te.models.SpringMasses(mass=2.0)
    with pytest.raises(ValueError, match="kinetic_energy"):
        te.FunctionModel(["q"], ["a"])
    with pytest.raises(ValueError, match="unknown coordinate 'beta'"):
        te.models.LazyMonkey().index("beta")
    with pytest.raises(ValueError, match="unknown model 'gorilla'"):
        te.models.make_model("gorilla")
    with pytest.raises(ValueError, match="n_links"):
        te.models.HangingChain(1)
    with pytest.raises(ValueError, match="must be finite"):
        te.models.SpringMasses(k=math.nan)


# ---- the batched form of A against the per-configuration one -------------------------------------
def _damped_model(c=0.3):
    """Toy 2 with a velocity-dependent friction on both coordinates and a parameter per element."""
    return te.FunctionModel(
        ["q"],
        ["alpha"],
        kinetic_energy=lambda Q, Qd, p: 0.5 * p["m"] * (Qd**2).sum() + 0.1 * Q[0] ** 2 * Qd[1] ** 2,
        potential_energy=lambda Q, p: 0.5 * (Q[0] - Q[1]) ** 2,
        nonconservative_force=lambda Q, Qd, p: torch.stack([-c * Qd[0] * (1 + Q[1] ** 2), -0.1 * p["m"] * Qd[1]]),
        parameters={"m": 1.0},
    )


def _per_element_parameters(model, E, seed):
    g = torch.Generator().manual_seed(seed)
    return {k: v * (1 + 0.3 * torch.rand(E, generator=g, dtype=torch.float64)) for k, v in model.parameters.items()}


_BATCHED_MODELS = {
    "toy2": te.models.SpringMasses(m=1.3, k=0.7),
    "monkey": te.models.LazyMonkey(),
    "chain3": te.models.HangingChain(3),
    "friction": _damped_model(),
}


@pytest.mark.parametrize("name", list(_BATCHED_MODELS))
def test_batched_force_equals_the_per_configuration_force(name):
    """model.batched_generalized_force (plain autograd over rows) against vmap of generalized_force
    (torch.func), with per-element parameters; and batched_passive_force's A_p and M_pp = dA_p/dq_ddot."""
    model = _BATCHED_MODELS[name]
    E, D, Dp = 7, model.n_coordinates, model.n_passive
    Q, Qd, Qdd = _random_states(E, D, seed=11)
    p = _per_element_parameters(model, E, seed=12)
    per_config = vmap(model.generalized_force, in_dims=(0, 0, 0, 0))(Q, Qd, Qdd, p)
    batched = model.batched_generalized_force(Q, Qd, Qdd, p)
    torch.testing.assert_close(batched, per_config, rtol=1e-12, atol=1e-12)
    assert not batched.requires_grad
    force, mass = model.batched_passive_force(Q, Qd, Qdd, p)
    torch.testing.assert_close(force, per_config[:, :Dp], rtol=1e-12, atol=1e-12)
    mass_reference = vmap(torch.func.jacrev(model.generalized_force, argnums=2), in_dims=(0, 0, 0, 0))(Q, Qd, Qdd, p)
    torch.testing.assert_close(mass, mass_reference[:, :Dp, :Dp], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["monkey", "friction"])
def test_batched_force_is_differentiable_with_create_graph(name):
    """With create_graph the rows' derivatives (through the friction too) equal torch.func's Jacobians."""
    model = _BATCHED_MODELS[name]
    E, D = 4, model.n_coordinates
    Q, Qd, Qdd = (t.requires_grad_(True) for t in _random_states(E, D, seed=13))
    p = _per_element_parameters(model, E, seed=14)
    A = model.batched_generalized_force(Q, Qd, Qdd, p, create_graph=True)
    jacobians = vmap(torch.func.jacrev(model.generalized_force, argnums=(0, 1, 2)), in_dims=(0, 0, 0, 0))(
        Q.detach(), Qd.detach(), Qdd.detach(), p
    )
    for i in range(D):
        rows = torch.autograd.grad(A[:, i].sum(), (Q, Qd, Qdd), retain_graph=True)
        for row, jacobian in zip(rows, jacobians):
            torch.testing.assert_close(row, jacobian[:, i], rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("limits", [None, {"alpha": (-2.0, 2.5)}], ids=["plain", "joint-limits"])
def test_batched_force_equals_the_transcription_node_force(limits):
    """Through the transcription's coordinate map (solver coordinates -> model coordinates, joint limits
    included) the batched force equals node_physics' force, which the solver uses."""
    model = te.models.LazyMonkey()
    tr = te.Transcription(model, 2, 4, joint_limits=limits)
    g = torch.Generator().manual_seed(15)
    y = 0.5 * torch.randn(6, 3, model.n_coordinates, generator=g, dtype=torch.float64)
    Q, Qd, Qdd = tr.to_physical(y[:, 0], y[:, 1], y[:, 2])
    node_force = vmap(lambda yy: tr.node_physics(yy, {})[3])(y)
    torch.testing.assert_close(model.batched_generalized_force(Q, Qd, Qdd, {}), node_force, rtol=1e-12, atol=1e-12)


def test_points_of_chain_and_monkey_are_the_link_ends():
    """Geometry: the bar at the origin, each link's far end at the summed link vectors (y up)."""
    chain = te.models.HangingChain(3, length1=1.0, length2=0.5, length3=2.0)
    Q = torch.tensor([[0.0, 0.0, 0.0], [math.pi / 2, -math.pi / 2, math.pi]], dtype=torch.float64)
    pts = chain.points(Q)
    assert pts.shape == (2, 4, 2) and chain.point_names == ("bar", "joint2", "joint3", "end")
    assert chain.point_parents == (-1, 0, 1, 2)
    torch.testing.assert_close(
        pts[0], torch.tensor([[0.0, 0.0], [0.0, -1.0], [0.0, -1.5], [0.0, -3.5]], dtype=torch.float64)
    )
    torch.testing.assert_close(
        pts[1], torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, -0.5], [1.0, 1.5]], dtype=torch.float64)
    )
    # per-problem parameters broadcast against the leading dimensions
    longer = chain.points(Q, {"length1": torch.tensor([2.0, 3.0], dtype=torch.float64)})
    torch.testing.assert_close(longer[:, 1], torch.tensor([[0.0, -2.0], [3.0, 0.0]], dtype=torch.float64))
    monkey = te.models.LazyMonkey()
    handstand = monkey.points(torch.tensor([math.pi, 0.0], dtype=torch.float64))
    torch.testing.assert_close(handstand, torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]], dtype=torch.float64))


def test_models_without_geometry_say_so():
    model = te.models.SpringMasses()
    assert not model.has_geometry
    with pytest.raises(ValueError, match="SpringMasses has no geometry"):
        model.points(torch.zeros(2, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"Q must have shape \(\.\.\., 2\)"):
        te.models.LazyMonkey().points(torch.zeros(3, dtype=torch.float64))


def test_function_model_takes_its_own_points():
    def points(Q, p):
        x = Q[..., :1] + Q[..., 1:]
        return torch.stack((torch.cat((Q[..., :1], x), -1), torch.zeros_like(torch.cat((x, x), -1))), -1)

    model = te.FunctionModel(
        ["q"], ["a"], kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(), points=points, point_names=["base", "tip"]
    )
    assert model.has_geometry and model.point_parents == (-1, 0)
    torch.testing.assert_close(model.points(torch.tensor([1.0, 2.0])), torch.tensor([[1.0, 0.0], [3.0, 0.0]]))
    with pytest.raises(ValueError, match="points and point_names together"):
        te.FunctionModel(["q"], ["a"], kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(), points=points)
    with pytest.raises(ValueError, match="point_parents"):
        te.FunctionModel(
            ["q"],
            ["a"],
            kinetic_energy=lambda Q, Qd, p: 0.5 * (Qd**2).sum(),
            points=points,
            point_names=["base", "tip"],
            point_parents=[-1, 1],
        )


def test_cart_pole_is_lagranges_equations_of_a_pendulum_on_a_cart():
    """te.models.CartPole against the equations of motion written out by hand:
    A_theta = m l^2 th'' + m l cos(th) x'' + m g l sin(th) - c th' (g = c th' acts on the hinge),
    A_x = (M + m) x'' + m l (cos(th) th'' - sin(th) th'^2); its points are the cart and the bob."""
    M, m, L, g, c = 1.3, 0.4, 0.8, 9.81, 0.25
    model = te.models.CartPole(M=M, m=m, l=L, g=g, c=c)
    Q, Qd, Qdd = _random_states(12, 2, seed=5)
    th, thd, thdd, xdd = Q[:, 0], Qd[:, 0], Qdd[:, 0], Qdd[:, 1]
    expected = torch.stack(
        [
            m * L**2 * thdd + m * L * torch.cos(th) * xdd + m * g * L * torch.sin(th) - c * thd,
            (M + m) * xdd + m * L * (torch.cos(th) * thdd - torch.sin(th) * thd**2),
        ],
        dim=1,
    )
    torch.testing.assert_close(_forces(model, Q, Qd, Qdd), expected, rtol=1e-12, atol=1e-12)
    points = model.points(torch.tensor([[0.5, 2.0]], dtype=torch.float64))
    torch.testing.assert_close(
        points, torch.tensor([[[2.0, 0.0], [2.0 + L * math.sin(0.5), -L * math.cos(0.5)]]], dtype=torch.float64)
    )
    assert te.models.make_model("cart_pole", c=-1.0).parameters["c"] == -1.0
