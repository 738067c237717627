"""The speed governor of the planners that claim never to collide: its braking barrier
on one vehicle, and flights of ``harmonic`` and ``escape`` through the dense families
(walls of touching discs, mazes, forests) that never touch an obstacle and never fly
faster than their own pull."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_viz.flight.simulation import Outcome, compare
from apf_viz.planning import PLANNERS, governor
from apf_viz.studies import families as fams

MASS, BODY, MARGIN, BRAKE, CAP = 4.0, 0.48, 0.2, 1.0, 5.5


def governed(force, xy, velocity, discs, bounds=(-1e3, 1e3, -1e3, 1e3), speed_cap=math.inf):
    """One vehicle's governed force, N, among ``discs`` ``(M, 3)`` (all known)."""
    discs = np.asarray(discs, dtype=float).reshape(-1, 3)
    one = np.ones(1)
    return governor.govern(np.ones(1, dtype=bool), np.asarray([force], dtype=float), np.asarray([xy], dtype=float),
                           np.asarray([velocity], dtype=float), discs[None, :, :2].copy(), discs[None, :, 2].copy(),
                           np.ones((1, len(discs)), dtype=bool), np.asarray([bounds], dtype=float), mass=MASS * one,
                           body=BODY * one, margin=MARGIN * one, brake=BRAKE * one, speed_cap=speed_cap * one,
                           a_cap=CAP * one)[0]  # fmt: skip


def test_far_from_everything_the_force_is_flown_as_asked():
    np.testing.assert_array_equal(governed((10.0, 3.0), (0.0, 0.0), (1.0, 0.0), [(40.0, 0.0, 1.0)]), (10.0, 3.0))
    np.testing.assert_array_equal(governed((-8.0, 0.0), (0.0, 0.0), (-2.0, 0.0), [(3.0, 0.0, 1.0)]), (-8.0, 0.0))


def test_on_the_barrier_the_vehicle_brakes_at_least_at_brake():
    # 2 m of clearance beyond the airframe and the margin, approached at exactly the speed
    # from which braking at 1 m/s^2 stops in it: full speed ahead is refused.
    h = 2.0
    centre = BODY + MARGIN + h + 1.0
    v = math.sqrt(2 * BRAKE * h)
    f = governed((20.0, 0.0), (0.0, 0.0), (v, 0.0), [(centre, 0.0, 1.0)])
    assert f[0] / MASS <= -BRAKE + 1e-9 and f[1] == pytest.approx(0.0, abs=1e-12)
    # Slower than that, some push towards it is left; faster, it brakes harder.
    slower = governed((20.0, 0.0), (0.0, 0.0), (0.5 * v, 0.0), [(centre, 0.0, 1.0)])
    faster = governed((20.0, 0.0), (0.0, 0.0), (1.5 * v, 0.0), [(centre, 0.0, 1.0)])
    assert 0 < slower[0] < 20.0 and faster[0] < f[0]
    # Sideways motion past the obstacle is not braked.
    past = governed((0.0, 8.0), (0.0, 0.0), (0.0, 3.0), [(centre, 0.0, 1.0)])
    assert past[1] == pytest.approx(8.0) and past[0] <= 0


def test_the_edge_of_the_world_is_a_wall_for_the_vehicles_centre():
    f = governed((0.0, -20.0), (50.0, 1.0), (0.0, -2.0), [], bounds=(0.0, 100.0, 0.0, 100.0))
    assert f[1] > 0 and f[0] == 0  # heading out at 2 m/s, 0.8 m from the edge: pushed back in


def test_a_field_stronger_than_the_tilt_keeps_its_damping():
    # 300 N sideways (a wall's repulsion) and 9 N of damping against a 4.5 m/s motion:
    # held to the tilt, the braking part stays whole.
    f = governed((300.0, -9.0), (0.0, 0.0), (0.0, 4.5), [])
    assert np.hypot(*f) / MASS == pytest.approx(CAP) and f[1] == pytest.approx(-9.0)
    assert governed((0.0, 0.0), (0.0, 0.0), (0.0, 7.0), [], speed_cap=5.0)[1] < 0  # beyond its top speed: slowed


@pytest.mark.slow
@pytest.mark.parametrize("family", ["enclosure", "maze", "forest"])
def test_harmonic_and_escape_never_touch_an_obstacle_nor_outrun_their_pull(family):
    # Two seeds of each dense family: walls of touching discs (where escape's modified
    # field threw the vehicle across the chamber at up to 9.8 m/s and into a wall),
    # a maze, a forest of thin trunks.
    spec = PLANNERS["escape"].defaults
    top = spec.k_a * spec.d_l / spec.damping  # 5 m/s
    for seed in (1, 2):
        results = compare(fams.load_scene(f"{family}-s{seed:04d}"), ["harmonic", "escape"])
        for name, r in results.items():
            assert r.outcome is Outcome.GOAL, (family, seed, name, r.outcome)
            assert r.min_clearance_m >= 0.1, (family, seed, name, r.min_clearance_m)
            speed = np.hypot(r["vx"], r["vy"])
            assert speed.max() <= top * 1.03, (family, seed, name, speed.max())
