# Own-home landing of 100 drones from the reversed order. The 10 x 10 grid rolls 180 degrees
# about x, then 180 degrees about y, in 60-degree keyframes (each assignment follows the
# turn), so drone i ends above the home of drone 99 - i. Landing to their own homes, every
# drone then flies through the middle of the grid at the same time: one cluster of the
# whole fleet. bench/hard.py plans and verifies it.
showc: 1
show:
  name: "Hard: own-home landing from the reversed order, 100 drones"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
fleet:
  drones: 100
  homes:
    grid: {rows: 10, columns: 10, spacing_m: 3.0, origin_m: [-13.5, -13.5]}
  limits:
    max_speed_xy_mps: 5.0
    max_speed_up_mps: 3.0
    max_speed_down_mps: 2.5
    max_accel_mps2: 4.0
    min_altitude_m: 2.0
    max_altitude_m: 60.0
  safety_distance_m: 2.0
formations:
  - {name: grid, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], color: "#3060ff"}
  - {name: roll 60, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [60.0, 0.0, 0.0], color: "#3060ff"}
  - {name: roll 120, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [120.0, 0.0, 0.0], color: "#3060ff"}
  - {name: roll 180, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [180.0, 0.0, 0.0], color: "#3060ff"}
  - {name: pitch 60, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [180.0, 60.0, 0.0], color: "#3060ff"}
  - {name: pitch 120, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [180.0, 120.0, 0.0], color: "#3060ff"}
  - {name: reversed, shape: {grid: {rows: 10, columns: 10, spacing_m: 3.0}}, offset_m: [0.0, 0.0, 25.0], rotation_deg: [180.0, 180.0, 0.0], color: "#ff8020"}
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 10.0, duration_s: 8.0}
  keyframes:
    - {formation: grid, transition_s: 8.0}
    - {formation: roll 60, transition_s: 8.0}
    - {formation: roll 120, transition_s: 8.0}
    - {formation: roll 180, transition_s: 8.0}
    - {formation: pitch 60, transition_s: 8.0}
    - {formation: pitch 120, transition_s: 8.0}
    - {formation: reversed, transition_s: 8.0, hold_s: 1.0}
  landing: {transition_s: 20.0, descent_s: 6.0}
