# @package _global_
# The lazy monkey's hand-stand in T = 60 (paper section XIII) with N_a = 12, N_p = 120 and the
# paper's power (Eq. 69), from the zero initial guess, under the converged Gauss-Legendre rule.
#   python -m torch_effort +experiment=handstand
defaults:
  - override /model: lazy_monkey
  - override /problem: monkey_handstand
  - override /transcription: default

transcription:
  n_active_modes: 12
  n_passive_modes: 120
  power: paper
