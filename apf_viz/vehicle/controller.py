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

from dataclasses import dataclass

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
    g = fleet.gravity
    a_xy = force / fleet.mass[:, None]
    a_v = g + gains.kp_z * (altitude - state[:, S.Z]) - gains.kd_z * state[:, S.VZ]
    a_v = np.minimum(np.maximum(a_v, 0.3 * g), 1.8 * g)  # np.clip, without its wrapper's cost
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

    yaw_err = -np.arctan2(sy, cy)  # wrapped to (-pi, pi]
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
