# @package _global_
# The lazy monkey, posture to posture (issue 22): from any posture q, alpha in [-1.5, 1.5] moving at
# up to 0.2 rad per time unit (both coordinates), to any posture q in [-pi, pi], alpha in
# [-1.5, 1.5] at rest, in a duration of 20 to 60; N_a = 12, N_p = 120 on the Appendix A basis (the
# default, docs/basis.md), the paper's power (Eq. 69).
# The hip has a joint limit a body could have: alpha in [-2.5, 2.5] rad (+-143 degrees, the
# transcription's lower + (upper - lower) cos^2 x map). Wider than the family's +-1.5, so every
# boundary value lies strictly inside, and below pi - 0.6: the lowest unconstrained T = 60 hand-stand
# (effort 2.948) swings alpha to 3.7 rad, the legs through the arms, which no body does; a gymnast's
# pike folds the hip to about 150 degrees (2.6 rad), so 2.5 leaves that fold and forbids the rest.
#   nice -n 10 python -m torch_effort.generate +dataset=monkey_posture output=/work/data/monkey_posture n_shards=256
defaults:
  - override /model: lazy_monkey
  - override /search: labels

name: monkey_posture
shard_size: 16
n_shards: 8
transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper
  joint_limits: {alpha: [-2.5, 2.5]}
solver:
  # measured: converged zero starts of this family took 18-44 iterations (8 draws), the 2 failed ones
  # ran 300 and 446 before the solver called them infeasible; the cap bounds a batch's cost (the
  # label is the lowest converged start; a problem none of whose starts converges keeps its status)
  max_iterations: 200
  options:
    # a converged start that obeys Newton only at the nodes is UNRESOLVED, not a label (as the
    # gymnast's): 25 of the first 847 labels made without it had max |A_p| of 10 to 6e4 between the
    # nodes, the rest <= 0.2; one converged cold solve in each of the held-out sets of 64 (docs/families.md)
    max_dense_residual: 1.0
distribution:
  start: {q: [-1.5, 1.5], alpha: [-1.5, 1.5]}
  start_velocity: {q: [-0.2, 0.2], alpha: [-0.2, 0.2]}
  end: {q: [-3.141592653589793, 3.141592653589793], alpha: [-1.5, 1.5]}
  end_velocity: {q: 0.0, alpha: 0.0}
  t0: 0.0
  duration: [20.0, 60.0]
