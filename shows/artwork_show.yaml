# Formations from artwork for 64 drones: text in a bundled font, a PNG image, an SVG
# drawing and a mesh, each sampled to exactly 64 slots at least the safety distance (plus
# a margin) apart. The artwork is in shows/data/ (shows/data/make_artwork.py regenerates it).
showc: 1
show:
  name: "Artwork: 64 drones"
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
obstacles:
  geofence:
    box_m: {min_m: [-80.0, -80.0], max_m: [80.0, 80.0]}
    ceiling_m: 75.0
formations:
  - name: title
    shape:
      text: {string: "HI", height_m: 28.0, count: 64}   # filled, in DejaVu Sans Bold
    offset_m: [0.0, 0.0, 22.0]
    color: "#ffffff"
  - name: star
    shape:
      image: {file: data/star.png, width_m: 50.0, count: 64}   # pixels brighter than 0.5
    offset_m: [0.0, 0.0, 34.0]
    color: "#ffd000"
  - name: heart
    shape:
      svg: {file: data/heart.svg, width_m: 60.0, count: 64, mode: stroke, plane: horizontal}
    offset_m: [0.0, 0.0, 30.0]
    color: "#ff1040"
  - name: torus
    shape:
      mesh: {file: data/torus.obj, size_m: 30.0, count: 64, mode: surface}
    rotation_deg: [90.0, 0.0, 0.0]   # stand the ring up, facing the audience on -y
    offset_m: [0.0, 0.0, 30.0]
    color: "#2040ff"
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 5.0, duration_s: 6.0}
  keyframes:
    - {formation: title, transition_s: 14.0, hold_s: 4.0}
    - {formation: star, transition_s: 12.0, hold_s: 4.0}
    - {formation: heart, transition_s: 15.0, hold_s: 4.0}
    - {formation: torus, transition_s: 12.0, hold_s: 4.0}
  landing: {transition_s: 24.0, descent_s: 6.0, homes: any}
