# The paper's own code: Simpson's rule with 2 N_a intervals and the paper's power expression.
# Reproduces its numbers but under-resolves the effort (compare effort_converged in the results).
defaults:
  - default
  - _self_

quadrature:
  kind: simpson
  intervals: null           # null = 2 * n_active_modes
power: paper
