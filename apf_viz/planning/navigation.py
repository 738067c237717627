"""Navigation fields without local minima, on a grid of the obstacles a vehicle knows.

Two fields serve the planners that cannot be trapped:

- :func:`harmonic`: a harmonic potential (Laplace's equation, Connolly, Burns and
  Weiss 1990; Kim and Khosla 1992). With the obstacles and the world's edge held at 0
  and the goal at 1, the discrete solution has no local maximum but the goal (the
  maximum principle: each free node is the mean of its four neighbours), so climbing it
  reaches the goal from every node that is connected to it. Solved with
  ``scipy.sparse`` (a sparse LU factorisation).
- :func:`geodesic`: the length of the shortest path to the goal from every node (a
  wavefront, Dijkstra over 16 moves), the unknown taken as free; descending it follows
  the shortest path. Nodes inside the inflated obstacles are crossed at a high cost,
  so the field is defined everywhere and falls out of them.

:func:`sample` gives a field's value and gradient anywhere (bilinear between nodes),
in a compiled loop. Far from the goal a harmonic potential is nearly flat (it falls
like a power of the distance, and exponentially along corridors): the planners use
only the *direction* of its gradient, whose magnitude does not matter.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import cast

import numba
import numpy as np
import scipy.sparse as sparse
import scipy.sparse.linalg as sparse_linalg
from scipy import ndimage

MOVES = np.array([(di, dj) for di in range(-2, 3) for dj in range(-2, 3)
                   if (di, dj) != (0, 0) and math.gcd(abs(di), abs(dj)) == 1], dtype=np.int64)  # fmt: skip
"""The 16 grid moves (8 neighbours and 8 knight's moves)."""


@numba.njit(cache=True)
def mark_blocked(xs, ys, obstacles, clearance, free):
    """Mark the nodes of the grid ``xs`` x ``ys`` (m, evenly spaced) within ``clearance``,
    m, of an obstacle's surface (``obstacles`` ``(M, 3)``: x, y, radius in m) as not
    ``free`` (``(ny, nx)`` bool, changed in place): each obstacle only on the window of
    nodes its inflated disc covers. The navigation grids and the solvability check's
    occupancy map are both marked so."""
    cell = xs[1] - xs[0] if len(xs) > 1 else 1.0
    for k in range(obstacles.shape[0]):
        cx, cy, r = obstacles[k, 0], obstacles[k, 1], obstacles[k, 2] + clearance
        j0 = max(0, int(math.floor((cx - r - xs[0]) / cell)))
        j1 = min(len(xs) - 1, int(math.ceil((cx + r - xs[0]) / cell)))
        i0 = max(0, int(math.floor((cy - r - ys[0]) / cell)))
        i1 = min(len(ys) - 1, int(math.ceil((cy + r - ys[0]) / cell)))
        for i in range(i0, i1 + 1):
            dy = ys[i] - cy
            for j in range(j0, j1 + 1):
                dx = xs[j] - cx
                if dx * dx + dy * dy < r * r:
                    free[i, j] = False


@dataclass(frozen=True)
class NavGrid:
    """Nodes ``cell`` m apart over the world's bounds, and which are blocked."""

    x0: float
    """x of the first column, m."""
    y0: float
    """y of the first row, m."""
    cell: float
    """Spacing, m."""
    blocked: np.ndarray
    """``(ny, nx)`` bool: within the inflated obstacles (row ``i`` at ``y0 + i cell``)."""

    @property
    def shape(self) -> tuple[int, int]:
        ny, nx = self.blocked.shape
        return int(ny), int(nx)

    def node(self, x: float, y: float) -> tuple[int, int]:
        """The nearest node ``(row, column)`` to ``(x, y)``, m, inside the grid."""
        ny, nx = self.shape
        i = min(max(int(round((y - self.y0) / self.cell)), 0), ny - 1)
        j = min(max(int(round((x - self.x0) / self.cell)), 0), nx - 1)
        return i, j


def nav_grid(bounds: tuple[float, float, float, float], obstacles: np.ndarray, inflate: float, cell: float) -> NavGrid:
    """The grid over ``bounds`` with the nodes within ``inflate`` m of an obstacle's
    surface blocked (``obstacles`` ``(M, 3)``: x, y, radius in m)."""
    xmin, xmax, ymin, ymax = bounds
    nx, ny = int(math.floor((xmax - xmin) / cell)) + 1, int(math.floor((ymax - ymin) / cell)) + 1
    xs, ys = xmin + cell * np.arange(nx), ymin + cell * np.arange(ny)
    free = np.ones((ny, nx), dtype=bool)
    mark_blocked(xs, ys, np.asarray(obstacles, dtype=float).reshape(-1, 3), inflate, free)
    return NavGrid(float(xmin), float(ymin), float(cell), ~free)


def harmonic(grid: NavGrid, goal: tuple[float, float]) -> np.ndarray:
    """The harmonic potential ``psi`` ``(ny, nx)``: 1 at the goal's node, 0 at blocked
    nodes and on the world's edge, and at every other node the mean of its four
    neighbours (the 5-point Laplacian, ``nabla^2 psi = 0``). Nodes cut off from the goal
    are 0. Solved as one sparse linear system (LU, ``scipy.sparse.linalg.splu``)."""
    ny, nx = grid.shape
    fixed = grid.blocked.copy()
    fixed[0, :] = fixed[-1, :] = fixed[:, 0] = fixed[:, -1] = True  # the edge held at 0 (high)
    gi, gj = grid.node(*goal)
    fixed[gi, gj] = True
    psi = np.zeros((ny, nx))
    psi[gi, gj] = 1.0
    unknown = np.flatnonzero(~fixed.ravel())
    if len(unknown) == 0:
        return psi
    index = np.full(ny * nx, -1, dtype=np.int64)
    index[unknown] = np.arange(len(unknown))
    rows_, cols_ = np.divmod(unknown, nx)
    entries_r, entries_c, entries_v = [np.arange(len(unknown))], [np.arange(len(unknown))], [np.full(len(unknown), 4.0)]
    rhs = np.zeros(len(unknown))
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        flat = (rows_ + di) * nx + (cols_ + dj)  # unknown nodes are interior: their neighbours exist
        neighbour = index[flat]
        inside = neighbour >= 0
        entries_r.append(np.flatnonzero(inside))
        entries_c.append(neighbour[inside])
        entries_v.append(-np.ones(int(inside.sum())))
        rhs += psi.ravel()[flat]  # a fixed neighbour: 1 at the goal, 0 elsewhere
    matrix = sparse.csc_matrix(
        (np.concatenate(entries_v), (np.concatenate(entries_r), np.concatenate(entries_c))),
        shape=(len(unknown), len(unknown)),
    )
    solution = sparse_linalg.splu(matrix, permc_spec="MMD_ATA").solve(rhs)
    out = psi.ravel()
    out[unknown] = np.maximum(solution, 0.0)  # rounding can dip a hair below 0 far away
    return out.reshape(ny, nx)


def geodesic(grid: NavGrid, goal: tuple[float, float], cost: np.ndarray | None = None) -> np.ndarray:
    """The cheapest path's cost to the goal from every node, m ``(ny, nx)``, over 16
    moves: a move costs its length times the larger of its two nodes' ``cost``
    (default: 1 at free nodes, :data:`BLOCKED_COST` at blocked ones: no route crosses
    an obstacle where a free one exists). Each blocked node then takes its nearest free
    node's value plus a gentle rise (:func:`_sloped`), so that the field is defined
    everywhere and a vehicle pushed into an inflated obstacle is led straight out of it."""
    if cost is None:
        cost = np.where(grid.blocked, BLOCKED_COST, 1.0)
    gi, gj = grid.node(*goal)
    field = _dijkstra(np.ascontiguousarray(cost, dtype=float), gi, gj, grid.cell, MOVES)
    return _sloped(field, grid)


BLOCKED_SLOPE = 4.0
"""How fast a geodesic field rises into an inflated obstacle, m per m (the dearest free
node's cost): the field a vehicle samples beside an obstacle leads along the route and a
little away from the obstacle, where the crossing's cost itself would swamp the route."""


def _sloped(field: np.ndarray, grid: NavGrid) -> np.ndarray:
    """``field`` with each blocked node's value replaced by its nearest free node's plus
    :data:`BLOCKED_SLOPE` times the distance to it: the routes are those of the costs
    (no free path crosses an obstacle), the field's slope beside an obstacle a gentle one
    (interpolated between a free node and a blocked one, a crossing's cost of
    :data:`BLOCKED_COST` a metre would point the vehicle straight away from the
    obstacle, whatever the route)."""
    blocked = grid.blocked
    if not blocked.any() or blocked.all():
        return field
    distance, (ii, jj) = cast(tuple[np.ndarray, np.ndarray],
                              ndimage.distance_transform_edt(blocked, return_indices=True))  # fmt: skip
    out = field.copy()
    out[blocked] = field[ii[blocked], jj[blocked]] + BLOCKED_SLOPE * grid.cell * distance[blocked]
    return out


BLOCKED_COST = 1e6
"""How many times a metre through an inflated obstacle costs more than one through free
space: more than any detour through free space can cost (a maze's way round to the
cell beyond a wall can be a hundred times the wall's thickness), so that the cheapest
path never crosses an obstacle where a free one exists, and still finite, so that a
vehicle pushed into an inflated obstacle is led straight out of it."""


@numba.njit(cache=True)
def _dijkstra(cost, gi, gj, cell, moves):
    ny, nx = cost.shape
    dist = np.full((ny, nx), np.inf)
    lengths = cell * np.sqrt((moves[:, 0] * moves[:, 0] + moves[:, 1] * moves[:, 1]).astype(np.float64))
    dist[gi, gj] = 0.0
    heap = [(0.0, gi * nx + gj)]
    while heap:
        d, node = heapq.heappop(heap)
        i, j = node // nx, node % nx
        if d > dist[i, j]:
            continue
        for m in range(moves.shape[0]):
            a, b = i + moves[m, 0], j + moves[m, 1]
            if a < 0 or b < 0 or a >= ny or b >= nx:
                continue
            nd = d + lengths[m] * max(cost[i, j], cost[a, b])
            if nd < dist[a, b]:
                dist[a, b] = nd
                heapq.heappush(heap, (nd, a * nx + b))
    return dist


def connected(grid: NavGrid, a: tuple[float, float], b: tuple[float, float]) -> bool:
    """Are the free nodes nearest ``a`` and ``b`` in one free region (8-connected)?"""
    labels, _count = cast(tuple[np.ndarray, int], ndimage.label(~grid.blocked, structure=np.ones((3, 3), dtype=bool)))
    la, lb = _label_near(labels, grid, a), _label_near(labels, grid, b)
    return la > 0 and la == lb


def _label_near(labels: np.ndarray, grid: NavGrid, p: tuple[float, float], reach: int = 6) -> int:
    """The label of the free node nearest ``p`` within ``reach`` nodes (0: none)."""
    i, j = grid.node(*p)
    ny, nx = labels.shape
    best, label = math.inf, 0
    for a in range(max(0, i - reach), min(ny, i + reach + 1)):
        for b in range(max(0, j - reach), min(nx, j + reach + 1)):
            if labels[a, b]:
                d = (a - i) ** 2 + (b - j) ** 2
                if d < best:
                    best, label = d, int(labels[a, b])
    return label


@numba.njit(cache=True, nogil=True)
def sample(field, x0, y0, cell, x, y):
    """The bilinear interpolation of ``field`` ``(ny, nx)`` (nodes ``cell`` m apart from
    ``(x0, y0)``) at ``(x, y)``, m, and its gradient, per m: ``(value, dvalue/dx,
    dvalue/dy)``. Outside the grid, the nearest cell's patch."""
    ny, nx = field.shape
    u, v = (x - x0) / cell, (y - y0) / cell
    j = min(max(int(math.floor(u)), 0), nx - 2)
    i = min(max(int(math.floor(v)), 0), ny - 2)
    fu, fv = u - j, v - i
    a, b, c, d = field[i, j], field[i, j + 1], field[i + 1, j], field[i + 1, j + 1]
    value = a * (1 - fu) * (1 - fv) + b * fu * (1 - fv) + c * (1 - fu) * fv + d * fu * fv
    gx = ((b - a) * (1 - fv) + (d - c) * fv) / cell
    gy = ((c - a) * (1 - fu) + (d - b) * fu) / cell
    return value, gx, gy


def sample_many(field: np.ndarray, grid: NavGrid, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`sample`'s value at every point of ``x``, ``y`` (any equal shapes, m), at once."""
    ny, nx = field.shape
    u, v = (np.asarray(x, dtype=float) - grid.x0) / grid.cell, (np.asarray(y, dtype=float) - grid.y0) / grid.cell
    j = np.clip(np.floor(u).astype(np.int64), 0, nx - 2)
    i = np.clip(np.floor(v).astype(np.int64), 0, ny - 2)
    fu, fv = u - j, v - i
    a, b, c, d = field[i, j], field[i, j + 1], field[i + 1, j], field[i + 1, j + 1]
    return a * (1 - fu) * (1 - fv) + b * fu * (1 - fv) + c * (1 - fu) * fv + d * fu * fv


def route(
    field: np.ndarray, grid: NavGrid, start: tuple[float, float], ascending: bool, steps: int = 4000
) -> np.ndarray:
    """The nodes from ``start`` to the field's extremum, moving each time to the best of
    the 8 neighbours (up for a harmonic ``psi``, down for a geodesic distance), as
    ``(K, 2)`` positions, m: the route a navigation field leads along (for drawing)."""
    i, j = grid.node(*start)
    sign = 1.0 if ascending else -1.0
    ny, nx = grid.shape
    out = [(i, j)]
    for _ in range(steps):
        best, where = sign * field[i, j], None
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di or dj) and 0 <= a < ny and 0 <= b < nx and sign * field[a, b] > best:
                    best, where = sign * field[a, b], (a, b)
        if where is None:
            break
        i, j = where
        out.append(where)
    nodes = np.array(out, dtype=float)
    return np.column_stack([grid.x0 + grid.cell * nodes[:, 1], grid.y0 + grid.cell * nodes[:, 0]])
