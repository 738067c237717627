"""Corke's quadrotor: parameters and rigid-body dynamics, vectorised over vehicles.

Conventions (the paper's eqs (32)-(37) use Corke's z-down frame; any consistent
rigid-body model with the four rotor speeds as inputs serves):

- World frame: x east, y north, z up, metres. Gravity is ``-g`` along z.
- Body frame: x forward (towards rotor 1), y left (towards rotor 2), z up along the
  thrust. Attitude is Z-Y-X Euler angles ``(roll phi, pitch theta, yaw psi)``, rad:
  ``R = Rz(psi) Ry(theta) Rx(phi)`` maps body to world.
- Rotors 1-4 sit on the +x, +y, -x, -y arms at distance ``d`` from the hub. Rotors 1
  and 3 spin clockwise seen from above, 2 and 4 counter-clockwise. Rotor ``i`` at speed
  ``w_i`` (rad/s) gives thrust ``b w_i^2`` along body z and reaction torque
  ``+-k w_i^2`` about it.

Per vehicle the state is 12 numbers, named by :class:`S` (``state[:, S.ROLL]``,
``state[:, S.XY]``)::

    x, y, z [m]   vx, vy, vz [m/s]   roll, pitch, yaw [rad]   p, q, r [rad/s]

with ``(p, q, r)`` the body angular rates. A batch is an array of shape ``(N, 12)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from apf_viz.checks import ParamError, check_numbers


class S:
    """The columns of a state row, by name: every read and write of a state uses these."""

    X, Y, Z = 0, 1, 2
    """Position, m."""
    VX, VY, VZ = 3, 4, 5
    """Velocity, m/s."""
    ROLL, PITCH, YAW = 6, 7, 8
    """Z-Y-X Euler angles, rad."""
    P, Q, R = 9, 10, 11
    """Body angular rates, rad/s."""
    POS = slice(0, 3)
    XY = slice(0, 2)
    """The horizontal position, the plane the planner works in."""
    VEL = slice(3, 6)
    VXY = slice(3, 5)
    EULER = slice(6, 9)
    RATES = slice(9, 12)
    SIZE = 12
    NAMES = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r")


@dataclass(frozen=True)
class QuadrotorParams:
    """Corke's quadrotor (Robotics, Vision and Control, and robotics-toolbox-python's quad_model)."""

    mass: float = 4.0
    """Mass M, kg."""
    jx: float = 0.082
    """Moment of inertia about body x, kg m^2."""
    jy: float = 0.082
    """Moment of inertia about body y, kg m^2."""
    jz: float = 0.149
    """Moment of inertia about body z, kg m^2."""
    arm_length: float = 0.315
    """Distance d from the hub to each rotor, m."""
    rotor_radius: float = 0.165
    """Rotor radius r, m."""
    air_density: float = 1.184
    """Air density rho, kg/m^3."""
    thrust_coefficient: float = 0.0048
    """Ct; the torque coefficient is ``Cq = Ct sqrt(Ct / 2)``."""
    gravity: float = 9.81
    """Gravitational acceleration g, m/s^2."""
    rotor_speed_min: float = 0.0
    """Lowest rotor speed, rad/s."""
    rotor_speed_max: float = 1300.0
    """Highest rotor speed, rad/s (1.5 times hover: thrust up to 2.3 M g)."""

    def __post_init__(self) -> None:
        check_numbers(self, positive=("mass", "jx", "jy", "jz", "arm_length", "rotor_radius", "air_density",
                                      "thrust_coefficient", "gravity"))  # fmt: skip
        if not self.rotor_speed_min < self.hover_speed < self.rotor_speed_max:
            low = self.rotor_speed_min >= self.hover_speed
            raise ParamError(
                "rotor_speed_min" if low else "rotor_speed_max",
                f"must be {'below' if low else 'above'} the hover speed ({self.hover_speed:.0f} rad/s): rotor speeds"
                f" must satisfy rotor_speed_min < hover < rotor_speed_max, got {self.rotor_speed_min!r} and"
                f" {self.rotor_speed_max!r}",
            )

    @property
    def b(self) -> float:
        """Thrust constant ``Ct rho pi r^2 r^2``, N/(rad/s)^2 (1.3234e-5)."""
        return self.thrust_coefficient * self.air_density * math.pi * self.rotor_radius**4

    @property
    def k(self) -> float:
        """Torque constant ``Cq rho pi r^2 r^3``, N m/(rad/s)^2 (1.0697e-7)."""
        cq = self.thrust_coefficient * math.sqrt(self.thrust_coefficient / 2)
        return cq * self.air_density * math.pi * self.rotor_radius**5

    @property
    def hover_speed(self) -> float:
        """Rotor speed at which the four rotors carry the weight, ``sqrt(M g / 4 b)``, rad/s."""
        return math.sqrt(self.mass * self.gravity / (4 * self.b))

    @property
    def body_radius(self) -> float:
        """Radius of the disc that holds the whole vehicle, rotors included, m."""
        return self.arm_length + self.rotor_radius

    def mixer(self) -> np.ndarray:
        """Matrix ``A`` with ``[T, tau_x, tau_y, tau_z] = A @ w^2`` (thrust N, torques
        N m), the z-up form of eqs (35)-(37)."""
        b, k, d = self.b, self.k, self.arm_length
        return np.array(
            [
                [b, b, b, b],
                [0.0, d * b, 0.0, -d * b],
                [-d * b, 0.0, d * b, 0.0],
                [k, -k, k, -k],
            ]
        )


@dataclass(frozen=True)
class Fleet:
    """Parameters of N vehicles as arrays over vehicles, for the vectorised step."""

    mass: np.ndarray
    """kg, ``(N,)``."""
    inertia: np.ndarray
    """``(jx, jy, jz)``, kg m^2, ``(N, 3)``."""
    gravity: np.ndarray
    """m/s^2, ``(N,)``."""
    mixer: np.ndarray
    """``(N, 4, 4)``: rotor speeds squared to thrust and torques."""
    mixer_inv: np.ndarray
    """``(N, 4, 4)``: thrust and torques to rotor speeds squared."""
    speed_min: np.ndarray
    """rad/s, ``(N,)``."""
    speed_max: np.ndarray
    """rad/s, ``(N,)``."""
    hover_speed: np.ndarray
    """rad/s, ``(N,)``."""
    body_radius: np.ndarray
    """m, ``(N,)``."""

    @staticmethod
    def of(params: list[QuadrotorParams]) -> Fleet:
        mixers = np.stack([p.mixer() for p in params])
        return Fleet(
            mass=np.array([p.mass for p in params]),
            inertia=np.array([[p.jx, p.jy, p.jz] for p in params]),
            gravity=np.array([p.gravity for p in params]),
            mixer=mixers,
            mixer_inv=np.linalg.inv(mixers),
            speed_min=np.array([p.rotor_speed_min for p in params]),
            speed_max=np.array([p.rotor_speed_max for p in params]),
            hover_speed=np.array([p.hover_speed for p in params]),
            body_radius=np.array([p.body_radius for p in params]),
        )

    def take(self, index: np.ndarray) -> Fleet:
        return Fleet(**{k: v[index] for k, v in vars(self).items()})


def hover_state(position: np.ndarray, yaw: np.ndarray | float = 0.0) -> np.ndarray:
    """States ``(N, 12)`` at rest at ``position`` ``(N, 3)``, m, level, with ``yaw`` rad."""
    position = np.atleast_2d(np.asarray(position, dtype=float))
    state = np.zeros((len(position), S.SIZE))
    state[:, S.POS] = position
    state[:, S.YAW] = yaw
    return state


def step(state: np.ndarray, rotor_speeds: np.ndarray, fleet: Fleet, dt: float, n: int = 1) -> None:
    """Advance ``state`` ``(N, 12)`` in place by ``n`` steps of ``dt`` seconds with the
    rotor speeds ``(N, 4)``, rad/s, held.

    Newton-Euler rigid body, z up::

        m dv/dt = T R e_z - m g e_z                       (eqs (32)-(34))
        J dw/dt = tau - w x (J w)                         (eqs (35)-(37))
        d(phi, theta, psi)/dt = W(phi, theta) w           (Z-Y-X Euler kinematics)

    with ``[T, tau] = A w^2`` (:meth:`QuadrotorParams.mixer`), integrated with the
    semi-implicit (symplectic) Euler method: velocities first, then positions and
    angles from the new velocities. It is first order but conserves energy well and
    is stable at the 1 kHz default for this vehicle's dynamics.

    The ``n`` steps run in a compiled loop (numba) over vehicles and steps: written
    with numpy operations on ``(N,)`` columns, each step cost about 35 us of call
    overhead whatever N, which bounded a single vehicle to about 30 simulated seconds
    per wall-clock second of physics alone. Each vehicle's arithmetic is the same
    whether it is stepped alone or in a batch.
    """
    _integrate(state, np.ascontiguousarray(rotor_speeds, dtype=float), fleet.mixer, fleet.mass, fleet.inertia,
               fleet.gravity, float(dt), int(n), 0, len(state))  # fmt: skip


TRIG_LIMIT = 1.0e5
"""Largest ``|x|``, rad, for which :func:`sincos` uses its own reduction and
polynomials; beyond it (and for inf and NaN) it calls libm's ``sin`` and ``cos``."""

# fdlibm's (FreeBSD msun) reduction by pi/2 (e_rem_pio2.c, two rounds of Cody-Waite)
# and its kernels on [-pi/4, pi/4] (k_sin.c, k_cos.c, errors below 1 ulp).
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1, _PIO2_2, _PIO2_2T = 1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624879595063154e-21
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@numba.njit(inline="always", error_model="numpy")
def sincos(x: float) -> tuple[float, float, bool]:
    """``(sin x, cos x, ok)``: within a few units in the last place of libm's for
    ``|x| <= TRIG_LIMIT`` (``ok``), in straight-line arithmetic (no call, no branch, so
    that a loop over vehicles vectorises); otherwise ``ok`` is False and the caller takes
    libm's (the values returned are then those of 0)."""
    ok = abs(x) <= TRIG_LIMIT  # False for inf and NaN
    x = x if ok else 0.0
    fn = math.floor(x * _INV_PIO2 + 0.5)
    quadrant = int(fn) & 3
    t = x - fn * _PIO2_1  # exact
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    y = r - w  # x - fn pi/2, |y| <= pi/4
    z = y * y
    w = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    ks = y + z * y * (_S1 + z * rs)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    kc = w + (((1.0 - w) - hz) + z * rc)
    odd = (quadrant & 1) == 1
    s = kc if odd else ks
    c = ks if odd else kc
    s = -s if (quadrant & 2) == 2 else s
    c = -c if ((quadrant + 1) & 2) == 2 else c
    return s, c, ok


@numba.njit(inline="always", error_model="numpy")
def sin_cos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``: :func:`sincos`'s, libm's where it declines."""
    s, c, ok = sincos(x)
    if not ok:
        s, c = math.sin(x), math.cos(x)
    return s, c


_BLOCK = 32
"""Vehicles :func:`_integrate` steps together, their states in columns (a few kB)."""


@numba.njit(inline="always", error_model="numpy")
def _trig_block(nb, roll, pitch, yaw, sr, cr, sp, cp, sy, cy):
    """sin and cos of a block's Euler angles, libm's where :func:`sincos` declines."""
    bad = 0
    for j in range(nb):
        sr[j], cr[j], ok_r = sincos(roll[j])
        sp[j], cp[j], ok_p = sincos(pitch[j])
        sy[j], cy[j], ok_y = sincos(yaw[j])
        bad += 0 if (ok_r and ok_p and ok_y) else 1
    if bad:
        for j in range(nb):
            if not (abs(roll[j]) <= TRIG_LIMIT and abs(pitch[j]) <= TRIG_LIMIT and abs(yaw[j]) <= TRIG_LIMIT):
                sr[j], cr[j] = math.sin(roll[j]), math.cos(roll[j])
                sp[j], cp[j] = math.sin(pitch[j]), math.cos(pitch[j])
                sy[j], cy[j] = math.sin(yaw[j]), math.cos(yaw[j])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _integrate(state, rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi):
    """:func:`_integrate_in` with a scratch of its own."""
    _integrate_in(np.empty((COLUMNS, _BLOCK)), state, rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi)


COLUMNS = 29
"""Rows of :func:`_integrate_in`'s scratch ``(COLUMNS, 32)``."""


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _integrate_in(cols, state, rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi):
    """The loop of :func:`step`, vehicles ``lo`` to ``hi - 1``, in blocks of
    :data:`_BLOCK` whose states sit in columns for the steps, so that the compiler steps
    a block's vehicles side by side (SIMD) in each of the ``n`` steps. The thrust, N, and
    torques, N m, are ``A w^2``; the divisions by the mass and the moments of inertia
    are taken once per call (their reciprocals), and the Euler angles' sin and cos by
    :func:`sincos`. A vehicle's numbers do not depend on the others of its batch (nor on
    its place in it), and agree with numpy's evaluation of the same equations to about
    1e-15 relative (the tests hold them to 1e-12 over one control period)."""
    b = _BLOCK
    x, y, z, vx, vy, vz = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    roll, pitch, yaw, p, q, r = cols[6], cols[7], cols[8], cols[9], cols[10], cols[11]
    sr, cr, sp, cp, sy, cy = cols[12], cols[13], cols[14], cols[15], cols[16], cols[17]
    acc, grav, tx, ty, tz = cols[18], cols[19], cols[20], cols[21], cols[22]
    ijx, ijy, ijz, jzy, jxz, jyx = cols[23], cols[24], cols[25], cols[26], cols[27], cols[28]
    for start in range(lo, hi, b):
        nb = min(b, hi - start)
        for j in range(nb):
            i = start + j
            w0, w1 = rotor_speeds[i, 0] * rotor_speeds[i, 0], rotor_speeds[i, 1] * rotor_speeds[i, 1]
            w2, w3 = rotor_speeds[i, 2] * rotor_speeds[i, 2], rotor_speeds[i, 3] * rotor_speeds[i, 3]
            m = mixer[i]
            acc[j] = ((m[0, 0] * w0 + m[0, 2] * w2) + (m[0, 1] * w1 + m[0, 3] * w3)) / mass[i]
            tx[j] = (m[1, 0] * w0 + m[1, 2] * w2) + (m[1, 1] * w1 + m[1, 3] * w3)
            ty[j] = (m[2, 0] * w0 + m[2, 2] * w2) + (m[2, 1] * w1 + m[2, 3] * w3)
            tz[j] = (m[3, 0] * w0 + m[3, 2] * w2) + (m[3, 1] * w1 + m[3, 3] * w3)
            jx, jy, jz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
            ijx[j], ijy[j], ijz[j] = 1.0 / jx, 1.0 / jy, 1.0 / jz
            jzy[j], jxz[j], jyx[j] = jz - jy, jx - jz, jy - jx
            grav[j] = gravity[i]
            # The columns of S (numba compiles no class attributes): position, velocity,
            # Euler angles, body rates.
            x[j], y[j], z[j] = state[i, 0], state[i, 1], state[i, 2]
            vx[j], vy[j], vz[j] = state[i, 3], state[i, 4], state[i, 5]
            roll[j], pitch[j], yaw[j] = state[i, 6], state[i, 7], state[i, 8]
            p[j], q[j], r[j] = state[i, 9], state[i, 10], state[i, 11]
        for _ in range(n):
            _trig_block(nb, roll, pitch, yaw, sr, cr, sp, cp, sy, cy)
            for j in range(nb):
                a = acc[j]
                srj, crj, spj, cpj, syj, cyj = sr[j], cr[j], sp[j], cp[j], sy[j], cy[j]
                # v += (T/m R e_z - g e_z) dt, then x += v dt
                vxj = vx[j] + a * (cyj * spj * crj + syj * srj) * dt
                vyj = vy[j] + a * (syj * spj * crj - cyj * srj) * dt
                vzj = vz[j] + (a * (cpj * crj) - grav[j]) * dt
                vx[j], vy[j], vz[j] = vxj, vyj, vzj
                x[j] += vxj * dt
                y[j] += vyj * dt
                z[j] += vzj * dt
                # w += J^-1 (tau - w x J w) dt
                pj, qj, rj = p[j], q[j], r[j]
                pj, qj, rj = (
                    pj + (tx[j] - jzy[j] * qj * rj) * ijx[j] * dt,
                    qj + (ty[j] - jxz[j] * pj * rj) * ijy[j] * dt,
                    rj + (tz[j] - jyx[j] * pj * qj) * ijz[j] * dt,
                )
                p[j], q[j], r[j] = pj, qj, rj
                # Euler angles from the new body rates
                icp = 1.0 / cpj
                qs_rc = qj * srj + rj * crj
                roll[j] += (pj + qs_rc * (spj * icp)) * dt
                pitch[j] += (qj * crj - rj * srj) * dt
                yaw[j] += (qs_rc * icp) * dt
        for j in range(nb):
            i = start + j
            state[i, 0], state[i, 1], state[i, 2] = x[j], y[j], z[j]
            state[i, 3], state[i, 4], state[i, 5] = vx[j], vy[j], vz[j]
            state[i, 6], state[i, 7], state[i, 8] = roll[j], pitch[j], yaw[j]
            state[i, 9], state[i, 10], state[i, 11] = p[j], q[j], r[j]


integrate = _integrate_in
"""The compiled loop of :func:`step`, for other compiled loops to call: ``(scratch,
state, rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi)`` as :class:`Fleet`
holds them, for vehicles ``lo`` to ``hi - 1``, ``scratch`` an ``np.empty((COLUMNS,
32))`` the caller allocates once for many calls."""
