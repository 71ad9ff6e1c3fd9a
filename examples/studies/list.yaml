# Explicit list: exactly the cases you write, e.g. candidate designs from a design review.
# Each case sets some of the factors; the factors themselves may be left out (taken from the cases).
# Run it:  tumbleweed study examples/studies/list.yaml --local
name: three-candidates
base:
  mission: {n_rovers: 4, duration_sols: 2}
design:
  type: list
  cases:
    - {rover.radius_m: 2.0, rover.mass_kg: 15}     # small and light
    - {rover.radius_m: 2.5, rover.mass_kg: 20}     # the paper's design (Table 9)
    - {rover.radius_m: 3.0, rover.mass_kg: 30}     # large and heavy
responses:
  - {name: distance_km, path: statistics.distance_km.avg}
  - {name: max_speed_ms, path: statistics.max_speed_ms.max}
seed: 1
