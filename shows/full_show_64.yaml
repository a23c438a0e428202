# A complete show for 64 drones: takeoff from an 8 x 8 ground grid, five formations
# (a grid, a sphere, a ring with four drones parked, a spiral read from CSV, a vertical
# wall), and landing with every drone back on its own home. Light programs: the carpet
# fades in, cyan at its centre to blue at its edge; the globe runs from green at the bottom to
# white at the top, where its cap strobes; the ring strobes; the wall fades in during its hold.
showc: 1
show:
  name: "Full show: 64 drones"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
  heading_deg: 90.0
  start_time: 2026-12-31T23:00:00Z
fleet:
  drones: 64
  homes:
    grid: {rows: 8, columns: 8, spacing_m: 4.0, origin_m: [-14.0, -14.0]}
  limits:
    max_speed_xy_mps: 6.0
    max_speed_up_mps: 3.0
    max_speed_down_mps: 2.0
    max_accel_mps2: 3.0
    min_altitude_m: 3.0
    max_altitude_m: 80.0
  safety_distance_m: 3.0
  parking_m:
    - [-6.0, 0.0, 6.0]
    - [-2.0, 0.0, 6.0]
    - [2.0, 0.0, 6.0]
    - [6.0, 0.0, 6.0]
obstacles:
  no_fly_zones:
    - {name: light mast, center_m: [30.0, 0.0], radius_m: 2.0}
  geofence:
    box_m: {min_m: [-80.0, -80.0], max_m: [80.0, 80.0]}
    ceiling_m: 75.0
formations:
  - name: carpet
    shape:
      grid: {rows: 8, columns: 8, spacing_m: 4.0}
    offset_m: [0.0, 0.0, 15.0]
    lights:
      radial: {from: "#00e0ff", to: "#2040ff"}
      fade: {during: transition, start_s: 2.0, duration_s: 4.0}
  - name: globe
    shape:
      sphere: {count: 64, radius_m: 12.0}
    offset_m: [0.0, 0.0, 30.0]
    lights:
      gradient: {from: [0, 200, 120], to: "#ffffff", axis: z}
      parts:
        - slots: ["0-7"]  # the sphere's top cap (its slots run from the top down)
          color: "#ffffff"
          strobe: {period_s: 0.4, duty: 0.5}
  - name: ring
    shape:
      circle: {count: 60, radius_m: 40.0}
    offset_m: [0.0, 0.0, 30.0]
    lights:
      color: "#ffd000"
      strobe: {period_s: 1.0, duty: 0.6}
  - name: spiral
    shape:
      csv: data/spiral.csv
    offset_m: [0.0, 0.0, 35.0]
    color: "#ff1040"
  - name: wall
    shape:
      grid: {rows: 8, columns: 8, spacing_m: 4.0, plane: vertical}
    rotation_deg: 45.0
    offset_m: [0.0, 0.0, 25.0]
    lights:
      gradient: {from: "#ff1040", to: "#ffffff", axis: z}
      fade: {during: hold, duration_s: 2.0}
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 5.0, duration_s: 6.0}
  keyframes:
    - {formation: carpet, transition_s: 8.0, hold_s: 3.0}
    - {formation: globe, transition_s: 10.0, hold_s: 4.0}
    - {formation: ring, transition_s: 15.0, hold_s: 4.0}
    - {formation: spiral, transition_s: 14.0, hold_s: 5.0}
    - {formation: wall, transition_s: 12.0, hold_s: 3.0}
  landing: {transition_s: 20.0, descent_s: 6.0}
