"""Scene files: the schema, its errors, round trips."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apf_viz import cli
from apf_viz.worlds import scene as sc

SCENES = sorted((Path(__file__).resolve().parent.parent / "scenes").glob("*.toml"))

GOOD = """
name = "t"
[world]
bounds = [0.0, 100.0, 0.0, 100.0]
[start]
position = [50.0, 10.0]
[goal]
position = [50.0, 95.0]
[[obstacles]]
position = [43.0, 50.0]
radius = 0.5
"""


def test_the_shipped_scenes_are_all_there():
    names = {p.stem for p in SCENES}
    for required in ("paper_fig7", "paper_fig8", "paper_fig9", "open_field", "corridor", "u_trap", "random_clutter"):
        assert required in names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_shipped_scenes_load_and_round_trip(path):
    scene = sc.load(path)
    assert sc.loads(sc.dumps(scene)) == scene
    assert "Expected outcomes:" in scene.description


def test_defaults_and_paper_start():
    s = sc.loads(GOOD)
    assert s.altitude == 5.0 and s.goal_tolerance == 0.5 and s.obstacles[0].radius == 0.5
    fig7 = sc.load(next(p for p in SCENES if p.stem == "paper_fig7"))
    assert fig7.start == (50.0, 10.0) and fig7.goal == (50.0, 95.0)
    assert [(o.x, o.y) for o in fig7.obstacles] == [(43.0, 50.0), (57.0, 50.0)]


finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)


@st.composite
def scenes(draw):
    xmin, ymin = draw(finite), draw(finite)
    w, h = draw(st.floats(1, 500)), draw(st.floats(1, 500))
    bounds = (xmin, xmin + w, ymin, ymin + h)
    inside = st.tuples(st.floats(bounds[0], bounds[1]), st.floats(bounds[2], bounds[3]))
    obstacles = draw(st.lists(st.builds(sc.Obstacle, finite, finite, st.floats(0, 0.01)), max_size=5))
    return sc.Scene(
        name=draw(st.text(min_size=1, max_size=sc.MAX_NAME_CHARS).filter(str.strip)),  # a valid scene: within the limit
        description=draw(st.text(max_size=sc.MAX_DESCRIPTION_CHARS)),
        bounds=bounds,
        start=draw(inside),
        goal=draw(inside),
        altitude=draw(st.floats(0.1, 100)),
        goal_tolerance=draw(st.floats(0.01, 5)),
        obstacles=tuple(o for o in obstacles),
        planner=draw(st.sampled_from([None, "khatib", "modified", "zhu", "virtual"])),
        overrides=draw(
            st.fixed_dictionaries(
                {},
                optional={
                    "planner": st.fixed_dictionaries({}, optional={"k_r": st.floats(0, 1e4), "d_l": st.just(math.inf)}),
                    "sim": st.fixed_dictionaries({}, optional={"t_max": st.floats(1, 1000)}),
                    "quadrotor": st.fixed_dictionaries({}, optional={"mass": st.floats(1, 6)}),
                },
            ).map(lambda d: {k: v for k, v in d.items() if v})
        ),
    )


@given(scenes())
@settings(max_examples=150, deadline=None)
def test_any_valid_scene_round_trips(scene):
    body = 0.48  # the vehicle's radius: a start or goal it would touch is refused
    places: set[tuple[float, float]] = set()
    obstacles = []
    for o in scene.obstacles:  # the obstacles a scene file may hold: clear of start and goal, one per place
        clear = all(math.hypot(p[0] - o.x, p[1] - o.y) >= o.radius + body for p in (scene.start, scene.goal))
        if clear and (o.x, o.y) not in places:
            places.add((o.x, o.y))
            obstacles.append(o)
    obstacles = tuple(obstacles)
    scene = dataclasses.replace(scene, obstacles=obstacles)
    assert sc.loads(sc.dumps(scene)) == scene


def test_transform_moves_everything_rigidly():
    fig7 = sc.load(next(p for p in SCENES if p.stem == "paper_fig7"))
    moved = sc.transformed(fig7, 90.0, (5.0, -2.0))
    assert moved.start == pytest.approx((95.0, 48.0))
    assert moved.goal == pytest.approx((10.0, 48.0))
    assert [c for o in moved.obstacles for c in (o.x, o.y)] == pytest.approx([55.0, 41.0, 55.0, 55.0])


def test_random_clutter_is_reproducible_and_valid():
    a, b = sc.random_clutter(3, 25), sc.random_clutter(3, 25)
    assert a == b and len(a.obstacles) == 25
    assert sc.random_clutter(4, 25) != a
    assert sc.loads(sc.dumps(a)) == a


# Each bad file: (a change to GOOD, the key the message must name, a word of the problem).
BAD = {
    "unknown top-level key": ("colour = 3\n" + GOOD, "colour", "unknown key"),
    "unknown key in world": (GOOD.replace("[world]", "[world]\ngravity = 1.0"), "world.gravity", "unknown key"),
    "unknown key in an obstacle": (GOOD + "height = 3.0\n", "obstacles[0].height", "unknown key"),
    "missing name": (GOOD.replace('name = "t"', ""), "name", "missing"),
    "missing bounds": (GOOD.replace("bounds = [0.0, 100.0, 0.0, 100.0]", "altitude = 3.0"), "world.bounds", "missing"),
    "wrong type": (GOOD.replace("radius = 0.5", 'radius = "big"'), "obstacles[0].radius", "number"),
    "bool for a number": (GOOD.replace("radius = 0.5", "radius = true"), "obstacles[0].radius", "number"),
    "short vector": (GOOD.replace("[50.0, 10.0]", "[50.0]"), "start.position", "2 numbers"),
    "not finite": (GOOD.replace("[43.0, 50.0]", "[nan, 50.0]"), "obstacles[0].position[0]", "finite"),
    "infinite": (GOOD.replace("[50.0, 95.0]", "[inf, 95.0]"), "goal.position[0]", "finite"),
    "negative radius": (GOOD.replace("radius = 0.5", "radius = -1.0"), "obstacles[0].radius", ">= 0"),
    "inverted bounds": (GOOD.replace("[0.0, 100.0, 0.0, 100.0]", "[100.0, 0.0, 0.0, 100.0]"), "world.bounds", "xmin"),
    "start outside": (GOOD.replace("[50.0, 10.0]", "[150.0, 10.0]"), "start.position", "outside"),
    "goal inside an obstacle": (GOOD.replace("[50.0, 95.0]", "[43.2, 50.1]"), "goal.position", "inside obstacles[0]"),
    "start touching an obstacle": (GOOD.replace("[50.0, 10.0]", "[43.0, 50.8]"), "start.position", "touching"),
    "planner name not a string": (GOOD + '[planner]\nname = ["virtual"]\n', "planner.name", "unknown planner"),
    "bad altitude": (GOOD.replace("[world]", "[world]\naltitude = -5.0"), "world.altitude", "> 0"),
    "unknown planner": (GOOD + '[planner]\nname = "astar"\n', "planner.name", "unknown planner"),
    "unknown planner parameter": (GOOD + "[planner]\nk_q = 3.0\n", "planner.k_q", "unknown parameter"),
    "bad planner value": (GOOD + "[planner]\nk_r = -3.0\n", "planner.k_r", ">= 0"),
    "non-integer count": (GOOD + "[planner]\nzhu_agents = 2.5\n", "planner.zhu_agents", "integer"),
    "bad sim value": (GOOD + "[sim]\ncontrol_dt = 0.0015\n", "sim.control_dt", "multiple"),
    "unknown table key": (GOOD + "[quadrotor]\nwings = 2\n", "quadrotor.wings", "unknown parameter"),
    "invalid TOML": (GOOD + "[[obstacles\n", "", "not valid TOML"),
    # Values that parse but could not be flown: an integer beyond any float, a world or
    # a step no float arithmetic or run length serves, a chain of agents without end.
    "integer beyond any float": (
        GOOD.replace("radius = 0.5", "radius = 1" + "0" * 400),
        "obstacles[0].radius",
        "too large",
    ),
    "integer count beyond any float": (
        GOOD + "[sim]\nmax_escapes = 1" + "0" * 400 + "\n",
        "sim.max_escapes",
        "too large",
    ),
    "world too large": (
        GOOD.replace("[0.0, 100.0, 0.0, 100.0]", "[-1e308, 1e308, 0.0, 100.0]"),
        "world.bounds[0]",
        "within",
    ),
    "physics step too short": (
        GOOD + "[sim]\ndt = 1e-300\ncontrol_dt = 1e-300\nrecord_dt = 1e-300\n",
        "sim.dt",
        ">= 1e-05 s",
    ),
    "flight too long": (GOOD + "[sim]\nt_max = 1e9\n", "sim.t_max", "<= 3600 s"),
    "too many agents": (GOOD + "[planner]\nzhu_agents = 9223372036854775807\n", "planner.zhu_agents", "<= 100"),
}


EDIT = "\n[[edits]]\n"
BAD_EDITS = {  # the [[edits]] table: each entry checked against the world the edits before it leave
    "edits not an array": ("edits = 3\n" + GOOD, "edits", "array of tables"),
    "unknown edit": (GOOD + EDIT + 't = 1.0\nwhat = "zap"\n', "edits[0].what", "unknown edit"),
    "unknown key": (GOOD + EDIT + 't = 1.0\nwhat = "add"\nposition = [20.0, 20.0]\ncolour = 1\n',
                    "edits[0].colour", "unknown key"),
    "missing time": (GOOD + EDIT + 'what = "add"\nposition = [20.0, 20.0]\n', "edits[0].t", "missing"),
    "time a string": (GOOD + EDIT + 't = "soon"\nwhat = "delete"\nobstacle = 0\n', "edits[0].t", "number"),
    "time before the start": (GOOD + EDIT + 't = -1.0\nwhat = "delete"\nobstacle = 0\n', "edits[0].t", "outside"),
    "time after t_max": (GOOD + "[sim]\nt_max = 60.0\n" + EDIT + 't = 61.0\nwhat = "delete"\nobstacle = 0\n',
                         "edits[0].t", "t_max = 60.0"),
    "times out of order": (GOOD + EDIT + 't = 5.0\nwhat = "add"\nposition = [20.0, 20.0]\n' + EDIT
                           + 't = 4.0\nwhat = "delete"\nobstacle = 0\n', "edits[1].t", "time order"),
    "no such obstacle": (GOOD + EDIT + 't = 1.0\nwhat = "move"\nobstacle = 1\nposition = [20.0, 20.0]\n',
                         "edits[0].obstacle", "no obstacle 1"),
    "an obstacle deleted before": (GOOD + EDIT + 't = 1.0\nwhat = "delete"\nobstacle = 0\n' + EDIT
                                   + 't = 2.0\nwhat = "delete"\nobstacle = 0\n', "edits[1].obstacle", "no obstacle 0"),
    "index not an integer": (GOOD + EDIT + 't = 1.0\nwhat = "delete"\nobstacle = 0.0\n', "edits[0].obstacle",
                             "integer"),
    "a move of nothing": (GOOD + EDIT + 't = 1.0\nwhat = "move"\nobstacle = 0\n', "edits[0]", "position, a radius"),
    "an obstacle onto the start": (GOOD + EDIT + 't = 1.0\nwhat = "move"\nobstacle = 0\nposition = [50.0, 10.2]\n',
                                   "edits[0].position", "start"),
    "coincident obstacles": (GOOD + EDIT + 't = 1.0\nwhat = "add"\nposition = [43.0, 50.0]\n', "edits[0].position",
                             "coincident"),
    "a goal outside": (GOOD + EDIT + 't = 1.0\nwhat = "goal"\nposition = [50.0, 150.0]\n', "edits[0].position",
                       "outside"),
    "a goal on an obstacle": (GOOD + EDIT + 't = 1.0\nwhat = "goal"\nposition = [43.0, 50.3]\n',
                              "edits[0].position", "obstacle 0"),
    "an unknown gain": (GOOD + EDIT + 't = 1.0\nwhat = "set"\nkey = "k_q"\nvalue = 1.0\n', "edits[0].key",
                        "unknown parameter"),
    "a bad gain value": (GOOD + EDIT + 't = 1.0\nwhat = "set"\nkey = "k_r"\nvalue = -1.0\n', "edits[0].value",
                         ">= 0"),
    "a table not editable": (GOOD + EDIT + 't = 1.0\nwhat = "set"\nkey = "sim.dt"\nvalue = 0.01\n',
                             "edits[0].key", "controller.max_tilt_deg"),
    "an unknown planner": (GOOD + EDIT + 't = 1.0\nwhat = "planner"\nplanner = "astar"\n', "edits[0].planner",
                           "unknown planner"),
}  # fmt: skip
BAD.update({f"[[edits]]: {k}": v for k, v in BAD_EDITS.items()})


def test_edits_round_trip_and_name_each_obstacle_as_the_edits_before_leave_it():
    text = (GOOD + EDIT + 't = 2.0\nwhat = "add"\nposition = [20.0, 30.0]\nradius = 2.0\n'
            + EDIT + 't = 2.0\nwhat = "add"\nobstacle = 0\nposition = [70, 30]\n'
            + EDIT + 't = 4.5\nwhat = "move"\nobstacle = 2\nradius = 1.5\n'
            + EDIT + 't = 5.0\nwhat = "delete"\nobstacle = 1\n'
            + EDIT + 't = 6.0\nwhat = "goal"\nposition = [60.0, 90.0]\n'
            + EDIT + 't = 7.0\nwhat = "set"\nkey = "d_l"\nvalue = inf\n'
            + EDIT + 't = 7.0\nwhat = "set"\nkey = "controller.max_tilt_deg"\nvalue = 20\n'
            + EDIT + 't = 8.0\nwhat = "planner"\nplanner = "zhu"\n')  # fmt: skip
    scene = sc.loads(text, "edited.toml")
    assert [e.what for e in scene.edits] == ["add", "add", "move", "delete", "goal", "set", "set", "planner"]
    assert scene.edits[1] == sc.Edit(2.0, "add", 0, (70.0, 30.0))  # integers read as floats, as elsewhere
    assert scene.edits[2] == sc.Edit(4.5, "move", 2, radius=1.5)  # obstacle 2 is the one added first
    assert scene.edits[5].value == math.inf and scene.edits[6].value == 20.0
    assert sc.loads(sc.dumps(scene)) == scene
    moved = sc.transformed(scene, 90.0)
    assert moved.edits[0].position == pytest.approx((70.0, 20.0)) and moved.edits[2].position is None


@pytest.mark.parametrize("kind", list(BAD))
def test_bad_scene_raises_an_error_naming_file_and_key(kind, tmp_path):
    text, key, problem = BAD[kind]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(sc.SceneError) as info:
        sc.load(path)
    assert info.value.key == key
    assert problem in info.value.problem
    assert str(path) in str(info.value)


@pytest.mark.parametrize("kind", ["negative radius", "unknown planner parameter", "invalid TOML", "start outside"])
@pytest.mark.parametrize("command", ["run", "compare"])
def test_bad_scene_file_exits_2_with_one_line(kind, command, tmp_path, capsys):
    text, key, problem = BAD[kind]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SystemExit) as exit_:
        cli.main([command, str(path)])  # the command line's entry point, in this process
    assert exit_.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and key in lines[0] and problem in lines[0]
    assert "Traceback" not in err


def test_a_bad_scene_file_exits_2_with_one_line_from_a_new_process(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BAD["negative radius"][0])
    proc = subprocess.run([sys.executable, "-m", "apf_viz", "run", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"apf-viz: error: {path}: obstacles[0].radius: must be >= 0, got -1.0"


def test_a_shipped_scene_is_found_by_name_and_a_file_first(tmp_path, monkeypatch):
    assert sc.load("paper_fig7") == sc.load(next(p for p in SCENES if p.stem == "paper_fig7"))
    assert sc.load("paper_fig7.toml") == sc.load("paper_fig7")
    assert set(sc.shipped()) == {p.stem for p in SCENES}
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper_fig7").write_text(GOOD)  # a file of that name here wins
    assert sc.load("paper_fig7").name == "t"
    with pytest.raises(sc.SceneError, match="nor a shipped scene"):
        sc.load("paper_fig77")


def test_missing_file_exits_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "apf_viz", "run", str(tmp_path / "nope.toml")], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "nope.toml" in proc.stderr and "cannot read" in proc.stderr
