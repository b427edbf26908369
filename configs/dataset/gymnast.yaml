# @package _global_
# The 3-link gymnast (issue 22): HangingChain(3) with its default parameters (unit rods and masses,
# g = 1), from hanging at rest (theta1, phi2, phi3 = 0) to theta1 in [pi/2, pi] (horizontal to a
# hand-stand) with the relative joints phi2, phi3 in [-0.5, 0.5], at rest, in a duration of 20 to 40;
# P = Qdot . A; N_a = 10, N_p = 100 (Appendix A, the default basis and its default N_p); the solver
# rejects converged points above max |A_p| = 1 between the nodes (UNRESOLVED).
#   nice -n 10 python -m torch_effort.generate +dataset=gymnast output=/work/data/gymnast n_shards=128
defaults:
  - override /model: hanging_chain
  - override /search: labels

name: gymnast
shard_size: 16
n_shards: 4
model:
  n_links: 3
transcription:
  n_active_modes: 10
solver:
  max_iterations: 200   # as monkey_posture: converged zero starts took 38-93 iterations (4 draws)
  options:
    # a converged start that obeys Newton only at the nodes is UNRESOLVED, not a label: 32 of the first
    # 176 labels made without it were such points (max |A_p| 1 to 16 between the nodes), and 12 of 15
    # converged zero starts of held-out draws (docs/families.md)
    max_dense_residual: 1.0
distribution:
  start: {theta1: 0.0, phi2: 0.0, phi3: 0.0}
  start_velocity: {theta1: 0.0, phi2: 0.0, phi3: 0.0}
  end: {theta1: [1.5707963267948966, 3.141592653589793], phi2: [-0.5, 0.5], phi3: [-0.5, 0.5]}
  end_velocity: {theta1: 0.0, phi2: 0.0, phi3: 0.0}
  t0: 0.0
  duration: [20.0, 40.0]
