"""Formations from artwork: how fast the sampler places its slots and how far apart.

For the artwork of shows/artwork_show.yaml (text, PNG, SVG, mesh surface, and the mesh's
volume) at several counts, scaled so that each count fits at the same density: process CPU
time of reading the file and of sampling, and the smallest distance the sampler reached
against the one required (or the most it placed when the count does not fit). Run: .venv/bin/python bench/artwork.py [--counts 64 256 1000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from showc.artwork_file import read_artwork
from showc.script_file import read_data_file
from showc.show import artwork as art
from showc.show.schema import Shape

SCRIPT = Path(__file__).resolve().parent.parent / "shows" / "artwork_show.yaml"
SPACING_M = 3.16  # the bundled show's: 3 m safety distance, 5 %, the planner's margin


def shapes(count: int) -> dict[str, dict[str, object]]:
    """Each kind sized so that `count` slots fit about as loosely as the bundled show's 64."""
    grow = float(np.sqrt(count / 64.0))  # area-like kinds
    return {
        "text fill": {"text": {"string": "HI", "height_m": 28.0 * grow, "count": count}},
        "image": {"image": {"file": "data/star.png", "width_m": 50.0 * grow, "count": count}},
        "svg stroke": {
            "svg": {"file": "data/heart.svg", "width_m": 60.0 * count / 64.0, "count": count}
        },
        "mesh surface": {"mesh": {"file": "data/torus.obj", "size_m": 30.0 * grow, "count": count}},
        "mesh volume": {
            "mesh": {
                "file": "data/torus.obj",
                "size_m": 30.0 * (count / 64.0) ** (1 / 3),
                "count": count,
                "mode": "volume",
            }
        },
    }


def read(name: str, loc: tuple[str | int, ...], limit: int) -> tuple[Path, bytes]:
    return read_data_file(name, SCRIPT, loc, None, None, limit)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[64, 256, 1000])
    args = parser.parse_args()
    print(f"{'artwork':<14}{'count':>7}{'read s':>9}{'sample s':>10}{'min m':>8}{'needed':>8}")
    for count in args.counts:
        for name, spec in shapes(count).items():
            shape = Shape.model_validate(spec)
            start = time.process_time()
            geometry = read_artwork(shape, ("formations", 0, "shape"), read)
            read_s = time.process_time() - start
            assert geometry is not None
            start = time.process_time()
            try:
                points = art.sample(geometry, count, SPACING_M)
                smallest = f"{art.smallest_distance(points):8.2f}"
            except art.InfeasibleCount as exc:
                smallest = f"{'found ' + str(exc.found):>8}"
            sample_s = time.process_time() - start
            print(f"{name:<14}{count:>7}{read_s:>9.2f}{sample_s:>10.2f}{smallest}{SPACING_M:>8.2f}")


if __name__ == "__main__":
    main()
