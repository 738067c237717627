"""Discs that cover the solid cells of a grid, or a rectangle: what an imported map or
box becomes.

The planners' fields, the solvability check and the app all work on round obstacles,
so an occupancy map's walls and a Gazebo box are turned into discs that cover them,
with a bounded overhang, rather than into a second kind of obstacle the three would
each have to learn.

**A grid** (:func:`cover_grid`; lengths in cells, cell ``(r, c)`` the square
``[c, c+1] x [r, r+1]``, row 0 at the bottom). The cells that must be covered are the
*boundary* cells: solid cells with a non-solid cell, or the grid's outside, among their
eight neighbours. A path from free space to any other solid cell crosses a boundary
cell's square first, so covering those is watertight, and the cells deeper inside are
left hollow. The cover guarantees:

1. every boundary cell's square (corners included) lies inside one disc;
2. no point of a disc is more than :data:`OVERHANG_CELLS` from the solid squares, so
   no free cell's centre (0.5 cell from them) is ever inside a disc;
3. the same grid gives the same discs (no randomness; ties broken by position).

How: a disc centred at a point ``p`` of the half-cell lattice (cell centres, edge
midpoints, corners) whose distance to the nearest non-solid square is ``d`` may have
radius ``d + OVERHANG_CELLS``: every point of it is within the overhang of the disc
of radius ``d`` round ``p``, which is solid. ``d`` is exact: the nearest point of a
square to a lattice point is a lattice point, so ``d`` is the Euclidean distance
transform (``scipy.ndimage.distance_transform_edt``) of the lattice points that touch
a non-solid square. The candidate centres are every lattice point down to
:data:`FINE_DEPTH_CELLS`, cell corners deeper, none beyond :data:`DEPTH_LIMIT_CELLS`.
Discs are then chosen by the greedy set cover (the disc containing the most boundary
cells not yet covered, ties to the deeper centre, then by position within tiles of
:data:`SWEEP_TILE_CELLS`; :func:`_greedy` takes them in rounds of numpy operations),
redundant ones dropped, and each shrunk to the least radius that still contains the
cells it was chosen for. Along a wall ``w`` cells thick a disc covering ``s`` cells of
it has radius ``sqrt((w/2)^2 + (s/2)^2)``, so a wall 1 or 2 cells thick takes one disc
per cell of its length, 3 or 4 cells thick one per two; thick regions take discs
centred up to :data:`DEPTH_LIMIT_CELLS` inside them, which cover longer stretches of
their edge.

**A rectangle** (:func:`cover_rectangle`): a grid of nearly square cells over it, one
disc circumscribing each cell of its border (every point of the rectangle's border ring
inside a disc, overhang ``(hypot(a, b) - min(a, b)) / 2`` for cells ``a x b``, 0.21 of
the side of a square cell) and the interior filled by larger discs that stay inside
the rectangle, so that the whole footprint is covered (a start placed inside a box is
then inside an obstacle, as the scene loader checks).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy import ndimage

OVERHANG_CELLS = 0.35
"""The most a grid cover's disc reaches beyond the solid squares, cells: under the half
cell that separates them from a free cell's centre."""
DEPTH_LIMIT_CELLS = 6.0
"""Deepest centre a grid cover's disc may have, cells (the distance from the centre to
the nearest non-solid square). Deeper discs cover a little more of a straight edge
(``2 sqrt(2 d h)`` cells at depth ``d`` and overhang ``h``) at a cost that grows as
``d^2``: at 6 cells a disc takes about 4 cells of a thick region's edge."""
FINE_DEPTH_CELLS = 2.0
"""Down to this depth, cells, every half-cell lattice point is a candidate centre (a wall
2 cells thick is covered best from its middle line, between rows); deeper, only cell
corners are: their discs are large, half a cell changes them little, and the work is a
third (3,137 discs rather than 3,134 on the office map of the tests)."""
SWEEP_TILE_CELLS = 32
"""Side of the tiles within which ties between equally good discs go by position, cells.
Ties by position alone chain along a straight wall (each disc waits for its neighbour:
a round per disc, 1,000 rounds and 34 s on a map of 4,000 x 4,000 cells); in tiles,
every tile sweeps at once, for 0.6 % more discs on the office map of the tests."""
_TILE_CELLS = 128
"""Side of the tiles the distance transform is computed in, cells: memory stays bounded
on a map of 4,000 x 4,000 cells (its half-cell lattice in one piece would take about
2 GB), and tiles far from any boundary cell are skipped."""
_CELL_RATIO = 1.25
"""Most a rectangle cover's cell may be longer than wide (:func:`rectangle_cells`)."""
_EPS = 1e-9
"""Slack of the containment tests, cells squared: a corner exactly on a circle is inside."""


@dataclass(frozen=True)
class GridCover:
    """Discs covering a grid's solid cells (:func:`cover_grid`); lengths in cells."""

    centres: np.ndarray
    """``(K, 2)``: x (columns) and y (rows) of each disc's centre, cells from the grid's
    lower-left corner."""
    radii: np.ndarray
    """``(K,)``, cells."""
    boundary: np.ndarray
    """``(H, W)`` bool: the solid cells the discs cover (a free or outside cell among
    their eight neighbours); every other solid cell is enclosed by these."""
    overhang: float
    """An upper bound, cells, on how far any point of a disc is from the solid squares:
    the largest ``radius - depth(centre)``, at most :data:`OVERHANG_CELLS`."""


def boundary_cells(solid: np.ndarray) -> np.ndarray:
    """The solid cells of ``solid`` ``(H, W)`` with a non-solid cell, or the grid's
    outside, among their eight neighbours."""
    solid = np.asarray(solid, dtype=bool)
    inner = cast(np.ndarray, ndimage.binary_erosion(solid, structure=np.ones((3, 3), bool), border_value=0))
    return solid & ~inner


def _candidates(solid: np.ndarray, boundary: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The half-cell lattice points inside ``solid`` at most ``limit`` cells from the
    nearest non-solid square: their lattice rows and columns (half cells; point ``(a,
    b)`` is at x = b / 2, y = a / 2 cells) and their depths, cells.

    Computed in tiles of :data:`_TILE_CELLS` square, each with a halo of ``limit + 1``
    cells: a point's nearest non-solid square within ``limit`` lies in its tile's halo,
    and the halo's cut edge (taken as free) is further than ``limit``. A tile whose
    halo holds no ``boundary`` cell has no such point (every one of them is within
    ``limit + 1`` of a boundary cell) and is skipped: on a big map of thin walls, most."""
    h, w = solid.shape
    halo = int(math.ceil(limit)) + 1
    rows, cols, depths = [], [], []
    for r0 in range(0, h, _TILE_CELLS):
        r1 = min(h, r0 + _TILE_CELLS)
        lo, hi = max(0, r0 - halo), min(h, r1 + halo)
        for c0 in range(0, w, _TILE_CELLS):
            c1 = min(w, c0 + _TILE_CELLS)
            left, right = max(0, c0 - halo), min(w, c1 + halo)
            if not boundary[lo:hi, left:right].any():
                continue
            block = solid[lo:hi, left:right]
            # Sub-cells of half a cell, padded with free ones (outside the grid, or
            # beyond the halo): a lattice point touches the four sub-cells round it.
            fine = np.ones((2 * (hi - lo) + 2, 2 * (right - left) + 2), dtype=bool)
            fine[1:-1, 1:-1] = ~np.repeat(np.repeat(block, 2, axis=0), 2, axis=1)
            touches = fine[:-1, :-1] | fine[1:, :-1] | fine[:-1, 1:] | fine[1:, 1:]
            depth = cast(np.ndarray, ndimage.distance_transform_edt(~touches)) * 0.5
            core = depth[2 * (r0 - lo) : 2 * (r1 - lo), 2 * (c0 - left) : 2 * (c1 - left)]  # this tile's own points
            a, b = np.nonzero((core > 0) & (core <= limit))
            rows.append(a + 2 * r0)
            cols.append(b + 2 * c0)
            depths.append(core[a, b])
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(depths)


def _incidence(px: np.ndarray, py: np.ndarray, r2: np.ndarray, boundary: np.ndarray):
    """Which boundary cells each candidate disc contains: pairs of candidate index and
    boundary cell number (``boundary``'s true cells numbered in row-major order), with
    the squared distance from the centre to the cell's farthest corner (the square is
    inside the disc exactly when that is within ``r2``).

    Vectorised over the candidates, one pass per offset from the cell holding each
    centre; candidates are grouped by the half-width of their window, so each looks at
    about ``(2 r + 3)^2`` cells."""
    h, w = boundary.shape
    number = np.full(boundary.shape, -1, dtype=np.int64)
    number[boundary] = np.arange(int(boundary.sum()))
    # A cell [j, j+1] inside the disc lies within [p - r, p + r]: offsets from floor(p)
    # of -ceil(r) .. ceil(r) - 1 (half-lattice centres: floor(p) + 0.5 <= p).
    span = np.ceil(np.sqrt(r2)).astype(np.int64)
    ci, cj = np.floor(py).astype(np.int64), np.floor(px).astype(np.int64)
    ks, cs, fs = [], [], []
    for s in np.unique(span).tolist():
        group = np.nonzero(span == s)[0]
        for di in range(-s, s):
            i = ci[group] + di
            dy = np.abs(i + 0.5 - py[group]) + 0.5
            rows = (i >= 0) & (i < h) & (dy * dy <= r2[group])
            if not rows.any():
                continue
            sub, i, dy2 = group[rows], i[rows], dy[rows] ** 2
            reach = int(math.ceil(math.sqrt(float(np.max(r2[sub] - dy2)))))  # widest row of these discs here
            for dj in range(max(-s, -reach - 1), min(s, reach + 1)):
                j = cj[sub] + dj
                dx = np.abs(j + 0.5 - px[sub]) + 0.5
                far = dx * dx + dy2
                hit = np.nonzero((j >= 0) & (j < w) & (far <= r2[sub]))[0]
                cell = number[i[hit], j[hit]]
                on = cell >= 0
                ks.append(sub[hit[on]])
                cs.append(cell[on])
                fs.append(far[hit[on]])
    return np.concatenate(ks), np.concatenate(cs), np.concatenate(fs)


def _greedy(n: int, pk: np.ndarray, pc: np.ndarray, cells: int) -> np.ndarray:
    """The greedy set cover of ``cells`` cells by ``n`` candidates (pairs ``pk``, ``pc``:
    candidate ``pk`` contains cell ``pc``), the candidates chosen in order.

    Sequential greedy takes the candidate covering the most uncovered cells, ties to
    the lower index (the caller's order). Here each round takes at once every candidate that is the best so
    ranked for every uncovered cell it contains: those share no uncovered cell, so each
    is what sequential greedy would also take once its better neighbours were taken
    (the same discs, in rounds of numpy operations rather than a Python loop per disc)."""
    uncovered = np.ones(cells, dtype=bool)
    rank = np.int64(n) - 1 - np.arange(n, dtype=np.int64)  # the lower index wins a tie
    chosen = []
    while True:
        live = uncovered[pc]
        pk, pc = pk[live], pc[live]
        if not len(pk):
            break
        gain = np.bincount(pk, minlength=n).astype(np.int64)
        key = gain * n + rank
        mine = key[pk]
        best = np.zeros(cells, dtype=np.int64)
        np.maximum.at(best, pc, mine)
        beaten = np.bincount(pk[best[pc] != mine], minlength=n)
        take = (gain > 0) & (beaten == 0)
        taken = np.nonzero(take)[0]
        chosen.append(taken[np.argsort(-key[taken], kind="stable")])
        uncovered[pc[take[pk]]] = False
    return np.concatenate(chosen) if chosen else np.zeros(0, dtype=np.int64)


def _finish(chosen: np.ndarray, pk: np.ndarray, pc: np.ndarray, pf: np.ndarray, cells: int):
    """Of the ``chosen`` candidates, in order, those kept and each one's shrunk squared
    radius: a disc whose every cell another kept disc also contains is dropped (the
    latest first); then each cell belongs to the first kept disc containing it, and each
    disc shrinks to the farthest corner of its own cells."""
    step = np.full(int(pk.max()) + 1 if len(pk) else 0, -1, dtype=np.int64)
    step[chosen] = np.arange(len(chosen))
    on = step[pk] >= 0
    t, c, f = step[pk[on]], pc[on], pf[on]
    order = np.argsort(t, kind="stable")
    t, c, f = t[order], c[order], f[order]
    bounds = np.searchsorted(t, np.arange(len(chosen) + 1))
    count = np.bincount(c, minlength=cells)
    keep = np.ones(len(chosen), dtype=bool)
    doubled = np.bincount(t, weights=(count[c] >= 2), minlength=len(chosen)) == np.diff(bounds)
    for k in np.nonzero(doubled)[0][::-1].tolist():  # few: a check each, latest first
        mine = c[bounds[k] : bounds[k + 1]]
        if np.all(count[mine] >= 2):
            keep[k] = False
            count[mine] -= 1
    kept = keep[t]
    owner = np.full(cells, len(chosen), dtype=np.int64)
    np.minimum.at(owner, c[kept], t[kept])
    own = kept & (owner[c] == t)
    radius2 = np.zeros(len(chosen))
    np.maximum.at(radius2, t[own], f[own])
    return chosen[keep], radius2[keep]


def cover_grid(
    solid: np.ndarray, overhang: float = OVERHANG_CELLS, depth_limit: float = DEPTH_LIMIT_CELLS
) -> GridCover:
    """Discs covering the solid cells of ``solid`` ``(H, W)`` (row 0 at the bottom), as
    the module describes: every boundary cell inside a disc, no disc more than
    ``overhang`` cells (< 0.5) beyond the solid squares, the same grid the same discs."""
    if not 0 < overhang < 0.5:
        raise ValueError(f"overhang must be in (0, 0.5) cells, got {overhang}")
    solid = np.ascontiguousarray(solid, dtype=bool)
    boundary = boundary_cells(solid)
    a, b, depth = _candidates(solid, boundary, max(depth_limit, 1.0))
    fine = (depth <= FINE_DEPTH_CELLS) | ((a % 2 == 0) & (b % 2 == 0))
    a, b, depth = a[fine], b[fine], depth[fine]
    if len(depth) == 0 or not boundary.any():
        return GridCover(np.zeros((0, 2)), np.zeros(0), boundary, 0.0)
    sweep = 2 * SWEEP_TILE_CELLS  # in half cells
    tile_rank = (a % sweep) * sweep + (b % sweep)
    order = np.lexsort((b, a, tile_rank, -depth))  # deepest first; ties by place in a tile, then anywhere
    a, b, depth = a[order], b[order], depth[order]
    px, py = b * 0.5, a * 0.5
    r2 = (depth + overhang) ** 2 + _EPS
    pk, pc, pf = _incidence(px, py, r2, boundary)
    cells = int(boundary.sum())
    k, shrunk = _finish(_greedy(len(px), pk, pc, cells), pk, pc, pf, cells)
    radii = np.sqrt(shrunk)
    centres = np.column_stack([px[k], py[k]])
    bound = float(np.max(radii - depth[k])) if len(k) else 0.0
    return GridCover(centres, radii, boundary, max(bound, 0.0))


def rectangle_cells(length: float, width: float, cell_max: float, cell_min: float) -> tuple[int, int]:
    """How many cells along ``length`` and ``width`` a rectangle's cover takes: cells of
    at most ``min(short side, cell_max)``, but not under ``cell_min`` along the long side
    (a 1 cm thick wall would otherwise take a disc per centimetre), and then more of
    them along the side whose cells are the longer until the cells are within
    :data:`_CELL_RATIO` of square (or ``cell_min`` is reached). A cell ``a x b`` has its
    disc reach ``(hypot(a, b) - min(a, b)) / 2`` beyond it: 0.21 of a square cell's side,
    at most 0.24 of the longer side of one within the ratio (rounding the counts up
    could leave cells of 2:1, which reach 0.31)."""
    cell = min(max(min(length, width), cell_min), cell_max)
    sides = (length, width)
    n = [max(1, math.ceil(side / cell - 1e-9)) for side in sides]
    while True:
        a, b = sides[0] / n[0], sides[1] / n[1]
        longer = 0 if a >= b else 1
        if max(a, b) <= _CELL_RATIO * min(a, b) or sides[longer] / (n[longer] + 1) < cell_min:
            return n[0], n[1]
        n[longer] += 1


def cover_rectangle(
    centre: tuple[float, float], length: float, width: float, angle: float, cell_max: float, cell_min: float
) -> tuple[np.ndarray, float]:
    """Discs ``(K, 3)`` (x, y, radius) covering the rectangle of ``length`` x ``width``
    centred at ``centre``, its length along the direction ``angle`` (rad), and the most
    any of them reaches beyond it (same units as the inputs).

    Its border cells (:func:`rectangle_cells`) each get their circumscribed disc; the
    interior, when there is one, gets discs circumscribing blocks small enough that they
    stay inside the rectangle (beyond its block, a block's disc reaches at most the
    border cells' width)."""
    if not (length > 0 and width > 0):
        raise ValueError(f"a rectangle's sides must be > 0, got {length} x {width}")
    nx, ny = rectangle_cells(length, width, cell_max, cell_min)
    cx, cy = length / nx, width / ny
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    ring = (i == 0) | (i == nx - 1) | (j == 0) | (j == ny - 1)
    x = -length / 2 + (i[ring] + 0.5) * cx
    y = -width / 2 + (j[ring] + 0.5) * cy
    r = np.full(x.shape, math.hypot(cx, cy) / 2)
    overhang = (math.hypot(cx, cy) - min(cx, cy)) / 2
    parts = [np.column_stack([x, y, r])]
    if nx > 2 and ny > 2:
        inner_x, inner_y = length - 2 * cx, width - 2 * cy
        room = min(cx, cy)  # a block's disc may reach this far beyond the block
        side = 2 * room / (math.sqrt(2) - 1)
        mx, my = math.ceil(inner_x / side - 1e-9), math.ceil(inner_y / side - 1e-9)
        while True:
            bx, by = inner_x / mx, inner_y / my
            if (math.hypot(bx, by) - min(bx, by)) / 2 <= room + 1e-12:
                break
            if bx >= by:
                mx += 1
            else:
                my += 1
        bi, bj = np.meshgrid(np.arange(mx), np.arange(my), indexing="ij")
        fx = -inner_x / 2 + (bi.ravel() + 0.5) * bx
        fy = -inner_y / 2 + (bj.ravel() + 0.5) * by
        parts.append(np.column_stack([fx, fy, np.full(fx.shape, math.hypot(bx, by) / 2)]))
    local = np.concatenate(parts)
    c, s = math.cos(angle), math.sin(angle)
    out = np.column_stack([
        centre[0] + c * local[:, 0] - s * local[:, 1],
        centre[1] + s * local[:, 0] + c * local[:, 1],
        local[:, 2],
    ])  # fmt: skip
    return out, overhang
