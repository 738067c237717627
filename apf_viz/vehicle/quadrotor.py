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


@numba.njit(cache=True, nogil=True)
def _integrate(state, rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi):
    """The loop of :func:`step`. The thrust, N, and torques, N m, are ``A w^2``, summed
    in the order numpy's ``einsum`` sums them (pairs 0 + 2 and 1 + 3), so that a
    vehicle's arithmetic is the same to the bit as in numpy. Vehicles ``lo`` to ``hi - 1``."""
    for i in range(lo, hi):
        w0, w1 = rotor_speeds[i, 0] * rotor_speeds[i, 0], rotor_speeds[i, 1] * rotor_speeds[i, 1]
        w2, w3 = rotor_speeds[i, 2] * rotor_speeds[i, 2], rotor_speeds[i, 3] * rotor_speeds[i, 3]
        m = mixer[i]
        thrust = (m[0, 0] * w0 + m[0, 2] * w2) + (m[0, 1] * w1 + m[0, 3] * w3)
        tx = (m[1, 0] * w0 + m[1, 2] * w2) + (m[1, 1] * w1 + m[1, 3] * w3)
        ty = (m[2, 0] * w0 + m[2, 2] * w2) + (m[2, 1] * w1 + m[2, 3] * w3)
        tz = (m[3, 0] * w0 + m[3, 2] * w2) + (m[3, 1] * w1 + m[3, 3] * w3)
        thrust_acc = thrust / mass[i]
        jx, jy, jz = inertia[i, 0], inertia[i, 1], inertia[i, 2]
        g = gravity[i]
        # The columns of S (numba compiles no class attributes): position, velocity,
        # Euler angles, body rates.
        x, y, z = state[i, 0], state[i, 1], state[i, 2]
        vx, vy, vz = state[i, 3], state[i, 4], state[i, 5]
        roll, pitch, yaw = state[i, 6], state[i, 7], state[i, 8]
        p, q, r = state[i, 9], state[i, 10], state[i, 11]
        for _ in range(n):
            sr, cr = math.sin(roll), math.cos(roll)
            sp, cp = math.sin(pitch), math.cos(pitch)
            sy, cy = math.sin(yaw), math.cos(yaw)
            # v += (T/m R e_z - g e_z) dt, then x += v dt
            vx += thrust_acc * (cy * sp * cr + sy * sr) * dt
            vy += thrust_acc * (sy * sp * cr - cy * sr) * dt
            vz += (thrust_acc * (cp * cr) - g) * dt
            x += vx * dt
            y += vy * dt
            z += vz * dt
            # w += J^-1 (tau - w x J w) dt
            p_dot = (tx - (jz - jy) * q * r) / jx
            q_dot = (ty - (jx - jz) * p * r) / jy
            r_dot = (tz - (jy - jx) * p * q) / jz
            p += p_dot * dt
            q += q_dot * dt
            r += r_dot * dt
            # Euler angles from the new body rates
            tp = sp / cp
            qs_rc = q * sr + r * cr
            roll += (p + qs_rc * tp) * dt
            pitch += (q * cr - r * sr) * dt
            yaw += (qs_rc / cp) * dt
        state[i, 0], state[i, 1], state[i, 2] = x, y, z
        state[i, 3], state[i, 4], state[i, 5] = vx, vy, vz
        state[i, 6], state[i, 7], state[i, 8] = roll, pitch, yaw
        state[i, 9], state[i, 10], state[i, 11] = p, q, r


integrate = _integrate
"""The compiled loop of :func:`step`, for other compiled loops to call: ``(state,
rotor_speeds, mixer, mass, inertia, gravity, dt, n, lo, hi)`` as :class:`Fleet` holds
them, for vehicles ``lo`` to ``hi - 1``."""
