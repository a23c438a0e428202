"""The SITL harness without a simulator: the namespace guard, the fleet file, readiness texts.

(The harness against the real binary is sitl_tests/.)"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from typer.testing import CliRunner

from showc.cli import app
from showc.errors import LinkError
from showc.mavlink.fleet_file import load_fleet
from showc.mavlink.sitl import Readiness, SitlFleet, require_loopback_namespace

HOMES = [(47.0, 8.0, 400.0), (47.0001, 8.0, 400.0), (47.0002, 8.0, 400.0)]


def _interfaces(monkeypatch: pytest.MonkeyPatch, names: list[str]) -> None:
    monkeypatch.setattr(socket, "if_nameindex", lambda: list(enumerate(names, 1)))


def test_refuses_outside_a_loopback_only_namespace(monkeypatch, tmp_path: Path) -> None:
    _interfaces(monkeypatch, ["lo", "eth0"])
    with pytest.raises(LinkError, match=r"binds every interface.*eth0"):
        require_loopback_namespace()
    fleet_file = tmp_path / "fleet.yaml"
    result = CliRunner().invoke(
        app,
        ["sitl", str(tmp_path), "--sitl", "/bin/true", "--fleet-file", str(fleet_file)],
    )
    assert result.exit_code == 7
    assert "unshare -rn" in result.output
    assert not fleet_file.exists()


def test_start_checks_the_binary_before_starting_anything(monkeypatch, tmp_path: Path) -> None:
    _interfaces(monkeypatch, ["lo"])
    fleet = SitlFleet(tmp_path / "missing", [], HOMES, tmp_path / "sitl")
    with pytest.raises(LinkError, match="not an executable"):
        fleet.start()
    assert fleet.processes == []


def test_fleet_file_names_each_instance_and_system(tmp_path: Path) -> None:
    fleet = SitlFleet("/bin/true", [], HOMES, tmp_path / "sitl")
    path = tmp_path / "fleet.yaml"
    fleet.write_fleet_file(path)
    endpoints = load_fleet(path, len(HOMES))
    assert [e.connection for e in endpoints] == [
        "tcp:127.0.0.1:5760",
        "tcp:127.0.0.1:5770",
        "tcp:127.0.0.1:5780",
    ]
    assert [e.system_id for e in endpoints] == [1, 2, 3]
    command = fleet.command(2)
    assert command[command.index("-I") + 1] == "2"
    assert command[command.index("--home") + 1] == "47.00020000,8.00000000,400.00,0"
    assert command[command.index("--defaults") + 1].endswith("drone_003/showc.parm")


def test_readiness_names_what_is_missing_and_the_last_prearm_text() -> None:
    state = Readiness("drone_002", home_s=20.0, gps_s=10.0, prearm_s=23.5, system_id=2)
    state.prearm_text = "PreArm: Need Position Estimate"
    state.ekf_flags = 0xA7
    assert not state.ready and state.ready_s is None
    assert state.missing() == (
        "drone_002: no EKF (flags 0xa7); last: 'PreArm: Need Position Estimate'"
    )
    state.ekf_s = 42.0
    assert state.ready and state.ready_s == 42.0


def test_wait_ready_names_a_vehicle_that_is_another_system() -> None:
    """A vehicle answering as system 1 where system 2 was expected (SYSID_THISMAV ignored by
    ArduPilot 4.7) is named at its first HEARTBEAT, not after the whole timeout."""
    from showc.mavlink.fake import FakeFleet
    from showc.mavlink.sitl import wait_ready
    from showc.mavlink.upload import Endpoint

    with FakeFleet(1, 0, tcp_base_port=0) as fleet:
        endpoint = Endpoint(1, "drone_002", f"tcp:127.0.0.1:{fleet.tcp_ports[0]}", 2)
        state = wait_ready(endpoint, 20.0)
    assert state.system_id == 1
    assert not state.ready
