"""The four named planners, built on the fields of :mod:`apf_viz.fields`.

A planner turns a scene's obstacles, its goal and a set of gains into a
:class:`FieldModel`: arrays over vehicles that :func:`evaluate` reads to give the
potential and the force, broken down by source, at any array of points. Vehicles
flying different planners stack into one model (obstacle lists padded), so a batch of
them is evaluated in one call.

- ``khatib``: Khatib's APF, eqs (5)-(9).
- ``modified``: the paper's modified APF, eqs (10)-(17) and (44)-(53).
- ``zhu``: the Zhu et al. (2008) baseline as reconstructed here (see :func:`zhu_agents`).
- ``virtual``: the paper's proposed method, ``modified`` plus a virtual obstacle in
  every gap narrower than the robot's width (see :func:`virtual_discs`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from apf_viz import fields
from apf_viz.checks import ParamError, check_numbers

MAX_ZHU_AGENTS = 100
"""Most internal agents in one of Zhu et al.'s chains (each agent is a disc of the
field; the paper's figures need 2)."""


@dataclass(frozen=True)
class PlannerParams:
    """Gains and ranges of a planner. Each planner reads the fields it lists in
    :attr:`Planner.uses` and has its own defaults (:data:`PLANNERS`)."""

    k_a: float = 1.0
    """Attraction gain, N/m: K_a of eqs (10)-(12), k_a of eq (5)."""
    d_l: float = 10.0
    """Distance from the goal beyond which the attraction saturates at ``k_a d_l``, m
    (eqs (44)-(47)). ``inf`` never saturates (Khatib)."""
    k_r: float = 900.0
    """Repulsion gain K_r of eq (13), N m^2 (``modified``, ``zhu``, ``virtual``)."""
    eta: float = 17500.0
    """Repulsion gain eta of Khatib's eq (7), N m^3 (``khatib``)."""
    d_o: float = 15.0
    """Range of the repulsion, measured from an obstacle's surface, m: d_o of
    eqs (50)-(53), rho_0 of eq (7)."""
    damping: float = 2.0
    """Velocity damping xi, N s/m: the ``-xi xdot`` of eq (6), in every planner."""
    sensing_range: float = 25.0
    """An obstacle counts once its surface comes this close to the vehicle, m, and
    stays known after (the area is unknown in advance)."""
    robot_width: float = 16.0
    """Gaps between obstacle surfaces narrower than this are closed, m (``virtual``).
    Not the airframe's width (0.96 m) but the narrowest gap the planner flies through:
    16 m closes the gaps of Figs. 7 and 8 (13 and 15 m between surfaces) and not that
    of Fig. 9 (17 m), as in the paper."""
    zhu_agents: int = 2
    """Number of internal agents in Zhu et al.'s chain (``zhu``)."""
    zhu_agent_radius: float = 3.4
    """Largest radius of an internal agent, m (``zhu``): the chain spans gaps up to
    ``2 zhu_agents zhu_agent_radius``."""
    nav_cell: float = 0.5
    """Spacing of the grid the navigation fields are computed on, m (``harmonic``,
    ``escape``)."""
    nav_margin: float = 0.2
    """Room beyond the airframe's half-size by which the obstacles are inflated on that
    grid, m: the governor's ``stop_margin``, so that a route leads only through passages
    the governor lets the vehicle fly; at most the sweep's solvability margin (0.5 m)
    less half a cell, so that a passage the sweep calls solvable (0.96 m + 2 x 0.5 m
    between surfaces) keeps a free band at least a cell wide on the grid."""
    nav_keep_off: float = 1.5
    """Where there is room, the escape's route keeps this far from the inflated
    obstacles, m (nearer costs more) (``escape``)."""
    leave_margin: float = 1.0
    """The escape hands back to the modified field once the vehicle is this much nearer
    the goal than where it was trapped, m (``escape``)."""
    brake: float = 1.0
    """The deceleration the speed governor keeps in hand, m/s^2: the vehicle approaches
    each obstacle it knows no faster than it could stop at ``brake`` short of it
    (:mod:`apf_viz.governor`; ``harmonic``, ``escape``), a fifth of what the tilt limit
    allows, so that the braking asked for is the braking flown."""
    edge_guard: float = 5.0
    """Nearer the world's edge than this, m, heading out, the vehicle is trapped at the
    edge and escapes by its map (``escape``): the modified field's pull past the goal
    carries the vehicle about 5 m at its top speed."""
    patience: float = 12.0
    """On the modified field, no nearer the goal by 1 m for this long, s, the vehicle is
    trapped (an orbit too wide for the limit-cycle test, a swing through a walled
    chamber's minimum) and escapes by its map (``escape``): at 30 s, escape spent half
    its flight in a BARN-like start chamber."""
    stop_margin: float = 0.2
    """The speed governor keeps the vehicle able to stop this far beyond the airframe's
    half-size from every known obstacle, m (:mod:`apf_viz.governor`; ``harmonic``,
    ``escape``), at ``brake``."""

    def __post_init__(self) -> None:
        check_numbers(self, may_be_inf=("d_l",), positive=("d_o", "d_l"))
        if not 0.05 <= self.nav_cell <= 10.0:
            raise ParamError("nav_cell", f"must be in [0.05, 10] m, got {self.nav_cell!r}")
        if self.zhu_agents > MAX_ZHU_AGENTS:
            raise ParamError("zhu_agents", f"must be <= {MAX_ZHU_AGENTS}, got {self.zhu_agents!r}")


@dataclass(frozen=True)
class VirtualDiscs:
    """Virtual obstacles of one vehicle: discs that count once both of their parent
    obstacles are known."""

    centres: np.ndarray
    """Centres, m, shape ``(V, 2)``."""
    radii: np.ndarray
    """Radii, m, shape ``(V,)``."""
    parents: np.ndarray
    """Indices of the two real obstacles that make each disc, shape ``(V, 2)``."""

    @staticmethod
    def empty() -> VirtualDiscs:
        return VirtualDiscs(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), dtype=np.intp))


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
        edges = np.unique(np.sort(edges, axis=1), axis=0).astype(np.intp)
    edges = edges[~_crossed(obstacles, edges)]
    return edges[np.lexsort((edges[:, 1], edges[:, 0]))]


def _crossed(obstacles: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """For each pair of ``edges``, does a third obstacle reach the segment between the
    pair's two surfaces (the gap itself)? ``(P,)`` bool."""
    if len(edges) == 0 or len(obstacles) < 3:
        return np.zeros(len(edges), dtype=bool)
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
    saddle the vehicle slides off (notes, section 4), where a point repulsor at the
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
    Fig. 8, and gives no formulas (notes, section 5).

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


@dataclass(frozen=True)
class Planner:
    """A named planner: its repulsion law, its virtual obstacles and its defaults."""

    name: str
    title: str
    color: tuple[int, int, int]
    """RGB 0-255 of this planner's paths and vehicle, in figures and in the app: at
    least 40 (CIE76) from every force arrow's colour (:mod:`apf_viz.colours`)."""
    uses: tuple[str, ...]
    """The :class:`PlannerParams` fields this planner reads."""
    defaults: PlannerParams
    khatib_repulsion: bool
    """Eq (7) (``U = 1/2 eta (1/rho - 1/rho_0)^2``) if true, eq (13) (``K_r / rho``) if not."""
    virtual: Callable[[np.ndarray, PlannerParams], VirtualDiscs] | None = None
    guide: str | None = None
    """``"harmonic"`` or ``"escape"``: a planner flown by a navigation field of its
    sensed map (:mod:`apf_viz.guides`), always or once trapped."""
    repels: bool = True
    """Do the obstacles repel (``harmonic``: no, its field keeps the vehicle off them)?"""
    governed: bool = False
    """Is every force it flies held to what lets it stop before the obstacles it knows
    (:mod:`apf_viz.governor`)? The planners that claim never to collide are; the paper's
    fly their fields as published."""


_MODIFIED = ("k_a", "d_l", "k_r", "d_o", "damping", "sensing_range")
_MODIFIED_DEFAULTS = PlannerParams()

PLANNERS: dict[str, Planner] = {
    p.name: p
    for p in [
        Planner(
            "khatib",
            "Khatib's APF, eqs (5)-(9)",
            (255, 0, 120),
            ("k_a", "eta", "d_o", "damping", "sensing_range"),
            PlannerParams(k_a=0.15, d_l=math.inf),
            khatib_repulsion=True,
        ),
        Planner(
            "modified",
            "Modified APF, eqs (10)-(17), (44)-(53)",
            (110, 60, 20),
            _MODIFIED,
            _MODIFIED_DEFAULTS,
            khatib_repulsion=False,
        ),
        Planner(
            "zhu",
            "Zhu et al. (2008), internal agents",
            (0, 150, 150),
            _MODIFIED + ("zhu_agents", "zhu_agent_radius"),
            _MODIFIED_DEFAULTS,
            khatib_repulsion=False,
            virtual=zhu_agents,
        ),
        Planner(
            "virtual",
            "Modified APF with virtual obstacles (proposed)",
            (255, 0, 225),
            _MODIFIED + ("robot_width",),
            _MODIFIED_DEFAULTS,
            khatib_repulsion=False,
            virtual=virtual_discs,
        ),
        Planner(
            "harmonic",
            "Harmonic potential of the map (Connolly et al. 1990)",
            (60, 60, 255),
            ("k_a", "d_l", "damping", "sensing_range", "nav_cell", "nav_margin", "brake", "stop_margin"),
            PlannerParams(sensing_range=1000.0),
            khatib_repulsion=False,
            guide="harmonic",
            repels=False,
            governed=True,
        ),
        Planner(
            "escape",
            "Modified APF, escaping traps by its sensed map",
            (75, 90, 30),
            _MODIFIED + ("nav_cell", "nav_margin", "nav_keep_off", "leave_margin", "edge_guard", "patience", "brake",
                         "stop_margin"),
            _MODIFIED_DEFAULTS,
            khatib_repulsion=False,
            guide="escape",
            governed=True,
        ),
    ]
}
"""Every planner by name: the paper's four in the order it introduces them, then the
two that go beyond it."""

PAPER_PLANNERS: tuple[str, ...] = ("khatib", "modified", "zhu", "virtual")
"""The planners of the paper (its table holds their outcomes)."""


DEFAULT_PLANNER = "virtual"
"""The planner flown where neither the user nor the scene names one: the paper's method."""


class UnknownPlanner(ValueError):
    """A planner name that is not one of :data:`PLANNERS`."""

    def __init__(self, name: object):
        self.name = name
        super().__init__(f"unknown planner {str(name)[:40]!r} (choose from {', '.join(PLANNERS)})")

    def __reduce__(self):  # pickled as its own arguments (a worker's error reaches the parent as itself)
        return (type(self), (self.name,))


def get_planner(name: str) -> Planner:
    """The planner called ``name``; :class:`UnknownPlanner` if there is none."""
    try:
        return PLANNERS[name]
    except (KeyError, TypeError):
        raise UnknownPlanner(name) from None


def choose_planner(requested: str | None, scene_planner: str | None = None) -> Planner:
    """The planner to fly: the one ``requested`` (by the user), else the scene's own
    (``[planner] name``), else :data:`DEFAULT_PLANNER`. An empty name is not a request
    for the default: it is unknown."""
    if requested is not None:
        return get_planner(requested)
    return get_planner(scene_planner if scene_planner is not None else DEFAULT_PLANNER)


@dataclass(frozen=True)
class FieldModel:
    """The field of N vehicles as arrays over vehicles (leading axis N).

    Obstacle and virtual-obstacle lists are padded to a common length; ``*_valid``
    marks the real entries."""

    goal: np.ndarray
    """Goal positions, m, ``(N, 2)``."""
    k_a: np.ndarray
    """Attraction gains, N/m, ``(N,)``."""
    d_l: np.ndarray
    """Saturation distances, m, ``(N,)``."""
    rep_quadratic: np.ndarray
    """``a`` of :func:`apf_viz.fields.repulsion`, N m^3, ``(N,)``."""
    rep_linear: np.ndarray
    """``b`` of :func:`apf_viz.fields.repulsion`, N m^2, ``(N,)``."""
    d_o: np.ndarray
    """Repulsion ranges, m, ``(N,)``."""
    damping: np.ndarray
    """Damping xi, N s/m, ``(N,)``."""
    sensing_range: np.ndarray
    """Sensing ranges, m, ``(N,)``."""
    obstacle_centres: np.ndarray
    """Real obstacles, m, ``(N, M, 2)``."""
    obstacle_radii: np.ndarray
    """Their radii, m, ``(N, M)``."""
    obstacle_valid: np.ndarray
    """``(N, M)`` bool."""
    virtual_centres: np.ndarray
    """Virtual obstacles, m, ``(N, V, 2)``."""
    virtual_radii: np.ndarray
    """Their radii, m, ``(N, V)``."""
    virtual_parents: np.ndarray
    """The two real obstacles that make each, ``(N, V, 2)`` indices into M."""
    virtual_valid: np.ndarray
    """``(N, V)`` bool."""

    def take(self, index: Sequence[int] | np.ndarray) -> FieldModel:
        """The model of the vehicles at ``index``."""
        index = np.asarray(index, dtype=np.intp)
        return FieldModel(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

    def virtual_active(self, known: np.ndarray) -> np.ndarray:
        """Which virtual obstacles count, ``(N, V)`` bool, given which real obstacles
        are ``known`` ``(N, M)``: those whose two parents are both known."""
        if self.virtual_parents.shape[1] == 0:
            return self.virtual_valid
        rows, parents = np.arange(len(known))[:, None], self.virtual_parents
        return self.virtual_valid & known[rows, parents[..., 0]] & known[rows, parents[..., 1]]

    def active(self, known: np.ndarray | None = None) -> np.ndarray:
        """Which discs of :attr:`disc_centres` count, ``(N, M + V)`` bool, given which
        real obstacles are ``known`` ``(N, M)`` (``None``: all of them)."""
        known = self.obstacle_valid if known is None else known & self.obstacle_valid
        return np.concatenate([known, self.virtual_active(known)], axis=1)

    @functools.cached_property
    def disc_centres(self) -> np.ndarray:
        """Every disc that repels, real obstacles then virtual ones, m, ``(N, M + V, 2)``."""
        return np.concatenate([self.obstacle_centres, self.virtual_centres], axis=1)

    @functools.cached_property
    def disc_radii(self) -> np.ndarray:
        """Their radii, m, ``(N, M + V)``."""
        return np.concatenate([self.obstacle_radii, self.virtual_radii], axis=1)


def build_model(planner: Planner, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float]) -> FieldModel:
    """The field model (N = 1) of ``planner`` with ``params`` for ``obstacles``
    ``(M, 3)`` (x, y, radius in m) and ``goal`` (x, y in m)."""
    obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    discs = planner.virtual(obstacles, params) if planner.virtual else VirtualDiscs.empty()
    if not planner.repels:
        quadratic, linear = 0.0, 0.0
    elif planner.khatib_repulsion:
        quadratic, linear = params.eta, 0.0
    else:
        quadratic, linear = 0.0, params.k_r

    def one(x: float) -> np.ndarray:
        return np.array([float(x)])

    m, v = len(obstacles), len(discs.radii)
    return FieldModel(
        goal=np.asarray(goal, dtype=float).reshape(1, 2),
        k_a=one(params.k_a),
        d_l=one(params.d_l),
        rep_quadratic=one(quadratic),
        rep_linear=one(linear),
        d_o=one(params.d_o),
        damping=one(params.damping),
        sensing_range=one(params.sensing_range),
        obstacle_centres=obstacles[None, :, :2].copy(),
        obstacle_radii=obstacles[None, :, 2].copy(),
        obstacle_valid=np.ones((1, m), dtype=bool),
        virtual_centres=discs.centres.reshape(1, v, 2),
        virtual_radii=discs.radii.reshape(1, v),
        virtual_parents=discs.parents.reshape(1, v, 2).astype(np.intp),
        virtual_valid=np.ones((1, v), dtype=bool),
    )


def build_or_refuse(
    planner: Planner, params: PlannerParams, obstacles: np.ndarray, goal: Sequence[float]
) -> tuple[FieldModel, str]:
    """:func:`build_model`, or, where ``planner`` cannot be built for these obstacles
    (its virtual discs or agents would exceed :data:`MAX_DISCS`), the model of its
    repulsion law over the real obstacles alone and the one-line reason it is refused
    (``"planner.robot_width: 16 m closes more than ..."``; ``""`` when it is built).
    A refused planner's vehicle does not fly (the outcome ``refused``); the model keeps
    its place in a batch and gives the app a field to draw."""
    try:
        return build_model(planner, params, obstacles, goal), ""
    except ParamError as e:
        bare = dataclasses.replace(planner, virtual=None)
        return build_model(bare, params, obstacles, goal), refusal(e)


def refusal(error: ParamError) -> str:
    """The one-line reason a planner is refused for ``error`` (every parameter a planner
    is built from is a planner parameter): ``"planner.KEY: PROBLEM"``."""
    return f"planner.{error.key}: {error.problem}"


def _pad(arrays: list[np.ndarray], length: int, fill: float | bool | int) -> np.ndarray:
    out = []
    for a in arrays:
        pad = [(0, 0)] * a.ndim
        pad[1] = (0, length - a.shape[1])
        out.append(np.pad(a, pad, constant_values=fill))
    return np.concatenate(out, axis=0)


def stack_models(models: Sequence[FieldModel]) -> FieldModel:
    """One model of all vehicles of ``models``, obstacle lists padded to a common
    length (padding is far away, zero-sized and invalid)."""
    m = max(x.obstacle_radii.shape[1] for x in models)
    v = max(x.virtual_radii.shape[1] for x in models)
    out = {}
    for f in dataclasses.fields(FieldModel):
        arrays = [getattr(x, f.name) for x in models]
        if f.name.startswith("obstacle_"):
            out[f.name] = _pad(arrays, m, False if f.name.endswith("valid") else 0)
        elif f.name.startswith("virtual_"):
            out[f.name] = _pad(arrays, v, False if f.name.endswith("valid") else 0)
        else:
            out[f.name] = np.concatenate(arrays, axis=0)
    # Padding obstacles sit at the origin with radius 0 but are invalid: never active.
    return FieldModel(**out)


@dataclass(frozen=True)
class FieldEval:
    """Potential and force at a set of points, broken down by source."""

    potential: np.ndarray
    """Total potential, J, shape ``S`` (the points' shape without the last axis)."""
    attraction: np.ndarray
    """Attraction, N, ``S + (2,)``."""
    repulsion: np.ndarray
    """Each real obstacle's repulsion, N, ``S + (M, 2)``."""
    virtual: np.ndarray
    """Each virtual obstacle's repulsion, N, ``S + (V, 2)``."""
    damping: np.ndarray
    """Damping ``-xi v``, N, ``S + (2,)`` (zero where no velocity was given)."""

    @functools.cached_property
    def repulsion_sum(self) -> np.ndarray:
        """The real obstacles' repulsion summed, N, ``S + (2,)``."""
        return self.repulsion.sum(axis=-2)

    @functools.cached_property
    def virtual_sum(self) -> np.ndarray:
        """The virtual obstacles' repulsion summed, N, ``S + (2,)``."""
        return self.virtual.sum(axis=-2)

    @property
    def field(self) -> np.ndarray:
        """Force of the potential alone (attraction and every repulsion), N, eq (9)."""
        return self.attraction + self.repulsion_sum + self.virtual_sum

    @property
    def total(self) -> np.ndarray:
        """Resultant force, N: the field and the damping, eqs (6), (9), (16)-(17)."""
        return self.field + self.damping


def evaluate(
    model: FieldModel,
    points: np.ndarray,
    known: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    *,
    active: np.ndarray | None = None,
    offset: tuple[np.ndarray, np.ndarray] | None = None,
) -> FieldEval:
    """Potential and force of ``model`` at ``points``.

    Args:
        model: N vehicles' fields.
        points: positions, m: ``(N, 2)``, one per vehicle; or, for a model of one
            vehicle, any ``(..., 2)`` (a grid for the potential surface, say).
        known: which real obstacles each vehicle has sensed, ``(N, M)`` bool; ``None``
            counts every obstacle (the whole map, as for a surface of the full field).
        velocity: vehicles' velocities, m/s, shaped like ``points``, for the damping.
        active: :meth:`FieldModel.active` of ``known``, in its place, for a caller that
            keeps it (it changes only when a vehicle senses something new).
        offset: :func:`apf_viz.fields.offsets` of ``points`` and
            :attr:`FieldModel.disc_centres`, for a caller that has them already.
    """
    points = np.asarray(points, dtype=float)
    if active is None:
        active = model.active(known)
    att_u, att_f = fields.attraction(points, model.goal, model.k_a, model.d_l)
    rep_u, rep_f = fields.repulsion(
        points,
        model.disc_centres,
        model.disc_radii,
        active,
        model.rep_quadratic,
        model.rep_linear,
        model.d_o,
        offset=offset,
    )
    m = model.obstacle_radii.shape[1]
    if velocity is None:
        damping = np.zeros_like(att_f)
    else:
        damping = -model.damping[..., None] * np.asarray(velocity, dtype=float)
    potential = att_u + rep_u[..., :m].sum(axis=-1) + rep_u[..., m:].sum(axis=-1)
    return FieldEval(potential, att_f, rep_f[..., :m, :], rep_f[..., m:, :], damping)


def potential_grid(model: FieldModel, xs: np.ndarray, ys: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """Potential of one vehicle's field on a grid, J, shape ``(ny, nx)``: entry
    ``[i, j]`` is the potential at ``(xs[j], ys[i])``, the
    ``evaluate(model, points, known).potential`` of the grid's points, but computed so
    that each disc's repulsion touches only the grid cells within its range.

    A disc of radius ``r`` repels only where ``rho = |p - c| - r <= d_o``, so only
    inside the square of half-side ``r + d_o`` round its centre: its repulsion is
    evaluated on the rows and columns of that window (a cell of margin either side) and
    added there, disc by disc and point by point in a compiled loop (numba). A 256 x 256
    grid over 100 m x 100 m with 50 obstacles of ``d_o`` 15 m evaluates some 0.3 million
    disc-point distances instead of 3.3 million. The attraction, which has no range, is
    evaluated on every cell. Discs that do not count (unknown obstacles, virtual ones
    whose parents are unknown, padding) are skipped. The laws are those of
    :mod:`apf_viz.fields`; only the order in which the discs' potentials are summed
    differs from :func:`evaluate` (rounding, about 1e-16 of the potential; none with
    fewer than 8 real and 8 virtual discs).

    Args:
        model: one vehicle's field (N = 1): :func:`build_model`, or
            ``simulation.model.take([i])``.
        xs: x of the grid's columns, m, ``(nx,)``, increasing.
        ys: y of the grid's rows, m, ``(ny,)``, increasing.
        known: which real obstacles count, ``(1, M)`` or ``(M,)`` bool; ``None`` counts
            them all (the whole map).
    """
    if model.goal.shape[0] != 1:
        raise ValueError(f"potential_grid takes a model of one vehicle, got {model.goal.shape[0]}")
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    if np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) <= 0):
        raise ValueError("xs and ys must be increasing")
    if known is not None:
        known = np.asarray(known, dtype=bool).reshape(1, -1)
    ex, ey = xs - model.goal[0, 0], ys - model.goal[0, 1]
    d = np.sqrt((ex * ex)[None, :] + (ey * ey)[:, None])
    attraction = fields.attraction_potential(d, model.k_a[0], model.d_l[0])
    active = model.active(known)[0]
    a, b, d_o = float(model.rep_quadratic[0]), float(model.rep_linear[0]), float(model.d_o[0])
    m = model.obstacle_radii.shape[1]
    real, virtual = np.zeros_like(attraction), np.zeros_like(attraction)
    ks = np.flatnonzero(active)
    (cx, cy), r = model.disc_centres[0][ks].T, model.disc_radii[0][ks]
    reach = r + d_o  # each disc's window: the cells within its range, a cell of margin either side
    j0 = np.maximum(np.searchsorted(xs, cx - reach) - 1, 0)
    j1 = np.minimum(np.searchsorted(xs, cx + reach, side="right") + 1, len(xs))
    i0 = np.maximum(np.searchsorted(ys, cy - reach) - 1, 0)
    i1 = np.minimum(np.searchsorted(ys, cy + reach, side="right") + 1, len(ys))
    windows = np.column_stack([i0, i1, j0, j1]).astype(np.int64)
    _add_repulsion(xs, ys, np.ascontiguousarray(cx), np.ascontiguousarray(cy), np.ascontiguousarray(r), windows,
                   ks < m, a, b, d_o, real, virtual)  # fmt: skip
    return attraction + real + virtual


@numba.njit(cache=True, nogil=True)
def _repulsion_at(dist: float, radius: float, a: float, b: float, d_o: float) -> float:
    """The repulsion potential, J, at ``dist``, m, from a disc's centre: the law of
    :func:`apf_viz.fields.repulsion_potential` (eqs 12 and 19-20 by the model's
    coefficients ``a``, ``b``), for one point, in the same operations (the tests hold the
    two to the bit)."""
    rho = dist - radius
    if not rho <= d_o:
        return 0.0
    u = 1.0 / max(rho, fields.RHO_MIN) - 1.0 / d_o
    return (0.5 * a * u + b) * u


@numba.njit(cache=True, nogil=True)
def _add_repulsion(xs, ys, cx, cy, radii, windows, is_real, a, b, d_o, real, virtual):
    """Add each disc's repulsion potential, J, to ``real`` or ``virtual`` ``(ny, nx)`` on
    its window ``(i0, i1, j0, j1)`` of rows and columns, disc after disc (the order of
    :func:`potential_grid`'s sum): the loop that would otherwise run in Python, one numpy
    call per disc."""
    for n in range(len(cx)):
        i0, i1, j0, j1 = windows[n, 0], windows[n, 1], windows[n, 2], windows[n, 3]
        out = real if is_real[n] else virtual
        for i in range(i0, i1):
            dy = ys[i] - cy[n]
            for j in range(j0, j1):
                dx = xs[j] - cx[n]
                out[i, j] += _repulsion_at(np.sqrt(dx * dx + dy * dy), radii[n], a, b, d_o)


def potentials(model: FieldModel, points: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """The potential of one vehicle's field (N = 1) at ``points`` ``(P, 2)``, m, J
    ``(P,)``: ``evaluate(model, points, known).potential`` to the last bit (the same
    operations and numpy's pairwise sums, as :func:`field_sums`), in a compiled loop
    that keeps one row of per-disc terms instead of ``P x (M + V)`` of them (the stall
    test descends a few hundred points at a time over fields of up to
    :data:`MAX_DISCS` discs)."""
    if model.goal.shape[0] != 1:
        raise ValueError(f"potentials takes a model of one vehicle, got {model.goal.shape[0]}")
    points = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
    active = model.active(None if known is None else np.asarray(known, dtype=bool).reshape(1, -1))[0]
    out = np.empty(len(points))
    _potentials(points, model.goal[0], float(model.k_a[0]), float(model.d_l[0]), model.disc_centres[0],
                model.disc_radii[0], active, float(model.rep_quadratic[0]), float(model.rep_linear[0]),
                float(model.d_o[0]), model.obstacle_radii.shape[1], out)  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _potentials(points, goal, ka, dl, centres, radii, active, a, b, reach, m, out):
    """The loop of :func:`potentials`: for each point the attraction's potential (eqs
    (10), (44)) and each counting disc's repulsion potential (eqs (7), (13) by the
    coefficients ``a``, ``b``), the real discs' and the virtual discs' each summed by
    numpy's pairwise sum, as :func:`_field_sums` does."""
    k_all = radii.shape[0]
    pot = np.empty(k_all)
    inv_reach = 1.0 / reach
    for p in range(points.shape[0]):
        px, py = points[p, 0], points[p, 1]
        ex, ey = px - goal[0], py - goal[1]
        d = np.sqrt(ex * ex + ey * ey)
        att_u = 0.5 * ka * d * d if d <= dl else ka * dl * (d - 0.5 * dl)
        for k in range(k_all):
            dx, dy = px - centres[k, 0], py - centres[k, 1]
            rho = np.sqrt(dx * dx + dy * dy) - radii[k]
            if active[k] and rho <= reach:
                u = 1.0 / max(rho, fields.RHO_MIN) - inv_reach
                pot[k] = (0.5 * a * u + b) * u
            else:
                pot[k] = 0.0
        total = att_u
        for part in range(2):  # the bounds as variables, as in _field_sums: a literal 0 would make numba compile
            lo, hi = (0, m) if part == 0 else (m, k_all)  # another _pairwise, whose cached copy crashed on loading
            total += _pairwise(pot, lo, hi - lo)
        out[p] = total


@dataclass(frozen=True)
class FieldSums:
    """What a vehicle flies by, summed over the discs: :func:`field_sums`'s result."""

    potential: np.ndarray
    """Total potential, J, ``(N,)``."""
    attraction: np.ndarray
    """Attraction, N, ``(N, 2)``."""
    repulsion: np.ndarray
    """The real obstacles' repulsion summed, N, ``(N, 2)``."""
    virtual: np.ndarray
    """The virtual obstacles' repulsion summed, N, ``(N, 2)``."""
    damping: np.ndarray
    """Damping ``-xi v``, N, ``(N, 2)``."""
    total: np.ndarray
    """Resultant force, N, ``(N, 2)``: attraction, repulsion, virtual repulsion and
    damping, summed in that order (as :attr:`FieldEval.total`)."""
    surface: np.ndarray
    """Distance from each vehicle to each real obstacle's surface, m, ``(N, M)`` (inf
    for padding): what sensing and the clearance read."""


def field_sums(model: FieldModel, points: np.ndarray, velocity: np.ndarray, active: np.ndarray) -> FieldSums:
    """The field of N vehicles at their ``points`` ``(N, 2)``, m, moving at
    ``velocity`` ``(N, 2)``, m/s, summed over the discs: what :func:`evaluate` gives
    (its potential, attraction, ``repulsion_sum``, ``virtual_sum``, damping and total),
    to the last bit, without the per-disc arrays. The laws (eqs (5)-(17), (44)-(53) as
    :mod:`apf_viz.fields` has them) run in one compiled loop over vehicles and discs, in
    the same operations and the same order of summation as numpy's (each force disc
    after disc; each potential by numpy's pairwise sum), so a vehicle flies the same
    whichever is used; the simulation uses this one, the arrows and the surfaces
    :func:`evaluate`. ``active`` ``(N, M + V)`` says which discs count
    (:meth:`FieldModel.active`)."""
    n, _ = model.disc_radii.shape
    m = model.obstacle_radii.shape[1]
    potential, out, surface = np.empty(n), np.empty((5, n, 2)), np.empty((n, m))
    _field_sums(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(velocity, dtype=float), model.goal,
                model.k_a, model.d_l, model.damping, model.disc_centres, model.disc_radii, active, model.obstacle_valid,
                model.rep_quadratic, model.rep_linear, model.d_o, m, potential, out, surface)  # fmt: skip
    return FieldSums(potential, out[0], out[1], out[2], out[3], out[4], surface)


@numba.njit(cache=True, nogil=True)
def _pairwise(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of ``a[lo:lo + n]`` (``pairwise_sum`` in its umath loops):
    a plain sum under 8 terms, 8 running sums up to 128, halves beyond."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[lo + i]
            r1 += a[lo + i + 1]
            r2 += a[lo + i + 2]
            r3 += a[lo + i + 3]
            r4 += a[lo + i + 4]
            r5 += a[lo + i + 5]
            r6 += a[lo + i + 6]
            r7 += a[lo + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@numba.njit(cache=True, nogil=True)
def _field_sums(points, velocity, goal, k_a, d_l, damping, centres, radii, active, valid, quadratic, linear, d_o, m,
                potential, out, surface):  # fmt: skip
    """The loop of :func:`field_sums`, in numpy's operations and order: for each vehicle
    ``i``, the attraction of :func:`apf_viz.fields.attraction`; for each disc ``k`` the
    law of :func:`apf_viz.fields.repulsion` (``rho = |p - c| - r``, ``u = 1/rho_c -
    1/d_o``, ``U = (a u / 2 + b) u``, ``|F| = (a u + b) / rho_c^2`` along ``(p - c) / |p -
    c|``), the real discs' and the virtual discs' summed apart; the damping; the sums.
    ``out[:, i]`` holds attraction, repulsion, virtual, damping and total;
    ``surface[i, :m]`` the distances to the real surfaces."""
    n, k_all = radii.shape
    pot = np.empty(k_all)
    for i in range(n):
        px, py = points[i, 0], points[i, 1]
        # Attraction (eqs (10)-(12), (44)-(47)).
        ex, ey = px - goal[i, 0], py - goal[i, 1]
        d = np.sqrt(ex * ex + ey * ey)
        ka, dl = k_a[i], d_l[i]
        if d <= dl:
            att_u = 0.5 * ka * d * d
            scale = ka
        else:
            att_u = ka * dl * (d - 0.5 * dl)
            scale = ka * dl / max(d, 1e-12)
        out[0, i, 0], out[0, i, 1] = -scale * ex, -scale * ey
        # Repulsion, real discs then virtual ones.
        a, b, reach = quadratic[i], linear[i], d_o[i]
        inv_reach = 1.0 / reach
        sums = np.zeros(2)
        for part in range(2):
            lo, hi = (0, m) if part == 0 else (m, k_all)
            fx, fy = 0.0, 0.0
            for k in range(lo, hi):
                dx, dy = px - centres[i, k, 0], py - centres[i, k, 1]
                dist = np.sqrt(dx * dx + dy * dy)
                rho = dist - radii[i, k]
                if part == 0:
                    surface[i, k] = rho if valid[i, k] else np.inf
                in_range = active[i, k] and rho <= reach
                rho_c = max(rho, fields.RHO_MIN)
                u = 1.0 / rho_c - inv_reach
                pot[k] = (0.5 * a * u + b) * u if in_range else 0.0
                magnitude = (a * u + b) / (rho_c * rho_c) if in_range and rho > fields.RHO_MIN else 0.0
                scale = magnitude / max(dist, 1e-12)
                fx += scale * dx
                fy += scale * dy
            sums[part] = _pairwise(pot, lo, hi - lo)
            out[1 + part, i, 0], out[1 + part, i, 1] = fx, fy
        potential[i] = att_u + sums[0] + sums[1]
        # Damping (eq (6)) and the resultant.
        xi = -damping[i]
        out[3, i, 0], out[3, i, 1] = xi * velocity[i, 0], xi * velocity[i, 1]
        for c in range(2):
            out[4, i, c] = out[0, i, c] + out[1, i, c] + out[2, i, c] + out[3, i, c]
