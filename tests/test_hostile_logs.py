"""Hostile or corrupted showc logs: `inspect` and `replay` refuse each with exit 8 and a reason,
in bounded time and memory, and send nothing.

Each file is a good log rewritten with the `mcap` package's own writer (not showc's), with one
thing changed: a metadata value, a message, or an extra topic.
"""

from __future__ import annotations

import json
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from test_mcap_flight import fly, make_compiled
from test_mcap_support import fake_report, log_source, paper_show, straight_trajectory
from typer.testing import CliRunner

from showc.cli import app
from showc.mcaplog.flight import write_flight_log
from showc.mcaplog.writer import write_show_mcap

runner = CliRunner()
TARGET = "udpout:127.0.0.1:9"  # the discard port: nothing listens, nothing may be sent anyway


@pytest.fixture(scope="module")
def show_log(tmp_path_factory) -> Path:
    show = paper_show()
    path = tmp_path_factory.mktemp("hostile") / "show.mcap"
    trajectory = straight_trajectory(show, transition_s=2.0, hold_s=0.0)
    write_show_mcap(log_source(show, trajectory, fake_report()), path, start_epoch_s=1.8e9)
    return path


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("hostile_flight")
    compiled = make_compiled(folder / "out")
    path = folder / "flight.mcap"
    write_flight_log(path, compiled, fly(compiled, seed=2))
    return path


Message = tuple[str, int, bytes]  # topic, log time, data
Edit = Callable[[dict[str, str], dict[str, Any], list[Message]], None]


def rewrite(good: Path, out: Path, edit: Edit) -> Path:
    """`good` copied record by record with the mcap package, after `edit` changed the 'showc'
    metadata (strings), its show_json (parsed) or the messages."""
    with open(good, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        channels = {
            c.topic: (c.message_encoding, summary.schemas[c.schema_id])
            for c in summary.channels.values()
        }
        messages = [
            (c.topic, m.log_time, bytes(m.data))
            for _, c, m in reader.iter_messages(log_time_order=True)
        ]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()]
    info = metadata["showc"]
    show_json = json.loads(info["show_json"])
    edit(info, show_json, messages)
    info["show_json"] = json.dumps(show_json)
    with open(out, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="hostile test")
        ids: dict[str, int] = {}
        for topic, log_time, data in sorted(messages, key=lambda m: m[1]):
            if topic not in ids:
                encoding, schema = channels.get(topic, channels["/drones/state"])
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[topic] = writer.register_channel(topic, encoding, schema_id)
            writer.add_message(ids[topic], log_time=log_time, data=data, publish_time=log_time)
        for name, values in metadata.items():
            writer.add_metadata(name, values)
        for name, media_type, data in attachments:
            writer.add_attachment(
                create_time=0, log_time=0, name=name, media_type=media_type, data=data
            )
        writer.finish()
    return out


def set_info(key: str, value: str) -> Edit:
    def edit(info: dict[str, str], meta: dict[str, Any], messages: list[Message]) -> None:
        info[key] = value

    return edit


def set_meta(key: str, value: Any) -> Edit:
    def edit(info: dict[str, str], meta: dict[str, Any], messages: list[Message]) -> None:
        meta[key] = value

    return edit


def add_topic(topic: str) -> Edit:
    def edit(info: dict[str, str], meta: dict[str, Any], messages: list[Message]) -> None:
        sample = {
            "t_s": 0.0,
            "drone": 0,
            "position_m": [0, 0, 0],
            "velocity_mps": [0, 0, 0],
            "attitude_rpy_rad": [0, 0, 0],
        }
        messages.append((topic, messages[0][1], json.dumps(sample).encode()))

    return edit


def edit_first(topic: str, change: Callable[[dict[str, Any]], None]) -> Edit:
    """Change the first message of `topic` (JSON), written back with the `json` module."""

    def edit(info: dict[str, str], meta: dict[str, Any], messages: list[Message]) -> None:
        index = next(k for k, m in enumerate(messages) if m[0] == topic)
        name, log_time, data = messages[index]
        payload = json.loads(data)
        change(payload)
        messages[index] = (name, log_time, json.dumps(payload).encode())

    return edit


def run_bounded(args: list[str]) -> tuple[Any, float, int]:
    """The command's result, its wall time and how much this process's peak memory grew (kB)."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    result = runner.invoke(app, args)
    return (
        result,
        time.perf_counter() - start,
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before,
    )


def assert_refused(result: Any, reason: str) -> None:
    assert result.exit_code == 8, result.output
    out = result.output.replace("\n", " ")
    assert "error:" in out and "Traceback" not in out
    assert reason in out, out


INSPECT_CASES = {
    "drones not a number": (set_meta("drones", "abc"), "drones is 'abc'"),
    "drones a float": (set_meta("drones", 1e9), "not a positive whole number"),
    "start_epoch_ns 1e30": (set_info("start_epoch_ns", "1e30"), "start_epoch_ns"),
    "start_epoch_ns too large": (
        set_info("start_epoch_ns", str(10**30)),
        "start_epoch_ns",
    ),
    "telemetry of a drone numbered with 30 digits": (
        add_topic("/telemetry/drone_" + "9" * 30),
        "names a drone the show does not have",
    ),
    "telemetry of a drone past the fleet": (
        add_topic("/telemetry/drone_017"),
        "names a drone the show does not have",
    ),
}


@pytest.mark.parametrize("name", list(INSPECT_CASES))
def test_inspect_refuses_hostile_metadata_and_topics(show_log, tmp_path, name):
    edit, reason = INSPECT_CASES[name]
    bad = rewrite(show_log, tmp_path / "bad.mcap", edit)
    result, wall_s, grown_kb = run_bounded(["inspect", str(bad)])
    assert_refused(result, reason)
    assert wall_s < 30.0 and grown_kb < 500_000, (wall_s, grown_kb)


def _null_position(payload: dict[str, Any]) -> None:
    """A telemetry report's x (3,) becomes null: how a NaN is written to JSON."""
    payload["position_m"][0] = None


def _null_planned_position(payload: dict[str, Any]) -> None:
    """The first drone's planned x in a /drones/state message (n, 3) becomes null."""
    payload["position_m"][0][0] = None


REPLAY_CASES = {
    "homes_m not points": (set_meta("homes_m", "x"), "homes_m"),
    "homes_m short": (set_meta("homes_m", [[0.0, 0.0, 0.0]]), "expected (16, 3)"),
    "homes_m of pairs": (set_meta("homes_m", [[0.0, 0.0]] * 16), "homes_m has shape"),
    "origin not an object": (set_meta("origin", "here"), "origin is 'here'"),
    "origin latitude text": (
        set_meta("origin", {"latitude_deg": "x", "longitude_deg": 8.5, "altitude_amsl_m": 488}),
        "origin.latitude_deg",
    ),
    "origin latitude out of range": (
        set_meta("origin", {"latitude_deg": 123.0, "longitude_deg": 8.5, "altitude_amsl_m": 0}),
        "not a latitude and longitude",
    ),
    "origin without altitude": (
        set_meta("origin", {"latitude_deg": 47.0, "longitude_deg": 8.5}),
        "origin lacks 'altitude_amsl_m'",
    ),
    "heading_deg text": (set_meta("heading_deg", "north"), "heading_deg is 'north'"),
    "drones 1e9": (set_meta("drones", 1e9), "not a positive whole number"),
    "drones 10**9, 16 homes": (set_meta("drones", 10**9), "expected (1000000000, 3)"),
    "planned t_s NaN": (
        edit_first("/drones/state", lambda p: p.update(t_s=float("nan"))),
        "invalid JSON",
    ),
    "planned t_s inf": (
        edit_first("/drones/state", lambda p: p.update(t_s=float("inf"))),
        "invalid JSON",
    ),
    "planned position NaN": (
        edit_first("/drones/state", _null_planned_position),
        "position_m is not finite",
    ),
}


@pytest.mark.parametrize("name", list(REPLAY_CASES))
def test_replay_refuses_hostile_logs(show_log, tmp_path, name):
    edit, reason = REPLAY_CASES[name]
    bad = rewrite(show_log, tmp_path / "bad.mcap", edit)
    result, wall_s, grown_kb = run_bounded(["replay", str(bad), "--to", TARGET])
    assert_refused(result, reason)
    assert "replaying" not in result.output  # refused before the link opened
    assert wall_s < 30.0 and grown_kb < 500_000, (wall_s, grown_kb)


def test_replay_refuses_telemetry_without_a_position_that_inspect_skips(flight_log, tmp_path):
    bad = rewrite(
        flight_log, tmp_path / "bad.mcap", edit_first("/telemetry/drone_001", _null_position)
    )
    inspected = runner.invoke(app, ["inspect", str(bad)])
    assert inspected.exit_code == 0, inspected.output  # a report without a fix: not used
    result = runner.invoke(app, ["replay", str(bad), "--to", TARGET])
    assert_refused(result, "drone_001's position at sample 0")
    assert "replaying" not in result.output


def test_telemetry_t_s_that_is_not_a_number_is_refused(flight_log, tmp_path):
    for value in ("soon", None, True):
        bad = rewrite(
            flight_log,
            tmp_path / "bad.mcap",
            edit_first("/telemetry/drone_001", lambda p, v=value: p.update(t_s=v)),
        )
        for command in (["inspect", str(bad)], ["replay", str(bad), "--to", TARGET]):
            assert_refused(runner.invoke(app, command), "t_s is")


def test_the_rewritten_good_logs_are_accepted(show_log, flight_log, tmp_path):
    """The rewriting itself is harmless: an unchanged copy is read as before."""
    for good in (show_log, flight_log):
        copy = rewrite(good, tmp_path / good.name, lambda *_: None)
        result = runner.invoke(app, ["inspect", str(copy)])
        assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("drones", "abc", "drones is 'abc'"),
        ("homes_m", [[0.0, 0.0]], "homes_m has shape"),
        (
            "origin",
            {"latitude_deg": 95.0, "longitude_deg": 0.0, "altitude_amsl_m": 0.0},
            "latitude",
        ),
        ("heading_deg", None, "heading_deg is None"),
    ],
)
def test_a_compiled_show_json_with_a_hostile_header_is_an_output_error(
    tmp_path, field, value, reason
):
    """The compiled folder's reader checks show.json's header with the log reader's code."""
    from showc import __version__
    from showc.compiled.show import compiled_from_documents
    from showc.emit.compiled import show_metadata
    from showc.errors import OutputError

    show = paper_show()
    trajectory = straight_trajectory(show)
    meta = show_metadata(show, trajectory, __version__)
    meta[field] = value
    with pytest.raises(OutputError, match=reason) as refused:
        compiled_from_documents(tmp_path, meta, fake_report(), trajectory)
    assert "show.json" in str(refused.value)
