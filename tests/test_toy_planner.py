"""A planner defined here, in the test file alone, registered, and flown in the
simulation, in a sweep and in the app's view: the planner interface is all a new
planner needs (no other module is touched)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from helpers import wait_for

from apf_viz.flight.simulation import Outcome, Simulation, make_vehicle, sim_params
from apf_viz.planning import PLANNERS, Crew, Member, Planner, PlannerParams, Reaction, Steered, register
from apf_viz.planning.model import field_model
from apf_viz.studies import sweep as sw
from apf_viz.worlds import scene as sc


class Beelines(Crew):
    """Each vehicle flies straight at its goal at the saturated attraction's speed, through
    anything; it counts the control periods it steered, by vehicle."""

    def __init__(self, members: Sequence[Member]):
        self.goals = {m.vid: np.asarray(m.goal, dtype=float) for m in members}
        self.params = {m.vid: m.params for m in members}
        self.periods = dict.fromkeys(self.goals, 0)

    def steer(self, vids, xy, velocity, known, t):
        force = np.zeros((len(vids), 2))
        for k, vid in enumerate(vids):
            p, to_goal = self.params[vid], self.goals[vid] - xy[k]
            d = float(np.hypot(*to_goal))
            speed = p.k_a * min(d, p.d_l) / p.damping  # the pull's terminal speed against the damping
            force[k] = 2 * p.damping * (to_goal / max(d, 1e-9) * speed - velocity[k]) + p.damping * velocity[k]
            self.periods[vid] += 1
        distance = np.hypot(*(xy - np.stack([self.goals[v] for v in vids])).T)  # its potential: the distance, J/N
        return Steered(np.ones(len(vids), dtype=bool), force, distance)

    def trapped(self, vid, where, known, t, why):
        return Reaction.ENDS


@dataclass(frozen=True)
class Beeline(Planner):
    """A toy: the attraction's field alone for the map, a crew that steers straight at the goal."""

    def model(self, params, obstacles, goal, *, discs=True):
        return field_model(goal, params.k_a, params.d_l, 0.0, 0.0, params.d_o, params.damping, params.sensing_range,
                           obstacles)  # fmt: skip

    def crew(self, members, solver):
        return Beelines(members), {}

    @property
    def steers(self) -> bool:
        return True


BEELINE = Beeline("beeline", "Straight at the goal (a toy)", (0, 0, 0), ("k_a", "d_l", "damping", "sensing_range"),
                  PlannerParams())  # fmt: skip


@pytest.fixture
def beeline():
    """:data:`BEELINE` registered for one test (and taken out of the table after it)."""
    register(BEELINE)
    try:
        yield BEELINE
    finally:
        PLANNERS.pop(BEELINE.name, None)


def test_a_toy_planner_flies_in_the_simulation_beside_the_papers(beeline):
    fig9 = sc.load("paper_fig9")  # its gap is wide open on the line from the start to the goal
    vehicles = [make_vehicle(fig9, "beeline"), make_vehicle(fig9, "modified")]
    sim = Simulation(vehicles, sim_params(fig9))
    toy, paper = sim.run()
    assert toy.outcome is Outcome.GOAL and paper.outcome is Outcome.GOAL
    crew = sim.crew(0)
    assert isinstance(crew, Beelines) and crew.periods[0] == round(toy.time_s / sim.params.control_dt) + 1
    assert sim.crew(1) is None  # the paper's planner keeps no state
    x = toy["x"]
    assert np.abs(x - 50.0).max() < 1e-6  # straight up the line x = 50, as steered
    assert toy.time_s < paper.time_s  # no repulsion to slow it through the gap


def test_a_toy_planner_flies_in_a_sweep(beeline):
    result = sw.sweep(["paper_fig9"], planners=["beeline", "virtual"], workers=1)
    runs = {r["planner"]: r for r in result.runs}
    assert runs["beeline"]["outcome"] == "goal" and runs["virtual"]["outcome"] == "goal"
    assert {s["planner"] for s in result.summary} == {"beeline", "virtual"}


@pytest.mark.slow
def test_a_toy_planner_flies_in_the_apps_view(beeline, tmp_path):
    from apf_viz.app import commands as cmd
    from apf_viz.app.server import App

    app = App(sc.load("paper_fig9"), port=0, exports=tmp_path, planner="beeline").start()
    try:
        app.runner.submit(cmd.Play())
        wait_for(lambda: app.runner.snapshot.primary.outcome is Outcome.GOAL, timeout=120.0, what="the goal")
        snap = app.runner.snapshot
        assert snap.primary.planner == "beeline" and snap.primary.message.startswith("Goal reached")
        # The map is drawn for it in the app's worker process, where only this process had
        # registered it: the planner travels with the request.
        wait_for(lambda: app.view.surface is not None, timeout=60.0, what="the map")
        assert app.view.surfaces.in_worker
        assert "route of harmonic, escape, beeline" in app.panels.key.content  # the key names what it draws
        assert "beeline" in app.panels.planner.options
    finally:
        app.stop()
