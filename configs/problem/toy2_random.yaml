# batch_size toy-2 problems drawn uniformly within +-scale of the paper's boundary conditions,
# duration and m, k (the same draws as tests/problems.py::toy2_family(batch_size, seed)).
defaults:
  - random_problems_schema
  - _self_

for_model: spring_masses
batch_size: 64
seed: 0
start: {q: 0.8, alpha: 0.0}
end: {q: 0.27788, alpha: 2.2386683154980482}
start_velocity: {q: -1.0, alpha: 1.5}
end_velocity: {q: 1.4204653029035241, alpha: 1.3124052038675633}
t0: 0.0
t1: 2.0
parameters: {m: 1.0, k: 1.0}
position_scale: 0.2
velocity_scale: 0.2
duration_scale: 0.2
parameter_scale: 0.2
