"""Shows, trajectories and an independent MCAP reader for the log tests (and a check of them).

The reader here uses the `mcap` package with mcap-protobuf-support's decoder, never showc's own
log code, so that the tests do not read the writer's files with the writer's assumptions.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from showc import __version__
from showc.compiled.show import compiled_from_documents
from showc.emit.compiled import json_text, show_metadata
from showc.mcaplog.scene import LogSource
from showc.script_file import load_show
from showc.show.model import Show
from showc.trajectory import Segment, ShowTrajectory, integrate_zoh

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "shows" / "paper_grid_to_circle.yaml"


def paper_show() -> Show:
    return load_show(PAPER)


def script_show(
    tmp_path: Path,
    extra: str = "",
    *,
    drones: int = 4,
    start_time: str | None = None,
    heading_deg: float = 90.0,
) -> Show:
    """A small show written to tmp_path: a line of drones moving to a wider line, one zone."""
    start = f"  start_time: '{start_time}'\n" if start_time else ""
    reach = max(50.0, 4.0 * drones)  # the geofence's half-width holds every home and slot
    text = f"""showc: 1
show:
  name: "log test"
  origin: {{latitude_deg: 47.397742, longitude_deg: 8.545594, altitude_amsl_m: 488.0}}
  heading_deg: {heading_deg}
{start}fleet:
  drones: {drones}
  homes:
    points_m: {[[4.0 * i, 0.0] for i in range(drones)]}
  limits: {{max_speed_xy_mps: 8.0, max_speed_up_mps: 3.0, max_speed_down_mps: 2.0,
            max_accel_mps2: 6.0, min_altitude_m: 2.0, max_altitude_m: 60.0}}
  safety_distance_m: 3.0
obstacles:
  no_fly_zones:
    - {{name: pylon, center_m: [-20.0, 20.0], radius_m: 2.0, z_max_m: 30.0}}
  geofence: {{box_m: {{min_m: [{-reach}, -50.0], max_m: [{reach + 30.0}, 50.0]}}, ceiling_m: 55.0}}
formations:
  - name: narrow
    shape: {{line: {{count: {drones}, spacing_m: 4.0}}}}
    offset_m: [0.0, 0.0, 10.0]
    color: "#3060ff"
  - name: wide
    shape: {{line: {{count: {drones}, spacing_m: 6.0}}}}
    offset_m: [0.0, 5.0, 12.0]
    color: "#ff8020"
timeline:
  step_s: 0.1
  keyframes:
    - {{formation: narrow, hold_s: 0.0}}
    - {{formation: wide, transition_s: 2.0, hold_s: 0.0}}
{extra}"""
    path = tmp_path / "show.yaml"
    path.write_text(text, encoding="utf-8")
    return load_show(path)


def rest_to_rest(start_m: np.ndarray, stop_m: np.ndarray, steps: int, dt_s: float) -> np.ndarray:
    """Bang-bang accelerations (n, steps, 3): straight lines, at rest at both ends (steps even)."""
    half = steps // 2
    accel = (stop_m - start_m) / (half * dt_s) ** 2
    return np.concatenate(
        [np.repeat(accel[:, None], half, axis=1), np.repeat(-accel[:, None], half, axis=1)], axis=1
    )


def straight_trajectory(
    show: Show, *, transition_s: float = 5.0, hold_s: float = 1.0, dt_s: float = 0.1
) -> ShowTrajectory:
    """First formation -> last along straight lines, then a hold; colours change at the arrival."""
    names = list(show.formations)
    first, last = show.formations[names[0]], show.formations[names[-1]]
    n = show.n_drones
    moves = round(transition_s / dt_s)
    holds = round(hold_s / dt_s)
    accel = np.concatenate(
        [rest_to_rest(first.slots_m, last.slots_m, moves, dt_s), np.zeros((n, holds, 3))], axis=1
    )
    positions, velocities = integrate_zoh(first.slots_m, np.zeros((n, 3)), accel, dt_s)
    steps = moves + holds
    colours = np.empty((n, steps + 1, 3))
    colours[:, :moves] = first.color_rgb
    colours[:, moves:] = last.color_rgb
    segments = [Segment("transition", 0, moves, names[0], names[-1])]
    if holds:
        segments.append(Segment("hold", moves, steps, names[-1], names[-1]))
    return ShowTrajectory(
        np.arange(steps + 1) * dt_s, positions, velocities, accel, colours, tuple(segments)
    )


def fake_report(transitions: int = 1) -> dict[str, Any]:
    """A planner report shaped like the compile's: cost has the initial guess first, one status
    for the whole transition, a trust-radius list shorter than the iterations."""
    return {
        "schema_version": 1,
        "transitions": [
            {
                "from": "grid",
                "to": "circle",
                "scp_iterations": 3,
                "cost": [20.0, 12.5, 8.25, 8.0],
                "solve_s": [0.02, 0.015, 0.011],
                "trust_radius_m": [2.0],
                "solver_status": "Solved",
            }
            for _ in range(transitions)
        ],
        "verification": {
            "min_separation_m": 3.2,
            "passed": True,
            "min_separation_at": {"drones": ["drone_001", "drone_002"], "t_s": 0.0},
        },
    }


def log_source(show: Show, trajectory: ShowTrajectory, report: dict[str, Any]) -> LogSource:
    """What a log is written from, for a show and a trajectory that were never compiled: the
    documents the compile would write (a report without verification counts as passed)."""
    meta = show_metadata(show, trajectory, __version__)
    documents = {"verification": {"passed": True}, **report}
    compiled = compiled_from_documents(ROOT, meta, documents, trajectory, json_text(meta))
    return LogSource(compiled, show.script_text, json_text(report) if report else None)


@dataclass
class ReadBack:
    """Everything in one MCAP file, decoded by the `mcap` package (not by showc)."""

    schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    encodings: dict[str, str] = field(default_factory=dict)  # topic -> message encoding
    messages: dict[str, list[tuple[int, int, Any]]] = field(
        default_factory=dict
    )  # topic -> [(log, publish, msg)]
    log_times: list[int] = field(default_factory=list)  # in file order
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    compression: set[str] = field(default_factory=set)


def read_back(path: Path) -> ReadBack:
    out = ReadBack()
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        out.compression = {index.compression for index in summary.chunk_indexes}
        factory = DecoderFactory()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            out.schemas[topic] = schema.name if schema is not None else ""
            out.encodings[topic] = channel.message_encoding
            if channel.message_encoding == "json":
                decoded: Any = json.loads(message.data)
            else:
                decode = factory.decoder_for(channel.message_encoding, schema)
                assert decode is not None, f"{topic}: no decoder for {channel.message_encoding}"
                decoded = decode(message.data)
            out.messages.setdefault(topic, []).append(
                (message.log_time, message.publish_time, decoded)
            )
            out.log_times.append(message.log_time)
        for record in reader.iter_metadata():
            out.metadata[record.name] = dict(record.metadata)
        for attachment in reader.iter_attachments():
            out.attachments[attachment.name] = (attachment.media_type, bytes(attachment.data))
    return out


def test_straight_trajectory_reaches_the_last_formation_at_rest():
    show = paper_show()
    trajectory = straight_trajectory(show)
    circle = show.formations["circle"].slots_m
    assert np.allclose(trajectory.positions_m[:, -1], circle, atol=1e-9)
    assert np.allclose(trajectory.velocities_mps[:, -1], 0.0, atol=1e-9)
    p, _ = trajectory.state_at(2.5)
    assert np.allclose(p, 0.5 * (show.formations["grid"].slots_m + circle), atol=1e-9)
