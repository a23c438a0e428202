"""The fleet file (`showc upload --fleet fleet.yaml`): how to reach each drone.

    showc_fleet: 1
    drones:                      # in drone order: the first entry is drone_001
      - {connection: "udpout:192.168.1.21:14550", system_id: 1}
      - {connection: "tcp:192.168.1.22:5760", system_id: 2}
      - {connection: "/dev/ttyUSB0", baud: 57600, system_id: 3}

Connections are mavutil connection strings: udpout:/udpin:/udp:HOST:PORT, tcp:/tcpin:HOST:PORT,
or a serial device path (with `baud`). Unknown keys are errors; every error names the file,
the line and the field.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from showc.compiled.mission import read_input_text
from showc.errors import InputError, Problem
from showc.mavlink.protocol import AUTOPILOT_COMPONENT_ID
from showc.mavlink.upload import Endpoint
from showc.names import drone_name
from showc.script_file import _locator, read_yaml, validate_model

_NETWORK = re.compile(r"^(udpout|udpin|udp|udpbcast|tcp|tcpin):[^:\s]+:\d{1,5}$")


class FleetDrone(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    connection: Annotated[str, Field(min_length=1)]
    system_id: Annotated[int, Field(ge=1, le=254)]
    component_id: Annotated[int, Field(ge=1, le=255)] = AUTOPILOT_COMPONENT_ID
    baud: Annotated[int, Field(gt=0)] = 57600  # serial links only

    @field_validator("connection")
    @classmethod
    def _known_kind(cls, value: str) -> str:
        if (
            _NETWORK.match(value)
            or value.startswith(("/dev/", "COM"))
            or value.startswith("serial:")
        ):
            return value
        raise ValueError(
            "expected udpout:/udpin:/udp:/tcp:/tcpin:HOST:PORT or a serial device path"
        )


class FleetFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    showc_fleet: Literal[1] = Field(description="fleet-file format version")
    drones: Annotated[list[FleetDrone], Field(min_length=1)]


def load_fleet(path: Path | str, drones: int | None = None) -> list[Endpoint]:
    """Endpoints of a fleet file, in drone order; `drones` is the count the show needs."""
    file = Path(path)
    text = read_input_text(file)
    data, lines = read_yaml(text, file)
    fleet = validate_model(FleetFile, data, file, lines)
    locate = _locator(lines)
    problems: list[Problem] = []
    ids: dict[int, int] = {}
    for i, drone in enumerate(fleet.drones):
        if drone.system_id in ids:
            problems.append(
                Problem(
                    f"drones[{i}].system_id",
                    f"system id {drone.system_id} is also drones[{ids[drone.system_id]}]'s",
                    locate(("drones", i, "system_id")),
                )
            )
        ids[drone.system_id] = i
    if drones is not None and len(fleet.drones) != drones:
        problems.append(
            Problem(
                "drones",
                f"{len(fleet.drones)} drones listed, the show has {drones}",
                locate(("drones",)),
            )
        )
    if problems:
        raise InputError(file, problems)
    return [
        Endpoint(
            i,
            drone_name(i),
            d.connection.removeprefix("serial:"),
            d.system_id,
            d.component_id,
            d.baud,
        )
        for i, d in enumerate(fleet.drones)
    ]
