"""Planner -> controller -> dynamics: outcomes, invariance, determinism, batching."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest

from apf_viz.flight.simulation import Outcome, Simulation, make_vehicle, simulate
from apf_viz.flight.trajectory import COLUMNS
from apf_viz.planning import PAPER_PLANNERS, PLANNERS
from apf_viz.vehicle.quadrotor import QuadrotorParams, S
from apf_viz.worlds import scene as sc
from apf_viz.worlds.params import SimParams

ROOT = Path(__file__).resolve().parent.parent
SCENES = sorted((ROOT / "scenes").glob("*.toml"))
PAPER = {
    "paper_fig7": {"khatib": "local_minimum", "modified": "local_minimum", "zhu": "goal", "virtual": "goal"},
    "paper_fig8": {"khatib": "local_minimum", "modified": "local_minimum", "zhu": "local_minimum", "virtual": "goal"},
    "paper_fig9": {"khatib": "goal", "modified": "goal", "zhu": "goal", "virtual": "goal"},
}


def expected_outcomes(scene: sc.Scene) -> dict[str, str]:
    """The outcomes a scene's description states: 'Expected outcomes: khatib=goal, ...'."""
    match = re.search(r"Expected outcomes:(.*)", scene.description)
    assert match, f"{scene.name}: the description states no outcomes"
    return dict(pair.strip().split("=") for pair in match.group(1).strip().rstrip(".").split(","))


def fly_all(scenes_: list[sc.Scene], planners=tuple(PLANNERS), **sim) -> list[dict[str, object]]:
    """Every planner (or ``planners``) on every scene, in one batch; results by scene."""
    vehicles = [make_vehicle(s, p) for s in scenes_ for p in planners]
    results = simulate(vehicles, SimParams(**sim))
    n = len(planners)
    return [{r.vehicle.planner: r for r in results[i * n : (i + 1) * n]} for i in range(len(scenes_))]


@pytest.fixture(scope="module")
def shipped():
    scenes_ = [sc.load(p) for p in SCENES]
    return dict(zip([p.stem for p in SCENES], zip(scenes_, fly_all(scenes_), strict=True), strict=True))


def test_each_scene_ends_as_its_description_states(shipped):
    for name, (scene, results) in shipped.items():
        got = {p: r.outcome.value for p, r in results.items()}
        assert got == expected_outcomes(scene), name


def test_the_paper_experiments_come_out_as_published(shipped):
    for name, table in PAPER.items():
        scene, results = shipped[name]
        assert {p: r.outcome.value for p, r in results.items() if p in PAPER_PLANNERS} == table, name
        for r in results.values():
            assert r.outcome not in (Outcome.COLLISION, Outcome.DIVERGED)
            assert r.min_clearance_m > 0 and r.max_tilt_deg < 45
            assert r.trajectory.shape[1] == len(COLUMNS)


def test_a_true_minimum_ends_the_run_and_a_saddle_does_not(shipped):
    _, fig7 = shipped["paper_fig7"]
    modified, virtual = fig7["modified"], fig7["virtual"]
    assert [e.kind for e in modified.events] == ["local_minimum"]
    # The symmetric start puts the virtual planner on the saddle: one push, then the goal.
    assert [e.kind for e in virtual.events] == ["saddle_escape"]
    escape = virtual.events[0]
    assert escape.position[0] == pytest.approx(50.0, abs=1e-6) and 30 < escape.position[1] < 40
    # The push turns left of the goal direction (+y): towards -x.
    assert escape.direction[0] < -0.9
    assert min(virtual["x"]) < 43.0 - 3.0  # went round the left obstacle


def test_every_symmetric_saddle_is_left_to_the_left(shipped):
    for name, planner in [("paper_fig7", "zhu"), ("paper_fig7", "virtual"), ("paper_fig8", "virtual")]:
        r = shipped[name][1][planner]
        first = next(e for e in r.events if e.kind == "saddle_escape")
        assert first.position[0] == pytest.approx(50.0, abs=1e-6), (name, planner)
        assert first.direction[0] < -0.9, (name, planner)  # left of +y is -x
        assert r.outcome is Outcome.GOAL


def test_a_minimum_is_reported_where_it_is_without_a_spurious_push(shipped):
    for name in ("paper_fig7", "paper_fig8"):
        for planner in ("khatib", "modified"):
            r = shipped[name][1][planner]
            assert [e.kind for e in r.events] == ["local_minimum"], (name, planner)
            x, y = r.events[0].position
            assert x == pytest.approx(50.0, abs=0.3) and 35 < y < 47  # in front of the gap
            assert r.summary()["escapes"] == 0


def test_a_minimum_next_to_the_goal_is_a_local_minimum_not_a_timeout():
    # An obstacle 14.5 m behind the goal: its repulsion reaches past the goal and holds
    # a vehicle that starts near it 0.8-1 m short, outside the 0.3 m tolerance (the
    # modified field at y = 94 m, where the repulsion's range begins).
    scene = sc.Scene(
        name="shadowed goal", bounds=(0, 100, 0, 120), start=(50, 92.5), goal=(50, 95), goal_tolerance=0.3,
        obstacles=(sc.Obstacle(50, 109.5, 0.5),),
    )  # fmt: skip
    for planner in ("khatib", "modified"):
        (r,) = simulate([make_vehicle(scene, planner)])
        assert r.outcome is Outcome.LOCAL_MINIMUM and r.time_s < 30, planner
        (event,) = r.events
        assert 0.3 < 95.0 - event.position[1] < 1.5, planner


def test_outcomes_hold_when_the_scene_is_moved_or_the_start_is_off_axis():
    variants, names = [], []
    for name in PAPER:
        base = sc.load(ROOT / "scenes" / f"{name}.toml")
        for label, s in {
            "rotated 30": sc.transformed(base, 30.0),
            "rotated 137": sc.transformed(base, 137.0),
            "translated": sc.transformed(base, 0.0, (13.7, -4.2)),
            "rotated and translated": sc.transformed(base, 250.0, (-7.3, 11.1)),
            "start 0.3 m off axis": dataclasses.replace(base, start=(50.3, 10.0)),
            "start 2 m off axis": dataclasses.replace(base, start=(48.0, 10.0)),
        }.items():
            variants.append(s)
            names.append((name, label))
    for (name, label), results in zip(names, fly_all(variants, PAPER_PLANNERS), strict=True):
        assert {p: r.outcome.value for p, r in results.items()} == PAPER[name], f"{name}, {label}"


def test_rotating_the_scene_rotates_the_escape():
    base = sc.load(ROOT / "scenes" / "paper_fig7.toml")
    turned = sc.transformed(base, 90.0)  # the goal direction becomes -x; left of it is -y
    (r,) = simulate([make_vehicle(turned, "virtual")])
    escape = next(e for e in r.events if e.kind == "saddle_escape")
    assert escape.direction[1] < -0.9


def test_runs_are_deterministic():
    scene = sc.load(ROOT / "scenes" / "paper_fig7.toml")
    sim = SimParams(t_max=30.0)  # past the stall on the saddle and its push
    a = simulate([make_vehicle(scene, "virtual")], sim)[0]
    b = simulate([make_vehicle(scene, "virtual")], sim)[0]
    assert [e.kind for e in a.events] == ["saddle_escape"]
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert a.summary() == b.summary()


def _straight_at(obstacle_radius=1.0, **planner):
    scene = sc.Scene(
        name="wall",
        bounds=(0, 100, 0, 100),
        start=(50, 10),
        goal=(50, 90),
        obstacles=(sc.Obstacle(50, 40, obstacle_radius),),
    )
    return make_vehicle(scene, "modified", {"planner": planner})


def test_collision_is_detected():
    (r,) = simulate([_straight_at(k_r=0.0)])
    assert r.outcome is Outcome.COLLISION
    assert r.min_clearance_m < 0
    assert r.final_position[1] == pytest.approx(40 - 1.0 - 0.48, abs=0.2)


def test_divergence_is_detected():
    (r,) = simulate([_straight_at()], SimParams(flip_tilt_deg=5.0))  # a tilt of 5 deg counts as a flip
    assert r.outcome is Outcome.DIVERGED and r.max_tilt_deg > 5.0
    # Rotors capped just above hover speed (861 rad/s): the mixer meets roll and pitch
    # first, then thrust, so the vehicle holds the band and flies on (it diverged before
    # issue 12's mixer): only what truly diverges is `diverged`.
    weak = dataclasses.replace(_straight_at(), quadrotor=QuadrotorParams(rotor_speed_max=870.0))
    (r,) = simulate([weak])
    assert r.outcome is Outcome.GOAL and r.max_tilt_deg < 60.0
    sim = Simulation([_straight_at(), _straight_at()])
    sim.step()
    sim._w.state[1, S.VY] = np.nan  # a state gone non-finite (white box: nothing in the model does this)
    sim.step()
    assert sim.outcomes() == [Outcome.RUNNING, Outcome.DIVERGED]


def test_timeout():
    (r,) = simulate([_straight_at()], SimParams(t_max=2.0))
    assert r.outcome is Outcome.TIMEOUT and r.time_s == pytest.approx(2.0)


def test_a_single_obstacle_is_passed_round():
    (r,) = simulate([_straight_at()])  # straight at it: a saddle, pushed off, then round
    assert r.outcome is Outcome.GOAL
    assert any(e.kind == "saddle_escape" for e in r.events)


def test_scene_overrides_reach_the_vehicle():
    scene = dataclasses.replace(
        sc.load(ROOT / "scenes" / "paper_fig9.toml"),
        overrides={"planner": {"k_r": 1400.0}, "controller": {"max_tilt_deg": 20.0}, "sim": {"t_max": 100.0}},
    )
    v = make_vehicle(scene, "modified")
    assert v.params.k_r == 1400.0 and v.controller.max_tilt_deg == 20.0
    (r,) = simulate([v], SimParams(t_max=100.0))
    assert r.outcome is Outcome.LOCAL_MINIMUM  # a repulsion this strong closes the 18 m gap
    # Overrides apply where a planner uses them: Khatib's gain is eta, not k_r, and its
    # attraction never saturates, whatever the scene says of d_l.
    scene = dataclasses.replace(scene, overrides={"planner": {"k_r": 1400.0, "d_l": 3.0, "eta": 9000.0}})
    khatib, virtual = make_vehicle(scene, "khatib"), make_vehicle(scene, "virtual")
    assert (khatib.params.eta, khatib.params.d_l) == (9000.0, math.inf)
    assert khatib.params.k_r == PLANNERS["khatib"].defaults.k_r  # unused, untouched
    assert (virtual.params.k_r, virtual.params.d_l, virtual.params.eta) == (
        1400.0,
        3.0,
        PLANNERS["virtual"].defaults.eta,
    )


def test_simulation_steps_and_snapshots():
    scene = sc.load(ROOT / "scenes" / "paper_fig9.toml")
    sim = Simulation([make_vehicle(scene, p) for p in PLANNERS])
    for _ in range(200):
        sim.step()
    assert sim.t == pytest.approx(1.0)
    state = sim.snapshot_state()
    assert state.shape == (len(PLANNERS), S.SIZE) and np.all(state[:, S.Y] > 10.0)
    results = sim.run()
    assert all(r.outcome is Outcome.GOAL for r in results)


def test_a_flight_resumed_from_its_state_and_what_it_knew_flies_on_unchanged():
    scene = sc.load(ROOT / "scenes" / "paper_fig9.toml")
    vehicles = [make_vehicle(scene, p) for p in PLANNERS]
    whole = Simulation(vehicles)
    while not whole.known().any():
        whole.step()
    t0 = whole.t
    resumed = Simulation(vehicles, state=whole.snapshot_state(), known=whole.known())
    np.testing.assert_array_equal(resumed.known(), whole.known())
    for _ in range(1000):
        whole.step()
        resumed.step()
    np.testing.assert_allclose(resumed.snapshot_state(), whole.snapshot_state(), rtol=0, atol=1e-12)
    assert resumed.t == pytest.approx(5.0) and whole.t == pytest.approx(t0 + 5.0)


def test_resuming_rejects_states_of_the_wrong_shape():
    scene = sc.load(ROOT / "scenes" / "paper_fig9.toml")
    with pytest.raises(ValueError, match="state must have shape"):
        Simulation([make_vehicle(scene, "virtual")], state=np.zeros((2, 12)))
    with pytest.raises(ValueError, match="known must have shape"):
        Simulation([make_vehicle(scene, "virtual")], known=np.zeros((1, 5), dtype=bool))


def test_vehicles_flown_together_fly_as_if_alone():
    # One batch as compare and a sweep fly it: every planner, scenes of 0 to 15 obstacles
    # (lists padded), starts off the scenes' own, goals near enough that vehicles end at
    # many different times, so the batch drops them one by one; each flies as alone.
    names = ("paper_fig7.toml", "random_clutter.toml", "open_field.toml")
    base = [sc.load(ROOT / "scenes" / f) for f in names]
    scenes_ = [
        dataclasses.replace(s, start=(s.start[0] + dx, s.start[1])) for s, dx in zip(base[:2], (-3.0, 1.5), strict=True)
    ]
    field = base[2]
    scenes_ += [dataclasses.replace(field, goal=(field.start[0], field.start[1] + d)) for d in (2.0, 3.5, 9.0)]
    vehicles = [make_vehicle(s, p) for s in scenes_ for p in PLANNERS]
    wall = dataclasses.replace(field, obstacles=(sc.Obstacle(field.start[0] + 5.0, field.start[1] + 5.0, 1.0),))
    vehicles.append(make_vehicle(wall, "modified", {"planner": {"k_r": 0.0}}))  # no repulsion: it collides
    sim = SimParams(t_max=5.0)
    together = Simulation(vehicles, sim)
    assert together.model.disc_radii.shape[0] == len(vehicles)
    results = together.run()
    assert len({r.steps for r in results}) >= 5 and results[-1].outcome is Outcome.COLLISION
    for v, r in zip(vehicles, results, strict=True):
        (alone,) = simulate([v], sim)
        assert alone.outcome == r.outcome and alone.steps == r.steps and alone.events == r.events
        assert alone.path_length_m == r.path_length_m and alone.min_clearance_m == r.min_clearance_m
        np.testing.assert_allclose(alone.trajectory, r.trajectory, rtol=1e-9, atol=1e-9)
