# @package _global_
# Toy model 2 (the +dataset=toy2 family: boundary values, t1, m and k within +-0.2 of the paper's),
# N_a = 10, N_p = 100. The checked-in surrogate/artifacts/toy2 was trained with this file on
#   python -m torch_effort.generate +dataset=toy2 n_shards=32 shard_size=64 output=datasets/toy2
name: toy2
data: datasets/toy2
output: surrogate/artifacts/toy2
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
