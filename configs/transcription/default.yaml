# Converged transcription: Gauss-Legendre effort quadrature, collocation constraints, P = Qdot . A.
defaults:
  - transcription_schema
  - _self_

n_active_modes: 10
n_passive_modes: null       # null: 10 * n_active_modes (paper section V.B)
quadrature:
  kind: gauss_legendre      # gauss_legendre | simpson
  nodes: null               # gauss_legendre: null = 2 (N_p + 2) nodes, converged on the reference tasks
  intervals: null           # simpson: null = 2 * n_active_modes (the paper's code)
constraints: collocation    # collocation (Eq. 18) | fourier (Eq. 16)
power: full                 # full (Qdot . A, Eq. 26) | active | paper (Eq. 54 toy 2, Eq. 69 monkey)
effort_rate:
  kind: p2                  # p2 (f = P^2) | polynomial
  coefficients: null        # polynomial: {power: coefficient}, e.g. {2: 1.0, 3: 1.0, 4: 1.0}
joint_limits: null          # {active coordinate: [lower, upper]}
