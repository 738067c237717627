"""The planners that fly by their maps (``harmonic``, ``escape``) in the compiled loop:
their crews hand it arrays (:class:`apf_viz.planning.planner.Compiled`), and it flies
what the same flight flies period by period through the crews' Python, with Python
called only for the periods in which a mode changes."""

from __future__ import annotations

import numpy as np
import pytest

from apf_viz.flight import simulation as simmod
from apf_viz.flight.simulation import Simulation, make_vehicle, sim_params
from apf_viz.planning import PLANNERS, guides
from apf_viz.studies import families


def _fly(vehicles, params, monkeypatch, compiled: bool):
    """The flight's results, and the periods the compiled loop flew and Python flew."""
    counts = {"kernel": 0, "python": 0}
    kernel, python = simmod._periods, simmod.Simulation._step_python

    def counted_kernel(*args):
        out = kernel(*args)
        counts["kernel"] += out[0]
        return out

    def counted_python(self):
        counts["python"] += 1
        python(self)

    with monkeypatch.context() as m:
        m.setattr(simmod, "_periods", counted_kernel)
        m.setattr(simmod.Simulation, "_step_python", counted_python)
        if not compiled:
            m.setattr(guides.GuidedCrew, "compiled", lambda self, vids: None)
        results = Simulation(vehicles, params).run()
    return results, counts


def _same(a, b):
    assert a.outcome is b.outcome, (a.vehicle.scene.name, a.vehicle.planner, a.outcome, b.outcome)
    assert [(e.t, e.kind) for e in a.events] == [(e.t, e.kind) for e in b.events]
    assert a.trajectory.shape == b.trajectory.shape
    np.testing.assert_allclose(a.trajectory, b.trajectory, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(
    "scene", ["paper_fig7", "u_trap", "random_clutter", "cup-s0001", "zigzag-s0002", "wall-s0003", "pair-s0003"]
)
@pytest.mark.parametrize("planner", ["harmonic", "escape"])
def test_a_guided_flight_flies_compiled_what_its_crew_flies_in_python(scene, planner, monkeypatch):
    s = families.load_scene(scene)
    vehicles = [make_vehicle(s, planner)]
    compiled, counts = _fly(vehicles, sim_params(s), monkeypatch, compiled=True)
    stepped, python_only = _fly(vehicles, sim_params(s), monkeypatch, compiled=False)
    assert python_only["kernel"] == 0
    for a, b in zip(compiled, stepped, strict=True):
        _same(a, b)
    periods = compiled[0].steps // sim_params(s).substeps
    # Python only for the periods that change a mode (a map solved, an escape begun or left).
    assert counts["python"] <= max(5, 0.02 * periods), (counts, periods)


def test_a_guided_vehicle_that_senses_as_it_flies_solves_its_map_in_python_and_flies_it_compiled(monkeypatch):
    """``harmonic`` with a 12 m sensing range in clutter: its map is solved again at each
    new obstacle (a Python period each), flown compiled in between."""
    s = families.load_scene("clutter-s0004")
    vehicles = [make_vehicle(s, "harmonic", {"planner": {"sensing_range": 12.0}})]
    compiled, counts = _fly(vehicles, sim_params(s), monkeypatch, compiled=True)
    stepped, _ = _fly(vehicles, sim_params(s), monkeypatch, compiled=False)
    _same(compiled[0], stepped[0])
    assert counts["python"] >= 3  # several solves, each in a Python period
    assert counts["kernel"] > 10 * counts["python"]


def test_every_planner_in_one_batch_flies_compiled(monkeypatch):
    """Compare mode (every registered planner in one batch, as the app flies it) on two
    scenes: the same flights as period by period, nearly every period compiled."""
    for name in ("paper_fig7", "u_trap"):
        s = families.load_scene(name)
        vehicles = [make_vehicle(s, p) for p in PLANNERS]
        compiled, counts = _fly(vehicles, sim_params(s), monkeypatch, compiled=True)
        stepped, _ = _fly(vehicles, sim_params(s), monkeypatch, compiled=False)
        for a, b in zip(compiled, stepped, strict=True):
            _same(a, b)
        assert counts["kernel"] > 20 * counts["python"], counts


def test_a_guided_period_calls_no_crew_in_python(monkeypatch):
    """The profile of one vehicle's flight by its map: the crew's per-period Python
    (``check``, ``steer``) runs only in the few periods Python flies."""
    s = families.load_scene("paper_fig7")
    calls = {"steer": 0, "check": 0}
    steer, check = guides.GuidedCrew.steer, guides.GuidedCrew.check

    def counted_steer(self, *args):
        calls["steer"] += 1
        return steer(self, *args)

    def counted_check(self, *args):
        calls["check"] += 1
        return check(self, *args)

    monkeypatch.setattr(guides.GuidedCrew, "steer", counted_steer)
    monkeypatch.setattr(guides.GuidedCrew, "check", counted_check)
    for planner in ("harmonic", "escape"):
        calls.update(steer=0, check=0)
        (result,) = Simulation([make_vehicle(s, planner)], sim_params(s)).run()
        periods = result.steps // sim_params(s).substeps
        assert result.outcome is simmod.Outcome.GOAL
        assert calls["steer"] <= 5 and calls["check"] <= 5, (planner, calls, periods)
