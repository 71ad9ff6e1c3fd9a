# Full factorial: every combination of the factors' levels (here 3 x 2 = 6 cases).
# Run it:  tumbleweed study examples/studies/full_factorial.yaml --local --out study-ff
#    or, on a running service (tumbleweed serve):  tumbleweed study examples/studies/full_factorial.yaml
name: radius-by-mass
description: Distance rolled versus sphere radius and mass (small swarm, short mission).
base:                                   # the parameters every case starts from (only what differs from Table 9)
  mission: {n_rovers: 4, duration_sols: 2}
factors:
  - {name: rover.radius_m, range: [2.0, 3.0], n_levels: 3}   # a range needs n_levels in a full factorial: 2.0, 2.5, 3.0
  - {name: rover.mass_kg, levels: [15, 25]}                  # or the levels themselves
design: {type: full_factorial}          # the default design; the last factor varies fastest
responses:                              # dotted paths into each case's result
  - {name: distance_km, path: statistics.distance_km.avg}
  - statistics.fraction_of_rovers_that_moved                 # a bare path is its own name
seed: 1                                 # with case_seeds: common (default) every case uses this seed: paired comparisons
