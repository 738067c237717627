"""Is a scene solvable? The shortest collision-free path for the airframe, measured.

A scene is *solvable* when a path exists from the start to the goal for a disc of the
airframe's half-size (:attr:`~apf_viz.vehicle.quadrotor.QuadrotorParams.body_radius`) plus a
margin (default 0.5 m), inside the world's bounds: every point of the path at least
``clearance = body_radius + margin`` from every obstacle's surface, and inside the
closed box of the bounds (where a vehicle's centre may fly; see ``out_of_bounds``).

How it is measured (:func:`check`):

1. An occupancy map on a grid of ``cell`` m over the bounds: a node is free when its
   exact distance to every obstacle's surface is at least ``clearance``; the free
   region holding the start is labelled with ``scipy.ndimage.label``, and the goal
   must be in it (a quick no).
2. The shortest path on the grid (A* over 16 neighbours, a compiled loop), from the
   start's node to the nearest free node within the goal's tolerance of the goal.
3. Shortened: from each waypoint, the furthest later one that can be reached in a
   straight segment that is checked exactly against every disc (the segment's
   distance to each centre at least its radius plus ``clearance``), then each
   remaining corner pulled towards the straight line of its neighbours while both of
   its segments stay exactly clear. A grid path that cannot be made exactly clear (a
   step between two free nodes grazing a disc between them) is sought again on a grid
   of half the spacing, down to :data:`MIN_CELL_M`.

The path returned has been checked against the discs exactly, not only on the grid: a
scene is called solvable only with such a path. A scene whose grid has no path, or
whose grid path cannot be made exactly clear, is called unsolvable (a passage
narrower than a grid cell can be missed; :func:`exact_shortest` measures how close the
lengths are to the true shortest path where it can be computed exactly).

If the start or the goal is itself closer to an obstacle than ``clearance`` (a scene
file may put the start 0.5 m from an obstacle), the margin is reduced to what they
allow, and the margin used is reported.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import cast

import numba
import numpy as np
from scipy import ndimage

from apf_viz.planning.navigation import MOVES, mark_blocked
from apf_viz.vehicle.quadrotor import QuadrotorParams
from apf_viz.worlds.scene import Scene

MARGIN_M = 0.5
"""Room kept round the airframe, m (beyond its half-size, 0.48 m)."""
CELL_M = 0.25
"""Grid spacing of the occupancy map, m."""
MIN_CELL_M = 0.1
"""The finest grid tried, m: where a path on the grid cannot be made exactly clear (a
step between two free nodes can graze a disc between them, beside a wavy wall of
touching discs), the grid is halved and the path sought again, down to this."""


@dataclass(frozen=True)
class Solvability:
    """What :func:`check` found for a scene."""

    solvable: bool
    shortest_m: float | None
    """Length of the shortest path found, m (None when unsolvable)."""
    path: np.ndarray
    """Its waypoints ``(K, 2)``, m, from the start to the goal (``(0, 2)`` when unsolvable)."""
    margin_m: float
    """The margin kept beyond the airframe's half-size, m."""
    clearance_m: float
    """Half-size plus margin: the least distance to every surface, m."""
    cell_m: float
    reason: str = ""
    """Why a scene is unsolvable ("" when it is solvable)."""


def _surface_distance(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` ``(K, 2)`` to the nearest obstacle surface, m."""
    if len(obstacles) == 0:
        return np.full(len(points), np.inf)
    d = np.hypot(points[:, None, 0] - obstacles[None, :, 0], points[:, None, 1] - obstacles[None, :, 1])
    return (d - obstacles[None, :, 2]).min(axis=1)


def check(
    scene: Scene,
    margin: float = MARGIN_M,
    cell: float = CELL_M,
    body_radius: float | None = None,
) -> Solvability:
    """Whether ``scene`` is solvable for the airframe plus ``margin``, m, and the length
    of its shortest path (see the module's docstring)."""
    body = QuadrotorParams().body_radius if body_radius is None else body_radius
    if scene.overrides.get("quadrotor") and body_radius is None:
        body = scene.params("quadrotor").body_radius
    obstacles = scene.obstacle_array()
    start, goal = np.asarray(scene.start, dtype=float), np.asarray(scene.goal, dtype=float)
    ends = _surface_distance(np.array([start, goal]), obstacles)
    margin = max(0.0, min(margin, float(ends.min()) - body - 1e-6))
    clearance = body + margin
    unsolvable = Solvability(False, None, np.zeros((0, 2)), margin, clearance, cell)

    xmin, xmax, ymin, ymax = scene.bounds
    nx, ny = int(math.floor((xmax - xmin) / cell)) + 1, int(math.floor((ymax - ymin) / cell)) + 1
    xs, ys = xmin + cell * np.arange(nx), ymin + cell * np.arange(ny)
    free = np.ones((ny, nx), dtype=bool)
    mark_blocked(xs, ys, obstacles, clearance, free)

    si, sj = _nearest_free(free, xs, ys, start, 2 * cell)
    goal_nodes = _goal_nodes(free, xs, ys, goal, scene.goal_tolerance)
    if si < 0:
        return _with(unsolvable, "the start has no free grid node near it")
    if not goal_nodes:
        return _with(unsolvable, "no free grid node within the goal's tolerance")
    labels, _count = cast(tuple[np.ndarray, int], ndimage.label(free, structure=np.ones((3, 3), dtype=bool)))
    region = labels[si, sj]
    goal_nodes = [(i, j) for i, j in goal_nodes if labels[i, j] == region]
    if not goal_nodes:
        return _with(unsolvable, "the goal is not in the start's free region")

    target = np.zeros_like(free)
    for i, j in goal_nodes:
        target[i, j] = True
    nodes = _astar(free, target, si, sj, goal, xs, ys)
    if nodes is None:
        return _with(unsolvable, "no path on the grid")
    raw = np.column_stack([xs[nodes[:, 1]], ys[nodes[:, 0]]])
    end = goal if free_point(goal, obstacles, clearance) else raw[-1]
    raw = np.vstack([start, raw[1:-1], end]) if len(raw) > 1 else np.vstack([start, end])
    path = _shortened(raw, obstacles, clearance)
    if path is None and cell > MIN_CELL_M:  # a step between free nodes grazed a disc: look closer
        return check(scene, margin, cell / 2, body)
    if path is None:
        return _with(unsolvable, "the grid path could not be made exactly clear")
    path = _pulled(path, obstacles, clearance, (xmin, xmax, ymin, ymax))
    if not path_is_clear(path, obstacles, clearance, scene.bounds):
        return _with(unsolvable, "the shortened path failed the exact check")
    return Solvability(True, float(np.hypot(*np.diff(path, axis=0).T).sum()), path, margin, clearance, cell)


def _with(s: Solvability, reason: str) -> Solvability:
    return Solvability(s.solvable, s.shortest_m, s.path, s.margin_m, s.clearance_m, s.cell_m, reason)


def free_point(p: np.ndarray, obstacles: np.ndarray, clearance: float) -> bool:
    """Is the point ``p`` at least ``clearance`` from every obstacle's surface?"""
    return bool(_surface_distance(np.asarray(p, dtype=float).reshape(1, 2), obstacles)[0] >= clearance - 1e-9)


def _nearest_free(free, xs, ys, p, reach):
    """The free grid node nearest ``p`` within ``reach`` m, or (-1, -1)."""
    cell = xs[1] - xs[0]
    j0, i0 = int(round((p[0] - xs[0]) / cell)), int(round((p[1] - ys[0]) / cell))
    best, where = math.inf, (-1, -1)
    k = int(math.ceil(reach / cell))
    for i in range(max(0, i0 - k), min(len(ys), i0 + k + 1)):
        for j in range(max(0, j0 - k), min(len(xs), j0 + k + 1)):
            d = math.hypot(xs[j] - p[0], ys[i] - p[1])
            if free[i, j] and d < best and d <= reach:
                best, where = d, (i, j)
    return where


def _goal_nodes(free, xs, ys, goal, tolerance):
    """The free grid nodes within ``tolerance`` of ``goal`` (at least the nearest free node
    within a cell of the tolerance, so a small tolerance still has one)."""
    cell = xs[1] - xs[0]
    reach = max(tolerance, cell)
    k = int(math.ceil(reach / cell))
    j0, i0 = int(round((goal[0] - xs[0]) / cell)), int(round((goal[1] - ys[0]) / cell))
    out = []
    for i in range(max(0, i0 - k), min(len(ys), i0 + k + 1)):
        for j in range(max(0, j0 - k), min(len(xs), j0 + k + 1)):
            if free[i, j] and math.hypot(xs[j] - goal[0], ys[i] - goal[1]) <= reach:
                out.append((i, j))
    return out


def _astar(free, target, si, sj, goal, xs, ys):
    """The shortest grid path from node ``(si, sj)`` to any ``target`` node over free
    nodes and the 16 moves (a knight's move needs its two cells on the way free too),
    as ``(K, 2)`` node indices, or None."""
    cell = xs[1] - xs[0]
    gi, gj = (goal[1] - ys[0]) / cell, (goal[0] - xs[0]) / cell
    out = _astar_loop(free, target, si, sj, gi, gj, MOVES)
    return None if out.shape[0] == 0 else out


@numba.njit(cache=True)
def _astar_loop(free, target, si, sj, gi, gj, moves):
    ny, nx = free.shape
    best = np.full((ny, nx), np.inf)
    came = np.full((ny, nx), -1, dtype=np.int64)
    lengths = np.sqrt((moves[:, 0] * moves[:, 0] + moves[:, 1] * moves[:, 1]).astype(np.float64))
    best[si, sj] = 0.0
    heap = [(math.hypot(si - gi, sj - gj), 0.0, si * nx + sj)]
    end = -1
    while heap:
        _, g, node = heapq.heappop(heap)
        i, j = node // nx, node % nx
        if g > best[i, j]:
            continue
        if target[i, j]:
            end = node
            break
        for m in range(moves.shape[0]):
            di, dj = moves[m, 0], moves[m, 1]
            a, b = i + di, j + dj
            if a < 0 or b < 0 or a >= ny or b >= nx or not free[a, b]:
                continue
            # A move passes the cells beside its line: those must be free too.
            if abs(di) == 2:
                h = di // 2
                if not (free[i + h, j] and free[i + h, b]):
                    continue
            elif abs(dj) == 2:
                h = dj // 2
                if not (free[i, j + h] and free[a, j + h]):
                    continue
            elif di != 0 and dj != 0 and not (free[a, j] and free[i, b]):
                continue
            ng = g + lengths[m]
            if ng < best[a, b]:
                best[a, b] = ng
                came[a, b] = node
                heapq.heappush(heap, (ng + math.hypot(a - gi, b - gj), ng, a * nx + b))
    if end < 0:
        return np.zeros((0, 2), dtype=np.int64)
    path = []
    node = end
    while node >= 0:
        path.append(node)
        node = came[node // nx, node % nx]
    out = np.empty((len(path), 2), dtype=np.int64)
    for k in range(len(path)):
        node = path[len(path) - 1 - k]
        out[k, 0], out[k, 1] = node // nx, node % nx
    return out


@numba.njit(cache=True)
def _segment_clear(ax, ay, bx, by, obstacles, clearance):
    """Is the segment ``a`` -> ``b`` at least ``clearance`` from every disc's surface?"""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    for k in range(obstacles.shape[0]):
        cx, cy, r = obstacles[k, 0], obstacles[k, 1], obstacles[k, 2] + clearance
        t = 0.0 if length2 == 0.0 else ((cx - ax) * dx + (cy - ay) * dy) / length2
        t = min(1.0, max(0.0, t))
        px, py = ax + t * dx - cx, ay + t * dy - cy
        if px * px + py * py < r * r * (1.0 - 1e-12):
            return False
    return True


@numba.njit(cache=True)
def _shortened_loop(raw, obstacles, clearance):
    """From each waypoint, the furthest later one reachable in an exactly clear
    segment; an empty array if some step has none."""
    n = raw.shape[0]
    keep = [0]
    i = 0
    while i < n - 1:
        j = n - 1
        while j > i and not _segment_clear(raw[i, 0], raw[i, 1], raw[j, 0], raw[j, 1], obstacles, clearance):
            j -= 1
        if j == i:
            return np.zeros((0, 2))
        keep.append(j)
        i = j
    out = np.empty((len(keep), 2))
    for k in range(len(keep)):
        out[k] = raw[keep[k]]
    return out


def _shortened(raw: np.ndarray, obstacles: np.ndarray, clearance: float) -> np.ndarray | None:
    out = _shortened_loop(np.ascontiguousarray(raw, dtype=float), obstacles, clearance)
    return None if len(out) == 0 else out


def _pulled(path: np.ndarray, obstacles: np.ndarray, clearance: float, bounds, sweeps: int = 40) -> np.ndarray:
    """Each corner of ``path`` moved towards the straight line of its neighbours (in
    halving steps) while both of its segments stay exactly clear and inside ``bounds``:
    the grid's corners, off the true tangent points by up to a cell, are drawn in."""
    p = path.copy()
    xmin, xmax, ymin, ymax = bounds
    for _ in range(sweeps):
        moved = 0.0
        for k in range(1, len(p) - 1):
            a, b, c = p[k - 1], p[k], p[k + 1]
            ab = c - a
            t = float(np.clip(np.dot(b - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
            target = a + t * ab
            step = target - b
            for _halving in range(8):
                q = b + step
                inside = xmin <= q[0] <= xmax and ymin <= q[1] <= ymax
                if (
                    inside
                    and _segment_clear(a[0], a[1], q[0], q[1], obstacles, clearance)
                    and _segment_clear(q[0], q[1], c[0], c[1], obstacles, clearance)
                ):
                    p[k] = q
                    moved = max(moved, float(np.hypot(*step)))
                    break
                step = step / 2
        if moved < 1e-4:
            break
    # Corners pulled onto the line of their neighbours are no corners: drop them.
    keep = [0]
    for k in range(1, len(p) - 1):
        a, b, c = p[keep[-1]], p[k], p[k + 1]
        cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if abs(cross) > 1e-9 or not _segment_clear(a[0], a[1], c[0], c[1], obstacles, clearance):
            keep.append(k)
    keep.append(len(p) - 1)
    return p[keep]


def path_is_clear(path: np.ndarray, obstacles: np.ndarray, clearance: float, bounds) -> bool:
    """The exact check: every segment of ``path`` at least ``clearance`` from every
    obstacle's surface (to within 1e-9 m), every waypoint inside the closed ``bounds``."""
    xmin, xmax, ymin, ymax = bounds
    if not ((path[:, 0] >= xmin) & (path[:, 0] <= xmax) & (path[:, 1] >= ymin) & (path[:, 1] <= ymax)).all():
        return False
    return all(
        _segment_clear(a[0], a[1], b[0], b[1], obstacles, clearance - 1e-9)
        for a, b in zip(path[:-1], path[1:], strict=True)
    )


def exact_shortest(scene: Scene, clearance: float) -> float | None:
    """The true shortest path's length, m, from the start to the goal around the
    obstacles inflated by ``clearance`` m, where these discs are disjoint (else
    ``ValueError``): the shortest path is then made of straight tangent segments and arcs
    of the discs, so a graph of every tangent point (from the start, the goal and
    between each pair of discs) joined by the segments that cross no disc and by the
    arcs between neighbouring points of each disc holds it (Dijkstra). The world's
    bounds are ignored (None is returned if the path leaves them). Used to measure how
    close :func:`check` comes; quadratic in the obstacles, for tens of them."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    obs = scene.obstacle_array()
    c, r = obs[:, :2], obs[:, 2] + clearance
    m = len(obs)
    d = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1))
    if m > 1 and (d + np.eye(m) * 1e9 <= r[:, None] + r[None, :]).any():
        raise ValueError("the inflated obstacles overlap")
    start, goal = np.asarray(scene.start, float), np.asarray(scene.goal, float)
    points: list[np.ndarray] = [start, goal]
    owner: list[int] = [-1, -1]  # which disc a point lies on (-1: none)
    edges: list[tuple[int, int, float]] = []

    def add(p: np.ndarray, k: int) -> int:
        points.append(p)
        owner.append(k)
        return len(points) - 1

    def clear(a: np.ndarray, b: np.ndarray, skip: tuple[int, ...]) -> bool:
        ab = b - a
        t = np.clip(((c - a) @ ab) / max(float(ab @ ab), 1e-18), 0.0, 1.0)
        dist = np.hypot(*(a + t[:, None] * ab - c).T)
        ok = dist >= r - 1e-9
        ok[list(skip)] = True
        return bool(ok.all())

    if clear(start, goal, ()):
        return float(np.hypot(*(goal - start)))
    for idx, p in ((0, start), (1, goal)):  # tangents from the start and the goal to each disc
        for k in range(m):
            v = p - c[k]
            dist = float(np.hypot(*v))
            base, half = math.atan2(v[1], v[0]), math.acos(min(1.0, r[k] / dist))
            for a in (base + half, base - half):
                q = c[k] + r[k] * np.array([math.cos(a), math.sin(a)])
                if clear(p, q, (k,)):
                    edges.append((idx, add(q, k), float(np.hypot(*(q - p)))))
    for i in range(m):  # the 4 common tangents of each pair of discs
        for j in range(i + 1, m):
            v = c[j] - c[i]
            dist, base = float(np.hypot(*v)), math.atan2(v[1], v[0])
            for sign_j in (1.0, -1.0):  # outer (same side) and inner (crossing) tangents
                cos_a = (r[i] - sign_j * r[j]) / dist
                if abs(cos_a) > 1:
                    continue
                for turn in (1.0, -1.0):
                    a = base + turn * math.acos(cos_a)
                    n = np.array([math.cos(a), math.sin(a)])
                    p, q = c[i] + r[i] * n, c[j] + sign_j * r[j] * n
                    if clear(p, q, (i, j)):
                        edges.append((add(p, i), add(q, j), float(np.hypot(*(q - p)))))
    pts, own = np.array(points), np.array(owner)
    for k in range(m):  # arcs between neighbouring points of each disc
        on = np.flatnonzero(own == k)
        if len(on) < 2:
            continue
        angles = np.arctan2(pts[on, 1] - c[k, 1], pts[on, 0] - c[k, 0])
        order = on[np.argsort(angles)]
        sorted_angles = np.sort(angles)
        for a, b, ta, tb in zip(order, np.roll(order, -1), sorted_angles, np.roll(sorted_angles, -1), strict=True):
            span = (tb - ta) % (2 * math.pi)
            edges.append((int(a), int(b), float(r[k] * span)))
    rows, cols, lengths = (np.array(x) for x in zip(*edges, strict=True))
    n = len(points)
    graph = coo_matrix((lengths + 1e-15, (rows, cols)), shape=(n, n)).tocsr()
    distance = dijkstra(graph, directed=False, indices=0)[1]
    return None if not np.isfinite(distance) else float(distance)
