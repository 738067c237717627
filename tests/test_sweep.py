"""Sweeps: the families, the solvability check, the flights, the table, the command
line, determinism over workers and a Dask LocalCluster, resuming; and the outcomes a
sweep brought in (out of bounds, limit cycles, a minimum next to the goal)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from apf_viz import cli
from apf_viz.flight.simulation import Outcome, fly
from apf_viz.flight.trajectory import Col
from apf_viz.planning import build_model, evaluate, get_planner
from apf_viz.studies import families as fams
from apf_viz.studies import solvability as sv
from apf_viz.studies import sweep as sw
from apf_viz.worlds import scene as sc

# --- Families ----------------------------------------------------------------------------


def test_every_family_makes_valid_scenes_the_same_for_the_same_seed():
    for name in fams.FAMILIES:
        spec = fams.parse_spec(name)
        for seed in range(5):
            a, b = fams.generate(spec, seed), fams.generate(spec, seed)
            assert a == b and a.name == f"{name}-s{seed:04d}"
            assert sc.loads(sc.dumps(a)) == a  # passes the scene file's checks
        assert fams.generate(spec, 0) != fams.generate(spec, 1)


def test_a_generated_scene_is_the_same_on_every_machine():
    # Numbers fixed when the family was written: numpy's PCG64 stream, seeded from a
    # CRC of the family's name (not Python's hash, which changes from run to run).
    s = fams.generate(fams.parse_spec("clutter"), 7)
    assert (s.start, s.goal, len(s.obstacles)) == ((38.838, 5.0), (58.794, 95.0), 20)
    assert s.obstacles[0] == sc.Obstacle(68.891, 26.744, 1.457)
    assert fams.generate(fams.parse_spec("pair"), 3).obstacles[0] == sc.Obstacle(54.291, 55.912, 0.5)


def test_family_keys_ids_and_their_errors():
    spec = fams.parse_spec("clutter:count=40,spacing=3")
    assert spec.label == "clutter+count=40+spacing=3"
    assert len(fams.generate(spec, 2).obstacles) == 40
    assert fams.parse_spec("clutter:count=20").label == "clutter", "a default key is no key"
    again, seed = fams.parse_id("clutter+count=40+spacing=3-s0002") or (None, None)
    assert again == spec and seed == 2
    assert fams.load_scene("pair-s0004") == fams.generate(fams.parse_spec("pair"), 4)
    ranged = fams.parse_spec("row:count=3..4,gap=10")
    assert {len(fams.generate(ranged, k).obstacles) for k in range(12)} == {3, 4}
    for bad, words in [("ring", "unknown family"), ("row:size=3", "unknown key"), ("row:count=2.5", "integer"),
                       ("row:gap=x", "number or LOW..HIGH"), ("row:gap=9..3", "LOW <= HIGH"), ("row:gap", "KEY=VALUE"),
                       ("clutter:count=5000", "must be in")]:  # fmt: skip
        with pytest.raises(fams.FamilyError, match=words):
            fams.parse_spec(bad)


# --- Solvability -------------------------------------------------------------------------


def test_a_solvable_scene_has_a_path_checked_exactly_against_the_discs():
    scene = fams.generate(fams.parse_spec("zigzag"), 1)
    s = sv.check(scene)
    assert s.solvable and s.clearance_m == pytest.approx(0.98)
    assert sv.path_is_clear(s.path, scene.obstacle_array(), s.clearance_m, scene.bounds)
    assert tuple(s.path[0]) == scene.start and math.dist(s.path[-1], scene.goal) <= scene.goal_tolerance
    assert s.shortest_m == pytest.approx(float(np.hypot(*np.diff(s.path, axis=0).T).sum()))
    straight = math.dist(scene.start, scene.goal)
    assert straight < s.shortest_m < 1.6 * straight  # it weaves through the two openings


def test_a_scene_without_a_path_is_unsolvable():
    closed = fams.generate(fams.parse_spec("wall:opening=0,tilt=0"), 0)  # touching discs from edge to edge
    s = sv.check(closed)
    assert not s.solvable and s.shortest_m is None and s.reason
    narrow = fams.generate(fams.parse_spec("wall:opening=1.5,tilt=0"), 0)  # narrower than the airframe plus margin
    assert not sv.check(narrow).solvable
    assert sv.check(fams.generate(fams.parse_spec("wall:opening=2.5,tilt=0"), 0)).solvable


def test_the_shortest_path_is_within_two_percent_of_the_exact_one():
    # Where the inflated discs are disjoint the exact shortest path is known: tangent
    # segments and arcs (solvability.exact_shortest).
    ratios = []
    for name in ("clutter", "clutter:count=40", "pair", "row"):
        for seed in range(4):
            scene = fams.generate(fams.parse_spec(name), seed)
            s = sv.check(scene)
            exact = sv.exact_shortest(scene, s.clearance_m)
            assert s.solvable and exact is not None
            ratios.append(s.shortest_m / exact)
    assert min(ratios) >= 1 - 1e-9, "no path shorter than the shortest"
    assert max(ratios) < 1.02


# --- Outcomes a sweep brought in -----------------------------------------------------------


def test_a_vehicle_that_leaves_the_world_ends_out_of_bounds_and_stays():
    edge = sc.Scene(name="edge", bounds=(0, 100, 0, 100), start=(2, 10), goal=(2, 90),
                    obstacles=(sc.Obstacle(4, 40, 1.0),))  # fmt: skip  # it pushes the vehicle out at x = 0
    r = fly(edge, "modified")
    assert r.outcome is Outcome.OUT_OF_BOUNDS and r.final_position[0] < 0 and r.time_s < 20
    from apf_viz.app import commands as cmd
    from apf_viz.app.runner import Runner

    runner = Runner(edge, planner="modified")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(5.0)
    assert runner.snapshot.primary.outcome is Outcome.OUT_OF_BOUNDS
    runner.submit(cmd.MoveObstacle(runner.snapshot.obstacle_ids[0], 60.0, 60.0))  # an edit does not free it
    runner.advance(1.0)
    assert runner.snapshot.primary.outcome is Outcome.OUT_OF_BOUNDS


def test_a_vehicle_circling_in_a_limit_cycle_is_trapped_long_before_the_time_limit():
    r = fly(fams.load_scene("cup-s0013"), "zhu")  # circles in the cup's mouth (it would run to the time limit)
    assert r.outcome is Outcome.LOCAL_MINIMUM and [e.kind for e in r.events] == ["limit_cycle"]
    assert r.time_s < 60
    x, y = r.events[0].position
    recent = r["xy"][r["t"] > r.time_s - 30]  # the last 30 s, within 8 m of the point reported
    assert np.hypot(recent[:, 0] - x, recent[:, 1] - y).max() < 8


def test_a_minimum_just_outside_the_goal_tolerance_is_a_local_minimum():
    # Khatib's attraction against an obstacle behind the goal, placed so that they
    # balance 0.567 m short of a goal of 0.5 m tolerance: before, the stall was taken for
    # a slow final approach, again and again, until the time limit.
    spec = get_planner("khatib")

    def scene(behind: float) -> sc.Scene:
        return sc.Scene(name="held short", bounds=(0, 100, 0, 120), start=(50, 90), goal=(50, 95),
                        obstacles=(sc.Obstacle(50, 95 + behind, 0.5),))  # fmt: skip

    def pull(behind: float) -> float:  # the field 0.567 m short of the goal, along the axis
        s = scene(behind)
        model = build_model(spec, spec.defaults, s.obstacle_array(), s.goal)
        return float(evaluate(model, np.array([[50.0, 95.0 - 0.567]])).field[0, 1])

    lo, hi = 14.0, 15.4
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if pull(mid) > 0 else (mid, hi)  # pulled on to the goal: the obstacle nearer
    r = fly(scene(lo), "khatib")
    assert r.outcome is Outcome.LOCAL_MINIMUM and r.time_s < 30
    assert 95.0 - r.events[-1].position[1] == pytest.approx(0.567, abs=0.02)


# --- The sweep -----------------------------------------------------------------------------


SMALL = {"families": ["pair:gap=8..22", "row:count=3"], "seeds": 2, "planners": ["modified", "virtual"]}
"""A small sweep: 4 scenes, 2 planners (each planner's flights are one batch)."""
SHORT = {**SMALL, "overrides": {"sim": {"t_max": 20.0}}}
"""The same, 20 s of each flight: enough to compare sweeps run in different ways."""


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[sw.SweepResult, Path]:
    folder = tmp_path_factory.mktemp("scenes")
    result = sw.sweep(**SMALL, workers=1)
    sw.write_scenes(result.items.values(), folder)
    return result, folder


def test_a_sweep_flies_every_planner_on_every_scene_and_tabulates(small):
    result, _ = small
    assert len(result.runs) == 4 * 2 and not result.errors
    keys = ["scene", "family", "seed", "planner", "outcome", "solvable", "shortest_path_m", "path_length_m", "time_s"]
    assert all(set(keys) <= r.keys() for r in result.runs)
    order = [(r["family"], r["seed"], r["scene"]) for r in result.runs]
    assert order == sorted(order)
    assert [r["planner"] for r in result.runs[:2]] == ["modified", "virtual"]
    assert any(r["outcome"] == "goal" for r in result.runs) and any(r["outcome"] != "goal" for r in result.runs)
    for s in result.summary:
        mine = [r for r in result.runs if (r["planner"], r["family"]) == (s["planner"], s["family"])]
        assert s["scenes"] == 2 and s["solvable"] == sum(r["solvable"] for r in mine)
        assert s["goal"] == sum(r["outcome"] == "goal" and r["solvable"] for r in mine)
        assert sum(s[o] for o in sw.OUTCOMES) == s["solvable"]
        assert s["success_rate"] == pytest.approx(s["goal"] / s["solvable"], abs=1e-4)
        assert s["success_low"] <= s["success_rate"] <= s["success_high"]
    for r in result.runs:
        if r["outcome"] == "goal":
            assert r["path_ratio"] == pytest.approx(r["path_length_m"] / r["shortest_path_m"], abs=1e-3)
            assert r["path_ratio"] >= 0.99  # no flight is shorter than the shortest path (to the tolerance)
    text = sw.table(result)
    assert "success [95 % CI]" in text and "row+count=3" in text


def test_the_wilson_interval():
    assert sw.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert sw.wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert sw.wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)


def test_a_folder_of_scene_files_sweeps_as_each_file_flies_alone(small):
    result, folder = small
    by_scene = sw.sweep([folder], planners=["modified", "virtual"], workers=1)
    # A folder of files reads as a set: its runs' family is the folder's name.
    assert {r["family"] for r in by_scene.runs} == {folder.name} and {r["seed"] for r in by_scene.runs} == {None}
    for r in by_scene.runs[1::3]:  # a sample, outcome for outcome and to the step
        alone = fly(sc.load(folder / f"{r['scene']}.toml"), r["planner"])
        assert r["outcome"] == alone.outcome.value and r["time_s"] == pytest.approx(alone.time_s)
    generated = {(r["scene"], r["planner"]): r["outcome"] for r in result.runs}
    assert all(generated[(r["scene"], r["planner"])] == r["outcome"] for r in by_scene.runs)


def test_one_and_two_workers_and_a_dask_local_cluster_give_the_same_sweep():
    one = json.dumps(sw.sweep(**SHORT, workers=1).to_json())
    assert json.dumps(sw.sweep(**SHORT, workers=2).to_json()) == one
    assert json.dumps(sw.sweep(**SHORT, scheduler="local", workers=2).to_json()) == one


def test_a_sweep_resumes_from_its_output_and_flies_only_what_is_missing(tmp_path):
    out = tmp_path / "runs.csv"
    args = {"families": ["pair"], "seeds": 3, "planners": ["modified"], "workers": 1,
            "overrides": {"sim": {"t_max": 20.0}}}  # fmt: skip
    first = sw.sweep(**{**args, "seeds": 2}, out=out)
    assert len(sw.read_runs_csv(out.read_text())) == 2
    flown: list[str] = []
    resumed = sw.sweep(**args, out=out, resume=out, on_run=lambda r: flown.append(r["scene"]))
    assert flown == ["pair-s0002"], "only the scene not in the file"
    assert resumed.runs[:2] == first.runs
    fresh = sw.sweep(**args)
    assert resumed.runs == fresh.runs and resumed.summary == fresh.summary
    as_json = tmp_path / "runs.json"
    sw.sweep(**args, out=as_json)
    assert json.loads(as_json.read_text())["runs"] == fresh.runs


def test_the_sweep_command_prints_the_documented_json(tmp_path):
    bad = tmp_path / "scenes"
    bad.mkdir()
    (bad / "broken.toml").write_text('name = "broken"\n')
    fig = tmp_path / "sweep.png"
    proc = subprocess.run([sys.executable, "-m", "apf_viz", "sweep", "--family", "pair", "--seeds", "2", "--planner",
                           "modified", str(bad), "--json", "--figure", str(fig), "--workers", "1"],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["schema"] == 2 and set(doc) >= {"runs", "summary", "errors"}
    assert [r["scene"] for r in doc["runs"]] == ["pair-s0000", "pair-s0001"]
    assert doc["errors"] == [{"file": str(bad / "broken.toml"), "message": f"{bad / 'broken.toml'}: goal: missing"}]
    row = doc["summary"][0]
    assert {"planner", "family", "scenes", "solvable", "goal", "success_rate", "success_low", "success_high"} <= set(
        row
    )
    for run in doc["runs"]:
        assert not {"wall_s", "host", "worker"} & set(run)
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, words",
    [
        (["sweep", "--family", "ring"], ["unknown family 'ring'"]),
        (["sweep", "--family", "row:size=3"], ["row", "unknown key 'size'"]),
        (["sweep", "--family", "row:gap=-3"], ["gap", "must be in"]),
        (["sweep", "no_such_scene"], ["no_such_scene", "no such file"]),
        (["sweep", "--planner", "astar"], ["--planner", "unknown planner"]),
        (["sweep", "--workers", "0"], ["--workers", ">= 1"]),
        (["sweep", "--out", "runs.txt"], ["--out", "unknown format"]),
        (["sweep", "--set", "k_q=1"], ["k_q", "unknown planner parameter"]),
    ],
)
def test_bad_sweeps_exit_2_with_one_line(args, words, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        cli.main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err


def test_a_folder_without_scenes_and_strict_errors_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit) as exit_:
        cli.main(["sweep", str(empty)])
    assert exit_.value.code == 2 and "no scene files" in capsys.readouterr().err
    (empty / "broken.toml").write_text("name = 3\n")
    with pytest.raises(SystemExit) as exit_:
        cli.main(["sweep", str(empty), "--strict"])
    assert exit_.value.code == 2 and "broken.toml" in capsys.readouterr().err


def test_an_unreachable_scheduler_fails_within_seconds(capsys):
    t0 = time.monotonic()
    with pytest.raises(SystemExit) as exit_:
        cli.main(["sweep", "--family", "pair", "--seeds", "1", "--scheduler", "tcp://127.0.0.1:9"])
    assert exit_.value.code == 2 and time.monotonic() - t0 < 15
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler tcp://127.0.0.1:9" in err[0]


def test_a_scene_written_by_the_sweep_flies_in_the_app_as_any_file(small):
    from apf_viz.app.runner import Runner

    _, folder = small
    path = folder / "row+count=3-s0000.toml"
    runner = Runner(sc.load(path), planner="virtual", source=path.stem)
    runner.advance(1.0)
    assert runner.snapshot.source == "row+count=3-s0000" and runner.snapshot.t == pytest.approx(1.0)
    assert len(runner.snapshot.scene.obstacles) == 3 and runner.results()[0].trajectory[-1, Col.t] > 0.9
