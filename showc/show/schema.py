"""The show script's schema: what a designer may write, validated on load.

Every model forbids unknown keys, so a misspelt field is an error, not a silent default.
Coordinates are in the show frame: metres, x east / y north / z up (ENU) before the
show's heading is applied; see `showc.show.frames`.
"""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

FORMAT_VERSION = 1

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PositiveInt = Annotated[int, Field(gt=0)]
Point2 = tuple[float, float]
Point3 = tuple[float, float, float]

_HEX_COLOUR = re.compile(r"^#?([0-9a-fA-F]{6})$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(Strict):
    latitude_deg: Annotated[float, Field(ge=-90, le=90)]
    longitude_deg: Annotated[float, Field(ge=-180, le=180)]
    altitude_amsl_m: float = Field(
        description="ground altitude at the origin, metres above mean sea level"
    )


class ShowInfo(Strict):
    name: Annotated[str, Field(min_length=1)]
    origin: Origin
    heading_deg: float = Field(
        90.0,
        description="compass bearing of the show frame's +x axis, degrees clockwise from north; "
        "the default 90 makes the show frame east-north-up",
    )
    start_time: datetime | None = Field(
        None, description="wall-clock start, used to timestamp logs"
    )

    @field_validator("heading_deg")
    @classmethod
    def _heading_in_range(cls, value: float) -> float:
        if not -360.0 <= value <= 360.0:
            raise ValueError("heading must be between -360 and 360 degrees")
        return value


class HomeGrid(Strict):
    rows: PositiveInt
    columns: PositiveInt
    spacing_m: PositiveFloat
    origin_m: Point2 = (0.0, 0.0)  # show-frame x, y of the grid's first home


class Homes(Strict):
    grid: HomeGrid | None = None
    points_m: list[Point2] | None = None  # explicit (x, y) on the ground, metres

    @model_validator(mode="after")
    def _exactly_one(self) -> Homes:
        if (self.grid is None) == (self.points_m is None):
            raise ValueError("give exactly one of 'grid' or 'points_m'")
        return self


class Limits(Strict):
    max_speed_xy_mps: PositiveFloat
    max_speed_up_mps: PositiveFloat
    max_speed_down_mps: PositiveFloat
    max_accel_mps2: PositiveFloat
    min_altitude_m: NonNegativeFloat = Field(
        description="lowest altitude above the origin in flight"
    )
    max_altitude_m: PositiveFloat

    @model_validator(mode="after")
    def _ordered(self) -> Limits:
        if self.max_altitude_m <= self.min_altitude_m:
            raise ValueError("max_altitude_m must be above min_altitude_m")
        return self


class Fleet(Strict):
    drones: PositiveInt
    homes: Homes
    limits: Limits
    safety_distance_m: PositiveFloat = Field(description="minimum centre-to-centre distance")
    parking_m: list[Point3] | None = Field(
        None,
        description="where drones without a slot wait (lights off) when a formation is smaller than the fleet",
    )


class NoFlyZone(Strict):
    name: Annotated[str, Field(min_length=1)]
    center_m: Point2
    radius_m: PositiveFloat
    z_min_m: float | None = None  # None: from the ground
    z_max_m: float | None = None  # None: unbounded above

    @model_validator(mode="after")
    def _z_ordered(self) -> NoFlyZone:
        if self.z_min_m is not None and self.z_max_m is not None and self.z_max_m <= self.z_min_m:
            raise ValueError("z_max_m must be above z_min_m")
        return self


class Box2(Strict):
    min_m: Point2
    max_m: Point2

    @model_validator(mode="after")
    def _ordered(self) -> Box2:
        if not (self.max_m[0] > self.min_m[0] and self.max_m[1] > self.min_m[1]):
            raise ValueError("max_m must be greater than min_m in x and y")
        return self


class Geofence(Strict):
    box_m: Box2 | None = None
    polygon_m: Annotated[list[Point2], Field(min_length=3)] | None = None  # convex, any winding
    ceiling_m: PositiveFloat | None = None  # altitude limit above the origin

    @model_validator(mode="after")
    def _one_shape(self) -> Geofence:
        if self.box_m is not None and self.polygon_m is not None:
            raise ValueError("give at most one of 'box_m' or 'polygon_m'")
        return self


class Obstacles(Strict):
    no_fly_zones: list[NoFlyZone] = []
    geofence: Geofence | None = None


Plane = Literal["horizontal", "vertical"]  # horizontal: x-y plane; vertical: x-z plane


class GridShape(Strict):
    rows: PositiveInt
    columns: PositiveInt
    layers: PositiveInt = 1
    spacing_m: PositiveFloat
    plane: Plane = "horizontal"


class CircleShape(Strict):
    count: PositiveInt
    radius_m: PositiveFloat
    plane: Plane = "horizontal"


class LineShape(Strict):
    count: PositiveInt
    spacing_m: PositiveFloat
    direction: Point3 = (1.0, 0.0, 0.0)


class SphereShape(Strict):
    count: PositiveInt
    radius_m: PositiveFloat


class Shape(Strict):
    grid: GridShape | None = None
    circle: CircleShape | None = None
    line: LineShape | None = None
    sphere: SphereShape | None = None
    points_m: Annotated[list[Point3], Field(min_length=1)] | None = None
    csv: str | None = Field(None, description="file of x,y,z rows (metres), relative to the script")

    @model_validator(mode="after")
    def _exactly_one(self) -> Shape:
        given = [
            name
            for name in ("grid", "circle", "line", "sphere", "points_m", "csv")
            if getattr(self, name) is not None
        ]
        if len(given) != 1:
            raise ValueError(
                "give exactly one shape of grid, circle, line, sphere, points_m, csv"
                + (f" (got {', '.join(given)})" if given else "")
            )
        return self


Colour = str | tuple[int, int, int]


class Formation(Strict):
    name: Annotated[str, Field(min_length=1)]
    shape: Shape
    offset_m: Point3 = (0.0, 0.0, 0.0)
    rotation_deg: float | Point3 = 0.0  # yaw about +z, or (roll, pitch, yaw) applied yaw-pitch-roll
    scale: PositiveFloat = 1.0
    color: Colour = "#ffffff"
    parking_m: list[Point3] | None = None  # overrides the fleet's parking for this formation

    @field_validator("color")
    @classmethod
    def _colour(cls, value: Colour) -> Colour:
        if isinstance(value, str):
            if not _HEX_COLOUR.match(value):
                raise ValueError("colour must be '#RRGGBB' hex or [r, g, b] with 0-255 integers")
        elif not all(0 <= c <= 255 for c in value):
            raise ValueError("RGB components must be integers from 0 to 255")
        return value


class Group(Strict):
    name: Annotated[str, Field(min_length=1)]
    drones: Annotated[list[int | str], Field(min_length=1)]  # indices from 0, or "a-b" ranges
    weight: PositiveFloat = 1.0  # alpha_m in J = sum_m alpha_m J_m
    tracking_weight: NonNegativeFloat | None = None  # Q_i; None: the planner default
    control_weight: NonNegativeFloat | None = None  # R_i; None: the planner default

    def indices(self) -> list[int]:
        """The drone indices this group names, in the order given."""
        out: list[int] = []
        for item in self.drones:
            if isinstance(item, int):
                out.append(item)
                continue
            match = re.fullmatch(r"\s*(\d+)\s*-\s*(\d+)\s*", item)
            if not match:
                raise ValueError(f"'{item}' is not a drone index or a range like '0-15'")
            low, high = int(match.group(1)), int(match.group(2))
            if high < low:
                raise ValueError(f"range '{item}' runs backwards")
            out.extend(range(low, high + 1))
        return out

    @field_validator("drones")
    @classmethod
    def _parsable(cls, value: list[int | str]) -> list[int | str]:
        for item in value:
            if isinstance(item, int) and item < 0:
                raise ValueError("drone indices start at 0")
            if isinstance(item, str) and not re.fullmatch(r"\s*\d+\s*-\s*\d+\s*", item):
                raise ValueError(f"'{item}' is not a drone index or a range like '0-15'")
        return value


class Takeoff(Strict):
    altitude_m: PositiveFloat
    duration_s: PositiveFloat


class Landing(Strict):
    altitude_m: PositiveFloat | None = (
        None  # where drones gather above their homes; default: takeoff's
    )
    transition_s: PositiveFloat  # last formation to above-home
    descent_s: PositiveFloat  # vertical descent to the ground
    # own: every drone lands where it took off (a fixed assignment, so paths may cross);
    # any: the fleet lands on the home grid by the minimum-distance assignment, each drone on
    # its assigned spot (far fewer crossings; large fleets need it).
    homes: Literal["own", "any"] = "own"


class Keyframe(Strict):
    formation: Annotated[str, Field(min_length=1)]
    transition_s: NonNegativeFloat = 0.0  # time to reach this formation from the previous one
    hold_s: NonNegativeFloat = 0.0
    step_s: PositiveFloat | None = None  # planning step of the transition; default: timeline.step_s


class Timeline(Strict):
    step_s: PositiveFloat = 0.1
    takeoff: Takeoff | None = None  # None: the show starts at rest in the first formation
    keyframes: Annotated[list[Keyframe], Field(min_length=1)]
    landing: Landing | None = None  # None: the show ends in the last formation


class Planner(Strict):
    trust_region_m: PositiveFloat = 2.0  # initial radius, adapted per iteration
    trust_region_min_m: PositiveFloat = 1e-3
    trust_region_max_m: PositiveFloat = 10.0
    max_iterations: PositiveInt = 30
    convergence_tolerance: PositiveFloat = (
        1e-2  # stop once an iteration improves the cost by less than this share
    )
    ip_tolerance: PositiveFloat = 1e-4  # Clarabel's gap and feasibility tolerances
    regularization: PositiveFloat = 1e-8  # Clarabel's static KKT regularization
    barrier_reduction: Annotated[float, Field(gt=0, lt=1)] | None = Field(
        None,
        description="not exposed by Clarabel (it picks the centring adaptively); accepted and recorded",
    )
    tracking_weight: NonNegativeFloat = 1.0  # Q for drones outside any group
    control_weight: NonNegativeFloat = 0.1  # R for drones outside any group
    neighbour_margin_m: NonNegativeFloat = 0.5  # extra distance at which pairs get constraints
    slack_penalty: PositiveFloat = 1e4  # L1 penalty on linearized-constraint violation
    solver_buffer_m: NonNegativeFloat = 2e-3  # covers the interior-point tolerance
    workers: PositiveInt | None = None
    # Wall-clock limit on planning one transition (s); None: only the show's (--time-limit).
    transition_time_limit_s: PositiveFloat | None = None


class ShowScript(Strict):
    showc: Literal[1] = Field(description="show-script format version")
    show: ShowInfo
    fleet: Fleet
    obstacles: Obstacles = Obstacles()
    formations: Annotated[list[Formation], Field(min_length=1)]
    groups: list[Group] = []
    timeline: Timeline
    planner: Planner = Planner()
