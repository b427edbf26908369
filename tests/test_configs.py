"""The real configs under configs/ compose, are typed (a misspelt key is an error) and build the
library objects they describe (lightning-hydra-template's test_configs.py, for our groups)."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, InstantiationException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError, ValidationError
from problems import (
    MONKEY_T1,
    TOY2_END,
    TOY2_END_VELOCITY,
    TOY2_START,
    TOY2_START_VELOCITY,
    TOY2_T1,
    toy2_family,
)

import torch_effort as te
from torch_effort.cli import CONFIG_PATH
from torch_effort.config import build_run

SMALL = ["transcription.n_active_modes=2"]  # building a transcription is cheap at N_a = 2


def compose_config(overrides=(), config_dir=CONFIG_PATH):
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3", job_name="test_configs"):
        return compose(config_name="config", overrides=list(overrides))


def group_choices(group):
    return sorted(p.stem for p in (Path(CONFIG_PATH) / group).glob("*.yaml"))


def test_config_tree():
    assert group_choices("model") == ["cart_pole", "free_mass", "hanging_chain", "lazy_monkey", "spring_masses"]
    assert group_choices("problem") == ["explicit", "monkey_handstand", "toy2_paper", "toy2_random"]
    assert group_choices("solver") == ["default", "float32"]
    assert group_choices("transcription") == ["default", "paper"]
    assert group_choices("experiment") == [
        "handstand",
        "handstand_search",
        "handstand_sweep",
        "handstand_threshold",
        "toy2_batch",
    ]


def test_default_config_is_the_papers_toy2():
    cfg = compose_config()
    assert cfg.model.name == "spring_masses" and (cfg.model.m, cfg.model.k) == (1.0, 1.0)
    run = build_run(cfg)
    pb = run.problems
    assert isinstance(run.model, te.models.SpringMasses)
    assert pb.batch_size == 1
    for got, want in (
        (pb.start_position, TOY2_START),
        (pb.end_position, TOY2_END),
        (pb.start_velocity, TOY2_START_VELOCITY),
        (pb.end_velocity, TOY2_END_VELOCITY),
    ):
        assert got[0].tolist() == want  # exact: the yaml holds the same decimal strings
    assert pb.t0.tolist() == [0.0] and pb.t1.tolist() == [TOY2_T1]
    tr = run.transcription
    assert (tr.n_active_modes, tr.n_passive_modes) == (10, 100)
    assert tr.quadrature == te.GaussLegendre(2 * (100 + 2))
    assert tr.constraint_kind == "collocation" and isinstance(tr.power, te.FullPower)
    assert isinstance(tr.effort_rate, te.PowerSquared)
    assert tr.dtype == torch.float64 and run.device == torch.device("cpu")
    assert cfg.verify is False and cfg.throw is False


@pytest.mark.parametrize("solver", ["default", "float32"])
def test_solver_yaml_matches_library_defaults(solver):
    cfg = compose_config([f"solver={solver}", *SMALL])
    dtype = {"default": torch.float64, "float32": torch.float32}[solver]
    run = build_run(cfg)
    assert run.dtype == dtype and run.transcription.dtype == dtype and run.problems.dtype == dtype
    # the yaml spells out the library's defaults; they must not drift apart
    assert run.solver == te.Solver.for_dtype(dtype)


# every model with the problems written for it, plus `explicit` for each model
COMBINATIONS = {
    "toy2_paper": ["model=spring_masses", "problem=toy2_paper"],
    "toy2_random": ["model=spring_masses", "problem=toy2_random", "problem.batch_size=3"],
    "toy2_explicit": [
        "model=spring_masses",
        "problem=explicit",
        "problem.start={q:0.8,alpha:0.0}",
        "problem.end={q:0.3,alpha:2.2}",
        "problem.t1=[1.5,2.0,2.5]",
        "problem.parameters={k:[1.0,2.0,3.0]}",
    ],
    "monkey_handstand": ["model=lazy_monkey", "problem=monkey_handstand"],
    "monkey_durations": ["model=lazy_monkey", "problem=monkey_handstand", "problem.t1=[55,60,65]"],
    "monkey_explicit": [
        "model=lazy_monkey",
        "problem=explicit",
        "problem.start={q:0,alpha:0}",
        "problem.end={q:1.0,alpha:0.5}",
        "problem.t1=10",
    ],
    "free_mass_explicit": [
        "model=free_mass",
        "problem=explicit",
        "problem.start={alpha:0}",
        "problem.end={alpha:1}",
        "problem.t1=1",
    ],
    "chain_explicit": [
        "model=hanging_chain",
        "model.n_links=3",
        "model.parameters={g:9.81,mass2:0.5}",
        "problem=explicit",
        "problem.start={theta1:0,phi2:0,phi3:0}",
        "problem.end={theta1:0.5,phi2:0.2,phi3:-0.2}",
        "problem.t1=[2,3]",
    ],
}
BATCH = {"toy2_random": 3, "toy2_explicit": 3, "monkey_durations": 3, "chain_explicit": 2}
MODEL = {"toy2": te.models.SpringMasses, "monkey": te.models.LazyMonkey, "free": te.models.FreeMass}


@pytest.mark.parametrize("solver", ["default", "float32"])
@pytest.mark.parametrize("name", sorted(COMBINATIONS))
def test_combinations_build(name, solver):
    cfg = compose_config([*COMBINATIONS[name], f"solver={solver}", *SMALL])
    run = build_run(cfg)
    model_class = MODEL.get(name.split("_")[0], te.models.HangingChain)
    assert type(run.model) is model_class
    assert isinstance(run.problems, te.ProblemBatch) and isinstance(run.transcription, te.Transcription)
    assert isinstance(run.solver, te.Solver)
    assert run.problems.batch_size == BATCH.get(name, 1)
    assert run.problems.dtype == run.transcription.dtype == run.dtype
    assert run.problems.start_position.shape == (run.problems.batch_size, run.model.n_coordinates)
    assert bool(run.problems.finite.all())


@pytest.mark.parametrize("name", ["toy2_paper", "monkey_handstand"])
def test_paper_transcription(name):
    cfg = compose_config([*COMBINATIONS[name], "transcription=paper", "transcription.n_active_modes=3"])
    tr = build_run(cfg).transcription
    assert tr.quadrature == te.Simpson(6)  # 2 N_a intervals, the paper's code
    assert isinstance(tr.power, te.PaperPower)


def test_monkey_handstand_boundary_conditions():
    run = build_run(compose_config(COMBINATIONS["monkey_durations"] + SMALL))
    pb = run.problems
    assert pb.start_position.tolist() == [[0.0, 0.0]] * 3
    assert pb.end_position.tolist() == [[math.pi, 0.0]] * 3
    assert pb.start_velocity.abs().max() == 0 and pb.end_velocity.abs().max() == 0
    assert pb.t1.tolist() == [55.0, 60.0, 65.0]
    assert build_run(compose_config(COMBINATIONS["monkey_handstand"] + SMALL)).problems.t1.tolist() == [MONKEY_T1]


def test_toy2_random_draws_the_test_catalogue():
    cfg = compose_config(["problem=toy2_random", "problem.batch_size=5", "problem.seed=3", *SMALL])
    got, want = build_run(cfg).problems, toy2_family(5, seed=3)
    for field in ("start_position", "end_position", "start_velocity", "end_velocity", "t0", "t1"):
        torch.testing.assert_close(getattr(got, field), getattr(want, field), rtol=0, atol=0)
    for name in ("m", "k"):
        torch.testing.assert_close(got.parameters[name], want.parameters[name], rtol=0, atol=0)
    # the draws do not depend on the dtype
    cfg32 = compose_config(["problem=toy2_random", "problem.batch_size=5", "problem.seed=3", "solver=float32", *SMALL])
    torch.testing.assert_close(build_run(cfg32).problems.t1, want.t1.float())


def test_experiments():
    cfg = compose_config(["+experiment=handstand"])
    assert (cfg.model.name, cfg.problem.t1) == ("lazy_monkey", 60.0)
    run = build_run(cfg)
    tr = run.transcription
    assert (tr.n_active_modes, tr.n_passive_modes) == (12, 120)
    assert isinstance(tr.power, te.PaperPower) and isinstance(tr.quadrature, te.GaussLegendre)
    assert run.problems.end_position.tolist() == [[math.pi, 0.0]]

    cfg = compose_config(["+experiment=toy2_batch", *SMALL])
    run = build_run(cfg)
    assert cfg.model.name == "spring_masses" and run.problems.batch_size == 64
    # an experiment is a preset: its values stay overridable
    assert (
        build_run(compose_config(["+experiment=toy2_batch", "problem.batch_size=2", *SMALL])).problems.batch_size == 2
    )


def test_transcription_options():
    cfg = compose_config(
        [
            "transcription.n_active_modes=3",
            "transcription.n_passive_modes=7",
            "transcription.quadrature.kind=simpson",
            "transcription.quadrature.intervals=30",
            "transcription.constraints=fourier",
            "transcription.power=active",
            "transcription.effort_rate.kind=polynomial",
            "transcription.effort_rate.coefficients={2:1.0,3:0.5,4:0.25}",
            "transcription.joint_limits={alpha:[-1.0,3.0]}",
        ]
    )
    tr = build_run(cfg).transcription
    assert (tr.n_active_modes, tr.n_passive_modes) == (3, 7)
    assert tr.quadrature == te.Simpson(30)
    assert tr.constraint_kind == "fourier" and isinstance(tr.power, te.ActivePower)
    assert tr.effort_rate == te.PowerPolynomial({2: 1.0, 3: 0.5, 4: 0.25})
    assert tr.joint_limits == {1: (-1.0, 3.0)}
    tr = build_run(compose_config(["transcription.quadrature.nodes=17", *SMALL])).transcription
    assert tr.quadrature == te.GaussLegendre(17)


def test_transcription_basis_option():
    """transcription.basis picks the basis; its defaults follow (N_p, the rule); nodes without a kind
    take the basis's own Gauss-Legendre family."""
    tr = build_run(compose_config(["transcription.basis=chebyshev", "transcription.n_active_modes=3"])).transcription
    assert isinstance(tr.basis, te.Chebyshev)
    assert tr.n_passive_modes == 12 and tr.quadrature == te.MappedGaussLegendre(36)
    cfg = compose_config(["transcription.basis=chebyshev", "transcription.quadrature.nodes=40", *SMALL])
    assert build_run(cfg).transcription.quadrature == te.MappedGaussLegendre(40)
    cfg = compose_config(
        ["transcription.quadrature.kind=mapped_gauss_legendre", "transcription.quadrature.nodes=40", *SMALL]
    )
    tr = build_run(cfg).transcription
    assert isinstance(tr.basis, te.AppendixA) and tr.quadrature == te.MappedGaussLegendre(40)


@pytest.mark.parametrize(
    "overrides",
    [
        ["model.mm=2"],  # misspelt key
        ["problem.satrt={q:0,alpha:0}"],
        ["problem.start={q:0.8,alfa:0.0}"],  # the paper's problem names its coordinates
        ["problem=toy2_random", "problem.batchsize=3"],
        ["solver.constraint_tol=1e-9"],
        ["transcription.quadrature.node=12"],
        ["transcription.power=ful"],  # unknown choice
        ["transcription.quadrature.kind=simpsons"],
        ["transcription.constraints=colocation"],
        ["transcription.basis=chebychev"],
        ["solver.dtype=float16"],
        ["transcription.n_active_modes=ten"],  # wrong type
        ["model=spring_mass"],  # unknown group option
    ],
)
def test_misspelt_or_invalid_override_is_an_error(overrides):
    with pytest.raises(ConfigCompositionException):
        compose_config(overrides)


@pytest.mark.parametrize(
    "override, match",
    [
        ("+model.mm=2", "model: unknown keys \\['mm'\\]"),
        ("+verfy=true", "top level: unknown keys \\['verfy'\\]"),
        ("+transcription.quadrature.node=3", "transcription.quadrature: unknown keys \\['node'\\]"),
    ],
)
def test_keys_added_with_plus_are_rejected_when_built(override, match):
    # Hydra lets `+key=value` past a schema; build_run checks the keys against the schemas
    cfg = compose_config([override, *SMALL])
    with pytest.raises(ValueError, match=match):
        build_run(cfg)


def test_misspelt_key_in_a_yaml_file_is_an_error(tmp_path):
    config_dir = tmp_path / "configs"
    shutil.copytree(CONFIG_PATH, config_dir)
    (config_dir / "model" / "typo.yaml").write_text("defaults:\n  - spring_masses_schema\n  - _self_\n\nkk: 2.0\n")
    (config_dir / "solver" / "typo.yaml").write_text("defaults:\n  - default\n  - _self_\n\nmax_iteration: 5\n")
    assert compose_config(["model=spring_masses"], config_dir).model.k == 1.0
    for override in ("model=typo", "solver=typo"):
        with pytest.raises((ConfigCompositionException, ConfigKeyError, ValidationError), match="kk|max_iteration"):
            compose_config([override], config_dir)


def test_required_values_are_required():
    """``problem=explicit`` without its values: one error naming each missing key and how to give it
    (a ConfigError, which Hydra's command line prints without a traceback)."""
    from hydra.errors import CompactHydraException

    from torch_effort.config import ConfigError

    cfg = compose_config(["problem=explicit", *SMALL])
    assert OmegaConf.is_missing(cfg.problem, "start") and OmegaConf.is_missing(cfg.problem, "t1")
    with pytest.raises(ConfigError, match=r"problem.end, problem.start, problem.t1: required by the chosen") as e:
        build_run(cfg)
    assert isinstance(e.value, ValueError) and isinstance(e.value, CompactHydraException)
    assert "'problem.start={q:0.8,alpha:0}'" in str(e.value)


RANDOM4 = ["problem=toy2_random", "problem.batch_size=4"]


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["model=spring_masses", "problem=monkey_handstand"], "lazy_monkey"),  # problem written for another model
        (["model=lazy_monkey", "problem=toy2_paper"], "spring_masses"),
        (["problem=explicit", "problem.start={q:0.8,alfa:0.0}", "problem.end={q:0,alpha:0}", "problem.t1=1"], "alfa"),
        (["problem.t1=[1.0,2.0,3.0]", "problem.t0=[0.0,0.5]"], "t0"),  # lists of different lengths
        (["problem.t1=0.0"], "t1"),
        (["problem=toy2_random", "problem.batch_size=0"], "batch_size"),
        (["problem=toy2_random", "problem.t1=[1.0,2.0]"], "t1"),
        (["model=hanging_chain", "model.parameters={mass9:1.0}", "problem=explicit"], "mass9"),
        (["transcription.quadrature.intervals=4"], "intervals"),
        (["transcription.quadrature.kind=simpson", "transcription.quadrature.nodes=4"], "nodes"),
        (["transcription.quadrature.kind=simpson", "transcription.quadrature.intervals=5"], "Simpson"),
        (["transcription.effort_rate.kind=polynomial"], "coefficients"),
        (["transcription.effort_rate.coefficients={3:1.0}"], "coefficients"),
        (["transcription.n_passive_modes=1"], "n_passive_modes"),
        (["transcription.joint_limits={q:[0.0,1.0]}"], "passive"),
        (["solver.options={max_penalti:1e8}"], "max_penalti"),
        (["solver.inner=filter"], "filter-sqp"),  # the message lists the valid names
        (["solver.method=filter"], "solver.method: expected one of"),
        (["solver.method=filter-sqp", "solver.inner=newton"], "disagree"),
        ([*RANDOM4, "problem.position_scale=-1"], r"position_scale: expected a half"),
        ([*RANDOM4, "problem.duration_scale=3"], r"t1: expected values above every t0"),
        ([*RANDOM4, "problem.seed=-1"], r"problem.seed: expected an integer >= 0"),
        (["solver.max_iterations=-1"], r"Solver.max_iterations: expected an integer >= 0, got -1"),
        (["solver.constraint_tolerance=-1"], r"Solver.constraint_tolerance: expected a finite number > 0, got -1"),
        (["solver.stationarity_tolerance=0"], r"Solver.stationarity_tolerance: expected a finite number > 0"),
        (["solver.threads=0"], r"Solver.threads: expected None or an integer >= 1, got 0"),
        (["solver.options={stall_after:0}"], r"Solver.stall_after: expected an integer >= 1, got 0"),
    ],
)
def test_invalid_values_fail_when_built(overrides, match):
    cfg = compose_config([*overrides, *SMALL])
    with pytest.raises(InstantiationException, match=match):
        build_run(cfg)


def test_solver_options_pass_through():
    """``options`` reach the solver (``stall_after``) and its method (``max_penalty``)."""
    cfg = compose_config(
        ["solver.max_iterations=7", "solver.method=primal-dual", "solver.options={max_penalty:1e8,stall_after:5}"]
        + SMALL
    )
    solver = build_run(cfg).solver
    assert solver.max_iterations == 7 and solver.stall_after == 5 and solver.method.max_penalty == 1e8


def test_a_method_option_the_method_lacks_is_an_error():
    cfg = compose_config(["solver.method=filter-sqp", "solver.options={max_penalty:1e8}", *SMALL])
    with pytest.raises(InstantiationException, match=r"unknown options \['max_penalty'\].*FilterSQP"):
        build_run(cfg)


@pytest.mark.parametrize(
    "name, kind, step",
    [
        ("filter-sqp", te.FilterSQP, None),
        ("primal-dual", te.PrimalDualNewton, "regularized"),
        ("primal-dual-null-space", te.PrimalDualNewton, "null-space"),
        ("newton", te.Newton, None),
    ],
)
def test_solver_method_by_name(name, kind, step):
    for key in ("method", "inner"):  # inner: the old name
        solver = build_run(compose_config([f"solver.{key}={name}", *SMALL])).solver
        assert type(solver.method) is kind
        if step is not None:
            assert solver.method.step == step
    # null keeps the library default
    assert type(build_run(compose_config(SMALL)).solver.method) is type(te.Solver().method)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["problem.t1=abc"], "problem.t1: expected a number or a list of numbers, got 'abc'"),
        (["problem.t0=abc"], "problem.t0: expected a number or a list of numbers, got 'abc'"),
        (["problem.t1=[1.0,abc]"], "problem.t1: expected a number or a list of numbers, got [1.0, 'abc']"),
        (["problem.t1=null"], "problem.t1: expected a number or a list of numbers, got None"),
        (["problem.t1=true"], "problem.t1: expected a number or a list of numbers, got True"),
        (["problem.t1=[[1.0,2.0]]"], "problem.t1: expected a number or a list of numbers, got [[1.0, 2.0]]"),
        (["problem.start.q=abc"], "problem.start.q: expected a number or a list of numbers, got 'abc'"),
        (["problem.end.alpha=[1,x]"], "problem.end.alpha: expected a number or a list of numbers, got [1, 'x']"),
        (["problem.start_velocity={q:abc}"], "problem.start_velocity.q: expected a number or a list of numbers"),
        (["problem.end_velocity.q=abc"], "problem.end_velocity.q: expected a number or a list of numbers"),
        (["problem.parameters={k:abc}"], "problem.parameters.k: expected a number or a list of numbers, got 'abc'"),
        (["problem.start=abc"], "problem.start: expected {name: value}, got 'abc'"),
        (["problem.parameters=[1,2]"], "problem.parameters: expected {name: value}, got [1, 2]"),
        (["problem=toy2_random", "problem.t1=abc"], "problem.t1: expected a number or a list of numbers, got 'abc'"),
        (["problem=toy2_random", "problem.parameters.m=abc"], "problem.parameters.m: expected a number"),
        (
            ["problem=toy2_random", "problem.t1=[1.0,2.0]"],
            "problem.t1: expected a number (the centre of the random batch), got a list [1.0, 2.0]",
        ),
        (["problem=toy2_random", "problem.position_scale=nan"], "problem.position_scale: expected a finite number"),
    ],
)
def test_a_value_that_is_not_a_number_names_the_field(overrides, message):
    # issue 9 item 5: `problem.t1=abc` was TypeError("new(): invalid data type 'str'"), without the field
    cfg = compose_config([*overrides, *SMALL])
    with pytest.raises(InstantiationException, match=re.escape(message)):
        build_run(cfg)


def test_solver_time_limit_option():
    # the yaml's null is the library default; a value reaches Solver.time_limit and is checked
    assert compose_config(SMALL).solver.time_limit is None and te.Solver().time_limit is None
    assert build_run(compose_config(["solver.time_limit=2.5", *SMALL])).solver.time_limit == 2.5
    assert build_run(compose_config(["solver=float32", "solver.time_limit=3", *SMALL])).solver.time_limit == 3.0
    with pytest.raises(InstantiationException, match=r"Solver.time_limit: expected None or a number > 0 \(seconds\)"):
        build_run(compose_config(["solver.time_limit=0", *SMALL]))


# ---- the outputs group (issue 12) --------------------------------------------------------------------
@pytest.mark.slow
def test_output_group_choices_and_types():
    assert group_choices("outputs") == ["all", "default", "minimal"]
    cfg = compose_config()
    assert cfg.outputs.name == "default" and list(cfg.outputs.plot.formats) == ["png"]
    assert (cfg.outputs.animation.when.name, list(cfg.outputs.animation.formats), cfg.outputs.animation.fps) == (
        "auto",
        ["gif"],
        20.0,
    )
    full = compose_config(["outputs=all"]).outputs
    assert (list(full.plot.formats), list(full.animation.formats), list(full.motion.formats)) == (
        ["png", "svg"],
        ["gif", "mp4"],
        ["csv", "gltf", "bvh"],
    )
    minimal = compose_config(["outputs=minimal"]).outputs
    assert (minimal.coefficients, minimal.plot.enabled, minimal.animation.when.name) == (False, False, "never")
    # typed: a misspelt key, a wrong type or an unknown `when` is a composition error
    with pytest.raises(ConfigCompositionException):
        compose_config(["outputs.plot.fromats=[png]"])
    with pytest.raises(ConfigCompositionException):
        compose_config(["outputs.animation.fps=fast"])
    with pytest.raises(ConfigCompositionException):
        compose_config(["outputs.animation.when=sometimes"])
    with pytest.raises(ValueError, match=r"outputs.animation: unknown keys \['colour'\]"):
        build_run(compose_config([*SMALL, "+outputs.animation.colour=red"]))


def test_generate_keeps_its_output_folder_option():
    """``python -m torch_effort.generate output=<folder>`` shares configs/ with the outputs group."""
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_configs"):
        cfg = compose(config_name="generate", overrides=["+dataset=toy2", "output=elsewhere/toy2"])
    assert cfg.output == "elsewhere/toy2" and "outputs" not in cfg


# ---- the search group (torch_effort.search) -----------------------------------------------------
@pytest.mark.slow
def test_search_group_builds_its_strategies():
    assert group_choices("search") == [
        "basin_hopping",
        "continuation",
        "fallback",
        "hypotheses",
        "labels",
        "multi_start",
        "neighbour_continuation",
        "neighbour_exchange",
        "then",
        "zero",
    ]
    run = build_run(compose_config([*SMALL, "search=neighbour_continuation", "search.root.k=2"]))
    assert run.search == te.search.NeighbourContinuation(root=te.MultiStart(k=2))
    run = build_run(compose_config([*SMALL, "search=neighbour_continuation", "search.root=null"]))
    assert run.search == te.search.NeighbourContinuation(root=None)
    run = build_run(compose_config(SMALL))
    assert isinstance(run.search, te.SingleStart)  # the default: one solve from zero
    run = build_run(compose_config([*SMALL, "search=multi_start", "search.k=5", "search.scale=0.5"]))
    assert run.search == te.MultiStart(k=5, scale=0.5)
    nested = "+search.first={kind:multi_start,k:3}"
    run = build_run(
        compose_config([*SMALL, "search=continuation", "search.start=[1.5,1.8]", "search.step=0.5", nested])
    )
    assert run.search.start == (1.5, 1.8) and run.search.first == te.MultiStart(k=3) and run.search.max_step == math.inf
    run = build_run(compose_config([*SMALL, "search=basin_hopping", "search.effort_tolerance=1e-4"]))
    assert isinstance(run.search, te.BasinHopping) and run.search.tolerance.effort == 1e-4
    run = build_run(compose_config([*SMALL, "search=labels", "search.second.k=6"]))
    assert run.search == te.Then(te.search.NeighbourContinuation(root=te.MultiStart(k=4)), te.MultiStart(k=6), keep=1)
    run = build_run(compose_config([*SMALL, "search=then"]))
    assert isinstance(run.search.first, te.Continuation) and run.search.second == te.BasinHopping(rounds=2, k=8)
    run = build_run(compose_config([*SMALL, "search=fallback"]))
    assert isinstance(run.search, te.Fallback) and isinstance(run.search.first, te.SingleStart)
    assert run.search.second.first == te.MultiStart(k=8) and run.search.second.start == 20.0
    run = build_run(compose_config([*SMALL, "search=neighbour_exchange", "search.m=3"]))
    labels = te.Then(te.search.NeighbourContinuation(root=te.MultiStart(k=4)), te.MultiStart(k=4), keep=1)
    assert run.search == te.search.NeighbourExchange(first=labels, m=3, rounds=2)


def test_the_hypotheses_search_is_the_surrogates_strategy():
    """search=hypotheses (surrogate.hypotheses.hypothesis_search): basin hopping after the surrogate's
    hypothesis start, its record naming the ONNX file's sha256; hop_rounds=0 the start alone; a
    missing file and the options a dataset config sets for search=labels are refused, naming them."""
    from surrogate.hypotheses import HypothesisStart

    onnx = Path(__file__).resolve().parents[1] / "surrogate" / "artifacts" / "toy2_wide.onnx"
    sidecar = json.loads(onnx.with_name(onnx.name + ".json").read_text())
    run = build_run(compose_config([*SMALL, "search=hypotheses", f"search.surrogate={onnx}", "search.hop_k=2"]))
    assert isinstance(run.search, te.BasinHopping) and (run.search.rounds, run.search.k) == (1, 2)
    assert isinstance(run.search.first, HypothesisStart)
    assert run.search.describe()["first"]["surrogate"]["sha256"] == sidecar["sha256"]
    run = build_run(compose_config([*SMALL, "search=hypotheses", f"search.surrogate={onnx}", "search.hop_rounds=0"]))
    assert isinstance(run.search, HypothesisStart) and run.search.flip == ()
    with pytest.raises((ValueError, InstantiationException), match="search.surrogate"):
        build_run(compose_config([*SMALL, "search=hypotheses"]))
    with pytest.raises((FileNotFoundError, InstantiationException), match="no such ONNX surrogate file"):
        build_run(compose_config([*SMALL, "search=hypotheses", "search.surrogate=missing.onnx"]))
    with pytest.raises((ValueError, InstantiationException), match=r"remove them \(~search.first\)"):
        build_run(compose_config([*SMALL, "search=hypotheses", f"search.surrogate={onnx}", "+search.first=null"]))


def test_a_then_search_without_its_second_stage_is_refused():
    with pytest.raises((ValueError, InstantiationException), match="search.second: kind 'then' needs a nested"):
        build_run(compose_config([*SMALL, "search=then", "search.second=null"]))


FAMILIES = {
    # name: (model class, coordinates, N_a, N_p, joint limits)
    "monkey_posture": ("LazyMonkey", ["q", "alpha"], 12, 120, {"alpha": [-2.5, 2.5]}),
    "toy2_wide": ("SpringMasses", ["q", "alpha"], 10, 100, {}),
    "gymnast": ("HangingChain", ["theta1", "phi2", "phi3"], 10, 100, {}),
}


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_family_datasets_compose_with_the_label_search(name):
    """The issue-22 families: their ranges as documented, the label search, draws inside the joint limits."""
    from torch_effort.config import build_generation

    model_class, coordinates, n_active, n_passive, limits = FAMILIES[name]
    with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3", job_name="test_configs"):
        cfg = compose(config_name="generate", overrides=[f"+dataset={name}"])
    built = build_generation(cfg)
    tr = built.transcription
    assert type(tr.model).__name__ == model_class and list(tr.model.coordinates) == coordinates
    record = tr.record()
    assert (record["N_a"], record["N_p"], record["joint_limits"]) == (n_active, n_passive, limits)
    assert "basis" not in record  # generated on the default Appendix A basis
    assert isinstance(built.search, te.Then) and isinstance(built.search.first, te.search.NeighbourContinuation)
    assert isinstance(built.search.second, te.MultiStart) and built.search.second.zero
    # labels obey Newton between the nodes too where the family has such points (the many-minima ones)
    assert built.solver.max_dense_residual == {"monkey_posture": 1.0, "gymnast": 1.0, "toy2_wide": None}[name]
    problems = built.distribution.sample(512, seed=3)
    for q, (lo, hi) in limits.items():  # boundary values strictly inside the joint's range
        for group in ("start", "end"):
            values = problems.column(f"{group}.{q}")
            assert float(values.min()) > lo and float(values.max()) < hi
    duration = problems.column("duration")
    low, high = {"monkey_posture": (20, 60), "toy2_wide": (1, 4), "gymnast": (20, 40)}[name]
    assert low <= float(duration.min()) < low + 1 and high - 1 < float(duration.max()) <= high
    if name == "monkey_posture":
        assert float(problems.column("end.q").abs().max()) > 3.0  # end q over [-pi, pi]
        assert float(problems.column("start_velocity.alpha").abs().max()) > 0.15
        assert float(problems.column("end_velocity.q").abs().max()) == 0.0


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["search=multi_start", "search.k=-1"], "k: expected an integer >= 0"),
        (["search=continuation", "search.step=0.0"], "step: expected a step > 0"),
        (["search=continuation", "+search.first={kind:multistart}"], "search.kind: expected one of"),
        (["search=continuation", "+search.first={kind:multi_start,kk:2}"], "search: unknown options \\['kk'\\]"),
    ],
)
def test_a_bad_search_option_names_the_field(overrides, match):
    with pytest.raises((ValueError, InstantiationException), match=match):
        build_run(compose_config([*SMALL, *overrides]))


def test_search_experiments_compose():
    sweep = build_run(compose_config(["+experiment=handstand_sweep", *SMALL]))
    assert isinstance(sweep.search, te.Continuation) and sweep.search.start == 12.0
    assert float(sweep.problems.t1.min()) < 2 * math.sqrt(math.pi) < float(sweep.problems.t1[1])
    best = build_run(compose_config(["+experiment=handstand_search", *SMALL]))
    assert isinstance(best.search, te.BasinHopping) and len(best.search.first.start) == 15
    assert best.search.first.step[1] == pytest.approx((60.0 - 8.0) / 4)


def test_a_search_run_writes_its_report_and_csv(tmp_path):
    import csv
    import json

    from torch_effort.cli import SEARCH_CSV_COLUMNS, run

    cfg = compose_config([*SMALL, "search=multi_start", "search.k=3", "problem=toy2_random", "problem.batch_size=2"])
    results = run(cfg, tmp_path)
    report = results["search"]
    assert report["strategy"]["kind"] == "multi_start" and report["starts"] == 2 * 4 and report["solves"] == 1
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["search"] == report
    with open(tmp_path / "search.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[: len(SEARCH_CSV_COLUMNS)] == list(SEARCH_CSV_COLUMNS) and len(rows) == 2
    for row, problem, record in zip(rows, report["problems"], saved["problems"]):
        assert row["status"] == problem["status"] == record["status"]
        assert float(row["effort"]) == record["effort"] and int(row["distinct_minima"]) == problem["distinct_minima"]
        assert float(row["t1"]) == record["t1"] and row["path_reached"] == ""


def test_continuation_verification_option():
    from torch_effort.config import build_search

    assert build_search(kind="continuation").verification is None
    assert build_search(kind="continuation", verification={}).verification == te.Tolerances()
    got = build_search(kind="continuation", verification={"dense_residual": 1e-6}).verification
    assert got == te.Tolerances(dense_residual=1e-6)
    cfg = compose_config(["+experiment=handstand_threshold"])
    assert build_run(cfg).search.verification == te.Tolerances()
