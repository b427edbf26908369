# @package _global_
# The feasibility threshold of the lazy monkey's hand-stand (issue 11, item 3): the shortest T that
# converges, against the proven bound T >= 2 sqrt(pi) ~ 3.545 (the bar's angular momentum bounds
# |dq| <= T^2/4). A multi-start at T = 5, then a duration continuation down to each T below, with
# step control: the paths to T under the threshold shrink their step until it falls below min_step,
# and the shortest T they reached (search.csv: path_value) brackets the threshold from above.
# N_a = 12, N_p = 120, the paper's power, the converged Gauss-Legendre rule.
# A step succeeds only when its solve converges *and* te.verify passes (search.verification: {}, the
# default tolerances): convergence at the collocation nodes alone is not feasibility (with it, the
# paths reported CONVERGED down to T = 3.4, below the bound, and every such row failed the
# verification). At a fixed N_p the paths stop where N_p stops resolving the motion (docs/search.md:
# T = 8 needs N_p = 240): the threshold with N_p raised as T shrinks is
# `python scripts/search_benchmark.py --threshold` (docs/search.md, "The verified threshold search").
#   python -m torch_effort +experiment=handstand_threshold
defaults:
  - override /model: lazy_monkey
  - override /problem: monkey_handstand
  - override /transcription: default
  - override /search: continuation

transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper

solver:
  max_iterations: 300

problem:
  t1: [3.4, 3.5, 3.55, 3.6, 3.7, 3.8, 4.0, 4.5]

search:
  start: 5.0
  step: 0.5
  grow: 1.5
  shrink: 0.5
  min_step: 0.002
  first: {kind: multi_start, k: 4}
  max_rounds: 200
  verification: {}  # accept a step on te.verify (default tolerances), not on convergence alone

allow_failures: true  # the durations below the bound cannot converge
verify: true          # check every solution against Newton between the nodes (docs/verification.md)
print_limit: null
