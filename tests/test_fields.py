"""The fields: force is minus the gradient of the potential, ranges, saturation, sensing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from apf_viz.planning import PLANNERS, build_model, evaluate, fields, get_planner, potential_grid, stack_models

OBSTACLES = np.array([[43.0, 50.0, 0.5], [57.0, 50.0, 0.5], [30.0, 70.0, 2.0]])
GOAL = (50.0, 95.0)


def _away_from_kinks(model, points, margin=1e-3):
    """Points not within ``margin`` of a place where the force jumps (the repulsion's
    range ``d_o`` and its flat core ``RHO_MIN``)."""
    keep = np.ones(len(points), dtype=bool)
    for centres, radii in (
        (model.obstacle_centres[0], model.obstacle_radii[0]),
        (model.virtual_centres[0], model.virtual_radii[0]),
    ):
        if len(radii) == 0:
            continue
        rho = np.hypot(*(points[:, None, :] - centres).transpose(2, 0, 1)) - radii
        for edge in (model.d_o[0], fields.RHO_MIN):
            keep &= (np.abs(rho - edge) > margin).all(axis=1)
    return keep


@pytest.mark.parametrize("name", [n for n, p in PLANNERS.items() if p.repels])  # harmonic's field: test_escape
def test_force_is_minus_gradient_of_potential(name):
    planner = get_planner(name)
    model = build_model(planner, planner.defaults, OBSTACLES, GOAL)
    rng = np.random.default_rng(1)
    points = rng.uniform([20, 20], [80, 90], size=(4000, 2))
    points = points[_away_from_kinks(model, points, margin=1e-2)]
    h = 1e-5
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    u = lambda p: evaluate(model, p).potential  # noqa: E731
    grad = np.stack([(u(points + ex) - u(points - ex)) / (2 * h), (u(points + ey) - u(points - ey)) / (2 * h)], -1)
    force = evaluate(model, points).field
    scale = np.maximum(1.0, np.abs(force))
    np.testing.assert_allclose(force / scale, -grad / scale, atol=2e-5)
    # The test covers the interesting regions: inside some obstacle's range and beyond all.
    in_range = (np.abs(evaluate(model, points).repulsion).sum(axis=(-1, -2)) > 0).mean()
    assert 0.1 < in_range < 0.9


@given(x=st.floats(-200, 200), y=st.floats(-200, 200), k_a=st.floats(0.01, 10), d_l=st.floats(0.1, 50))
@settings(max_examples=200, deadline=None)
def test_attraction_is_quadratic_then_conic(x, y, k_a, d_l):
    p = np.array([[x, y]])
    goal = np.array([3.0, -4.0])
    u, f = fields.attraction(p, goal, k_a, d_l)
    d = math.hypot(x - 3.0, y + 4.0)
    if d <= d_l:
        np.testing.assert_allclose(f[0], -k_a * (p[0] - goal), atol=1e-9)  # eqs (11)-(12)
        assert u[0] == pytest.approx(0.5 * k_a * d * d)
    else:
        assert np.hypot(*f[0]) == pytest.approx(k_a * d_l)  # saturated, eqs (46)-(47)
        assert u[0] == pytest.approx(k_a * d_l * (d - d_l / 2))


def test_khatib_attraction_never_saturates():
    p = np.array([[1000.0, 0.0]])
    _, f = fields.attraction(p, np.zeros(2), 0.2, math.inf)
    assert f[0, 0] == pytest.approx(-200.0)


@pytest.mark.parametrize("name", list(PLANNERS))
def test_repulsion_vanishes_beyond_its_range(name):
    planner = get_planner(name)
    model = build_model(planner, planner.defaults, OBSTACLES, GOAL)
    d_o = planner.defaults.d_o
    angles = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    for x, y, r in OBSTACLES:
        for extra in (1e-6, 0.5, 10.0):
            ring = np.stack([x + (r + d_o + extra) * np.cos(angles), y + (r + d_o + extra) * np.sin(angles)], -1)
            ev = evaluate(model.take([0]), ring)
            i = int(np.flatnonzero((OBSTACLES == (x, y, r)).all(axis=1))[0])
            assert np.all(ev.repulsion[:, i] == 0.0)
    # Far from everything only the attraction is left.
    far = np.array([[500.0, -300.0]])
    ev = evaluate(model, far)
    assert np.all(ev.repulsion == 0) and np.all(ev.virtual == 0)
    np.testing.assert_array_equal(ev.field, ev.attraction)


def test_modified_repulsion_matches_eq_52_and_is_continuous_at_range():
    centres, radii, active = np.array([[0.0, 0.0]]), np.array([0.5]), np.array([True])
    k_r, d_o = 900.0, 15.0
    p = np.array([[3.0, 4.0]])  # 5 m from the centre, 4.5 m from the surface
    u, f = fields.repulsion(p, centres, radii, active, 0.0, k_r, d_o)
    rho = 4.5
    np.testing.assert_allclose(f[0, 0], k_r / rho**2 * np.array([0.6, 0.8]))  # eq (52)-(53), rho from the surface
    assert u[0, 0] == pytest.approx(k_r / rho - k_r / d_o)  # eq (50), shifted
    inside = fields.repulsion(np.array([[15.5 - 1e-9, 0.0]]), centres, radii, active, 0.0, k_r, d_o)
    outside = fields.repulsion(np.array([[15.5 + 1e-9, 0.0]]), centres, radii, active, 0.0, k_r, d_o)
    assert inside[0][0, 0] == pytest.approx(0.0, abs=1e-6) and outside[0][0, 0] == 0.0
    assert inside[1][0, 0, 0] == pytest.approx(k_r / d_o**2)  # the paper's jump of the force
    assert outside[1][0, 0, 0] == 0.0


def test_khatib_repulsion_matches_eq_8():
    centres, radii, active = np.array([[0.0, 0.0]]), np.array([0.0]), np.array([True])
    eta, rho0 = 30000.0, 15.0
    p = np.array([[0.0, 6.0]])
    u, f = fields.repulsion(p, centres, radii, active, eta, 0.0, rho0)
    assert u[0, 0] == pytest.approx(0.5 * eta * (1 / 6 - 1 / 15) ** 2)  # eq (7)
    assert f[0, 0, 1] == pytest.approx(eta * (1 / 6 - 1 / 15) / 36)  # eq (8)


def test_core_is_flat_and_forceless():
    centres, radii, active = np.array([[0.0, 0.0]]), np.array([7.0]), np.array([True])
    inside = np.array([[0.0, 0.0], [3.0, 1.0], [6.95, 0.0]])
    u, f = fields.repulsion(inside, centres, radii, active, 0.0, 900.0, 15.0)
    assert np.all(f == 0)
    np.testing.assert_allclose(u[:, 0], 900.0 * (1 / fields.RHO_MIN - 1 / 15.0))


def test_unknown_obstacles_and_their_virtual_obstacles_do_not_count():
    planner = get_planner("virtual")
    model = build_model(planner, planner.defaults, OBSTACLES[:2], GOAL)
    assert model.virtual_radii.shape == (1, 1)
    p = np.array([[50.0, 40.0]])
    none = evaluate(model, p, known=np.array([[False, False]]))
    one = evaluate(model, p, known=np.array([[True, False]]))
    both = evaluate(model, p, known=np.array([[True, True]]))
    assert np.all(none.repulsion == 0) and np.all(none.virtual == 0)
    assert np.any(one.repulsion[0, 0] != 0) and np.all(one.repulsion[0, 1] == 0) and np.all(one.virtual == 0)
    assert np.all(both.repulsion != 0) and np.any(both.virtual != 0)


def test_stacked_models_evaluate_like_separate_ones():
    models = [
        build_model(get_planner(name), get_planner(name).defaults, obstacles, GOAL)
        for name, obstacles in [("khatib", OBSTACLES), ("zhu", OBSTACLES[:2]), ("virtual", OBSTACLES), ("modified", [])]
    ]
    stacked = stack_models(models)
    rng = np.random.default_rng(3)
    points = rng.uniform(20, 80, size=(len(models), 2))
    velocity = rng.normal(size=(len(models), 2))
    together = evaluate(stacked, points, velocity=velocity)
    for i, m in enumerate(models):
        alone = evaluate(m, points[i : i + 1], velocity=velocity[i : i + 1])
        np.testing.assert_allclose(together.total[i], alone.total[0], rtol=1e-12, atol=1e-12)
        assert together.potential[i] == pytest.approx(alone.potential[0], rel=1e-12)


def test_one_function_serves_a_grid():
    planner = get_planner("virtual")
    model = build_model(planner, planner.defaults, OBSTACLES, GOAL)
    xs, ys = np.meshgrid(np.linspace(0, 100, 64), np.linspace(0, 100, 48))
    grid = np.stack([xs, ys], -1)
    ev = evaluate(model, grid)
    assert ev.potential.shape == (48, 64) and ev.field.shape == (48, 64, 2)
    flat = evaluate(model, grid.reshape(-1, 2))
    np.testing.assert_array_equal(ev.potential.ravel(), flat.potential)


_disc = st.tuples(st.floats(-30, 130), st.floats(-30, 130), st.floats(0, 4))  # x, y, radius in m: some off the grid


@pytest.mark.parametrize("name", list(PLANNERS))
@given(
    discs=st.lists(_disc, min_size=0, max_size=12),
    known_bits=st.integers(0, 2**12 - 1),
    shape=st.tuples(st.integers(1, 40), st.integers(1, 40)),
    d_o=st.floats(0.05, 40),
)
@example(  # a cluster: overlapping windows, virtual obstacles and agents; two discs off the grid
    discs=[(40, 50, 0.5), (54, 50, 0.5), (47, 60, 1), (-5, 20, 2), (105, 95, 3)],
    known_bits=0b11011,
    shape=(33, 29),
    d_o=15,
)
@settings(max_examples=60, deadline=None)
def test_the_windowed_grid_equals_the_direct_formula(name, discs, known_bits, shape, d_o):
    # Random obstacles, many overlapping (close pairs make virtual obstacles and agents),
    # some partly or wholly outside the grid; some unknown; ranges from below RHO_MIN to
    # wider than the grid.
    planner = get_planner(name)
    obstacles = np.array(discs, dtype=float).reshape(-1, 3)
    model = build_model(planner, dataclasses.replace(planner.defaults, d_o=d_o), obstacles, GOAL)
    known = np.array([bool(known_bits >> i & 1) for i in range(len(obstacles))], dtype=bool).reshape(1, -1)
    xs, ys = np.linspace(0, 100, shape[1]), np.sort(np.random.default_rng(len(discs)).uniform(-10, 90, shape[0]))
    ys = np.unique(ys)
    grid = np.stack(np.meshgrid(xs, ys), -1)
    for k in (None, known):
        fast = potential_grid(model, xs, ys, k)
        direct = evaluate(model, grid, k).potential
        assert fast.shape == (len(ys), len(xs))
        np.testing.assert_allclose(fast, direct, rtol=1e-12, atol=1e-9)


def test_the_windowed_grid_touches_only_cells_in_range():
    planner = get_planner("modified")
    one = build_model(planner, planner.defaults, np.array([[50.0, 50.0, 1.0]]), GOAL)
    none = build_model(planner, planner.defaults, np.zeros((0, 3)), GOAL)
    xs = ys = np.linspace(0, 100, 201)
    rep = potential_grid(one, xs, ys) - potential_grid(none, xs, ys)
    x, y = np.meshgrid(xs, ys)
    rho = np.hypot(x - 50.0, y - 50.0) - 1.0
    assert np.all(rep[rho > planner.defaults.d_o] == 0) and np.all(rep[rho < planner.defaults.d_o] > 0)
    # Paper Fig. 7, virtual planner, the disc unknown until both obstacles are: exact.
    fig7 = np.array([[43.0, 50.0, 0.5], [57.0, 50.0, 0.5]])
    model = build_model(get_planner("virtual"), get_planner("virtual").defaults, fig7, (50, 95))
    grid = np.stack(np.meshgrid(xs, ys), -1)
    for known in ([[True, False]], [[True, True]]):
        np.testing.assert_array_equal(potential_grid(model, xs, ys, known), evaluate(model, grid, known).potential)
    with pytest.raises(ValueError, match="one vehicle"):
        potential_grid(stack_models([model, model]), xs, ys)


def test_the_compiled_repulsion_of_one_point_is_the_fields_law_to_the_bit():
    """``potential_grid`` runs the law point by point in a compiled loop; it must be
    :func:`fields.repulsion_potential`'s, across its range ``d_o`` and its core ``RHO_MIN``."""
    from apf_viz.planning.model import _repulsion_at

    radius, d_o = 0.5, 15.0
    edges = radius + np.array([0.0, fields.RHO_MIN, d_o])
    dist = np.concatenate([np.linspace(0.0, 25.0, 2001), edges, np.nextafter(edges, 0), np.nextafter(edges, 99)])
    for a, b in ((900.0, 0.0), (2.0 * 16000.0, -16000.0 / 15.0), (1234.5, 7.25)):
        law = fields.repulsion_potential(dist, radius, a, b, d_o)
        compiled = np.array([_repulsion_at(x, radius, a, b, d_o) for x in dist])
        np.testing.assert_array_equal(compiled, law)
