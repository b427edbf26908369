# Batched augmented-Lagrangian solver in float64 on the CPU (AugmentedLagrangian.for_dtype(float64)).
defaults:
  - solver_schema
  - _self_

dtype: float64
device: cpu                     # or cuda, cuda:1, ...
constraint_tolerance: 1.0e-10   # max |A_p| at the nodes
stationarity_tolerance: 1.0e-8  # ||grad (F + lambda . C)||_inf, relative to max(1, F)
max_iterations: 1000
inner: null                     # filter-sqp, primal-dual, primal-dual-null-space or newton (null: the default)
options: null                   # further AugmentedLagrangian fields by name, e.g. {max_penalty: 1e10}
