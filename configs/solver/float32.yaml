# float32 with its own looser tolerances (AugmentedLagrangian.for_dtype(float32); null keeps its
# other float32 defaults: max_penalty 1e6, saddle_tolerance 1e-3).
defaults:
  - default
  - _self_

dtype: float32
constraint_tolerance: 1.0e-5
stationarity_tolerance: 1.0e-4
