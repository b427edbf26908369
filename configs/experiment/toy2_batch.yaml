# @package _global_
# 64 random toy-2 problems around the paper's boundary conditions (perturbed BCs, durations, m, k),
# N_a = 10, N_p = 100, converged quadrature, P = Qdot . A, solved as one batch.
#   python -m torch_effort +experiment=toy2_batch
defaults:
  - override /model: spring_masses
  - override /problem: toy2_random
  - override /transcription: default

problem:
  batch_size: 64
  seed: 0
