"""MCAP logs of shows: the compiled plan (`show.mcap`), flight logs beside it, reading them back.

Topics (all in one frame tree whose root is `world`, ENU at the show origin):
  /tf                 foxglove.FrameTransform  world -> show (the show frame, rotated by heading)
  /scene              foxglove.SceneUpdate     every drone as a sphere, no-fly zones, geofence, label
  /drones/poses       foxglove.PosesInFrame    every drone's planned position, frame `show`
  /drones/state       JSON                     planned position, velocity, acceleration, colour
  /planner/stats      JSON                     per transition and SCP iteration
  /verify             JSON                     smallest separation and clearances at each tick
  /telemetry/drone_NNN JSON                    flight logs only: what each drone reported

Log time = publish time = message timestamp, in nanoseconds since the Unix epoch.
"""

from __future__ import annotations

LOG_FORMAT_VERSION = 1
NS_PER_S = 1_000_000_000
ROOT_FRAME = "world"
SHOW_FRAME = "show"
METADATA_NAME = "showc"

TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene"
TOPIC_POSES = "/drones/poses"
TOPIC_STATE = "/drones/state"
TOPIC_PLANNER = "/planner/stats"
TOPIC_VERIFY = "/verify"
TELEMETRY_PREFIX = "/telemetry/"
