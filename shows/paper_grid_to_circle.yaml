# The reference scenario of the SCP paper: 16 drones fly from a dense 4x4 grid to a
# circle, past two cylindrical no-fly zones placed where straight paths would cross them.
# N = 50 steps of 0.1 s, safety distance 3.0 m, trust region 2.0 m (adapted),
# interior-point tolerance 1e-4, barrier reduction 0.2 (recorded; Clarabel picks its own).
showc: 1
show:
  name: "Paper scenario: grid to circle"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
  heading_deg: 90.0
fleet:
  drones: 16
  homes:
    grid: {rows: 4, columns: 4, spacing_m: 3.2, origin_m: [-4.8, -4.8]}
  limits:
    max_speed_xy_mps: 8.0
    max_speed_up_mps: 3.0
    max_speed_down_mps: 2.0
    max_accel_mps2: 6.0
    min_altitude_m: 2.0
    max_altitude_m: 60.0
  safety_distance_m: 3.0
obstacles:
  no_fly_zones:
    - {name: west pylon, center_m: [-7.0, 4.0], radius_m: 1.0}
    - {name: east pylon, center_m: [7.0, -4.0], radius_m: 1.0}
formations:
  - name: grid
    shape:
      grid: {rows: 4, columns: 4, spacing_m: 3.2}
    offset_m: [0.0, 0.0, 10.0]
    color: "#3060ff"
  - name: circle
    shape:
      circle: {count: 16, radius_m: 12.0}
    offset_m: [0.0, 0.0, 10.0]
    color: "#ff8020"
timeline:
  step_s: 0.1
  keyframes:
    - {formation: grid, hold_s: 0.0}
    - {formation: circle, transition_s: 5.0, hold_s: 0.0}
planner:
  trust_region_m: 2.0
  ip_tolerance: 1.0e-4
  barrier_reduction: 0.2
