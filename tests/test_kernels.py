"""The compiled kernels against the numpy code they replace, on random batches: one
control period's outputs agree to 1e-12 relative (the kernels take reciprocals for
divisions and their own sin, cos and arctangent, so they differ from numpy's in the last
bits), a vehicle's numbers do not depend on its batch, and the compiled control periods
fly what the same kernels fly period by period, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from apf_viz.vehicle import controller
from apf_viz.vehicle.controller import ControllerParams, Gains, control, prioritised
from apf_viz.vehicle.quadrotor import Fleet, QuadrotorParams, S

RTOL = 1e-12
"""The agreement asked of a kernel and its numpy reference over one control period."""


def assert_speeds_agree(compiled: np.ndarray, reference: np.ndarray, fleet: Fleet) -> None:
    """Rotor speeds, rad/s, to :data:`RTOL` in their squares (the thrusts they give): the
    square root magnifies a difference in the last bits of a nearly stopped rotor's
    ``w^2`` (whose scale is ``speed_max^2``) to some 1e-5 rad/s."""
    np.testing.assert_allclose(compiled**2, reference**2, rtol=RTOL, atol=RTOL * 1e-3 * fleet.speed_max.max() ** 2)


def control_numpy(state, force, altitude, fleet: Fleet, gains: Gains) -> np.ndarray:
    """The controller as numpy evaluates it, column by column (the reference)."""
    g = fleet.gravity
    a_xy = force / fleet.mass[:, None]
    a_v = g + gains.kp_z * (altitude - state[:, S.Z]) - gains.kd_z * state[:, S.VZ]
    a_v = np.minimum(np.maximum(a_v, 0.3 * g), 1.8 * g)
    ax, ay = a_xy[:, 0], a_xy[:, 1]
    a_norm = np.sqrt(ax**2 + ay**2)
    a_max = a_v * gains.tan_tilt
    a_xy = a_xy * (np.minimum(1.0, a_max / np.maximum(a_norm, 1e-12)))[:, None]
    roll, pitch, yaw = state[:, S.ROLL], state[:, S.PITCH], state[:, S.YAW]
    cy, sy = np.cos(yaw), np.sin(yaw)
    ax = cy * a_xy[:, 0] + sy * a_xy[:, 1]
    ay = -sy * a_xy[:, 0] + cy * a_xy[:, 1]
    pitch_d = np.arctan2(ax, a_v)
    roll_d = np.arctan2(-ay, np.sqrt(ax * ax + a_v * a_v))
    tilt_cos = np.maximum(np.cos(roll) * np.cos(pitch), 0.5)
    yaw_err = -np.arctan2(sy, cy)
    inertia = fleet.inertia
    u = np.empty((len(state), 4))
    u[:, 0] = fleet.mass * a_v / tilt_cos
    u[:, 1] = inertia[:, 0] * (gains.kp_att * (roll_d - roll) - gains.kd_att * state[:, S.P])
    u[:, 2] = inertia[:, 1] * (gains.kp_att * (pitch_d - pitch) - gains.kd_att * state[:, S.Q])
    u[:, 3] = inertia[:, 2] * (gains.kp_yaw * yaw_err - gains.kd_yaw * state[:, S.R])
    w2 = np.einsum("nij,nj->ni", fleet.mixer_inv, u)
    lo, hi = (fleet.speed_min**2)[:, None], (fleet.speed_max**2)[:, None]
    saturated = ((w2 < lo) | (w2 > hi)).any(axis=1)
    if saturated.any():
        w2[saturated] = prioritised(fleet.mixer_inv[saturated], u[saturated], lo[saturated, 0], hi[saturated, 0])
    w2 = np.minimum(np.maximum(w2, lo), hi)
    return np.sqrt(w2)


def _batch(rng: np.random.Generator, n: int, spread: float):
    """``n`` random vehicles: states, forces (N) up to ``spread`` times the weight, random
    airframes and gains within their tables' ranges."""
    quads = [QuadrotorParams(mass=float(rng.uniform(1, 8)), jx=float(rng.uniform(0.02, 0.2)),
                             jy=float(rng.uniform(0.02, 0.2)), jz=float(rng.uniform(0.05, 0.3)))
             for _ in range(n)]  # fmt: skip
    ctrl = [ControllerParams(max_tilt_deg=float(rng.uniform(1, 60)), kp_z=float(rng.uniform(0.5, 50)),
                             kd_z=float(rng.uniform(0.5, 30)), kp_att=float(rng.uniform(10, 400)),
                             kd_att=float(rng.uniform(2, 40))) for _ in range(n)]  # fmt: skip
    state = np.zeros((n, S.SIZE))
    state[:, S.POS] = rng.normal(0, 50, (n, 3))
    state[:, S.VEL] = rng.normal(0, 3, (n, 3))
    state[:, S.EULER] = rng.normal(0, 0.4, (n, 3))
    state[:, S.RATES] = rng.normal(0, 2, (n, 3))
    fleet = Fleet.of(quads)
    force = rng.normal(0, 1, (n, 2)) * (spread * fleet.mass * 9.81)[:, None]
    altitude = state[:, S.Z] + rng.normal(0, 3, n)
    return state, force, altitude, fleet, Gains.of(ctrl)


@pytest.mark.parametrize("spread", [0.05, 0.5, 5.0])  # gentle, strong, far past the tilt limit
def test_the_compiled_controller_gives_numpys_rotor_speeds(spread):
    rng = np.random.default_rng(int(spread * 100))
    for n in (1, 7, 256):
        state, force, altitude, fleet, gains = _batch(rng, n, spread)
        state[: n // 2, S.YAW] *= 12  # yaws beyond pi, wrapped
        compiled = control(state, force, altitude, fleet, gains)
        reference = control_numpy(state, force, altitude, fleet, gains)
        assert compiled.shape == (n, 4)
        assert_speeds_agree(compiled, reference, fleet)
        alone = np.concatenate([control(state[i : i + 1], force[i : i + 1], altitude[i : i + 1],
                                        fleet.take([i]), gains.take([i])) for i in range(n)])  # fmt: skip
        np.testing.assert_array_equal(alone, compiled)  # a vehicle's numbers do not depend on its batch


def test_the_compiled_controller_meets_saturated_rotors_by_priority():
    """Forces far past what the rotors give: rows saturate, and those take the
    prioritised speeds (within the rotors' range) exactly as numpy's code does."""
    rng = np.random.default_rng(5)
    state, force, altitude, fleet, gains = _batch(rng, 64, 0.05)
    state[:32, S.RATES] = rng.normal(0, 30, (32, 3))  # half spin hard: torques the rotors cannot give
    n, w2, speeds = len(state), np.empty((64, 4)), np.empty((64, 4))
    saturated, u = np.zeros(n, dtype=np.bool_), np.empty((n, 4))
    controller._control(state, force, altitude, fleet.mass, fleet.gravity, fleet.inertia, fleet.mixer_inv,
                        fleet.speed_min, fleet.speed_max, gains.tan_tilt, gains.kp_z, gains.kd_z, gains.kp_att,
                        gains.kd_att, gains.kp_yaw, gains.kd_yaw, u, w2, speeds, saturated, 0, n)  # fmt: skip
    assert 0 < saturated.sum() < n
    compiled = control(state, force, altitude, fleet, gains)
    assert_speeds_agree(compiled, control_numpy(state, force, altitude, fleet, gains), fleet)
    assert (compiled >= fleet.speed_min[:, None]).all() and (compiled <= fleet.speed_max[:, None]).all()


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's cos(inf), in the reference
def test_the_compiled_controller_passes_non_finite_demands_through_as_numpy_does():
    rng = np.random.default_rng(9)
    state, force, altitude, fleet, gains = _batch(rng, 8, 0.5)
    force[2] = np.nan
    state[5, S.ROLL] = np.inf
    compiled = control(state, force, altitude, fleet, gains)
    reference = control_numpy(state, force, altitude, fleet, gains)
    np.testing.assert_array_equal(np.isnan(compiled), np.isnan(reference))
    assert np.isnan(compiled[[2, 5]]).all()
    assert_speeds_agree(compiled, reference, fleet)  # NaN where numpy has NaN, the rest to RTOL


def step_numpy(state: np.ndarray, rotor_speeds: np.ndarray, fleet: Fleet, dt: float, n: int) -> None:
    """The rigid body's semi-implicit Euler steps as numpy evaluates them, column by
    column (the reference of :func:`apf_viz.vehicle.quadrotor.step`)."""
    u = np.einsum("nij,nj->ni", fleet.mixer, rotor_speeds * rotor_speeds)
    thrust_acc = u[:, 0] / fleet.mass
    tx, ty, tz = u[:, 1], u[:, 2], u[:, 3]
    jx, jy, jz = fleet.inertia[:, 0], fleet.inertia[:, 1], fleet.inertia[:, 2]
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = (state[:, k].copy() for k in range(S.SIZE))
    for _ in range(n):
        sr, cr, sp, cp, sy, cy = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch), np.sin(yaw), np.cos(yaw)
        vx += thrust_acc * (cy * sp * cr + sy * sr) * dt
        vy += thrust_acc * (sy * sp * cr - cy * sr) * dt
        vz += (thrust_acc * (cp * cr) - fleet.gravity) * dt
        x += vx * dt
        y += vy * dt
        z += vz * dt
        p_dot = (tx - (jz - jy) * q * r) / jx
        q_dot = (ty - (jx - jz) * p * r) / jy
        r_dot = (tz - (jy - jx) * p * q) / jz
        p += p_dot * dt
        q += q_dot * dt
        r += r_dot * dt
        tp = sp / cp
        qs_rc = q * sr + r * cr
        roll += (p + qs_rc * tp) * dt
        pitch += (q * cr - r * sr) * dt
        yaw += (qs_rc / cp) * dt
    state[:] = np.stack([x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r], axis=1)


def test_the_compiled_physics_steps_as_numpy_does():
    from apf_viz.vehicle import quadrotor

    rng = np.random.default_rng(3)
    for n in (1, 5, 33, 300):
        state, _, _, fleet, _ = _batch(rng, n, 0.5)
        state[: n // 3, S.EULER] *= 20  # angles of many turns
        rotors = rng.uniform(0, 1300, (n, 4))
        compiled, reference = state.copy(), state.copy()
        quadrotor.step(compiled, rotors, fleet, 0.001, 5)
        step_numpy(reference, rotors, fleet, 0.001, 5)
        np.testing.assert_allclose(compiled, reference, rtol=RTOL, atol=1e-300)
        for i in range(0, n, 7):  # a vehicle's numbers do not depend on its batch
            alone = state[i : i + 1].copy()
            quadrotor.step(alone, rotors[i : i + 1], fleet.take([i]), 0.001, 5)
            np.testing.assert_array_equal(alone[0], compiled[i])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's sin(inf), in the reference
def test_the_compiled_physics_takes_libms_trig_where_its_own_declines():
    """Angles beyond :data:`~apf_viz.vehicle.quadrotor.TRIG_LIMIT`, inf and NaN: libm's
    sin and cos, NaN where numpy's steps give NaN."""
    from apf_viz.vehicle import quadrotor

    rng = np.random.default_rng(4)
    state, _, _, fleet, _ = _batch(rng, 40, 0.5)
    state[3, S.ROLL], state[7, S.PITCH], state[11, S.YAW] = 3e5, -1e7, 2.5e9
    state[20, S.ROLL], state[21, S.YAW] = np.inf, np.nan
    rotors = rng.uniform(0, 1300, (40, 4))
    compiled, reference = state.copy(), state.copy()
    quadrotor.step(compiled, rotors, fleet, 0.001, 5)
    step_numpy(reference, rotors, fleet, 0.001, 5)
    np.testing.assert_array_equal(np.isnan(compiled), np.isnan(reference))
    assert np.isnan(compiled[[20, 21]]).any(axis=1).all()
    np.testing.assert_allclose(compiled, reference, rtol=RTOL, atol=1e-300)


def test_the_kernels_sin_cos_and_arctangent_are_within_two_ulps_of_numpys():
    import numba

    from apf_viz.vehicle.controller import _atan2_right
    from apf_viz.vehicle.quadrotor import TRIG_LIMIT, sincos

    @numba.njit(error_model="numpy")
    def run(xs, ys, s, c, ok, at):
        for i in range(len(xs)):
            s[i], c[i], ok[i] = sincos(xs[i])
            at[i] = _atan2_right(ys[i], abs(xs[i]))

    rng = np.random.default_rng(6)
    xs = np.concatenate([rng.normal(0, scale, 20000) for scale in (1e-300, 1e-9, 1e-3, 0.4, 3.0, 1e3, 3e4)])
    xs = np.concatenate([xs, np.arange(-8, 9) * np.pi / 4, [0.0, TRIG_LIMIT, 2 * TRIG_LIMIT, np.inf, np.nan]])
    ys = xs * rng.lognormal(0, 3, len(xs))
    s, c, ok, at = np.empty_like(xs), np.empty_like(xs), np.empty(len(xs), dtype=bool), np.empty_like(xs)
    run(xs, ys, s, c, ok, at)
    np.testing.assert_array_equal(ok, np.abs(xs) <= TRIG_LIMIT)
    for mine, numpys in ((s[ok], np.sin(xs[ok])), (c[ok], np.cos(xs[ok])), (at, np.arctan2(ys, np.abs(xs)))):
        finite = np.isfinite(numpys)
        assert (np.abs(mine[finite] - numpys[finite]) <= 2 * np.spacing(np.abs(numpys[finite]))).all()
        np.testing.assert_array_equal(np.isnan(mine), np.isnan(numpys))


@pytest.mark.parametrize("scene", ["paper_fig7", "paper_fig8", "corridor", "random_clutter", "pair-s0003"])
def test_the_compiled_periods_fly_what_the_period_by_period_code_flies_to_the_bit(scene, monkeypatch):
    """Every paper planner, the compiled loop (sensing, saddle pushes, stalls, limit cycles,
    records and ends handed back to Python) against the same flight period by period in
    Python and numpy."""
    from apf_viz.flight import simulation as simmod
    from apf_viz.flight.simulation import Simulation, make_vehicle, sim_params
    from apf_viz.planning import PAPER_PLANNERS
    from apf_viz.studies import families

    s = families.load_scene(scene)  # a shipped scene's name or a family's id
    vehicles = [make_vehicle(s, p) for p in PAPER_PLANNERS]
    flown, kernel = [], simmod._periods

    def counted(*args):
        out = kernel(*args)
        flown.append(out[0])
        return out

    monkeypatch.setattr(simmod, "_periods", counted)
    compiled = Simulation(vehicles, sim_params(s)).run()
    assert sum(flown) > 0.8 * max(r.steps for r in compiled) / 5  # most periods flew in the compiled loop
    monkeypatch.setattr(simmod.Simulation, "_compiled", lambda self, *args: (0, simmod._WHOLE))
    stepped = Simulation(vehicles, sim_params(s)).run()
    for a, b in zip(compiled, stepped, strict=True):
        assert a.outcome is b.outcome and [e.kind for e in a.events] == [e.kind for e in b.events]
        assert np.array_equal(a.trajectory, b.trajectory)


def test_a_big_batch_flies_compiled_what_it_flies_in_python(monkeypatch):
    """256 vehicles (64 clutter scenes x the paper's four planners, 20 s): the compiled
    periods and the same periods one by one in Python and numpy give the same
    trajectories, events and outcomes to the bit."""
    from apf_viz.flight import simulation as simmod
    from apf_viz.flight.simulation import Simulation, make_vehicle
    from apf_viz.planning import PAPER_PLANNERS
    from apf_viz.worlds import scene as sc
    from apf_viz.worlds.params import SimParams

    vehicles = [make_vehicle(sc.random_clutter(seed, 15), p) for seed in range(64) for p in PAPER_PLANNERS]
    params = SimParams(t_max=20.0)
    compiled = Simulation(vehicles, params).run()
    monkeypatch.setattr(simmod.Simulation, "_compiled", lambda self, *args: (0, simmod._WHOLE))
    stepped = Simulation(vehicles, params).run()
    assert {r.outcome for r in compiled} != {simmod.Outcome.TIMEOUT}  # some end on the way: events are handed back
    for a, b in zip(compiled, stepped, strict=True):
        assert a.outcome is b.outcome
        assert [(e.t, e.kind) for e in a.events] == [(e.t, e.kind) for e in b.events]
        assert np.array_equal(a.trajectory, b.trajectory)


def test_a_big_batch_flies_the_same_to_the_bit_in_any_number_of_chunks(monkeypatch):
    """The wide kernel (the rows cut into chunks, on numba's threads) against the
    one-chunk kernel: 256 vehicles in three uneven chunks give the same trajectories,
    events and outcomes to the bit, on any number of threads."""
    from apf_viz.flight import simulation as simmod
    from apf_viz.flight.simulation import Simulation, make_vehicle
    from apf_viz.planning import PAPER_PLANNERS
    from apf_viz.worlds import scene as sc
    from apf_viz.worlds.params import SimParams

    vehicles = [make_vehicle(sc.random_clutter(seed, 15), p) for seed in range(64) for p in PAPER_PLANNERS]
    params = SimParams(t_max=20.0)
    monkeypatch.setattr(simmod, "_chunks", lambda n: 1)
    one = Simulation(vehicles, params).run()
    calls, wide = [], simmod._periods_wide

    def counted(*args):
        calls.append(args[0])
        return wide(*args)

    monkeypatch.setattr(simmod, "_chunks", lambda n: 3)
    monkeypatch.setattr(simmod._PACE, "wide", lambda: True)  # threads, whatever they cost here
    monkeypatch.setattr(simmod, "_periods_wide", counted)
    three = Simulation(vehicles, params).run()
    assert calls and set(calls) == {3}
    assert {r.outcome for r in one} != {simmod.Outcome.TIMEOUT}
    for a, b in zip(one, three, strict=True):
        assert a.outcome is b.outcome
        assert [(e.t, e.kind) for e in a.events] == [(e.t, e.kind) for e in b.events]
        assert np.array_equal(a.trajectory, b.trajectory)


def test_a_big_batch_flies_the_faster_way_as_timed_and_times_the_other_again_now_and_then():
    """Threads first, then one thread, each timed; then the faster (per vehicle-period)
    on every call but every RETRY-th, which times the other; calls too short to time
    change nothing; the load turning makes the other the faster."""
    from apf_viz.flight.simulation import _Pace

    pace = _Pace()
    assert pace.wide() is True
    pace.timed(True, pace.TIMED_PERIODS - 1, 1024, 100.0)  # too short: not timed
    assert pace.wide() is True
    pace.timed(True, 100, 1024, 100 * 1024 * 2e-7)  # threads: 0.2 us a vehicle-period
    assert pace.wide() is False
    pace.timed(False, 100, 1024, 100 * 1024 * 3e-7)  # one thread: 0.3
    choices = [pace.wide() for _ in range(3 * pace.RETRY)]
    assert choices.count(False) == 3 and choices.count(True) == 3 * pace.RETRY - 3
    for _ in range(4):  # a busy machine: threads at 0.5
        pace.timed(True, 100, 1024, 100 * 1024 * 5e-7)
    choices = [pace.wide() for _ in range(pace.RETRY)]
    assert choices.count(True) == 1


def test_a_batch_takes_a_chunk_per_thread_of_enough_vehicles():
    import numba

    from apf_viz.flight.simulation import WIDE_ROWS, _chunks

    threads = numba.get_num_threads()
    assert _chunks(1) == 1 and _chunks(WIDE_ROWS * 2 - 1) == 1
    assert _chunks(WIDE_ROWS * 64) == threads


def test_the_compiled_field_sums_are_numpys_field():
    """:func:`~apf_viz.planning.model.field_sums` against :func:`~apf_viz.planning.model.evaluate`
    (numpy, disc by disc) for the paper's planners over clutter: vehicles near and inside
    the obstacles' ranges, some obstacles known, fields of up to 53 discs (numpy's
    pairwise sums past 8)."""
    from apf_viz.flight.simulation import make_vehicle
    from apf_viz.planning import PAPER_PLANNERS, PLANNERS
    from apf_viz.planning.model import evaluate, field_sums, stack_models
    from apf_viz.worlds import scene as sc

    rng = np.random.default_rng(8)
    models, points = [], []
    for seed in range(12):
        s = sc.random_clutter(seed, 15)
        obstacles = s.obstacle_array()
        for name in PAPER_PLANNERS:
            v = make_vehicle(s, name)
            models.append(PLANNERS[name].model(v.params, obstacles, s.goal))
            near = obstacles[rng.integers(len(obstacles))]
            points.append(near[:2] + rng.normal(0, 1.5 * near[2] + 2.0, 2))
    model = stack_models(models)
    n = len(models)
    points, velocity = np.array(points), rng.normal(0, 2, (n, 2))
    known = rng.random(model.obstacle_valid.shape) < 0.7
    active = model.active(known)
    sums = field_sums(model, points, velocity, active)
    ev = evaluate(model, points, velocity=velocity, active=active)
    assert model.disc_radii.shape[1] > 8 and (np.abs(ev.repulsion_sum) > 0).any()
    for mine, numpys in ((sums.potential, ev.potential), (sums.attraction, ev.attraction),
                         (sums.repulsion, ev.repulsion_sum), (sums.virtual, ev.virtual_sum),
                         (sums.damping, ev.damping), (sums.total, ev.total)):  # fmt: skip
        np.testing.assert_allclose(mine, numpys, rtol=RTOL, atol=1e-300)
    surface = np.where(model.obstacle_valid, np.hypot(*(points[:, None] - model.obstacle_centres).transpose(2, 0, 1))
                       - model.obstacle_radii, np.inf)  # fmt: skip
    np.testing.assert_allclose(sums.surface, surface, rtol=RTOL, atol=1e-300)
