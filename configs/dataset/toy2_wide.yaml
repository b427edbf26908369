# @package _global_
# Toy model 2, wide (issue 22): every boundary value and velocity +-1 around the paper's (section XII:
# q 0.8 -> 0.27788, alpha 0 -> 2.2387, velocities (-1, 1.5) -> (1.4205, 1.3124)), duration in
# [1, 4], m and k in [0.5, 2]; N_a = 10, N_p = 100 (Appendix A, the default basis).
#   nice -n 10 python -m torch_effort.generate +dataset=toy2_wide output=/work/data/toy2_wide n_shards=1024
defaults:
  - override /model: spring_masses
  - override /search: labels

name: toy2_wide
shard_size: 64
n_shards: 4
search:
  first: {root: {k: 2}}
  second: {k: 2}
distribution:
  start: {q: [-0.2, 1.8], alpha: [-1.0, 1.0]}
  end: {q: [-0.72212, 1.27788], alpha: [1.2386683154980482, 3.238668315498048]}
  start_velocity: {q: [-2.0, 0.0], alpha: [0.5, 2.5]}
  end_velocity: {q: [0.4204653029035241, 2.420465302903524], alpha: [0.3124052038675633, 2.3124052038675633]}
  t0: 0.0
  duration: [1.0, 4.0]
  parameters: {m: [0.5, 2.0], k: [0.5, 2.0]}
