# A head-on swap of two lines of 8 drones, 10 m apart. The pair of lines rolls 180 degrees
# about x in 60-degree keyframes (each assignment follows the turn), so each drone ends above
# the home of the drone facing it; landing to their own homes, drone i of one line and drone
# i of the other fly exactly head-on. bench/hard.py shortens timeline.landing.transition_s
# to the shortest duration the limits allow and plans and verifies it there.
showc: 1
show:
  name: "Hard: head-on swap of two lines of 8"
  origin: {latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}
fleet:
  drones: 16
  homes:
    points_m: [[-10.5, -5.0], [-7.5, -5.0], [-4.5, -5.0], [-1.5, -5.0], [1.5, -5.0], [4.5, -5.0], [7.5, -5.0], [10.5, -5.0],
               [-10.5, 5.0], [-7.5, 5.0], [-4.5, 5.0], [-1.5, 5.0], [1.5, 5.0], [4.5, 5.0], [7.5, 5.0], [10.5, 5.0]]
  limits:
    max_speed_xy_mps: 5.0
    max_speed_up_mps: 3.0
    max_speed_down_mps: 2.5
    max_accel_mps2: 4.0
    min_altitude_m: 2.0
    max_altitude_m: 60.0
  safety_distance_m: 2.0
formations:
  - name: lines
    shape:
      points_m: [[-10.5, -5.0, 0.0], [-7.5, -5.0, 0.0], [-4.5, -5.0, 0.0], [-1.5, -5.0, 0.0], [1.5, -5.0, 0.0], [4.5, -5.0, 0.0], [7.5, -5.0, 0.0], [10.5, -5.0, 0.0], [-10.5, 5.0, 0.0], [-7.5, 5.0, 0.0], [-4.5, 5.0, 0.0], [-1.5, 5.0, 0.0], [1.5, 5.0, 0.0], [4.5, 5.0, 0.0], [7.5, 5.0, 0.0], [10.5, 5.0, 0.0]]
    offset_m: [0.0, 0.0, 10.0]
    rotation_deg: [0.0, 0.0, 0.0]
    color: "#3060ff"
  - name: roll 60
    shape:
      points_m: [[-10.5, -5.0, 0.0], [-7.5, -5.0, 0.0], [-4.5, -5.0, 0.0], [-1.5, -5.0, 0.0], [1.5, -5.0, 0.0], [4.5, -5.0, 0.0], [7.5, -5.0, 0.0], [10.5, -5.0, 0.0], [-10.5, 5.0, 0.0], [-7.5, 5.0, 0.0], [-4.5, 5.0, 0.0], [-1.5, 5.0, 0.0], [1.5, 5.0, 0.0], [4.5, 5.0, 0.0], [7.5, 5.0, 0.0], [10.5, 5.0, 0.0]]
    offset_m: [0.0, 0.0, 10.0]
    rotation_deg: [60.0, 0.0, 0.0]
    color: "#3060ff"
  - name: roll 120
    shape:
      points_m: [[-10.5, -5.0, 0.0], [-7.5, -5.0, 0.0], [-4.5, -5.0, 0.0], [-1.5, -5.0, 0.0], [1.5, -5.0, 0.0], [4.5, -5.0, 0.0], [7.5, -5.0, 0.0], [10.5, -5.0, 0.0], [-10.5, 5.0, 0.0], [-7.5, 5.0, 0.0], [-4.5, 5.0, 0.0], [-1.5, 5.0, 0.0], [1.5, 5.0, 0.0], [4.5, 5.0, 0.0], [7.5, 5.0, 0.0], [10.5, 5.0, 0.0]]
    offset_m: [0.0, 0.0, 10.0]
    rotation_deg: [120.0, 0.0, 0.0]
    color: "#3060ff"
  - name: swapped
    shape:
      points_m: [[-10.5, -5.0, 0.0], [-7.5, -5.0, 0.0], [-4.5, -5.0, 0.0], [-1.5, -5.0, 0.0], [1.5, -5.0, 0.0], [4.5, -5.0, 0.0], [7.5, -5.0, 0.0], [10.5, -5.0, 0.0], [-10.5, 5.0, 0.0], [-7.5, 5.0, 0.0], [-4.5, 5.0, 0.0], [-1.5, 5.0, 0.0], [1.5, 5.0, 0.0], [4.5, 5.0, 0.0], [7.5, 5.0, 0.0], [10.5, 5.0, 0.0]]
    offset_m: [0.0, 0.0, 10.0]
    rotation_deg: [180.0, 0.0, 0.0]
    color: "#ff8020"
timeline:
  step_s: 0.1
  takeoff: {altitude_m: 10.0, duration_s: 5.0}
  keyframes:
    - {formation: lines, transition_s: 2.0}
    - {formation: roll 60, transition_s: 6.0}
    - {formation: roll 120, transition_s: 6.0}
    - {formation: swapped, transition_s: 6.0, hold_s: 1.0}
  landing: {transition_s: 4.0, descent_s: 5.0}
