# torch_effort.Then: `second` started from the `keep` lowest distinct minima `first` found per
# problem, the lower of the two kept; first and second are nested {kind: ..., ...} (docs/search.md).
#   python -m torch_effort +experiment=handstand search=then
defaults:
  - then_schema
  - _self_

first: {kind: continuation, field: duration, start: 20.0, step: 10.0, grow: 1.0}
second: {kind: basin_hopping, rounds: 2, k: 8, scale: 0.3}
keep: 1
