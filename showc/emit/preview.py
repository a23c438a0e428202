"""`showc preview`: an animation of a compiled show with its lights, as GIF or MP4.

Each frame draws every drone at its exact position at that time (the zero-order-hold
trajectory, `ShowTrajectory.state_at`) in its LED colour (the trajectory's r, g, b,
interpolated between samples) on a dark background; a drone whose lights are off is a dim
grey dot. Views (show frame, metres): `top` (x east right, y north up), `side` (x right, z
up, seen from the south) and `3d` (orthographic, from the south-west, 25 degrees above the
horizon, far drones drawn first). The scale is fixed over the whole show and equal on both
axes. GIF through Pillow, MP4 (H.264) through imageio-ffmpeg's bundled ffmpeg. The file is
written beside its target and renamed into place once complete.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from showc.compiled.show import CompiledShow
from showc.errors import OutputError
from showc.trajectory import ShowTrajectory

View = Literal["top", "side", "3d"]
BACKGROUND = (8, 8, 18)
OFF = (70, 70, 80)  # a drone with its lights off
ZONE = (110, 30, 30)
TEXT = (200, 200, 210)
AZIMUTH_DEG = 35.0  # 3d view: camera around the z axis, from the south-west
ELEVATION_DEG = 25.0
MARGIN = 0.06  # share of the canvas kept free around the show


def frame_times(duration_s: float, fps: float) -> np.ndarray:
    """Times (f,) of the frames: every 1/fps from 0, and the show's last instant."""
    count = math.floor(duration_s * fps + 1e-9) + 1
    times = np.arange(count) / fps
    if times[-1] < duration_s - 1e-9:
        times = np.append(times, duration_s)
    return times


def _project(points_m: np.ndarray, view: View) -> tuple[np.ndarray, np.ndarray]:
    """Screen-plane coordinates (k, 2) (right, up) and depth (k,) (larger is nearer)."""
    x, y, z = points_m[..., 0], points_m[..., 1], points_m[..., 2]
    if view == "top":
        return np.stack([x, y], axis=-1), z
    if view == "side":
        return np.stack([x, z], axis=-1), -y
    az, el = math.radians(AZIMUTH_DEG), math.radians(ELEVATION_DEG)
    right = x * math.cos(az) - y * math.sin(az)
    forward = x * math.sin(az) + y * math.cos(az)  # away from the camera
    up = z * math.cos(el) + forward * math.sin(el)
    return np.stack([right, up], axis=-1), -forward


def _colours(traj: ShowTrajectory, t_s: float) -> np.ndarray:
    """LED colours (n, 3), 0-1, linear between the samples around t_s."""
    times = traj.times_s
    if len(times) == 1:
        return traj.colors_rgb[:, 0]
    k = int(np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, len(times) - 2))
    span = times[k + 1] - times[k]
    w = 0.0 if span <= 0 else float(np.clip((t_s - times[k]) / span, 0.0, 1.0))
    return (1.0 - w) * traj.colors_rgb[:, k] + w * traj.colors_rgb[:, k + 1]


class _Canvas:
    """The fixed mapping from the screen plane (metres) to pixels."""

    def __init__(self, traj: ShowTrajectory, view: View, size: tuple[int, int]) -> None:
        plane, _ = _project(traj.positions_m.reshape(-1, 3), view)
        low, high = plane.min(axis=0), plane.max(axis=0)
        span = np.maximum(high - low, 1.0)
        width, height = size
        usable = np.array([width, height]) * (1.0 - 2.0 * MARGIN)
        self.scale = float(min(usable / span))  # pixels per metre, equal on both axes
        self.centre = (low + high) / 2.0
        self.size = size
        self.view = view

    def pixels(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        plane, depth = _project(points_m, self.view)
        width, height = self.size
        px = width / 2.0 + (plane[:, 0] - self.centre[0]) * self.scale
        py = height / 2.0 - (plane[:, 1] - self.centre[1]) * self.scale
        return np.stack([px, py], axis=1), depth


def render_frames(
    compiled: CompiledShow, view: View, fps: float, size: tuple[int, int]
) -> Iterator[Image.Image]:
    """The animation's frames (RGB images of `size`), one per frame time."""
    traj = compiled.trajectory
    canvas = _Canvas(traj, view, size)
    radius = max(2.0, size[0] / 180.0)
    font = ImageFont.load_default()
    zones = []
    if view == "top":
        for zone in compiled.zones:
            centre, _ = canvas.pixels(np.array([[*zone.center_xy_m, 0.0]]))
            zones.append((float(centre[0, 0]), float(centre[0, 1]), zone.radius_m * canvas.scale))
    for t in frame_times(traj.duration_s, fps):
        positions, _ = traj.state_at(float(traj.times_s[0] + t))
        rgb = _colours(traj, float(traj.times_s[0] + t))
        image = Image.new("RGB", size, BACKGROUND)
        draw = ImageDraw.Draw(image)
        for x, y, r in zones:
            draw.ellipse((x - r, y - r, x + r, y + r), outline=ZONE, width=2)
        xy, depth = canvas.pixels(positions)
        lit = rgb.max(axis=1) > 0.02
        for i in np.argsort(depth, kind="stable"):  # far first
            x, y = xy[i]
            if lit[i]:
                colour = tuple(round(float(c) * 255) for c in np.clip(rgb[i], 0.0, 1.0))
                glow = tuple(int(c * 0.35) + b for c, b in zip(colour, BACKGROUND, strict=True))
                g = radius * 2.2
                draw.ellipse((x - g, y - g, x + g, y + g), fill=glow)
                draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=colour)
            else:
                r = radius * 0.6
                draw.ellipse((x - r, y - r, x + r, y + r), fill=OFF)
        draw.text(
            (8, size[1] - 18), f"{compiled.name}  t = {t:6.2f} s  ({view})", fill=TEXT, font=font
        )
        yield image


def write_preview(
    compiled: CompiledShow,
    path: Path,
    *,
    fps: float = 10.0,
    view: View = "3d",
    size: tuple[int, int] = (640, 480),
) -> int:
    """Write the animation to `path` (.gif or .mp4); returns the number of frames."""
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise OutputError(f"{path}: a preview is a .gif or an .mp4 file")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"{path}: the folder {folder} does not exist")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=folder)
    os.close(handle)
    staged = Path(temporary)
    umask = os.umask(0)
    os.umask(umask)
    staged.chmod(0o666 & ~umask)  # as any file the user writes, not mkstemp's 0600
    try:
        frames = render_frames(compiled, view, fps, size)
        if suffix == ".gif":
            count = _write_gif(frames, staged, fps)
        else:
            count = _write_mp4(frames, staged, fps, size)
        staged.replace(path)
    except OSError as exc:
        raise OutputError(f"{path}: could not write the preview: {exc}") from exc
    finally:
        staged.unlink(missing_ok=True)
    return count


def _write_gif(frames: Iterator[Image.Image], path: Path, fps: float) -> int:
    first = next(frames)
    rest = list(frames)
    # Every frame kept (its clock differs), one GIF delay per frame, looping.
    first.save(
        path,
        format="GIF",
        save_all=True,
        append_images=rest,
        duration=round(1000.0 / fps),
        loop=0,
        optimize=False,
    )
    return 1 + len(rest)


def _write_mp4(frames: Iterator[Image.Image], path: Path, fps: float, size: tuple[int, int]) -> int:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        macro_block_size=16,
        output_params=["-f", "mp4"],
    )
    writer.send(None)
    count = 0
    try:
        for frame in frames:
            writer.send(frame.tobytes())
            count += 1
    finally:
        writer.close()
    return count
