"""Regenerates the artwork of shows/artwork_show.yaml: star.png, heart.svg, torus.obj.

    .venv/bin/python shows/data/make_artwork.py

Deterministic: the same files every run (Pillow draws the PNG, the SVG is written as text,
trimesh builds the torus).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent


def star_png(path: Path, size: int = 160) -> None:
    """A white five-pointed star on black, a ring around it (brightness > 0.5)."""
    image = Image.new("L", (size, size), 0)
    draw = ImageDraw.Draw(image)
    centre = size / 2.0
    angles = np.pi / 2.0 + np.arange(10) * np.pi / 5.0
    radii = np.where(np.arange(10) % 2 == 0, 0.46 * size, 0.2 * size)
    points = [
        (centre + r * np.cos(a), centre - r * np.sin(a)) for r, a in zip(radii, angles, strict=True)
    ]
    draw.polygon(points, fill=255)
    image.save(path, format="PNG", optimize=True)


def heart_svg(path: Path) -> None:
    """A heart outline (cubic Béziers) with a circle inside it (arcs), moved by a transform."""
    heart = (
        "M 50 30 C 50 10, 90 10, 90 40 C 90 65, 60 80, 50 95 "
        "C 40 80, 10 65, 10 40 C 10 10, 50 10, 50 30 Z"
    )
    path.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="100" height="100" '
        'viewBox="0 0 100 100">\n'
        f'  <path d="{heart}" fill="none" stroke="white"/>\n'
        '  <g transform="translate(50, 45)">'
        '<circle cx="0" cy="0" r="12" fill="none" stroke="white"/></g>\n'
        "</svg>\n",
        encoding="utf-8",
    )


def torus_obj(path: Path) -> None:
    """A torus (major radius 1, minor 0.4, model units) as a Wavefront OBJ."""
    mesh = trimesh.creation.torus(
        major_radius=1.0, minor_radius=0.4, major_sections=32, minor_sections=12
    )
    path.write_text(mesh.export(file_type="obj"), encoding="utf-8")


if __name__ == "__main__":
    star_png(HERE / "star.png")
    heart_svg(HERE / "heart.svg")
    torus_obj(HERE / "torus.obj")
