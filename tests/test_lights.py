"""Light programs: colours, fades, gradients, images, CSVs and strobes, evaluated exactly; the
colours follow the assignment; parked drones are off; bad programs are refused at their
field; a compiled show's CSVs and /scene carry the program's colours."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from test_mcap_support import read_back

from showc.errors import ShowScriptError
from showc.plan.show_plan import plan_show
from showc.script_file import load_show
from showc.show import lights
from showc.show.schema import Fade, Strobe
from tests.conftest import base_script

RED, GREEN, BLUE = np.eye(3)
STEP = 0.1


def _script(formation_lights: dict[str, Any] | None = None, **formation: Any) -> dict[str, Any]:
    """The base show (4 drones: takeoff 0-4 s, square 4-8 + hold 8-9, line 9-13 + hold
    13-14, landing) with `lights` (and other keys) on its second formation, the line."""
    data = base_script()
    line = data["formations"][1]
    line.pop("color")
    line.update(formation)
    if formation_lights is not None:
        line["lights"] = formation_lights
    return data


def _line_slots(show: Any) -> np.ndarray:
    return show.formations["line"].slots_m


def _refused(write_script, data: dict[str, Any] | str) -> list[tuple[str, str, int | None]]:
    with pytest.raises(ShowScriptError) as caught:
        load_show(write_script(data))
    return [(p.field, p.message, p.line) for p in caught.value.problems]


# --- evaluation at chosen times ------------------------------------------------------------


def test_a_fade_in_the_transition_is_halfway_at_its_midpoint():
    drones = lights.look(
        np.array([RED]), Fade(during="transition", start_s=1.0, duration_s=2.0), None
    )
    times = np.array([0.0, 1.0, 1.5, 2.0, 3.0, 4.0])
    got = lights.evaluate(drones, np.array([BLUE]), 4.0, times)[0]
    assert np.allclose(got[0], BLUE) and np.allclose(got[1], BLUE)
    assert np.allclose(got[2], 0.25 * RED + 0.75 * BLUE)
    assert np.allclose(got[3], 0.5 * RED + 0.5 * BLUE)  # the midpoint
    assert np.allclose(got[4], RED) and np.allclose(got[5], RED)


def test_a_fade_in_the_hold_starts_after_the_transition_with_its_offset():
    drones = lights.look(np.array([GREEN]), Fade(during="hold", start_s=0.5, duration_s=1.0), None)
    got = lights.evaluate(drones, np.array([RED]), 4.0, np.array([2.0, 4.0, 4.5, 5.0, 5.5, 9.0]))[0]
    assert np.allclose(got[:3], RED)  # the whole transition and the hold's first 0.5 s
    assert np.allclose(got[3], 0.5 * GREEN + 0.5 * RED)
    assert np.allclose(got[4:], GREEN)


def test_without_a_fade_the_colour_blends_over_the_whole_transition():
    drones = lights.look(np.array([RED]), None, None)
    got = lights.evaluate(drones, np.zeros((1, 3)), 4.0, np.array([0.0, 1.0, 4.0, 5.0]))[0]
    assert np.allclose(got, [0 * RED, 0.25 * RED, RED, RED])


def test_a_cut_is_a_fade_of_zero_duration():
    drones = lights.look(np.array([RED]), Fade(start_s=2.0, duration_s=0.0), None)
    got = lights.evaluate(drones, np.array([BLUE]), 4.0, np.array([1.9, 2.0, 2.1]))[0]
    assert np.allclose(got, [BLUE, RED, RED])


def test_a_strobe_is_on_for_its_duty_of_each_period_from_the_hold_start_and_phase():
    strobe = Strobe(period_s=0.4, duty=0.5, phase_s=0.1)
    drones = lights.look(np.array([RED]), None, strobe)
    hold = 4.0 + STEP * np.arange(9)  # the hold starts at t = 4 s
    got = lights.evaluate(drones, np.zeros((1, 3)), 4.0, hold)[0]
    on = got[:, 0] == 1.0
    # A period starts at 4.1 s: on 4.1, 4.2; off 4.3, 4.4; on 4.5, 4.6; off 4.7, 4.8.
    assert on.tolist() == [False, True, True, False, False, True, True, False, False]
    assert np.all(got[~on] == 0.0)


# --- colour sources over a formation -------------------------------------------------------


def test_a_gradient_runs_from_its_first_colour_at_one_end_to_the_other_at_the_other(write_script):
    # The line's slots are at local x = -6, -2, 2, 6; yawed 90 degrees they run along y.
    show = load_show(
        write_script(
            _script(
                {"gradient": {"from": "#ff0000", "to": [0, 0, 255], "axis": "x"}}, rotation_deg=90.0
            )
        )
    )
    slots = _line_slots(show)
    assert np.ptp(slots[:, 0]) < 1e-9  # along y in the show frame
    rgb = show.formations["line"].lights.slots.rgb
    assert np.allclose(rgb[0], RED) and np.allclose(rgb[3], BLUE)
    assert np.allclose(rgb[1], (2 * RED + BLUE) / 3) and np.allclose(rgb[2], (RED + 2 * BLUE) / 3)


def test_a_radial_gradient_from_the_centre(write_script):
    data = _script({"radial": {"from": "#ffffff", "to": "#000000", "radius_m": 12.0}})
    data["formations"][1]["shape"] = {"line": {"count": 3, "spacing_m": 6.0}}
    data["fleet"]["parking_m"] = [[30.0, 30.0, 10.0]]
    rgb = load_show(write_script(data)).formations["line"].lights.slots.rgb
    assert np.allclose(rgb[:, 0], [0.5, 1.0, 0.5])  # 6 m from the centre of a 12 m radius


def _png(path: Path, rgba: list[list[tuple[int, int, int, int]]]) -> None:
    Image.fromarray(np.asarray(rgba, dtype=np.uint8), "RGBA").save(path)


def test_colours_sampled_from_a_png_at_the_slots_projected_positions(write_script, tmp_path):
    # A 3 x 2 picture on a grid of 2 rows (y) x 3 columns (x): row 0 of the image is the top (+y).
    top = [(255, 0, 0, 255), (0, 255, 0, 255), (0, 0, 255, 255)]
    bottom = [(255, 255, 255, 255), (255, 255, 0, 0), (200, 100, 50, 128)]
    _png(tmp_path / "picture.png", [top, bottom])
    data = base_script()
    data["fleet"]["drones"] = 6
    data["fleet"]["homes"] = {"grid": {"rows": 2, "columns": 3, "spacing_m": 4.0}}
    data["formations"][0]["shape"] = {"grid": {"rows": 2, "columns": 3, "spacing_m": 4.0}}
    data["formations"][1] = {
        "name": "picture",
        "shape": {"grid": {"rows": 2, "columns": 3, "spacing_m": 4.0}},
        "offset_m": [4.0, 2.0, 10.0],
        "lights": {"image": {"png": "picture.png", "plane": "xy"}},
    }
    data["timeline"]["keyframes"][1]["formation"] = "picture"
    show = load_show(write_script(data))
    target = show.formations["picture"]
    rgb = target.lights.slots.rgb
    for k, slot in enumerate(target.slots_m):
        column = round(float(slot[0]) / 4.0)
        row = 0 if slot[1] > 2.0 else 1
        r, g, b, a = (top, bottom)[row][column]
        assert np.allclose(rgb[k], np.array([r, g, b]) / 255 * (a / 255)), (k, slot)


def test_colours_one_per_slot_from_a_csv(write_script, tmp_path):
    (tmp_path / "colours.csv").write_text(
        "r,g,b\n255,0,0\n# a comment\n#00ff00\n0,0,255\n 10, 20, 30\n"
    )
    show = load_show(write_script(_script({"csv": "colours.csv"})))
    rgb = show.formations["line"].lights.slots.rgb
    assert np.allclose(rgb, [RED, GREEN, BLUE, np.array([10, 20, 30]) / 255])


# --- the planned show: assignment, parts, parking ------------------------------------------


def _hold_sample(trajectory: Any, t_s: float) -> int:
    return int(np.argmin(np.abs(trajectory.times_s - t_s)))


def test_colours_follow_the_drones_assigned_slots(write_script):
    data = _script({"gradient": {"from": "#ff0000", "to": "#0000ff"}})
    # Homes in an order unrelated to the line's: drone i does not take slot i.
    data["fleet"]["homes"] = {"points_m": [[8.0, 0.0], [0.0, 0.0], [12.0, 0.0], [4.0, 0.0]]}
    show = load_show(write_script(data))
    trajectory = plan_show(show).trajectory
    k = _hold_sample(trajectory, 13.5)  # holding the line
    slots = _line_slots(show)
    rgb = show.formations["line"].lights.slots.rgb
    taken = [
        int(np.argmin(np.linalg.norm(slots - p, axis=1))) for p in trajectory.positions_m[:, k]
    ]
    assert taken != list(range(4))
    assert np.allclose(trajectory.colors_rgb[:, k], rgb[taken])


def test_group_and_slot_parts(write_script):
    parts = [
        {"slots": ["0-1"], "color": "#00ff00"},
        {"group": "lead", "color": "#0000ff", "strobe": {"period_s": 0.2, "duty": 0.5}},
    ]
    data = _script({"color": "#ff0000", "parts": parts})
    data["groups"] = [{"name": "lead", "drones": [3]}]
    show = load_show(write_script(data))
    trajectory = plan_show(show).trajectory
    slots = _line_slots(show)
    for t, lead_on in ((13.0, True), (13.1, False), (13.2, True)):
        k = _hold_sample(trajectory, t)
        for drone in range(4):
            slot = int(np.argmin(np.linalg.norm(slots - trajectory.positions_m[drone, k], axis=1)))
            want = (BLUE * lead_on) if drone == 3 else (GREEN if slot <= 1 else RED)
            assert np.allclose(trajectory.colors_rgb[drone, k], want), (t, drone, slot)


def test_parked_drones_are_off_and_fade_out_with_the_formation(write_script):
    data = _script({"color": "#ff0000", "fade": {"during": "hold", "duration_s": 1.0}})
    data["formations"][1]["shape"] = {"line": {"count": 3, "spacing_m": 4.0}}
    data["fleet"]["parking_m"] = [[2.0, 8.0, 10.0]]
    show = load_show(write_script(data))
    trajectory = plan_show(show).trajectory
    k_end = _hold_sample(trajectory, 14.0)
    parked = int(
        np.argmin(np.linalg.norm(trajectory.positions_m[:, k_end] - [2.0, 8.0, 10.0], axis=1))
    )
    before = trajectory.colors_rgb[parked, _hold_sample(trajectory, 13.0)]  # the square's white
    assert np.allclose(before, 1.0)
    assert np.allclose(trajectory.colors_rgb[parked, _hold_sample(trajectory, 13.5)], 0.5)
    assert np.allclose(trajectory.colors_rgb[parked, k_end], 0.0)
    others = [d for d in range(4) if d != parked]
    assert np.allclose(trajectory.colors_rgb[others, k_end], RED)


def test_the_first_formation_fades_in_from_off_when_the_show_starts_in_it(write_script):
    data = base_script()
    data["timeline"] = {
        "keyframes": [
            {"formation": "square", "hold_s": 2.0},
            {"formation": "line", "transition_s": 4.0},
        ]
    }
    data["formations"][0]["lights"] = {
        "color": "#00ff00",
        "fade": {"during": "hold", "duration_s": 2.0},
    }
    trajectory = plan_show(load_show(write_script(data))).trajectory
    assert np.allclose(trajectory.colors_rgb[:, _hold_sample(trajectory, 1.0)], 0.5 * GREEN)


# --- refused programs name their field -----------------------------------------------------


@pytest.mark.parametrize(
    ("lights_", "field", "words"),
    [
        (
            {"color": "#ff0000", "gradient": {"from": "#ff0000", "to": "#00ff00"}},
            "formations[1].lights",
            "at most one",
        ),
        ({"strobe": {"period_s": "0.4"}}, "formations[1].lights.strobe.period_s", "valid number"),
        (
            {"strobe": {"period_s": 0.4, "duty": 1.5}},
            "formations[1].lights.strobe.duty",
            "less than 1",
        ),
        ({"strobe": {"period_s": 0.25}}, "formations[1].lights.strobe", "whole number"),
        ({"fade": {"duration_s": 5.0}}, "formations[1].lights.fade", "4 s transition"),
        (
            {"fade": {"during": "hold", "start_s": 0.5, "duration_s": 1.0}},
            "formations[1].lights.fade",
            "1 s hold",
        ),
        (
            {"fade": {"during": "sometimes", "duration_s": 1.0}},
            "formations[1].lights.fade.during",
            "transition",
        ),
        (
            {"gradient": {"from": "#ff0000", "to": "#zz0000"}},
            "formations[1].lights.gradient.to",
            "hex",
        ),
        (
            {"gradient": {"from": "#ff0000", "to": "#00ff00", "axis": [0.0, 0.0, 0.0]}},
            "formations[1].lights.gradient.axis",
            "zero",
        ),
        (
            {"parts": [{"slots": ["2-9"], "color": "#ff0000"}]},
            "formations[1].lights.parts[0].slots",
            "slot 9 does not exist",
        ),
        (
            {"parts": [{"group": "nobody", "color": "#ff0000"}]},
            "formations[1].lights.parts[0].group",
            "unknown group",
        ),
        (
            {"parts": [{"color": "#ff0000"}]},
            "formations[1].lights.parts[0]",
            "exactly one of 'slots' or 'group'",
        ),
        ({"blink": {"period_s": 1.0}}, "formations[1].lights.blink", "unknown key"),
        ({"image": {"png": "../elsewhere.png"}}, "formations[1].lights.image.png", "outside"),
        ({"csv": "missing.csv"}, "formations[1].lights.csv", "cannot use"),
    ],
)
def test_bad_programs_are_refused_at_their_field(write_script, lights_, field, words):
    problems = _refused(write_script, _script(lights_))
    assert any(f == field and words in m and line is not None for f, m, line in problems), problems


def test_a_colour_given_twice_is_refused(write_script):
    problems = _refused(write_script, _script({"color": "#00ff00"}, color="#ff0000"))
    assert [(f, "not both" in m) for f, m, _ in problems] == [("formations[1].color", True)]


def test_bad_light_files_are_refused_naming_the_file_and_row(write_script, tmp_path):
    (tmp_path / "fake.png").write_bytes(b"not a picture at all")
    with pytest.raises(ShowScriptError, match=r"fake\.png: not a PNG image"):
        load_show(write_script(_script({"image": {"png": "fake.png"}})))
    (tmp_path / "short.csv").write_text("255,0,0\n0,255,0\n")
    problems = _refused(write_script, _script({"csv": "short.csv"}))
    assert (
        problems[0][0] == "formations[1].lights.csv" and "2 colours for 4 slots" in problems[0][1]
    )
    (tmp_path / "bad.csv").write_text("255,0,0\n0,256,0\n")
    with pytest.raises(ShowScriptError, match=r"bad\.csv:2: expected a colour per row"):
        load_show(write_script(_script({"csv": "bad.csv"})))


# --- a compiled show carries the colours ---------------------------------------------------


def test_a_compiled_shows_csv_and_scene_carry_the_programs_colours(write_script, tmp_path):
    from showc.compile import CompileOptions, compile_show

    data = _script(
        {"gradient": {"from": "#ff0000", "to": "#0000ff"}, "strobe": {"period_s": 0.4, "duty": 0.5}}
    )
    result = compile_show(write_script(data), tmp_path / "out", CompileOptions(workers=1))
    trajectory = result.plan.trajectory
    k_on, k_off = _hold_sample(trajectory, 13.0), _hold_sample(trajectory, 13.2)
    slots = _line_slots(result.show)
    rgb = result.show.formations["line"].lights.slots.rgb
    for drone in range(4):
        with open(tmp_path / "out" / "drones" / f"drone_{drone + 1:03d}.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        on = np.array([float(rows[k_on][c]) for c in "rgb"])
        off = np.array([float(rows[k_off][c]) for c in "rgb"])
        slot = int(np.argmin(np.linalg.norm(slots - trajectory.positions_m[drone, k_on], axis=1)))
        assert np.allclose(on, rgb[slot], atol=1e-6) and np.allclose(off, 0.0)
    back = read_back(tmp_path / "out" / "show.mcap")
    seen = 0
    for log_time, _, scene in back.messages["/scene"]:
        t = (log_time - back.messages["/scene"][0][0]) / 1e9
        k = int(np.searchsorted(trajectory.times_s, t + 1e-6, side="right") - 1)
        for entity in scene.entities:
            if entity.id.startswith("drone_"):
                drone = int(entity.id.removeprefix("drone_")) - 1
                c = entity.spheres[0].color
                assert np.allclose((c.r, c.g, c.b), trajectory.colors_rgb[drone, k], atol=1e-9)
                seen += 1
    assert seen > 4 * 100


def test_the_readmes_lights_example_is_a_valid_program():
    import yaml

    from showc.show.schema import FormationLights

    text = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Lights") :]
    block = section[section.index("```yaml") + len("```yaml") : section.index("```\n|")]
    formations = yaml.safe_load(block)["formations"]
    programs = [FormationLights.model_validate(f["lights"]) for f in formations]
    assert [p.source() for p in programs] == ["radial", "gradient", "image"]
    assert programs[1].parts[0].strobe is not None and programs[2].fade is not None


def test_an_image_with_too_many_pixels_is_refused_before_it_is_decoded(write_script, tmp_path):
    Image.new("L", (5_000, 4_000)).save(tmp_path / "huge.png")  # 20 million pixels, a few kB
    assert (tmp_path / "huge.png").stat().st_size < 100_000
    with pytest.raises(ShowScriptError, match=r"huge\.png: the image has 5000 x 4000 pixels"):
        load_show(write_script(_script({"image": {"png": "huge.png"}})))
