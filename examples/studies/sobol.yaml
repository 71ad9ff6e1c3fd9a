# Sobol' variance-based sensitivity (Saltelli sampling, SALib): first-order S1 and total ST indices
# with bootstrap intervals. Cases: samples * (factors + 2) = 16 * 4 = 64 here (samples * (2 factors + 2)
# = 96 with second_order: true, which adds the S2 interaction indices).
# `samples` is the base N and must be a power of 2. N = 16 keeps this example quick; it is far too
# few for trustworthy indices, and the result says so in its `warnings` (an index outside [0, 1] or an
# interval wider than the index, with the N to try: here N = 1024, 4096 cases, for intervals of about
# +/- 0.05).
# Run it:  tumbleweed study examples/studies/sobol.yaml --local --out study-sobol
name: sobol-radius-mass
base:
  mission: {n_rovers: 4, duration_sols: 2}
factors:                                # sampling designs: a range (uniform, or scale: log), levels, or a distribution
  - {name: rover.radius_m, range: [2.0, 3.0]}
  - {name: rover.mass_kg, range: [10, 30]}
design: {type: sobol, samples: 16, second_order: false}
responses:
  - {name: distance_km, path: statistics.distance_km.avg}
analysis: {num_resamples: 100, conf_level: 0.95}   # bootstrap of the confidence intervals (the defaults)
seed: 3
