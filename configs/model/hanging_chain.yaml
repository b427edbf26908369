# N uniform rods hanging from a frictionless bar: theta1 passive, phi2..phiN active (relative angles).
# parameters: overrides of length1..N, mass1..N (default 1) and g (default 1), e.g.
#   'model.parameters={g:9.81,mass2:0.5}'   (null: all defaults)
defaults:
  - hanging_chain_schema
  - _self_

n_links: 3
parameters: null
