# Four drones for the ArduCopter SITL tests: take off, a 5 m square above the homes, a 6 m
# circle, land on the homes. Every leg is planned and verified, the landing included.
showc: 1
show:
  name: "SITL: square to circle"
  origin: {latitude_deg: -35.363262, longitude_deg: 149.165237, altitude_amsl_m: 584.0}
  heading_deg: 90.0
fleet:
  drones: 4
  homes:
    grid: {rows: 2, columns: 2, spacing_m: 5.0, origin_m: [-2.5, -2.5]}
  limits:
    max_speed_xy_mps: 5.0
    max_speed_up_mps: 2.5
    max_speed_down_mps: 1.5
    max_accel_mps2: 2.0
    min_altitude_m: 2.0
    max_altitude_m: 40.0
  safety_distance_m: 3.0
formations:
  - name: square
    shape:
      grid: {rows: 2, columns: 2, spacing_m: 5.0}
    offset_m: [0.0, 0.0, 10.0]
  - name: circle
    shape:
      circle: {count: 4, radius_m: 6.0}
    offset_m: [0.0, 0.0, 12.0]
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 10.0, duration_s: 6.0}
  keyframes:
    - {formation: square, transition_s: 2.0, hold_s: 3.0}
    - {formation: circle, transition_s: 10.0, hold_s: 3.0}
  landing: {transition_s: 10.0, descent_s: 9.0}
