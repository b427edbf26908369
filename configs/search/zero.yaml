# No search: one solve from zero coefficients per problem (the default).
defaults:
  - search_schema
  - _self_

kind: zero
