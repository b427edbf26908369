# @package _global_
# The 3-link gymnast (+dataset=gymnast: hanging at rest to theta1 in [pi/2, pi], phi2, phi3 in [-0.5, 0.5] at rest, T in [20, 40]), N_a = 10, N_p = 100.
# K hypotheses with a value head (surrogate.hypotheses, docs/surrogate.md: K chosen by measurement),
# trained on the label-search dataset after its problems lent each other their labels: the first 54
# shards (864 problems) copied aside, then 8 sweeps of the 4 nearest converged labels (170 of 170
# UNRESOLVED resolved, 747 labels lowered in the first sweep; docs/families.md, eighth session):
#   nice -n 10 python -m torch_effort.generate +dataset=gymnast output=/work/data/gymnast
#   cp -a /work/data/gymnast /work/data/gymnast_s8   # when it had 54 shards
#   nice -n 10 python scripts/exchange_labels.py /work/data/gymnast_s8 /work/data/gymnast_exchanged_s8 --m 4 --rounds 8
#   python -m surrogate.train surrogate=gymnast
name: gymnast
data: /work/data/gymnast_exchanged_s8
output: surrogate/artifacts/gymnast
training:
  hidden: [128, 128, 128]       # three layers and weight decay: validation 0.217 -> 0.193 (seed 0; 0.197 over seeds 0-2); on 16 held-out problems 15 of 16 (14 with two layers), kept median 13 (15) (docs/families.md, eighth session)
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
  hypotheses: 4                 # K coefficient vectors per problem (1: a single network)
  predicts_effort: true         # the value head (always on for K > 1)
  value_weight: 1.0             # its loss: the label's log F for the winner, at least that + value_margin for the others
  relaxation: 0.05              # relaxed winner-takes-all: every hypothesis gets this share of the loss
  diversity_weight: 0.1         # the hinge that keeps hypotheses diversity_margin apart
  diversity_margin: 0.05
  value_margin: 0.1
  output_scale_power: 0.5       # coefficients scaled s_i^0.5 r^0.5 for the loss (1: each by its own deviation): validation error 0.41 -> 0.29 over 3 seeds, kept median 17 -> 13-15 iterations (docs/families.md, seventh session)
  max_dense_residual: 0.25      # leave out labels that obey Newton only at the nodes: no gap as the monkey's; above 0.46 efforts of 22 to 483 begin (docs/families.md)
  progress: auto
