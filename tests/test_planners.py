"""The planners' virtual obstacles, their fields' shape, and sensing."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from apf_viz.flight.simulation import Outcome, make_vehicle, simulate
from apf_viz.planning import (
    PLANNERS,
    build_model,
    close_pairs,
    evaluate,
    get_planner,
    virtual_discs,
    zhu_agents,
)
from apf_viz.worlds import scene as sc

ROOT = Path(__file__).resolve().parent.parent


def test_virtual_obstacles_close_every_narrow_pair_of_any_scene():
    # Four in a row 14 m apart, and one far away: three adjacent pairs are narrow.
    obstacles = np.array([[29, 50, 0.5], [43, 50, 0.5], [57, 50, 0.5], [71, 50, 0.5], [10, 90, 1.0]], dtype=float)
    discs = virtual_discs(obstacles, get_planner("virtual").defaults)
    assert sorted(map(tuple, discs.parents.tolist())) == [(0, 1), (1, 2), (2, 3)]
    for (i, j), c, r in zip(discs.parents, discs.centres, discs.radii, strict=True):
        np.testing.assert_allclose(c, (obstacles[i, :2] + obstacles[j, :2]) / 2)  # on the midpoint
        assert 2 * r == pytest.approx(math.dist(obstacles[i, :2], obstacles[j, :2]))  # diameter = their distance


def test_the_gap_is_measured_between_surfaces():
    pair = np.array([[0, 0, 0.5], [16.9, 0, 0.5]])  # 15.9 m between surfaces
    assert len(close_pairs(pair, 16.0)) == 1
    pair[1, 2] = 0.3  # 16.1 m
    assert len(close_pairs(pair, 16.0)) == 0


def test_zhus_chain_spans_narrow_gaps_only_and_tiles_them():
    params = get_planner("zhu").defaults  # 2 agents of up to 3.4 m: a 13.6 m chain
    fig7 = np.array([[43, 50, 0.5], [57, 50, 0.5]], dtype=float)
    agents = zhu_agents(fig7, params)
    assert len(agents.radii) == 2
    np.testing.assert_allclose(agents.radii, 13.0 / 4)
    np.testing.assert_allclose(agents.centres, [[43.5 + 3.25, 50], [43.5 + 9.75, 50]])
    fig8 = np.array([[42, 50, 0.5], [58, 50, 0.5]], dtype=float)
    assert len(zhu_agents(fig8, params).radii) == 0  # 15 m: the chain cannot span it
    wider = dataclasses.replace(params, zhu_agent_radius=4.0)
    assert len(zhu_agents(fig8, wider).radii) == 2


def _stationary_points(name: str, half_gap: float) -> list[tuple[float, str]]:
    """Equilibria on the axis x = 50 in front of the paper's pair, each a 'minimum' or a
    'saddle' by the sign of the sideways curvature of the potential."""
    planner = get_planner(name)
    obstacles = np.array([[50 - half_gap, 50, 0.5], [50 + half_gap, 50, 0.5]])
    model = build_model(planner, planner.defaults, obstacles, (50, 95))
    ys = np.linspace(10, 49.9, 20000)
    fy = evaluate(model, np.stack([np.full_like(ys, 50.0), ys], -1)).field[:, 1]
    out = []
    for i in np.flatnonzero((fy[:-1] > 0) & (fy[1:] <= 0)):
        y = ys[i]
        if get_planner(name).virtual and y > 50 - half_gap:  # inside a disc: never reached
            continue
        u = evaluate(model, np.array([[50 - 0.5, y], [50.0, y], [50 + 0.5, y]])).potential
        out.append((float(y), "minimum" if u[0] + u[2] - 2 * u[1] > 0 else "saddle"))
    return out


@pytest.mark.parametrize("name", ["khatib", "modified"])
def test_two_close_obstacles_make_a_minimum_and_wider_ones_do_not(name):
    assert [kind for _, kind in _stationary_points(name, 7.0)] == ["minimum"]
    assert [kind for _, kind in _stationary_points(name, 8.0)] == ["minimum"]
    assert _stationary_points(name, 9.0) == []


def test_the_virtual_disc_turns_the_minimum_into_a_saddle():
    for half_gap in (7.0, 8.0):
        points = _stationary_points("virtual", half_gap)
        assert [kind for _, kind in points] == ["saddle"]
        assert points[0][0] < 50 - half_gap - 5  # in front of the disc


def test_obstacles_count_only_once_sensed():
    fig7 = sc.load(ROOT / "scenes" / "paper_fig7.toml")
    # The axis passes 6.5 m from both surfaces: a 5 m sensor never sees the pair and
    # the modified field flies straight through the gap; with the default 25 m it stops.
    blind = make_vehicle(fig7, "modified", {"planner": {"sensing_range": 5.0}})
    seeing = make_vehicle(fig7, "modified")
    r_blind, r_seeing = simulate([blind, seeing])
    assert r_blind.outcome is Outcome.GOAL and r_seeing.outcome is Outcome.LOCAL_MINIMUM
    assert np.all(r_blind["F_rep"] == 0) and np.all(r_blind["F_virtual"] == 0)  # no repulsion, real or virtual, ever
    # With the default range the repulsion starts only once the pair is within 25 m.
    rep = np.hypot(r_seeing["F_rep_x"], r_seeing["F_rep_y"])
    first = r_seeing["xy"][np.flatnonzero(rep > 0)[0]]
    assert math.dist(first, (43.0, 50.0)) - 0.5 <= 25.0 + 0.1
    assert math.dist(first, (43.0, 50.0)) - 0.5 > 15.0 - 0.1  # and within d_o of it: active at once


GUIDE_FIELDS = ("nav_cell", "nav_margin", "nav_keep_off", "leave_margin", "brake", "edge_guard", "patience",
                "stop_margin")


def test_planners_read_only_the_parameters_they_list():
    rng = np.random.default_rng(5)
    obstacles = np.array([[43, 50, 0.5], [57, 50, 0.5], [30, 60, 1.0]])
    points = rng.uniform(20, 80, size=(500, 2))
    for p in PLANNERS.values():
        assert len({q.color for q in PLANNERS.values()}) == len(PLANNERS)  # told apart in figures
        base = evaluate(build_model(p, p.defaults, obstacles, (50, 95)), points)
        for f in dataclasses.fields(p.defaults):
            value = getattr(p.defaults, f.name)
            changed = dataclasses.replace(p.defaults, **{f.name: value + 1 if f.type == "int" else value * 0.5 + 0.7})
            ev = evaluate(build_model(p, changed, obstacles, (50, 95)), points)
            differs = not np.array_equal(ev.potential, base.potential) or not np.array_equal(ev.field, base.field)
            # damping, sensing, the navigation fields' and the governor's parameters act
            # in the simulation (apf_viz.planning.guides, apf_viz.planning.governor), not on the field's map
            if f.name not in ("damping", "sensing_range", *GUIDE_FIELDS):
                assert differs == (f.name in p.uses), (p.name, f.name)


def test_the_compiled_gap_test_gives_the_trees_answers():
    """:func:`_crossed` tries every obstacle against every pair while they are few, and
    only those a k-d tree finds near the gap past that: the same answers on crowded
    random worlds (touching, overlapping and far-apart discs alike)."""
    from scipy.spatial import Delaunay

    from apf_viz.planning.paper import _crossed_all, _crossed_near

    rng = np.random.default_rng(7)
    crossed = 0
    for m in (3, 5, 12, 40, 120):
        for _ in range(20):
            obstacles = np.column_stack([rng.uniform(0, 100, (m, 2)), rng.uniform(0.2, 8.0, m)])
            s = Delaunay(obstacles[:, :2]).simplices
            edges = np.unique(np.sort(np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]]), axis=1), axis=0)
            edges = edges.astype(np.intp)
            near = _crossed_near(obstacles, edges)
            assert np.array_equal(_crossed_all(obstacles, edges), near), m
            crossed += int(near.sum())
    assert crossed > 100  # the worlds cross many gaps: the test compares answers of both kinds
