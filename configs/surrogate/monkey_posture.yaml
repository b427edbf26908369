# @package _global_
# The lazy monkey, posture to posture (+dataset=monkey_posture: any posture in [-1.5, 1.5] moving at up to 0.2, to q in [-pi, pi], alpha in [-1.5, 1.5] at rest, T in [20, 60]; hip limit [-2.5, 2.5]), N_a = 12, N_p = 120, the paper's power.
# K hypotheses with a value head (surrogate.hypotheses, docs/surrogate.md: K chosen by measurement),
# trained on the label-search dataset after three sweeps of the label exchange (docs/families.md),
# each training row with its mirror image:
#   nice -n 10 python -m torch_effort.generate +dataset=monkey_posture output=/work/data/monkey_posture
#   nice -n 10 python scripts/exchange_labels.py /work/data/monkey_posture /work/data/monkey_posture_exchanged --m 4 --rounds 3
#   python -m surrogate.train surrogate=monkey_posture
name: monkey_posture
data: /work/data/monkey_posture_exchanged
output: surrogate/artifacts/monkey_posture
training:
  hidden: [128, 128, 128]       # three layers and weight decay: validation 0.392 -> 0.351 (chosen), 0.289 -> 0.252 (best of K) over seeds 0, 1; on 64 held-out problems 55, 49 of 64 (50 before), kept median 15 (17) (docs/families.md, eighth session)
  activation: tanh
  epochs: 3000
  batch_size: 128
  learning_rate: 3.0e-3
  patience: 300
  lr_patience: 60
  validation_fraction: 0.15
  seed: 0
  weight_decay: 1.0e-4
  min_learning_rate: 1.0e-5
  residual_weight: 0.0
  effort_weight: 0.0
  predicts_multipliers: false
  multiplier_weight: 1.0
  hypotheses: 8                 # K coefficient vectors per problem: on 64 held-out problems against a 52-start reference K = 1, 2, 4, 8 reached 32, 42, 42, 50 (docs/families.md, seventh session)
  predicts_effort: true         # the value head (always on for K > 1)
  value_weight: 1.0             # its loss: the label's log F for the winner, at least that + value_margin for the others
  relaxation: 0.05              # relaxed winner-takes-all: every hypothesis gets this share of the loss
  diversity_weight: 0.1         # the hinge that keeps hypotheses diversity_margin apart
  diversity_margin: 0.05
  value_margin: 0.1
  max_effort: null              # (1000.0 until the dense-residual bound: 20 of the first 627 rows have 1e3 to 5e10, median 2.1)
  max_dense_residual: 1.0       # leave out labels that obey Newton only at the nodes: 25 of 847 have max |A_p| 10 to 6e4 between them, the rest <= 0.2 (docs/families.md)
  output_scale_power: 0.5       # coefficients scaled s_i^0.5 r^0.5 for the loss (1: each by its own deviation; docs/families.md, seventh session)
  mirror: true                  # every training row and its mirror image (all boundary values and coefficients negated: the monkey is even in its coordinates)
  progress: auto
