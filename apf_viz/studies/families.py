"""Generated scene families for sweeps: clutter, pairs, rows, cups, walls, corridors,
zigzags, and three dense ones: an enclosure, a maze, a forest.

A family makes one scene per seed; the same family, keys and seed give the same scene
on every machine (numpy's PCG64 generator, seeded from the family's name and the seed,
and coordinates rounded to the millimetre). Each scene has an id, ``FAMILY-sNNNN``
(``clutter-s0007``), or ``FAMILY+KEY=VALUE...-sNNNN`` when keys differ from the
family's defaults (``clutter+count=40-s0007``), from which :func:`generate` makes it
again (:func:`load_scene` takes an id wherever a scene is named). A key's value is a
number, or a range ``LOW..HIGH`` from which each seed draws its own (uniformly; an
integer key draws an integer).

Every family but the dense ones lives in a 100 m x 100 m world flown from near (50, 5)
to near (50, 95), its obstacles between, so that the straight line from the start to
the goal meets them: where and how they trap a planner is the family's point.

- ``clutter``: ``count`` round obstacles placed at random, surfaces at least
  ``spacing`` apart (every gap passable by the airframe when ``spacing`` >= 2 m).
- ``pair``: two obstacles ``gap`` apart (between surfaces) across the line, their axis
  turned by ``tilt``, the whole scene by ``rotation``: the paper's experiment, varied.
- ``row``: ``count`` obstacles ``gap`` apart in a row across the line, turned by ``tilt``.
- ``cup``: a U of touching discs, ``width`` x ``depth``, its mouth towards the start
  (turned by ``orientation``): a concave trap no gap closing removes.
- ``wall``: a wall of touching discs from edge to edge with one ``opening``.
- ``corridor``: two walls of discs ``spacing`` apart along them, ``width`` apart, a
  corridor of ``length`` along the line, turned by ``tilt``.
- ``zigzag``: ``walls`` walls from edge to edge, each with one ``opening``, on
  alternating sides: the path must weave through them.

The dense families (hundreds of discs, each in a world of its own) are sized by the
airframe: their narrowest passage leaves it (0.96 m across) 0.5 to 1.5 m of room on
each side, 1.96 to 3.96 m between surfaces (0.5 m: the margin the solvability check
keeps).

- ``enclosure``: after the BARN benchmark (Perille et al. 2020, "Benchmarking Metric
  Ground Navigation"), scaled by ``cell`` / 0.15 m (x5 at the default 0.75 m), written
  afresh: a 30 x 30 field of cells from a cellular automaton (filled at random with
  probability ``fill``, then ``smooth`` steps: a cell with more than 4 of its 8
  neighbours filled fills, one with fewer than 2 empties), its side columns filled: the
  side walls. Each filled cell at a blob's rim is a disc of radius ``cell`` / 2
  (touching discs: walls). The side walls continue back 30 cells (22.5 m) and a back
  wall closes them: a start chamber, the start inside it at least 6 cells from every
  surface (4.5 m; 3 m at the smallest cell), so the only way out is through the
  field; the far end is open, the goal 50 m (``cell`` x 200/3) ahead of the start,
  9.5 to 17 m past the field. A world of 28.5 m x 69 m at the default cell.
  Narrowest passage: where the field has no way through for the airframe with 0.5 m
  each side, one is carved (the cells of a corridor 3 cells wide, 2.25 m: 0.645 m each
  side, along the route through that clears the fewest); a field with a way through
  leaving more than 1.5 m each side is drawn again (up to 20 times). So the roomiest
  route's narrowest point leaves 0.5 to 1.5 m each side.
- ``maze``: a ``rows`` x ``cols`` grid maze of ``cell`` m cells, flown from the centre
  of one corner cell to the opposite one: walls along the cells' edges of discs of
  ``radius`` no more than 1.96 radius apart (no gap), discs at the junctions, an outer
  wall all round; a perfect maze (one route) from a randomized depth-first search, then
  the fraction ``loops`` of its remaining inner walls taken away (several routes).
  Narrowest passage: a corridor, ``cell - 2 radius`` between the walls' surfaces, the
  cell made 1.96 to 3.96 m wider than twice the radius (0.5 to 1.5 m each side); the
  start and the goal are at least ``cell / 2 - radius`` (0.98 m or more) from the
  walls. The world is the maze with 3 m round it.
- ``forest``: ``count`` trunks of radius ``radius_min`` .. ``radius_max`` placed at
  random in a 100 m x 150 m world (random sequential placement), their surfaces at
  least ``spacing`` apart and ``keep_clear`` from the start and the goal, flown from
  near (50, 5) to near (50, 145) through them. 150 m long, not 100: 400 trunks 3.96 m
  apart do not fit in 100 m x 100 m (random placement jams near 300). Narrowest
  passage: the narrowest gap between two trunks, at least ``spacing`` (1.96 to 3.96 m
  by default: 0.5 to 1.5 m each side); a gap between a trunk and the world's edge may
  be narrower (no way through, nor one needed).
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from apf_viz.vehicle.quadrotor import QuadrotorParams
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.scene import Obstacle, Scene

BOUNDS = (0.0, 100.0, 0.0, 100.0)
"""The families' world, m."""
CENTRE = (50.0, 50.0)


class FamilyError(ValueError):
    """A family, key or value that cannot be used (one line, for exit status 2)."""


Value = float | tuple[float, float]
"""A key's value: a number, or a range ``(low, high)`` each seed draws from."""


@dataclass(frozen=True)
class Key:
    """One key of a family."""

    default: Value
    doc: str
    integer: bool = False
    low: float = 0.0
    """The smallest value allowed."""
    high: float = math.inf
    """The largest value allowed."""


Point = tuple[float, float]
Bounds = tuple[float, float, float, float]
"""``xmin, xmax, ymin, ymax``, m."""
Made = tuple[tuple[Obstacle, ...], Point, Point] | tuple[tuple[Obstacle, ...], Point, Point, Bounds]
"""What a family's ``make`` returns: the obstacles, the start and the goal, and the
world's bounds where the family has its own (else :data:`BOUNDS`)."""


@dataclass(frozen=True)
class Family:
    """A generated family: its keys with their defaults, and the function that makes a
    scene from a random generator and the keys' values (ranges already drawn)."""

    name: str
    doc: str
    keys: Mapping[str, Key]
    make: Callable[[np.random.Generator, Mapping[str, float]], Made]
    clear: float = 1.5
    """Obstacles reaching within this of the start or the goal are dropped, m (a start
    the vehicle could not start at). 0 where the family itself keeps its start and goal
    clear and a dropped disc would open a hole (a maze's wall beside its corner cell)."""
    adjust: Callable[[Mapping[str, float]], dict[str, float]] | None = None
    """The drawn values made consistent with one another before ``make`` sees them (and
    the scene's description shows them), where a family needs that."""


@dataclass(frozen=True)
class FamilySpec:
    """A family with the keys given for it: what ``--family NAME:KEY=VALUE,...`` says."""

    family: Family
    values: Mapping[str, Value]
    """Only the keys that differ from the family's defaults."""

    @property
    def label(self) -> str:
        """``clutter`` or ``clutter+count=40``: the family column of a sweep's table and
        the first part of its scenes' ids."""
        return self.family.name + "".join(f"+{k}={_text(v)}" for k, v in sorted(self.values.items()))

    def value(self, key: str) -> Value:
        return self.values.get(key, self.family.keys[key].default)

    def scene_id(self, seed: int) -> str:
        return f"{self.label}-s{seed:04d}"


def _text(v: Value) -> str:
    if isinstance(v, tuple):
        return f"{_number(v[0])}..{_number(v[1])}"
    return _number(v)


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


# --- Shapes ----------------------------------------------------------------------------


def _rounded(x: float) -> float:
    return round(float(x), 3)


def _point(p) -> tuple[float, float]:
    return (_rounded(p[0]), _rounded(p[1]))


def _disc(x: float, y: float, r: float) -> Obstacle:
    return Obstacle(_rounded(x), _rounded(y), _rounded(r))


def _line(a: np.ndarray, b: np.ndarray, spacing: float) -> list[tuple[float, float]]:
    """Centres from ``a`` to ``b`` (m), both included, evenly at most ``spacing`` apart."""
    n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing - 1e-9)))
    return [(float(a[0] + (b[0] - a[0]) * k / n), float(a[1] + (b[1] - a[1]) * k / n)) for k in range(n + 1)]


def _turn(points: list[tuple[float, float]], angle_deg: float, about: tuple[float, float] = CENTRE):
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return [(about[0] + c * (x - about[0]) - s * (y - about[1]), about[1] + s * (x - about[0]) + c * (y - about[1]))
            for x, y in points]  # fmt: skip


def _inside(x: float, y: float, margin: float = 0.0) -> bool:
    return BOUNDS[0] + margin <= x <= BOUNDS[1] - margin and BOUNDS[2] + margin <= y <= BOUNDS[3] - margin


def _ends(rng: np.random.Generator, jitter: float = 5.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """A start near (50, 5) and a goal near (50, 95), m."""
    return (_rounded(50 + rng.uniform(-jitter, jitter)), 5.0), (_rounded(50 + rng.uniform(-jitter, jitter)), 95.0)


def _clutter(rng: np.random.Generator, k: Mapping[str, float]):
    start, goal = _ends(rng, 20.0)
    placed: list[Obstacle] = []
    count = int(k["count"])
    for _ in range(300 * max(count, 1)):
        if len(placed) == count:
            break
        r = float(rng.uniform(k["radius_min"], k["radius_max"]))
        x, y = float(rng.uniform(5, 95)), float(rng.uniform(15, 85))
        if any(math.hypot(x - px, y - py) < r + k["keep_clear"] for px, py in (start, goal)):
            continue
        if any(math.hypot(x - o.x, y - o.y) < r + o.radius + k["spacing"] for o in placed):
            continue
        placed.append(_disc(x, y, r))
    return tuple(placed), start, goal


def _pair(rng: np.random.Generator, k: Mapping[str, float]):
    r1, r2 = k["radius"], k["radius"]
    distance = k["gap"] + r1 + r2  # between centres
    axis = math.radians(k["tilt"])
    mid = np.array(CENTRE) + rng.uniform(-3, 3, size=2)
    half = 0.5 * distance * np.array([math.cos(axis), math.sin(axis)])
    start, goal = (50.0, 10.0), (50.0, 95.0)
    points = _turn([tuple(mid - half), tuple(mid + half), start, goal], k["rotation"])  # type: ignore[list-item]
    (a, b, here, there) = points
    return (_disc(*a, r1), _disc(*b, r2)), _point(here), _point(there)


def _row(rng: np.random.Generator, k: Mapping[str, float]):
    n, r = int(k["count"]), k["radius"]
    step = k["gap"] + 2 * r
    xs = (np.arange(n) - (n - 1) / 2) * step
    offset = float(rng.uniform(-0.5, 0.5)) * step  # the line meets a gap or an obstacle
    points = _turn([(CENTRE[0] + x + offset, CENTRE[1]) for x in xs], k["tilt"])
    start, goal = _ends(rng, 3.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _cup(rng: np.random.Generator, k: Mapping[str, float]):
    w, d, r, spacing = k["width"], k["depth"], k["radius"], k["spacing"]
    centre = np.array(CENTRE) + rng.uniform(-3, 3, size=2)
    # The mouth faces -y (the start); the bottom at +d/2, the sides down to -d/2.
    corners = [centre + (-w / 2, -d / 2), centre + (-w / 2, d / 2), centre + (w / 2, d / 2), centre + (w / 2, -d / 2)]
    points: list[tuple[float, float]] = []
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        points += _line(a, b, spacing)[1 if points else 0 :]  # a corner once
    points = _turn(points, k["orientation"], (float(centre[0]), float(centre[1])))
    start, goal = _ends(rng, 3.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _wall_across(y: float, opening: float, at: float, r: float, spacing: float) -> list[tuple[float, float]]:
    """Centres of a wall of discs at height ``y``, m, with one opening of ``opening`` m
    (between surfaces) centred at ``x = at``, reaching well past both edges of the world
    (:func:`_reaching` keeps the discs that touch it, so that a turned wall still closes
    on the edges)."""
    left = np.arange(at - opening / 2 - r, BOUNDS[0] - 60.0, -spacing)
    right = np.arange(at + opening / 2 + r, BOUNDS[1] + 60.0, spacing)
    return [(float(x), y) for x in np.concatenate([left[::-1], right])]


def _reaching(points: list[tuple[float, float]], r: float) -> list[tuple[float, float]]:
    """The centres whose discs of radius ``r`` reach into the world: a wall cut there
    meets the edge with no gap the vehicle could slip through."""
    return [(x, y) for x, y in points if _inside(x, y, -r)]


def _wall(rng: np.random.Generator, k: Mapping[str, float]):
    r, spacing = k["radius"], k["spacing"]
    y = float(rng.uniform(40, 60))
    at = float(rng.uniform(15 + k["opening"] / 2, 85 - k["opening"] / 2))
    points = _reaching(_turn(_wall_across(y, k["opening"], at, r, spacing), k["tilt"], (50.0, y)), r)
    start, goal = _ends(rng, 10.0)
    return tuple(_disc(x, yy, r) for x, yy in points), start, goal


def _corridor(rng: np.random.Generator, k: Mapping[str, float]):
    r, spacing, length = k["radius"], k["spacing"], k["length"]
    half = k["width"] / 2 + r  # from the axis to the walls' centres
    y0 = 50.0 - length / 2 + float(rng.uniform(-5, 5))
    points: list[tuple[float, float]] = []
    for x in (50.0 - half, 50.0 + half):
        points += _line(np.array([x, y0]), np.array([x, y0 + length]), spacing)
    points = _turn(points, k["tilt"])
    start, goal = _ends(rng, 2.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _zigzag(rng: np.random.Generator, k: Mapping[str, float]):
    n, r, spacing, opening = int(k["walls"]), k["radius"], k["spacing"], k["opening"]
    ys = np.linspace(25, 75, n) if n > 1 else np.array([50.0])
    first = bool(rng.integers(0, 2))
    points: list[tuple[float, float]] = []
    for i, y in enumerate(ys):
        side = (i % 2 == 0) == first  # openings alternate: right, left, right...
        at = 80.0 - opening / 2 if side else 20.0 + opening / 2
        points += _wall_across(float(y), opening, at + float(rng.uniform(-5, 5)), r, spacing)
    start, goal = _ends(rng, 5.0)
    return tuple(_disc(x, y, r) for x, y in _reaching(points, r)), start, goal


# --- Dense families: an enclosure, a maze, a forest ---------------------------------------
#
# Their narrowest passages are set by the airframe: 0.5 to 1.5 m of room on each side
# of its 0.96 m, the margin the solvability check keeps (0.5 m) up to three times it.

_BODY_M = QuadrotorParams().body_radius
"""Half-size of the airframe, m (0.48)."""
NARROWEST_M = 2 * (_BODY_M + 0.5)
"""The narrowest passage of the dense families, m between surfaces (1.96): 0.5 m of room
on each side of the airframe, the solvability check's margin."""
WIDEST_M = 2 * (_BODY_M + 1.5)
"""The widest their narrowest passage is made, m (3.96): 1.5 m of room on each side."""

_GRID = 30
"""Cells along each side of the enclosure's field (BARN's 30 x 30)."""
_CHAMBER = 30
"""Depth of the enclosure's start chamber, cells (as deep as the field: 22.5 m at the
default cell)."""
_EDGE = 4
"""Room between the enclosure and the world's bounds, cells (3 m at the default cell)."""
_BEYOND = 23
"""Rows of the enclosure's world beyond the field, cells (the goal lies 12.7 to 22.7 of
them past the field, 9.5 to 17 m at the default cell)."""
_GOAL_CELLS = 200 / 3
"""From the enclosure's start to its goal along the flight, cells: BARN's 10 m at its
0.15 m cells (50 m at the default cell, 0.75 m: BARN scaled by 5)."""


def _kernel(cell: float) -> int:
    """Width of a corridor carved through the enclosure's field, cells: the least odd
    number whose width between the surfaces of the filled cells either side (``kernel x
    cell``) is at least :data:`NARROWEST_M`. Odd, so the corridor is centred on its
    route's cells; for a cell of 0.5 to 1.3 m it is at most :data:`WIDEST_M`."""
    k = max(1, math.ceil(NARROWEST_M / cell - 1e-9))
    return k if k % 2 else k + 1


def _neighbours(filled: np.ndarray, outside_rows: bool, outside_columns: bool) -> np.ndarray:
    """How many of each cell's 8 neighbours are filled, the cells beyond the first and
    last rows counted as ``outside_rows``, beyond the first and last columns as
    ``outside_columns``."""
    n, m = filled.shape
    p = np.pad(filled, ((1, 1), (0, 0)), constant_values=outside_rows)
    p = np.pad(p, ((0, 0), (1, 1)), constant_values=outside_columns)
    count = np.zeros((n, m), dtype=np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if (di, dj) != (0, 0):
                count += p[1 + di : 1 + di + n, 1 + dj : 1 + dj + m]
    return count


def _enclosure_cells(rng: np.random.Generator, k: Mapping[str, float]) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The enclosure's field, ``(rows, columns)`` True where filled, row 0 facing the
    start chamber, and the cells of the route carved through it (``[]`` where none was
    needed): every cell of the route has the ``kernel x kernel`` block centred on it
    empty (:func:`_kernel`), so a vehicle flying from one route cell to the next keeps
    at least ``kernel x cell / 2`` m from every filled cell's surface.

    A cellular automaton, as BARN's: cells filled at random with probability ``fill``,
    then ``smooth`` times at once: a cell with more than 4 filled neighbours fills, one
    with fewer than 2 empties (the side columns stay filled: the side walls)."""
    n = _GRID
    kernel = _kernel(k["cell"])
    h = kernel // 2
    for _ in range(_DRAWS):
        filled = rng.random((n, n)) < k["fill"]
        filled[:, [0, -1]] = True
        for _ in range(int(k["smooth"])):
            around = _neighbours(filled, outside_rows=False, outside_columns=True)
            filled = (filled | (around > 4)) & (around >= 2)
            filled[:, [0, -1]] = True
        route = _route(filled, kernel)
        for i, j in route:  # a block before or beyond the field reaches into it, or not
            filled[max(0, i - h) : max(0, i + h + 1), j - h : j + h + 1] = False
        if not _roomy(filled, k["cell"]):
            break
    return filled, route


_DRAWS = 20
"""Most fields the enclosure draws for a seed before it keeps one with a roomier route
than :data:`WIDEST_M` (with the default keys, seeds 0..99: 85 keep their first field,
none needs more than 6; at a fill of 0.15 most fields are that roomy)."""
_RASTER = 6
"""Points per cell of the raster :func:`_roomy` measures the field on."""


def _roomy(filled: np.ndarray, cell: float) -> bool:
    """Does the field have a route through it leaving the airframe more than 1.5 m on
    each side (every point of it further than :data:`WIDEST_M` / 2 from every filled
    cell's disc)? Measured on a raster of cell / 6 (0.125 m at the default cell): the
    distance to the nearest disc's centre exactly at each point (a Euclidean distance
    transform), the points far enough labelled, from 4 cells before the field (the
    chamber, its side walls included) to 4 cells beyond it."""
    from scipy import ndimage

    n, m = filled.shape
    s, band = _RASTER, 4 * _RASTER
    clear = np.ones((band + s * (n - 1) + 1 + band, s * (m - 1) + 1), dtype=bool)  # False at a disc's centre
    rows, cols = np.nonzero(filled)
    clear[band + s * rows, s * cols] = False
    clear[0:band:s, [0, -1]] = False  # the chamber's side walls
    room = cast(np.ndarray, ndimage.distance_transform_edt(clear)) * (cell / s) - cell / 2
    # Less the raster's spacing: a route between its points is not missed.
    labels, _ = cast(tuple[np.ndarray, int], ndimage.label(room > WIDEST_M / 2 - cell / s))
    first, last = set(labels[0][labels[0] > 0]), set(labels[-1][labels[-1] > 0])
    return bool(first & last)


def _route(filled: np.ndarray, kernel: int) -> list[tuple[int, int]]:
    """Cells from before the field's first row to beyond its last whose ``kernel``-wide
    blocks, once emptied, make a way through for the airframe: ``[]`` if the field has
    one already (a chain of cells with empty blocks, each beside the next), else the
    chain that empties the fewest filled cells (Dijkstra, 4 neighbours; the entry cost of
    a cell is 1 plus 100 per filled cell of its block, so a short detour through free
    cells is preferred to clearing one). Rows of the cells are the field's (negative
    before it, ``>= rows`` beyond it); the blocks never reach the side columns."""
    import heapq

    from scipy import ndimage

    n, m = filled.shape
    h = kernel // 2
    pad = kernel  # rows of empty cells before and after the field: the chamber and the open
    grid = np.pad(filled, ((pad, pad), (0, 0)), constant_values=False)
    grid = np.pad(grid, ((0, 0), (h, h)), constant_values=True)  # beyond the side walls: walls
    total = np.pad(np.cumsum(np.cumsum(grid.astype(np.int64), axis=0), axis=1), ((1, 0), (1, 0)))
    rows = grid.shape[0] - 2 * h  # block centres: padded rows h .. h + rows - 1, columns 0 .. m - 1
    count = total[kernel:, kernel:] - total[:-kernel, kernel:] - total[kernel:, :-kernel] + total[:-kernel, :-kernel]
    assert count.shape == (rows, m)
    inner = np.zeros((rows, m), dtype=bool)
    inner[:, h + 1 : m - 1 - h] = True  # a block clear of the side columns
    safe = (count == 0) & inner
    labels, _ = cast(tuple[np.ndarray, int], ndimage.label(safe))  # 4 neighbours
    first, last = set(labels[0][safe[0]]), set(labels[-1][safe[-1]])
    if first & last:
        return []
    cost = np.where(inner, 1 + 100 * count, -1)
    best = np.full((rows, m), np.inf)
    came = np.full((rows, m, 2), -1, dtype=np.int64)
    heap: list[tuple[float, int, int]] = []
    for j in np.flatnonzero(inner[0]):
        best[0, j] = float(cost[0, j])
        heapq.heappush(heap, (best[0, j], 0, int(j)))
    end = (-1, -1)
    while heap:
        g, i, j = heapq.heappop(heap)
        if g > best[i, j]:
            continue
        if i == rows - 1:
            end = (i, j)
            break
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < rows and 0 <= b < m and inner[a, b] and g + cost[a, b] < best[a, b]:
                best[a, b] = g + cost[a, b]
                came[a, b] = (i, j)
                heapq.heappush(heap, (float(best[a, b]), a, b))
    route = []
    i, j = end
    while i >= 0:
        route.append((i + h - pad, j))  # block centre's padded row -> the field's row
        i, j = (int(x) for x in came[i, j])
    return route[::-1]


def _enclosure(rng: np.random.Generator, k: Mapping[str, float]):
    cell = k["cell"]
    filled, _ = _enclosure_cells(rng, k)
    n = _GRID

    # Global rows: the back wall at 0, the chamber 1 .. _CHAMBER, the field after it.
    def x(j: float) -> float:
        return cell * (_EDGE + j + 0.5)

    def y(g: float) -> float:
        return cell * (_EDGE + g + 0.5)

    # A filled cell inside a blob (its 8 neighbours filled) is no disc: the blob's
    # rim already closes it, and the count stays down.
    inside = _neighbours(filled, outside_rows=False, outside_columns=False) == 8
    discs = [_disc(x(j), y(_CHAMBER + 1 + i), cell / 2) for i, j in zip(*np.nonzero(filled & ~inside), strict=True)]
    discs += [_disc(x(j), y(g), cell / 2) for g in range(_CHAMBER + 1) for j in (0, n - 1)]  # the chamber's sides
    discs += [_disc(x(j), y(0), cell / 2) for j in range(1, n - 1)]  # its back wall
    front = cell * (_EDGE + _CHAMBER + 1)  # the field's face towards the start
    centre = x((n - 1) / 2)
    start = _point((centre + cell * rng.uniform(-6, 6), front - cell * rng.uniform(14, 24)))
    goal = _point((centre + cell * rng.uniform(-6, 6), start[1] + cell * _GOAL_CELLS))
    bounds = (0.0, _rounded(cell * (2 * _EDGE + n)), 0.0, _rounded(cell * (_EDGE + _CHAMBER + 1 + n + _BEYOND + _EDGE)))
    return tuple(discs), start, goal, bounds


_MAZE_EDGE_M = 3.0
"""Room between a maze's outer wall and the world's bounds, m."""


def _maze_adjust(k: Mapping[str, float]) -> dict[str, float]:
    """A maze's radius and cell to the millimetre, the cell then widened or narrowed so
    that its corridors (``cell - 2 radius`` between the walls' surfaces) are
    :data:`NARROWEST_M` to :data:`WIDEST_M` wide."""
    r = _rounded(k["radius"])
    cell = _rounded(min(max(_rounded(k["cell"]), 2 * r + NARROWEST_M), 2 * r + WIDEST_M))
    return {**k, "radius": r, "cell": cell}


def _maze_walls(rng: np.random.Generator, rows: int, cols: int, loops: float) -> tuple[np.ndarray, np.ndarray]:
    """The walls of a ``rows x cols`` maze: ``across[i, j]`` below cell ``(i, j)`` (row
    ``rows``: the outer wall above the last row), ``along[i, j]`` left of it (column
    ``cols``: the outer wall right of the last column). A perfect maze (one route between
    any two cells) from a randomized depth-first search, then the fraction ``loops`` of
    its remaining inner walls taken away at random: several routes."""
    across = np.ones((rows + 1, cols), dtype=bool)
    along = np.ones((rows, cols + 1), dtype=bool)
    seen = np.zeros((rows, cols), dtype=bool)
    seen[0, 0] = True
    stack = [(0, 0)]
    while stack:
        i, j = stack[-1]
        ways = [(a, b) for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                if 0 <= a < rows and 0 <= b < cols and not seen[a, b]]  # fmt: skip
        if not ways:
            stack.pop()
            continue
        a, b = ways[int(rng.integers(len(ways)))]
        if a != i:
            across[max(a, i), j] = False
        else:
            along[i, max(b, j)] = False
        seen[a, b] = True
        stack.append((a, b))
    inner = [(0, i, j) for i in range(1, rows) for j in range(cols) if across[i, j]]
    inner += [(1, i, j) for i in range(rows) for j in range(1, cols) if along[i, j]]
    for w in rng.permutation(len(inner))[: round(loops * len(inner))]:
        kind, i, j = inner[int(w)]
        (along if kind else across)[i, j] = False
    return across, along


def _maze(rng: np.random.Generator, k: Mapping[str, float]):
    rows, cols, cell, r = int(k["rows"]), int(k["cols"]), k["cell"], k["radius"]
    across, along = _maze_walls(rng, rows, cols, k["loops"])
    x0 = y0 = _MAZE_EDGE_M

    def corner(i: int, j: int) -> np.ndarray:
        return np.array([x0 + j * cell, y0 + i * cell])

    # Discs at most 0.98 x 2 radius apart along a wall: touching, with a little to
    # spare for the millimetre rounding.
    steps = max(1, math.ceil(cell / (1.96 * r)))
    corners: set[tuple[int, int]] = set()
    points: list[tuple[float, float]] = []
    walls = [((i, j), (i, j + 1)) for i, j in zip(*np.nonzero(across), strict=True)]
    walls += [((i, j), (i + 1, j)) for i, j in zip(*np.nonzero(along), strict=True)]
    for a, b in walls:
        corners |= {(int(a[0]), int(a[1])), (int(b[0]), int(b[1]))}
        points += _line(corner(*a), corner(*b), cell / steps)[1:-1]
    points += [(float(p[0]), float(p[1])) for p in (corner(*c) for c in sorted(corners))]
    start = _point(corner(0, 0) + cell / 2)
    goal = _point(corner(rows - 1, cols - 1) + cell / 2)
    bounds = (0.0, _rounded(cols * cell + 2 * x0), 0.0, _rounded(rows * cell + 2 * y0))
    return tuple(_disc(px, py, r) for px, py in points), start, goal, bounds


FOREST_BOUNDS = (0.0, 100.0, 0.0, 150.0)
"""The forest's world, m: 100 m wide, flown 140 m along it."""
_FOREST_BATCH = 512
"""Candidate trunks drawn at a time."""
_FOREST_TRIES = 200
"""Most batches drawn: the forest holds fewer trunks than ``count`` when they run out."""
_FOREST_FULL = 4
"""Batches in a row with no trunk kept after which the forest is full (it holds fewer
than ``count``)."""


def _forest(rng: np.random.Generator, k: Mapping[str, float]):
    """Random sequential placement: candidates drawn in batches, each kept if its surface
    is at least ``spacing`` from those kept before it (a KD-tree against the trunks kept,
    then in order within the batch) and ``keep_clear`` from the start and the goal: the
    same as trying them one by one, in a few array operations a batch."""
    from scipy.spatial import KDTree

    xmax, ymax = FOREST_BOUNDS[1], FOREST_BOUNDS[3]
    start = (_rounded(xmax / 2 + rng.uniform(-10, 10)), 5.0)
    goal = (_rounded(xmax / 2 + rng.uniform(-10, 10)), ymax - 5.0)
    count, spacing, clear = int(k["count"]), k["spacing"], k["keep_clear"]
    low, high = sorted((k["radius_min"], k["radius_max"]))
    ends = np.array([start, goal])
    kept = np.zeros((0, 3))
    idle = 0
    for _ in range(_FOREST_TRIES):
        if len(kept) >= count or idle >= _FOREST_FULL:
            break
        r = np.round(rng.uniform(low, high, _FOREST_BATCH), 3)
        c = np.round(np.column_stack([r + rng.random(_FOREST_BATCH) * (xmax - 2 * r),
                                      r + rng.random(_FOREST_BATCH) * (ymax - 2 * r)]), 3)  # fmt: skip
        ok = (np.hypot(*(c[:, None, :] - ends[None, :, :]).transpose(2, 0, 1)) >= r[:, None] + clear).all(axis=1)
        reach = 2 * high + spacing  # the farthest two centres can be and still be too close
        tree = KDTree(c)
        if len(kept):
            near = tree.sparse_distance_matrix(KDTree(kept[:, :2]), reach, output_type="ndarray")
            close = near["v"] < r[near["i"]] + kept[near["j"], 2] + spacing
            ok[near["i"][close]] = False
        pairs = tree.query_pairs(reach, output_type="ndarray")
        pairs = pairs[ok[pairs[:, 0]] & ok[pairs[:, 1]]]
        gaps = np.hypot(*(c[pairs[:, 0]] - c[pairs[:, 1]]).T) - r[pairs[:, 0]] - r[pairs[:, 1]]
        earlier: dict[int, list[int]] = {}
        for a, b in pairs[gaps < spacing].tolist():  # query_pairs gives a < b: b must not meet an earlier one kept
            earlier.setdefault(b, []).append(a)
        taken = np.zeros(_FOREST_BATCH, dtype=bool)
        room = count - len(kept)
        for i in np.flatnonzero(ok).tolist():
            if room == 0:
                break
            if not any(taken[a] for a in earlier.get(i, ())):
                taken[i] = True
                room -= 1
        kept = np.vstack([kept, np.column_stack([c[taken], r[taken]])])
        idle = 0 if taken.any() else idle + 1
    return tuple(Obstacle(float(x), float(y), float(r)) for x, y, r in kept), start, goal, FOREST_BOUNDS


_RADIUS = Key((0.5, 2.0), "obstacle radius, m", low=0.0, high=20.0)
_WALL_R = Key(2.0, "radius of a wall's discs, m", low=0.1, high=10.0)
_WALL_SPACING = Key(4.0, "centre spacing of a wall's discs, m (twice the radius: touching)", low=0.2, high=50.0)

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in [
        Family("clutter", "random round obstacles", {
            "count": Key(20, "number of obstacles", integer=True, high=1000),
            "radius_min": Key(0.5, "smallest radius, m", high=20.0),
            "radius_max": Key(2.0, "largest radius, m", high=20.0),
            "spacing": Key(2.0, "least gap between surfaces, m", high=50.0),
            "keep_clear": Key(6.0, "least distance from the start and the goal, m", high=50.0),
        }, _clutter),
        Family("pair", "two obstacles across the line (the paper's experiment)", {
            "gap": Key((8.0, 22.0), "gap between the surfaces, m", high=90.0),
            "radius": Key(0.5, "obstacle radius, m", high=10.0),
            "tilt": Key((-30.0, 30.0), "turn of the pair's axis from square to the line, deg", low=-90, high=90),
            "rotation": Key((0.0, 360.0), "turn of the whole scene about the centre, deg", low=-360, high=360),
        }, _pair),
        Family("row", "a row of obstacles across the line", {
            "count": Key((3, 6), "number of obstacles", integer=True, low=1, high=30),
            "gap": Key((8.0, 16.0), "gap between neighbours' surfaces, m", high=50.0),
            "radius": _RADIUS,
            "tilt": Key((-20.0, 20.0), "turn of the row, deg", low=-90, high=90),
        }, _row),
        Family("cup", "a U of touching discs, its mouth towards the start", {
            "width": Key((15.0, 35.0), "width, m", low=1.0, high=90.0),
            "depth": Key((8.0, 20.0), "depth, m", low=1.0, high=90.0),
            "radius": Key(1.0, "radius of its discs, m", low=0.1, high=10.0),
            "spacing": Key(2.0, "centre spacing of its discs, m", low=0.2, high=20.0),
            "orientation": Key((-30.0, 30.0), "turn of the mouth from facing the start, deg", low=-180, high=180),
        }, _cup),
        Family("wall", "a wall from edge to edge with one opening", {
            "opening": Key((4.0, 12.0), "width of the opening between surfaces, m", low=0.0, high=70.0),
            "radius": _WALL_R,
            "spacing": _WALL_SPACING,
            "tilt": Key((-15.0, 15.0), "turn of the wall, deg", low=-45, high=45),
        }, _wall),
        Family("corridor", "two walls of discs along the line", {
            "width": Key((10.0, 30.0), "width between the walls' surfaces, m", low=0.0, high=80.0),
            "length": Key((30.0, 60.0), "length, m", low=1.0, high=80.0),
            "radius": Key(1.0, "radius of the walls' discs, m", low=0.1, high=10.0),
            "spacing": Key(5.0, "centre spacing along a wall, m", low=0.2, high=50.0),
            "tilt": Key((-15.0, 15.0), "turn of the corridor, deg", low=-45, high=45),
        }, _corridor),
        Family("zigzag", "staggered walls, openings on alternating sides", {
            "walls": Key(2, "number of walls", integer=True, low=1, high=5),
            "opening": Key((6.0, 12.0), "width of each opening, m", low=0.0, high=40.0),
            "radius": _WALL_R,
            "spacing": _WALL_SPACING,
        }, _zigzag),
        Family("enclosure", "a BARN-like cellular field closing a start chamber", {
            "cell": Key(0.75, "cell size of the 30 x 30 field, m (BARN's 0.15 m x 5); its filled cells are discs of"
                        " half this", low=0.5, high=1.3),
            "fill": Key((0.2, 0.29), "fraction of the field's cells filled at random, before smoothing",
                        low=0.0, high=1.0),
            "smooth": Key((2, 4), "smoothing steps of the cellular automaton", integer=True, low=0, high=10),
        }, _enclosure, clear=0.0),
        Family("maze", "a grid maze of touching discs, corner to corner", {
            "rows": Key((6, 9), "rows of cells", integer=True, low=2, high=12),
            "cols": Key((6, 9), "columns of cells", integer=True, low=2, high=12),
            "cell": Key((3.5, 4.7), "cell size, m (made 2 radius + 1.96 .. 2 radius + 3.96: corridors 1.96 to"
                        " 3.96 m wide)", low=1.0, high=20.0),
            "radius": Key((0.4, 0.6), "radius of the walls' discs, m", low=0.3, high=2.0),
            "loops": Key((0.0, 0.3), "fraction of the perfect maze's inner walls taken away (0: one route)",
                         low=0.0, high=1.0),
        }, _maze, clear=0.0, adjust=_maze_adjust),
        Family("forest", "hundreds of thin trunks, flown 140 m through", {
            "count": Key((200, 400), "number of trunks (fewer if no more fit)", integer=True, high=1500),
            "radius_min": Key(0.25, "smallest trunk radius, m", low=0.05, high=5.0),
            "radius_max": Key(0.6, "largest trunk radius, m", low=0.05, high=5.0),
            "spacing": Key((1.96, 3.96), "least gap between trunks' surfaces, m", low=0.5, high=50.0),
            "keep_clear": Key(3.0, "least distance from the start and the goal to a trunk's surface, m",
                              low=0.5, high=50.0),
        }, _forest),
    ]
}  # fmt: skip
"""Every family by name."""

DEFAULT_FAMILIES: tuple[str, ...] = (
    "clutter:count=10", "clutter", "clutter:count=40", "pair", "row", "cup", "wall", "corridor", "zigzag",
    "enclosure", "maze", "forest",
)  # fmt: skip
"""What a sweep flies when it is given neither scenes nor families: every family, the
clutter at 10, 20 and 40 obstacles."""


# --- Specs and ids ---------------------------------------------------------------------


def parse_spec(text: str) -> FamilySpec:
    """A family from ``NAME`` or ``NAME:KEY=VALUE,KEY=VALUE`` (also ``NAME+KEY=VALUE``,
    as ids write it). A value is a number or ``LOW..HIGH``. Raises :class:`FamilyError`."""
    split = re.search(r"[:+]", text)
    name, rest = (text[: split.start()], text[split.end() :]) if split else (text, "")
    name = name.strip()
    if name not in FAMILIES:
        raise FamilyError(f"unknown family {name[:40]!r} (choose from {', '.join(FAMILIES)})")
    family = FAMILIES[name]
    values: dict[str, Value] = {}
    for item in [x for x in re.split(r"[,+]", rest) if x.strip()]:
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise FamilyError(f"family {name}: expected KEY=VALUE, got {item[:40]!r}")
        if key not in family.keys:
            raise FamilyError(f"family {name}: unknown key {key[:40]!r} (known: {', '.join(family.keys)})")
        values[key] = _value(name, key, family.keys[key], raw.strip())
    return FamilySpec(family, {k: v for k, v in values.items() if v != family.keys[k].default})


def _value(family: str, key: str, spec: Key, raw: str) -> Value:
    parts = raw.split("..")
    if len(parts) > 2 or not raw:
        raise FamilyError(f"family {family}: {key} must be a number or LOW..HIGH, got {raw[:40]!r}")
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise FamilyError(f"family {family}: {key} must be a number or LOW..HIGH, got {raw[:40]!r}") from None
    for x in numbers:
        if not (math.isfinite(x) and spec.low <= x <= spec.high):
            raise FamilyError(
                f"family {family}: {key} must be in [{_number(spec.low)}, {_number(spec.high)}], got {x!r}"
            )
        if spec.integer and not x.is_integer():
            raise FamilyError(f"family {family}: {key} must be an integer, got {x!r}")
    if len(numbers) == 2:
        if numbers[0] > numbers[1]:
            raise FamilyError(f"family {family}: {key} range must be LOW..HIGH with LOW <= HIGH, got {raw[:40]!r}")
        return (numbers[0], numbers[1]) if numbers[0] < numbers[1] else numbers[0]
    return numbers[0]


ID = re.compile(r"^(?P<spec>[a-z]+(?:\+[A-Za-z_]+=[-0-9.e]+(?:\.\.[-0-9.e]+)?)*)-s(?P<seed>\d{4,})$")
"""A generated scene's id: ``FAMILY-sNNNN`` or ``FAMILY+KEY=VALUE...-sNNNN``."""


def parse_id(text: str) -> tuple[FamilySpec, int] | None:
    """The family and seed of the id ``text``, or None if it is not an id."""
    match = ID.match(text)
    if match is None or match.group("spec").split("+")[0] not in FAMILIES:
        return None
    return parse_spec(match.group("spec")), int(match.group("seed"))


def _rng(family: str, seed: int) -> np.random.Generator:
    """The family's generator for ``seed``: the same numbers on every machine (not
    Python's ``hash``, which changes from run to run)."""
    return np.random.default_rng([zlib.crc32(family.encode()), seed])


def generate(spec: FamilySpec, seed: int) -> Scene:
    """The scene of ``spec`` for ``seed`` (>= 0)."""
    if seed < 0:
        raise FamilyError(f"seed must be >= 0, got {seed}")
    rng = _rng(spec.family.name, seed)
    drawn: dict[str, float] = {}
    for key, k in spec.family.keys.items():  # every key draws, in order: a key given leaves the others' draws alone
        v = spec.value(key)
        if isinstance(v, tuple):
            x = float(rng.integers(int(v[0]), int(v[1]) + 1)) if k.integer else float(rng.uniform(*v))
        else:
            rng.uniform()
            x = float(v)
        drawn[key] = x
    if spec.family.adjust is not None:
        drawn = spec.family.adjust(drawn)
    made = spec.family.make(rng, drawn)
    obstacles, start, goal = made[0], made[1], made[2]
    bounds = made[3] if len(made) == 4 else BOUNDS
    keys = ", ".join(f"{k}={_number(round(v, 3))}" for k, v in drawn.items())
    sid = spec.scene_id(seed)
    clear = spec.family.clear
    return Scene(
        name=sid,
        description=f"Generated by the {spec.family.name} family ({spec.family.doc}), seed {seed}: {keys}.",
        bounds=bounds,
        start=start,
        goal=goal,
        obstacles=tuple(o for o in obstacles if not (clear > 0 and _covers(o, start, goal, clear=clear))),
    )


def _covers(o: Obstacle, *points: tuple[float, float], clear: float = 1.5) -> bool:
    """Does ``o`` reach within ``clear`` m of any of ``points`` (a start or goal the
    vehicle could not start at)?"""
    return any(math.hypot(o.x - x, o.y - y) < o.radius + clear for x, y in points)


def describe() -> str:
    """Every family with its keys and defaults, for ``--help`` and the README."""
    lines = []
    for f in FAMILIES.values():
        keys = ", ".join(f"{k}={_text(v.default)}" for k, v in f.keys.items())
        lines.append(f"{f.name}: {f.doc} ({keys})")
    return "\n".join(lines)


def load_scene(ref: str | Path) -> Scene:
    """The scene ``ref`` names: a scene file (a path that exists), a shipped scene's name
    (``paper_fig7``), or a generated scene's id (``clutter-s0007``), in that order."""
    try:
        return scenes.load(ref)
    except scenes.SceneError:
        found = parse_id(str(ref)) if not Path(ref).exists() else None
        if found is None:
            raise
        return generate(*found)
