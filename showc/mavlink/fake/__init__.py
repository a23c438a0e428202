"""Fake vehicles speaking MAVLink 2 on loopback, for tests and rehearsals.

    with FakeFleet(count=16, base_port=20000, autopilot="ardupilot", boot_scale=0.0) as fleet:
        ...  # fleet.vehicles[i].mission_items(), .position_ned_m, .mode, ...

Parts: `profiles` (what kind of autopilot), `mission` (the mission server), `params`,
`commands` (COMMAND_LONG/INT, modes, setpoints, stream requests), `telemetry` (the messages
and their streams), `auto` (flying the mission), `physics` (the point mass), `vehicle` (one
vehicle: its link, state and modes), `fleet` (sockets, link faults, the clock).

The default profile, `ardupilot`, does what ArduCopter V4.7.0-dev SITL does
(`../shared/sitl/arducopter`, one instance, copter.parm defaults). Each fact below was
measured with
    unshare -rn sh -c 'ip link set lo up && .venv/bin/python bench/vehicle_facts.py --sitl'
(one line per fact; `--fake ardupilot` runs the same probe against this package and prints
the same lines, timings within a tick, except where noted).

Mission protocol
- MISSION_COUNT is answered with the legacy MISSION_REQUEST (seq 0), never _INT; a legacy
  MISSION_REQUEST in a download is answered with a float MISSION_ITEM, MISSION_REQUEST_INT
  with MISSION_ITEM_INT.
- A repeated or out-of-sequence MISSION_ITEM_INT gets MISSION_ACK(INVALID_SEQUENCE) (13) and
  the transaction stays open: the next good item is accepted and the upload ends ACCEPTED.
- Silence during an upload: the expected request is repeated every 1.0 s; the upload is
  cancelled (MISSION_ACK OPERATION_CANCELLED) 8.0 s after the last accepted item or COUNT; an
  INVALID_SEQUENCE item does not restart either timer. A MISSION_ACK(CANCELLED) from the
  ground station does not end the upload (requests go on). A repeated MISSION_COUNT restarts
  the upload at seq 0. COUNT 0 is ACCEPTED; a request for a seq beyond the mission gets
  INVALID_SEQUENCE. (SITL: requests at 0.1, 1.1, ... 7.1 s, CANCELLED at 8.1 s after a
  COUNT; after item 0 at 0.1 s and its repeat, requests for 1 at 0.8, 1.8, ... 6.8 s and
  CANCELLED at 7.7 s.)
- MISSION_COUNT right after the first connection (a COUNT every 0.5 s): NO_SPACE until
  1.4 s, then no answer, the first MISSION_REQUEST at 3.5 s (one instance; the issue saw
  NO_SPACE later with 16). The fake answers NO_SPACE for its first 3 s.
- Seq 0 is home: whatever is uploaded there, the read-back is NAV_WAYPOINT in frame 0
  (GLOBAL), params 0, the home latitude/longitude (1e-7 deg) and altitude AMSL in cm
  (488.08 m came back as float32 488.0799865722656).
- Altitudes are stored in whole centimetres, truncated: z 10.4374847 came back as
  10.429999351501465 (float32 of 10.43), 12.123456 as 12.119999885559082; lat/lon 1e-7 deg
  exactly.
- Commands without a position come back in frame 0: DO_CHANGE_SPEED sent in frame 3 with
  (1, 2.5, -1, 0) returned frame 0, (1, 2.5, -1, 0), x = y = z = 0.
- NAV_WAYPOINT keeps only the hold time, in whole seconds: (1.5, 2.7, 3.2, 45.5) came back
  (1, 0, 0, 0).
- NAV_LAND keeps param1 and rewrites the rest to (p1, 0, 0, 1): sent (0,0,0,0), (5,1,7,9),
  (0,2,0,45), (0,0,0,NaN), read back (0,0,0,1), (5,0,0,1), (0,0,0,1), (0,0,0,1).
- NAV_TAKEOFF (0,0,0,0) with lat/lon came back unchanged (lat/lon kept, z in cm).

Telemetry
- Nothing is streamed until asked: the first seconds bring HEARTBEAT (1 Hz), STATUSTEXT and
  (at boot only) PARAM_VALUE. SET_MESSAGE_INTERVAL(id, 200000 us) is ACCEPTED and starts that
  message at 5 Hz (SYS_STATUS, EKF_STATUS_REPORT, GLOBAL_POSITION_INT: 9-10 in 2 s).
  REQUEST_DATA_STREAM sets the stream-rate parameters of the port, named MAV1_EXT_STAT,
  MAV1_POSITION, MAV1_EXTRA1, MAV1_EXTRA3, ... in 4.7 (all 0 by default; the system id is
  MAV_SYSID); MISSION_CURRENT is not sent when the item changes (only in EXT_STAT).
- HOME_POSITION: REQUEST_MESSAGE(HOME_POSITION) is ACCEPTED from the start but the message
  comes only once home is set, 19.9 s after the first connection.

Arming
- Refused with COMMAND_ACK result 4 (FAILED) and STATUSTEXT "Arm: Need Position Estimate"
  (at 22 s also "Arm: Gyros inconsistent") until 45 s after the first connection; then
  ACCEPTED with STATUSTEXT "Arming motors". SYS_STATUS (present, enabled, healthy): 22 s
  (0x5371fc2f, 0x52419c2f, 0x47519c2f); 27-41 s (0x5371fc2f, 0x5361fc2f, 0x4771fc2f); ready
  (0x5371fc2f, 0x5361fc2f, 0x5771fc2f), i.e. the PREARM_CHECK bit set. EKF_STATUS_REPORT
  flags 0xa7 until ready, then 0x33f.

Flight
- GUIDED: NAV_TAKEOFF 10 m ACCEPTED (also while already flying); position setpoints in
  SET_POSITION_TARGET_LOCAL_NED are followed.
- BRAKE (17) stops and holds: after 5 s, 10.03 m up, 0.1 m/s. LOITER (5) with no RC input
  does not hold altitude: the throttle reads low, it descended at 1.3 m/s and landed within
  5 s. The fake's LOITER descends at WPNAV_SPEED_DN and disarms on the ground.
- AUTO: MISSION_ITEM_REACHED is sent when an item completes (a waypoint after its hold, a
  DO item at once), with only the last index of items completed together: for home, TAKEOFF,
  DO_CHANGE_SPEED, WP (1 s hold), DO_CHANGE_SPEED, WP, LAND the SITL sent seq 2, 4, 5 (never 1
  or 3, none for NAV_LAND: it disarms on the ground). MISSION_CURRENT is not sent unasked.

Hostile input (the fake differs on purpose)
- A NaN in SET_MESSAGE_INTERVAL or REQUEST_MESSAGE, or a NaN setpoint, ended the SITL
  process (SITL traps floating-point exceptions). The fake refuses such a command with
  MAV_RESULT_DENIED and ignores such a setpoint; nothing of it reaches the state.

The `generic` profile is a PX4-like vehicle: MISSION_REQUEST_INT, exact storage, item 0 an
ordinary item, an out-of-sequence item dropped and the expected one re-requested (250 ms,
5 retries), telemetry (position, attitude, status, home) streamed from the start, no boot
delay, arming at once; ArduCopter's custom mode numbers (GUIDED 4, AUTO 3, LAND 9; BRAKE 17
and LOITER 5 hold) plus PX4's Hold (AUTO.LOITER, custom mode 0x03040000), which holds too.

Boot timings are the measured ones by default (`Boot` in profiles.py); `boot_scale` scales
them (tests pass 0 or a small factor). A fake vehicle boots when its fleet is created (a SITL
boots at its first TCP connection).
"""

from __future__ import annotations

from showc.mavlink.fake.faults import Faults
from showc.mavlink.fake.fleet import DEFAULT_ORIGIN, FakeFleet, homes_for_show
from showc.mavlink.fake.physics import DEFAULT_LIMITS
from showc.mavlink.fake.profiles import ARDUPILOT, GENERIC, PROFILES, Boot, Profile
from showc.mavlink.fake.vehicle import FakeVehicle

__all__ = [
    "ARDUPILOT",
    "DEFAULT_LIMITS",
    "DEFAULT_ORIGIN",
    "GENERIC",
    "PROFILES",
    "Boot",
    "FakeFleet",
    "FakeVehicle",
    "Faults",
    "Profile",
    "homes_for_show",
]
