# @package _global_
# The lazy monkey's hand-stand (paper section XIII) with T in [55, 65] and +-0.02 rad of jitter on
# every boundary angle, at rest at both ends; N_a = 12, N_p = 120 and the paper's power (Eq. 69), as
# +experiment=handstand. The problem has many local minima close together (issue 10, item 5).
#   python -m torch_effort.generate +dataset=monkey_handstand
defaults:
  - override /model: lazy_monkey
  - override /search: neighbour_continuation

name: monkey_handstand
shard_size: 16
n_shards: 4
# one branch of minima (docs/search.md, scripts/dataset_smoothness.py, 2 shards of 12): continuation
# jump fraction 0.33, mean effort 4.37; best_of_k (k = 3) 1.00, 5.05; zero 0.67, 36.6. The manifest
# records it as before: start_strategy continuation, start_options {root: best_of_k, k: 3, ...}
search:
  root: {kind: multi_start, k: 3}
transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper
distribution:
  start: {q: [-0.02, 0.02], alpha: [-0.02, 0.02]}
  end: {q: [3.121592653589793, 3.161592653589793], alpha: [-0.02, 0.02]}
  t0: 0.0
  duration: [55.0, 65.0]
