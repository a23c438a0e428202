"""What ArduCopter SITL stores of an uploaded mission, asserted on the binary: the facts
`showc.mavlink.protocol.VehicleStorage` compares read-backs by, and the parameter echo the
uploader relies on. One instance; run inside a loopback-only namespace (sitl_tests/run.py):

    unshare -rn sh -c 'ip link set lo up && .venv/bin/python -m pytest -q sitl_tests/test_upload_sitl.py'

Skipped only where the SITL binary is absent (ARDUPILOT_SITL, default ../shared/sitl/arducopter).
The lossy four-drone uploads are sitl_tests/test_sitl.py's.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from showc.compiled.mission import Mission, MissionItem
from showc.compiled.params import Parameter
from showc.mavlink import mavlink
from showc.mavlink.protocol import ARDUPILOT, item_differences, item_message
from showc.mavlink.upload import Endpoint, MissionLink, upload_one

ROOT = Path(__file__).resolve().parent.parent
SITL = Path(os.environ.get("ARDUPILOT_SITL", ROOT.parent / "shared" / "sitl" / "arducopter"))
DEFAULTS = Path(os.environ.get("ARDUPILOT_DEFAULTS", SITL.with_name("copter.parm")))
HOME = (47.3976988, 8.5455304, 488.0)
PORT = 5760 + 10 * 7  # instance 7: away from the instances other SITL tests start
NAN = float("nan")
INVALID_SEQUENCE = mavlink.MAV_MISSION_INVALID_SEQUENCE
ACCEPTED_RESULT = mavlink.MAV_MISSION_ACCEPTED
CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED

pytestmark = pytest.mark.timeout(300)

LAT, LON = 473976657, 85454816
HOME_ITEM = MissionItem(16, 0, x=473976988, y=85455304, z=488.0, current=1)


def wp(*params: float, z: float = 10.0, frame: int = 3) -> MissionItem:
    p = [*params, 0.0, 0.0, 0.0, 0.0][:4]
    return MissionItem(16, frame, *p, x=LAT, y=LON, z=z)


def land(*params: float) -> MissionItem:
    p = [*params, 0.0, 0.0, 0.0, 0.0][:4]
    return MissionItem(21, 3, *p, x=LAT, y=LON, z=0.0)


def speed(*params: float, frame: int = 2) -> MissionItem:
    p = [*params, 0.0, 0.0, 0.0, 0.0][:4]
    return MissionItem(178, frame, *p)


# (sent, what ArduCopter 4.7 returns): rewrites the comparison accepts ...
ACCEPTED = [
    (wp(z=35.4374847), wp(z=35.43)),  # whole centimetres, truncated toward zero
    (wp(z=-1.007), wp(z=-1.0)),
    (wp(z=1.999), wp(z=1.99)),
    (wp(z=10.0000076), wp(z=10.0)),
    (wp(0, 0, 0, NAN), wp()),  # waypoint yaw not stored
    (wp(frame=6, z=3.0), wp(z=3.0)),  # GLOBAL_RELATIVE_ALT_INT -> GLOBAL_RELATIVE_ALT
    (speed(2, 1.5, -1), replace(speed(2, 1.5, -1), frame=0)),  # no position: frame 0
    (speed(1, 1.0813, -1), replace(speed(1, 1.0813, -1), frame=0)),
    (land(), land(0, 0, 0, 1.0)),  # NAV_LAND param4 0 -> 1
    (land(0, 0, 0, NAN), land(0, 0, 0, 1.0)),
    (land(0, 0, 0, -1), land(0, 0, 0, -1)),  # kept
    (wp(300), wp(300)),  # hold: 16 bits, not one byte
    (
        MissionItem(22, 3, 0, 0, 0, NAN, x=LAT, y=LON, z=10.0),
        MissionItem(22, 3, x=LAT, y=LON, z=10.0),
    ),
    (MissionItem(16, 0, x=LAT, y=LON, z=500.1234), MissionItem(16, 0, x=LAT, y=LON, z=500.12)),
]
# ... and rewrites that change what is flown, so they stay differences
DIFFERENT = [
    (wp(2.5), wp(2.0)),  # hold in whole seconds
    (wp(1.9999), wp(1.0)),
    (wp(-3), wp(65533)),  # 16 bits
    (wp(0, 0.3), wp()),  # acceptance radius not stored
    (wp(7, 1.5, 0.5, 90), wp(7)),
    (land(5, 2, 3, 0), land(5, 0, 0, 1.0)),
    (land(0, 0, 0, 45), land(0, 0, 0, 1.0)),
    (land(0, 0, 0, 0.5), land(0, 0, 0, 1.0)),
    (speed(1, 2, 50, 7), replace(speed(1, 2, 50), frame=0)),  # param4 dropped
]


def only_loopback() -> bool:
    return {name for _index, name in socket.if_nameindex()} == {"lo"}


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    if not SITL.exists():
        pytest.skip(f"no ArduCopter SITL at {SITL}")
    if not only_loopback():
        pytest.fail(
            "SITL binds every interface: run inside a loopback-only namespace "
            "(.venv/bin/python sitl_tests/run.py)"
        )
    folder = tmp_path_factory.mktemp("sitl_upload")
    (folder / "showc.parm").write_text("MAV_SYSID 1\n")
    log = (folder / "sitl.log").open("w")
    proc = subprocess.Popen(
        [
            str(SITL),
            "--model",
            "+",
            "--speedup",
            "1",
            "-I",
            "7",
            "--defaults",
            f"{DEFAULTS},showc.parm",
            "--home",
            f"{HOME[0]},{HOME[1]},{HOME[2]},0",
        ],
        cwd=folder,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", PORT), timeout=1).close()
                break
            except OSError:
                time.sleep(0.2)
        else:
            pytest.fail(f"SITL did not listen on TCP {PORT} within 30 s (see {folder}/sitl.log)")
        yield Endpoint(0, "drone_001", f"tcp:127.0.0.1:{PORT}", 1)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _link(endpoint: Endpoint) -> MissionLink:
    link = MissionLink(endpoint)
    link.open()
    link.identify(link.wait_heartbeat(30.0))
    return link


def _f32(item: MissionItem) -> tuple:
    return tuple(
        np.float32(v) if isinstance(v, float) else v
        for v in (item.command, item.frame, *item.params, item.x, item.y, item.z, item.autocontinue)
    )


def test_ardupilot_stores_missions_as_measured(sitl: Endpoint) -> None:
    pairs = ACCEPTED + DIFFERENT
    link = _link(sitl)
    try:
        assert link.storage.ardupilot and link.storage.version == "4.7.0", link.storage
        link.upload(
            Mission((HOME_ITEM, *(sent for sent, _ in pairs)))
        )  # NO_SPACE while booting: retried
        back = link.download()
    finally:
        link.close()
    stored = back.items[1:]
    assert len(stored) == len(pairs)
    for (sent, expected), got in zip(pairs, stored, strict=True):
        assert str(_f32(got)) == str(_f32(expected)), (sent, got)
    for (sent, _), got in zip(ACCEPTED, stored[: len(ACCEPTED)], strict=True):
        assert item_differences(sent, got, ARDUPILOT) == [], sent
    for (sent, _), got in zip(DIFFERENT, stored[len(ACCEPTED) :], strict=True):
        assert item_differences(sent, got, ARDUPILOT) != [], sent


@pytest.mark.parametrize(
    ("item", "answer"),
    [
        (speed(NAN, NAN, NAN, NAN), "INVALID_PARAM1"),
        (wp(NAN), "INVALID_PARAM1"),
        (wp(z=123456.789), "INVALID_PARAM7"),
    ],
)
def test_ardupilot_rejects_what_it_cannot_store(
    sitl: Endpoint, item: MissionItem, answer: str
) -> None:
    result = upload_one(sitl, Mission((HOME_ITEM, item)), heartbeat_timeout_s=30.0)
    assert not result.ok
    assert f"rejected the mission with {answer} after 2 of 2 items" in result.message


def test_upload_verifies_and_parameters_are_confirmed(sitl: Endpoint) -> None:
    mission = Mission((HOME_ITEM, *(sent for sent, _ in ACCEPTED)))
    parameters = (Parameter("WPNAV_SPEED", 500.0, 1), Parameter("LAND_SPEED", 50.0, 2))
    result = upload_one(sitl, mission, parameters=parameters, heartbeat_timeout_s=30.0)
    assert result.ok, result.message
    assert result.parameters == 2 and result.vehicle == "ArduPilot 4.7.0"
    unknown = upload_one(
        sitl, mission, parameters=(Parameter("NOT_A_PARAM", 1.0, 9),), heartbeat_timeout_s=30.0
    )
    assert not unknown.ok and "parameter NOT_A_PARAM (line 9): no PARAM_VALUE" in unknown.message


def _expect(
    answers: list[tuple[str, int]], answer: tuple[str, int], repeats: set[tuple[str, int]]
) -> None:
    """`answer` came, and nothing else but the vehicle's periodic re-requests `repeats`."""
    assert answer in answers and set(answers) <= {answer} | repeats, answers


def _mission_answers(link: MissionLink, seconds: float) -> list[tuple[str, int]]:
    """(type, seq or MAV_MISSION_RESULT) of the mission messages heard for `seconds`."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = link.receive(deadline - time.monotonic())
        if msg is None:
            continue
        if msg.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            out.append((msg.get_type(), int(msg.seq)))
        elif msg.get_type() == "MISSION_ACK":
            out.append(("MISSION_ACK", int(msg.type)))
    return out


def test_ardupilot_mission_transactions_as_measured(sitl: Endpoint) -> None:
    """Legacy MISSION_REQUEST; a repeated item gets INVALID_SEQUENCE and the upload goes on; a
    repeated MISSION_COUNT restarts at item 0; the last item again after ACCEPTED gets ERROR; a
    read-back while receiving is DENIED; silence is cancelled after about 8 s."""
    items = [HOME_ITEM, wp(), land()]
    link = _link(sitl)
    try:
        mav, target = link.conn.mav, (1, 1)
        deadline = time.monotonic() + 30
        while True:  # right after boot: no answer, or NO_SPACE (its store is not ready)
            mav.mission_count_send(*target, 3, 0)
            answers = _mission_answers(link, 0.5)
            if answers not in ([], [("MISSION_ACK", mavlink.MAV_MISSION_NO_SPACE)]):
                break
            assert time.monotonic() < deadline, f"{answers} for 30 s"
        assert answers == [("MISSION_REQUEST", 0)]
        mav.send(item_message(items[0], 0, *target))
        # ArduCopter repeats its request for the item it waits for every second: such a
        # repeat may fall into any of these windows and is not an answer to what we sent.
        _expect(_mission_answers(link, 0.5), ("MISSION_REQUEST", 1), {("MISSION_REQUEST", 1)})
        mav.send(item_message(items[0], 0, *target))  # item 0 again
        _expect(
            _mission_answers(link, 0.5),
            ("MISSION_ACK", INVALID_SEQUENCE),
            {("MISSION_REQUEST", 1)},
        )
        mav.mission_count_send(*target, 3, 0)  # the COUNT again: back to item 0
        _expect(
            _mission_answers(link, 0.5),
            ("MISSION_REQUEST", 0),
            {("MISSION_REQUEST", 0), ("MISSION_REQUEST", 1)},
        )
        for seq, item in enumerate(items):
            mav.send(item_message(item, seq, *target))
            time.sleep(0.1)
        assert _mission_answers(link, 0.5)[-1] == ("MISSION_ACK", ACCEPTED_RESULT)
        mav.send(item_message(items[2], 2, *target))  # the last item again, after ACCEPTED
        assert _mission_answers(link, 0.5) == [("MISSION_ACK", mavlink.MAV_MISSION_ERROR)]
        mav.mission_count_send(*target, 3, 0)
        assert _mission_answers(link, 0.3) == [("MISSION_REQUEST", 0)]
        mav.mission_request_list_send(*target, 0)  # a read-back while it is receiving
        assert _mission_answers(link, 0.5) == [("MISSION_ACK", mavlink.MAV_MISSION_DENIED)]
        for seq, item in enumerate(items):
            mav.send(item_message(item, seq, *target))
            time.sleep(0.1)
        assert _mission_answers(link, 0.5)[-1] == ("MISSION_ACK", ACCEPTED_RESULT)
        mav.mission_count_send(*target, 3, 0)  # then nothing: ArduPilot asks once a second
        heard = _mission_answers(link, 10.0)
    finally:
        link.close()
    assert heard[-1] == ("MISSION_ACK", CANCELLED)
    assert 6 <= heard.count(("MISSION_REQUEST", 0)) <= 10, heard
