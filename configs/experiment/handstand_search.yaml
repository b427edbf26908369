# @package _global_
# The lowest effort of the lazy monkey's hand-stand in T = 60 (issue 11, item 2): an ensemble of
# duration continuations, from T0 = 8, 10, 12, 15, 20 to 60 in 3, 4 or 5 equal steps (15 paths, one
# batch per round), then two rounds of basin hopping around the best. N_a = 12, N_p = 120, the
# paper's power, converged Gauss-Legendre rule (scripts/search_benchmark.py measures the same).
#   python -m torch_effort +experiment=handstand_search
defaults:
  - override /model: lazy_monkey
  - override /problem: monkey_handstand
  - override /transcription: default
  - override /search: basin_hopping

transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper

search:
  rounds: 2
  k: 8
  scale: 0.1
  first:
    kind: continuation
    start: [8.0, 8.0, 8.0, 10.0, 10.0, 10.0, 12.0, 12.0, 12.0, 15.0, 15.0, 15.0, 20.0, 20.0, 20.0]
    step: [17.333333333333332, 13.0, 10.4, 16.666666666666668, 12.5, 10.0, 16.0, 12.0, 9.6,
           15.0, 11.25, 9.0, 13.333333333333334, 10.0, 8.0]
    grow: 1.0
    min_step: 0.5
