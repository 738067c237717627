"""Potentials and forces of the artificial potential field, vectorised.

Every function here evaluates on arrays of points of shape ``(..., 2)`` (metres) and
broadcasts its parameters, so the same code serves one vehicle, a batch of vehicles,
the force arrows and a potential surface of a quarter of a million points.

Units: positions and distances in m, potentials in J (= N m), forces in N.

The paper is "Avoiding Local Minima for Path Planning Quadrotor Based on Modified
Potential Field" (2018); equation numbers below are the paper's. Where the text has
typos the reading here is this one (the README's "Reading the paper" gives the why):
the activation condition of eqs. 20-31 and 50-53 (``x_t <= d_o``) is ``rho <= d_o``,
the distance to that obstacle; eq. 17 is read like eq. 16 (without its absolute
values); eqs. 46-47 are one equation whose sign is restored, the gradient of the
conic-quadratic potential of eqs. 44-45 taken on the norm, not per axis; eq. 18 is
the magnitude ``sqrt(F_x^2 + F_y^2)`` and eq. 19 its heading.
"""

from __future__ import annotations

import numpy as np

RHO_MIN = 0.1
"""Distance from a surface, m, below which a repulsion stops growing: inside it the
potential is flat at its value at ``RHO_MIN`` and the force is zero. This keeps the
field finite inside bodies and inside virtual obstacles (a vehicle that is already
inside a virtual obstacle when it forms is not thrown out of it)."""


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def attraction(
    points: np.ndarray, goal: np.ndarray, k_a: np.ndarray | float, d_l: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Conic-quadratic attraction to the goal.

    Within ``d_l`` of the goal (d = |p - p_goal|)::

        U = 1/2 k_a d^2,             F = -k_a (p - p_goal)                 eqs (10)-(12)

    and beyond it the force saturates at the constant magnitude ``k_a d_l``::

        U = k_a d_l (d - d_l / 2),   F = -k_a d_l (p - p_goal) / d         eqs (44)-(47)

    read on the norm, not per axis, with the sign of eq (11) (README, "Reading the paper"). The
    constant ``-k_a d_l^2 / 2`` makes U continuous at ``d_l``; eq (44) omits it, which
    changes no force. ``d_l = inf`` gives Khatib's unsaturated attraction, eq (5).

    Args:
        points: positions, m, shape ``(..., 2)``.
        goal: goal position, m, broadcastable to ``points``.
        k_a: attraction gain, N/m, broadcastable to ``points.shape[:-1]``.
        d_l: saturation distance, m, likewise.

    Returns:
        ``(U, F)``: potential, J, shape ``points.shape[:-1]``; force, N, shape of points.
    """
    e = points - goal
    d = _norm(e)
    inside, d_sat, potential = _attraction_law(d, k_a, d_l)
    scale = np.where(inside, k_a, k_a * d_sat / np.maximum(d, 1e-12))
    return potential, -scale[..., None] * e


def attraction_potential(d: np.ndarray, k_a: np.ndarray | float, d_l: np.ndarray | float) -> np.ndarray:
    """The potential of :func:`attraction` alone, J, from the distances ``d``, m, of
    points to the goal (any shape)."""
    return _attraction_law(d, k_a, d_l)[2]


def _attraction_law(d, k_a, d_l):
    """Inside ``d_l``, the distance saturated at ``d_l``, and the potential of
    :func:`attraction` from the distances to the goal."""
    inside = d <= d_l
    d_sat = np.where(inside, d, d_l)
    potential = np.where(inside, 0.5 * k_a * d * d, k_a * d_sat * (d - 0.5 * d_sat))
    return inside, d_sat, potential


def offsets(points: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """From disc centres to points: ``(p - c, |p - c|)``, m, shapes ``(..., M, 2)`` and
    ``(..., M)`` for points ``(..., 2)`` and centres ``(..., M, 2)``."""
    diff = points[..., None, :] - centres
    return diff, _norm(diff)


def repulsion(
    points: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    active: np.ndarray,
    quadratic: np.ndarray | float,
    linear: np.ndarray | float,
    d_o: np.ndarray | float,
    *,
    offset: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Repulsion of discs, one term per disc.

    ``rho`` is the distance from the point to the disc's surface, ``|p - c| - r`` (the
    paper's "closest distance between the robot and the obstacle"). With
    ``u = 1/rho - 1/d_o`` and for ``rho <= d_o`` the potential and force are::

        U = 1/2 a u^2 + b u,     F = (a u + b) / rho^2 * (p - c) / |p - c|

    and both vanish beyond ``d_o``. Two laws are cases of this one:

    - Khatib, eqs (7)-(8): ``a = eta``, ``b = 0``, ``d_o = rho_0``.
    - The paper's modified repulsion, eqs (13)-(15) and (50)-(53), with the activation
      condition read as ``rho <= d_o`` (README, "Reading the paper"): ``a = 0``, ``b = K_r``. The
      potential is ``K_r / rho`` shifted by ``-K_r / d_o`` so it is continuous at
      ``d_o``; eq (50) omits the shift, which changes no force. The force keeps the
      paper's jump from ``K_r / d_o^2`` to 0 at ``d_o``.

    A point obstacle is a disc of radius 0. Below ``RHO_MIN`` (and so inside the disc)
    the potential is flat and the force zero.

    Args:
        points: positions, m, shape ``(..., 2)``.
        centres: disc centres, m, shape ``(..., M, 2)``.
        radii: disc radii, m, shape ``(..., M)``.
        active: which discs count, bool, shape ``(..., M)``.
        quadratic: ``a``, J m^2 (N m^3), broadcastable to ``points.shape[:-1]``.
        linear: ``b``, J m (N m^2), likewise.
        d_o: range, m, likewise.
        offset: :func:`offsets` of ``points`` and ``centres``, if the caller has them.

    Returns:
        ``(U, F)``: potential of each disc, J, shape ``(..., M)``; force of each disc,
        N, shape ``(..., M, 2)`` (laid out disc by disc in memory, see :func:`_disc_major`).
    """
    a = np.asarray(quadratic, dtype=float)[..., None]
    b = np.asarray(linear, dtype=float)[..., None]
    d_o = np.asarray(d_o, dtype=float)[..., None]
    diff, dist = offsets(points, centres) if offset is None else offset
    rho, rho_c, u, in_range, potential = _repulsion_law(dist, radii, active, a, b, d_o)
    magnitude = np.where(in_range & (rho > RHO_MIN), (a * u + b) / (rho_c * rho_c), 0.0)
    scale = magnitude / np.maximum(dist, 1e-12)
    shape = diff.shape if scale.shape == diff.shape[:-1] else np.broadcast_shapes(scale.shape, diff.shape[:-1]) + (2,)
    force = _disc_major(shape)
    np.multiply(scale[..., None], diff, out=force)
    return potential, force


def _disc_major(shape: tuple[int, ...]) -> np.ndarray:
    """An empty array of ``shape`` ``S + (M, 2)`` laid out in memory as ``(M,) + S + (2,)``:
    summed over the discs (axis -2), it adds whole contiguous ``S + (2,)`` blocks, 30
    times faster for 1024 vehicles and 55 discs than a C-ordered array, where numpy adds
    pairs of numbers, and in the same order (one disc after another)."""
    n = len(shape)
    return np.empty((shape[-2],) + shape[:-2] + shape[-1:]).transpose(tuple(range(1, n - 1)) + (0, n - 1))


def repulsion_potential(
    dist: np.ndarray, radius: np.ndarray | float, quadratic: float, linear: float, d_o: float
) -> np.ndarray:
    """The potential of :func:`repulsion` alone, J, from the distances ``dist``, m, of
    points to a disc's centre (any shape), for a disc of ``radius``, m, that counts."""
    return _repulsion_law(dist, radius, True, quadratic, linear, d_o)[4]


def _repulsion_law(dist, radii, active, a, b, d_o):
    """``rho``, ``rho`` clamped at ``RHO_MIN``, ``u``, in range, potential: the law of
    :func:`repulsion` from distances to centres."""
    rho = dist - radii
    in_range = active & (rho <= d_o)
    rho_c = np.maximum(rho, RHO_MIN)
    u = 1.0 / rho_c - 1.0 / d_o
    potential = np.where(in_range, (0.5 * a * u + b) * u, 0.0)
    return rho, rho_c, u, in_range, potential
