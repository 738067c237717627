"""The potential map: a planner's potential on a grid over the world, its local minima
and saddles, the basins of attraction, and what the view draws of them (a heat map
on the ground with contour lines, an optional 3D surface, a sparse grid of field
arrows). Pure numpy and scipy (no viser); :func:`draw` runs in the surface worker.

The map shows the field over the whole world (every obstacle known, every virtual
obstacle active), which is where the vehicle's field is heading as it senses it.
"""

from __future__ import annotations

import concurrent.futures
import functools
import io
import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import KDTree

from apf_viz.flight.simulation import make_vehicle
from apf_viz.planning import FieldModel, Planner, adopt, build_or_refuse, evaluate, get_planner, potential_grid
from apf_viz.planning.guides import SOLVES
from apf_viz.worlds.scene import Scene

_RING = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))
"""The 8 neighbours of a cell in cyclic order (row, column offsets)."""

COLORMAP = "viridis"
"""The colours of the potential, low to high (the colour bar shows them)."""
SATURATION = 0.85
"""The display level given to the potential's 90th percentile: the rest of the range,
the repulsion's peaks, shares the top 15 % of the colours and of the 3D surface's
height, rising smoothly into them (a soft clip, not a plateau)."""
TRAP_COLORS: tuple[tuple[int, int, int], ...] = ((220, 20, 60), (255, 0, 255), (255, 140, 0), (140, 40, 200))
"""Tints of the basins of the local minima, in turn (the goal's basin is not tinted)."""
EDGE_COLOR = (150, 150, 150)
"""Tint of starts whose descent runs off the map."""
TRAP_ALPHA = 0.55
"""How strongly a basin's tint covers the heat map."""
PIXELS_PER_CELL = 3
"""Pixels of the ground map per grid cell (the texture is smoothed between them)."""
MAX_PIXELS = 512
"""Largest side of the ground map, px."""
JPEG_QUALITY = 90
"""The quality of the ground map's JPEG, 0-100 (the browser is sent a JPEG)."""
CONTOUR_TOLERANCE = 0.1
"""How far a drawn contour line may stray from the marching squares' line, in grid
cells (:func:`contour_lines`): a tenth of a cell is under a pixel in a view of the
whole map, and halves the segments the browser draws."""


@dataclass(frozen=True)
class Display:
    """How a potential becomes a display level in [0, 1] (colour and height): a soft
    clip. ``level(U) = (1 - exp(-(U - lo) / scale)) / (1 - exp(-(hi - lo) / scale))``:
    linear near the lowest potential ``lo``, saturating smoothly towards the highest
    ``hi`` (the repulsion reaches ``K_r / RHO_MIN`` inside obstacles, far above the rest:
    a linear scale would flatten everything else, a hard clip makes a plateau)."""

    lo: float
    """The lowest potential, J (level 0)."""
    hi: float
    """The highest potential, J (level 1)."""
    scale: float
    """J: the 90th percentile of the potential sits at level :data:`SATURATION`."""

    @staticmethod
    def of(u: np.ndarray) -> Display:
        lo, hi = float(u.min()), float(u.max())
        q90 = float(np.quantile(u, 0.9))
        scale = max((q90 - lo) / -math.log(1.0 - SATURATION), 1e-9)
        return Display(lo, max(hi, lo + 1e-9), scale)

    @property
    def _norm(self) -> float:
        return -math.expm1(-(self.hi - self.lo) / self.scale)

    def level(self, u: np.ndarray) -> np.ndarray:
        """Display levels of potentials ``u``, J: 0 at :attr:`lo`, 1 at :attr:`hi`."""
        return np.clip(-np.expm1(-(np.asarray(u, dtype=float) - self.lo) / self.scale) / self._norm, 0.0, 1.0)

    def value(self, level: np.ndarray | float) -> np.ndarray:
        """The potential, J, at display ``level`` (the inverse of :meth:`level`)."""
        level = np.clip(np.asarray(level, dtype=float), 0.0, 1.0)
        return self.lo - self.scale * np.log1p(-np.minimum(level * self._norm, 1.0 - 1e-16))

    def describe(self) -> str:
        """The colours in words, for the colour bar: what they show and where the soft clip begins."""
        knee = float(self.value(SATURATION))
        return (f"Low potential dark, high bright. A soft clip above {knee:,.0f} J: the last "
                f"{100 * (1 - SATURATION):.0f} % of the colours span {knee:,.0f} to {self.hi:,.0f} J (the "
                "obstacles' peaks), so the rest of the map keeps its contrast")  # fmt: skip


@dataclass(frozen=True)
class Surface:
    """A planner's potential sampled on a grid, with its critical points."""

    xs: np.ndarray
    """Grid x coordinates, m, ``(nx,)``."""
    ys: np.ndarray
    """Grid y coordinates, m, ``(ny,)``."""
    potential: np.ndarray
    """Potential, J, ``(ny, nx)`` (row ``i`` at ``ys[i]``)."""
    minima: np.ndarray
    """Local minima away from the goal, m, ``(K, 2)``: where a vehicle can be trapped."""
    saddles: np.ndarray
    """Saddles, m, ``(S, 2)``."""
    display: Display = field(default_factory=lambda: Display(0.0, 1.0, 1.0))
    """How the potential is shown (colours, heights)."""

    @property
    def cell(self) -> float:
        """The grid's spacing, m (the larger of x and y)."""
        return float(max(self.xs[1] - self.xs[0], self.ys[1] - self.ys[0]))

    def level(self) -> np.ndarray:
        """The display level of every grid point, ``(ny, nx)``."""
        return self.display.level(self.potential)


def model_of(scene: Scene, planner: str, overrides: dict | None = None) -> FieldModel:
    """The field model (N = 1) of ``planner`` over ``scene`` with the parameter
    ``overrides`` (by table, as :func:`apf_viz.flight.simulation.make_vehicle` takes them)."""
    v = make_vehicle(scene, planner, overrides)
    # A planner refused for this scene: the field of its law over the real obstacles.
    model, _ = build_or_refuse(get_planner(planner), v.params, scene.obstacle_array(), scene.goal)
    return model


def critical_points(u: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strict local minima and saddles of the grid ``u`` ``(ny, nx)``, as ``(K, 2)`` and
    ``(S, 2)`` arrays of positions, m (interior cells only).

    A cell is a minimum if no neighbour is lower and at most two are as low (a
    minimum that falls between grid points, as on a symmetry axis, ties two cells), a
    saddle if the signs of ``neighbour - cell`` change at least 4 times round the ring
    (two valleys and two ridges meet there) and none is equal. Flat plateaus mark
    nothing. Points within two cells of one another are merged."""
    minimum, saddle = _critical_masks(np.ascontiguousarray(u, dtype=np.float64), np.array(_RING, dtype=np.int64))
    out = []
    for mask in (minimum, saddle):
        i, j = np.nonzero(mask)
        out.append(_merged(np.column_stack([xs[j + 1], ys[i + 1]]), 2.0 * max(xs[1] - xs[0], ys[1] - ys[0])))
    return out[0], out[1]


@numba.njit(cache=True, nogil=True)
def _critical_masks(u, ring):
    """Per interior cell ``(ny - 2, nx - 2)``: is it a minimum, a saddle (the rules of
    :func:`critical_points`; a difference that is not a number, as between two
    infinities, counts as a sign of its own and as neither lower nor as low)."""
    ny, nx = u.shape
    minimum = np.zeros((ny - 2, nx - 2), dtype=np.bool_)
    saddle = np.zeros((ny - 2, nx - 2), dtype=np.bool_)
    sign = np.empty(8)
    for i in range(1, ny - 1):
        for j in range(1, nx - 1):
            c = u[i, j]
            as_low, higher, nonzero = True, 0, True
            for k in range(8):
                d = u[i + ring[k, 0], j + ring[k, 1]] - c
                if not d >= 0:
                    as_low = False
                if d > 0:
                    higher += 1
                sign[k] = 1.0 if d > 0 else (-1.0 if d < 0 else (0.0 if d == 0 else np.nan))
                if sign[k] == 0:
                    nonzero = False
            changes = 0
            for k in range(8):
                if sign[k] != sign[k - 1]:  # k = 0 against the last: round the ring
                    changes += 1
            minimum[i - 1, j - 1] = as_low and higher >= 6
            saddle[i - 1, j - 1] = changes >= 4 and nonzero
    return minimum, saddle


def _clusters(points: np.ndarray, radius: float) -> tuple[int, np.ndarray]:
    """The clusters of ``points`` ``(K, 2)`` linked by distances within ``radius``: how
    many, and each point's cluster."""
    if len(points) < 2:
        return len(points), np.zeros(len(points), dtype=np.intp)
    if len(points) <= 256:  # a few: every pair, compiled, is quicker than a tree and a graph
        n, label = _linked(np.ascontiguousarray(points, dtype=np.float64), float(radius))
        return int(n), label
    pairs = KDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    n, label = connected_components(graph, directed=False)
    return n, label


@numba.njit(cache=True, nogil=True)
def _linked(points, radius):
    """:func:`_clusters` of a few points: every pair within ``radius`` joined (union and
    find), the clusters numbered in the order of their first points, as scipy's
    ``connected_components`` numbers them."""
    n = len(points)
    parent = np.arange(n)
    for i in range(n):
        for j in range(i + 1, n):
            if math.hypot(points[i, 0] - points[j, 0], points[i, 1] - points[j, 1]) <= radius:
                a, b = i, j
                while parent[a] != a:
                    a = parent[a]
                while parent[b] != b:
                    b = parent[b]
                if a != b:
                    parent[max(a, b)] = min(a, b)
    label = np.empty(n, dtype=np.intp)
    number = np.full(n, -1, dtype=np.intp)
    count = 0
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        if number[r] < 0:
            number[r] = count
            count += 1
        label[i] = number[r]
    return count, label


def _merged(points: np.ndarray, radius: float) -> np.ndarray:
    """``points`` ``(K, 2)`` with every cluster of points within ``radius`` of one
    another replaced by its mean position."""
    if len(points) < 2:
        return points.reshape(-1, 2)
    n, label = _clusters(points, radius)
    counts = np.bincount(label, minlength=n)
    return np.column_stack([np.bincount(label, points[:, k], n) / counts for k in range(2)])


def _own_map(scene: Scene, planner: str, overrides: dict | None, xs: np.ndarray, ys: np.ndarray) -> np.ndarray | None:
    """The potential, J, of a planner that shows a map of its own
    (:meth:`~apf_viz.planning.planner.Planner.map_potential`: ``harmonic``'s ``-k_a d_l
    ln psi``, every obstacle known) on the grid ``(len(ys), len(xs))``; where it is
    infinite (inside the inflated obstacles, on the world's edge), above the highest
    value elsewhere and rising inwards. None: the planner's field model is its map."""
    v = make_vehicle(scene, planner, overrides)
    gx, gy = np.meshgrid(xs, ys)
    u = get_planner(planner).map_potential(scene.bounds, scene.obstacle_array(), scene.goal, v.params,
                                          v.quadrotor.body_radius, gx, gy)  # fmt: skip
    if u is None:
        return None
    finite = np.isfinite(u)
    if not finite.any():
        return np.zeros_like(u)
    # Within the inflated obstacles and on the edge: above every finite value, rising
    # inwards (1 % of the range per cell), so that a descent there leads out of them.
    depth = np.asarray(ndimage.distance_transform_edt(~finite), dtype=float)
    top, span = u[finite].max(), max(float(np.ptp(u[finite])), 1.0)
    u[~finite] = top + 0.01 * span * depth[~finite]
    return u


def compute(
    scene: Scene, planner: str, overrides: dict | None = None, resolution: int = 101, goal_cells: float = 2.0
) -> Surface:
    """The :class:`Surface` of ``planner`` on ``scene``: ``resolution`` points along
    each side of the bounds. A minimum within ``goal_cells`` grid cells of the goal is
    the goal itself and is not listed."""
    xmin, xmax, ymin, ymax = scene.bounds
    xs = np.linspace(xmin, xmax, resolution)
    ys = np.linspace(ymin, ymax, resolution)
    u = _own_map(scene, planner, overrides, xs, ys)
    if u is None:
        model = model_of(scene, planner, overrides)
        u = potential_grid(model, xs, ys)  # every obstacle known; each disc only within its range
    minima, saddles = critical_points(u, xs, ys)
    cell = max(xs[1] - xs[0], ys[1] - ys[0])
    if len(minima):
        away = np.hypot(*(minima - np.asarray(scene.goal)).T) > goal_cells * cell + scene.goal_tolerance
        minima = minima[away]
    return Surface(xs, ys, u, minima, saddles, Display.of(u))


# Basins of attraction -------------------------------------------------------------------

BLOCKED, GOAL, OFF_MAP = -1, 0, -2
"""Labels of :attr:`Basins.label` other than a minimum's (``k >= 1``: the basin of
:attr:`Basins.sinks` ``[k - 1]``)."""


@dataclass(frozen=True)
class Basins:
    """Where a vehicle starting at rest at each grid point ends if it follows the
    field downhill (a kinematic descent, without the quadrotor's inertia)."""

    label: np.ndarray
    """``(ny, nx)`` int: :data:`GOAL`, ``k >= 1`` (trapped in the minimum
    ``sinks[k - 1]``), :data:`OFF_MAP` (the descent leaves the grid) or :data:`BLOCKED`
    (inside an obstacle: no start)."""
    sinks: np.ndarray
    """The minima the trapped basins drain to, m, ``(K, 2)``."""

    @property
    def trapped_share(self) -> float:
        """The share of the free starts (outside obstacles) that end in a minimum."""
        free = self.label != BLOCKED
        return float((self.label[free] > 0).sum() / max(int(free.sum()), 1))


def descent(u: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Where steepest descent on the grid ``u`` ``(ny, nx)`` (spacing ``dx``, ``dy``,
    m) ends from every cell at once: the flat index of the cell each cell drains to,
    ``(ny, nx)``.

    Each cell points to the neighbour (of 8) with the steepest downward slope
    ``(u_n - u) / distance`` (of equal slopes, the first round the ring), or to itself
    if none is lower; following the pointers, each cell's path is walked once and
    every cell on it is given the sink at its end. Compiled (numba): 10,000 cells in
    well under a millisecond."""
    u = np.ascontiguousarray(u, dtype=np.float64)
    return _descend(u, float(dx), float(dy), np.array(_RING, dtype=np.int64)).reshape(u.shape)


@numba.njit(cache=True, nogil=True)
def _descend(u, dx, dy, ring):
    ny, nx = u.shape
    n = ny * nx
    nxt = np.empty(n, dtype=np.int64)
    for i in range(ny):
        for j in range(nx):
            best, target = 0.0, i * nx + j
            for k in range(8):
                ii, jj = i + ring[k, 0], j + ring[k, 1]
                if 0 <= ii < ny and 0 <= jj < nx:
                    slope = (u[ii, jj] - u[i, j]) / np.sqrt((ring[k, 0] * dy) ** 2 + (ring[k, 1] * dx) ** 2)
                    if slope < best:
                        best, target = slope, ii * nx + jj
            nxt[i * nx + j] = target
    sink = np.full(n, -1, dtype=np.int64)
    path = np.empty(n, dtype=np.int64)
    for start in range(n):
        length, c = 0, start
        while sink[c] < 0 and nxt[c] != c:
            path[length] = c
            length += 1
            c = nxt[c]
            if length > n:  # a cycle cannot happen on strictly falling slopes; guard anyway
                break
        end = sink[c] if sink[c] >= 0 else c
        sink[c] = end
        for k in range(length):
            sink[path[k]] = end
    return sink


def basins(surface: Surface, scene: Scene, goal_cells: float = 2.0) -> Basins:
    """The basins of attraction of ``surface`` (:func:`descent` from every grid point):
    a sink within ``goal_cells`` cells of the goal (and its tolerance) is the goal; one
    on the grid's edge is a descent that leaves the map; any other is a local minimum.
    Sinks within two cells of one another (a minimum between grid points ties two)
    are one."""
    xs, ys, u = surface.xs, surface.ys, surface.potential
    ny, nx = u.shape
    sink = descent(u, float(xs[1] - xs[0]), float(ys[1] - ys[0]))
    cells, where = np.unique(sink, return_inverse=True)
    si, sj = np.divmod(cells, nx)
    points = np.column_stack([xs[sj], ys[si]])
    n, cluster = _clusters(points, 2.0 * surface.cell)
    near_goal = np.hypot(*(points - np.asarray(scene.goal)).T) <= goal_cells * surface.cell + scene.goal_tolerance
    on_edge = (si == 0) | (si == ny - 1) | (sj == 0) | (sj == nx - 1)
    kind = np.zeros(n, dtype=np.intp)  # per cluster: goal 0, trap index >= 1, off the map -2
    goal_clusters = np.zeros(n, dtype=bool)
    goal_clusters[cluster[near_goal]] = True
    edge_clusters = np.zeros(n, dtype=bool)
    edge_clusters[cluster[on_edge]] = True
    traps = np.flatnonzero(~goal_clusters & ~edge_clusters)
    kind[traps] = np.arange(1, len(traps) + 1)
    kind[edge_clusters & ~goal_clusters] = OFF_MAP
    counts = np.bincount(cluster, minlength=n)
    centres = np.column_stack([np.bincount(cluster, points[:, k], n) / counts for k in range(2)])
    label = kind[cluster][where].reshape(ny, nx)
    _block(label, np.ascontiguousarray(xs, dtype=float), np.ascontiguousarray(ys, dtype=float), scene.obstacle_array())
    return Basins(label, centres[traps].reshape(-1, 2))


@numba.njit(cache=True, nogil=True)
def _block(label, xs, ys, obstacles):
    """Mark :data:`BLOCKED` the grid points of ``label`` ``(ny, nx)`` inside an obstacle
    (``(M, 3)``: x, y, radius, m; within the radius, on its edge too), each obstacle on
    the window of rows and columns it covers."""
    for m in range(len(obstacles)):
        ox, oy, r = obstacles[m, 0], obstacles[m, 1], obstacles[m, 2]
        i0, i1 = np.searchsorted(ys, oy - r), np.searchsorted(ys, oy + r, side="right")
        j0, j1 = np.searchsorted(xs, ox - r), np.searchsorted(xs, ox + r, side="right")
        for i in range(i0, i1):
            for j in range(j0, j1):
                if math.hypot(xs[j] - ox, ys[i] - oy) <= r:
                    label[i, j] = BLOCKED


# What the view draws --------------------------------------------------------------------


@dataclass(frozen=True)
class MapOptions:
    """What to draw of a map, and at what scale."""

    resolution: int = 101
    """Grid points along each side of the bounds."""
    heat: bool = True
    """Colour the ground by the potential (else a plain ground, for the basins alone)."""
    relief: bool = False
    """Draw the potential as a 3D surface below the ground (instead of the ground map)."""
    depth: float = 20.0
    """Height span of the 3D surface, m."""
    contours: bool = True
    basins: bool = True
    """Tint the starts that end in a local minimum."""
    arrows: bool = False
    """A sparse grid of arrows along the field's force."""
    glb: bool = True
    """Build the 3D surface's mesh (the view may keep the last one while it is hidden)."""


@dataclass(frozen=True)
class ColourBar:
    """The colour bar of a map, for the GUI."""

    stops: tuple[str, ...]
    """Colours from the lowest potential to the highest, ``#rrggbb``, evenly spaced."""
    ticks: tuple[tuple[float, float], ...]
    """``(position in [0, 1], potential in J)`` of each labelled value."""
    note: str
    """The display transform in words."""


@dataclass(frozen=True)
class Drawn:
    """A map ready to send: the grid, its critical points and basins, and what the
    view puts on the scene."""

    surface: Surface
    basins: Basins
    image: np.ndarray
    """The ground map, ``(H, W, 3)`` uint8, row 0 at the bounds' ``ymin`` (as viser
    lays an image out in its plane), covering the bounds exactly."""
    contours: np.ndarray
    """Contour lines, ``(K, 2, 3)`` float32 segments, m (on the ground, or on the 3D
    surface when it is drawn): :func:`contour_lines` thinned to within
    :data:`CONTOUR_TOLERANCE` of a cell."""
    arrows: np.ndarray
    """The field's directions on a sparse grid, ``(A, 2, 3)`` float32 segments, m."""
    glb: bytes | None
    """The 3D surface as GLB bytes, if it was built."""
    minima: np.ndarray
    """``(K, 3)``: where the minima's marks go (on the ground, or just above the 3D surface)."""
    saddles: np.ndarray
    """``(S, 3)``."""
    colour_bar: ColourBar
    options: MapOptions
    timings: dict[str, float]
    """Wall time of each stage, ms: ``potential`` (grid, minima, saddles), ``basins``,
    ``heat_map``, ``contours`` (the wait for them after the heat map: they are drawn
    beside the basins and the heat map), ``arrows``, ``glb``."""
    jpeg: bytes
    """:attr:`image` as the JPEG the browser is sent (:data:`JPEG_QUALITY`), encoded
    where the map is drawn (the server only hands it on); empty with the 3D surface
    (no ground map is shown then)."""


def _hex(rgb: np.ndarray) -> str:
    return "#" + "".join(f"{int(c):02x}" for c in rgb[:3])


def colour_bar(surface: Surface, n_stops: int = 11) -> ColourBar:
    positions = (0.0, 0.25, 0.5, 0.75, SATURATION, 0.97)
    values = surface.display.value(np.array(positions))
    return ColourBar(_stops(n_stops), tuple(zip(positions, values.tolist(), strict=True)), surface.display.describe())


@functools.cache
def _stops(n: int, name: str = COLORMAP) -> tuple[str, ...]:
    """``n`` colours of the colour map, evenly spaced from its lowest to its highest."""
    from matplotlib import colormaps

    cmap = colormaps[name]
    return tuple(_hex(np.asarray(cmap(x)) * 255) for x in np.linspace(0, 1, n))


@functools.cache
def _colour_table(name: str = COLORMAP) -> np.ndarray:
    """``(256, 3)`` float32: the colour map's colours, 0-255."""
    from matplotlib import colormaps

    return (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0).astype(np.float32)


def _between(f: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid points below the fractional indices ``f`` (of ``n``) and the weights
    of the points above them, for linear interpolation."""
    i0 = np.minimum(f.astype(np.intp), n - 2)
    return i0, (f - i0).astype(np.float32)


def ground_map(surface: Surface, basins: Basins | None, heat: bool = True) -> np.ndarray:
    """The ground map, ``(H, W, 3)`` uint8: each grid point coloured by its display
    level (:data:`COLORMAP`; a plain light ground if not ``heat``), the trapped basins'
    points tinted, then interpolated bilinearly onto pixel centres inside the bounds
    (the image covers them exactly, row 0 at ``ymin``)."""
    xs, ys = surface.xs, surface.ys
    if heat:
        rgb = _colour_table()[np.rint(surface.level() * 255.0).astype(np.intp)]
    else:
        rgb = np.full((len(ys), len(xs), 3), 235.0, dtype=np.float32)
    if basins is not None and (len(basins.sinks) or (basins.label == OFF_MAP).any()):
        label = basins.label
        tints = np.array([EDGE_COLOR, *TRAP_COLORS], dtype=np.float32)
        which = np.where(label > 0, 1 + (label - 1) % len(TRAP_COLORS), 0)
        alpha = np.where(label > 0, TRAP_ALPHA, np.where(label == OFF_MAP, 0.4, 0.0)).astype(np.float32)
        rgb = rgb + alpha[..., None] * (tints[which] - rgb)
    width = min(PIXELS_PER_CELL * (len(xs) - 1), MAX_PIXELS)
    height = min(PIXELS_PER_CELL * (len(ys) - 1), MAX_PIXELS)
    fx = np.interp(xs[0] + (np.arange(width) + 0.5) * (xs[-1] - xs[0]) / width, xs, np.arange(len(xs)))
    fy = np.interp(ys[0] + (np.arange(height) + 0.5) * (ys[-1] - ys[0]) / height, ys, np.arange(len(ys)))
    (i0, ty), (j0, tx) = _between(fy, len(ys)), _between(fx, len(xs))
    return _bilinear(np.ascontiguousarray(rgb, dtype=np.float32), i0, ty, j0, tx)


@numba.njit(cache=True, nogil=True)
def _bilinear(rgb, i0, ty, j0, tx):
    """``rgb`` ``(ny, nx, 3)`` float32 interpolated at the rows ``i0 + ty`` and columns
    ``j0 + tx`` (one axis at a time, in float32), rounded to ``(H, W, 3)`` uint8."""
    one = np.float32(1.0)
    h, w = len(i0), len(j0)
    out = np.empty((h, w, 3), dtype=np.uint8)
    row = np.empty((rgb.shape[1], 3), dtype=np.float32)
    for p in range(h):
        a, b = one - ty[p], ty[p]
        for q in range(rgb.shape[1]):
            for c in range(3):
                row[q, c] = rgb[i0[p], q, c] * a + rgb[i0[p] + 1, q, c] * b
        for q in range(w):
            a2, b2 = one - tx[q], tx[q]
            for c in range(3):
                v = np.rint(row[j0[q], c] * a2 + row[j0[q] + 1, c] * b2)
                out[p, q, c] = 0 if v < 0 else (255 if v > 255 else np.uint8(v))
    return out


def contour_lines(surface: Surface, levels: int = 16, depth: float | None = None,
                  tolerance: float | None = None) -> np.ndarray:  # fmt: skip
    """Contour lines of the display level at ``levels`` evenly spaced levels, as
    ``(K, 2, 3)`` float32 segments, m: on the ground (z = 0), or at the 3D surface's
    height if ``depth`` is given (a level ``v`` lies at ``(v - 1) depth``). Marching
    squares (:func:`_squares`): a segment for each grid cell a level crosses, its ends
    interpolated linearly on the cell's edges.

    With a ``tolerance``, m, the segments are joined into lines where they share a
    crossing of a cell's edge, and each line is thinned by Ramer-Douglas-Peucker to
    within ``tolerance`` (in x and y) of every crossing it drops (:func:`_thinned`):
    the lines keep their ends and their points are crossings; a closed line stays
    closed."""
    values = np.linspace(0.0, 1.0, levels + 2)[1:-1]
    level = np.ascontiguousarray(surface.level(), dtype=np.float64)
    xs, ys = np.asarray(surface.xs, dtype=np.float64), np.asarray(surface.ys, dtype=np.float64)
    heights = np.zeros(len(values)) if depth is None else (values - 1.0) * depth
    segments, crossings = _squares(level, xs, ys, values, heights)
    if tolerance is None:
        return segments
    return _thinned(segments.reshape(-1, 3), crossings, 2 * len(values) * level.size, float(tolerance))


@numba.njit(cache=True, nogil=True)
def _thinned(ends, ids, n_points, tolerance):
    """The thinned lines of :func:`contour_lines`, ``(K', 2, 3)`` float32: segment
    ``s`` joins the crossings ``ids[s]`` (of ``n_points``), its ends at ``ends[2 s]``
    and ``ends[2 s + 1]``. A crossing shared by more than two segments (none, from
    marching squares) is kept, and lines stop there."""
    k = len(ids)
    degree = np.zeros(n_points, np.uint8)  # segments at each crossing (2 or fewer: the first two kept)
    touching = np.empty((n_points, 2), np.int32)
    for s in range(k):
        for e in range(2):
            p = ids[s, e]
            if degree[p] < 2:
                touching[p, degree[p]] = s
            if degree[p] < 255:
                degree[p] += 1
    used = np.zeros(k, np.bool_)
    out = np.empty((k, 2, 3), np.float32)
    count = 0
    line = np.empty(k + 1, np.int64)  # a line's points, as indices into ends
    keep = np.empty(k + 1, np.bool_)
    stack = np.empty((k + 1, 2), np.int64)
    for sweep in range(2):  # lines with an end first, then the closed ones
        for s0 in range(k):
            if used[s0]:
                continue
            # Start at an end of s0 that is a line's end (or anywhere, on the second sweep).
            e0 = -1
            for e in range(2):
                if degree[ids[s0, e]] != 2:
                    e0 = e
                    break
            if e0 < 0:
                if sweep == 0:
                    continue
                e0 = 0
            n = 0
            line[n] = 2 * s0 + e0
            n += 1
            s, e = s0, e0
            while True:  # walk: leave by s's other end
                used[s] = True
                p = ids[s, 1 - e]
                line[n] = 2 * s + 1 - e
                n += 1
                if degree[p] != 2:
                    break
                nxt = -1
                for q in range(2):
                    if not used[touching[p, q]]:
                        nxt = touching[p, q]
                        break
                if nxt < 0:  # back at the start of a closed line
                    break
                s = nxt
                e = 0 if ids[s, 0] == p else 1
            # Ramer-Douglas-Peucker over line[0:n].
            for i in range(n):
                keep[i] = False
            keep[0] = True
            keep[n - 1] = True
            stack[0, 0], stack[0, 1] = 0, n - 1
            top = 1
            while top > 0:
                top -= 1
                i0, i1 = stack[top, 0], stack[top, 1]
                if i1 - i0 < 2:
                    continue
                ax, ay = ends[line[i0], 0], ends[line[i0], 1]
                bx, by = ends[line[i1], 0], ends[line[i1], 1]
                dx, dy = bx - ax, by - ay
                length = math.sqrt(dx * dx + dy * dy)
                far, at = -1.0, i0 + 1
                for i in range(i0 + 1, i1):
                    px, py = ends[line[i], 0] - ax, ends[line[i], 1] - ay
                    if length > 0.0:
                        d = abs(dx * py - dy * px) / length
                    else:  # a closed line's chord: the distance from its start
                        d = math.sqrt(px * px + py * py)
                    if d > far:
                        far, at = d, i
                if far > tolerance:
                    keep[at] = True
                    stack[top, 0], stack[top, 1] = i0, at
                    stack[top + 1, 0], stack[top + 1, 1] = at, i1
                    top += 2
            last = line[0]
            for i in range(1, n):
                if keep[i]:
                    for c in range(3):
                        out[count, 0, c] = ends[last, c]
                        out[count, 1, c] = ends[line[i], c]
                    count += 1
                    last = line[i]
    return out[:count].copy()


_EDGES = np.array([  # per marching-squares case: the edges its one or two segments join (-1: none)
    [-1, -1, -1, -1], [3, 0, -1, -1], [0, 1, -1, -1], [3, 1, -1, -1], [1, 2, -1, -1], [3, 0, 1, 2],
    [0, 2, -1, -1], [3, 2, -1, -1], [2, 3, -1, -1], [0, 2, -1, -1], [0, 1, 2, 3], [1, 2, -1, -1],
    [1, 3, -1, -1], [0, 1, -1, -1], [3, 0, -1, -1], [-1, -1, -1, -1],
], dtype=np.int64)  # fmt: skip
"""Edges 0 bottom (corners 0-1), 1 right (1-2), 2 top (3-2), 3 left (0-3) of a cell
whose corners 0-3 run (i, j), (i, j+1), (i+1, j+1), (i+1, j); bit k of the case is set
when corner k is at or above the level. The saddles (5, 10) as if the cell's centre
were below the level; :func:`_squares` swaps them when it is not."""


@numba.njit(cache=True, nogil=True)
def _squares(level, xs, ys, values, heights):
    """The segments of :func:`contour_lines`, cell by cell in row-major order, each
    cell's levels in turn (``values`` rising), and the ids of their ends' crossings
    ``(K, 2)`` int64 (one id per level and edge of the grid: the two cells that share an
    edge give its crossing the same id). A cell with a corner that is not finite has
    none."""
    ny, nx = level.shape
    count = 0
    out = np.empty((0, 2, 3), dtype=np.float32)
    ids = np.empty((0, 2), dtype=np.int64)
    for pass_ in range(2):  # count, then fill
        if pass_ == 1:
            out = np.empty((count, 2, 3), dtype=np.float32)
            ids = np.empty((count, 2), dtype=np.int64)
            count = 0
        for i in range(ny - 1):
            for j in range(nx - 1):
                a, b, c, d = level[i, j], level[i, j + 1], level[i + 1, j + 1], level[i + 1, j]
                if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c) and math.isfinite(d)):
                    continue
                lo, hi = min(min(a, b), min(c, d)), max(max(a, b), max(c, d))
                for k in range(len(values)):
                    v = values[k]
                    if v > hi:
                        break
                    if v <= lo:
                        continue
                    case = (a >= v) * 1 + (b >= v) * 2 + (c >= v) * 4 + (d >= v) * 8
                    edges = _EDGES[case]
                    if (case == 5 or case == 10) and (a + b + c + d) / 4.0 >= v:  # the centre above:
                        edges = _EDGES[15 - case]  # the saddle's other pairing of its edges
                    for s in range(2):
                        if edges[2 * s] < 0:
                            break
                        if pass_ == 1:
                            for end in range(2):
                                e = edges[2 * s + end]
                                if e == 0:
                                    x, y = xs[j] + (v - a) / (b - a) * (xs[j + 1] - xs[j]), ys[i]
                                elif e == 1:
                                    x, y = xs[j + 1], ys[i] + (v - b) / (c - b) * (ys[i + 1] - ys[i])
                                elif e == 2:
                                    x, y = xs[j] + (v - d) / (c - d) * (xs[j + 1] - xs[j]), ys[i + 1]
                                else:
                                    x, y = xs[j], ys[i] + (v - a) / (d - a) * (ys[i + 1] - ys[i])
                                out[count, end, 0], out[count, end, 1], out[count, end, 2] = x, y, heights[k]
                                # The crossing's id: its level, its edge (the bottom or
                                # left edge of a node's cell), horizontal or vertical.
                                if e == 0:
                                    node, vertical = i * nx + j, 0
                                elif e == 1:
                                    node, vertical = i * nx + j + 1, 1
                                elif e == 2:
                                    node, vertical = (i + 1) * nx + j, 0
                                else:
                                    node, vertical = i * nx + j, 1
                                ids[count, end] = 2 * (k * ny * nx + node) + vertical
                        count += 1
    return out, ids


def field_arrows(surface: Surface, model: FieldModel, scene: Scene, spacing: float | None = None) -> np.ndarray:
    """Arrows along the field's force (attraction and repulsion, every obstacle known)
    on a grid ``spacing`` m apart (default: 20 arrows along the longer side), each 0.6
    of the spacing long, as ``(A, 2, 3)`` float32 segments (a shaft and two barbs each);
    none inside an obstacle or where the force vanishes."""
    xmin, xmax, ymin, ymax = scene.bounds
    spacing = spacing or max(xmax - xmin, ymax - ymin) / 20
    gx, gy = np.meshgrid(np.arange(xmin + spacing / 2, xmax, spacing), np.arange(ymin + spacing / 2, ymax, spacing))
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    for o in scene.obstacles:
        points = points[np.hypot(points[:, 0] - o.x, points[:, 1] - o.y) > o.radius]
    force = evaluate(model, points).field
    norm = np.hypot(force[:, 0], force[:, 1])
    keep = norm > 1e-9
    points, unit = points[keep], force[keep] / norm[keep, None]
    half = 0.3 * spacing * unit
    tail, tip = points - half, points + half
    side = np.column_stack([-unit[:, 1], unit[:, 0]])
    barb = 0.35 * 0.6 * spacing
    left, right = tip - barb * (unit - 0.6 * side), tip - barb * (unit + 0.6 * side)
    segs = np.stack([np.stack([tail, tip], 1), np.stack([tip, left], 1), np.stack([tip, right], 1)], 1)
    out = np.zeros((len(points) * 3, 2, 3), dtype=np.float32)
    out[:, :, :2] = segs.reshape(-1, 2, 2)
    out[:, :, 2] = 0.1
    return out


def height_field(
    surface: Surface, depth: float, colormap: str = COLORMAP, basins: Basins | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` m, faces ``(F, 3)`` and vertex colours ``(V, 4)`` uint8 of the
    3D surface drawn below the ground: height ``-depth`` at the lowest potential up to 0
    at the highest, by the display level (:class:`Display`), coloured by the same
    level, trapped basins tinted."""
    from matplotlib import colormaps

    level = surface.level()
    gx, gy = np.meshgrid(surface.xs, surface.ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), (level.ravel() - 1.0) * depth])
    ny, nx = level.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    colors = colormaps[colormap](level.ravel()) * 255
    if basins is not None:
        label = basins.label.ravel()
        for k in range(1, len(basins.sinks) + 1):
            tint = np.array([*TRAP_COLORS[(k - 1) % len(TRAP_COLORS)], 255.0])
            colors[label == k] = (1 - TRAP_ALPHA) * colors[label == k] + TRAP_ALPHA * tint
    return vertices, faces, colors.astype(np.uint8)


def height_at(surface: Surface, depth: float, points: np.ndarray) -> np.ndarray:
    """Heights of the 3D surface, m, at ``points`` ``(K, 2)``, interpolated between
    grid points as the mesh's triangles are (bilinear is within a hair of them)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    level = surface.level()
    fx = np.interp(points[:, 0], surface.xs, np.arange(len(surface.xs)))
    fy = np.interp(points[:, 1], surface.ys, np.arange(len(surface.ys)))
    j0 = np.minimum(fx.astype(int), len(surface.xs) - 2)
    i0 = np.minimum(fy.astype(int), len(surface.ys) - 2)
    tx, ty = fx - j0, fy - i0
    v = (level[i0, j0] * (1 - tx) + level[i0, j0 + 1] * tx) * (1 - ty) + (
        level[i0 + 1, j0] * (1 - tx) + level[i0 + 1, j0 + 1] * tx
    ) * ty
    return (v - 1.0) * depth


def solves_for(scene: Scene, planner: str | Planner, overrides: dict | None) -> list:
    """What the map of ``planner`` on ``scene`` solves, solved in this process (the
    server, where the flights solve the same: one solve for both), to hand to
    :func:`draw` in the worker (:meth:`~apf_viz.planning.planner.Planner.map_solves`)."""
    name = adopt(planner)
    v = make_vehicle(scene, name, overrides)
    return get_planner(name).map_solves(scene.bounds, scene.obstacle_array(), scene.goal, v.params,
                                        v.quadrotor.body_radius)  # fmt: skip


@functools.cache
def _beside() -> concurrent.futures.ThreadPoolExecutor:
    """The thread that draws a map's contour lines while :func:`draw` draws its basins
    and heat map (the compiled loops of both let go of the GIL): on the benchmark's map,
    the contours' 1.5 ms are then hidden behind the basins' and heat map's 3.2 ms."""
    return concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="apf-viz-contours")


def draw(scene: Scene, planner: str | Planner, overrides: dict | None, options: MapOptions,
         solves: list | tuple = ()) -> Drawn:  # fmt: skip
    """Everything the view sends for a map, computed in one call (the app runs it in
    a worker process, so the server's threads never wait on it). ``planner`` is a name,
    or the planner itself, which travels to the worker with the work (a planner
    registered in a user's script only is not registered there: :func:`~apf_viz.planning.adopt`).
    ``solves``: maps solved already (:func:`solves_for`), kept here first, so that the
    map does not solve them again."""
    for key, solved in solves:
        SOLVES.put(key, *solved)
    planner = adopt(planner)
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = (now - clock) * 1e3
        clock = now

    surf = compute(scene, planner, overrides, resolution=options.resolution)
    lap("potential")
    depth = options.depth if options.relief else None
    lines = None
    if options.contours:  # on a thread of their own, beside the basins and the heat map
        lines = _beside().submit(contour_lines, surf, depth=depth, tolerance=CONTOUR_TOLERANCE * surf.cell)
    basin = basins(surf, scene)
    lap("basins")
    shown = basin if options.basins else None
    image = ground_map(surf, shown, heat=options.heat) if not options.relief else np.zeros((1, 1, 3), np.uint8)
    jpeg = as_jpeg(image) if not options.relief else b""
    lap("heat_map")
    contours = lines.result() if lines is not None else np.zeros((0, 2, 3), np.float32)
    lap("contours")
    arrows = np.zeros((0, 2, 3))
    if options.arrows and get_planner(planner).arrows:  # a planner steered by a map of its own: no field arrows
        arrows = field_arrows(surf, model_of(scene, planner, overrides), scene)
    lap("arrows")
    glb = None
    if options.glb or options.relief:
        import trimesh

        vertices, faces, colors = height_field(surf, options.depth, basins=shown)
        buf = io.BytesIO()
        trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False).export(buf, file_type="glb")
        glb = buf.getvalue()
    lap("glb")

    def placed(points: np.ndarray) -> np.ndarray:
        if not len(points):
            return np.zeros((0, 3))
        z = height_at(surf, options.depth, points) + 0.6 if options.relief else np.full(len(points), 0.6)
        return np.column_stack([points, z])

    return Drawn(surf, basin, image, contours, np.asarray(arrows, dtype=np.float32), glb, placed(surf.minima),
                 placed(surf.saddles), colour_bar(surf), options, timings, jpeg)  # fmt: skip


def as_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """``image`` ``(H, W, 3)`` uint8 as JPEG bytes, by Pillow directly: a 300 x 300 map
    in some 0.4 ms, where the route through imageio that viser takes without OpenCV
    took 4.4 ms, most of it finding its plugin."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buf, format="jpeg", quality=quality)
    return buf.getvalue()
