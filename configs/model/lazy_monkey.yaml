# The lazy monkey (paper section XIII, Eqs. 66-67, scaled units): q passive (upper rod from the
# downward vertical), alpha active (hinge angle). No parameters.
defaults:
  - lazy_monkey_schema
  - _self_
