# The summary table and results.json only: no coefficients, figures, animation or motion files.
defaults:
  - outputs_schema
  - _self_

name: minimal
coefficients: false
plot:
  enabled: false
  sweep: false
animation:
  when: never
