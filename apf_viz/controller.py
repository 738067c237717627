"""From the planner's force to four rotor speeds, vectorised over vehicles.

The planner's force becomes the desired horizontal acceleration, ``a = F_art / m``
(eqs (38)-(41)). An altitude hold adds the vertical acceleration, a tilt limit bounds
the horizontal part, and the desired thrust vector gives the thrust and the roll and
pitch to fly. A PD attitude law gives the torques, and the inverse of the mixer
(:meth:`apf_viz.quadrotor.QuadrotorParams.mixer`) the rotor speeds, clipped to their
limits. Frames and state layout are those of :mod:`apf_viz.quadrotor`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apf_viz.checks import ParamError, check_numbers
from apf_viz.quadrotor import Fleet, S


@dataclass(frozen=True)
class ControllerParams:
    """Gains of the altitude hold and the attitude control, and the tilt limit."""

    max_tilt_deg: float = 35.0
    """Largest tilt the controller commands, deg: it bounds the horizontal acceleration
    at ``(g + a_z) tan(max_tilt)``, keeping the force's direction."""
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
        if not 0 < self.max_tilt_deg < 80:
            raise ParamError("max_tilt_deg", f"must be in (0, 80), got {self.max_tilt_deg!r}")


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
    Euler rates, which they equal to first order at the small tilts flown here.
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
    w2 = np.minimum(np.maximum(w2, (fleet.speed_min**2)[:, None]), (fleet.speed_max**2)[:, None])
    return np.sqrt(w2)
