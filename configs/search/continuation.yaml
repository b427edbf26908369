# torch_effort.Continuation: solve at field = start, then step to each problem's own value with warm
# starts; a failed step is retried `shrink` times shorter, a success grows the step by `grow`; a path
# gives up below min_step. field: duration, t0, t1, parameters.<name>, start.<q>, end.<q>, ...
#   python -m torch_effort +experiment=handstand search=continuation
defaults:
  - continuation_schema
  - _self_

field: duration
start: 20.0
step: 10.0
min_step: 0.1
max_step: null      # null: unbounded
grow: 1.0           # fixed steps (the hand-stand's best path is T = 20, 30, ..., 60); > 1 lengthens after successes
shrink: 0.5
schedule: null      # values every path passes through, e.g. [30, 40, 50]
first: null         # the search at `start`, e.g. {kind: multi_start, k: 8} (null: one solve from zero)
keep: 1             # distinct minima of `first` continued per problem
max_rounds: 200
verification: null  # null: a step succeeds when it converges; {} (te.Tolerances' defaults) or
                    # {dense_residual: 1e-6, ...}: only when te.verify passes too (docs/search.md)
