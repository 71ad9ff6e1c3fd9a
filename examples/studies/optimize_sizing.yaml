# Optimisation (Optuna, ask/tell): which rover radius, mass and swarm size give the most footprint coverage
# and the best power margin while at most 5 % of the rover-sols end with an energy deficit?
# `budget.cases` search evaluations (common random numbers: every candidate runs with the same seed), then
# the Pareto front's points are re-evaluated before they are reported (here mission.n_rovers is itself a
# factor, so the re-evaluation is an independent replicate at the same swarm size). A point is called
# dominated only where the 95 % intervals say so. The result lists every evaluation, the feasible set,
# the front with intervals and the recommended design ("knee of the front"); pareto.png, convergence.png.
# Run it:  tumbleweed study examples/studies/optimize_sizing.yaml --local
name: optimize-rover-sizing
base:
  mission: {n_rovers: 4, duration_sols: 2, spawn: {model: landing_site, lat_deg: 35, lon_deg: 140}}
  metrics:
    network: {enabled: false}
    telemetry: {enabled: false}
    power: {load_day_w: 30, load_night_w: 11}     # a hungry payload: the margin is what it costs
factors:
  - {name: rover.radius_m, range: [2, 4]}
  - {name: rover.mass_kg, range: [10, 30], scale: log}   # searched in log space
  - {name: mission.n_rovers, range: [3, 8]}              # an integer parameter: integers are proposed
design:
  type: optimize
  objectives:
    - {path: metrics.coverage.union_area_km2, sense: maximize}
    - {path: metrics.power.margin_w.avg, sense: maximize}
  constraints:
    - metrics.power.negative_margin_fraction <= 0.05
  budget: {cases: 24}                   # and/or rover_steps: 1.0e8 (estimated, sim_core.cost)
  algorithm: auto                       # tpe (default here), nsga2, gp (needs PyTorch) or random
  batch: 4                              # candidates in flight at once
  reevaluate_max: 6                     # front points re-evaluated at most (here: 3 replicates each)
seed: 3
