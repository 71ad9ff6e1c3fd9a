# Latin hypercube: `samples` cases spread over the factor ranges, one per stratum of each factor
# (scipy.stats.qmc, seeded: the same spec gives the same cases).
# Run it:  tumbleweed study examples/studies/latin_hypercube.yaml --local
name: lhs-drag-and-friction
base:
  mission: {n_rovers: 4, duration_sols: 2}
factors:
  - {name: rover.drag_coefficient, range: [1.0, 1.6]}
  - {name: rover.rolling_friction, range: [0.02, 0.1], scale: log}          # sampled uniformly in log space
  - {name: rover.radius_m, distribution: {type: triangular, low: 2, mode: 2.5, high: 3}}  # or a distribution
design:
  type: latin_hypercube
  samples: 8                            # the number of cases (the key is `samples`, for every sampling design)
  optimization: random-cd               # optional: null (plain LHS), random-cd or lloyd (better space filling)
responses:
  - {name: distance_km, path: statistics.distance_km.avg}
  - {name: coverage, path: metrics.coverage.global_fraction}  # a metrics.* response makes each case compute the mission metrics
seed: 7
