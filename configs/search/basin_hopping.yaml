# torch_effort.BasinHopping: rounds of k seeded perturbations of the best solution so far (scale, decay
# as multi_start), starting from `first` (null: one solve from zero).
#   python -m torch_effort +experiment=handstand search=basin_hopping
defaults:
  - basin_hopping_schema
  - _self_

rounds: 4
k: 8
scale: 0.3
decay: 1.0
seed: 0
first: null
