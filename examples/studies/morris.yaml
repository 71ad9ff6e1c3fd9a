# Morris elementary effects (SALib): a cheap screening of many factors. Cases: samples (trajectories)
# * (factors + 1) = 4 * 4 = 16 here. mu* ranks the factors' influence, sigma flags interactions or
# non-linearity; use it to pick the few factors worth a Sobol' study. A mu* whose interval is wider
# than itself is listed in the result's `warnings` with the number of trajectories to try.
# Run it:  tumbleweed study examples/studies/morris.yaml --local
name: morris-screening
base:
  mission: {n_rovers: 4, duration_sols: 2}
factors:
  - {name: rover.radius_m, range: [2.0, 3.0]}
  - {name: rover.mass_kg, range: [10, 30]}
  - {name: rover.drag_coefficient, range: [1.0, 1.6]}
design:
  type: morris
  samples: 4                            # trajectories (at least 2; 10-50 in practice)
  num_levels: 4                         # grid levels per factor (even)
responses:
  - {name: distance_km, path: statistics.distance_km.avg}
seed: 5
