# Toy model 2 (paper section XII): two masses m joined by a spring k; q passive, alpha active.
defaults:
  - spring_masses_schema
  - _self_

m: 1.0
k: 1.0
