# @package _global_
# Toy model 2: every boundary value, t1, m and k uniform within +-0.2 of the paper's (the family of
# problem=toy2_random), 4 shards of 64 problems at the default N_a = 10.
#   python -m torch_effort.generate +dataset=toy2
defaults:
  - override /model: spring_masses

name: toy2
shard_size: 64
n_shards: 4
distribution:
  start: {q: [0.6, 1.0], alpha: [-0.2, 0.2]}
  end: {q: [0.07788, 0.47788], alpha: [2.0386683154980482, 2.438668315498048]}
  start_velocity: {q: [-1.2, -0.8], alpha: [1.3, 1.7]}
  end_velocity: {q: [1.2204653029035241, 1.6204653029035241], alpha: [1.1124052038675633, 1.5124052038675633]}
  t0: 0.0
  t1: [1.8, 2.2]
  parameters: {m: [0.8, 1.2], k: [0.8, 1.2]}
