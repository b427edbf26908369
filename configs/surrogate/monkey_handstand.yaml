# @package _global_
# The lazy monkey's hand-stand family (+dataset=monkey_handstand: T in [55, 65], +-0.02 rad of jitter
# on every boundary angle, at rest), N_a = 12, N_p = 120, the paper's power. The checked-in
# surrogate/artifacts/monkey_handstand was trained with this file on one branch of minima: every
# problem solved from an anchor (the centre problem by duration continuation; docs/surrogate.md),
#   python -m surrogate.data +dataset=monkey_handstand output=datasets/monkey_anchor n_shards=32 shard_size=32 anchor_durations=[20,30,40,50]
name: monkey_handstand
data: datasets/monkey_anchor
output: surrogate/artifacts/monkey_handstand
training:
  hidden: [64, 64]
  activation: tanh
  epochs: 1500
  batch_size: 128
  learning_rate: 3.0e-3
  patience: 200
  lr_patience: 40
  validation_fraction: 0.15
  seed: 0
  weight_decay: 0.0
  min_learning_rate: 1.0e-5
  residual_weight: 0.0          # weight of the mean squared constraint residual at the prediction
  effort_weight: 0.0            # weight of the squared relative effort gap at the prediction
  predicts_multipliers: false   # also a multiplier head (then multiplier_weight weighs its loss)
  multiplier_weight: 1.0
  progress: auto                # auto: a tqdm bar on a terminal only; always; never
