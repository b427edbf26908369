# The batched solver in float64 on the CPU (Solver.for_dtype(float64)).
defaults:
  - solver_schema
  - _self_

dtype: float64
device: cpu                     # or cuda, cuda:1, ...
constraint_tolerance: 1.0e-10   # max |A_p| at the nodes
stationarity_tolerance: 1.0e-8  # ||grad (F + lambda . C)||_inf, relative to max(1, F)
max_iterations: 1000
threads: 1                      # CPU threads of the solve (null: torch's own setting, e.g. from OMP_NUM_THREADS)
time_limit: null                # seconds; then the elements still running stop with TIME_LIMIT (null: none)
method: null                    # filter-sqp, primal-dual, primal-dual-null-space, multipliers (null: the default)
inner: null                     # the old name of method
options: null                   # further Solver or method fields by name, e.g. {stall_after: 12}
