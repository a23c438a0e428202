"""show.mcap read back with the `mcap` package: what Foxglove needs, and the plan exactly."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from foxglove import messages as fm
from test_mcap_support import (
    fake_report,
    log_source,
    paper_show,
    read_back,
    script_show,
    straight_trajectory,
)

from showc.emit.pool import EmitPool
from showc.errors import OutputError
from showc.mcaplog.encode import (
    DRONE_DIAMETER_M,
    drone_entities_bytes,
    drone_poses_bytes,
    name_rows,
)
from showc.mcaplog.writer import write_show_mcap

EPOCH_S = 1_780_000_000.0
NS = 1_000_000_000


@pytest.fixture(scope="module")
def paper_log(tmp_path_factory):
    show = paper_show()
    trajectory = straight_trajectory(show)
    path = tmp_path_factory.mktemp("log") / "show.mcap"
    entry = write_show_mcap(
        log_source(show, trajectory, fake_report()), path, start_epoch_s=EPOCH_S
    )
    return show, trajectory, path, entry, read_back(path)


def _stamp_ns(stamp) -> int:
    return stamp.seconds * NS + stamp.nanos


def _quaternions(back):
    for _, _, tf in back.messages["/tf"]:
        yield tf.rotation
    for _, _, poses in back.messages["/drones/poses"]:
        for pose in poses.poses:
            yield pose.orientation
    for _, _, scene in back.messages["/scene"]:
        for entity in scene.entities:
            for primitive in [*entity.spheres, *entity.cylinders, *entity.lines, *entity.texts]:
                yield primitive.pose.orientation


def test_foxglove_schema_names_and_encodings(paper_log):
    *_, back = paper_log
    assert back.schemas["/tf"] == "foxglove.FrameTransform"
    assert back.schemas["/scene"] == "foxglove.SceneUpdate"
    assert back.schemas["/drones/poses"] == "foxglove.PosesInFrame"
    for topic in ("/tf", "/scene", "/drones/poses"):
        assert back.encodings[topic] == "protobuf"
    for topic in ("/drones/state", "/planner/stats", "/verify"):
        assert back.encodings[topic] == "json"
        assert back.schemas[topic].startswith("showc.")
    assert back.compression == {"zstd"}


def test_every_frame_reaches_the_one_root(paper_log):
    *_, back = paper_log
    parent = {}
    for _, _, tf in back.messages["/tf"]:
        parent[tf.child_frame_id] = tf.parent_frame_id
    used = set(parent) | set(parent.values())
    for _, _, scene in back.messages["/scene"]:
        used |= {entity.frame_id for entity in scene.entities}
    for _, _, poses in back.messages["/drones/poses"]:
        used.add(poses.frame_id)
    roots = set()
    for frame in used:
        seen = {frame}
        while frame in parent:
            frame = parent[frame]
            assert frame not in seen, "cycle in the frame tree"
            seen.add(frame)
        roots.add(frame)
    assert roots == {"world"}
    assert "" not in used


def test_colours_within_0_1_and_quaternions_unit(paper_log):
    *_, back = paper_log
    colours = []
    for _, _, scene in back.messages["/scene"]:
        for entity in scene.entities:
            for primitive in [*entity.spheres, *entity.cylinders, *entity.lines, *entity.texts]:
                c = primitive.color
                colours.append((c.r, c.g, c.b, c.a))
    colours = np.array(colours)
    assert len(colours) > 0 and colours.min() >= 0.0 and colours.max() <= 1.0
    norms = [math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2) for q in _quaternions(back)]
    assert len(norms) > 1000
    assert np.allclose(norms, 1.0, atol=1e-12)


def test_log_time_publish_time_and_timestamps_agree_and_never_decrease(paper_log):
    *_, back = paper_log
    assert np.all(np.diff(back.log_times) >= 0)
    assert back.log_times[0] == int(EPOCH_S) * NS
    for topic, rows in back.messages.items():
        for log_time, publish_time, message in rows:
            assert log_time == publish_time, topic
            if topic == "/tf" or topic == "/drones/poses":
                assert _stamp_ns(message.timestamp) == log_time
            elif topic == "/scene":
                assert {_stamp_ns(e.timestamp) for e in message.entities} == {log_time}
            else:
                stamp = message["timestamp"]
                assert stamp["sec"] * NS + stamp["nsec"] == log_time, topic


def test_one_scene_per_tick_with_one_sphere_entity_per_drone(paper_log):
    show, trajectory, _, entry, back = paper_log
    ticks = len(trajectory.times_s)  # 10 Hz over a 0.1 s trajectory: one tick per sample
    assert entry["mcap"]["ticks"] == ticks
    for topic in ("/tf", "/scene", "/drones/poses", "/drones/state", "/verify"):
        assert len(back.messages[topic]) == ticks, topic
    names = {f"drone_{i + 1:03d}" for i in range(show.n_drones)}
    for _, _, scene in back.messages["/scene"]:
        drones = [e for e in scene.entities if e.id.startswith("drone_")]
        assert {e.id for e in drones} == names and len(drones) == show.n_drones
        assert all(len(e.spheres) == 1 for e in drones)
        others = {e.id for e in scene.entities} - names
        assert others == {"no_fly_zones", "formation"}
    zones = next(e for e in back.messages["/scene"][0][2].entities if e.id == "no_fly_zones")
    assert [(c.pose.position.x, c.pose.position.y) for c in zones.cylinders] == [
        (-7.0, 4.0),
        (7.0, -4.0),
    ]
    assert [c.size.x for c in zones.cylinders] == [2.0, 2.0]


def test_positions_colours_and_state_equal_the_trajectory(paper_log):
    show, trajectory, _, _, back = paper_log
    for k, (_, _, scene) in enumerate(back.messages["/scene"]):
        spheres = {e.id: e.spheres[0] for e in scene.entities if e.id.startswith("drone_")}
        for i in range(show.n_drones):
            s = spheres[f"drone_{i + 1:03d}"]
            p = (s.pose.position.x, s.pose.position.y, s.pose.position.z)
            assert np.allclose(p, trajectory.positions_m[i, k], atol=1e-9, rtol=0)
            assert np.allclose((s.color.r, s.color.g, s.color.b), trajectory.colors_rgb[i, k])
    for k, (_, _, poses) in enumerate(back.messages["/drones/poses"]):
        flat = np.array([(q.position.x, q.position.y, q.position.z) for q in poses.poses])
        assert np.allclose(flat, trajectory.positions_m[:, k], atol=1e-9, rtol=0)
    for k, (_, _, state) in enumerate(back.messages["/drones/state"]):
        assert np.allclose(state["position_m"], trajectory.positions_m[:, k], atol=1e-9, rtol=0)
        assert np.allclose(
            state["velocity_mps"], trajectory.velocities_mps[:, k], atol=1e-9, rtol=0
        )
        assert np.allclose(
            state["acceleration_mps2"], trajectory.accel_rows()[:, k], atol=1e-9, rtol=0
        )
        assert np.allclose(state["color_rgb"], trajectory.colors_rgb[:, k])


def test_positions_between_samples_follow_the_exact_zoh_path(tmp_path):
    show = paper_show()
    trajectory = straight_trajectory(show, transition_s=5.0, hold_s=0.3)
    path = tmp_path / "show.mcap"
    entry = write_show_mcap(
        log_source(show, trajectory, {}), path, log_rate_hz=3.0, start_epoch_s=EPOCH_S
    )
    back = read_back(path)
    ticks = [
        (log_time - int(EPOCH_S) * NS) / NS for log_time, _, _ in back.messages["/drones/poses"]
    ]
    # 0, 1/3, ..., 5.0 and the show's end at 5.3 s.
    assert entry["mcap"]["ticks"] == len(ticks) == 17
    assert ticks[-1] == pytest.approx(5.3)
    for t, (_, _, poses) in zip(ticks, back.messages["/drones/poses"], strict=True):
        expected, _ = trajectory.state_at(t)
        flat = np.array([(q.position.x, q.position.y, q.position.z) for q in poses.poses])
        assert np.allclose(flat, expected, atol=1e-6, rtol=0)


def test_the_script_is_attached_and_the_metadata_explains_the_log(paper_log):
    show, _, _, entry, back = paper_log
    media_type, data = back.attachments["show.yaml"]
    assert media_type == "application/yaml"
    assert data == show.script_text.encode("utf-8") == Path(show.script_path).read_bytes()
    assert "report.json" in back.attachments
    meta = back.metadata["showc"]
    assert meta["show_name"] == show.name
    assert float(meta["origin_latitude_deg"]) == show.latitude_deg
    assert float(meta["heading_deg"]) == show.heading_deg
    assert float(meta["safety_distance_m"]) == show.safety_distance_m
    assert meta["showc_version"]
    assert int(meta["drones"]) == show.n_drones
    assert back.metadata["verification"]["passed"] == "true"
    assert entry["mcap"]["file"] == "show.mcap"
    assert entry["mcap"]["messages"] == sum(len(rows) for rows in back.messages.values())
    assert entry["mcap"]["bytes"] > 0


def test_planner_stats_follow_the_report_and_verify_flags_close_pairs(paper_log):
    *_, back = paper_log
    stats = [m for _, _, m in back.messages["/planner/stats"]]
    assert [s["iteration"] for s in stats] == [0, 1, 2, 3]  # 0: the initial guess
    assert [s["cost"] for s in stats] == [20.0, 12.5, 8.25, 8.0]
    assert [s["solve_s"] for s in stats] == [None, 0.02, 0.015, 0.011]
    assert [s["trust_radius_m"] for s in stats] == [None, 2.0, None, None]
    assert [s["status"] for s in stats] == [None, "Solved", "Solved", "Solved"]
    assert {s["label"] for s in stats} == {"grid -> circle"}
    verify = [m for _, _, m in back.messages["/verify"]]
    # The start is the 3.2 m grid; the straight lines (not planned) bring drones closer.
    assert verify[0]["min_separation_m"] == pytest.approx(3.2)
    assert verify[0]["violations"] == []
    assert min(v["min_separation_m"] for v in verify) < 3.0
    assert any("less than the safety distance" in text for v in verify for text in v["violations"])


def test_start_time_gives_a_deterministic_log_on_its_epoch(tmp_path):
    show = script_show(tmp_path, start_time="2026-07-01T21:30:00")
    trajectory = straight_trajectory(show, transition_s=2.0, hold_s=0.0)
    first, second = tmp_path / "a.mcap", tmp_path / "b.mcap"
    entry = write_show_mcap(log_source(show, trajectory, fake_report()), first)
    write_show_mcap(log_source(show, trajectory, fake_report()), second)
    assert first.read_bytes() == second.read_bytes()
    back = read_back(first)
    start_ns = int(datetime(2026, 7, 1, 21, 30, tzinfo=UTC).timestamp()) * NS
    assert back.log_times[0] == start_ns
    assert entry["mcap"]["time_base"] == "show.start_time"
    assert back.metadata["time"]["time_base"] == "show.start_time"
    scene = back.messages["/scene"][0][2]
    assert {e.id for e in scene.entities} >= {"no_fly_zones", "geofence", "formation"}
    fence = next(e for e in scene.entities if e.id == "geofence")
    heights = {p.z for line in fence.lines for p in line.points}
    assert heights == {0.0, 55.0}


def test_heading_rotates_the_show_frame_in_the_world(tmp_path):
    show = script_show(tmp_path, heading_deg=30.0)
    trajectory = straight_trajectory(show, transition_s=2.0, hold_s=0.0)
    path = tmp_path / "show.mcap"
    write_show_mcap(log_source(show, trajectory, {}), path, start_epoch_s=EPOCH_S)
    tf = read_back(path).messages["/tf"][0][2]
    q = tf.rotation
    # Rotate show +x by the frame transform: it must point at the bearing 30 degrees.
    x_axis = np.array(
        [1 - 2 * (q.y**2 + q.z**2), 2 * (q.x * q.y + q.w * q.z), 2 * (q.x * q.z - q.w * q.y)]
    )
    h = math.radians(30.0)
    assert np.allclose(x_axis, [math.sin(h), math.cos(h), 0.0], atol=1e-12)


def test_bad_rate_and_unwritable_path_are_output_errors_and_leave_nothing(tmp_path):
    show = paper_show()
    trajectory = straight_trajectory(show)
    with pytest.raises(OutputError, match="log rate"):
        write_show_mcap(log_source(show, trajectory, {}), tmp_path / "show.mcap", log_rate_hz=0.0)
    with pytest.raises(OutputError, match="missing"):
        write_show_mcap(log_source(show, trajectory, {}), tmp_path / "missing" / "show.mcap")
    assert list(tmp_path.iterdir()) == []


def test_planner_stats_land_at_the_start_of_the_segment_they_planned():
    from showc.compiled.show import _transitions
    from showc.mcaplog.logfile import log_ticks
    from showc.mcaplog.planner import planner_messages
    from showc.trajectory import Segment

    # Segments over samples 0.1 s apart: they start at 0, 6, 14, 17, 27 and 40 s.
    times = np.arange(451) * 0.1
    segments = (
        Segment("takeoff", 0, 60, "homes", "takeoff"),
        Segment("transition", 60, 140, "takeoff", "a"),
        Segment("hold", 140, 170, "a", "a"),
        Segment("transition", 170, 270, "a", "b"),
        Segment("landing", 270, 400, "b", "above homes"),
        Segment("descent", 400, 450, "above homes", "homes"),
    )
    report = {
        "transitions": [
            {"from": "takeoff", "to": "a", "scp_iterations": 0, "cost": [5.0]},
            {
                "from": "a",
                "to": "b",
                "scp_iterations": 2,
                "cost": [3.0, 2.0, 1.0],
                "solver_status": "Solved",
            },
            {"from": "b", "to": "homes", "scp_iterations": 1, "cost": [4.0, 3.5]},
            "not a transition",
        ]
    }
    ticks = log_ticks(45.0, 10.0)
    messages = planner_messages(segments, times, _transitions(report["transitions"]), ticks)
    by_time = {
        round(float(ticks[k]), 6): [(m["label"], m["iteration"]) for m in rows]
        for k, rows in messages.items()
    }
    assert by_time == {
        6.0: [("takeoff -> a", 0)],
        17.0: [("a -> b", 0), ("a -> b", 1), ("a -> b", 2)],
        27.0: [("b -> homes", 0), ("b -> homes", 1)],
    }
    assert planner_messages(segments, times, _transitions(None), ticks) == {}
    # Without segments or a count: one row per cost entry, the other figures null.
    unknown = dict.fromkeys(
        ("objective", "trust_radius_m", "solve_s", "build_s", "ip_iterations", "status")
    )
    rows = [
        {
            "transition": 0,
            "label": "0",
            "iteration": j,
            "iterations": 2,
            "cost": float(j),
            **unknown,
        }
        for j in (1, 2)
    ]
    only_costs = _transitions([{"cost": [1.0, 2.0]}])
    assert planner_messages((), times, only_costs, ticks) == {0: rows}


def _sdk_poses(ns: int, positions: np.ndarray) -> bytes:
    identity = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    poses = [
        fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=identity) for x, y, z in positions
    ]
    stamp = fm.Timestamp(ns // NS, ns % NS)
    return fm.PosesInFrame(timestamp=stamp, frame_id="show", poses=poses).encode()


def _sdk_drone_entities(ns: int, positions: np.ndarray, colours: np.ndarray, names) -> bytes:
    identity = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    size = fm.Vector3(x=DRONE_DIAMETER_M, y=DRONE_DIAMETER_M, z=DRONE_DIAMETER_M)
    stamp = fm.Timestamp(ns // NS, ns % NS)
    entities = [
        fm.SceneEntity(
            timestamp=stamp,
            frame_id="show",
            id=name,
            spheres=[
                fm.SpherePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=p[0], y=p[1], z=p[2]), orientation=identity),
                    size=size,
                    color=fm.Color(r=c[0], g=c[1], b=c[2], a=1.0),
                )
            ],
        )
        for name, p, c in zip(names, positions.tolist(), colours.tolist(), strict=True)
    ]
    return fm.SceneUpdate(entities=entities).encode()


@pytest.mark.parametrize("ns", [0, 5, 3 * NS, 1_780_000_000 * NS + 123_456_789])
def test_encoded_drone_messages_are_the_sdk_encoding(ns: int) -> None:
    rng = np.random.default_rng(ns % 1000)
    count = 40
    positions = rng.normal(0.0, 30.0, (count, 3))
    colours = rng.uniform(0.0, 1.0, (count, 3))
    # Zeros (and -0.0) are left out of proto3 messages: some coordinates and channels, and
    # one drone at the origin in black.
    positions[rng.uniform(size=(count, 3)) < 0.3] = 0.0
    positions[3] = [-0.0, 0.0, -0.0]
    colours[rng.uniform(size=(count, 3)) < 0.3] = 0.0
    colours[3] = 0.0
    names = [f"drone_{i:03d}" for i in range(990, 990 + count)]  # 9 and 10 characters
    expected = _sdk_drone_entities(ns, positions, colours, names)
    assert drone_entities_bytes(ns, positions, colours, name_rows(names)) == expected
    assert drone_poses_bytes(ns, positions) == _sdk_poses(ns, positions)
    assert drone_poses_bytes(ns, positions[:0]) == _sdk_poses(ns, positions[:0])


def test_the_log_is_the_same_in_blocks_and_on_a_pool(tmp_path, monkeypatch):
    show = script_show(tmp_path, drones=6, start_time="2026-07-01T21:30:00")
    trajectory = straight_trajectory(show, transition_s=3.0, hold_s=1.0)
    whole = tmp_path / "whole.mcap"
    write_show_mcap(log_source(show, trajectory, fake_report()), whole)
    monkeypatch.setattr("showc.mcaplog.scene.BLOCK_DRONE_TICKS", 6 * 7)  # blocks of 7 ticks
    for workers in (1, 2):
        path = tmp_path / f"blocks_{workers}.mcap"
        with EmitPool(show, workers, min_pool_values=0) as pool:
            write_show_mcap(log_source(show, trajectory, fake_report()), path, pool=pool)
        assert path.read_bytes() == whole.read_bytes()
