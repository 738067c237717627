"""A navigation map is solved once per world: the flight and the app's map of a planner
that shows its own share one solve, and a gain that does not change the map does not
solve it again; a change that does (an obstacle moved, another cell) solves anew."""

from __future__ import annotations

import dataclasses
import pickle
import threading
import time

import numpy as np
import pytest

from apf_viz.flight.simulation import Simulation, make_vehicle
from apf_viz.output import maps
from apf_viz.planning import guides
from apf_viz.planning import navigation as nav
from apf_viz.worlds import scene as sc
from apf_viz.worlds.params import SimParams


@pytest.fixture
def solves(monkeypatch):
    """The grids each harmonic solve was asked for, the process's kept maps emptied first."""
    guides.SOLVES.clear()
    asked: list[tuple[int, int]] = []
    real = nav.harmonic

    def counted(grid, goal):
        asked.append(grid.shape)
        return real(grid, goal)

    monkeypatch.setattr(nav, "harmonic", counted)
    yield asked
    guides.SOLVES.clear()


def test_the_harmonic_map_reuses_the_flights_solve_and_a_gains_change(solves):
    scene = sc.load("paper_fig7")
    sim = Simulation([make_vehicle(scene, "harmonic")], SimParams(t_max=0.5))  # it senses every obstacle at once
    sim.run()
    assert len(solves) == 1
    options = maps.MapOptions(glb=False)
    first = maps.draw(scene, "harmonic", None, options)
    for k_a in (0.6, 0.9, 1.2):  # a slider's run of a gain that scales the potential, not the field
        maps.draw(scene, "harmonic", {"planner": {"k_a": k_a}}, options)
    again = maps.draw(scene, "harmonic", None, options)
    assert len(solves) == 1, "solved again for the same world"
    assert np.array_equal(first.surface.potential, again.surface.potential)
    # Exact: what the map is solved from changed, so it is solved again.
    moved = dataclasses.replace(scene, obstacles=(sc.Obstacle(40.0, 50.0, 0.5), *scene.obstacles[1:]))
    maps.draw(moved, "harmonic", None, options)
    assert len(solves) == 2
    maps.draw(scene, "harmonic", {"planner": {"nav_cell": 1.0}}, options)
    assert len(solves) == 3 and solves[-1] != solves[0]


def test_a_kept_map_is_the_map_solved_afresh(solves):
    scene = sc.load("paper_fig8")
    kept = maps.draw(scene, "harmonic", None, maps.MapOptions(glb=False)).surface.potential
    guides.SOLVES.clear()
    afresh = maps.draw(scene, "harmonic", None, maps.MapOptions(glb=False)).surface.potential
    assert len(solves) == 2 and np.array_equal(kept, afresh)


def test_the_map_worker_is_handed_the_flights_solve_and_solves_nothing(solves):
    scene = sc.load("paper_fig7")
    Simulation([make_vehicle(scene, "harmonic")], SimParams(t_max=0.2)).run()
    entries = maps.solves_for(scene, "harmonic", None)  # in the server, as the surface service asks
    assert len(solves) == 1 and len(entries) == 1
    handed = pickle.loads(pickle.dumps(entries))  # to the worker
    guides.SOLVES.clear()  # the worker's own: empty
    drawn = maps.draw(scene, "harmonic", None, maps.MapOptions(glb=False), solves=handed)
    assert len(solves) == 1, "the worker solved the map again"
    guides.SOLVES.clear()
    afresh = maps.draw(scene, "harmonic", None, maps.MapOptions(glb=False))
    assert np.array_equal(drawn.surface.potential, afresh.surface.potential)
    assert len(solves) == 2
    assert maps.solves_for(scene, "virtual", None) == []  # a planner whose map is its field's: nothing to hand


def test_a_map_asked_for_while_a_flight_solves_it_waits_for_that_solve(solves, monkeypatch):
    scene = sc.load("paper_fig7")
    started = threading.Event()
    counted = nav.harmonic  # the fixture's: it counts

    def slow(grid, goal):
        started.set()
        time.sleep(0.5)
        return counted(grid, goal)

    monkeypatch.setattr(nav, "harmonic", slow)
    flight = threading.Thread(target=lambda: Simulation([make_vehicle(scene, "harmonic")], SimParams(t_max=0.1)).run())
    flight.start()
    assert started.wait(10.0)
    entries = maps.solves_for(scene, "harmonic", None)  # while the flight's solve is under way
    flight.join()
    assert len(solves) == 1 and len(entries) == 1
