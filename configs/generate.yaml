# Solution datasets: python -m torch_effort.generate +dataset=<name> [output=folder] [key=value ...]
# The model, transcription and solver groups are the main entry point's (configs/config.yaml);
# a dataset file (configs/dataset/) sets the distribution and may override them. Schema:
# GenerateConfig in torch_effort/config.py. See docs/datasets.md.
defaults:
  - generate_schema
  - model: spring_masses
  - transcription: default
  - solver: default
  - _self_

name: ???                 # set by the dataset file
output: datasets/${name}  # the dataset's folder: a re-run resumes it; another config there is refused
shard_size: 16            # problems per shard (one batched solve, one Parquet file)
n_shards: 4               # shards to have; a re-run with more extends the dataset
seed: 0                   # shard i depends only on (seed, i)
start_strategy: zero      # zero | best_of_k | continuation (docs/search.md, torch_effort.datasets.solve_shard)
start_options: null       # the strategy's options, e.g. {k: 8, scale: 1.0} (null: its defaults)

hydra:
  job:
    name: generate
