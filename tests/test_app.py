"""The app without a browser: the runner (commands in, snapshots out), the scene view
adaptor on a real viser server, the potential surface, exports, and `apf-viz serve`."""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from apf_viz.app import commands as cmd
from apf_viz.app.runner import Runner
from apf_viz.app.viewstate import ViewState
from apf_viz.flight.flightlog import Flight
from apf_viz.flight.simulation import Outcome, make_vehicle, simulate
from apf_viz.flight.trajectory import Col
from apf_viz.flight.world import World
from apf_viz.output import export
from apf_viz.output import maps as surfaces
from apf_viz.planning import PLANNERS, evaluate
from apf_viz.vehicle.controller import MAX_TILT_DEG
from apf_viz.vehicle.quadrotor import S
from apf_viz.worlds import scene as sc
from apf_viz.worlds.params import SimParams

ROOT = Path(__file__).resolve().parent.parent
FIG7 = ROOT / "scenes" / "paper_fig7.toml"


@pytest.fixture(scope="module")
def fig7() -> sc.Scene:
    return sc.load(FIG7)


def near_obstacle_scene() -> sc.Scene:
    """Start 18 m from an obstacle's surface (sensed at once, out of the 15 m range)."""
    return sc.Scene(
        name="near", bounds=(0.0, 100.0, 0.0, 100.0), start=(50.0, 10.0), goal=(50.0, 95.0),
        obstacles=(sc.Obstacle(50.0, 30.0, 2.0),),
    )  # fmt: skip


class Replies:
    def __init__(self) -> None:
        self.got: list[tuple[str, str]] = []

    def __call__(self, title: str, message: str) -> None:
        self.got.append((title, message))


# The runner ----------------------------------------------------------------------------


def test_the_runner_flies_the_same_trajectory_as_the_headless_core(fig7):
    """No edits: the app's flight is `apf-viz run`'s, bit for bit, to the end."""
    runner = Runner(fig7, planner="virtual")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    (app_result,) = runner.results()
    (cli_result,) = simulate([make_vehicle(fig7, "virtual")], SimParams())
    assert app_result.outcome is cli_result.outcome is Outcome.GOAL
    assert app_result.time_s == cli_result.time_s
    np.testing.assert_array_equal(app_result.trajectory, cli_result.trajectory)
    assert runner.snapshot.primary.message == f"Goal reached in {cli_result.time_s:.1f} s"


def test_snapshots_are_immutable_and_carry_the_force_breakdown(fig7):
    runner = Runner(fig7)
    runner.advance(20.0)
    snap = runner.snapshot
    v = snap.primary
    assert snap.t == pytest.approx(20.0) and v.outcome is Outcome.RUNNING
    assert len(v.trail) == 201  # the start and one point every 0.1 s
    assert v.known.all(), "by 20 s the pair is sensed"
    assert len(v.discs) == 1 and v.discs[0] == pytest.approx([50.0, 50.0, 7.0])
    np.testing.assert_allclose(v.total, v.attraction + v.repulsion.sum(axis=0) + v.virtual - 2.0 * v.state[S.VXY])
    for array in (v.state, v.attraction, v.repulsion, v.virtual, v.total, v.known, v.discs, v.trail, snap.history.t):
        with pytest.raises(ValueError):
            array[0] = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.t = 0.0  # type: ignore[misc]
    runner.advance(1.0)
    assert runner.snapshot is not snap and snap.t == pytest.approx(20.0)


def test_an_obstacle_added_moved_and_deleted_mid_flight_changes_the_force_at_once():
    runner = Runner(near_obstacle_scene(), planner="modified")
    runner.advance(0.1)
    before = runner.snapshot
    assert before.primary.known[0] and np.allclose(before.primary.repulsion, 0.0)

    runner.submit(cmd.MoveObstacle(0, 50.0, 20.0))
    runner.advance(0.0)
    moved = runner.snapshot
    assert moved.scene.obstacles[0] == sc.Obstacle(50.0, 20.0, 2.0)
    assert moved.world_version > before.world_version
    assert moved.primary.repulsion[0, 1] < -1.0, "the obstacle now repels the vehicle back (-y)"
    np.testing.assert_allclose(moved.primary.state, before.primary.state)  # the vehicle flew on from where it was

    runner.submit(cmd.AddObstacle(40.0, 12.0, 1.0))
    runner.advance(0.0)
    added = runner.snapshot
    assert added.obstacle_ids == (0, 1) and len(added.primary.repulsion) == 2
    assert not added.primary.known[1], "a new obstacle counts only once sensed"
    runner.advance(0.01)
    assert runner.snapshot.primary.known[1] and runner.snapshot.primary.repulsion[1, 0] > 0

    runner.submit(cmd.DeleteObstacle(0))
    runner.advance(0.0)
    assert runner.snapshot.obstacle_ids == (1,) and runner.snapshot.scene.obstacles == (sc.Obstacle(40.0, 12.0, 1.0),)
    assert runner.snapshot.primary.known.tolist() == [True]


def test_a_rejected_edit_is_reported_and_changes_nothing(fig7):
    runner = Runner(fig7)
    runner.advance(1.0)
    before = runner.snapshot
    replies = Replies()
    runner.submit(cmd.AddObstacle(50.0, 10.0, 1.0, reply=replies))  # on the vehicle's start
    runner.submit(cmd.MoveGoal(500.0, 50.0, reply=replies))  # out of bounds
    runner.submit(cmd.SetParam("k_r", -5.0, reply=replies))
    runner.submit(cmd.DeleteObstacle(99, reply=replies))
    runner.advance(0.0)
    after = runner.snapshot
    assert [t for t, _ in replies.got] == ["Not applied"] * 4
    assert "start" in replies.got[0][1] and "goal" in replies.got[1][1]
    assert "k_r" in replies.got[2][1] and "99" in replies.got[3][1]
    assert after.scene == before.scene and after.world_version == before.world_version
    assert after.params == before.params


def test_dragging_an_obstacle_destroys_a_local_minimum_and_the_vehicle_flies_on(fig7):
    """The paper's Fig. 7 traps the modified APF; moving one obstacle away frees it."""
    runner = Runner(fig7, planner="modified")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(5.0)
    stuck = runner.snapshot
    assert stuck.primary.outcome is Outcome.LOCAL_MINIMUM
    assert stuck.primary.message.startswith("Stalled at (50.0,")
    runner.submit(cmd.MoveObstacle(0, 25.0, 50.0))
    runner.advance(0.0)
    assert runner.snapshot.primary.outcome is Outcome.RUNNING
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(5.0)
    done = runner.snapshot
    assert done.primary.outcome is Outcome.GOAL and done.t > stuck.t
    (result,) = runner.results()
    assert result.outcome is Outcome.GOAL
    t = result["t"]
    assert np.all(np.diff(t) >= 0) and t[-1] == pytest.approx(result.time_s)
    kinds = [e.kind for e in result.events]
    assert kinds[-2:] == ["local_minimum", "obstacle_moved"], "stuck, then freed by the edit, which the record holds"
    moved = result.events[-1]
    assert moved.t == pytest.approx(stuck.t) and moved.position == (25.0, 50.0) and moved.obstacle == 0


def test_an_ended_vehicle_keeps_the_forces_and_discs_of_its_final_state(fig7):
    """Stuck in Fig. 7's minimum the modified APF's pull and push balance: the arrows
    that show it stay (they vanished when the flight ended); at the goal, the virtual
    planner keeps its disc."""
    runner = Runner(fig7, planner="modified")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    v = runner.snapshot.primary
    assert v.outcome is Outcome.LOCAL_MINIMUM
    push = np.hypot(*v.repulsion.T)
    assert (push > 1.0).all(), "both obstacles push the stuck vehicle back"
    field = v.attraction + v.repulsion.sum(axis=0) + v.virtual
    assert np.hypot(*v.attraction) > 5.0 and np.hypot(*field) < 0.1 * np.hypot(*v.attraction), "they balance"
    again = evaluate(surfaces.model_of(fig7, "modified"), v.state[S.XY][None], velocity=v.state[S.VXY][None])
    np.testing.assert_allclose(v.total, again.total[0], atol=1e-9)  # the field at its final state
    virtual = Runner(fig7, planner="virtual")
    while virtual.snapshot.primary.outcome is Outcome.RUNNING:
        virtual.advance(20.0)
    done = virtual.snapshot.primary
    assert done.outcome is Outcome.GOAL and done.discs.tolist() == [[50.0, 50.0, 7.0]]


def test_the_stuck_message_says_where_the_vehicle_is_and_where_the_minimum_is_as_apf_viz_run_does(fig7):
    """The vehicle stalls 0.42 m short of Fig. 7's minimum, still moving at 0.27 m/s:
    the app and `apf-viz run` name both places, join them, and do not call it stuck
    (the app named the descent's point alone, `run` the final position alone)."""
    from apf_viz.cli import _describe
    from apf_viz.flight import outcomes

    runner = Runner(fig7, planner="modified")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    (result,) = simulate([make_vehicle(fig7, "modified")], SimParams())
    number = r"\(([-\d.]+), ([-\d.]+)\)"
    pattern = rf"stalled at {number}, ([\d.]+) m from the minimum at {number} it is settling into"
    run = re.search(pattern, _describe(result), re.I)
    app = re.search(pattern, runner.snapshot.primary.message, re.I)
    assert run and app, (_describe(result), runner.snapshot.primary.message)
    assert [float(v) for v in app.groups()] == [round(float(v), 1) for v in run.groups()], "the same words"
    (minimum,) = [e for e in result.events if e.kind == "local_minimum"]
    assert (float(run.group(4)), float(run.group(5))) == pytest.approx(minimum.position, abs=0.005)
    assert (float(run.group(1)), float(run.group(2))) == pytest.approx(result.final_position[:2], abs=0.005)
    assert runner.snapshot.primary.xy == pytest.approx(result.final_position[:2])
    speed = runner.snapshot.primary.speed
    assert speed > outcomes.STALL_SPEED and "stuck" not in runner.snapshot.primary.message.lower()
    assert f"still moving at {speed:.2f} m/s" in runner.snapshot.primary.message
    assert runner.snapshot.primary.label == "settling into a local minimum"


def test_a_vehicle_in_its_minimum_and_slower_than_the_stall_speed_is_stuck():
    from apf_viz.flight import outcomes
    from apf_viz.flight.simulation import Event

    events = (Event(3.0, "saddle_escape", (1.0, 1.0), (0.0, 1.0)), Event(20.0, "local_minimum", (48.01, 39.07)))
    assert outcomes.trapped((48.2, 39.1), 0.05, events) == "stuck in a local minimum at (48.0, 39.1)"
    assert outcomes.trapped((51.49, 39.2), 0.05, events) == (
        "stalled at (51.5, 39.2), 3.5 m from the minimum at (48.0, 39.1) it is settling into"
    )
    assert outcomes.trapped((48.2, 39.1), 0.5, events, 2).endswith("it is settling into, still moving at 0.50 m/s")
    assert outcomes.label((48.2, 39.1), 0.05, events) == "stuck in a local minimum"
    assert outcomes.label((48.2, 39.1), 0.5, events) == "settling into a local minimum"
    cycle = (Event(40.0, "limit_cycle", (50.0, 17.7)),)
    assert outcomes.trapped((52.0, 18.0), 1.0, cycle) == "trapped in a limit cycle round (50.0, 17.7)"


def test_edits_are_undone_and_redone_in_order_and_a_drag_is_one_step(fig7):
    runner = Runner(fig7, planner="modified")
    runner.advance(1.0)
    first = runner.snapshot
    for k in range(10):  # one drag: ten moves
        runner.submit(cmd.MoveObstacle(0, 43.0 - k, 50.0, gesture=7))
    runner.submit(cmd.AddObstacle(20.0, 70.0, 2.0))
    runner.submit(cmd.SetParam("k_r", 1200.0))
    runner.advance(0.0)
    assert runner.snapshot.undo == 3 and runner.snapshot.redo == 0
    runner.submit(cmd.Undo())
    runner.advance(0.0)
    assert runner.snapshot.params.k_r == 900.0 and len(runner.snapshot.scene.obstacles) == 3
    runner.submit(cmd.Undo())
    runner.submit(cmd.Undo())
    runner.advance(0.0)
    back = runner.snapshot
    assert back.scene.obstacles == first.scene.obstacles and back.obstacle_ids == first.obstacle_ids
    assert back.undo == 0 and back.redo == 3 and back.t == first.t > 0, "the vehicle flies on: no restart"
    runner.submit(cmd.Redo())
    runner.advance(0.0)
    assert runner.snapshot.scene.obstacles[0].x == 34.0, "the whole drag again"
    runner.submit(cmd.Redo())
    runner.advance(0.0)
    added = runner.snapshot.obstacle_ids[-1]
    runner.submit(cmd.AddObstacle(80.0, 80.0, 1.0))  # a new edit: nothing left to redo, and a new id
    runner.advance(0.0)
    assert runner.snapshot.redo == 0 and runner.snapshot.obstacle_ids[-1] > added
    runner.submit(cmd.MoveStart(40.0, 10.0))
    runner.advance(1.0)
    runner.submit(cmd.Undo())
    runner.advance(0.0)
    assert runner.snapshot.scene.start == fig7.start and runner.snapshot.t == 0.0, "a start moved back: a new flight"
    runner.submit(cmd.LoadScene(fig7))
    runner.advance(0.0)
    assert runner.snapshot.undo == 0 and runner.snapshot.redo == 0, "a scene loaded: a new history"


def test_undo_keeps_the_planner_and_compare_mode(fig7):
    runner = Runner(fig7, planner="modified")
    runner.submit(cmd.MoveGoal(60.0, 90.0))
    runner.submit(cmd.SetCompare(True))
    runner.submit(cmd.SetPlanner("zhu"))
    runner.submit(cmd.Undo())
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.scene.goal == fig7.goal and snap.compare and snap.planner == "zhu"


def test_a_gain_change_reaches_the_field(fig7):
    runner = Runner(fig7, planner="modified")
    runner.advance(15.0)
    f = runner.snapshot.primary.repulsion.copy()
    runner.submit(cmd.SetParam("k_r", 1800.0))
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.params.k_r == 1800.0
    np.testing.assert_allclose(snap.primary.repulsion, 2 * f)  # K_r / rho: linear in K_r
    assert snap.scene.overrides["planner"]["k_r"] == 1800.0  # and the scene download holds it
    runner.submit(cmd.SetParam("max_tilt_deg", 20.0))
    runner.advance(0.0)
    assert runner.snapshot.controller.max_tilt_deg == 20.0


def test_switching_the_planner_mid_flight_keeps_the_vehicle_where_it_is(fig7):
    runner = Runner(fig7, planner="modified")
    runner.advance(10.0)
    before = runner.snapshot
    runner.submit(cmd.SetPlanner("virtual"))
    runner.advance(0.0)
    after = runner.snapshot
    assert after.planner == "virtual" and after.primary.planner == "virtual"
    np.testing.assert_allclose(after.primary.state, before.primary.state)
    assert after.t == pytest.approx(before.t)


def test_compare_mode_flies_every_planner_as_the_command_line_does(fig7):
    runner = Runner(fig7, compare=True)
    assert [v.planner for v in runner.snapshot.vehicles] == list(PLANNERS)
    assert [v.color for v in runner.snapshot.vehicles] == [p.color for p in PLANNERS.values()]
    while any(v.outcome is Outcome.RUNNING for v in runner.snapshot.vehicles):
        runner.advance(10.0)
    expected = {r.vehicle.planner: r.outcome for r in simulate([make_vehicle(fig7, p) for p in PLANNERS])}
    assert {v.planner: v.outcome for v in runner.snapshot.vehicles} == expected


def test_reset_start_move_and_scene_load(fig7):
    runner = Runner(fig7)
    runner.advance(3.0)
    runner.submit(cmd.MoveStart(40.0, 10.0))
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.t == 0.0 and snap.primary.xy == pytest.approx([40.0, 10.0])
    runner.submit(cmd.LoadScene(sc.load(ROOT / "scenes" / "paper_fig9.toml"), source="paper_fig9"))
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.scene.name.startswith("Paper Fig. 9") and snap.source == "paper_fig9" and snap.loads == 2
    runner.advance(2.0)
    runner.submit(cmd.Reset())
    runner.advance(0.0)
    assert runner.snapshot.t == 0.0 and len(runner.snapshot.primary.trail) == 1


def test_a_scene_that_cannot_be_flown_is_reported_and_the_world_stays_as_it_was(fig7):
    # Built in code, past the scene file's checks: the planner cannot be made.
    unflyable = dataclasses.replace(
        fig7, name="unflyable", planner="zhu", overrides={"planner": {"zhu_agents": 10**12}}
    )
    runner = Runner(fig7)
    runner.advance(2.0)
    before = runner.snapshot
    replies = Replies()
    runner.submit(cmd.LoadScene(unflyable, source="unflyable", reply=replies))
    runner.advance(0.0)
    assert [t for t, _ in replies.got] == ["Not applied"] and "zhu_agents" in replies.got[0][1]
    after = runner.snapshot
    assert after.scene == before.scene and after.source == before.source and after.loads == before.loads
    assert after.planner == before.planner and after.world_version == before.world_version
    assert after.primary.state == pytest.approx(before.primary.state)
    runner.advance(1.0)  # it flies on, and Reset still works
    assert runner.snapshot.t == pytest.approx(before.t + 1.0)
    runner.submit(cmd.Reset(reply=replies))
    runner.advance(0.0)
    assert runner.snapshot.t == 0.0 and len(replies.got) == 1


def test_a_command_that_fails_is_reported_and_the_runner_goes_on(fig7):
    runner = Runner(fig7, planner="zhu")
    runner.start()
    try:
        replies = Replies()
        runner.submit(cmd.SetParam("zhu_agents", math.inf, reply=replies))  # int(inf): OverflowError
        assert runner.call(lambda r: r.world.planner_edits["zhu"]) == {}
        assert replies.got and replies.got[0][0] == "Not applied"
        runner.submit(cmd.SetParam("zhu_agents", 3.0))
        assert runner.call(lambda r: r.world.planner_edits["zhu"]) == {"zhu_agents": 3}
    finally:
        runner.stop()


def test_a_defect_in_a_command_is_logged_with_its_traceback_and_reported(fig7, caplog, monkeypatch):
    runner = Runner(fig7)
    replies = Replies()

    def broken(world, *args):
        raise RuntimeError("a defect")

    monkeypatch.setattr(World, "with_goal", broken)
    runner.submit(cmd.MoveGoal(50.0, 90.0, reply=replies))
    with caplog.at_level("ERROR", logger="apf_viz"):
        runner.advance(0.0)
    (record,) = [r for r in caplog.records if r.name.startswith("apf_viz")]
    assert "MoveGoal" in record.getMessage() and record.exc_info and record.exc_info[0] is RuntimeError
    assert replies.got == [("Not applied", "internal error: RuntimeError: a defect")]
    runner.advance(1.0)  # and it flies on
    assert runner.snapshot.t == pytest.approx(1.0)


def test_an_edit_gives_a_new_world_and_leaves_the_old_one_as_it_was(fig7):
    world = World.open(fig7, "modified")
    moved = world.with_obstacle_moved(world.obstacle_ids[0], 30.0, 50.0)
    assert world.scene.obstacles[0].x == 43.0 and moved.scene.obstacles[0].x == 30.0
    assert moved.version == world.version + 1 and moved.obstacle_ids == world.obstacle_ids
    tuned = moved.with_param("k_r", 1200.0)
    assert dict(moved.planner_edits["modified"]) == {} and dict(tuned.planner_edits["modified"]) == {"k_r": 1200.0}
    assert tuned.with_param("k_r", 1200.0) is tuned, "no change, the same world"
    with pytest.raises(TypeError):
        tuned.planner_edits["modified"]["k_r"] = 5.0  # type: ignore[index]  # read-only
    with pytest.raises(ValueError, match="k_r"):
        tuned.with_param("k_r", -1.0)
    with pytest.raises(ValueError, match="outside"):
        world.with_goal(500.0, 50.0)


def test_a_segment_closed_by_an_edit_counts_once(fig7):
    """After an edit the flight so far is one closed segment and an empty new one: its
    steps, time and path count once (before, the closed segment was read twice between
    the edit and the decision to resume)."""
    world = World.open(fig7, "modified")
    flight = Flight(world)
    for _ in range(400):  # 2 s
        flight.step()
    (track,) = flight.tracks
    before = flight.result(track)
    flight.rebuild(world.with_obstacle_moved(world.obstacle_ids[0], 40.0, 50.0))
    after = flight.result(track)
    assert before.steps == 2000 and after.steps == 2000
    assert after.time_s == pytest.approx(2.0) and after.path_length_m == before.path_length_m
    assert [p.steps for p in flight.parts(track)] == [2000, 0] and track.live


def test_the_view_state_counts_its_changes(fig7):
    state = ViewState()
    v0 = state.version
    state.update(surface=False)
    state.update(surface=False)  # no change: no new version
    state.show_arrow("repulsion", False)
    state.select(3)
    assert state.version == v0 + 3
    assert not state.options.surface and "repulsion" not in state.options.arrows and state.selected == 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.options.surface = True  # type: ignore[misc]  # a value: change it through the state


def test_the_flight_waits_for_a_viewer_unless_told_otherwise(fig7):
    runner = Runner(fig7, playing=False)
    runner.advance(1.0)
    assert runner.snapshot.playing is False
    runner.submit(cmd.Play(unless_touched=True))  # the first browser connects
    runner.advance(0.0)
    assert runner.snapshot.playing is True
    runner.submit(cmd.Pause())
    runner.submit(cmd.Play(unless_touched=True))  # a second browser connects: the user's pause holds
    runner.advance(0.0)
    assert runner.snapshot.playing is False


def test_each_applied_command_is_announced_with_when_it_was_made_before_its_snapshot(fig7):
    """What the app's latency figures are timed from: a command's ``issued`` (made in a
    GUI callback), told to ``on_applied`` listeners before the snapshot it leads to."""
    runner = Runner(fig7)
    seen: list[tuple[str, float, int]] = []  # (command, issued, seq of the snapshot then)
    runner.on_applied(lambda c: seen.append((type(c).__name__, c.issued, runner.snapshot.seq)))
    runner.advance(0.5)
    before = time.time()
    runner.submit(cmd.Pause())
    runner.submit(cmd.SetSpeed(-1.0))  # rejected: announced all the same
    runner.advance(0.0)
    assert [name for name, _, _ in seen] == ["Pause", "SetSpeed"]
    assert all(before <= issued <= time.time() for _, issued, _ in seen)
    assert all(seq < runner.snapshot.seq for _, _, seq in seen), "announced before the paused snapshot"
    assert runner.snapshot.playing is False
    assert cmd.Pause() == cmd.Pause(), "when a command was made is not part of what it asks"


def test_switching_the_planner_after_the_flight_ended_flies_the_new_one_from_the_start():
    runner = Runner(sc.load(ROOT / "scenes" / "paper_fig9.toml"), planner="virtual")
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    runner.submit(cmd.SetPlanner("khatib"))
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.t == 0.0 and snap.primary.planner == "khatib" and snap.primary.outcome is Outcome.RUNNING
    assert runner.results()[0].vehicle.planner == "khatib" and len(runner.results()[0].trajectory) <= 1


def test_obstacle_ids_are_never_reused_so_a_stale_edit_misses(fig7):
    runner = Runner(fig7)
    first = runner.snapshot.obstacle_ids
    runner.submit(cmd.LoadScene(sc.load(ROOT / "scenes" / "paper_fig9.toml")))
    replies = Replies()
    runner.submit(cmd.MoveObstacle(first[1], 20.0, 20.0, reply=replies))  # queued before the load took effect
    runner.advance(0.0)
    assert set(runner.snapshot.obstacle_ids).isdisjoint(first) and replies.got
    assert runner.snapshot.scene.obstacles == sc.load(ROOT / "scenes" / "paper_fig9.toml").obstacles


def test_the_runner_thread_plays_pauses_and_answers_calls(fig7):
    runner = Runner(fig7, speed=5.0)
    runner.start()
    try:
        deadline = time.monotonic() + 20
        while runner.snapshot.t < 1.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert runner.snapshot.t >= 1.0, "playing: time advances"
        runner.submit(cmd.Pause())
        t = runner.call(lambda r: r.t)
        time.sleep(0.3)
        assert runner.call(lambda r: r.t) == t, "paused: time stands still"
        runner.submit(cmd.Step(0.5))
        assert runner.call(lambda r: r.t) == pytest.approx(t + 0.5)
        with pytest.raises(ZeroDivisionError):
            runner.call(lambda r: 1 / 0)
    finally:
        runner.stop()


def test_the_scene_download_reloads_as_the_world_it_shows(fig7):
    runner = Runner(fig7, planner="khatib")
    runner.submit(cmd.AddObstacle(30.0, 60.0, 2.5))
    runner.submit(cmd.MoveObstacle(1, 58.0, 51.0))
    runner.submit(cmd.SetParam("eta", 16000.0))
    runner.submit(cmd.SetParam("k_r", 700.0))  # khatib does not use k_r: not in its file
    runner.advance(0.0)
    text = sc.dumps(runner.scene())
    back = sc.loads(text, "download.toml")
    assert back == runner.scene()
    assert back.obstacles[1:] == (sc.Obstacle(58.0, 51.0, 0.5), sc.Obstacle(30.0, 60.0, 2.5))
    assert back.planner == "khatib" and dict(back.overrides["planner"]) == {"eta": 16000.0}


def test_a_compare_mode_download_keeps_each_planners_own_edits(fig7):
    runner = Runner(fig7, planner="zhu")
    runner.submit(cmd.SetParam("zhu_agents", 3.0))
    runner.submit(cmd.SetParam("k_r", 1500.0))  # zhu's alone: virtual, chosen below, keeps its own
    runner.submit(cmd.SetPlanner("virtual"))
    runner.submit(cmd.SetCompare(True))
    runner.submit(cmd.SetParam("robot_width", 12.0))
    runner.submit(cmd.SetParam("d_o", 7.0))  # in compare mode: every planner's
    runner.advance(0.0)
    back = sc.loads(sc.dumps(runner.scene()), "download.toml")
    assert back.planner == "virtual"
    assert dict(back.overrides["planner"]) == {"zhu_agents": 3, "robot_width": 12.0, "d_o": 7.0}
    again = Runner(back, planner="virtual", compare=True)
    for name, planner in PLANNERS.items():  # every planner flies the gains it flew before
        flown = again.call(lambda r, name=name: r.world.vehicle(name).params)
        edited = runner.call(lambda r, name=name: r.world.vehicle(name).params)
        differ = {k for k in planner.uses if getattr(flown, k) != getattr(edited, k)}
        assert differ == ({"k_r"} if name == "zhu" else set()), name  # zhu's k_r: no place in the file


# The potential surface ----------------------------------------------------------------


def test_the_surface_is_the_planners_potential_and_finds_the_papers_minimum():
    fig8 = sc.load(ROOT / "scenes" / "paper_fig8.toml")
    modified = surfaces.compute(fig8, "modified", resolution=129)
    gx, gy = np.meshgrid(modified.xs, modified.ys)
    direct = evaluate(surfaces.model_of(fig8, "modified"), np.stack([gx, gy], axis=-1)).potential
    np.testing.assert_array_equal(modified.potential, direct)
    assert len(modified.minima) == 1 and abs(modified.minima[0, 0] - 50.0) < 0.5 and 35 < modified.minima[0, 1] < 50
    virtual = surfaces.compute(fig8, "virtual", resolution=129)
    assert len(virtual.minima) == 0, "the virtual obstacle removes the minimum"
    assert any(abs(x - 50.0) < 0.5 and y < 40 for x, y in virtual.saddles), "it leaves a saddle in front of the pair"


@pytest.mark.parametrize("name", ["paper_fig7", "paper_fig8", "paper_fig9"])
def test_the_surface_shows_a_local_minimum_exactly_where_the_paper_has_one(name):
    scene = sc.load(ROOT / "scenes" / f"{name}.toml")
    expected = {
        "paper_fig7": {"khatib": 1, "modified": 1, "zhu": 0, "virtual": 0},
        "paper_fig8": {"khatib": 1, "modified": 1, "zhu": 1, "virtual": 0},
        "paper_fig9": {"khatib": 0, "modified": 0, "zhu": 0, "virtual": 0},
    }[name]
    # escape's field is the modified one until it is trapped; harmonic's has no minimum
    expected |= {"escape": expected["modified"], "harmonic": 0}
    found = {}
    for planner in PLANNERS:
        minima = surfaces.compute(scene, planner).minima
        found[planner] = len(minima)
        for x, y in minima:  # on the axis, in front of the pair
            assert x == pytest.approx(50.0) and 35.0 < y < 50.0
    assert found == expected


def test_critical_points_of_a_known_function():
    xs = ys = np.linspace(-2, 2, 81)
    gx, gy = np.meshgrid(xs, ys)
    u = (gx**2 - 1) ** 2 + gy**2  # minima at (+-1, 0), a saddle at (0, 0)
    minima, saddles = surfaces.critical_points(u, xs, ys)
    assert sorted(map(tuple, minima.round(6))) == [(-1.0, 0.0), (1.0, 0.0)]
    assert saddles.round(6).tolist() == [[0.0, 0.0]]


def test_a_few_points_cluster_as_scipys_connected_components_cluster_them():
    """The compiled pairs-and-unions of up to 256 points against scipy's graph: the same
    clusters, numbered alike (in the order of their first points)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(3)
    for _ in range(200):
        n, radius = int(rng.integers(2, 257)), float(rng.uniform(0.05, 1.5))
        points = rng.uniform(0.0, 10.0, (n, 2))
        d = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
        i, j = np.nonzero(np.triu(d <= radius, k=1))
        count, label = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
        mine = surfaces._clusters(points, radius)
        assert mine[0] == count and np.array_equal(mine[1], label)


def test_the_basins_block_exactly_the_grid_points_inside_an_obstacle():
    """The compiled marking of the grid points inside obstacles (on a rim too) against
    the distances themselves, on crowded random worlds, the grid's edges included."""
    rng = np.random.default_rng(5)
    xs, ys = np.linspace(0.0, 100.0, 101), np.linspace(-20.0, 60.0, 81)
    for _ in range(30):
        m = int(rng.integers(1, 60))
        obstacles = np.column_stack([rng.uniform(-10, 110, m), rng.uniform(-30, 70, m), rng.uniform(0.1, 9.0, m)])
        obstacles[0] = [50.0, 20.0, 3.0]  # grid points on its rim: 3 m from the centre exactly
        label = np.zeros((len(ys), len(xs)), dtype=np.intp)
        surfaces._block(label, xs, ys, obstacles)
        gx, gy = np.meshgrid(xs, ys)
        inside = (np.hypot(gx[..., None] - obstacles[:, 0], gy[..., None] - obstacles[:, 1]) <= obstacles[:, 2]).any(-1)
        assert np.array_equal(label == surfaces.BLOCKED, inside)
        assert label[20 + 20, 53] == surfaces.BLOCKED  # the rim point (53, 20)


def test_the_contour_lines_are_contourpys_segments_for_segment(fig7):
    """Marching squares against contourpy (matplotlib's contouring) on two maps: the same
    segments (to the millimetre, either way round), at the heights asked for."""
    from contourpy import LineType, contour_generator
    from scipy.spatial import KDTree

    for scene, planner in ((fig7, "virtual"), (sc.random_clutter(seed=2, count=50), "khatib")):
        surf = surfaces.compute(scene, planner)
        mine = surfaces.contour_lines(surf, levels=16)
        gen = contour_generator(surf.xs, surf.ys, surf.level(), line_type=LineType.SeparateCode)
        theirs = []
        for v in np.linspace(0, 1, 18)[1:-1]:
            for line in gen.lines(v)[0]:  # type: ignore[index]
                assert line is not None
                theirs.extend(zip(line[:-1], line[1:], strict=True))

        def canonical(pairs) -> np.ndarray:  # (K, 4): each segment's ends, the lower first
            ends = np.array([[np.asarray(p, dtype=float)[:2], np.asarray(q, dtype=float)[:2]] for p, q in pairs])
            first_high = (ends[:, 0, 0] > ends[:, 1, 0]) | (
                (ends[:, 0, 0] == ends[:, 1, 0]) & (ends[:, 0, 1] > ends[:, 1, 1])
            )
            ends[first_high] = ends[first_high][:, ::-1]
            return ends.reshape(len(ends), 4)

        a, b = canonical(mine), canonical(theirs)
        for x, y in ((a, b), (b, a)):  # every segment of each has its twin in the other, within 1 mm
            assert (KDTree(y).query(x)[0] < 1e-3).all()
        assert len(mine) == len(theirs) and (mine[:, :, 2] == 0).all()
        lifted = surfaces.contour_lines(surf, levels=16, depth=20.0)
        assert np.allclose(lifted[:, :, :2], mine[:, :, :2]) and (lifted[:, :, 2] < 0).all()


def test_thinned_contours_stay_within_the_tolerance_and_keep_their_ends(fig7):
    """Thinned contour lines, on three maps (the second with a 3D surface's heights):
    every crossing of the marching squares' lines lies within the tolerance of a thinned
    segment at its own height, every thinned end is one of those crossings, the lines
    keep their open ends (the points on one segment only) and close the closed ones
    (every other point is on two), and a smooth field needs far fewer segments."""
    from scipy.spatial import KDTree

    cases = ((fig7, "virtual", None), (sc.random_clutter(seed=2, count=50), "khatib", 20.0),
             (sc.random_clutter(seed=10, count=50), "harmonic", None))  # fmt: skip
    for scene, planner, depth in cases:
        surf = surfaces.compute(scene, planner)
        tolerance = 0.1 * float(surf.xs[1] - surf.xs[0])
        raw = surfaces.contour_lines(surf, depth=depth)
        thin = surfaces.contour_lines(surf, depth=depth, tolerance=tolerance)
        assert thin.dtype == np.float32 and thin.shape[1:] == (2, 3) and len(thin) < 0.75 * len(raw)
        points = raw.reshape(-1, 3).astype(float)
        assert (KDTree(points).query(thin.reshape(-1, 3).astype(float))[0] == 0.0).all()
        a, b = thin[:, 0].astype(float), thin[:, 1].astype(float)
        for level in np.unique(points[:, 2]):  # each level's crossings against its own segments
            p = points[points[:, 2] == level][:, None, :2]
            on = (a[:, 2] == level)
            d = b[on, :2] - a[on, :2]
            t = np.clip(((p - a[on, :2]) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-300), 0.0, 1.0)
            gap = np.linalg.norm(p - (a[on, :2] + t[..., None] * d), axis=-1).min(axis=1)
            assert gap.max() <= tolerance * (1 + 1e-6), (planner, level, gap.max())

        def ends(segments: np.ndarray) -> set:  # the points on one segment only
            keys, counts = np.unique(segments.reshape(-1, 3), axis=0, return_counts=True)
            assert (counts <= 2).all()
            return {tuple(k) for k in keys[counts == 1]}

        assert ends(thin) == ends(raw)


def test_the_height_field_spans_the_depth_below_the_ground(fig7):
    surf = surfaces.compute(fig7, "virtual", resolution=33)
    vertices, faces, colors = surfaces.height_field(surf, depth=20.0)
    assert vertices.shape == (33 * 33, 3) and faces.shape == (2 * 32 * 32, 3) and colors.shape == (33 * 33, 4)
    assert vertices[:, 2].min() == pytest.approx(-20.0) and vertices[:, 2].max() == pytest.approx(0.0)
    goal_height = surfaces.height_at(surf, 20.0, np.array([fig7.goal]))[0]
    assert goal_height < -19.0, "the goal is the bottom of the bowl"


# The view and the app on a real server (no browser) -------------------------------------


@pytest.fixture
def app(tmp_path):
    from apf_viz.app.server import App

    a = App(near_obstacle_scene(), port=0, exports=tmp_path / "exports", planner="modified")
    yield a
    a.stop()


def test_the_view_draws_the_snapshot(app):
    app.runner.advance(0.1)
    app.runner.submit(cmd.MoveObstacle(0, 50.0, 20.0))
    app.runner.advance(0.0)
    snap = app.runner.snapshot
    app.draw(snap)
    view = app.view
    (handle, geom, known) = view._obstacles[0]
    assert geom == (50.0, 20.0, 2.0) and known and tuple(handle.position) == pytest.approx((50.0, 20.0, 5.0))
    nodes = view._vehicles["modified"]
    assert tuple(nodes.frame.position) == pytest.approx(tuple(snap.primary.state[S.POS]), abs=1e-6)
    arrows = nodes.arrows["repulsion"]
    start, tip = arrows.points[0]
    assert start == pytest.approx(snap.primary.state[S.POS], abs=1e-4)
    direction = (tip - start)[:2] / np.linalg.norm((tip - start)[:2])
    force = snap.primary.repulsion[0] / np.linalg.norm(snap.primary.repulsion[0])
    assert direction == pytest.approx(force, abs=1e-5)
    deadline = time.monotonic() + 10
    while view.surface is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert view.surface is not None and view.surface.potential.shape == (101, 101)
    assert "/surface/mesh" in [h.name for h in view._surface_handles]


def test_a_frame_drawn_from_an_older_snapshot_does_not_bring_its_surface_back(app):
    # The frame thread draws the snapshot it read, and asks for its surface after the
    # runner has published (and asked for) a newer world's.
    view = app.view
    old = app.runner.snapshot
    app.runner.submit(cmd.MoveObstacle(0, 50.0, 20.0))
    app.runner.advance(0.0)
    new = app.runner.snapshot
    assert new.world_version > old.world_version
    view.notify(new)
    assert view.surfaces.sent(new.world_version, timeout=30.0) is not None
    drawn = view.surface
    view.notify(old)
    rebuilt = view.surfaces.wait(timeout=2.0)  # a rebuild would come within ~0.2 s
    assert not rebuilt and view.surface is drawn


class _WireClient:
    """A viewer without a browser: a websocket client that decodes viser's frames (16 bytes
    of sizes, zstd-compressed msgpack, then the raw arrays) and keeps the broadcast scene
    they describe, node by node. It answers the app's frame requests as viser's client
    does (:mod:`apf_viz.app.pacing`)."""

    def __init__(self, url: str):
        import viser
        import websockets.sync.client

        protocol = f"viser-v{viser.__version__}"
        self.ws = websockets.sync.client.connect(url.replace("http", "ws"), subprotocols=[protocol], max_size=None)
        # A browser reports its camera first; only then is it a connected client.
        camera = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (50.0, -30.0, 60.0),
                  "fov": 1.0, "near": 0.1, "far": 1000.0, "image_height": 720, "image_width": 1280,
                  "look_at": (50.0, 50.0, 0.0), "up_direction": (0.0, 0.0, 1.0)}  # fmt: skip
        import msgspec

        self.ws.send(msgspec.msgpack.encode(camera))
        self.nodes: dict[str, dict] = {}
        self.last_scene_message = time.monotonic()
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        import msgspec
        import websockets
        import zstandard

        try:
            for data in self.ws:
                size, packed = int.from_bytes(data[0:8], "little"), int.from_bytes(data[8:16], "little")
                frame = msgspec.msgpack.decode(zstandard.ZstdDecompressor().decompress(data[16 : 16 + packed], size))
                offset, buffers = 16 + packed, []
                for n in frame["binaryBufferLengths"]:
                    offset += -offset % 8
                    buffers.append(bytes(data[offset : offset + n]))
                    offset += n
                for message in frame["messages"]:
                    self._apply(_unpack(message, buffers))
        except websockets.ConnectionClosed:
            pass

    def _apply(self, m: dict) -> None:
        kind, name = m["type"], m.get("name")
        if kind == "LocalStorageGetItemRequestMessage":  # as viser's client answers it (nothing stored)
            import msgspec

            answer = {"type": "LocalStorageGetItemResponseMessage", "value": None, "error": None,
                      "request_uuid": m["request_uuid"]}  # fmt: skip
            self.ws.send(msgspec.msgpack.encode(answer))
            return
        if kind.startswith("Gui") or name is None or m.get("owner", "") != "":
            return  # the panels, and anything drawn for one client alone
        self.last_scene_message = time.monotonic()
        if "props" in m:
            self.nodes[name] = {"type": kind, **m["props"]}
        elif kind == "RemoveSceneNodeMessage":
            self.nodes.pop(name, None)
        elif kind == "SetPositionMessage":
            self.nodes.setdefault(name, {})["position"] = tuple(m["position"])
        elif kind == "SetOrientationMessage":
            self.nodes.setdefault(name, {})["wxyz"] = tuple(m["wxyz"])
        elif kind == "SetSceneNodeVisibilityMessage":
            self.nodes.setdefault(name, {})["visible"] = m["visible"]
        elif kind == "SceneNodeUpdateMessage":
            self.nodes.setdefault(name, {}).update(m["updates"])

    def settled(self, quiet_s: float = 1.0, timeout: float = 30.0) -> dict[str, dict]:
        """The scene once no scene message has come for ``quiet_s``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() - self.last_scene_message < quiet_s:
            assert time.monotonic() < deadline, "the scene never settled"
            time.sleep(0.1)
        return self.nodes

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)


def _unpack(value, buffers: list[bytes]):
    """``value`` with viser's array placeholders replaced by the arrays' bytes and dtype."""
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            return ("array", value["dtype"], buffers[value["__binary_index"]])
        return {k: _unpack(v, buffers) for k, v in value.items()}
    if isinstance(value, list):
        return [_unpack(v, buffers) for v in value]
    return value


@pytest.mark.slow
def test_clients_connected_at_once_and_one_joining_late_see_the_same_world(tmp_path):
    from apf_viz.app.server import App

    fig8 = sc.load(ROOT / "scenes" / "paper_fig8.toml")
    app = App(fig8, port=0, exports=tmp_path, compare=True).start()
    clients = []
    try:
        clients = [_WireClient(app.url), _WireClient(app.url)]
        deadline = time.monotonic() + 30  # the first viewer starts the flight
        while app.runner.snapshot.t < 2.0:
            assert time.monotonic() < deadline, "the flight did not start"
            time.sleep(0.05)
        app.runner.submit(cmd.MoveObstacle(0, 30.0, 40.0))  # an edit while both watch
        app.runner.submit(cmd.AddObstacle(70.0, 70.0, 3.0))
        app.runner.submit(cmd.Pause())
        snap = app.runner.call(lambda r: r.snapshot)
        deadline = time.monotonic() + 30  # the map's first drawing compiles its loops in the worker: seconds here
        while app.view.drawn is None:
            assert time.monotonic() < deadline, "no map drawn"
            time.sleep(0.05)
        clients.append(_WireClient(app.url))  # joins late: gets the world as it is now
        worlds = [c.settled() for c in clients]
        assert worlds[1] == worlds[0] and worlds[2] == worlds[0]
        world = worlds[0]
        assert world["/obstacles/0"]["position"] == pytest.approx((30.0, 40.0, 5.0))
        added = max(int(n.rsplit("/", 1)[1]) for n in world if n.startswith("/obstacles/"))
        assert world[f"/obstacles/{added}"]["position"] == pytest.approx((70.0, 70.0, 5.0))
        assert world[f"/obstacles/{added}"]["radius"] == pytest.approx(3.0)
        for v in snap.vehicles:  # each planner's quadrotor where the runner last had it
            assert world[f"/vehicles/{v.planner}"]["position"] == pytest.approx(tuple(v.state[S.POS]), abs=1e-6)
        assert world["/map/ground"]["type"] == "ImageMessage"  # the heat map
        assert world["/surface/mesh"]["type"] == "GlbMessage"  # the 3D surface, ready while hidden
    finally:
        for c in clients:
            c.close()
        app.stop()


def test_a_scene_with_any_valid_tilt_limit_opens(tmp_path):
    from apf_viz.app.server import App

    steep = dataclasses.replace(near_obstacle_scene(), overrides={"controller": {"max_tilt_deg": MAX_TILT_DEG}})
    a = App(steep, port=0, exports=tmp_path)
    try:
        assert a.panels.tilt.value == MAX_TILT_DEG and a.runner.snapshot.controller.max_tilt_deg == MAX_TILT_DEG
    finally:
        a.stop()


def test_exports_are_written_under_the_exports_folder_with_generated_names(app):
    app.runner.advance(2.0)
    path, data = app.exporter.trajectory("csv")
    assert path.parent == app.exporter.folder and re.fullmatch(r"near_modified_\d{8}-\d{6}\.csv", path.name)
    assert data.decode().splitlines()[0] == ",".join(export.CSV_HEADER)
    traj = export.read_csv(data.decode())["modified"]
    assert 2.0 - SimParams().record_dt <= traj[-1, Col.t] < 2.0  # samples every record_dt, up to now
    path2, data2 = app.exporter.trajectory("json")
    scene, trajectories, runs = export.read_json(data2.decode())
    assert scene.name == "near" and runs[0]["planner"] == "modified" and path2.read_bytes() == data2
    assert app.exporter.trajectory("csv")[0] != path, "a second export does not overwrite the first"


def test_an_export_after_a_planner_switch_labels_each_stretch_with_the_planner_that_flew_it(app):
    app.runner.advance(2.0)
    app.runner.submit(cmd.SetPlanner("virtual"))
    app.runner.advance(0.0)
    app.runner.submit(cmd.MoveObstacle(0, 50.0, 25.0))  # an edit: a new segment, the same planner
    app.runner.advance(2.0)
    whole = app.runner.call(lambda r: r.results())[0].trajectory
    path, data = app.exporter.trajectory("csv")
    assert re.fullmatch(r"near_modified\+virtual_\d{8}-\d{6}\.csv", path.name)
    flown = export.read_csv(data.decode())
    assert set(flown) == {"modified", "virtual"}
    assert flown["modified"][-1, 0] < 2.0 <= flown["virtual"][0, 0] and flown["virtual"][-1, 0] > 3.5
    np.testing.assert_array_equal(np.concatenate([flown["modified"], flown["virtual"]]), whole)
    _, trajectories, runs = export.read_json(app.exporter.trajectory("json")[1].decode())
    assert [r["planner"] for r in runs] == ["modified", "virtual"]
    assert runs[0]["summary"]["outcome"] == "running" and "k_a" in runs[1]["params"]["planner"]


# `apf-viz serve` ------------------------------------------------------------------------


def _serve(*args: str, cwd: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "apf_viz", *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        match = re.search(r"apf-viz: serving .* on (http://\S+)", line)
        if match:
            proc.lines = lines  # type: ignore[attr-defined]  # the rest of the output
            return proc, match.group(1)
    proc.kill()
    raise AssertionError("the server printed no address within 60 s")


@pytest.mark.slow
@pytest.mark.parametrize("args", [(), ("serve", "paper_fig9", "--port", "0"), ("--port", "8201"),
                                  ("paper_fig9", "--port", "8202")])  # fmt: skip
def test_serve_prints_its_local_address_serves_the_page_and_frees_the_port_on_ctrl_c(args, tmp_path):
    # With no arguments: port 8080, or the next free one if it is taken; serve's options,
    # and its scene, without the word serve. A shipped scene is named from a folder that
    # has no scenes/.
    args_used: tuple[str, ...] = args
    proc, url = _serve(*args_used, cwd=tmp_path)
    try:
        host, port = re.match(r"http://([\d.]+):(\d+)", url).groups()
        assert host == "127.0.0.1"
        if not args:
            assert int(port) >= 8080
        if args and args[0] != "serve":
            assert int(port) >= int(args[-1])  # the port asked for, or the next free one
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
    finally:
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: to the whole group, the surface worker too
        proc.wait(timeout=20)
    time.sleep(0.2)
    out = "".join(iter_queue(proc.lines))
    assert proc.returncode == 0 and "stopped" in out and "Traceback" not in out
    with pytest.raises(OSError), socket.create_connection((host, int(port)), timeout=2):
        pass


def iter_queue(q: queue.Queue):
    while True:
        try:
            yield q.get_nowait()
        except queue.Empty:
            return


@pytest.mark.slow
def test_kill_stops_the_server_and_its_worker(tmp_path):
    proc, url = _serve("serve", "--port", "0", cwd=tmp_path)
    port = int(url.rsplit(":", 1)[1])
    proc.terminate()  # SIGTERM to the server alone
    proc.wait(timeout=20)
    assert proc.returncode == 0
    time.sleep(0.5)
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", port), timeout=2):
        pass
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # nothing of its group is left: the surface worker stopped too
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("a process of the server's group outlived it by 10 s")


def test_serve_rejects_a_bad_scene_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[world]\nbounds = [0, 10, 0, 10]\n[start]\nposition = [1, 1]\n')
    out = subprocess.run([sys.executable, "-m", "apf_viz", "serve", str(bad)], capture_output=True, text=True,
                         timeout=60, env={**os.environ})  # fmt: skip
    assert out.returncode == 2 and out.stderr.strip() == f"apf-viz: error: {bad}: goal: missing"


@pytest.mark.slow
def test_a_script_without_a_main_guard_can_open_the_app(tmp_path):
    """The surface worker is a spawned process; it must not run the user's script again."""
    script = tmp_path / "lab.py"
    script.write_text(
        "import time\n"
        "from apf_viz.worlds import scene\n"
        "from apf_viz.app.server import App\n"
        f"app = App(scene.load({str(FIG7)!r}), port=0, exports={str(tmp_path)!r}).start()\n"
        "deadline = time.monotonic() + 30\n"
        "while app.view.surface is None and time.monotonic() < deadline:\n"
        "    time.sleep(0.1)\n"
        "print('surface', app.view.surface is not None, app.view.surfaces.in_worker)\n"
        "app.stop()\n"
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "surface True True" in out.stdout, "drawn by the worker, not by the fallback"
    assert "Traceback" not in out.stderr + out.stdout


class _BrowserThatNeverRenders:
    """A client whose renderer does not answer (a tab in the background)."""

    def __init__(self) -> None:
        self.notes: list[tuple[str, str]] = []
        self.downloads: list[str] = []

    def get_render(self, **kwargs):
        raise TimeoutError

    def add_notification(self, title: str, body: str, **kwargs) -> None:
        self.notes.append((title, body))

    def send_file_download(self, name: str, data: bytes, **kwargs) -> None:
        self.downloads.append(name)


def test_a_screenshot_the_browser_does_not_render_says_so_and_writes_nothing(app):
    client = _BrowserThatNeverRenders()
    assert app.exporter.send_screenshot(client) is None
    assert client.notes and client.notes[0][0] == "Screenshot failed" and "did not render" in client.notes[0][1]
    assert client.downloads == [] and not app.exporter.folder.exists()


def test_a_flight_edited_mid_flight_replays_headless_with_the_same_events_and_trajectory(app, tmp_path, capsys):
    """Fig. 7 flown by the modified APF in the app: an obstacle added at 6 s, another
    moved and K_r changed at 9 s, one deleted once the vehicle is stuck (which frees
    it). The app's exports hold every edit with its time; the scene it exports replays
    with `apf-viz run` to the same events and the same trajectory, bit for bit."""
    from helpers import apf_here

    app.runner.load(sc.load(FIG7), "paper_fig7")
    app.runner.submit(cmd.SetPlanner("modified"))
    app.runner.advance(6.0)
    app.runner.submit(cmd.AddObstacle(30.0, 60.0, 1.0))
    app.runner.advance(3.0)
    app.runner.submit(cmd.MoveObstacle(app.runner.snapshot.obstacle_ids[0], 41.0, 50.0))
    app.runner.submit(cmd.SetParam("k_r", 950.0))
    while app.runner.snapshot.primary.outcome is Outcome.RUNNING:
        app.runner.advance(5.0)
    assert app.runner.snapshot.primary.outcome is Outcome.LOCAL_MINIMUM
    stuck_at = app.runner.snapshot.t
    app.runner.submit(cmd.DeleteObstacle(app.runner.snapshot.obstacle_ids[1]))
    app.runner.advance(0.0)
    while app.runner.snapshot.primary.outcome is Outcome.RUNNING:
        app.runner.advance(5.0)
    assert app.runner.snapshot.primary.outcome is Outcome.GOAL

    # The record: each edit an event at its time, in the JSON and the CSV.
    _, data = app.exporter.trajectory("json")
    _, _, (run,) = export.read_json(data.decode())
    edits = [(e["t"], e["kind"]) for e in run["events"] if e["kind"] not in ("local_minimum", "saddle_escape")]
    assert edits == [(0.0, "scene_loaded"), (6.0, "obstacle_added"), (pytest.approx(9.0), "obstacle_moved"),
                     (pytest.approx(9.0), "gain_changed"), (stuck_at, "obstacle_deleted")]  # fmt: skip
    added = next(e for e in run["events"] if e["kind"] == "obstacle_added")
    assert added["position"] == [30.0, 60.0] and added["radius"] == 1.0 and added["obstacle"] == 2
    gain = next(e for e in run["events"] if e["kind"] == "gain_changed")
    assert gain["key"] == "k_r" and gain["value"] == 950.0
    _, csv_data = app.exporter.trajectory("csv")
    noted = export.read_csv_events(csv_data.decode())["modified"]
    assert [n.split()[0] for n in noted if n.split()[0] in ("obstacle_added", "obstacle_deleted")] == [
        "obstacle_added", "obstacle_deleted"]  # fmt: skip
    assert any(n.startswith("obstacle_added t=6.0 x=30.0 y=60.0") for n in noted)

    # The scene exported: the flight's start and its edits, replayed by apf-viz run.
    path, toml = app.exporter.replay_scene()
    scene = sc.loads(toml.decode(), path.name)
    assert [e.what for e in scene.edits] == ["add", "move", "set", "delete"]
    assert scene.obstacles == sc.load(FIG7).obstacles, "the obstacles the flight began with"
    out = tmp_path / "replayed.json"
    code, stdout, stderr = apf_here(capsys, "run", str(path), "--planner", "modified", "--out", str(out))
    assert code == 0, stderr
    assert "obstacle 2 added at (30.00, 60.00), radius 1.00 m" in stdout and "k_r set to 950.0" in stdout
    _, _, (replayed,) = export.read_json(out.read_text())
    opened, *events = run["events"]
    assert opened["kind"] == "scene_loaded" and opened["t"] == 0.0 and opened["value"] == "paper_fig7"
    assert replayed["events"] == events, "the same events (the app's record opens with the load)"
    assert replayed["summary"] == run["summary"]
    np.testing.assert_array_equal(np.array(replayed["trajectory"]), np.array(run["trajectory"]))


def test_colours_in_cie_lab_and_every_planner_far_from_every_arrow():
    from apf_viz.output import colours

    assert colours.lab((255, 0, 0)) == pytest.approx((53.2408, 80.0925, 67.2032), abs=1e-3)  # sRGB red, D65
    assert colours.lab((255, 255, 255)) == pytest.approx((100.0, 0.0, 0.0), abs=1e-3)
    assert colours.lab((0, 0, 0)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert colours.delta_e((255, 0, 0), (0, 0, 255)) == pytest.approx(176.3, abs=0.1)
    for name, planner in PLANNERS.items():
        arrow, distance = colours.nearest_arrow(planner.color)
        assert distance >= colours.MIN_DELTA_E, f"{name} is {distance:.1f} from the {arrow} arrow"


def test_the_scene_panel_says_what_was_edited_and_that_its_description_is_the_loaded_scenes(fig7):
    from apf_viz.app.panels import key_html, scene_info

    runner = Runner(fig7, planner="modified")
    assert "Edited" not in scene_info(runner.snapshot.scene, "paper_fig7", runner.snapshot.changes)
    runner.submit(cmd.AddObstacle(20.0, 70.0, 1.0))
    runner.submit(cmd.MoveObstacle(runner.snapshot.obstacle_ids[0], 40.0, 50.0))
    runner.submit(cmd.MoveObstacle(runner.snapshot.obstacle_ids[1], 60.0, 50.0))
    runner.submit(cmd.SetParam("k_r", 700.0))
    runner.advance(0.0)
    snap = runner.snapshot
    assert snap.changes == "1 obstacle added, 2 moved, k_r changed"
    text = scene_info(snap.scene, "paper_fig7", snap.changes, snap.loaded)
    assert "**Edited**: 1 obstacle added, 2 moved, k\\_r changed. As loaded" in text
    assert "Stated outcomes (as loaded): khatib local minimum" in text
    key = key_html(snap, None, ViewState().options)
    for words in ("start", "goal", "obstacle, not yet sensed", "Zhu's agents", "sensing ring", "navigation force",
                  "basin", "route", "before the last edit", "modified</b>: flying"):  # fmt: skip
        assert words in key, words


def test_an_edit_splits_the_trail_into_the_part_flown_before_it_and_after(app):
    app.runner.advance(3.0)
    app.runner.submit(cmd.AddObstacle(30.0, 30.0, 1.0))
    app.runner.advance(2.0)
    snap = app.runner.snapshot
    v = snap.primary
    assert v.trail_split == 31 and len(v.trail) == 51  # 0 to 3 s, then to 5 s, a point every 0.1 s
    app.draw(snap)
    nodes = app.view._vehicles["modified"]
    assert nodes.before is not None and len(nodes.before.points) == 30, "the paler part: the first 31 points"
    drawn = np.concatenate([h.points for h in nodes.trails])
    assert drawn[0, 0] == pytest.approx(v.trail[30]) and drawn[-1, 1] == pytest.approx(v.trail[-1])


def test_rings_nest_where_vehicles_share_a_place_and_the_png_legend_names_each_planner(fig7):
    from apf_viz.app.exports import legend_lines, with_legend
    from apf_viz.app.view import RING_RADIUS, RING_STEP, ring_radii

    runner = Runner(fig7, compare=True)
    radii = ring_radii(runner.snapshot)  # every vehicle at the start
    assert sorted(radii.values()) == pytest.approx([RING_RADIUS + k * RING_STEP for k in range(len(PLANNERS))])
    while runner.snapshot.flying:
        runner.advance(10.0)
    snap = runner.snapshot
    lines = dict((text.split(":")[0], (colour, text)) for colour, text in legend_lines(snap))
    assert set(lines) == set(PLANNERS)
    assert lines["khatib"][1].startswith("khatib: settling into a local minimum at 19.9 s")
    assert lines["zhu"][1].startswith("zhu: goal reached at ")
    image = np.full((400, 600, 3), 200, dtype=np.uint8)
    out = with_legend(image, snap)
    for name, planner in PLANNERS.items():
        assert (np.abs(out.astype(int) - planner.color).max(axis=2) == 0).sum() > 20, f"{name}'s swatch"


def test_the_app_exports_its_flight_as_video(app):
    import imageio.v2 as imageio

    app.runner.advance(1.0)
    app.runner.submit(cmd.MoveObstacle(0, 45.0, 30.0))
    app.runner.advance(1.0)
    path, data = app.exporter.video()
    assert path.suffix == ".mp4" and path.parent == app.exporter.folder and path.read_bytes() == data
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        assert reader.count_frames() == 41 and reader.get_meta_data()["fps"] == 20.0  # 0 to 2 s at 20 per second
    finally:
        reader.close()
