# The lazy monkey's hand-stand (paper section XIII): q 0 -> pi, alpha 0 -> 0, at rest at both ends.
# t1 is one duration or a list (a batch), e.g. problem.t1=[55,60,65]. No hand-stand exists for
# t1 - t0 < 2 sqrt(pi) ~ 3.54 (issue 2, item 9).
defaults:
  - named_problems_schema
  - _self_

for_model: lazy_monkey
start: {q: 0.0, alpha: 0.0}
end: {q: 3.141592653589793, alpha: 0.0}
t0: 0.0
t1: 60.0
