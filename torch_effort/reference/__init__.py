"""Test oracles: the differential form of the principle (paper section VIII) and closed forms.

Not the library's hot path: nothing in :mod:`torch_effort` outside this package imports it. Each piece is
checkable against the variational solver:

* :mod:`~torch_effort.reference.closed_form`: toy model 1's rest-to-rest arch (Eqs. 40-44).
* :mod:`~torch_effort.reference.toy2`: toy model 2's least-effort ODE with ``Lambda`` eliminated
  (section XII, Eq. 59 corrected).
* :mod:`~torch_effort.reference.general_system`: Eq. 28/29 with Eq. 10 for any model, by autograd.
* :mod:`~torch_effort.reference.shooting`: integrating those ODEs and fitting their initial data.
"""

from torch_effort.reference.closed_form import toy1_effort, toy1_rest_to_rest
from torch_effort.reference.general_system import LeastEffortSystem
from torch_effort.reference.shooting import FitResult, fit_initial_data, integrate, levenberg_marquardt
from torch_effort.reference.toy2 import Toy2LeastEffort, toy2_multiplier, toy2_state_derivatives

__all__ = [
    "toy1_rest_to_rest",
    "toy1_effort",
    "Toy2LeastEffort",
    "toy2_state_derivatives",
    "toy2_multiplier",
    "LeastEffortSystem",
    "integrate",
    "FitResult",
    "fit_initial_data",
    "levenberg_marquardt",
]
