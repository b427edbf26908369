# @package _global_
# The lazy monkey's hand-stand family (+dataset=monkey_handstand: T in [55, 65], +-0.02 rad of jitter
# on every boundary angle, at rest), N_a = 12, N_p = 120, the paper's power. The checked-in
# surrogate/artifacts/monkey_handstand was trained with this file on
#   python -m torch_effort.generate +dataset=monkey_handstand n_shards=48 shard_size=32 output=datasets/monkey_handstand
name: monkey_handstand
data: datasets/monkey_handstand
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
