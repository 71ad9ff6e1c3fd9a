# Plain Monte Carlo: `samples` independent random draws of the factors (uncertainty propagation:
# the result's summary gives the spread of each response over the input uncertainty).
# Run it:  tumbleweed study examples/studies/monte_carlo.yaml --local
name: uncertain-start-season
base:
  mission: {n_rovers: 4, duration_sols: 2}
factors:
  - {name: mission.start.ls_deg, distribution: {type: uniform, low: 0, high: 360}}   # season of arrival unknown
  - {name: rover.drag_coefficient, distribution: {type: normal, mean: 1.3, std: 0.05}}
design: {type: monte_carlo, samples: 6}
responses:
  - {name: distance_km, path: statistics.distance_km.avg}
seed: 11
case_seeds: per_case                    # every case its own simulation seed (SeedSequence(seed).spawn)
