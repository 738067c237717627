"""A navigation map is solved once per world: the flight and the app's map of a planner
that shows its own share one solve, and a gain that does not change the map does not
solve it again; a change that does (an obstacle moved, another cell) solves anew."""

from __future__ import annotations

import dataclasses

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
