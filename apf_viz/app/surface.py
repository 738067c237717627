"""The potential surface: a planner's potential on a grid over the world, its local
minima and saddles, and the height field the view draws. Pure numpy (no viser).

The surface shows the field over the whole map (every obstacle known, every virtual
obstacle active), which is where the vehicle's field is heading as it senses the world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import KDTree

from apf_viz.planners import FieldModel, build_model, get_planner, potential_grid
from apf_viz.scene import Scene
from apf_viz.simulation import make_vehicle

_RING = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))
"""The 8 neighbours of a cell in cyclic order (row, column offsets)."""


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
    range: tuple[float, float] = (0.0, 1.0)
    """Potential range ``(lo, hi)``, J, the height field spans (see :func:`clip_range`)."""


def clip_range(u: np.ndarray, quantile: float = 0.9) -> tuple[float, float]:
    """From the lowest potential of ``u`` to its ``quantile``, J: the repulsion's peaks
    near obstacles (up to ``K_r / RHO_MIN``) are clipped so they do not flatten the rest."""
    lo = float(u.min())
    hi = float(np.quantile(u, quantile))
    return lo, max(hi, lo + 1e-9)


def model_of(scene: Scene, planner: str, overrides: dict | None = None) -> FieldModel:
    """The field model (N = 1) of ``planner`` over ``scene`` with the parameter
    ``overrides`` (by table, as :func:`apf_viz.simulation.make_vehicle` takes them)."""
    v = make_vehicle(scene, planner, overrides)
    return build_model(get_planner(planner), v.params, scene.obstacle_array(), scene.goal)


def critical_points(u: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Strict local minima and saddles of the grid ``u`` ``(ny, nx)``, as ``(K, 2)`` and
    ``(S, 2)`` arrays of positions, m (interior cells only).

    A cell is a minimum if no neighbour is lower and at most two are as low (a
    minimum that falls between grid points, as on a symmetry axis, ties two cells), a
    saddle if the signs of ``neighbour - cell`` change at least 4 times round the ring
    (two valleys and two ridges meet there) and none is equal. Flat plateaus mark
    nothing. Points within two cells of one another are merged."""
    c = u[1:-1, 1:-1]
    ny, nx = u.shape
    diffs = np.stack([u[1 + di : ny - 1 + di, 1 + dj : nx - 1 + dj] - c for di, dj in _RING])
    minimum = (diffs >= 0).all(axis=0) & ((diffs > 0).sum(axis=0) >= 6)
    sign = np.sign(diffs)
    changes = (sign != np.roll(sign, 1, axis=0)).sum(axis=0)
    saddle = (changes >= 4) & (sign != 0).all(axis=0)
    out = []
    for mask in (minimum, saddle):
        i, j = np.nonzero(mask)
        out.append(_merged(np.column_stack([xs[j + 1], ys[i + 1]]), 2.0 * max(xs[1] - xs[0], ys[1] - ys[0])))
    return out[0], out[1]


def _merged(points: np.ndarray, radius: float) -> np.ndarray:
    """``points`` ``(K, 2)`` with every cluster of points within ``radius`` of one
    another replaced by its mean position."""
    if len(points) < 2:
        return points.reshape(-1, 2)
    pairs = KDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    n, label = connected_components(graph, directed=False)
    counts = np.bincount(label, minlength=n)
    return np.column_stack([np.bincount(label, points[:, k], n) / counts for k in range(2)])


def compute(
    scene: Scene, planner: str, overrides: dict | None = None, resolution: int = 101, goal_cells: float = 2.0
) -> Surface:
    """The :class:`Surface` of ``planner`` on ``scene``: ``resolution`` points along
    each side of the bounds. A minimum within ``goal_cells`` grid cells of the goal is
    the goal itself and is not listed."""
    xmin, xmax, ymin, ymax = scene.bounds
    xs = np.linspace(xmin, xmax, resolution)
    ys = np.linspace(ymin, ymax, resolution)
    model = model_of(scene, planner, overrides)
    u = potential_grid(model, xs, ys)  # every obstacle known; each disc only within its range
    minima, saddles = critical_points(u, xs, ys)
    cell = max(xs[1] - xs[0], ys[1] - ys[0])
    if len(minima):
        away = np.hypot(*(minima - np.asarray(scene.goal)).T) > goal_cells * cell + scene.goal_tolerance
        minima = minima[away]
    return Surface(xs, ys, u, minima, saddles, clip_range(u))


def height_field(
    surface: Surface, depth: float, colormap: str = "viridis"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` m, faces ``(F, 3)`` and vertex colours ``(V, 4)`` uint8 of the
    surface drawn below the ground: height ``-depth`` at the lowest potential up to 0 at
    the top of :meth:`Surface.clipped`, coloured by the same clipped value."""
    from matplotlib import colormaps

    lo, hi = surface.range
    level = (np.clip(surface.potential, lo, hi) - lo) / (hi - lo)
    gx, gy = np.meshgrid(surface.xs, surface.ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), (level.ravel() - 1.0) * depth])
    ny, nx = level.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    colors = (colormaps[colormap](level.ravel()) * 255).astype(np.uint8)
    return vertices, faces, colors


def height_at(surface: Surface, depth: float, points: np.ndarray) -> np.ndarray:
    """Heights of the drawn surface, m, at ``points`` ``(K, 2)`` (nearest grid point)."""
    lo, hi = surface.range
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    j = np.clip(np.searchsorted(surface.xs, points[:, 0]), 0, len(surface.xs) - 1)
    i = np.clip(np.searchsorted(surface.ys, points[:, 1]), 0, len(surface.ys) - 1)
    level = (np.clip(surface.potential[i, j], lo, hi) - lo) / (hi - lo)
    return (level - 1.0) * depth


@dataclass(frozen=True)
class Drawn:
    """A surface ready to send: the grid and its critical points, the height field as
    GLB bytes, and the marks' positions on it, m."""

    surface: Surface
    glb: bytes
    minima: np.ndarray
    """``(K, 3)``, just above the drawn surface."""
    saddles: np.ndarray
    """``(S, 3)``."""


def draw(scene: Scene, planner: str, overrides: dict | None, resolution: int, depth: float) -> Drawn:
    """Everything the view sends for a surface, computed in one call (the app runs it in
    a worker process, so the server's threads never wait on it)."""
    import io

    import trimesh

    surf = compute(scene, planner, overrides, resolution=resolution)
    vertices, faces, colors = height_field(surf, depth)
    buf = io.BytesIO()
    trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False).export(buf, file_type="glb")

    def lifted(points: np.ndarray) -> np.ndarray:
        if not len(points):
            return np.zeros((0, 3))
        return np.column_stack([points, height_at(surf, depth, points) + 0.6])

    return Drawn(surf, buf.getvalue(), lifted(surf.minima), lifted(surf.saddles))
