# Surrogate training: python -m surrogate.train surrogate=<name> [data=<folder>] [output=<stem>] [training.<key>=...]
# A file of the surrogate group (configs/surrogate/) names the dataset and the training options
# (surrogate.train.TrainOptions); see docs/surrogate.md.
defaults:
  - surrogate: toy2
  - _self_

name: ???        # set by the surrogate file
data: ???        # the dataset folder (python -m torch_effort.generate)
output: ???      # the files' stem: <output>.json, .pt, .onnx (+ .onnx.json), .train.json
onnx: true       # also export <output>.onnx (surrogate.export.export_onnx)
opset: 15        # its ONNX opset (15: Unity's Inference Engine)

hydra:
  job:
    name: surrogate_train
    chdir: false
