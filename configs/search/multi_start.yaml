# torch_effort.MultiStart: per problem the zero start and k seeded random starts
# b_j ~ N(0, (scale / k_j^decay)^2) (k_j: the coefficient's mode number), all in one batch of B (k + 1).
#   python -m torch_effort +experiment=handstand search=multi_start search.k=32
defaults:
  - multi_start_schema
  - _self_

k: 16
scale: 1.0        # amplitude of the first mode, in the coordinates' units (radians for the monkey)
decay: 1.0
seed: 0
zero: true
