# torch_effort.search.NeighbourContinuation: a nearest-neighbour tree through the problems (boundary
# values, times, parameters), its root solved by `root`, then each level in one batch, every problem
# warm-started from its parent's solution (one that fails: again from zero). A dataset's shard so
# stays on one branch of minima (docs/search.md).
#   python -m torch_effort.generate +dataset=toy2 search=neighbour_continuation search.root.k=3
defaults:
  - neighbour_continuation_schema
  - _self_

root: {kind: multi_start, k: 8}   # the root's search (null: one solve from zero)
