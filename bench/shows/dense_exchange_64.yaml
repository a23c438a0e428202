# A dense exchange: 64 drones between a 4x4x4 grid and a sphere, both with a slot spacing
# of 1.025 x the safety distance (2.05 m for 2.0 m). The grid's inner drones fly out to the
# sphere while its corners fly in, so the straight lines crowd through one another.
# bench/hard.py plans and verifies it.
showc: 1
show:
  name: "Hard: dense exchange grid <-> sphere, 64 drones"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
fleet:
  drones: 64
  homes:
    grid: {rows: 8, columns: 8, spacing_m: 3.0, origin_m: [-10.5, -10.5]}
  limits:
    max_speed_xy_mps: 5.0
    max_speed_up_mps: 3.0
    max_speed_down_mps: 2.5
    max_accel_mps2: 4.0
    min_altitude_m: 2.0
    max_altitude_m: 60.0
  safety_distance_m: 2.0
formations:
  - name: grid
    shape:
      grid: {rows: 4, columns: 4, layers: 4, spacing_m: 2.05}
    offset_m: [0.0, 0.0, 20.0]
    color: "#3060ff"
  - name: sphere
    # min spacing of a 64-point Fibonacci sphere is 0.38619 r: r = 2.05 / 0.38619
    shape:
      sphere: {count: 64, radius_m: 5.3083}
    offset_m: [0.0, 0.0, 20.0]
    color: "#ff8020"
timeline:
  step_s: 0.1
  keyframes:
    - {formation: grid, hold_s: 1.0}
    - {formation: sphere, transition_s: 6.0, hold_s: 1.0}
    - {formation: grid, transition_s: 6.0, hold_s: 1.0}
