"""A speed governor: the force a vehicle flies, limited so that it can always stop
before the obstacles it knows and the world's edge.

The planners that claim never to collide (``harmonic``, ``escape``) fly every force
through :func:`govern`, in every mode: ``escape``'s modified field too, whose repulsion
(up to hundreds of newtons beside a wall of touching discs, eqs (13)-(15)) would
otherwise throw the vehicle across a chamber faster than the field's range lets it
stop, the lag of the attitude loop feeding it energy at each bounce. The paper's four
planners fly their fields as published: a collision is their honest outcome.

For each known obstacle ``k`` the vehicle at ``p`` moving at ``v`` has the clearance
``h = |c_k - p| - r_k - R - margin`` (``R`` the airframe's half-size) and approaches it
at ``v_n = v . n`` along ``n = (c_k - p) / |c_k - p|``. Braking at ``b`` (``brake``,
m/s^2) stops it within ``h`` as long as ``v_n <= sqrt(2 b h)``. The barrier
``B = sqrt(2 b h) - v_n`` is kept non-negative (a control barrier function: Ames et
al. 2017): with ``dB/dt = -b v_n / sqrt(2 b h) - a . n + |v_t|^2 / |c_k - p|`` the
commanded acceleration ``a = F / m`` must satisfy::

    a . n <= gamma B - b v_n / sqrt(2 b h) + |v_t|^2 / |c_k - p|

so that on the boundary (``v_n = sqrt(2 b h)``) the vehicle brakes at ``b``. The
world's four edges are such constraints for the vehicle's centre (``out_of_bounds``
is the centre leaving the box), and the speed itself is held to the terminal speed of
the saturated attraction against the damping, ``k_a d_l / xi`` (eqs (6), (46)-(47)): a
vehicle is not to go faster than its own pull flies it, whatever a repulsion threw it
to. The acceleration is first held to what the tilt limit allows with its braking
(its part against the velocity: the damping, eq (6)) kept whole, so that a field far
stronger than the tilt allows loses its pull before its damping and the vehicle
settles where a field it can follow would have; it is then projected onto each
constraint in turn (a few cyclic passes), and held to the tilt again keeping the most
binding constraint's braking whole.
"""

from __future__ import annotations

import math

import numba
import numpy as np

GAMMA = 2.0
"""Rate at which a constraint's slack may be used up, 1/s: a few times slower than the
attitude loop settles (about 0.3 s), so the braking asked for is the braking flown."""
TILT_SHARE = 0.8
"""Share of the acceleration the tilt limit allows that the governor asks for at most
(the altitude hold and the attitude's settling use the rest)."""
PASSES = 4
"""Cyclic projections over the constraints."""


def govern(
    governed: np.ndarray,
    force: np.ndarray,
    xy: np.ndarray,
    velocity: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    known: np.ndarray,
    bounds: np.ndarray,
    *,
    mass: np.ndarray,
    body: np.ndarray,
    margin: np.ndarray,
    brake: np.ndarray,
    speed_cap: np.ndarray,
    a_cap: np.ndarray,
) -> np.ndarray:
    """The governed force, N ``(N, 2)``, for vehicles at ``xy`` (m) moving at
    ``velocity`` (m/s) that would fly ``force`` (N), each ``(N, 2)``: see the module.
    Rows not ``governed`` ``(N,)`` keep their force.

    Args:
        centres: obstacles' centres, m, ``(N, M, 2)``; ``radii`` their radii, m, ``(N, M)``.
        known: which obstacles count (sensed, and real), ``(N, M)`` bool.
        bounds: each world's box, ``(N, 4)``: xmin, xmax, ymin, ymax in m.
        mass: kg; body: the airframe's half-size, m; margin: clearance kept beyond it,
            m; brake: deceleration, m/s^2; speed_cap: top speed, m/s (inf: none);
            a_cap: the largest acceleration asked for, m/s^2; each ``(N,)``.
    """
    out = np.empty_like(force)
    _govern(governed, np.ascontiguousarray(force, dtype=float), np.ascontiguousarray(xy, dtype=float),
            np.ascontiguousarray(velocity, dtype=float), centres, radii, known, bounds, mass, body, margin, brake,
            speed_cap, a_cap, GAMMA, PASSES, out)  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _govern(governed, force, xy, vel, centres, radii, known, bounds, mass, body, margin, brake, speed_cap, a_cap, gamma,
            passes, out):  # fmt: skip
    n, m = radii.shape
    nx = np.empty(m + 5)
    ny = np.empty(m + 5)
    limit = np.empty(m + 5)
    for i in range(n):
        if not governed[i]:
            out[i, 0], out[i, 1] = force[i, 0], force[i, 1]
            continue
        ax, ay = force[i, 0] / mass[i], force[i, 1] / mass[i]
        px, py, vx, vy = xy[i, 0], xy[i, 1], vel[i, 0], vel[i, 1]
        b, cap = brake[i], a_cap[i]
        ax, ay = _within(ax, ay, vx, vy, cap)
        count = 0
        # Obstacles the vehicle knows: the barrier of each (see the module).
        for k in range(m):
            if not known[i, k]:
                continue
            dx, dy = centres[i, k, 0] - px, centres[i, k, 1] - py
            d = math.hypot(dx, dy)
            if d <= 1e-9:
                continue
            ux, uy = dx / d, dy / d
            vn = vx * ux + vy * uy
            h = d - radii[i, k] - body[i] - margin[i]
            vt2 = max(vx * vx + vy * vy - vn * vn, 0.0)
            c = _limit(h, vn, vt2 / d, b, gamma, cap)
            if c < cap:  # a constraint that can bind
                nx[count], ny[count], limit[count] = ux, uy, c
                count += 1
        # The world's edges, for the vehicle's centre.
        for e in range(4):
            ex = -1.0 if e == 0 else (1.0 if e == 1 else 0.0)
            ey = -1.0 if e == 2 else (1.0 if e == 3 else 0.0)
            room = (
                (px - bounds[i, 0])
                if e == 0
                else (bounds[i, 1] - px)
                if e == 1
                else ((py - bounds[i, 2]) if e == 2 else (bounds[i, 3] - py))
            )
            c = _limit(room - margin[i], vx * ex + vy * ey, 0.0, b, gamma, cap)
            if c < cap:
                nx[count], ny[count], limit[count] = ex, ey, c
                count += 1
        # The top speed, along the velocity.
        speed = math.hypot(vx, vy)
        if speed > 1e-9 and math.isfinite(speed_cap[i]):
            c = gamma * (speed_cap[i] - speed)
            if c < cap:
                nx[count], ny[count], limit[count] = vx / speed, vy / speed, c
                count += 1
        if count:
            for _ in range(passes):  # cyclic projection onto the half-planes a . n <= limit
                for j in range(count):
                    excess = ax * nx[j] + ay * ny[j] - limit[j]
                    if excess > 0:
                        ax -= excess * nx[j]
                        ay -= excess * ny[j]
            if math.hypot(ax, ay) > cap:  # keep the most binding constraint's braking whole, shorten the rest
                j = 0
                for q in range(1, count):
                    if limit[q] < limit[j]:
                        j = q
                ax, ay = _keeping(ax, ay, -nx[j], -ny[j], cap)
        out[i, 0], out[i, 1] = ax * mass[i], ay * mass[i]


@numba.njit(cache=True, nogil=True)
def _within(ax, ay, vx, vy, cap):
    """``(ax, ay)`` held to ``cap``, m/s^2, its braking (the part against the velocity
    ``(vx, vy)``) kept whole and the rest shortened: scaled down as a whole, a field far
    stronger than the tilt allows (beside a wall of discs) would keep its pull round the
    walls and lose its damping, and the vehicle would orbit at speed instead of settling."""
    if math.hypot(ax, ay) <= cap:
        return ax, ay
    speed = math.hypot(vx, vy)
    if speed > 1e-9:
        ux, uy = -vx / speed, -vy / speed
        if ax * ux + ay * uy > 0:
            return _keeping(ax, ay, ux, uy, cap)
    norm = math.hypot(ax, ay)
    return ax * cap / norm, ay * cap / norm


@numba.njit(cache=True, nogil=True)
def _keeping(ax, ay, ux, uy, cap):
    """``(ax, ay)`` (longer than ``cap``) held to ``cap`` with its part along the unit
    ``(ux, uy)`` kept (up to ``cap``) and the rest shortened."""
    along = ax * ux + ay * uy
    if abs(along) >= cap:
        return math.copysign(cap, along) * ux, math.copysign(cap, along) * uy
    rx, ry = ax - along * ux, ay - along * uy
    rest = math.hypot(rx, ry)
    scale = math.sqrt(cap * cap - along * along) / rest if rest > 0 else 0.0
    return along * ux + scale * rx, along * uy + scale * ry


@numba.njit(cache=True, nogil=True)
def _limit(h, vn, centripetal, b, gamma, cap):
    """The largest acceleration towards a constraint, m/s^2, at clearance ``h``, m,
    approached at ``vn``, m/s (see the module); ``-cap`` (brake as hard as allowed) at
    or inside it while still approaching."""
    u = math.sqrt(2.0 * b * max(h, 0.0))
    if u <= 1e-9:
        return -cap if vn > 0 else gamma * (-vn) + centripetal
    return max(gamma * (u - vn) - b * vn / u + centripetal, -cap)


govern_loop = _govern
"""The compiled loop of :func:`govern`, for other compiled loops to call: ``(governed,
force, xy, velocity, centres, radii, known, bounds, mass, body, margin, brake,
speed_cap, a_cap, gamma, passes, out)``, the governed force written to ``out``."""
