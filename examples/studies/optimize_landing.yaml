# Optimisation (Optuna, ask/tell): where should the landing ellipse be so that the swarm reaches the first
# target and covers the most ground, while at least a fifth of the rovers also reach the second one?
# The spawn centre is the factor pair; reachability fractions come with Wilson 95 % intervals, so each
# evaluation carries its Monte Carlo noise. The front's points are re-evaluated with `reevaluate_rovers`
# rovers (default 4 x the base's) before they are reported; a point is called dominated only where the
# intervals say so. pareto.png shows feasible / infeasible points and the front with its intervals.
# Run it:  tumbleweed study examples/studies/optimize_landing.yaml --local
name: optimize-landing-ellipse
base:
  mission:
    n_rovers: 12
    duration_sols: 2
    spawn: {model: landing_site, semi_major_km: 30, semi_minor_km: 15}
  metrics:
    network: {enabled: false}
    telemetry: {enabled: false}
    power: {enabled: false}
    reachability:
      targets: [[20.0, 140.0, 40.0], [18.3, 140.6, 40.0]]   # [lat_deg, lon_deg, radius_km] each; the winds carry rovers south
factors:
  - {name: mission.spawn.lat_deg, range: [17, 23]}
  - {name: mission.spawn.lon_deg, range: [136, 144]}
design:
  type: optimize
  objectives:
    - {path: metrics.reachability.targets.0.fraction, sense: maximize}
    - {path: metrics.coverage.union_area_km2, sense: maximize}
  constraints:
    - {path: metrics.reachability.targets.1.fraction, op: ">=", value: 0.2}
  budget: {cases: 24}
  batch: 4
  reevaluate_rovers: 36
  reevaluate_max: 6
seed: 11
