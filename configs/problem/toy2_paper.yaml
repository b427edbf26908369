# Toy model 2 with the paper's boundary conditions (Fig. 3), t in [0, 2].
defaults:
  - named_problems_schema
  - _self_

for_model: spring_masses
start: {q: 0.8, alpha: 0.0}
end: {q: 0.27788, alpha: 2.2386683154980482}
start_velocity: {q: -1.0, alpha: 1.5}
end_velocity: {q: 1.4204653029035241, alpha: 1.3124052038675633}
t0: 0.0
t1: 2.0
