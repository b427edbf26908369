# torch-effort entry point: python -m torch_effort [group=choice ...] [key=value ...]
# Schemas (torch_effort/config.py) type every group, so a misspelt key is an error.
defaults:
  - config_schema
  - model: spring_masses
  - problem: toy2_paper
  - transcription: default
  - solver: default
  - _self_

verify: false           # also run torch_effort.verification.verify and save its report
throw: false            # exit with an error (after saving) if any element did not converge
print_limit: 100        # rows of the summary table to print (null: all)
save_coefficients: true # write coefficients.pt next to results.json

hydra:
  job:
    name: torch_effort
