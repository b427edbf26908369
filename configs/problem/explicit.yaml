# Problems written out by coordinate name, for any model. Every value is a number or a list of B
# numbers (numbers are broadcast over the batch); missing velocities are zero. Example:
#   python -m torch_effort problem=explicit 'problem.start={q:0.8,alpha:0}' \
#     'problem.end={q:0.3,alpha:2.2}' 'problem.t1=[1.5,2.0]'
defaults:
  - named_problems_schema
  - _self_

for_model: null
start: ???
end: ???
start_velocity: null   # null: at rest
end_velocity: null
t0: 0.0
t1: ???
parameters: null       # {name: number or list}; null: the model's values
