"""Our uploader against our fake vehicles: clean, lossy, NO_SPACE, reboot, signing, CLI."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_missions_fixtures import PAPER, compile_with_missions, endpoints_for
from typer.testing import CliRunner

from showc.cli import app
from showc.compiled.mission import Mission, read_waypoints
from showc.compiled.show import read_compiled
from showc.errors import InputError
from showc.mavlink.fake import FakeFleet, Faults
from showc.mavlink.fleet_file import load_fleet
from showc.mavlink.protocol import (
    ARDUPILOT,
    GENERIC,
    VehicleStorage,
    mission_differences,
    read_signing_key,
)
from showc.mavlink.upload import upload_fleet

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> Path:
    return compile_with_missions(PAPER, tmp_path_factory.mktemp("paper") / "out")


def missions_of(compiled: Path, count: int) -> list:
    return [
        read_waypoints(compiled / "drones" / f"drone_{i + 1:03d}.waypoints") for i in range(count)
    ]


PROFILES = ["ardupilot", "generic"]


def storage_of(profile: str) -> VehicleStorage:
    return ARDUPILOT if profile == "ardupilot" else GENERIC


def holds(stored: tuple, mission: Mission, profile: str) -> bool:
    """The vehicle holds `mission` as its profile stores it (generic: exactly the items)."""
    if profile == "generic":
        return stored == mission.items
    return mission_differences(mission, Mission(stored), storage_of(profile)) == []


@pytest.mark.parametrize("profile", PROFILES)
def test_clean_upload_verifies_every_mission(compiled: Path, profile: str) -> None:
    missions = missions_of(compiled, 16)
    with FakeFleet(16, 0, autopilot=profile, boot_scale=0.0) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
        stored = [fleet.vehicles[i].mission_items() for i in range(16)]
    assert all(r.ok for r in results), [r.message for r in results if not r.ok]
    assert all(holds(s, m, profile) for s, m in zip(stored, missions, strict=True))
    assert all(r.resent == 0 for r in results)
    assert {r.vehicle for r in results} == {
        "ArduPilot 4.7.0" if profile == "ardupilot" else "generic 4.7.0"
    }


@pytest.mark.parametrize("profile", PROFILES)
def test_lossy_duplicating_reordering_links_still_verify(compiled: Path, profile: str) -> None:
    missions = missions_of(compiled, 4)
    faults = Faults(loss=0.2, duplicate=0.2, reorder=0.2, latency_s=0.002, seed=11)
    with FakeFleet(4, 0, faults=faults, autopilot=profile, boot_scale=0.0) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
        stored = [fleet.vehicles[i].mission_items() for i in range(4)]
    assert all(r.ok for r in results), [r.message for r in results if not r.ok]
    assert all(holds(s, m, profile) for s, m in zip(stored, missions, strict=True))
    assert sum(r.resent for r in results) > 0  # the faults really cost retries


def test_a_booting_vehicle_is_waited_for(compiled: Path) -> None:
    """An ArduPilot-like vehicle answers NO_SPACE until its mission store is ready."""
    from showc.mavlink.fake.profiles import ARDUPILOT as ARDUPILOT_PROFILE
    from showc.mavlink.fake.profiles import Boot, with_boot

    missions = missions_of(compiled, 2)
    booting = with_boot(ARDUPILOT_PROFILE, Boot(mission_store_s=1.5))
    with FakeFleet(2, 0, autopilot=booting) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
    assert all(r.ok for r in results), [r.message for r in results]
    assert all(r.attempts >= 3 for r in results), [r.attempts for r in results]
    never = with_boot(ARDUPILOT_PROFILE, Boot(mission_store_s=60.0))
    with FakeFleet(1, 0, autopilot=never) as fleet:
        result = upload_fleet(endpoints_for(fleet), missions[:1], boot_timeout_s=1.0)[0]
    assert not result.ok
    assert "NO_SPACE to MISSION_COUNT (8 items) for 1 s: the vehicle is still booting" in (
        result.message
    )


def test_legacy_mission_request_is_answered(compiled: Path) -> None:
    missions = missions_of(compiled, 2)
    with FakeFleet(
        2, 0, faults=Faults(legacy_requests=True), autopilot="generic", boot_scale=0.0
    ) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
    assert all(r.ok for r in results)


@pytest.mark.parametrize("profile", PROFILES)
def test_no_space_and_reboot_are_reported_per_drone(compiled: Path, profile: str) -> None:
    missions = missions_of(compiled, 4)
    faults = [Faults(), Faults(no_space_after=4), Faults(reboot_after=3, reboot_s=0.6), Faults()]
    with FakeFleet(4, 0, faults=faults, autopilot=profile, boot_scale=0.0) as fleet:
        # drone 3 already holds a mission: a failed upload must leave it intact
        old = missions[0].items
        fleet.vehicles[2].missions[0] = list(old)
        results = upload_fleet(endpoints_for(fleet), missions)
        stored = [fleet.vehicles[i].mission_items() for i in range(4)]
        fired = (fleet.vehicles[1].no_space_fired, fleet.vehicles[2].reboots)
    assert fired == (True, 1)
    assert "NO_SPACE" in results[1].message and "after 5 of" in results[1].message
    assert holds(stored[0], missions[0], profile) and holds(stored[3], missions[3], profile)
    assert stored[1] == ()  # nothing was committed
    if profile == "generic":
        # its telemetry shows the boot clock restart: the upload stops and says why
        assert [r.ok for r in results] == [True, False, False, True]
        assert "rebooted" in results[2].message
        assert stored[2] == old  # the partial upload did not replace the old mission
    else:
        # no telemetry unless asked (as ArduCopter): the silent vehicle's upload is retried
        # whole, and what counts is the read-back, which verifies
        assert [r.ok for r in results] == [True, False, True, True], results[2].message
        assert results[2].attempts >= 3 and holds(stored[2], missions[2], profile)


def test_signed_upload_and_signing_failures(compiled: Path, tmp_path: Path) -> None:
    key_file = tmp_path / "key.txt"
    key_file.write_text("a shared show passphrase\n")
    key = read_signing_key(key_file)
    wrong = read_signing_key(_write(tmp_path / "wrong.hex", "ab" * 32))
    assert len(key) == 32 and len(wrong) == 32 and key != wrong
    missions = missions_of(compiled, 1)
    with FakeFleet(
        1, 0, faults=Faults(signing_key=key), autopilot="ardupilot", boot_scale=0.0, tcp_base_port=0
    ) as fleet:
        ok = upload_fleet(endpoints_for(fleet), missions, signing_key=key)[0]
        fleet.vehicles[0].missions[0] = []
        # Over UDP an unsigned sender never becomes the vehicle's peer (it hears nothing);
        # over TCP the vehicle talks on the connection, so the uploader sees signed messages.
        tcp = [replace(endpoints_for(fleet)[0], connection=f"tcp:127.0.0.1:{fleet.tcp_ports[0]}")]
        unsigned = upload_fleet(tcp, missions)[0]
        wrongly = upload_fleet(tcp, missions, signing_key=wrong)[0]
        assert fleet.vehicles[0].mission_items() == ()
    assert ok.ok, ok.message
    assert not unsigned.ok and "signs its messages and ignores unsigned ones" in unsigned.message
    assert not wrongly.ok and "signing key differs" in wrongly.message


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_cli_upload_table_and_exit_code(compiled: Path) -> None:
    runner = CliRunner()
    base = 23100
    with FakeFleet(
        16,
        base,
        faults=[Faults()] * 15 + [Faults(no_space_after=3)],
        autopilot="generic",
        boot_scale=0.0,
    ):
        result = runner.invoke(app, ["upload", str(compiled), "--base-port", str(base)])
    assert result.exit_code == 7, result.output
    assert "drone_016" in result.output and "NO_SPACE" in result.output
    assert "1 of 16 drones failed" in result.output
    with FakeFleet(16, base, autopilot="ardupilot", boot_scale=0.0):
        result = runner.invoke(app, ["upload", str(compiled), "--base-port", str(base)])
    assert result.exit_code == 0, result.output
    assert "every mission read back as stored on 16 drones" in result.output


def test_cli_upload_with_fleet_file_over_udp_and_tcp(compiled: Path, tmp_path: Path) -> None:
    with FakeFleet(16, 0, tcp_base_port=0, autopilot="ardupilot", boot_scale=0.0) as fleet:
        # even drones over UDP, odd ones over TCP, as a mixed field fleet would be
        links = [
            f"udpout:127.0.0.1:{u}" if i % 2 == 0 else f"tcp:127.0.0.1:{t}"
            for i, (u, t) in enumerate(zip(fleet.ports, fleet.tcp_ports, strict=True))
        ]
        lines = ["showc_fleet: 1", "drones:"] + [
            f"  - {{connection: '{link}', system_id: {i + 1}}}" for i, link in enumerate(links)
        ]
        fleet_file = _write(tmp_path / "fleet.yaml", "\n".join(lines) + "\n")
        result = CliRunner().invoke(app, ["upload", str(compiled), "--fleet", str(fleet_file)])
        stored = [v.mission_items() for v in fleet.vehicles]
    assert result.exit_code == 0, result.output
    missions = missions_of(compiled, 16)
    assert all(holds(s, m, "ardupilot") for s, m in zip(stored, missions, strict=True))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "showc_fleet: 1\ndrones:\n  - {connection: 'udpout:127.0.0.1:1', system_id: 1, colour: red}\n",
            r"fleet\.yaml:3: drones\[0\]\.colour: unknown key",
        ),
        (
            "showc_fleet: 1\ndrones:\n  - {connection: 'carrier-pigeon', system_id: 1}\n",
            r"fleet\.yaml:3: drones\[0\]\.connection: expected udpout",
        ),
        (
            "showc_fleet: 1\ndrones:\n  - {connection: 'udpout:127.0.0.1:1', system_id: 1}\n"
            "  - {connection: 'udpout:127.0.0.1:2', system_id: 1}\n",
            r"fleet\.yaml:4: drones\[1\]\.system_id",
        ),
        (
            "showc_fleet: 1\ndrones:\n  - {connection: 'udpout:127.0.0.1:1', system_id: 300}\n",
            r"fleet\.yaml:3: drones\[0\]\.system_id",
        ),
        ("showc_fleet: 2\ndrones: []\n", r"fleet\.yaml:1: showc_fleet"),
    ],
)
def test_fleet_file_errors_name_line_and_field(tmp_path: Path, text: str, match: str) -> None:
    path = _write(tmp_path / "fleet.yaml", text)
    with pytest.raises(InputError, match=match):
        load_fleet(path)


def test_fleet_file_must_match_the_show(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "fleet.yaml",
        "showc_fleet: 1\ndrones:\n  - {connection: 'tcp:127.0.0.1:5760', system_id: 1}\n",
    )
    with pytest.raises(InputError, match="1 drones listed, the show has 16"):
        load_fleet(path, 16)
    assert load_fleet(path)[0].connection == "tcp:127.0.0.1:5760"


def test_ardupilot_home_at_seq0_is_skipped_and_reported(compiled: Path) -> None:
    from showc import geo
    from showc.mavlink.fake import homes_for_show

    show = read_compiled(compiled)
    homes = homes_for_show(show.origin, show.heading_deg, show.homes_m)[:2]
    moved = geo.ned_to_geodetic(np.array([0.0, 4.0, 0.0]), homes[1])  # drone_002 sits 4 m east
    homes[1] = (float(moved[0]), float(moved[1]), float(moved[2]))
    missions = missions_of(compiled, 2)
    with FakeFleet(2, 0, homes=homes, autopilot="ardupilot", boot_scale=0.0) as fleet:
        results = upload_fleet(endpoints_for(fleet), missions)
        stored = [v.mission_items() for v in fleet.vehicles]
    assert all(r.ok for r in results), [r.message for r in results]
    assert stored[1][0] != missions[1].items[0] and holds(stored[1], missions[1], "ardupilot")
    assert "home" not in results[0].message
    assert "its home is 4.0 m from the planned home" in results[1].message
