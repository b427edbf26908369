"""Surrogates of torch-effort: small networks trained on exact solutions, warm-starting the solver.

``surrogate`` imports :mod:`torch_effort`, never the reverse. The pieces:

- :mod:`surrogate.data`: a dataset folder (``python -m torch_effort.generate``) as input/target tensors;
- :mod:`surrogate.network`: :class:`SurrogateNetwork`, raw problem inputs -> coefficients;
- :mod:`surrogate.train`: training (``python -m surrogate.train``) and the figures of a run;
- :mod:`surrogate.warm_start`: :class:`OnnxWarmStart` and :class:`TorchWarmStart`, for
  ``te.solve(..., warm_start=...)``.
"""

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

__version__ = _VERSION


__all__ = [
    "INPUT_GROUPS",
    "SurrogateNetwork",
    "check_spec",
    "input_names_for",
    "inputs_in_range",
    "make_spec",
    "problem_inputs",
]
