"""Surrogates of torch-effort: small networks trained on exact solutions, warm-starting the solver.

``surrogate`` imports :mod:`torch_effort`, never the reverse. The pieces:

- :mod:`surrogate.data`: a dataset folder (``python -m torch_effort.generate``) as input/target tensors;
- :mod:`surrogate.network`: :class:`SurrogateNetwork`, raw problem inputs -> coefficients;
- :mod:`surrogate.train`: training (``python -m surrogate.train``) and the figures of a run;
- :mod:`surrogate.warm_start`: :class:`OnnxWarmStart` and :class:`TorchWarmStart`, for
  ``te.solve(..., warm_start=...)``.
"""

from pathlib import Path

from surrogate.network import (
    _VERSION,
    INPUT_GROUPS,
    SurrogateNetwork,
    check_spec,
    input_names_for,
    inputs_in_range,
    make_spec,
    problem_inputs,
)
from surrogate.warm_start import OnnxWarmStart, SurrogateWarmStart, TorchWarmStart

__version__ = _VERSION

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
"""The checked-in surrogates: ``toy2`` and ``monkey_handstand`` (``.json``, ``.pt``, ``.onnx``)."""


__all__ = [
    "ARTIFACTS",
    "INPUT_GROUPS",
    "SurrogateNetwork",
    "check_spec",
    "input_names_for",
    "inputs_in_range",
    "make_spec",
    "problem_inputs",
    "OnnxWarmStart",
    "TorchWarmStart",
    "SurrogateWarmStart",
]
