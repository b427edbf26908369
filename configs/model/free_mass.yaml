# Toy model 1 (paper section XI): one actively controlled free point mass; alpha active.
defaults:
  - free_mass_schema
  - _self_

m: 1.0
