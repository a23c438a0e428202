"""The show script's schema: what a designer may write, validated on load.

Every model forbids unknown keys, so a misspelt field is an error, not a silent default.
Coordinates are in the show frame: metres, x east / y north / z up (ENU) before the
show's heading is applied; see `showc.show.frames`.
"""

from __future__ import annotations

import re
from datetime import datetime
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic import Strict as StrictType
from pydantic_core import PydanticCustomError

FORMAT_VERSION = 1

# Declared ranges. Every number of a script is finite, of its own type (a string such as
# "2.0" or a boolean is not a number) and inside one of these ranges; what they multiply
# into (drones x steps) is bounded separately before anything is allocated
# (`showc.show.model.problem_size`).
MAX_EXTENT_M = 100_000.0  # |coordinate| in the show frame, and any length
MAX_ALTITUDE_M = 10_000.0
MAX_DURATION_S = 86_400.0  # one transition, hold, takeoff or landing
MIN_STEP_S = 1e-3
MAX_STEP_S = 10.0
MAX_SPEED_MPS = 1_000.0  # generous: tests use 1,000 m/s as "unlimited"
MAX_ACCEL_MPS2 = 1_000.0
MAX_COUNT = 1_000_000  # drones, slots, rows, columns, layers
MAX_WEIGHT = 1e9
MAX_ITERATIONS = 10_000


Number = Annotated[float, StrictType(), Field(allow_inf_nan=False)]
Coordinate = Annotated[
    float, StrictType(), Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M, allow_inf_nan=False)
]
PositiveLength = Annotated[float, StrictType(), Field(gt=0.0, le=MAX_EXTENT_M, allow_inf_nan=False)]
NonNegativeLength = Annotated[
    float, StrictType(), Field(ge=0.0, le=MAX_EXTENT_M, allow_inf_nan=False)
]
Altitude = Annotated[float, StrictType(), Field(ge=0.0, le=MAX_ALTITUDE_M, allow_inf_nan=False)]
PositiveAltitude = Annotated[
    float, StrictType(), Field(gt=0.0, le=MAX_ALTITUDE_M, allow_inf_nan=False)
]
Duration = Annotated[float, StrictType(), Field(ge=0.0, le=MAX_DURATION_S, allow_inf_nan=False)]
PositiveDuration = Annotated[
    float, StrictType(), Field(gt=0.0, le=MAX_DURATION_S, allow_inf_nan=False)
]
Step = Annotated[float, StrictType(), Field(ge=MIN_STEP_S, le=MAX_STEP_S, allow_inf_nan=False)]
Speed = Annotated[float, StrictType(), Field(gt=0.0, le=MAX_SPEED_MPS, allow_inf_nan=False)]
Accel = Annotated[float, StrictType(), Field(gt=0.0, le=MAX_ACCEL_MPS2, allow_inf_nan=False)]
Angle = Annotated[float, StrictType(), Field(ge=-360.0, le=360.0, allow_inf_nan=False)]
Weight = Annotated[float, StrictType(), Field(ge=0.0, le=MAX_WEIGHT, allow_inf_nan=False)]
PositiveWeight = Annotated[float, StrictType(), Field(gt=0.0, le=MAX_WEIGHT, allow_inf_nan=False)]
Fraction = Annotated[float, StrictType(), Field(gt=0.0, le=1.0, allow_inf_nan=False)]
Count = Annotated[int, StrictType(), Field(gt=0, le=MAX_COUNT)]
Index = Annotated[int, StrictType(), Field(ge=0, le=MAX_COUNT)]
Point2 = tuple[Coordinate, Coordinate]
Point3 = tuple[Coordinate, Coordinate, Coordinate]

_HEX_COLOUR = re.compile(r"^#?([0-9a-fA-F]{6})$")


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(Strict):
    latitude_deg: Annotated[Number, Field(ge=-90, le=90)]
    longitude_deg: Annotated[Number, Field(ge=-180, le=180)]
    altitude_amsl_m: Annotated[Number, Field(ge=-1_000.0, le=MAX_ALTITUDE_M)] = Field(
        description="ground altitude at the origin, metres above mean sea level"
    )


class ShowInfo(Strict):
    name: Annotated[str, Field(min_length=1)]
    origin: Origin
    heading_deg: Number = Field(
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
    rows: Count
    columns: Count
    spacing_m: PositiveLength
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
    max_speed_xy_mps: Speed
    max_speed_up_mps: Speed
    max_speed_down_mps: Speed
    max_accel_mps2: Accel
    min_altitude_m: Altitude = Field(description="lowest altitude above the origin in flight")
    max_altitude_m: PositiveAltitude

    @model_validator(mode="after")
    def _ordered(self) -> Limits:
        if self.max_altitude_m <= self.min_altitude_m:
            raise ValueError("max_altitude_m must be above min_altitude_m")
        return self


class VehicleModel(Strict):
    """The multicopter the closed-loop simulation and MPC fly (showc/vehicle.py); defaults
    are a 1.5 kg show drone. The offline plan does not use it: it is proven for the fleet's
    limits."""

    mass_kg: Annotated[float, StrictType(), Field(gt=0.0, le=50.0, allow_inf_nan=False)] = 1.5
    max_thrust_to_weight: Annotated[
        float, StrictType(), Field(gt=1.0, le=20.0, allow_inf_nan=False)
    ] = 2.0
    min_thrust_to_weight: Annotated[
        float, StrictType(), Field(ge=0.0, lt=1.0, allow_inf_nan=False)
    ] = 0.2
    max_tilt_deg: Annotated[float, StrictType(), Field(gt=0.0, lt=89.0, allow_inf_nan=False)] = 35.0
    drag_coefficient_kg_per_m: Annotated[
        float,
        StrictType(),
        Field(ge=0.0, le=10.0, allow_inf_nan=False, description="½ ρ C_d A: drag N = this · v²"),
    ] = 0.03
    response_time_s: Annotated[float, StrictType(), Field(gt=0.0, le=5.0, allow_inf_nan=False)] = (
        0.15
    )


class Fleet(Strict):
    drones: Count
    homes: Homes
    limits: Limits
    safety_distance_m: PositiveLength = Field(description="minimum centre-to-centre distance")
    parking_m: list[Point3] | None = Field(
        None,
        description="where drones without a slot wait (lights off) when a formation is smaller than the fleet",
    )
    vehicle: VehicleModel = Field(default_factory=VehicleModel)


class NoFlyZone(Strict):
    name: Annotated[str, Field(min_length=1)]
    center_m: Point2
    radius_m: PositiveLength
    z_min_m: Coordinate | None = None  # None: from the ground
    z_max_m: Coordinate | None = None  # None: unbounded above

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
    ceiling_m: PositiveAltitude | None = None  # altitude limit above the origin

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
    rows: Count
    columns: Count
    layers: Count = 1
    spacing_m: PositiveLength
    plane: Plane = "horizontal"


class CircleShape(Strict):
    count: Count
    radius_m: PositiveLength
    plane: Plane = "horizontal"


class LineShape(Strict):
    count: Count
    spacing_m: PositiveLength
    direction: Point3 = (1.0, 0.0, 0.0)


class SphereShape(Strict):
    count: Count
    radius_m: PositiveLength


# Formations from artwork: a drawing (text, PNG image, SVG) or a mesh sampled to exactly
# `count` slots, every pair at least the fleet's safety distance (plus a margin) apart. The
# files are read at the edge (showc/artwork_file.py) relative to the script, like CSVs; the
# sampler is in showc/show/artwork.py. 2-D artwork is drawn in `plane`: vertical (x right,
# z up, facing an audience on -y) or horizontal (x right, y up). Every artwork is centred
# on the formation's origin (an image on its canvas, the others on their bounding box).
BUNDLED_FONTS = {
    "DejaVu Sans": "DejaVuSans.ttf",
    "DejaVu Sans Bold": "DejaVuSans-Bold.ttf",
    "DejaVu Sans Mono": "DejaVuSansMono.ttf",
    "DejaVu Sans Mono Bold": "DejaVuSansMono-Bold.ttf",
    "DejaVu Serif": "DejaVuSerif.ttf",
    "DejaVu Serif Bold": "DejaVuSerif-Bold.ttf",
}  # shipped with matplotlib, so present wherever showc is installed
FontName = Literal[
    "DejaVu Sans",
    "DejaVu Sans Bold",
    "DejaVu Sans Mono",
    "DejaVu Sans Mono Bold",
    "DejaVu Serif",
    "DejaVu Serif Bold",
]
Threshold = Annotated[float, StrictType(), Field(ge=0.0, lt=1.0, allow_inf_nan=False)]


class TextShape(Strict):
    count: Count
    string: Annotated[str, Field(min_length=1, max_length=200)]
    height_m: PositiveLength = Field(description="height of the drawn text's bounding box")
    font: FontName = "DejaVu Sans Bold"
    font_file: str | None = Field(
        None, description="a TrueType/OpenType file relative to the script, instead of `font`"
    )
    mode: Literal["fill", "stroke"] = "fill"  # inside the glyphs, or along their outlines
    plane: Plane = "vertical"

    @field_validator("string")
    @classmethod
    def _one_line(cls, value: str) -> str:
        if any(not c.isprintable() for c in value):
            raise ValueError("the text is one line of printable characters")
        return value


class _SizedDrawing(Strict):
    """A drawing file sized by its width or its height (the other follows its aspect)."""

    file: Annotated[str, Field(min_length=1)]
    count: Count
    width_m: PositiveLength | None = None
    height_m: PositiveLength | None = None
    plane: Plane = "vertical"

    @model_validator(mode="after")
    def _one_size(self) -> _SizedDrawing:
        if (self.width_m is None) == (self.height_m is None):
            raise ValueError("give exactly one of 'width_m' or 'height_m'")
        return self


class ImageShape(_SizedDrawing):
    """A PNG: slots on the pixels brighter than `threshold` (luminance 0-1, transparent
    pixels count as black), or with alpha above it. width_m/height_m: the whole image's."""

    use: Literal["brightness", "alpha"] = "brightness"
    threshold: Threshold = 0.5


class SvgShape(_SizedDrawing):
    """An SVG's shapes and paths (transforms applied): along them (stroke) or inside the
    closed ones by their fill-rule (fill). width_m/height_m: the drawing's bounding box."""

    mode: Literal["fill", "stroke"] = "stroke"


class MeshShape(Strict):
    """An OBJ, STL or PLY mesh: on its surface, or inside it (volume: a closed mesh). Model
    units are metres unless `size_m` gives the largest side of its bounding box."""

    file: Annotated[str, Field(min_length=1)]
    count: Count
    size_m: PositiveLength | None = None
    mode: Literal["surface", "volume"] = "surface"


ARTWORK_KINDS = ("text", "image", "svg", "mesh")


class Shape(Strict):
    grid: GridShape | None = None
    circle: CircleShape | None = None
    line: LineShape | None = None
    sphere: SphereShape | None = None
    points_m: Annotated[list[Point3], Field(min_length=1)] | None = None
    csv: str | None = Field(None, description="file of x,y,z rows (metres), relative to the script")
    text: TextShape | None = None
    image: ImageShape | None = None
    svg: SvgShape | None = None
    mesh: MeshShape | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> Shape:
        given = [
            name
            for name in ("grid", "circle", "line", "sphere", "points_m", "csv", *ARTWORK_KINDS)
            if getattr(self, name) is not None
        ]
        if len(given) != 1:
            raise ValueError(
                "give exactly one shape of grid, circle, line, sphere, points_m, csv, "
                + ", ".join(ARTWORK_KINDS)
                + (f" (got {', '.join(given)})" if given else "")
            )
        return self


Channel = Annotated[int, StrictType()]
Colour = str | tuple[Channel, Channel, Channel]


class Formation(Strict):
    name: Annotated[str, Field(min_length=1)]
    shape: Shape
    offset_m: Point3 = (0.0, 0.0, 0.0)
    rotation_deg: Angle | tuple[Angle, Angle, Angle] = (
        0.0  # yaw about +z, or (roll, pitch, yaw) applied yaw-pitch-roll
    )
    scale: Annotated[float, StrictType(), Field(gt=0, le=1_000.0, allow_inf_nan=False)] = 1.0
    color: Colour = "#ffffff"
    parking_m: list[Point3] | None = None  # overrides the fleet's parking for this formation
    lights: FormationLights | None = None  # a light program; None: `color` on every slot

    @field_validator("color")
    @classmethod
    def _colour(cls, value: Colour) -> Colour:
        return _checked_colour(value)


class Group(Strict):
    name: Annotated[str, Field(min_length=1)]
    drones: Annotated[list[Index | str], Field(min_length=1)]  # indices from 0, or "a-b" ranges
    weight: PositiveWeight = 1.0  # alpha_m in J = sum_m alpha_m J_m
    tracking_weight: Weight | None = None  # Q_i; None: the planner default
    control_weight: Weight | None = None  # R_i; None: the planner default

    def ranges(self) -> list[tuple[int, int]]:
        """The drones this group names as inclusive (first, last) ranges, in the order given,
        without expanding them (a range may be far larger than the fleet)."""
        return index_ranges(self.drones)

    def indices(self) -> list[int]:
        """The drone indices this group names, in the order given (check `ranges` against
        the fleet first)."""
        return [i for low, high in self.ranges() for i in range(low, high + 1)]

    @field_validator("drones")
    @classmethod
    def _parsable(cls, value: list[int | str]) -> list[int | str]:
        return parsable_indices(value, "drone")


# --- Light programs -------------------------------------------------------------------------
# A formation's `lights`: what colour each slot shows (one colour, a gradient, radial, an image
# or a CSV), how it fades in (during the transition into the formation or during its hold) and
# whether it strobes; `parts` give some slots (or a group of drones) a program of their own.
# Colours follow the slot a drone is assigned to; drones parked during a formation are off.

MAX_PERIOD_S = 3_600.0


def index_ranges(items: list[int | str]) -> list[tuple[int, int]]:
    """Indices or "a-b" ranges as inclusive (first, last) ranges, in the order given."""
    out: list[tuple[int, int]] = []
    for item in items:
        if isinstance(item, int):
            out.append((item, item))
            continue
        match = re.fullmatch(r"\s*(\d{1,12})\s*-\s*(\d{1,12})\s*", item)
        if not match:
            raise ValueError(f"'{item}' is not an index or a range like '0-15'")
        low, high = int(match.group(1)), int(match.group(2))
        if high < low:
            raise ValueError(f"range '{item}' runs backwards")
        out.append((low, high))
    return out


def parsable_indices(value: list[int | str], what: str) -> list[int | str]:
    for item in value:
        if isinstance(item, int) and item < 0:
            raise ValueError(f"{what} indices start at 0")
        if isinstance(item, str) and not re.fullmatch(r"\s*\d{1,12}\s*-\s*\d{1,12}\s*", item):
            raise ValueError(f"'{item}' is not a {what} index or a range like '0-15'")
    return value


def _checked_colour(value: Colour) -> Colour:
    if isinstance(value, str):
        if not _HEX_COLOUR.match(value):
            raise ValueError("colour must be '#RRGGBB' hex or [r, g, b] with 0-255 integers")
    elif not all(0 <= c <= 255 for c in value):
        raise ValueError("RGB components must be integers from 0 to 255")
    return value


LightColour = Annotated[Colour, AfterValidator(_checked_colour)]
Axis = Literal["x", "y", "z"] | Point3
ProjectionPlane = Literal["xy", "xz", "yz"]
Period = Annotated[float, StrictType(), Field(gt=0.0, le=MAX_PERIOD_S, allow_inf_nan=False)]
Duty = Annotated[float, StrictType(), Field(gt=0.0, lt=1.0, allow_inf_nan=False)]


class Gradient(Strict):
    """From one colour to another along an axis of the formation's own frame (before its
    rotation), spanning its slots from the lowest to the highest along that axis."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    start: LightColour = Field(alias="from")
    end: LightColour = Field(alias="to")
    axis: Axis = "x"


class Radial(Strict):
    """From a colour at the centre to another at `radius_m` (and beyond)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    start: LightColour = Field(alias="from")
    end: LightColour = Field(alias="to")
    center_m: Point3 | None = None  # formation frame; None: the centroid of the slots
    radius_m: PositiveLength | None = None  # None: the farthest slot from the centre


class ImageLights(Strict):
    """Each slot takes the colour of the PNG pixel it falls on: the slots, projected on
    `plane` of the formation's frame, span the whole image (first axis left to right, second
    bottom to top); transparent pixels are off."""

    png: Annotated[str, Field(min_length=1)]  # relative to the script
    plane: ProjectionPlane = "xy"


class Fade(Strict):
    """How the colour changes from the one a drone had to this formation's: linearly over
    `duration_s`, starting `start_s` into the transition or the hold."""

    during: Literal["transition", "hold"] = "transition"
    start_s: Duration = 0.0
    duration_s: Duration


class Strobe(Strict):
    """On for `duty` of every `period_s`, off for the rest; the first period starts `phase_s`
    after the formation is reached (the start of its hold)."""

    period_s: Period
    duty: Duty = 0.5
    phase_s: Duration = 0.0


class Light(Strict):
    color: LightColour | None = None
    gradient: Gradient | None = None
    radial: Radial | None = None
    image: ImageLights | None = None
    csv: Annotated[str, Field(min_length=1)] | None = Field(
        None, description="one colour per slot: r,g,b (0-255) or #rrggbb rows, slot order"
    )
    fade: Fade | None = None
    strobe: Strobe | None = None

    def source(self) -> str | None:
        """The one colour source given, or None."""
        given = [k for k in LIGHT_SOURCES if getattr(self, k) is not None]
        return given[0] if given else None

    @model_validator(mode="after")
    def _one_source(self) -> Light:
        given = [k for k in LIGHT_SOURCES if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(
                f"give at most one of {', '.join(LIGHT_SOURCES)} (got {', '.join(given)})"
            )
        return self


LIGHT_SOURCES = ("color", "gradient", "radial", "image", "csv")


class LightPart(Light):
    """A program for some of the formation's slots, or for a group of drones (`groups`)
    wherever they fly in it; what it does not give it takes from the formation's lights."""

    slots: Annotated[list[Index | str], Field(min_length=1)] | None = None
    group: Annotated[str, Field(min_length=1)] | None = None

    @field_validator("slots")
    @classmethod
    def _slots_parsable(cls, value: list[int | str] | None) -> list[int | str] | None:
        return None if value is None else parsable_indices(value, "slot")

    @model_validator(mode="after")
    def _one_selection(self) -> LightPart:
        if (self.slots is None) == (self.group is None):
            raise ValueError("give exactly one of 'slots' or 'group'")
        return self


class FormationLights(Light):
    parts: list[LightPart] = []  # later parts override earlier ones where they overlap


class Takeoff(Strict):
    altitude_m: PositiveAltitude
    duration_s: PositiveDuration


AUTO = "auto"  # a transition's duration: the shortest the fleet's limits allow (plan/duration.py)


def _seconds_or_auto(seconds: TypeAdapter[float]) -> PlainValidator:
    """A duration in seconds, or "auto"; one error naming both when it is neither."""

    def check(value: object) -> float | str:
        if isinstance(value, str) and value == AUTO:
            return AUTO
        try:
            return seconds.validate_python(value)
        except ValidationError as exc:
            raise PydanticCustomError(
                "duration_or_auto",
                "{reason}; or 'auto' for the shortest duration the fleet's limits allow",
                {"reason": exc.errors()[0]["msg"]},
            ) from None

    return PlainValidator(check, json_schema_input_type=float | Literal["auto"])


DurationOrAuto = Annotated[float | Literal["auto"], _seconds_or_auto(TypeAdapter(Duration))]
PositiveDurationOrAuto = Annotated[
    float | Literal["auto"], _seconds_or_auto(TypeAdapter(PositiveDuration))
]


class Landing(Strict):
    altitude_m: PositiveAltitude | None = (
        None  # where drones gather above their homes; default: takeoff's
    )
    transition_s: PositiveDurationOrAuto  # last formation to above-home; "auto": shortest
    descent_s: PositiveDuration  # vertical descent to the ground
    # own: every drone lands where it took off (a fixed assignment, so paths may cross);
    # any: the fleet lands on the home grid by the minimum-distance assignment, each drone on
    # its assigned spot (far fewer crossings; large fleets need it).
    homes: Literal["own", "any"] = "own"


class Keyframe(Strict):
    formation: Annotated[str, Field(min_length=1)]
    # time to reach this formation from the previous one; "auto": the shortest that verifies
    transition_s: DurationOrAuto = 0.0
    hold_s: Duration = 0.0
    step_s: Step | None = None  # planning step of the transition; default: timeline.step_s


class Timeline(Strict):
    step_s: Step = 0.1
    takeoff: Takeoff | None = None  # None: the show starts at rest in the first formation
    keyframes: Annotated[list[Keyframe], Field(min_length=1)]
    landing: Landing | None = None  # None: the show ends in the last formation


class Planner(Strict):
    trust_region_m: PositiveLength = 2.0  # initial radius, adapted per iteration
    trust_region_min_m: PositiveLength = 1e-3
    trust_region_max_m: PositiveLength = 10.0
    max_iterations: Annotated[int, StrictType(), Field(gt=0, le=MAX_ITERATIONS)] = 30
    convergence_tolerance: Fraction = (
        1e-2  # stop once an iteration improves the cost by less than this share
    )
    ip_tolerance: Fraction = 1e-4  # Clarabel's gap and feasibility tolerances
    regularization: Fraction = 1e-8  # Clarabel's static KKT regularization
    barrier_reduction: Annotated[Number, Field(gt=0, lt=1)] | None = Field(
        None,
        description="not exposed by Clarabel (it picks the centring adaptively); accepted and recorded",
    )
    tracking_weight: Weight = 1.0  # Q for drones outside any group
    control_weight: Weight = 0.1  # R for drones outside any group
    neighbour_margin_m: NonNegativeLength = 0.5  # extra distance at which pairs get constraints
    slack_penalty: Annotated[float, StrictType(), Field(gt=0, le=1e12, allow_inf_nan=False)] = (
        1e4  # L1 penalty on linearized-constraint violation
    )
    solver_buffer_m: NonNegativeLength = 2e-3  # covers the interior-point tolerance
    workers: Annotated[int, StrictType(), Field(gt=0, le=4_096)] | None = None
    # Wall-clock limit on planning one transition (s); None: only the show's (--time-limit).
    transition_time_limit_s: PositiveDuration | None = None


class ShowScript(Strict):
    showc: Literal[1] = Field(description="show-script format version")
    show: ShowInfo
    fleet: Fleet
    obstacles: Obstacles = Obstacles()
    formations: Annotated[list[Formation], Field(min_length=1)]
    groups: list[Group] = []
    timeline: Timeline
    planner: Planner = Planner()

    @field_validator("showc", mode="before")
    @classmethod
    def _version_is_an_integer(cls, value: object) -> object:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError("the format version is the integer 1")
        return value
