"""Flight logs: telemetry beside the plan, read back independently and by showc's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_mcap_support import fake_report, paper_show, read_back, straight_trajectory

from showc import __version__
from showc.compiled.show import CompiledShow, compiled_from_documents
from showc.emit.compiled import show_metadata
from showc.errors import OutputError
from showc.flown import deviation_from_plan, min_flown_separation
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.reader import read_log
from showc.telemetry import FlownTelemetry, TelemetrySample

START_EPOCH_S = 1_790_000_000.25
NS = 1_000_000_000


def make_compiled(folder: Path) -> CompiledShow:
    show = paper_show()
    trajectory = straight_trajectory(show)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "show.yaml").write_text(show.script_text, encoding="utf-8")
    return compiled_from_documents(
        folder, show_metadata(show, trajectory, __version__), fake_report(), trajectory
    )


def fly(
    compiled: CompiledShow, *, drones: int = 16, rate_hz: float = 4.0, seed: int = 0
) -> FlownTelemetry:
    """Telemetry that follows the plan with noise, each drone on its own clock phase, starting
    before the show (on the pad) and ending after it."""
    rng = np.random.default_rng(seed)
    telemetry = FlownTelemetry(start_epoch_s=START_EPOCH_S, drones=compiled.trajectory.n_drones)
    for t in np.arange(-0.5, compiled.trajectory.duration_s + 0.75, 1.0 / rate_hz):
        for i in range(drones):
            t_i = float(t + 0.013 * i)
            p, v = compiled.trajectory.state_at(t_i)
            telemetry.add(
                TelemetrySample(
                    i,
                    t_i,
                    p[i] + rng.normal(scale=0.05, size=3),
                    v[i],
                    np.array([0.01, -0.02, 1.5]),
                    "GUIDED" if t_i >= 0 else "STANDBY",
                    t_i >= 0,
                    0.97,
                )
            )
    return telemetry


@pytest.fixture()
def flight(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    telemetry = fly(compiled)
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    return compiled, telemetry, path


def test_telemetry_topics_hold_every_report(flight):
    compiled, telemetry, path = flight
    back = read_back(path)
    assert np.all(np.diff(back.log_times) >= 0)
    for i in range(16):
        topic = f"/telemetry/drone_{i + 1:03d}"
        assert back.schemas[topic] == "showc.Telemetry" and back.encodings[topic] == "json"
        rows = back.messages[topic]
        expected = sorted((s for s in telemetry.samples if s.drone == i), key=lambda s: s.t_s)
        assert len(rows) == len(expected)
        for (log_time, publish_time, payload), sample in zip(rows, expected, strict=True):
            assert log_time == publish_time == round(START_EPOCH_S * NS) + round(sample.t_s * NS)
            assert payload["t_s"] == sample.t_s and payload["drone"] == i
            assert payload["position_m"] == sample.position_m.tolist()
            assert payload["mode"] == sample.mode and payload["armed"] == sample.armed
            assert payload["link_quality"] == pytest.approx(0.97)
    # The plan is logged at the trajectory's samples, on the flight clock.
    assert len(back.messages["/scene"]) == len(compiled.trajectory.times_s)
    assert back.messages["/scene"][0][0] == round(START_EPOCH_S * NS)
    assert back.schemas["/flown/scene"] == "foxglove.SceneUpdate"
    assert back.attachments["show.yaml"][1] == (compiled.folder / "show.yaml").read_bytes()


def test_flown_scene_puts_a_sphere_where_each_drone_was(flight):
    compiled, telemetry, path = flight
    back = read_back(path)
    k = 20  # t = 2.0 s
    t = compiled.trajectory.times_s[k]
    scene = back.messages["/flown/scene"][k][2]
    assert len(scene.entities) == 16
    for entity in scene.entities:
        drone = int(entity.id.removeprefix("flown_")) - 1
        times, flown = telemetry.track(drone)
        expected = [np.interp(t, times, flown[:, axis]) for axis in range(3)]
        p = entity.spheres[0].pose.position
        assert np.allclose((p.x, p.y, p.z), expected, atol=1e-12)


def test_every_flown_scene_tick_names_every_drone(tmp_path):
    """A drone not reporting at a tick is deleted there, not left frozen in a viewer: each tick
    carries a sphere or a deletion for every drone that ever reported (lifetime 0 means
    forever in Foxglove, so a sphere simply left out stays where it was)."""
    compiled = make_compiled(tmp_path / "out")
    full = fly(compiled, drones=4)
    telemetry = FlownTelemetry(start_epoch_s=full.start_epoch_s, drones=16)
    for s in full.samples:  # drone 2 reports only from 1 s to 3 s, drone 3 stops at 2 s
        if (s.drone == 2 and not 1.0 <= s.t_s <= 3.0) or (s.drone == 3 and s.t_s > 2.0):
            continue
        telemetry.add(s)
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    back = read_back(path)
    ticks = compiled.trajectory.times_s
    scenes = back.messages["/flown/scene"]
    assert len(scenes) == len(ticks)
    spans = {d: (t[0], t[-1]) for d, (t, _) in telemetry.tracks().items()}
    for t, (_log, _pub, scene) in zip(ticks, scenes, strict=True):
        shown = {int(e.id.removeprefix("flown_")) - 1 for e in scene.entities}
        deleted = {int(d.id.removeprefix("flown_")) - 1 for d in scene.deletions}
        assert shown | deleted == set(spans) and not shown & deleted, t
        for drone, (first, last) in spans.items():
            assert (drone in shown) == (first <= t <= last), (drone, t)
    assert all(d.type == 0 for _l, _p, scene in scenes for d in scene.deletions)  # MATCHING_ID


def test_flown_deviation_per_tick_is_flown_minus_planned(flight):
    compiled, telemetry, path = flight
    back = read_back(path)
    rows = back.messages["/flown/deviation"]
    assert back.schemas["/flown/deviation"] == "showc.FlownDeviation"
    assert len(rows) == len(compiled.trajectory.times_s)
    k = 20
    deviation = rows[k][2]["deviation_m"]
    for drone in range(16):
        times, flown = telemetry.track(drone)
        at = [np.interp(compiled.trajectory.times_s[k], times, flown[:, axis]) for axis in range(3)]
        assert deviation[drone] == pytest.approx(
            np.linalg.norm(at - compiled.trajectory.positions_m[drone, k])
        )
    assert rows[k][2]["max_deviation_m"] == pytest.approx(max(deviation))
    assert rows[k][2]["worst_drone"] == f"drone_{int(np.argmax(deviation)) + 1:03d}"


def test_reader_rebuilds_plan_and_telemetry_so_deviation_agrees_exactly(flight):
    compiled, telemetry, path = flight
    log = read_log(path)
    assert log.telemetry is not None
    assert log.start_epoch_ns == round(START_EPOCH_S * NS)
    assert np.array_equal(log.planned.positions_m, compiled.trajectory.positions_m)
    assert np.array_equal(log.planned.accelerations_mps2, compiled.trajectory.accelerations_mps2)
    assert len(log.telemetry.samples) == len(telemetry.samples)
    assert deviation_from_plan(log.planned, log.telemetry) == deviation_from_plan(
        compiled.trajectory, telemetry
    )
    assert min_flown_separation(log.telemetry) == min_flown_separation(telemetry)
    assert log.compiled.name == compiled.name and log.compiled.verification.passed is True


def test_unmeasured_link_quality_survives_the_round_trip(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    telemetry = FlownTelemetry(start_epoch_s=START_EPOCH_S, drones=16)
    telemetry.add(
        TelemetrySample(0, 0.5, np.zeros(3), np.zeros(3), np.zeros(3), "", False, float("nan"))
    )
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, telemetry)
    assert read_back(path).messages["/telemetry/drone_001"][0][2]["link_quality"] is None
    log = read_log(path)
    assert log.telemetry is not None and np.isnan(log.telemetry.samples[0].link_quality)


def test_drones_that_never_reported_get_no_topic(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    path = tmp_path / "flight.mcap"
    write_flight_log(path, compiled, fly(compiled, drones=5))
    log = read_log(path)
    telemetry_topics = [t.topic for t in log.topics if t.topic.startswith("/telemetry/")]
    assert telemetry_topics == [f"/telemetry/drone_{i:03d}" for i in range(1, 6)]
    assert log.telemetry is not None and log.telemetry.drones == 16


def test_unwritable_flight_log_is_an_output_error(tmp_path):
    compiled = make_compiled(tmp_path / "out")
    with pytest.raises(OutputError, match=r"flight\.mcap"):
        write_flight_log(tmp_path / "missing" / "flight.mcap", compiled, fly(compiled, drones=2))
