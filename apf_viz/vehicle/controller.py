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
from apf_viz.vehicle.quadrotor import TRIG_LIMIT, Fleet, S, sincos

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

# fdlibm's (FreeBSD msun, s_atan.c) arctangent: atan(t) = atan_hi[i] + atan_lo[i] +
# atan((t - c_i) / (1 + c_i t)) round the points c_i = 0.5, 1, 1.5, inf, and an odd
# polynomial of degree 23 on |t| < 7/16 (errors below 1 ulp).
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e00)  # fmt: skip
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)  # fmt: skip
_AT0, _AT1, _AT2 = 3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01
_AT3, _AT4, _AT5 = -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02
_AT6, _AT7, _AT8 = 6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02
_AT9, _AT10 = -3.65315727442169155270e-02, 1.62858201153657823623e-02


@numba.njit(inline="always", error_model="numpy")
def _atan_finite(t: float) -> float:
    """``atan(t)``, rad, for a finite ``t``: fdlibm's reduction and polynomial, its
    branches taken as selects (no branch, so that a loop over vehicles vectorises)."""
    at = abs(t)
    r0, r1, r2, r3 = at >= 0.4375, at >= 0.6875, at >= 1.1875, at >= 2.4375
    # (ca at - cb) / (cc + cd at): at, (2at - 1)/(2 + at), (at - 1)/(at + 1), (at - 1.5)/(1 + 1.5at), -1/at
    ca = 0.0 if r3 else (1.0 if r1 else (2.0 if r0 else 1.0))
    cb = 1.0 if r3 else (1.5 if r2 else (1.0 if r0 else 0.0))
    cc = 0.0 if r3 else (1.0 if r1 else (2.0 if r0 else 1.0))
    cd = 1.0 if r3 else (1.5 if r2 else (1.0 if r0 else 0.0))
    hi = _ATAN_HI[3] if r3 else (_ATAN_HI[2] if r2 else (_ATAN_HI[1] if r1 else (_ATAN_HI[0] if r0 else 0.0)))
    lo = _ATAN_LO[3] if r3 else (_ATAN_LO[2] if r2 else (_ATAN_LO[1] if r1 else (_ATAN_LO[0] if r0 else 0.0)))
    x = (ca * at - cb) / (cc + cd * at)
    z = x * x
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    a = hi - ((x * (s1 + s2) - lo) - x)
    return -a if t < 0 else a


@numba.njit(inline="always", error_model="numpy")
def _atan2_right(y: float, x: float) -> float:
    """``atan2(y, x)`` for ``x > 0``, rad, as ``atan(y / x)`` (fdlibm's atan2 in that
    half-plane): within an ulp or two of libm's; libm's where the ratio is not finite
    or ``x`` not positive."""
    t = y / x
    if not (abs(t) <= 1.0e300 and x > 0.0):
        return math.atan2(y, x)
    return _atan_finite(t)


_BLOCK = 32
"""Vehicles :func:`_control` takes together, column by column (SIMD)."""


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _control(state, force, altitude, mass, gravity, inertia, mixer_inv, speed_min, speed_max, tan_tilt, kp_z, kd_z,
             kp_att, kd_att, kp_yaw, kd_yaw, u, w2, speeds, saturated, lo, hi):  # fmt: skip
    """:func:`_control_in` with a scratch of its own."""
    _control_in(np.empty((COLUMNS, _BLOCK)), state, force, altitude, mass, gravity, inertia, mixer_inv, speed_min,
                speed_max, tan_tilt, kp_z, kd_z, kp_att, kd_att, kp_yaw, kd_yaw, u, w2, speeds, saturated, lo,
                hi)  # fmt: skip


COLUMNS = 8
"""Rows of :func:`_control_in`'s scratch ``(COLUMNS, 32)``."""


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _control_in(cols, state, force, altitude, mass, gravity, inertia, mixer_inv, speed_min, speed_max, tan_tilt, kp_z,
                kd_z, kp_att, kd_att, kp_yaw, kd_yaw, u, w2, speeds, saturated, lo, hi):  # fmt: skip
    """The loop of :func:`control`: the demand ``u`` ``(N, 4)`` (thrust, N; torques,
    N m), the rotor speeds squared ``w2`` it asks for, and the rotor speeds, rad/s, of
    the rows that are not ``saturated`` (those need :func:`prioritised`); vehicles ``lo``
    to ``hi - 1``, in blocks of :data:`_BLOCK` taken pass by pass (so that the vehicles
    of a block are computed side by side rather than one long chain of dependent
    operations after another). numpy's operations in its order, but for the division by
    the mass (one reciprocal), the sin and cos (:func:`apf_viz.vehicle.quadrotor.sincos`),
    the arctangents (:func:`_atan_finite`, fdlibm's) and the yaw wrapped by
    ``atan2(sin, cos)`` (the yaw itself when it lies in ``[-pi, pi]``); libm's where
    those decline (non-finite or huge arguments). The numbers agree with numpy's to
    about 1e-15 relative (the tests hold them to 1e-12), not to the bit, and a vehicle's
    do not depend on its batch."""
    b = _BLOCK
    a_v_, ax_, ay_, hyp_, tilt_, yaw_err_, pitch_d_, roll_d_ = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], \
        cols[6], cols[7]  # fmt: skip
    for start in range(lo, hi, b):
        nb = min(b, hi - start)
        declined = 0
        for j in range(nb):
            i = start + j
            g = gravity[i]
            inv_mass = 1.0 / mass[i]
            ax0, ay0 = force[i, 0] * inv_mass, force[i, 1] * inv_mass
            a_v = g + kp_z[i] * (altitude[i] - state[i, _Z]) - kd_z[i] * state[i, _VZ]
            a_v = _minimum(_maximum(a_v, 0.3 * g), 1.8 * g)
            a_norm = math.sqrt(ax0 * ax0 + ay0 * ay0)
            a_max = a_v * tan_tilt[i]
            scale = _minimum(1.0, a_max / _maximum(a_norm, 1e-12))
            ax0, ay0 = ax0 * scale, ay0 * scale
            roll, pitch, yaw = state[i, _ROLL], state[i, _PITCH], state[i, _YAW]
            sy, cy, ok_y = sincos(yaw)
            ax = cy * ax0 + sy * ay0
            ay = -sy * ax0 + cy * ay0
            hyp = math.sqrt(ax * ax + a_v * a_v)
            t_pitch, t_roll = ax / a_v, -ay / hyp
            ok = ok_y and abs(t_pitch) <= 1.0e300 and abs(t_roll) <= 1.0e300 and a_v > 0.0 and hyp > 0.0
            t_pitch, t_roll = (t_pitch, t_roll) if ok else (0.0, 0.0)
            cr, cp = sincos(roll)[1], sincos(pitch)[1]
            a_v_[j], ax_[j], ay_[j], hyp_[j] = a_v, ax, ay, hyp
            tilt_[j] = _maximum(cr * cp, 0.5)
            yaw_err_[j] = -yaw  # wrapped to (-pi, pi] where it lies there; atan2(sin, cos) below otherwise
            pitch_d_[j], roll_d_[j] = _atan_finite(t_pitch), _atan_finite(t_roll)
            ok = ok and abs(roll) <= TRIG_LIMIT and abs(pitch) <= TRIG_LIMIT and abs(yaw) <= math.pi
            declined += 0 if ok else 1
        if declined:  # libm's for what the fast paths decline
            for j in range(nb):
                i = start + j
                roll, pitch, yaw = state[i, _ROLL], state[i, _PITCH], state[i, _YAW]
                if not (abs(roll) <= TRIG_LIMIT and abs(pitch) <= TRIG_LIMIT and abs(yaw) <= TRIG_LIMIT):
                    tilt_[j] = _maximum(math.cos(roll) * math.cos(pitch), 0.5)
                if not abs(yaw) <= math.pi:
                    sy, cy = math.sin(yaw), math.cos(yaw)
                    yaw_err_[j] = -math.atan2(sy, cy)
                    if not abs(yaw) <= TRIG_LIMIT:
                        g = gravity[i]
                        inv_mass = 1.0 / mass[i]
                        ax0, ay0 = force[i, 0] * inv_mass, force[i, 1] * inv_mass
                        a_v = a_v_[j]
                        a_norm = math.sqrt(ax0 * ax0 + ay0 * ay0)
                        scale = _minimum(1.0, a_v * tan_tilt[i] / _maximum(a_norm, 1e-12))
                        ax0, ay0 = ax0 * scale, ay0 * scale
                        ax_[j], ay_[j] = cy * ax0 + sy * ay0, -sy * ax0 + cy * ay0
                        hyp_[j] = math.sqrt(ax_[j] * ax_[j] + a_v * a_v)
                pitch_d_[j] = _atan2_right(ax_[j], a_v_[j])
                roll_d_[j] = _atan2_right(-ay_[j], hyp_[j])
        for j in range(nb):
            i = start + j
            u0 = mass[i] * a_v_[j] / tilt_[j]
            u1 = inertia[i, 0] * (kp_att[i] * (roll_d_[j] - state[i, _ROLL]) - kd_att[i] * state[i, _P])
            u2 = inertia[i, 1] * (kp_att[i] * (pitch_d_[j] - state[i, _PITCH]) - kd_att[i] * state[i, _Q])
            u3 = inertia[i, 2] * (kp_yaw[i] * yaw_err_[j] - kd_yaw[i] * state[i, _R])
            u[i, 0], u[i, 1], u[i, 2], u[i, 3] = u0, u1, u2, u3
            w_lo, w_hi = speed_min[i] * speed_min[i], speed_max[i] * speed_max[i]
            out = False
            for k in range(4):  # the sum in the order numpy's einsum takes it (pairs 0+2 and 1+3)
                m = mixer_inv[i, k]
                w = (m[0] * u0 + m[2] * u2) + (m[1] * u1 + m[3] * u3)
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


control_loop = _control_in
"""The compiled loop of :func:`control`, for other compiled loops to call: a scratch
``np.empty((COLUMNS, 32))`` the caller allocates once for many calls, then
:func:`_control`'s arguments."""
minimum = _minimum
"""numpy's ``minimum`` of two floats (NaN if either is NaN), for compiled loops."""
