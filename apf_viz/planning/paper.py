"""The paper's four planners (Khatib's APF, the modified APF, Zhu et al.'s baseline and
the proposed virtual obstacle), on the fields of :mod:`apf_viz.planning.fields`.

- ``khatib``: Khatib's APF, eqs (5)-(9).
- ``modified``: the paper's modified APF, eqs (10)-(17) and (44)-(53).
- ``zhu``: the Zhu et al. (2008) baseline as reconstructed here (see :func:`zhu_agents`).
- ``virtual``: the paper's proposed method, ``modified`` plus a virtual obstacle in
  every gap between neighbouring obstacles narrower than the robot's width (see
  :func:`virtual_discs`).

Each flies its field as it is: no per-vehicle state, no governor; a trap ends its run.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from apf_viz.checks import ParamError
from apf_viz.planning.model import VirtualDiscs
from apf_viz.planning.planner import MODIFIED_USES, FieldPlanner, PlannerParams, register

MAX_DISCS = 40_000
"""Most discs in one vehicle's field: real obstacles and virtual ones (the paper's discs
or Zhu et al.'s agents) together. The field is evaluated on every disc each control
period (a compiled loop, :func:`field_sums`), and so is the stall test's descent
(:func:`potentials`), so the cost of a field grows with its discs, and its memory with
the discs times the vehicles of a batch (a few MB a vehicle at this limit). A planner
whose discs would exceed it is refused (:class:`~apf_viz.checks.ParamError`, the
outcome ``refused``) before anything is flown. Neighbouring pairs only
(:func:`close_pairs`) keep the paper's discs below three per obstacle."""


class TooManyPairs(ValueError):
    """More close pairs than a caller's :attr:`limit`."""

    def __init__(self, limit: int):
        self.limit = limit
        super().__init__(f"more than {limit:,} close pairs")

    def __reduce__(self):  # pickled as its own arguments (a worker's error reaches the parent as itself)
        return (type(self), (self.limit,))


def close_pairs(
    obstacles: np.ndarray, width: float, *, open_only: bool = False, limit: int | None = None
) -> np.ndarray:
    """Pairs ``(i, j)``, ``i < j``, of *neighbouring* obstacles whose gap (distance
    between their surfaces, m) is narrower than ``width``, m (and, if ``open_only``,
    greater than 0: bodies that touch or overlap leave no gap). ``obstacles`` is
    ``(M, 3)``: x, y, radius in m. Returns shape ``(P, 2)``, sorted by ``i`` then ``j``.

    The paper closes the gap *between two obstacles*; a gap with another obstacle in it
    is two gaps, not one. So the candidates are the neighbouring pairs only
    (:func:`neighbour_pairs`: the edges of the Delaunay triangulation of the centres,
    less those whose gap another obstacle crosses), and each one's gap,
    ``hypot(x_i - x_j, y_i - y_j) - r_i - r_j``, is tested exactly. A triangulation has
    fewer than three edges per point, so the pairs grow with the obstacles, not with
    their square: a wall of touching discs closes each joint once, where every pair
    within ``width`` of one another would have closed it hundreds of times. Two
    obstacles (the paper's experiments) are one pair. Raises :class:`TooManyPairs`
    when more than ``limit`` pairs are found."""
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    i, j = neighbour_pairs(obstacles).T
    gap = np.hypot(*(obstacles[i, :2] - obstacles[j, :2]).T) - obstacles[i, 2] - obstacles[j, 2]
    keep = (gap < width) & (gap > 0) if open_only else gap < width
    if limit is not None and int(np.count_nonzero(keep)) > limit:
        raise TooManyPairs(limit)
    return np.stack([i[keep], j[keep]], axis=1)


def neighbour_pairs(obstacles: np.ndarray) -> np.ndarray:
    """The pairs ``(i, j)``, ``i < j``, of obstacles (``(M, 3)``: x, y, radius in m)
    that are neighbours: joined by an edge of the Delaunay triangulation of their
    centres (:class:`scipy.spatial.Delaunay`; centres on one line: each to the next
    along it), and with no third obstacle crossing the segment between their two
    surfaces. Shape ``(P, 2)``, sorted by ``i`` then ``j``; ``P < 3 M``. Coincident
    centres (the loader refuses them) count once."""
    m = len(obstacles)
    if m < 2:
        return np.zeros((0, 2), dtype=np.intp)
    xy = obstacles[:, :2]
    if m == 2:
        edges = np.array([[0, 1]], dtype=np.intp)
    else:
        from scipy.spatial import Delaunay, QhullError  # imported here: a run of a few obstacles never needs it

        try:
            simplices = Delaunay(xy).simplices
            edges = np.concatenate([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [0, 2]]])
        except QhullError:  # every centre on one line (or all but coincident): neighbours along it
            along = xy - xy.mean(axis=0)
            direction = np.linalg.svd(along, full_matrices=False)[2][0]
            order = np.argsort(along @ direction, kind="stable")
            edges = np.stack([order[:-1], order[1:]], axis=1)
        edges = np.sort(edges, axis=1).astype(np.intp)
        codes = np.unique(edges[:, 0] * m + edges[:, 1])  # each pair once, in order of i then j
        edges = np.stack([codes // m, codes % m], axis=1)
    return edges[~_crossed(obstacles, edges)]


def _crossed(obstacles: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """For each pair of ``edges``, does a third obstacle reach the segment between the
    pair's two surfaces (the gap itself)? ``(P,)`` bool. Every obstacle is tried against
    every pair in a compiled loop while they are few (:data:`CROSS_ALL_PAIRS`); past
    that, only those a k-d tree finds within reach of the gap's midpoint."""
    if len(edges) == 0 or len(obstacles) < 3:
        return np.zeros(len(edges), dtype=bool)
    if len(edges) * len(obstacles) <= CROSS_ALL_PAIRS:
        return _crossed_all(np.ascontiguousarray(obstacles, dtype=float), np.ascontiguousarray(edges, dtype=np.intp))
    return _crossed_near(obstacles, edges)


CROSS_ALL_PAIRS = 200_000
"""Up to this many (pair, obstacle) tests, :func:`_crossed` tries them all (some 60 us
for 50 obstacles' 137 pairs, where the tree took 320 us); 500 obstacles' 1,500 pairs are 750,000."""


@numba.njit(cache=True, nogil=True)
def _crossed_all(obstacles, edges):
    """:func:`_crossed` by every obstacle against every pair, in the operations of
    :func:`_crossed_near`, and within the same reach of the gap's midpoint (half the
    gap and the largest radius: the same answers, where the segment between two
    overlapping discs' surfaces reaches beyond it)."""
    out = np.zeros(len(edges), dtype=np.bool_)
    top = obstacles[:, 2].max()
    for e in range(len(edges)):
        i, j = edges[e, 0], edges[e, 1]
        ax, ay = obstacles[j, 0] - obstacles[i, 0], obstacles[j, 1] - obstacles[i, 1]
        length = math.hypot(ax, ay)
        ux, uy = ax / max(length, 1e-12), ay / max(length, 1e-12)
        px, py = obstacles[i, 0] + ux * obstacles[i, 2], obstacles[i, 1] + uy * obstacles[i, 2]
        qx, qy = obstacles[j, 0] - ux * obstacles[j, 2], obstacles[j, 1] - uy * obstacles[j, 2]
        dx, dy = qx - px, qy - py
        dd = max(dx * dx + dy * dy, 1e-24)
        mx, my = 0.5 * (px + qx), 0.5 * (py + qy)
        reach = 0.5 * max(length - obstacles[i, 2] - obstacles[j, 2], 0.0) + top + 1e-9
        for k in range(len(obstacles)):
            if k == i or k == j or math.hypot(obstacles[k, 0] - mx, obstacles[k, 1] - my) > reach:
                continue
            t = min(max(((obstacles[k, 0] - px) * dx + (obstacles[k, 1] - py) * dy) / dd, 0.0), 1.0)
            if math.hypot(obstacles[k, 0] - (px + t * dx), obstacles[k, 1] - (py + t * dy)) < obstacles[k, 2]:
                out[e] = True
                break
    return out


def _crossed_near(obstacles: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """:func:`_crossed` for many: only the obstacles a k-d tree finds within reach of
    each gap's midpoint are tried."""
    from scipy.spatial import KDTree

    a, b = obstacles[edges[:, 0]], obstacles[edges[:, 1]]
    axis = b[:, :2] - a[:, :2]
    length = np.hypot(*axis.T)
    unit = axis / np.maximum(length, 1e-12)[:, None]
    p = a[:, :2] + unit * a[:, 2:3]  # the gap's ends on the two surfaces
    q = b[:, :2] - unit * b[:, 2:3]
    gap = np.maximum(length - a[:, 2] - b[:, 2], 0.0)
    mid = 0.5 * (p + q)
    reach = 0.5 * gap + float(obstacles[:, 2].max()) + 1e-9
    near = KDTree(obstacles[:, :2]).query_ball_point(mid, reach)
    counts = np.fromiter((len(n) for n in near), dtype=np.intp, count=len(near))
    rows = np.repeat(np.arange(len(edges)), counts)
    ks = np.fromiter((k for n in near for k in n), dtype=np.intp, count=int(counts.sum()))
    other = (ks != edges[rows, 0]) & (ks != edges[rows, 1])
    rows, ks = rows[other], ks[other]
    # Distance from each other centre to its pair's gap segment p-q.
    d = q[rows] - p[rows]
    t = np.clip(np.einsum("ij,ij->i", obstacles[ks, :2] - p[rows], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-24),
                0.0, 1.0)  # fmt: skip
    closest = p[rows] + t[:, None] * d
    hit = np.hypot(*(obstacles[ks, :2] - closest).T) < obstacles[ks, 2]
    out = np.zeros(len(edges), dtype=bool)
    out[rows[hit]] = True
    return out


def virtual_discs(obstacles: np.ndarray, params: PlannerParams) -> VirtualDiscs:
    """The paper's virtual obstacles (Section IV, Fig. 3): for every pair of obstacles
    whose gap is narrower than the robot's width, a disc centred on the pair's midpoint
    with a diameter equal to their distance.

    The disc repels with the same law and gains as a real obstacle (eqs (22), (25),
    (28), (31)), measured from its rim: as a disc it turns the local minimum into a
    saddle the vehicle slides off (README, "Reading the paper"), where a point repulsor at the
    midpoint would only move the minimum back.

    Raises :class:`~apf_viz.checks.ParamError` (key ``robot_width``) if the discs would
    be more than :data:`MAX_DISCS`, obstacles included."""
    m = len(obstacles)
    try:
        pairs = close_pairs(obstacles, params.robot_width, limit=MAX_DISCS - m)
    except TooManyPairs as e:
        raise ParamError(
            "robot_width",
            f"{params.robot_width:g} m closes more than {e.limit:,} gaps between these {m:,} obstacles: more discs"
            f" than the {MAX_DISCS:,} a field may hold",
        ) from None
    a, b = obstacles[pairs[:, 0], :2], obstacles[pairs[:, 1], :2]
    return VirtualDiscs(0.5 * (a + b), 0.5 * np.hypot(*(b - a).T), pairs)


def zhu_agents(obstacles: np.ndarray, params: PlannerParams) -> VirtualDiscs:
    """The Zhu et al. (2008) baseline, reconstructed: the paper cites a virtual obstacle
    "formed by several internal agents" that closes the gap of Fig. 7 but not that of
    Fig. 8, and gives no formulas (README, "Reading the paper").

    Reconstruction: a chain of ``zhu_agents`` agents, discs of at most
    ``zhu_agent_radius``, links the two obstacles of a pair when it can span the gap
    between their surfaces, ``0 < gap < 2 n r`` (obstacles that touch need no chain).
    The agents then tile the gap (each of radius ``gap / 2n``, centred along the
    segment) and repel like obstacles (the
    modified law, measured from their rims), so the pair becomes one barrier the
    vehicle goes round, as with the paper's disc. A wider gap the chain cannot span
    stays open: that is the weak spot, and the local minimum of the two obstacles
    remains. The agents' span is fixed where the paper's disc grows with the gap,
    which is the difference the paper's Figs. 7 and 8 show. The defaults (2 agents of
    up to 3.4 m) span 13.6 m: the gap of Fig. 7 (13 m between surfaces) but not that of
    Fig. 8 (15 m). Spread evenly with holes instead (tried: 3 agents of 3 m), agents
    leave holes too small to trap the vehicle: it stops at Fig. 8 only in a limit cycle
    at the jump of the repulsion at ``d_o``, and from a start 2 m off the axis it
    reaches the goal, so the published outcome would not survive an off-axis start.

    Raises :class:`~apf_viz.checks.ParamError` (key ``zhu_agents``) if the agents would
    be more than :data:`MAX_DISCS`, obstacles included.
    """
    n, r = params.zhu_agents, params.zhu_agent_radius
    m = len(obstacles)
    if n == 0 or m < 2:
        return VirtualDiscs.empty()
    try:
        pairs = close_pairs(obstacles, 2 * n * r, open_only=True, limit=max(MAX_DISCS - m, 0) // n)
    except TooManyPairs as e:
        raise ParamError(
            "zhu_agents",
            f"{n} agents of up to {r:g} m span more than {e.limit:,} gaps between these {m:,} obstacles: more"
            f" discs than the {MAX_DISCS:,} a field may hold",
        ) from None
    if len(pairs) == 0:
        return VirtualDiscs.empty()
    a, b = obstacles[pairs[:, 0]], obstacles[pairs[:, 1]]
    axis = b[:, :2] - a[:, :2]
    distance = np.hypot(*axis.T)
    gap = distance - a[:, 2] - b[:, 2]
    open_ = gap > 0
    pairs, a, axis, distance, gap = pairs[open_], a[open_], axis[open_], distance[open_], gap[open_]
    axis = axis / distance[:, None]
    t = (2 * np.arange(n) + 1) / (2 * n)  # agent centres along the gap, as fractions
    along = a[:, 2][:, None] + gap[:, None] * t[None, :]
    centres = a[:, None, :2] + along[..., None] * axis[:, None, :]
    radii = np.repeat(gap / (2 * n), n)
    return VirtualDiscs(centres.reshape(-1, 2), radii, np.repeat(pairs, n, axis=0))


KHATIB = register(FieldPlanner(
    "khatib", "Khatib's APF, eqs (5)-(9)", (255, 0, 120), ("k_a", "eta", "d_o", "damping", "sensing_range"),
    PlannerParams(k_a=0.15, d_l=math.inf), khatib_repulsion=True,
))  # fmt: skip
MODIFIED = register(FieldPlanner(
    "modified", "Modified APF, eqs (10)-(17), (44)-(53)", (110, 60, 20), MODIFIED_USES, PlannerParams(),
))  # fmt: skip
ZHU = register(FieldPlanner(
    "zhu", "Zhu et al. (2008), internal agents", (0, 150, 150), MODIFIED_USES + ("zhu_agents", "zhu_agent_radius"),
    PlannerParams(), virtual=zhu_agents, discs="Zhu's agents",
))  # fmt: skip
VIRTUAL = register(FieldPlanner(
    "virtual", "Modified APF with virtual obstacles (proposed)", (255, 0, 225), MODIFIED_USES + ("robot_width",),
    PlannerParams(), virtual=virtual_discs, discs="virtual discs",
))  # fmt: skip
