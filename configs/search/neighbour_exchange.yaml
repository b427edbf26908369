# torch_effort.search.NeighbourExchange: `first`, then up to `rounds` rounds in which every problem is
# solved again from the solutions of its `m` nearest converged neighbours in the batch (nearest in
# the problems' inputs), the lowest kept: a minimum one problem found is tried by those around it
# (docs/search.md). On a dataset's shard it lends labels between the shard's problems.
#   python -m torch_effort.generate +dataset=gymnast search=neighbour_exchange
defaults:
  - neighbour_exchange_schema
  - _self_

first:
  kind: then
  first: {kind: neighbour_continuation, root: {kind: multi_start, k: 4}}
  second: {kind: multi_start, k: 4}
m: 4
rounds: 2
