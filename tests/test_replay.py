"""`showc replay` received by a pymavlink listener on 127.0.0.1: ids, counts, timing, values."""

from __future__ import annotations

import collections
import itertools
import socket
import threading
import time

import numpy as np
import pymap3d
import pytest
from test_inspect import bad_files
from test_mcap_flight import fly, make_compiled
from test_mcap_support import fake_report, log_source, paper_show, script_show, straight_trajectory
from typer.testing import CliRunner

from showc.cli import app
from showc.commands.logs import replay_streams
from showc.errors import LogError
from showc.mavlink import mavutil
from showc.mavlink.replay import open_link, replay
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.reader import read_log
from showc.mcaplog.writer import write_show_mcap

runner = CliRunner()
STATE_TYPES = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE")


class Listener:
    """A ground station stand-in: records (system id, component id, type, arrival, message)."""

    def __init__(self, port: int) -> None:
        self.link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        # Room for a whole replay, so that a busy machine delays messages rather than drops them.
        self.link.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        self.received: list[tuple[int, int, str, float, object]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            message = self.link.recv_match(blocking=True, timeout=0.1)
            if message is not None and message.get_type() != "BAD_DATA":
                self.received.append(
                    (
                        message.get_srcSystem(),
                        message.get_srcComponent(),
                        message.get_type(),
                        time.monotonic(),
                        message,
                    )
                )

    def close(self, settle_s: float = 0.3) -> None:
        time.sleep(settle_s)  # the last datagrams are still in the socket
        self._stop.set()
        self._thread.join(timeout=5)
        self.link.close()

    def count(self) -> collections.Counter:
        return collections.Counter((sysid, kind) for sysid, _, kind, _, _ in self.received)

    def messages(self, sysid: int, kind: str) -> list:
        return [m for s, _, k, _, m in self.received if s == sysid and k == kind]


@pytest.fixture(scope="module")
def show_log(tmp_path_factory):
    show = paper_show()
    trajectory = straight_trajectory(show, transition_s=5.0, hold_s=5.0)  # 10 s, 101 samples
    path = tmp_path_factory.mktemp("replay") / "show.mcap"
    write_show_mcap(log_source(show, trajectory, fake_report()), path, start_epoch_s=1.8e9)
    return show, trajectory, path


def test_every_drone_streams_under_its_own_system_id_in_time(show_log):
    show, trajectory, path = show_log
    listener = Listener(15101)
    try:
        result = runner.invoke(
            app, ["replay", str(path), "--to", "udpout:127.0.0.1:15101", "--rate", "10"]
        )
    finally:
        listener.close()
    assert result.exit_code == 0, result.output
    counts = listener.count()
    samples = len(trajectory.times_s)
    assert {sysid for sysid, _ in counts} == set(range(1, show.n_drones + 1))
    assert {comp for _, comp, _, _, _ in listener.received} == {1}
    for sysid in range(1, show.n_drones + 1):
        for kind in STATE_TYPES:
            assert abs(counts[(sysid, kind)] - samples) <= 0.02 * samples, (
                sysid,
                kind,
                counts[(sysid, kind)],
            )
        assert counts[(sysid, "HEARTBEAT")] >= 1
    # Pacing: wall-clock arrival against log time has slope 1 / rate (a least-squares fit over
    # every message does not hang on one late datagram, as max - min arrival did: one 150 ms
    # late failed CI). Tolerant of a loaded machine: this tells a paced stream from a burst or
    # a real-time one; bench/ measures the accuracy.
    rows = [
        (m.time_boot_ms / 1000, t)
        for _, _, kind, t, m in listener.received
        if kind == "GLOBAL_POSITION_INT"
    ]
    log_s, arrival_s = np.array(rows).T
    slope = np.polyfit(log_s, arrival_s, 1)[0]
    # 0.1 s of wall clock per log second; a burst has slope ~0, a real-time stream 1 (a
    # loaded CI machine ran it 33 % slow once: the accuracy is bench/'s, not this test's)
    assert 0.05 <= slope <= 0.3, slope


def test_replayed_values_are_the_plan_in_global_and_home_ned_frames(show_log):
    show, trajectory, path = show_log
    listener = Listener(15102)
    try:
        result = runner.invoke(
            app,
            [
                "replay",
                str(path),
                "--to",
                "udpout:127.0.0.1:15102",
                "--rate",
                "20",
                "--drones",
                "3",
            ],
        )
    finally:
        listener.close()
    assert result.exit_code == 0, result.output
    assert {sysid for sysid, *_ in listener.received} == {3}
    globals_ = listener.messages(3, "GLOBAL_POSITION_INT")
    locals_ = listener.messages(3, "LOCAL_POSITION_NED")
    assert len(globals_) == len(locals_) == len(trajectory.times_s)
    k = 30
    p = trajectory.positions_m[2, k]  # heading 90: show frame = ENU
    lat, lon, alt = pymap3d.enu2geodetic(
        p[0], p[1], p[2], show.latitude_deg, show.longitude_deg, show.altitude_amsl_m
    )
    g = globals_[k]
    assert abs(g.lat - lat * 1e7) <= 1 and abs(g.lon - lon * 1e7) <= 1
    assert abs(g.alt - alt * 1000) <= 1
    assert g.time_boot_ms == round(trajectory.times_s[k] * 1000)
    home = show.homes_m[2]
    hlat, hlon, halt = pymap3d.enu2geodetic(
        home[0], home[1], home[2], show.latitude_deg, show.longitude_deg, show.altitude_amsl_m
    )
    north, east, down = pymap3d.geodetic2ned(lat, lon, alt, hlat, hlon, halt)
    q = locals_[k]
    assert np.allclose((q.x, q.y, q.z), (north, east, down), atol=1e-3)
    v = trajectory.velocities_mps[2, k]
    assert np.allclose((q.vx, q.vy, q.vz), (v[1], v[0], -v[2]), atol=1e-3)
    assert abs(g.relative_alt - 1000 * p[2]) <= 2


def test_flight_log_replays_telemetry_for_chosen_drones_and_window(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    telemetry = fly(compiled, rate_hz=10.0)
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    listener = Listener(15103)
    try:
        result = runner.invoke(
            app,
            [
                "replay",
                str(path),
                "--to",
                "udpout:127.0.0.1:15103",
                "--rate",
                "10",
                "--drones",
                "2,5-6",
                "--start",
                "1",
                "--end",
                "3",
            ],
        )
    finally:
        listener.close()
    assert result.exit_code == 0, result.output
    counts = listener.count()
    assert {sysid for sysid, _ in counts} == {2, 5, 6}
    for sysid in (2, 5, 6):
        expected = sum(1 for s in telemetry.samples if s.drone == sysid - 1 and 1 <= s.t_s <= 3)
        assert counts[(sysid, "ATTITUDE")] == expected
        attitude = listener.messages(sysid, "ATTITUDE")[0]
        assert (attitude.roll, attitude.pitch, attitude.yaw) == pytest.approx(
            (0.01, -0.02, 1.5), abs=1e-6
        )
        heartbeat = listener.messages(sysid, "HEARTBEAT")[0]
        assert heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_loop_starts_over_until_stopped(show_log):
    *_, path = show_log
    log = read_log(path)
    chosen = replay_streams(log, drones=[0], start_s=0.0, end_s=1.0)
    listener = Listener(15104)
    link = open_link("udpout:127.0.0.1:15104")
    stop = threading.Event()
    outcome = {}
    worker = threading.Thread(
        target=lambda: outcome.update(stats=replay(chosen, link, rate=10.0, loop=True, stop=stop))
    )
    worker.start()
    time.sleep(0.45)  # a pass is 0.1 s of wall time
    stop.set()
    worker.join(timeout=5)
    link.close()
    listener.close()
    assert not worker.is_alive()
    stats = outcome["stats"]
    assert stats.loops >= 2
    boot_times = [m.time_boot_ms for m in listener.messages(1, "ATTITUDE")]
    assert len(boot_times) >= 2 * 11
    assert all(b > a for a, b in itertools.pairwise(boot_times))


def test_replay_refuses_bad_logs_and_sends_nothing(show_log, tmp_path):
    _, _, path = show_log
    listener = Listener(15105)
    try:
        for name, bad in bad_files(tmp_path, path):
            result = runner.invoke(app, ["replay", str(bad), "--to", "udpout:127.0.0.1:15105"])
            assert result.exit_code == 8, (name, result.output)
            assert "error:" in result.output and "Traceback" not in result.output, name
    finally:
        listener.close(settle_s=0.1)
    assert listener.received == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--source", "telemetry"], "holds no telemetry"),
        (["--drones", "17"], "outside the log's drones 1 to 16"),
        (["--drones", "x"], "not a drone number"),
        (["--start", "3", "--end", "2"], "before --start"),
        (["--start", "20"], "nothing to replay"),
        (["--rate", "0"], "positive"),
        (["--source", "both"], "auto, telemetry or plan"),
    ],
)
def test_replay_options_are_checked(show_log, args, message):
    _, _, path = show_log
    result = runner.invoke(app, ["replay", str(path), "--to", "udpout:127.0.0.1:15106", *args])
    assert result.exit_code == 8, result.output
    assert message in result.output.replace("\n", " ")


def test_more_drones_than_system_ids_is_refused_with_a_hint(tmp_path):
    show = script_show(tmp_path, drones=255)
    path = tmp_path / "show.mcap"
    write_show_mcap(
        log_source(show, straight_trajectory(show, transition_s=2.0, hold_s=0.0), {}), path
    )
    log = read_log(path)
    with pytest.raises(LogError, match="system ids end at 254") as refused:
        replay_streams(log)
    assert "--drones 1-254" in refused.value.format_message()
    assert len(replay_streams(log, drones=list(range(200, 254)))) == 54
