"""From the planner's force to four rotor speeds, vectorised over vehicles.

The planner's force becomes the desired horizontal acceleration, ``a = F_art / m``
(eqs (38)-(41)). An altitude hold adds the vertical acceleration, a tilt limit bounds
the horizontal part, and the desired thrust vector gives the thrust and the roll and
pitch to fly. A PD attitude law gives the torques, and the inverse of the mixer
(:meth:`apf_viz.vehicle.quadrotor.QuadrotorParams.mixer`) the rotor speeds. Where that asks a
rotor for more than it can give, the demands are met in order of priority (roll and
pitch, then the collective thrust, then yaw: see :func:`prioritised`), so that the
planner's demand can never cost the vehicle its attitude. Frames and state layout are
those of :mod:`apf_viz.vehicle.quadrotor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from apf_viz.checks import ParamError, check_numbers
from apf_viz.vehicle.quadrotor import Fleet, S

MAX_TILT_DEG = 60.0
"""Largest tilt limit a controller may have, deg.

A tilt limit is the largest tilt the controller commands; the vehicle flies a little
beyond it while its attitude settles. Two things bound it well below the 80 deg at
which a run counts as a flip (``sim.flip_tilt_deg``). To hold its altitude at a tilt
``a`` the rotors must give ``m g / cos a``: at 60 deg twice the weight, of the 2.28
times Corke's rotors give at full speed (at 64 deg they give no more than the weight,
and beyond it the vehicle sinks whatever it does). And the attitude needs room to
settle: the margin between the limit and the flip threshold is where it overshoots."""


@dataclass(frozen=True)
class ControllerParams:
    """Gains of the altitude hold and the attitude control, and the tilt limit."""

    max_tilt_deg: float = 35.0
    """Largest tilt the controller commands, deg, in ``(0, MAX_TILT_DEG]``: it bounds
    the horizontal acceleration at ``(g + a_z) tan(max_tilt)``, keeping the force's
    direction."""
    kp_z: float = 4.0
    """Altitude stiffness, 1/s^2 (desired vertical acceleration per metre of error)."""
    kd_z: float = 4.0
    """Altitude damping, 1/s."""
    kp_att: float = 100.0
    """Roll and pitch stiffness, 1/s^2 (angular acceleration per radian of error)."""
    kd_att: float = 16.0
    """Roll and pitch damping, 1/s."""
    kp_yaw: float = 16.0
    """Yaw stiffness, 1/s^2."""
    kd_yaw: float = 8.0
    """Yaw damping, 1/s."""

    def __post_init__(self) -> None:
        check_numbers(self)
        if not 0 < self.max_tilt_deg <= MAX_TILT_DEG:
            raise ParamError("max_tilt_deg", f"must be in (0, {MAX_TILT_DEG:g}] deg, got {self.max_tilt_deg!r}")


@dataclass(frozen=True)
class Gains:
    """:class:`ControllerParams` of N vehicles as arrays ``(N,)``."""

    tan_tilt: np.ndarray
    kp_z: np.ndarray
    kd_z: np.ndarray
    kp_att: np.ndarray
    kd_att: np.ndarray
    kp_yaw: np.ndarray
    kd_yaw: np.ndarray

    @staticmethod
    def of(params: list[ControllerParams]) -> Gains:
        return Gains(
            tan_tilt=np.tan(np.radians([p.max_tilt_deg for p in params])),
            kp_z=np.array([p.kp_z for p in params]),
            kd_z=np.array([p.kd_z for p in params]),
            kp_att=np.array([p.kp_att for p in params]),
            kd_att=np.array([p.kd_att for p in params]),
            kp_yaw=np.array([p.kp_yaw for p in params]),
            kd_yaw=np.array([p.kd_yaw for p in params]),
        )

    def take(self, index: np.ndarray) -> Gains:
        return Gains(**{k: v[index] for k, v in vars(self).items()})


def control(
    state: np.ndarray,
    force: np.ndarray,
    altitude: np.ndarray,
    fleet: Fleet,
    gains: Gains,
) -> np.ndarray:
    """Rotor speeds ``(N, 4)``, rad/s, that fly the planner's ``force`` ``(N, 2)``, N,
    at ``altitude`` ``(N,)``, m, with yaw held at zero.

    Desired acceleration: ``a_xy = F / m`` (eqs (38)-(41)) and
    ``a_z = kp_z (h - z) - kd_z vz``. The thrust vector ``m (a_xy, g + a_z)``, its
    horizontal part scaled down to the tilt limit, fixes the attitude: in the frame
    turned by the yaw psi, ``theta = atan2(a_x', g + a_z)`` and
    ``phi = atan2(-a_y', sqrt(a_x'^2 + (g + a_z)^2))``. The thrust
    ``T = m (g + a_z) / (cos phi cos theta)`` keeps the altitude while tilted. The
    torques are ``tau = J (kp (att_d - att) - kd w)``; the body rates stand in for the
    Euler rates, which they equal to first order at the small tilts flown here. The
    rotor speeds squared are ``A^-1 [T, tau]``; a vehicle for which that lies outside
    the rotors' range gets :func:`prioritised` speeds instead (the others' are exactly
    those).
    """
    n = len(state)
    w2, speeds, saturated = np.empty((n, 4)), np.empty((n, 4)), np.zeros(n, dtype=np.bool_)
    u = np.empty((n, 4))
    _control(state, np.ascontiguousarray(force, dtype=float), altitude, fleet.mass, fleet.gravity, fleet.inertia,
             fleet.mixer_inv, fleet.speed_min, fleet.speed_max, gains.tan_tilt, gains.kp_z, gains.kd_z, gains.kp_att,
             gains.kd_att, gains.kp_yaw, gains.kd_yaw, u, w2, speeds, saturated, 0, n)  # fmt: skip
    if saturated.any():
        lo, hi = (fleet.speed_min**2)[saturated, None], (fleet.speed_max**2)[saturated, None]
        fixed = prioritised(fleet.mixer_inv[saturated], u[saturated], lo[:, 0], hi[:, 0])
        speeds[saturated] = np.sqrt(np.minimum(np.maximum(fixed, lo), hi))
    return speeds


@numba.njit(inline="always")
def _maximum(a: float, b: float) -> float:  # numpy's maximum: NaN if either is NaN
    return a if (a >= b or a != a) else b


@numba.njit(inline="always")
def _minimum(a: float, b: float) -> float:  # numpy's minimum: NaN if either is NaN
    return a if (a <= b or a != a) else b


_Z, _VZ, _ROLL, _PITCH, _YAW, _P, _Q, _R = S.Z, S.VZ, S.ROLL, S.PITCH, S.YAW, S.P, S.Q, S.R
"""The state's columns the kernel reads, as module constants (numba reads no class
attributes)."""


@numba.njit(cache=True, nogil=True)
def _control(state, force, altitude, mass, gravity, inertia, mixer_inv, speed_min, speed_max, tan_tilt, kp_z, kd_z,
             kp_att, kd_att, kp_yaw, kd_yaw, u, w2, speeds, saturated, lo, hi):  # fmt: skip
    """The loop of :func:`control`, vehicle by vehicle, in the operations and the order
    numpy evaluates them (the tests hold the two to the bit): the demand ``u`` ``(N, 4)``
    (thrust, N; torques, N m), the rotor speeds squared ``w2`` it asks for, and the rotor
    speeds, rad/s, of the rows that are not ``saturated`` (those need :func:`prioritised`);
    vehicles ``lo`` to ``hi - 1``."""
    for i in range(lo, hi):
        g = gravity[i]
        ax0, ay0 = force[i, 0] / mass[i], force[i, 1] / mass[i]
        a_v = g + kp_z[i] * (altitude[i] - state[i, _Z]) - kd_z[i] * state[i, _VZ]
        a_v = _minimum(_maximum(a_v, 0.3 * g), 1.8 * g)
        a_norm = math.sqrt(ax0 * ax0 + ay0 * ay0)
        a_max = a_v * tan_tilt[i]
        scale = _minimum(1.0, a_max / _maximum(a_norm, 1e-12))
        ax0, ay0 = ax0 * scale, ay0 * scale
        roll, pitch, yaw = state[i, _ROLL], state[i, _PITCH], state[i, _YAW]
        cy, sy = math.cos(yaw), math.sin(yaw)
        ax = cy * ax0 + sy * ay0
        ay = -sy * ax0 + cy * ay0
        pitch_d = math.atan2(ax, a_v)
        roll_d = math.atan2(-ay, math.sqrt(ax * ax + a_v * a_v))
        tilt_cos = _maximum(math.cos(roll) * math.cos(pitch), 0.5)
        yaw_err = -math.atan2(sy, cy)  # wrapped to (-pi, pi]
        u[i, 0] = mass[i] * a_v / tilt_cos
        u[i, 1] = inertia[i, 0] * (kp_att[i] * (roll_d - roll) - kd_att[i] * state[i, _P])
        u[i, 2] = inertia[i, 1] * (kp_att[i] * (pitch_d - pitch) - kd_att[i] * state[i, _Q])
        u[i, 3] = inertia[i, 2] * (kp_yaw[i] * yaw_err - kd_yaw[i] * state[i, _R])
        w_lo, w_hi = speed_min[i] * speed_min[i], speed_max[i] * speed_max[i]
        out = False
        for k in range(4):  # the sum in the order numpy's einsum takes it (pairs 0+2 and 1+3)
            m = mixer_inv[i, k]
            w = (m[0] * u[i, 0] + m[2] * u[i, 2]) + (m[1] * u[i, 1] + m[3] * u[i, 3])
            w2[i, k] = w
            out |= (w < w_lo) | (w > w_hi)
        saturated[i] = out
        if not out:
            for k in range(4):
                speeds[i, k] = math.sqrt(_minimum(_maximum(w2[i, k], w_lo), w_hi))


def prioritised(mixer_inv: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rotor speeds squared ``(K, 4)``, (rad/s)^2, within ``[lo, hi]`` ``(K,)`` each,
    that give as much of the demand ``u = [T, tau_x, tau_y, tau_z]`` ``(K, 4)`` as the
    rotors can, in order of priority, for vehicles whose demand ``A^-1 u``
    (``mixer_inv`` ``(K, 4, 4)``) leaves that range.

    1. Roll and pitch torques: whole if some collective thrust leaves room for them,
       else scaled down together (their direction kept) to the most that fits. An
       attitude that is held keeps the tilt where the controller puts it; clipping
       each rotor alone, as a plain mixer does, can take the torque that stops a
       rotation (with the rotors of one diagonal at full speed and the other's stopped,
       it leaves nothing but yaw).
    2. The collective thrust: the one asked for, moved to the nearest that leaves room
       for the torques of 1 (the vehicle may sink or climb for a moment; it does not
       tip over).
    3. Yaw torque: what room is left (the rotors' drag gives little yaw authority, and
       yaw is only held at zero).
    """
    per_thrust = mixer_inv[:, :, 0]  # (rad/s)^2 per N, > 0: more thrust, every rotor faster
    att = mixer_inv[:, :, 1] * u[:, 1:2] + mixer_inv[:, :, 2] * u[:, 2:3]
    yaw = mixer_inv[:, :, 3] * u[:, 3:4]
    low, high = lo[:, None] / per_thrust, hi[:, None] / per_thrust  # in units of thrust, N
    a = att / per_thrust
    # 1. The largest share s <= 1 of the attitude torques for which some thrust fits every
    # rotor: max_i (low_i - s a_i) <= min_j (high_j - s a_j).
    spread = a[:, None, :] - a[:, :, None]  # [k, i, j] = a_j - a_i
    room = high[:, None, :] - low[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        limits = np.where(spread > 0, room / spread, np.inf)
    s = np.clip(limits.min(axis=(1, 2)), 0.0, 1.0)[:, None]
    # 2. The thrust nearest the one asked for within the range that leaves that room.
    t_min = (low - s * a).max(axis=1)
    t_max = np.maximum((high - s * a).min(axis=1), t_min)
    thrust = np.minimum(np.maximum(u[:, 0], t_min), t_max)
    w2 = per_thrust * thrust[:, None] + s * att
    # 3. Yaw: the largest share q <= 1 that keeps every rotor in range.
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(yaw > 0, (hi[:, None] - w2) / yaw, np.inf)
        down = np.where(yaw < 0, (lo[:, None] - w2) / yaw, np.inf)
    q = np.clip(np.minimum(up, down).min(axis=1), 0.0, 1.0)[:, None]
    return w2 + q * yaw


control_loop = _control
"""The compiled loop of :func:`control`, for other compiled loops to call."""
minimum = _minimum
"""numpy's ``minimum`` of two floats (NaN if either is NaN), for compiled loops."""
