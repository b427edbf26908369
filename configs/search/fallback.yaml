# torch_effort.Fallback: `second` only on the problems `first` left without a converged result (one
# sub-batch), the lower of the two kept; first and second are nested {kind: ..., ...} (docs/search.md).
#   python -m torch_effort +experiment=handstand search=fallback
defaults:
  - fallback_schema
  - _self_

first: {kind: zero}
second: {kind: continuation, field: duration, start: 20.0, step: 10.0, grow: 1.0, first: {kind: multi_start, k: 8}}
