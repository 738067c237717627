"""The planners that cannot be trapped: ``harmonic`` (a harmonic potential over the
known map) and ``escape`` (the modified field, and the map's geodesic field once
trapped)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from apf_viz.flight.simulation import Outcome, Simulation, make_vehicle, sim_params
from apf_viz.planning import PAPER_PLANNERS, PLANNERS, get_planner
from apf_viz.planning import navigation as nav
from apf_viz.studies.families import generate, parse_spec
from apf_viz.studies.solvability import check
from apf_viz.vehicle.quadrotor import QuadrotorParams, S
from apf_viz.worlds.scene import Obstacle, Scene, load

SCENES = Path(__file__).parent / "scenes" / "escape"
"""One scene of each family, each a trap for the paper's planners, for ``escape``."""


def _ascent_ends(psi: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Where climbing ``psi`` from every node ends: each node's highest 4-neighbour, if
    higher than the node, followed to its end (by pointer doubling)."""
    ny, nx = psi.shape
    padded = np.pad(psi, 1, constant_values=-np.inf)
    here = np.arange(ny * nx).reshape(ny, nx)
    best, nxt = psi.copy(), here.copy()
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        value = padded[1 + di : 1 + di + ny, 1 + dj : 1 + dj + nx]
        step = value > best
        best = np.where(step, value, best)
        nxt = np.where(step, here + di * nx + dj, nxt)
    nxt = np.where(free, nxt, here).ravel()
    for _ in range(int(math.ceil(math.log2(ny * nx))) + 1):
        nxt = nxt[nxt]
    return nxt.reshape(ny, nx)


@pytest.mark.parametrize("family", ["clutter", "clutter:count=40", "row", "cup", "wall", "corridor", "zigzag"])
def test_harmonic_has_no_local_minimum_climbing_from_every_free_node(family):
    params = get_planner("harmonic").defaults
    inflate = QuadrotorParams().body_radius + params.nav_margin
    spec = parse_spec(family)
    for seed in (11, 12):
        scene = generate(spec, seed)
        grid = nav.nav_grid(scene.bounds, scene.obstacle_array(), inflate, params.nav_cell)
        psi = nav.harmonic(grid, scene.goal)
        goal = np.ravel_multi_index(grid.node(*scene.goal), psi.shape)
        reached = psi > 0  # the nodes joined to the goal (0: blocked, the edge, cut off)
        assert reached.sum() > 0.5 * reached.size
        ends = _ascent_ends(psi, reached)
        stuck = reached & (ends != goal)
        assert not stuck.any(), f"{scene.name}: {int(stuck.sum())} nodes climb to a maximum that is not the goal"


def test_the_harmonic_field_is_cut_off_only_where_the_goal_cannot_be_reached():
    """A node with ``psi = 0`` that is free is not joined to the goal on the grid."""
    params = get_planner("harmonic").defaults
    scene = generate(parse_spec("wall"), 3)
    grid = nav.nav_grid(scene.bounds, scene.obstacle_array(), QuadrotorParams().body_radius, params.nav_cell)
    psi = nav.harmonic(grid, scene.goal)
    interior = ~grid.blocked
    interior[0, :] = interior[-1, :] = interior[:, 0] = interior[:, -1] = False
    zero = interior & (psi == 0)
    for i, j in zip(*np.nonzero(zero), strict=True):
        x, y = grid.x0 + j * grid.cell, grid.y0 + i * grid.cell
        assert not nav.connected(grid, (x, y), scene.goal)


def _fly(scenes: list[Scene], planners: tuple[str, ...]):
    vehicles = [make_vehicle(s, p) for s in scenes for p in planners]
    return Simulation(vehicles, sim_params(scenes[0])).run()


def test_escape_reaches_the_goal_in_a_trap_of_every_family():
    files = sorted(SCENES.glob("*.toml"))
    families = {f.stem.split("-")[0].split("+")[0] for f in files}
    assert families == {"clutter", "pair", "row", "cup", "wall", "corridor", "zigzag"}
    scenes = [load(f) for f in files]
    results = _fly(scenes, ("escape", "modified"))
    for scene, (escape, modified) in zip(scenes, zip(results[::2], results[1::2], strict=True), strict=True):
        assert modified.outcome is Outcome.LOCAL_MINIMUM, f"{scene.name}: not a trap for modified"
        assert escape.outcome is Outcome.GOAL, f"{scene.name}: escape {escape.outcome.value}"
        assert escape.min_clearance_m > 0
        assert any(e.kind == "escape" for e in escape.events)
        shortest = check(scene).shortest_m
        assert shortest is not None and escape.path_length_m < 2.0 * shortest


def test_neither_new_planner_collides_or_leaves_the_world_on_random_scenes():
    """A seed of each family (the sweep flies hundreds: see the README's table)."""
    families = ("clutter", "clutter:count=40", "pair", "row", "cup", "wall", "corridor", "zigzag")
    scenes = [generate(parse_spec(f), 21) for f in families]
    solvable = {s.name: check(s).solvable for s in scenes}
    for r in _fly(scenes, ("harmonic", "escape")):
        where = f"{r.vehicle.planner} in {r.vehicle.scene.name}"
        assert r.min_clearance_m > 0, where
        assert r.outcome is (Outcome.GOAL if solvable[r.vehicle.scene.name] else Outcome.NO_PATH), where


def _enclosed_goal() -> Scene:
    """A ring of overlapping discs round the goal: no way in."""
    goal = (50.0, 70.0)
    ring = [Obstacle(goal[0] + 8 * math.cos(a), goal[1] + 8 * math.sin(a), 1.5)
            for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)]  # fmt: skip
    return Scene(name="enclosed", bounds=(0.0, 100.0, 0.0, 100.0), start=(50.0, 10.0), goal=goal, obstacles=tuple(ring))


def test_an_unreachable_goal_ends_in_no_path_not_a_timeout():
    scene = _enclosed_goal()
    assert not check(scene).solvable
    escape, harmonic = _fly([scene], ("escape", "harmonic"))
    assert escape.outcome is Outcome.NO_PATH and harmonic.outcome is Outcome.NO_PATH
    assert escape.time_s < 0.5 * sim_params(scene).t_max
    assert harmonic.time_s == 0.0  # it knows the whole map at the start
    for r in (escape, harmonic):
        assert r.min_clearance_m > 0
        assert [e.kind for e in r.events][-1] == "no_path"


def test_six_planners_the_paper_s_four_first():
    assert tuple(PLANNERS)[:4] == PAPER_PLANNERS
    assert set(PLANNERS) == {*PAPER_PLANNERS, "harmonic", "escape"}
    for name in ("harmonic", "escape"):  # each in a module of its own, governed
        planner = get_planner(name)
        assert type(planner).__module__ == f"apf_viz.planning.{name}" and planner.governed


# In the app ----------------------------------------------------------------------------


def test_the_app_shows_escape_s_mode_route_trap_and_pull():
    from apf_viz.app.panels import status_text
    from apf_viz.app.runner import Runner

    fig7 = load(Path(__file__).parent.parent / "scenes" / "paper_fig7.toml")
    runner = Runner(fig7, planner="escape")
    runner.advance(21.0)  # trapped in front of the pair at 18.7 s: escaping by its map
    v = runner.snapshot.primary
    g = v.guidance
    assert v.outcome is Outcome.RUNNING and g is not None and g.force is not None
    assert g.trapped_at is not None and abs(g.trapped_at[1] - 39.3) < 1.0
    assert g.text.startswith("escaping by its map since t = 18.7 s")
    assert len(g.route) > 10 and np.hypot(*(g.route[-1] - np.array(fig7.goal))) < 1.0
    np.testing.assert_array_equal(v.attraction, 0.0)  # its pull replaces the field's
    np.testing.assert_allclose(v.total, g.force - 2.0 * v.state[S.VXY])
    assert "escape is escaping by its map since t = 18.7 s" in status_text(runner.snapshot, None)
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    (app_result,) = runner.results()
    (cli_result,) = _fly([fig7], ("escape",))
    assert app_result.outcome is cli_result.outcome is Outcome.GOAL
    np.testing.assert_array_equal(app_result.trajectory, cli_result.trajectory)  # the app flies what run flies


def test_harmonic_s_surface_is_its_field_with_no_minimum_but_the_goal():
    from apf_viz.output import maps as surfaces

    scene = generate(parse_spec("wall"), 5)
    surf = surfaces.compute(scene, "harmonic", resolution=61)
    assert len(surf.minima) == 0
    assert np.isfinite(surf.potential).all()
    gi = np.argmin(np.abs(surf.ys - scene.goal[1]))
    gj = np.argmin(np.abs(surf.xs - scene.goal[0]))
    assert surf.potential[gi, gj] == pytest.approx(surf.potential.min(), abs=1.0)
    assert len(surfaces.basins(surf, scene).sinks) == 0  # every start reaches the goal


def test_after_an_edit_harmonic_flies_its_old_map_while_the_new_one_is_solved_off_the_runner(monkeypatch):
    # In the app, each obstacle moved under a harmonic vehicle made the flight (and the
    # map sent to the browser) wait for a sparse solve, 0.4 s on this machine.
    import threading

    from apf_viz.app import commands as cmd
    from apf_viz.app.runner import Runner

    solve, gate, off_thread = nav.harmonic, threading.Event(), []

    def gated(grid, goal):  # a solve in the background (the MapSolver's thread) waits for the gate
        # (a solve the runner waits for runs on a thread of its own too, "apf-viz-nav-solve",
        # so that abandoning the flight ends the wait: not gated)
        if threading.current_thread().name == "apf-viz-nav-solver":
            off_thread.append(goal)
            assert gate.wait(30), "the gate was never opened"
        return solve(grid, goal)

    monkeypatch.setattr(nav, "harmonic", gated)
    fig7 = load(Path(__file__).parent.parent / "scenes" / "paper_fig7.toml")
    runner = Runner(fig7, planner="harmonic")
    runner.advance(2.0)
    guide = runner.flight.sim.crew(0).guides[0]
    before = guide.map.field.copy()
    assert not off_thread  # the flight's first map is solved where it is needed, as headless

    oid = runner.snapshot.obstacle_ids[0]
    runner.submit(cmd.MoveObstacle(oid, 40.0, 45.0))
    runner.advance(0.5)  # returns with the solve held at the gate: the runner did not wait for it
    guide = runner.flight.sim.crew(0).guides[0]
    assert off_thread and not gate.is_set()
    np.testing.assert_array_equal(guide.map.field, before)  # meanwhile it flies the old map
    assert runner.snapshot.primary.outcome is Outcome.RUNNING and runner.snapshot.primary.guidance is not None

    gate.set()
    assert runner.flight.maps.wait(30)
    runner.advance(0.1)
    edited = runner.scene()
    params = get_planner("harmonic").defaults
    grid = nav.nav_grid(edited.bounds, edited.obstacle_array(), QuadrotorParams().body_radius + params.nav_margin,
                        params.nav_cell)  # fmt: skip
    np.testing.assert_array_equal(guide.map.field, solve(grid, edited.goal))  # then the edited world's, exactly
    assert guide.map.known_count == len(edited.obstacles)


def test_an_edit_while_escape_is_escaping_leaves_it_escaping_from_the_same_trap():
    # Each edit rebuilds the flight; escape's guide was made anew and forgot the trap it
    # was escaping (it flew back into it on the modified field).
    from apf_viz.app import commands as cmd
    from apf_viz.app.runner import Runner

    fig7 = load(Path(__file__).parent.parent / "scenes" / "paper_fig7.toml")
    runner = Runner(fig7, planner="escape")
    runner.advance(21.0)  # trapped in front of the pair at 18.7 s: escaping by its map
    before = runner.snapshot.primary.guidance
    assert before is not None and before.text.startswith("escaping by its map since t = 18.7 s")
    runner.submit(cmd.AddObstacle(90.0, 10.0, 1.0))  # far from the vehicle, its trap and its way out
    runner.advance(0.5)
    after = runner.snapshot.primary.guidance
    assert after is not None and after.trapped_at == before.trapped_at
    assert after.text.startswith("escaping by its map since t = 18.7 s"), after.text  # the flight's clock
    while runner.snapshot.primary.outcome is Outcome.RUNNING:
        runner.advance(10.0)
    assert runner.snapshot.primary.outcome is Outcome.GOAL


def test_an_edit_that_opens_a_way_to_the_goal_is_flown_not_judged_on_the_stand_in_map():
    # After an edit a guide flies its old map while the new one is solved; the check
    # for a way to the goal ran on that stand-in, and a ring opened by the edit ended
    # no_path again.
    from apf_viz.app import commands as cmd
    from apf_viz.app.runner import Runner

    ring = tuple(Obstacle(15.0 + 4.0 * math.cos(a), 15.0 + 4.0 * math.sin(a), 1.0)
                 for a in np.linspace(0.0, 2 * math.pi, 22, endpoint=False))  # fmt: skip
    walled = Scene(name="walled", bounds=(0.0, 30.0, 0.0, 30.0), start=(3.0, 3.0), goal=(15.0, 15.0), obstacles=ring)
    runner = Runner(walled, planner="harmonic")
    runner.advance(0.5)
    assert runner.snapshot.primary.outcome is Outcome.NO_PATH
    ids = runner.snapshot.obstacle_ids
    for oid in ids[13:18]:  # five discs of the ring, on the start's side
        runner.submit(cmd.DeleteObstacle(oid))
    runner.advance(0.5)
    assert runner.flight.maps.wait(30)
    runner.advance(2.0)
    assert runner.snapshot.primary.outcome is Outcome.RUNNING
    headless = Simulation([make_vehicle(runner.scene(), "harmonic")], sim_params(runner.scene())).run()[0]
    assert headless.outcome is Outcome.GOAL  # the edited world can be flown
