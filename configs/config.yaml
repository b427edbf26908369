# torch-effort entry point: python -m torch_effort [group=choice ...] [key=value ...]
# Schemas (torch_effort/config.py) type every group, so a misspelt key is an error.
defaults:
  - config_schema
  - model: spring_masses
  - problem: toy2_paper
  - transcription: default
  - solver: default
  - outputs: default
  - search: zero
  - _self_

verify: false           # also run torch_effort.verification.verify and save its report
throw: false            # log which elements did not converge and why, as an error (exit code 3 either way)
allow_failures: false   # exit 0 even when some elements did not converge (otherwise exit code 3)
resume: false           # skip a job whose output dir holds a complete results.json for the same config
print_limit: 100        # rows of the summary table to print (null: all)
save_coefficients: true # write coefficients.pt next to results.json (so does outputs.coefficients: both must be true)
progress: auto          # auto (a bar on a terminal, else a log line every 10 s) | bar | log | none

hydra:
  job:
    name: torch_effort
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
  callbacks:
    gather_sweep:  # a multirun: effort against duration over its jobs (outputs.plot.sweep)
      _target_: torch_effort.cli.GatherSweep
