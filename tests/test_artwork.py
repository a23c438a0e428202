"""Formations from artwork: the sampler (exact count, spacing, on the artwork, deterministic,
the most found when a count does not fit) and the readers of fonts, PNG, SVG and meshes
(placement, planes, confinement, unreadable files)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest
import trimesh
import yaml
from matplotlib.font_manager import FontProperties
from matplotlib.textpath import TextPath
from PIL import Image, ImageDraw

from showc.errors import ShowScriptError
from showc.script_file import load_show
from showc.show import artwork as art
from showc.show.formations import rotation_matrix
from showc.show.model import artwork_spacing
from showc.show.schema import ShowScript

FONT = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans-Bold.ttf"


# ---------------------------------------------------------------- the sampler, no files


def _square(side: float, corner: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    x, y = corner
    return np.array([[x, y], [x + side, y], [x + side, y + side], [x, y + side]], dtype=float)


def _segment_distance(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance (k,) of each point (k, 2|3) to a polyline (m, 2|3)."""
    a, b = polyline[:-1][None], polyline[1:][None]
    p = points[:, None]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


def _box_triangles(extents: tuple[float, float, float]) -> np.ndarray:
    return np.asarray(trimesh.creation.box(extents=extents).triangles)


OUTLINE = np.vstack([_square(10.0), [[0.0, 0.0]]])  # closed: repeats its first point
FRAME = art.Region(
    (_square(10.0), _square(4.0, (3.0, 3.0))), np.array([0, 0]), np.array([True])
)  # a 10 m square with a 4 m hole (even-odd)
CROSS = art.Region(
    (
        np.array([[0, 4], [12, 4], [12, 8], [0, 8]], dtype=float),
        np.array([[4, 0], [8, 0], [8, 12], [4, 12]], dtype=float),
    ),
    np.array([0, 0]),
    np.array([False]),
)  # two overlapping bars, non-zero: their union (even-odd would drop the middle)
MASK = np.zeros((40, 60), dtype=bool)
MASK[5:35, 10:25] = True  # a lit block on the left; pixels of 0.25 m
BOX = (8.0, 6.0, 4.0)


def _on_artwork(kind: str, points: np.ndarray) -> np.ndarray:
    """Independent checks that points lie on each test artwork, (k,) bool."""
    if kind == "curve":
        return _segment_distance(points, OUTLINE) < 1e-9
    if kind == "frame":
        inner = (np.abs(points - 5.0) < 2.0).all(axis=1)
        return ((points >= 0) & (points <= 10)).all(axis=1) & ~inner
    if kind == "cross":
        in_h = (
            (points[:, 1] >= 4) & (points[:, 1] <= 8) & (points[:, 0] >= 0) & (points[:, 0] <= 12)
        )
        in_v = (
            (points[:, 0] >= 4) & (points[:, 0] <= 8) & (points[:, 1] >= 0) & (points[:, 1] <= 12)
        )
        return in_h | in_v
    if kind == "raster":
        col = np.floor(points[:, 0] / 0.25 + 30).astype(int)
        row = np.floor(20 - points[:, 1] / 0.25).astype(int)
        return MASK[row, col]
    half = np.array(BOX) / 2.0
    if kind == "surface":
        inside = (np.abs(points) <= half + 1e-9).all(axis=1)
        return inside & (np.abs(np.abs(points) - half) < 1e-9).any(axis=1)
    return (np.abs(points) < half).all(axis=1)  # volume


ARTWORK: dict[str, art.Artwork] = {
    "curve": art.Curves((OUTLINE,)),
    "frame": FRAME,
    "cross": CROSS,
    "raster": art.Raster(MASK, 0.25),
    "surface": art.Surface(_box_triangles(BOX)),
    "volume": art.Volume(_box_triangles(BOX)),
}
COUNTS = {"curve": 12, "frame": 20, "cross": 16, "raster": 12, "surface": 40, "volume": 20}


@pytest.mark.parametrize("kind", sorted(ARTWORK))
def test_the_sampler_places_exactly_count_points_apart_on_the_artwork(kind: str) -> None:
    count, distance = COUNTS[kind], 1.5
    points = art.sample(ARTWORK[kind], count, distance)
    assert points.shape == (count, 3 if kind in ("surface", "volume") else 2)
    assert art.smallest_distance(points) >= distance
    assert _on_artwork(kind, points).all()
    again = art.sample(ARTWORK[kind], count, distance)
    assert np.array_equal(points, again)  # deterministic
    other = art.sample(ARTWORK[kind], count, distance, seed=1)
    assert other.shape == points.shape and art.smallest_distance(other) >= distance


def test_points_spread_evenly_over_an_area_not_only_its_border() -> None:
    square = art.Region((_square(20.0),), np.array([0]), np.array([False]))
    points = art.sample(square, 64, 1.0)
    # 64 points fit 8 x 8 at 2.86 m in a 20 m square; the sampler keeps most of that (random
    # points would come closer than 0.5 m)...
    assert art.smallest_distance(points) > 0.8 * 20.0 / 7.0
    # ...and fills the middle: a quarter of the area, about a quarter of the points.
    middle = (np.abs(points - 10.0) < 5.0).all(axis=1).sum()
    assert 10 <= middle <= 22


def test_farthest_point_selection_keeps_its_reach() -> None:
    candidates = art.candidates_on(FRAME, 3_000, np.random.default_rng(0))
    order, reach = art.farthest_points(candidates, 30)
    assert np.all(np.diff(reach) <= 1e-12)  # non-increasing
    for k in (5, 17, 30):
        assert art.smallest_distance(candidates[order[:k]]) >= reach[k - 2] - 1e-12


def test_an_impossible_count_names_the_most_found_and_that_many_fit() -> None:
    square = art.Region((_square(10.0),), np.array([0]), np.array([False]))
    with pytest.raises(
        art.InfeasibleCount, match=r"cannot place 60 slots .* most found is \d+"
    ) as info:
        art.sample(square, 60, 3.0)
    found = info.value.found
    # A 4 x 4 grid at 3.33 m fits (the sampler, a heuristic, finds at least 14), and no more
    # than about (10 / 3 + 1)^2 * 1.2 can.
    assert 14 <= found < 30
    points = art.sample(square, found, 3.0)
    assert len(points) == found and art.smallest_distance(points) >= 3.0


def test_empty_and_flat_artwork_are_refused() -> None:
    with pytest.raises(art.ArtworkError, match="no pixel"):
        art.sample(art.Raster(np.zeros((4, 4), dtype=bool), 1.0), 3, 0.1)
    flat = art.Region((np.array([[0, 0], [1, 0], [2, 0.0]]),), np.array([0]), np.array([False]))
    with pytest.raises(art.ArtworkError, match="flat"):
        art.sample(flat, 3, 0.1)
    with pytest.raises(art.ArtworkError, match="no line"):
        art.sample(art.Curves((np.zeros((1, 2)),)), 3, 0.1)


def test_the_volume_test_agrees_with_a_sphere() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=5.0)
    points = np.random.default_rng(3).uniform(-6, 6, size=(4_000, 3))
    inside = art.inside_volume(np.asarray(sphere.triangles), points)
    radius = np.linalg.norm(points, axis=1)
    assert inside[radius < 4.9].all() and not inside[radius > 5.0].any()


# ---------------------------------------------------------------- through the script


def _script(formation: dict[str, Any], drones: int = 16, safety: float = 2.0) -> dict[str, Any]:
    side = int(np.ceil(np.sqrt(drones)))
    homes = [[4.0 * (k % side), 4.0 * (k // side)] for k in range(drones)]
    return {
        "showc": 1,
        "show": {
            "name": "artwork",
            "origin": {"latitude_deg": 47.0, "longitude_deg": 8.0, "altitude_amsl_m": 400.0},
        },
        "fleet": {
            "drones": drones,
            "homes": {"points_m": homes},
            "limits": {
                "max_speed_xy_mps": 8.0,
                "max_speed_up_mps": 4.0,
                "max_speed_down_mps": 3.0,
                "max_accel_mps2": 4.0,
                "min_altitude_m": 2.0,
                "max_altitude_m": 90.0,
            },
            "safety_distance_m": safety,
        },
        "formations": [{"name": "art", "offset_m": [0.0, 0.0, 40.0], **formation}],
        "timeline": {"keyframes": [{"formation": "art", "transition_s": 0.0, "hold_s": 1.0}]},
    }


def _write(tmp_path: Path, data: dict[str, Any], name: str = "show.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _slots(tmp_path: Path, formation: dict[str, Any], drones: int = 16) -> tuple[np.ndarray, float]:
    """The placed slots (drones, 3) of a one-formation show, and the spacing they keep."""
    data = _script(formation, drones)
    show = load_show(_write(tmp_path, data))
    slots = show.formations["art"].slots_m
    assert slots.shape == (drones, 3)
    spacing = artwork_spacing(ShowScript.model_validate(data))
    assert spacing > data["fleet"]["safety_distance_m"]
    assert art.smallest_distance(slots) >= spacing
    return slots, spacing


def _unplace(slots: np.ndarray, formation: dict[str, Any]) -> np.ndarray:
    """Slots back in the artwork's own frame (inverse of offset, rotation, scale)."""
    rotation = rotation_matrix(formation.get("rotation_deg", 0.0))
    offset = np.asarray(formation.get("offset_m", [0.0, 0.0, 40.0]))
    return (slots - offset) @ rotation / formation.get("scale", 1.0)


def _glyphs(text: str, height_m: float) -> tuple[TextPath, np.ndarray, float]:
    """matplotlib's outline of `text`, the centre of its box and the factor to height_m."""
    outline = TextPath((0, 0), text, size=1_000.0, prop=FontProperties(fname=FONT))
    vertices = np.vstack(outline.to_polygons())
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    return outline, (low + high) / 2.0, height_m / float(high[1] - low[1])


def test_filled_text_is_placed_scaled_rotated_and_inside_the_glyphs(tmp_path: Path) -> None:
    formation = {
        "shape": {"text": {"string": "LH", "height_m": 9.0, "count": 20}},
        "offset_m": [5.0, -3.0, 40.0],
        "rotation_deg": 30.0,
        "scale": 2.0,
    }
    slots, _ = _slots(tmp_path, formation, drones=20)
    own = _unplace(slots, formation)
    assert np.abs(own[:, 1]).max() < 1e-9  # vertical: in the x-z plane of the formation
    assert np.abs(own[:, 2]).max() <= 4.5 + 1e-9  # within the 9 m box, centred
    outline, centre, factor = _glyphs("LH", 9.0)
    in_font_units = own[:, [0, 2]] / factor + centre
    assert outline.contains_points(in_font_units).all()


def test_stroked_text_follows_the_outlines_and_horizontal_lies_flat(tmp_path: Path) -> None:
    formation = {
        "shape": {
            "text": {"string": "O", "height_m": 20.0, "count": 16, "mode": "stroke"},
        }
    }
    formation["shape"]["text"]["plane"] = "horizontal"
    slots, _ = _slots(tmp_path, formation)
    assert np.allclose(slots[:, 2], 40.0)  # horizontal: all at the formation's altitude
    outline, centre, factor = _glyphs("O", 20.0)
    rings = [(np.asarray(r) - centre) * factor for r in outline.to_polygons()]
    distance = np.min([_segment_distance(slots[:, :2], r) for r in rings], axis=0)
    assert distance.max() < 0.05  # on the outlines (flattened curves: within a few cm)


def test_a_bundled_font_other_than_the_default(tmp_path: Path) -> None:
    formation = {
        "shape": {"text": {"string": "T", "height_m": 14.0, "count": 8, "font": "DejaVu Serif"}}
    }
    slots, _ = _slots(tmp_path, formation, drones=8)
    assert np.ptp(slots[:, 2]) <= 14.0


def test_a_font_file_beside_the_script_and_one_outside(tmp_path: Path) -> None:
    (tmp_path / "fonts").mkdir()
    (tmp_path / "fonts" / "mine.ttf").write_bytes(FONT.read_bytes())
    text = {"string": "I", "height_m": 20.0, "count": 6, "font_file": "fonts/mine.ttf"}
    _slots(tmp_path, {"shape": {"text": text}}, drones=6)
    text["font_file"] = str(FONT)  # absolute, outside the script's folder
    with pytest.raises(ShowScriptError, match=r"formations\[0\]\.shape\.text\.font_file.*outside"):
        load_show(_write(tmp_path, _script({"shape": {"text": text}}, 6)))
    (tmp_path / "bad.ttf").write_bytes(b"not a font at all")
    text["font_file"] = "bad.ttf"
    with pytest.raises(ShowScriptError, match=r"bad\.ttf.*not a usable font"):
        load_show(_write(tmp_path, _script({"shape": {"text": text}}, 6)))


def _png(path: Path, mode: str = "L") -> None:
    """100 x 50: a lit 40 x 30 block at the left (columns 10-49, rows 10-39)."""
    if mode == "L":
        image = Image.new("L", (100, 50), 0)
        ImageDraw.Draw(image).rectangle([10, 10, 49, 39], fill=255)
        ImageDraw.Draw(image).rectangle([70, 10, 89, 39], fill=60)  # dim: below 0.5
    else:  # white everywhere, opaque only in the block
        image = Image.new("RGBA", (100, 50), (255, 255, 255, 0))
        ImageDraw.Draw(image).rectangle([10, 10, 49, 39], fill=(255, 255, 255, 255))
    image.save(path, format="PNG")


@pytest.mark.parametrize("use", ["brightness", "alpha"])
def test_an_image_gives_slots_on_its_lit_pixels(tmp_path: Path, use: str) -> None:
    _png(tmp_path / "logo.png", "L" if use == "brightness" else "RGBA")
    image = {"file": "logo.png", "width_m": 50.0, "count": 16, "use": use}  # 0.5 m pixels
    slots, _ = _slots(tmp_path, {"shape": {"image": image}})
    u, v = slots[:, 0], slots[:, 2] - 40.0
    # Columns 10-49 of 100 -> u in [-20, 0]; rows 10-39 of 50 -> v in [-7.5, 7.5].
    assert (u >= -20.0).all() and (u <= 0.0).all()
    assert (v >= -7.5).all() and (v <= 7.5).all()
    assert np.allclose(slots[:, 1], 0.0)


def test_an_image_with_nothing_lit_or_not_a_png_names_the_file(tmp_path: Path) -> None:
    Image.new("L", (20, 20), 10).save(tmp_path / "dark.png", format="PNG")
    data = _script({"shape": {"image": {"file": "dark.png", "height_m": 10.0, "count": 4}}}, 4)
    with pytest.raises(ShowScriptError, match=r"dark\.png: no pixel has brightness above"):
        load_show(_write(tmp_path, data))
    Image.new("L", (20, 20), 255).save(tmp_path / "photo.png", format="JPEG")
    data["formations"][0]["shape"]["image"]["file"] = "photo.png"
    with pytest.raises(ShowScriptError, match=r"photo\.png: not a PNG image"):
        load_show(_write(tmp_path, data))
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    data["formations"][0]["shape"]["image"]["file"] = "broken.png"
    with pytest.raises(ShowScriptError, match=r"broken\.png: not a readable PNG"):
        load_show(_write(tmp_path, data))


SVG = """<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100" viewBox="0 0 100 100">
  <g transform="translate(50, 50)"><circle cx="0" cy="0" r="40" fill="none" stroke="black"/></g>
  <path d="M 10 95 Q 50 75 90 95" fill="none" stroke="black"/>
</svg>
"""
SVG_FILL = """<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">
  <path fill-rule="evenodd" d="M 0 0 H 100 V 100 H 0 Z M 30 30 H 70 V 70 H 30 Z"/>
  <polyline points="0,0 50,50" fill="none" stroke="black"/>
</svg>
"""


def test_svg_strokes_follow_its_paths_with_their_transforms(tmp_path: Path) -> None:
    (tmp_path / "drawing.svg").write_text(SVG)
    svg = {"file": "drawing.svg", "width_m": 40.0, "count": 16, "plane": "horizontal"}
    slots, _ = _slots(tmp_path, {"shape": {"svg": svg}})
    # The drawing's box: x 10-90 (the circle), y 10-95 (y down); 80 units -> 40 m.
    xy = slots[:, :2] / 0.5 + np.array([50.0, -52.5])  # back to SVG units, y up
    on_circle = np.abs(np.linalg.norm(xy - [50.0, -50.0], axis=1) - 40.0) < 0.2
    t = np.linspace(0, 1, 2_001)[:, None]  # the quadratic, y flipped
    curve = (1 - t) ** 2 * [10, -95] + 2 * (1 - t) * t * [50, -75] + t**2 * [90, -95]
    on_curve = _segment_distance(xy, curve) < 0.2
    assert (on_circle | on_curve).all() and on_curve.any() and on_circle.sum() >= 8


def test_svg_fill_keeps_out_of_an_even_odd_hole(tmp_path: Path) -> None:
    (tmp_path / "frame.svg").write_text(SVG_FILL)
    svg = {"file": "frame.svg", "width_m": 20.0, "count": 16, "mode": "fill"}
    slots, _ = _slots(tmp_path, {"shape": {"svg": svg}})
    u, v = slots[:, 0], slots[:, 2] - 40.0
    assert (np.abs(u) <= 10.0).all() and (np.abs(v) <= 10.0).all()
    assert not ((np.abs(u) < 4.0) & (np.abs(v) < 4.0)).any()  # the hole: 40-unit square


def test_svg_without_closed_paths_or_unreadable(tmp_path: Path) -> None:
    (tmp_path / "open.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg"><path d="M 0 0 L 10 10"/></svg>'
    )
    data = _script(
        {"shape": {"svg": {"file": "open.svg", "width_m": 10.0, "count": 2, "mode": "fill"}}}, 4
    )
    with pytest.raises(ShowScriptError, match=r"open\.svg: the SVG has no closed path"):
        load_show(_write(tmp_path, data))
    (tmp_path / "bad.svg").write_text("<svg><path d='M 0 0 L 10 10'")
    data["formations"][0]["shape"]["svg"]["file"] = "bad.svg"
    with pytest.raises(ShowScriptError, match=r"bad\.svg: not a readable SVG"):
        load_show(_write(tmp_path, data))


def test_mesh_surface_from_stl_is_scaled_to_its_size(tmp_path: Path) -> None:
    (tmp_path / "box.stl").write_bytes(
        trimesh.creation.box(extents=(2.0, 1.0, 0.5)).export(file_type="stl")
    )
    mesh = {"file": "box.stl", "size_m": 16.0, "count": 24}  # -> 16 x 8 x 4 m
    formation = {"shape": {"mesh": mesh}, "rotation_deg": [0.0, 0.0, 90.0]}
    slots, _ = _slots(tmp_path, formation, drones=24)
    own = _unplace(slots, formation)
    half = np.array([8.0, 4.0, 2.0])
    assert (np.abs(own) <= half + 1e-6).all()
    assert (np.abs(np.abs(own) - half) < 1e-6).any(axis=1).all()  # on a face


def test_mesh_volume_from_obj_is_inside_and_an_open_mesh_is_refused(tmp_path: Path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    (tmp_path / "ball.obj").write_text(sphere.export(file_type="obj"))
    mesh = {"file": "ball.obj", "size_m": 20.0, "count": 20, "mode": "volume"}
    slots, _ = _slots(tmp_path, {"shape": {"mesh": mesh}}, drones=20)
    assert (np.linalg.norm(slots - [0.0, 0.0, 40.0], axis=1) < 10.0).all()
    half = trimesh.Trimesh(sphere.vertices, sphere.faces[: len(sphere.faces) // 2])
    (tmp_path / "open.ply").write_bytes(half.export(file_type="ply"))
    mesh["file"] = "open.ply"
    with pytest.raises(ShowScriptError, match=r"open\.ply: the mesh is not closed"):
        load_show(_write(tmp_path, _script({"shape": {"mesh": mesh}}, 20)))
    mesh["mode"] = "surface"
    _slots(tmp_path, {"shape": {"mesh": mesh}}, drones=20)


def test_meshes_that_are_not_meshes_name_the_file(tmp_path: Path) -> None:
    (tmp_path / "ball.dae").write_text("<xml/>")
    data = _script({"shape": {"mesh": {"file": "ball.dae", "count": 2}}}, 4)
    with pytest.raises(ShowScriptError, match=r"ball\.dae: a mesh is an \.obj, \.stl or \.ply"):
        load_show(_write(tmp_path, data))
    (tmp_path / "empty.stl").write_bytes(b"solid nothing\nendsolid nothing\n")
    data["formations"][0]["shape"]["mesh"]["file"] = "empty.stl"
    with pytest.raises(
        ShowScriptError, match=r"empty\.stl: (the mesh has no triangles|not a readable)"
    ):
        load_show(_write(tmp_path, data))


def test_an_impossible_count_names_the_field_line_and_most_found(tmp_path: Path) -> None:
    data = _script({"shape": {"text": {"string": "I", "height_m": 10.0, "count": 40}}}, 40)
    script = _write(tmp_path, data)
    with pytest.raises(ShowScriptError) as info:
        load_show(script)
    message = str(info.value)
    line = next(
        i for i, text in enumerate(script.read_text().splitlines(), 1) if "count: 40" in text
    )
    assert f"{script}:{line}: formations[0].shape.text.count:" in message
    found = int(message.split("the most the sampler placed is ")[1].split(":")[0])
    assert 1 <= found < 40
    data = _script({"shape": {"text": {"string": "I", "height_m": 10.0, "count": found}}}, found)
    show = load_show(_write(tmp_path, data))
    assert len(show.formations["art"].slots_m) == found


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("../outside.png", "outside"),
        ("/etc/hostname", "outside"),
        ("/dev/zero", "outside"),
        ("missing.png", "No such file"),
    ],
)
def test_artwork_files_are_confined_like_csv_files(
    tmp_path: Path, name: str, expected: str
) -> None:
    (tmp_path.parent / "outside.png").write_bytes(b"")
    data = _script({"shape": {"image": {"file": name, "width_m": 10.0, "count": 2}}}, 4)
    with pytest.raises(
        ShowScriptError, match=rf"formations\[0\]\.shape\.image\.file: cannot use .*{expected}"
    ):
        load_show(_write(tmp_path, data))


def test_special_and_oversized_artwork_files_are_refused_unread(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe.svg")
    data = _script({"shape": {"svg": {"file": "pipe.svg", "width_m": 10.0, "count": 2}}}, 4)
    with pytest.raises(ShowScriptError, match=r"shape\.svg\.file: .*not a regular file"):
        load_show(_write(tmp_path, data))
    with open(tmp_path / "huge.svg", "wb") as handle:
        handle.truncate(64 * 1024 * 1024)  # sparse: nothing is written or read
    data["formations"][0]["shape"]["svg"]["file"] = "huge.svg"
    with pytest.raises(ShowScriptError, match=r"shape\.svg\.file: .*more than the"):
        load_show(_write(tmp_path, data))


def test_schema_refuses_ambiguous_sizes_and_multi_line_text(tmp_path: Path) -> None:
    data = _script(
        {"shape": {"image": {"file": "x.png", "width_m": 10.0, "height_m": 5.0, "count": 2}}}, 4
    )
    with pytest.raises(ShowScriptError, match="exactly one of 'width_m' or 'height_m'"):
        load_show(_write(tmp_path, data))
    data = _script({"shape": {"text": {"string": "A\nB", "height_m": 5.0, "count": 2}}}, 4)
    with pytest.raises(ShowScriptError, match="one line of printable characters"):
        load_show(_write(tmp_path, data))


def test_the_same_script_gives_the_same_slots(tmp_path: Path) -> None:
    formation = {"shape": {"text": {"string": "S", "height_m": 16.0, "count": 12}}}
    first, _ = _slots(tmp_path, formation, drones=12)
    second, _ = _slots(tmp_path, formation, drones=12)
    assert np.array_equal(first, second)


def test_the_bundled_artwork_show_loads_with_64_slots_per_formation() -> None:
    root = Path(__file__).resolve().parent.parent
    show = load_show(root / "shows" / "artwork_show.yaml")
    spacing = artwork_spacing(show.script)
    assert set(show.formations) == {"title", "star", "heart", "torus"}
    for target in show.formations.values():
        assert target.slots_m.shape == (64, 3)
        assert art.smallest_distance(target.slots_m) >= spacing


def test_hostile_svg_and_png_are_refused_with_the_file_named(tmp_path: Path) -> None:
    levels = "".join(
        f'<!ENTITY {b} "{("&" + a + ";") * 10}">' for a, b in zip("abcdefg", "bcdefgh", strict=True)
    )
    (tmp_path / "laughs.svg").write_text(
        f'<?xml version="1.0"?><!DOCTYPE svg [<!ENTITY a "aaaaaaaaaa">{levels}]>'
        '<svg xmlns="http://www.w3.org/2000/svg"><title>&h;</title><path d="M0 0 L9 9"/></svg>'
    )
    data = _script({"shape": {"svg": {"file": "laughs.svg", "width_m": 10.0, "count": 2}}}, 4)
    with pytest.raises(ShowScriptError, match=r"laughs\.svg: not a readable SVG.*amplification"):
        load_show(_write(tmp_path, data))
    Image.new("1", (5_000, 4_000), 0).save(
        tmp_path / "wide.png", format="PNG"
    )  # 20 Mpixel, tiny file
    data = _script({"shape": {"image": {"file": "wide.png", "width_m": 10.0, "count": 2}}}, 4)
    with pytest.raises(ShowScriptError, match=r"wide\.png: the image has 5000 x 4000 pixels, more"):
        load_show(_write(tmp_path, data))
