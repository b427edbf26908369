"""The transcription describes itself: its coefficient layout, its record, rebuilt from the record."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

import torch_effort as te
from torch_effort.basis import AppendixA
from torch_effort.transcription import Layout, compare_records

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "surrogate" / "artifacts"


class RenamedBasis(AppendixA):
    """Appendix A under another name: a basis the files of this repository were not made with."""

    name = "renamed_for_test"


def test_layout_blocks_slices_and_mode_numbers():
    tr = te.Transcription(te.models.SpringMasses(), 4)  # q passive (N_p = 40), alpha active (N_a = 4)
    layout = tr.layout
    assert [(b.name, b.kind, b.modes, b.start, b.stop) for b in layout.blocks] == [
        ("q", "passive", 40, 0, 40),
        ("alpha", "active", 4, 40, 44),
    ]
    assert (layout.n_variables, layout.n_constraints) == (tr.n_variables, tr.n_constraints) == (44, 42)
    assert layout.block("alpha").slice == slice(40, 44) and list(layout.block("alpha").mode_numbers) == [1, 2, 3, 4]
    numbers = layout.mode_numbers()
    assert numbers.dtype == torch.float64 and numbers[:3].tolist() == [1.0, 2.0, 3.0]
    assert numbers[39:].tolist() == [40.0, 1.0, 2.0, 3.0, 4.0]
    with pytest.raises(ValueError, match=r"coordinate: expected one of \['q', 'alpha'\], got 'beta'"):
        layout.block("beta")
    # the layout splits x as the transcription does
    x = torch.arange(44, dtype=torch.float64)[None]
    q, alpha = tr.split(x)
    assert torch.equal(q[0, 0], x[0, layout.block("q").slice]) and torch.equal(alpha[0, 0], x[0, 40:44])


def test_layout_of_a_chain_and_of_a_model_without_passive_coordinates():
    chain = te.Transcription(te.models.HangingChain(3), 3, 5)
    assert [(b.name, b.start, b.stop) for b in chain.layout.blocks] == [
        ("theta1", 0, 5),
        ("phi2", 5, 8),
        ("phi3", 8, 11),
    ]
    assert chain.layout.groups == [(0, 1, 5, slice(0, 5)), (1, 3, 3, slice(5, 11))]
    free = Layout((), ("x",), 0, 6)
    assert free.n_variables == 6 and free.n_constraints == 0 and free.groups == [(0, 1, 6, slice(0, 6))]


@pytest.mark.parametrize(
    "file, model_of",
    [
        ("toy2.json", None),
        ("monkey_handstand.json", None),
        ("toy2_wide.json", None),
        ("monkey_posture.json", None),
        ("gymnast.json", None),
        ("monkey_handstand_heldout/_manifest.json", "config"),
    ],
)
def test_the_records_of_checked_in_files_are_those_the_transcription_writes(file, model_of):
    record = json.loads((ARTIFACTS / file).read_text())
    block = record[model_of] if model_of else record
    model = te.models.from_record(block["model"])
    tr = te.Transcription.from_record(model, block["transcription"])
    assert tr.record() == block["transcription"]  # equal, key order included
    assert list(tr.record()) == list(block["transcription"])
    assert compare_records(block["transcription"], tr.describe()) == []
    if model_of:  # a manifest also carries the model and the layout
        assert model.describe() == block["model"] and tr.layout.describe() == block["layout"]


@pytest.mark.parametrize(
    "model, options",
    [
        (te.models.SpringMasses(m=1.5), {"quadrature": te.Simpson(12), "constraints": "fourier"}),
        (te.models.LazyMonkey(), {"power": "paper", "joint_limits": {"alpha": (-2.0, 2.0)}}),
        (te.models.SpringMasses(), {"power": "active", "effort_rate": te.PowerPolynomial({2: 1.0, 4: 0.5})}),
        (te.models.HangingChain(3), {"power": te.WeightedPower({"phi2": 2.0}), "dtype": torch.float32}),
        (te.models.SpringMasses(), {"effort_rate": te.BreakingStrength([1.0, 2.0], 2.0)}),
    ],
)
def test_from_record_rebuilds_the_transcription(model, options):
    tr = te.Transcription(model, 3, 7, **options)
    record = json.loads(json.dumps(tr.describe()))  # through JSON, as a file holds it
    again = te.Transcription.from_record(te.models.from_record(record["model"]), record)
    assert again.describe() == tr.describe() and again.record() == tr.record()
    problems = te.ProblemBatch(model, [0.1] * model.n_coordinates, [0.3] * model.n_coordinates, t1=2.0)
    x = 0.01 * torch.arange(tr.n_variables, dtype=tr.dtype)[None]
    assert torch.equal(again.effort(again.prepare(problems), x), tr.effort(tr.prepare(problems), x))


def test_from_record_refuses_what_it_cannot_rebuild():
    model = te.models.SpringMasses()
    record = te.Transcription(model, 3, power=te.CallablePower(lambda Q, Qd, Qdd, A, p: (Qd * A).sum())).record()
    with pytest.raises(ValueError, match="power.kind: expected one of .* got 'CallablePower'"):
        te.Transcription.from_record(model, record)
    record = te.Transcription(model, 3).describe()
    with pytest.raises(ValueError, match="model.class: the record has 'SpringMasses', the model has 'LazyMonkey'"):
        te.Transcription.from_record(te.models.LazyMonkey(), record)
    with pytest.raises(ValueError, match="record: the rebuilt transcription differs: n_variables: the record has 99"):
        te.Transcription.from_record(model, dict(record, n_variables=99))


def test_a_record_names_its_basis_and_comparisons_name_a_different_one():
    model = te.models.SpringMasses()
    appendix, renamed = te.Transcription(model, 3), te.Transcription(model, 3, basis=RenamedBasis())
    assert "basis" not in appendix.record() and appendix.describe()["basis"] == {"name": "appendix_a"}
    assert renamed.record()["basis"] == {"name": "renamed_for_test"}
    # a record without a basis is an Appendix A one
    assert compare_records(appendix.record(), appendix.describe()) == []
    assert compare_records(appendix.record(), renamed.record()) == [
        "basis: file has 'appendix_a', transcription has 'renamed_for_test'"
    ]
    other = te.Transcription(model, 4, quadrature=te.GaussLegendre(30))
    lines = compare_records(appendix.record(), other.record(), ignore=("n_variables", "n_constraints"))
    assert lines == [
        "N_a: file has 3, transcription has 4",
        "N_p: file has 30, transcription has 40",
        "quadrature.nodes: file has 64, transcription has 30",
    ]


def test_model_records_round_trip():
    for model in (
        te.models.FreeMass(),
        te.models.SpringMasses(m=2.0, k=0.5),
        te.models.LazyMonkey(),
        te.models.HangingChain(4, mass2=0.5),
    ):
        record = json.loads(json.dumps(model.describe()))
        again = te.models.from_record(record)
        assert type(again) is type(model) and again.describe() == model.describe()
        assert model.difference(again) is None
    # a surrogate spec's model block has no coordinates: a chain's links from its parameters
    chain = te.models.HangingChain(4)
    spec_block = {"class": "HangingChain", "parameters": chain.describe()["parameters"]}
    assert te.models.from_record(spec_block).coordinates == chain.coordinates
    with pytest.raises(ValueError, match="model.class: expected one of the built-in models"):
        te.models.from_record({"class": "Cheetah", "parameters": {}})
    with pytest.raises(ValueError, match="model.parameters: SpringMasses does not take"):
        te.models.from_record({"class": "SpringMasses", "parameters": {"mass": 1.0}})
