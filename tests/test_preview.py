"""`showc preview`: an animation of the compiled show with its lights (GIF and MP4)."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from showc.cli import app
from showc.emit.preview import BACKGROUND, frame_times

runner = CliRunner()


def _near(frame: np.ndarray, rgb: tuple[int, int, int], tolerance: int = 40) -> int:
    """Pixels of frame (h, w, 3) within `tolerance` of the colour on every channel."""
    return int((np.abs(frame.astype(int) - np.array(rgb)).max(axis=2) <= tolerance).sum())


def test_frame_times_cover_the_show():
    assert len(frame_times(5.0, 10.0)) == 51
    times = frame_times(5.05, 10.0)
    assert len(times) == 52 and times[-1] == pytest.approx(5.05)
    assert len(frame_times(0.0, 10.0)) == 1


@pytest.mark.parametrize("view", ["top", "side", "3d"])
def test_gif_has_a_frame_per_tick_and_shows_the_lights(compiled_paper: Path, tmp_path: Path, view):
    target = tmp_path / f"show_{view}.gif"
    result = runner.invoke(
        app, ["preview", str(compiled_paper), "-o", str(target), "--fps", "10", "--view", view]
    )
    assert result.exit_code == 0, result.output
    assert "51 frames" in result.stdout
    with Image.open(target) as gif:
        assert gif.n_frames == 51  # 5 s at 10 fps, both ends
        assert gif.size == (640, 480)
        gif.seek(0)
        first = np.asarray(gif.convert("RGB"))
        gif.seek(50)
        last = np.asarray(gif.convert("RGB"))
    # The paper show starts in its blue grid (#3060ff) and ends in the orange circle (#ff8020).
    blue, orange = (0x30, 0x60, 0xFF), (0xFF, 0x80, 0x20)
    assert _near(first, blue) > 16 * 10 and _near(first, orange) == 0
    assert _near(last, orange) > 16 * 10 and _near(last, blue) == 0
    # The rest is the dark background.
    assert _near(last, BACKGROUND, 4) > 0.9 * last.shape[0] * last.shape[1]


def test_mp4_has_the_expected_frames(compiled_paper: Path, tmp_path: Path):
    target = tmp_path / "show.mp4"
    result = runner.invoke(
        app, ["preview", str(compiled_paper), "-o", str(target), "--fps", "20", "--width", "320"]
    )
    assert result.exit_code == 0, result.output
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(target))
    assert frames == 101
    reader = imageio_ffmpeg.read_frames(str(target))
    meta = reader.__next__()
    assert tuple(meta["size"]) == (320, 240)
    last = None
    for raw in reader:
        last = raw
    assert last is not None
    frame = np.frombuffer(last, dtype=np.uint8).reshape(240, 320, 3)
    assert _near(frame, (0xFF, 0x80, 0x20), 60) > 16  # the orange circle, through H.264


def test_default_output_and_bad_suffix(compiled_paper: Path, tmp_path: Path):
    result = runner.invoke(app, ["preview", str(compiled_paper), "--fps", "2"])
    assert result.exit_code == 0, result.output
    assert (compiled_paper / "preview.gif").is_file()
    (compiled_paper / "preview.gif").unlink()
    bad = tmp_path / "show.avi"
    result = runner.invoke(app, ["preview", str(compiled_paper), "-o", str(bad)])
    assert result.exit_code == 6
    assert "a preview is a .gif or an .mp4 file" in result.output
    assert not bad.exists() and not list(tmp_path.glob(".show.avi*"))
    result = runner.invoke(app, ["preview", str(tmp_path / "missing")])
    assert result.exit_code != 0
