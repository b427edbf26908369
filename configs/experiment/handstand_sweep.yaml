# @package _global_
# Duration sweep of the lazy monkey's hand-stand (issue 11, item 3): the lowest effort a duration
# continuation finds against T, from T = 3.4 (below the proven bound T >= 2 sqrt(pi) ~ 3.545: no
# hand-stand exists) to 70, N_a = 12, N_p = 120, the paper's power, converged Gauss-Legendre rule.
# One continuation from T = 12 (solved from zero) to every T at once, batched; the paths to short T
# shrink their step until it falls below min_step, so the shortest T reached estimates the
# feasibility threshold. Output: search.csv (T, status, effort, minima, path) and results.json.
#   python -m torch_effort +experiment=handstand_sweep
defaults:
  - override /model: lazy_monkey
  - override /problem: monkey_handstand
  - override /transcription: default
  - override /search: continuation

transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper

problem:
  t1: [3.4, 3.55, 3.6, 3.7, 3.8, 4.0, 4.5, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0]

solver:
  max_iterations: 300  # a step towards an infeasible T fails sooner (the converged ones take 15-60)

search:
  start: 12.0
  step: 12.0        # 12 -> 24 -> 36 -> 48 -> 60 for T = 60 (its lowest known path); shorter where a step fails
  grow: 1.0
  min_step: 0.01
  max_rounds: 400

allow_failures: true  # the durations below the bound cannot converge
verify: true          # check every solution against Newton between the nodes (docs/verification.md)
print_limit: null
