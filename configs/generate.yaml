# Solution datasets: python -m torch_effort.generate +dataset=<name> [output=folder] [key=value ...]
# The model, transcription, solver and search groups are the main entry point's (configs/config.yaml);
# a dataset file (configs/dataset/) sets the distribution and may override them. Schema:
# GenerateConfig in torch_effort/config.py. See docs/datasets.md.
defaults:
  - generate_schema
  - model: spring_masses
  - transcription: default
  - solver: default
  - search: zero
  - _self_

name: ???                 # set by the dataset file
output: datasets/${name}  # the dataset's folder: a re-run resumes it; another config there is refused
shard_size: 16            # problems per shard (one batched solve, one Parquet file)
n_shards: 4               # shards to have; a re-run with more extends the dataset
seed: 0                   # shard i depends only on (seed, i)
# how each shard's problems start: the search group (configs/search/: zero, multi_start,
# neighbour_continuation, continuation, basin_hopping; docs/search.md), e.g. search=multi_start search.k=8
start_strategy: null      # the older spelling (zero | best_of_k | continuation), still read: not with a search
start_options: null       # ... and its options, e.g. {k: 8, scale: 1.0} (null: its defaults)
# which shards this job does (several jobs may write one folder at once; docs/cluster.md):
shards: null              # null: all 0..n_shards-1; "start:stop" a slice (-m shards=0:8,8:16)
part: 0                   # ... split into `parts` contiguous blocks, of which this job does block `part`
parts: 1                  #     (-m part=range(8) parts=8 with hydra/launcher=joblib, submitit_slurm, ray)
engine: local             # local: solve here; ray: one Ray task per shard (ray_address: null = local or RAY_ADDRESS)
ray_address: null
progress: auto            # auto (a bar on a terminal, else log lines) | bar | log | none

hydra:
  job:
    name: generate
  help:
    # Hydra's default help, listing the choices of each group without the *_schema entries (they type
    # the groups' files and are not choices; torch_effort.config.config_choices)
    template: |
      ${hydra.help.header}
      == Configuration groups ==
      Compose your configuration from those groups (group=option)

      ${torch_effort_choices:}

      == Config ==
      Override anything in the config (foo.bar=value)

      $CONFIG

      ${hydra.help.footer}
