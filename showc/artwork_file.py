"""Reading artwork for formations: fonts, PNG images, SVG drawings and meshes, into the
core's geometry (`showc.show.artwork`), in metres, centred on the formation's origin.

The edge between files and the sampler: fonts through matplotlib (its bundled DejaVu fonts,
or a TrueType/OpenType file), PNG through Pillow, SVG through svgelements (transforms
applied, y flipped to point up), OBJ/STL/PLY through trimesh. Files are found, confined and
size-limited by the caller (`showc.script_file`, as for CSV formations); what is wrong
inside a file is a ShowScriptError naming that file.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np

from showc.errors import Problem, ShowScriptError
from showc.show.artwork import (
    Artwork,
    ArtworkError,
    Curves,
    Raster,
    Region,
    Surface,
    Volume,
    triangle_areas,
)
from showc.show.schema import (
    BUNDLED_FONTS,
    MAX_EXTENT_M,
    ImageShape,
    MeshShape,
    Shape,
    SvgShape,
    TextShape,
)

Loc = tuple[str | int, ...]
# read(name, loc, limit) -> (path, bytes): a data file named at the script's field `loc`.
ReadData = Callable[[str, Loc, int], tuple[Path, bytes]]

MAX_FONT_BYTES = 32 * 1024 * 1024
MAX_IMAGE_BYTES = 32 * 1024 * 1024
MAX_IMAGE_PIXELS = 4096 * 4096
MAX_SVG_BYTES = 8 * 1024 * 1024
MAX_MESH_BYTES = 32 * 1024 * 1024
MESH_TYPES = ("obj", "stl", "ply")
_FONT_SIZE = 1_000.0  # glyphs are flattened at this size (font units), then scaled
_SEGMENT_POINTS = 32  # points per SVG curve or arc segment


def read_artwork(shape: Shape, loc: Loc, read: ReadData) -> Artwork | None:
    """The geometry of an artwork shape at `loc` (formations[i].shape), None for the
    other shapes."""
    if shape.text is not None:
        return read_text(shape.text, (*loc, "text"), read)
    if shape.image is not None:
        return read_image(shape.image, (*loc, "image"), read)
    if shape.svg is not None:
        return read_svg(shape.svg, (*loc, "svg"), read)
    if shape.mesh is not None:
        return read_mesh(shape.mesh, (*loc, "mesh"), read)
    return None


def _fail(path: Path, message: str) -> ShowScriptError:
    return ShowScriptError(path, [Problem("", message)])


def _fit(rings: list[np.ndarray], size_m: float, axis: int) -> tuple[np.ndarray, float]:
    """The centre (2,) of the rings' bounding box and the factor that makes its extent along
    `axis` (0 width, 1 height) `size_m`; ArtworkError when that extent is zero."""
    points = np.vstack(rings)
    low, high = points.min(axis=0), points.max(axis=0)
    extent = float(high[axis] - low[axis])
    if not extent > 0.0:
        raise ArtworkError(f"the drawing has no {('width', 'height')[axis]} to scale")
    factor = size_m / extent
    if float(np.max(high - low)) * factor > 2 * MAX_EXTENT_M:
        raise ArtworkError(f"scaled to {size_m:g} m the drawing is larger than {MAX_EXTENT_M:g} m")
    return (low + high) / 2.0, factor


def read_text(spec: TextShape, loc: Loc, read: ReadData) -> Artwork:
    """The glyph outlines of `spec.string`: a region (fill, non-zero winding as fonts draw)
    or their outlines as closed curves (stroke); the text's box is `height_m` high."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.textpath import TextPath

    if spec.font_file is not None:
        path, _ = read(spec.font_file, (*loc, "font_file"), MAX_FONT_BYTES)  # confined, bounded
    else:
        import matplotlib

        path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / BUNDLED_FONTS[spec.font]
    try:
        outline = TextPath(
            (0.0, 0.0), spec.string, size=_FONT_SIZE, prop=FontProperties(fname=path)
        )
        rings = [np.asarray(r, dtype=float) for r in outline.to_polygons(closed_only=True)]
    except (RuntimeError, OSError, ValueError) as exc:
        raise _fail(path, f"not a usable font: {exc}") from None
    rings = [r for r in rings if len(r) >= 3]
    if not rings:
        raise ShowScriptError(
            path, [Problem("", f"the font draws nothing for the text {spec.string!r}")]
        )
    try:
        centre, factor = _fit(rings, spec.height_m, axis=1)
    except ArtworkError as exc:
        raise _fail(path, str(exc)) from None
    placed = tuple((r - centre) * factor for r in rings)
    if spec.mode == "stroke":
        return Curves(placed)
    return Region(placed, np.zeros(len(placed), dtype=int), np.array([False]))


def read_image(spec: ImageShape, loc: Loc, read: ReadData) -> Raster:
    """The pixels of a PNG brighter than the threshold (luminance times alpha), or with
    alpha above it; the whole image is width_m wide or height_m high."""
    from PIL import Image, UnidentifiedImageError

    path, data = read(spec.file, (*loc, "file"), MAX_IMAGE_BYTES)
    try:
        with Image.open(io.BytesIO(data)) as image:
            if image.format != "PNG":
                raise _fail(path, f"not a PNG image (Pillow reads it as {image.format})")
            width, height = image.size
            if width * height > MAX_IMAGE_PIXELS:
                raise _fail(
                    path,
                    f"the image has {width} x {height} pixels, more than the "
                    f"{MAX_IMAGE_PIXELS:,} allowed",
                )
            rgba = image.convert("RGBA")
            alpha = np.asarray(rgba.getchannel("A"), dtype=float) / 255.0
            luma = np.asarray(rgba.convert("L"), dtype=float) / 255.0
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as exc:
        raise _fail(path, f"not a readable PNG image: {exc}") from None
    value = alpha if spec.use == "alpha" else luma * alpha
    mask = value > spec.threshold
    if not mask.any():
        raise _fail(
            path, f"no pixel has {spec.use} above the threshold {spec.threshold:g}: nothing to draw"
        )
    pixel_m = spec.width_m / width if spec.width_m is not None else spec.height_m / height  # type: ignore[operator]
    return Raster(mask, float(pixel_m))


def _svg_polylines(element: object) -> list[tuple[np.ndarray, bool]]:
    """The subpaths of one SVG shape as polylines (k, 2) in SVG units (y down), each with
    whether it is closed."""
    import svgelements as svg

    out: list[tuple[np.ndarray, bool]] = []
    points: list[np.ndarray] = []
    closed = False

    def flush() -> None:
        if len(points) >= 2:
            out.append((np.vstack(points), closed))

    for segment in svg.Path(element):
        if isinstance(segment, svg.Move):
            flush()
            points, closed = [np.array([[segment.end.x, segment.end.y]], dtype=float)], False
        elif isinstance(segment, svg.Close):
            if points:
                points.append(np.array([[segment.end.x, segment.end.y]], dtype=float))
            closed = True
        elif isinstance(segment, svg.Line):
            points.append(np.array([[segment.end.x, segment.end.y]], dtype=float))
        else:  # curves and arcs
            t = np.linspace(0.0, 1.0, _SEGMENT_POINTS + 1)[1:]
            points.append(np.asarray(segment.npoint(t), dtype=float).reshape(-1, 2))
    flush()
    return out


def read_svg(spec: SvgShape, loc: Loc, read: ReadData) -> Artwork:
    """The shapes and paths of an SVG: along them (stroke) or inside their closed subpaths by
    each shape's fill-rule (fill); the drawing's box is width_m wide or height_m high."""
    import svgelements as svg

    path, data = read(spec.file, (*loc, "file"), MAX_SVG_BYTES)
    shapes: list[tuple[list[tuple[np.ndarray, bool]], bool]] = []
    try:
        document = svg.SVG.parse(io.BytesIO(data))
        for element in document.elements():
            if isinstance(element, svg.Shape):
                evenodd = str(element.values.get("fill-rule", "nonzero")).strip() == "evenodd"
                shapes.append((_svg_polylines(element), evenodd))
    except Exception as exc:  # svgelements raises what its XML and number parsers raise
        raise _fail(path, f"not a readable SVG file: {type(exc).__name__}: {exc}") from None
    flip = np.array([1.0, -1.0])  # SVG's y points down
    if spec.mode == "stroke":
        lines = [line * flip for subpaths, _ in shapes for line, _ in subpaths]
        if not lines:
            raise _fail(path, "the SVG draws no path or shape")
        centre, factor = _fitted(path, lines, spec)
        return Curves(tuple((line - centre) * factor for line in lines))
    rings: list[np.ndarray] = []
    owner: list[int] = []
    rules: list[bool] = []
    for subpaths, evenodd in shapes:
        closed = [line * flip for line, is_closed in subpaths if is_closed and len(line) >= 3]
        if closed:
            rings += closed
            owner += [len(rules)] * len(closed)
            rules.append(evenodd)
    if not rings:
        raise _fail(path, "the SVG has no closed path or shape to fill (use mode: stroke)")
    centre, factor = _fitted(path, rings, spec)
    return Region(
        tuple((r - centre) * factor for r in rings),
        np.asarray(owner, dtype=int),
        np.asarray(rules, dtype=bool),
    )


def _fitted(path: Path, rings: list[np.ndarray], spec: SvgShape) -> tuple[np.ndarray, float]:
    try:
        if spec.width_m is not None:
            return _fit(rings, spec.width_m, axis=0)
        return _fit(rings, spec.height_m, axis=1)  # type: ignore[arg-type]
    except ArtworkError as exc:
        raise _fail(path, str(exc)) from None


def read_mesh(spec: MeshShape, loc: Loc, read: ReadData) -> Artwork:
    """A mesh's triangles, centred on its bounding box and scaled so that its largest side is
    `size_m` (model units as metres without it): its surface, or its inside (closed meshes)."""
    import trimesh

    path, data = read(spec.file, (*loc, "file"), MAX_MESH_BYTES)
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in MESH_TYPES:
        raise _fail(path, f"a mesh is an .obj, .stl or .ply file, not '.{suffix}'")
    try:
        # No resolver: an OBJ's material library or textures are never opened.
        mesh = trimesh.load(io.BytesIO(data), file_type=suffix, force="mesh", process=True)
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"it holds a {type(mesh).__name__}, not a triangle mesh")
        triangles = np.asarray(mesh.triangles, dtype=np.float64).reshape(-1, 3, 3)
    except Exception as exc:  # trimesh's loaders raise what their parsers raise
        raise _fail(path, f"not a readable .{suffix} mesh: {type(exc).__name__}: {exc}") from None
    if len(triangles) == 0 or not np.all(np.isfinite(triangles)):
        raise _fail(
            path, "the mesh has no triangles" if len(triangles) == 0 else "non-finite vertices"
        )
    low, high = triangles.reshape(-1, 3).min(axis=0), triangles.reshape(-1, 3).max(axis=0)
    largest = float(np.max(high - low))
    if not largest > 0.0 or float(triangle_areas(triangles).sum()) <= 0.0:
        raise _fail(path, "the mesh has no surface area")
    factor = spec.size_m / largest if spec.size_m is not None else 1.0
    if largest * factor > 2 * MAX_EXTENT_M:
        raise _fail(path, f"the mesh is larger than {MAX_EXTENT_M:g} m")
    placed = (triangles - (low + high) / 2.0) * factor
    if spec.mode == "surface":
        return Surface(placed)
    if not mesh.is_watertight:
        raise _fail(
            path, "the mesh is not closed (watertight): it has no inside to fill; use mode: surface"
        )
    return Volume(placed)
