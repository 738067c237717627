"""Corke's quadrotor and the controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apf_viz.vehicle import quadrotor
from apf_viz.vehicle.controller import ControllerParams, Gains, control
from apf_viz.vehicle.quadrotor import Fleet, QuadrotorParams, S


def fleet(n=1, **kw):
    return Fleet.of([QuadrotorParams(**kw)] * n)


def test_constants_are_corkes():
    q = QuadrotorParams()
    assert q.b == pytest.approx(1.3234e-5, rel=1e-3)
    assert q.k == pytest.approx(1.0697e-7, rel=1e-3)
    assert q.hover_speed == pytest.approx(861.0, abs=1.0)


def test_hover_at_hover_speed_stays_put():
    f = fleet(3)
    state = quadrotor.hover_state(np.array([[1.0, 2.0, 5.0], [50.0, 10.0, 5.0], [-3.0, 0.0, 20.0]]))
    start = state.copy()
    w = np.full((3, 4), QuadrotorParams().hover_speed)
    quadrotor.step(state, w, f, 0.001, 10_000)  # 10 s
    np.testing.assert_allclose(state, start, atol=1e-9)


def test_free_fall_without_thrust():
    f = fleet()
    state = quadrotor.hover_state(np.array([[0.0, 0.0, 100.0]]))
    quadrotor.step(state, np.zeros((1, 4)), f, 0.001, 1000)  # 1 s
    assert state[0, S.Z] == pytest.approx(100.0 - 0.5 * 9.81, abs=0.01)
    assert state[0, S.VZ] == pytest.approx(-9.81, rel=1e-9)


def test_rotor_differences_turn_the_body_as_the_mixer_says():
    q = QuadrotorParams()
    h = q.hover_speed
    cases = {
        "roll": ([h, h + 20, h, h - 20], 0),  # rotor 2 (+y arm) faster: roll positive
        "pitch": ([h - 20, h, h + 20, h], 1),  # rotor 3 (-x arm) faster: pitch positive
        "yaw": ([h + 20, h - 20, h + 20, h - 20], 2),  # clockwise pair faster: yaw positive
    }
    for name, (w, axis) in cases.items():
        state = quadrotor.hover_state(np.array([[0.0, 0.0, 5.0]]))
        quadrotor.step(state, np.array([w]), fleet(), 0.001, 100)
        rates = state[0, S.RATES]
        assert rates[axis] > 0, name
        others = np.delete(rates, axis)
        assert np.all(np.abs(others) < 1e-9 + 1e-3 * abs(rates[axis])), name


def test_thrust_tilts_the_vehicle_into_its_acceleration():
    state = quadrotor.hover_state(np.array([[0.0, 0.0, 5.0]]))
    state[0, S.PITCH] = math.radians(10)  # pitch forward: body z leans towards +x
    w = np.full((1, 4), QuadrotorParams().hover_speed / math.sqrt(math.cos(math.radians(10))))
    quadrotor.step(state, w, fleet(), 0.001, 100)
    assert state[0, S.VX] > 0 and abs(state[0, S.VY]) < 1e-9 and abs(state[0, S.VZ]) < 1e-6


def _fly(force, seconds=6.0, altitude=5.0, start_z=5.0, params=None):
    f = fleet()
    gains = Gains.of([params or ControllerParams()])
    state = quadrotor.hover_state(np.array([[0.0, 0.0, start_z]]))
    tilts = []
    for _ in range(int(seconds / 0.005)):
        w = control(state, np.asarray(force, dtype=float).reshape(1, 2), np.array([altitude]), f, gains)
        quadrotor.step(state, w, f, 0.001, 5)
        tilts.append(math.degrees(math.acos(math.cos(state[0, S.ROLL]) * math.cos(state[0, S.PITCH]))))
    return state[0], max(tilts)


def test_altitude_hold_recovers_from_an_offset():
    state, _ = _fly((0.0, 0.0), seconds=8.0, altitude=5.0, start_z=3.0)
    assert state[S.Z] == pytest.approx(5.0, abs=0.02)
    np.testing.assert_allclose(state[S.XY], 0.0, atol=1e-6)


def test_force_becomes_acceleration_eq_38_to_41():
    force = np.array([4.0, -2.0])  # N, on a 4 kg vehicle: 1.0 and -0.5 m/s^2
    state, _ = _fly(force, seconds=4.0)
    # After the attitude settles (~0.5 s), velocity grows at F/m.
    assert state[S.VX] == pytest.approx(1.0 * 4.0, rel=0.1)
    assert state[S.VY] == pytest.approx(-0.5 * 4.0, rel=0.1)
    assert state[S.Z] == pytest.approx(5.0, abs=0.05)


def test_tilt_limit_bounds_large_forces():
    state, max_tilt = _fly((400.0, 0.0), seconds=3.0, params=ControllerParams(max_tilt_deg=20.0))
    assert max_tilt < 20.0 + 1.5  # a little overshoot of the attitude loop
    assert state[S.VX] > 0
    assert state[S.Z] == pytest.approx(5.0, abs=0.1)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="mass"):
        QuadrotorParams(mass=-1.0)
    with pytest.raises(ValueError, match="rotor speeds"):
        QuadrotorParams(rotor_speed_max=500.0)
    with pytest.raises(ValueError, match="max_tilt_deg"):
        ControllerParams(max_tilt_deg=85.0)


def test_a_batch_steps_each_vehicle_exactly_as_alone():
    # Different vehicles, states and rotor speeds in one call of the compiled step, and
    # each alone: the same numbers to the last bit, whatever the batch size.
    rng = np.random.default_rng(5)
    masses, jzs = rng.uniform(2, 6, 7), rng.uniform(0.1, 0.2, 7)
    params = [QuadrotorParams(mass=m, jz=jz) for m, jz in zip(masses, jzs, strict=True)]
    state = quadrotor.hover_state(rng.uniform(-50, 50, (7, 3)))
    state[:, S.VX :] = rng.normal(scale=0.2, size=(7, 9))  # velocities, angles, rates
    rotors = rng.uniform(700, 1000, (7, 4))
    together = state.copy()
    quadrotor.step(together, rotors, Fleet.of(params), 0.001, 50)
    for i, p in enumerate(params):
        alone = state[i : i + 1].copy()
        quadrotor.step(alone, rotors[i : i + 1], Fleet.of([p]), 0.001, 50)
        np.testing.assert_array_equal(alone[0], together[i])
    # and a non-contiguous state, stepped in place
    wide = np.zeros((7, 24))
    wide[:, ::2] = state
    quadrotor.step(wide[:, ::2], rotors, Fleet.of(params), 0.001, 50)
    np.testing.assert_array_equal(wide[:, ::2], together)
