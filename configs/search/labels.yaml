# The label search of the family datasets (configs/dataset/monkey_posture, toy2_wide, gymnast):
# torch_effort.Then(NeighbourContinuation(root=MultiStart(k)), MultiStart(k)): a nearest-neighbour
# tree through the shard's problems, its root solved by a multi-start, every other problem
# warm-started from its parent's solution; then, per problem, a multi-start of the zero start, that
# solution (the caller's start) and k random ones, all in one batch; the lowest converged effort of
# everything kept (Then never reports worse than its first stage). Its strength is measured, not
# assumed: scripts/label_quality.py re-solves a sample with 4x the starts plus a duration
# continuation and writes how often that finds lower to the dataset card (docs/datasets.md).
#   python -m torch_effort.generate +dataset=monkey_posture search=labels search.second.k=8
defaults:
  - then_schema
  - _self_

first:
  kind: neighbour_continuation
  root: {kind: multi_start, k: 4, scale: 1.0, decay: 1.0}
second: {kind: multi_start, k: 4, scale: 1.0, decay: 1.0, zero: true}
keep: 1
