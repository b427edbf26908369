# Converged transcription: Gauss-Legendre effort quadrature, collocation constraints, P = Qdot . A.
defaults:
  - transcription_schema
  - _self_

n_active_modes: 10
n_passive_modes: null       # null: the basis's default (appendix_a: 10 * n_active_modes, paper section V.B)
basis: appendix_a           # appendix_a (the paper's Eq. A1) | chebyshev (mapped Chebyshev, docs/basis.md)
quadrature:
  kind: null                # null: the basis's rule | gauss_legendre | mapped_gauss_legendre | simpson
  nodes: null               # null = the basis's default (appendix_a: Gauss-Legendre with 2 (N_p + 2) nodes)
  intervals: null           # simpson: null = 2 * n_active_modes (the paper's code)
constraints: collocation    # collocation (Eq. 18) | fourier (Eq. 16)
power: full                 # full (Qdot . A, Eq. 26) | active | paper (Eq. 54 toy 2, Eq. 69 monkey)
effort_rate:
  kind: p2                  # p2 (f = P^2) | polynomial
  coefficients: null        # polynomial: {power: coefficient}, e.g. {2: 1.0, 3: 1.0, 4: 1.0}
joint_limits: null          # {active coordinate: [lower, upper]}
