"""The per-vehicle state of the planners that cannot be trapped: ``harmonic`` and ``escape``.

Both fly by a navigation field (:mod:`apf_viz.navigation`) computed on a grid of the
obstacles the vehicle has sensed, the unknown taken as free, and computed again when it
senses a new one. Their pull has the modified attraction's magnitude (eqs (10)-(12),
(44)-(47): ``k_a d`` within ``d_l`` of the goal, ``k_a d_l`` beyond) along the field's
direction: a harmonic potential is nearly flat far from the goal (it falls like a power
of the distance in the open and exponentially along a corridor), but its direction is
as good there as anywhere, so the force stays usable everywhere. The force flown is
:func:`track`'s: the speed that pull would reach against the damping, along its
direction; the simulation's speed governor (:mod:`apf_viz.governor`) then holds it to
what lets the vehicle stop before every obstacle it knows.

- :class:`HarmonicGuide` (``harmonic``): the harmonic potential's direction, always.
  By default it senses the whole world at once (``sensing_range`` 1,000 m): a complete
  global reference, solved once; with a shorter range it is solved again as it senses.
- :class:`EscapeGuide` (``escape``): the modified field until the vehicle is trapped (a
  true local minimum, a limit cycle, no progress for ``patience``, or the world's edge
  ahead), then the geodesic field of its sensed map until it is ``leave_margin`` nearer
  the goal than where it was trapped and out of every known obstacle's repulsion range,
  then the modified field again: TangentBug's rule for leaving an obstacle
  (Kamon, Rivlin and Rimon 1998), with the sensed map in place of one boundary, so the
  way out is the shortest the vehicle knows of rather than a side chosen in advance.
  Trapped again no nearer the goal than before, it keeps to the map until the goal.
  Where even the optimistic map (the unknown free) joins the vehicle to the goal by no
  free path, no path exists: the outcome ``no_path``.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import ndimage

from apf_viz import navigation as nav
from apf_viz.checks import ParamError
from apf_viz.planners import PlannerParams

log = logging.getLogger(__name__)

MAX_NODES = 4_000_000
"""Most nodes in a navigation grid (a 1,000 m world at 0.5 m): a larger one is refused."""


@dataclass
class Mode:
    """What a guide is doing, for the status and the drawing."""

    escaping: bool = False
    """Flying by its map (``escape``; ``harmonic`` always does)."""
    since: float = 0.0
    """When the current escape began, s."""
    trapped_at: tuple[float, float] | None = None
    """Where it was trapped last, m."""
    trap_distance: float = math.inf
    """Its distance to the goal there, m."""
    best_trap: float = math.inf
    """The nearest to the goal it has been trapped, m."""
    keep: bool = False
    """Trapped again no nearer the goal: it keeps to its map until the goal."""
    why: str = ""
    """What trapped it: ``local_minimum``, ``limit_cycle``, ``edge`` or ``no_progress``."""
    escapes: int = 0
    """Escapes begun."""
    best_distance: float = math.inf
    """On the modified field: the nearest to the goal it has been since :attr:`best_time`, m."""
    best_time: float = 0.0
    """When it last came 1 m nearer the goal (or the field last took over), s."""

    def shifted(self, dt: float) -> Mode:
        """This mode with its times ``dt`` s later: on another clock (a flight's, or the
        next segment's after an edit, whose simulation starts at 0 s)."""
        return replace(self, since=self.since + dt, best_time=self.best_time + dt)


@dataclass(frozen=True)
class Guidance:
    """What a guided vehicle's navigation field is doing, for the app and the status."""

    force: np.ndarray | None
    """The pull it flies by now, N ``(2,)`` (in place of the attraction and repulsion);
    None while ``escape`` flies the modified field."""
    potential: float
    """Its navigation potential there, J (nan when none)."""
    text: str
    """In words: "escaping by its map since t = 31.2 s, until 12.0 m from the goal;
    trapped at (44.0, 32.1) m by a local minimum"."""
    route: np.ndarray
    """The route its field leads along from where it is, ``(K, 2)``, m (empty: none)."""
    trapped_at: tuple[float, float] | None
    """Where it was trapped last, m (``escape``)."""


def _cached_route(holder: Any, field: np.ndarray, grid: nav.NavGrid, xy: np.ndarray, solves: int,
                  ascending: bool) -> np.ndarray:  # fmt: skip
    """:func:`apf_viz.navigation.route` from ``xy``, computed again only when the vehicle
    reaches another node or the field is solved again (the app asks at every publication)."""
    key = (solves, grid.node(float(xy[0]), float(xy[1])))
    cached = getattr(holder, "_route", None)
    if cached is None or cached[0] != key:
        cached = (key, nav.route(field, grid, (float(xy[0]), float(xy[1])), ascending=ascending))
        holder._route = cached
    return cached[1]


Solved = tuple[Hashable, nav.NavGrid, np.ndarray, np.ndarray, int]
"""A navigation map: its key, its grid, its field, its room (each node's distance to
the nearest blocked node, m) and how many obstacles it knew."""
Solve = Callable[[], tuple[nav.NavGrid, np.ndarray, np.ndarray, int]]
"""What solves a map: its grid, its field, its room and how many obstacles it knows."""


class MapSolver:
    """Solves navigation maps on a thread of its own, for a world edited while it flies
    (the app: an obstacle dragged across a harmonic vehicle's map made the flight, and
    the map sent to the browser, wait 0.4 s for each sparse solve).

    A guide made after an edit flies the map its *lineage* (its kind of field on these
    bounds at this spacing) had before the edit while the new one is solved here; it
    takes the new one at its first step after the solve. A request replaces the one of
    its lineage not yet begun (a drag: the newest world wins). A lineage's first map is
    solved where it is asked for, as without a solver, so a flight that is not edited
    flies exactly as it does headless.
    """

    def __init__(self) -> None:
        self._lock = threading.Condition()
        self._wanted: dict[Hashable, tuple[Hashable, Solve]] = {}
        self._solved: dict[Hashable, Solved] = {}
        self._busy = False

    def last(self, lineage: Hashable) -> Solved | None:
        """The newest map solved for ``lineage`` (None: none yet)."""
        with self._lock:
            return self._solved.get(lineage)

    def keep(self, lineage: Hashable, solved: Solved) -> None:
        """Record ``solved`` (solved elsewhere) as ``lineage``'s newest map."""
        with self._lock:
            self._solved[lineage] = solved

    def request(self, lineage: Hashable, key: Hashable, solve: Solve) -> None:
        """Have ``solve()`` (its grid, field, room and known count) solved for ``lineage`` as
        the map ``key``, unless it is that lineage's newest map or is wanted already."""
        with self._lock:
            done = self._solved.get(lineage)
            wanted = self._wanted.get(lineage)
            if (done is not None and done[0] == key) or (wanted is not None and wanted[0] == key):
                return
            self._wanted[lineage] = (key, solve)
            if not self._busy:
                self._busy = True
                threading.Thread(target=self._loop, name="apf-viz-nav-solver", daemon=True).start()
            self._lock.notify_all()

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until nothing is left to solve; is nothing?"""
        with self._lock:
            return self._lock.wait_for(lambda: not self._busy, timeout)

    def _loop(self) -> None:
        while True:
            with self._lock:
                if not self._wanted:
                    self._busy = False  # the thread ends; the next request starts another
                    self._lock.notify_all()
                    return
                lineage = next(iter(self._wanted))
                key, solve = self._wanted.pop(lineage)
            try:
                grid, field, room, known = solve()
            except Exception:  # a map that cannot be solved leaves the vehicle on its last one
                log.exception("navigation map not solved")
                continue
            with self._lock:
                self._solved[lineage] = (key, grid, field, room, known)


class _Map:
    """A navigation field on the grid of the known obstacles, computed again when the
    set of known obstacles changes (with a :class:`MapSolver`, off the caller's thread
    the first time after an edit)."""

    def __init__(self, bounds: tuple[float, float, float, float], obstacles: np.ndarray, goal: tuple[float, float],
                 inflate: float, cell: float,
                 solve: Callable[[nav.NavGrid, tuple[float, float], np.ndarray], np.ndarray],
                 room: Callable[[nav.NavGrid], np.ndarray], lineage: Hashable = None,
                 solver: MapSolver | None = None):  # fmt: skip
        xmin, xmax, ymin, ymax = bounds
        nodes = (math.floor((xmax - xmin) / cell) + 1) * (math.floor((ymax - ymin) / cell) + 1)
        if nodes > MAX_NODES:
            raise ParamError("nav_cell", f"{cell:g} m over a {xmax - xmin:g} x {ymax - ymin:g} m world makes {nodes:,}"
                                         f" grid nodes (at most {MAX_NODES:,}): raise nav_cell")  # fmt: skip
        self.bounds, self.obstacles, self.goal = bounds, obstacles, goal
        self.inflate, self.cell, self._solve, self._room = inflate, cell, solve, room
        self.lineage = (lineage, tuple(bounds), float(inflate), float(cell))
        self._goal_key = tuple(map(float, goal))
        self._mask: bytes | None = None
        """The known obstacles (as bytes) the installed or awaited map was asked for."""
        self._solver = solver
        self._key: Hashable | None = None
        """The key of the map installed (the goal and the known obstacles)."""
        self._inherited = False
        """Is the map installed its lineage's from before an edit (the new one being solved)?"""
        self.known_count = 0
        """How many obstacles the installed map knows."""
        self.grid: nav.NavGrid | None = None
        self.field: np.ndarray | None = None
        self.room: np.ndarray | None = None
        """Each node's distance to the nearest blocked node of the installed map, m
        (computed with the field, off the caller's thread when the field is)."""
        self.solves = 0
        """How many times a field was installed."""

    @property
    def inherited(self) -> bool:
        """Is the installed map a stand-in, its lineage's from before an edit, flown only
        while the edited world's is solved (what it says of the way to the goal is not
        yet true)?"""
        return self._inherited

    def _solved(self, known: np.ndarray) -> tuple[nav.NavGrid, np.ndarray, np.ndarray, int]:
        grid = nav.nav_grid(self.bounds, self.obstacles[known], self.inflate, self.cell)
        room = self._room(grid)
        return grid, self._solve(grid, self.goal, room), room, int(known.sum())

    def _install(self, solved: Solved, inherited: bool) -> None:
        self._key, self.grid, self.field, self.room, self.known_count = solved
        self._inherited = inherited
        self.solves += 1

    def update(self, known: np.ndarray) -> bool:
        """Compute the field again if ``known`` changed; was a field installed?"""
        mask = known.tobytes()
        if mask == self._mask and not self._inherited:  # every period: the cheap test first
            return False
        self._mask = mask
        key = (self._goal_key, self.obstacles[known].tobytes())
        if key == self._key:
            return False
        solver = self._solver
        if solver is not None and (self.field is None or self._inherited):
            last = solver.last(self.lineage)
            if last is not None and last[0] == key:
                self._install(last, inherited=False)
                return True
            if last is not None:  # after an edit: fly the lineage's map while this one is solved
                mask = known.copy()
                solver.request(self.lineage, key, lambda: self._solved(mask))
                if self.field is None:
                    self._install(last, inherited=True)
                    return True
                return False
        grid, field, room, count = self._solved(known)
        self._install((key, grid, field, room, count), inherited=False)
        if solver is not None:
            solver.keep(self.lineage, (key, grid, field, room, count))
        return True


def _harmonic(grid: nav.NavGrid, goal: tuple[float, float], room: np.ndarray) -> np.ndarray:
    """:func:`apf_viz.navigation.harmonic` as a map's solve (it has no use for the room)."""
    return nav.harmonic(grid, goal)


def _no_room(grid: nav.NavGrid) -> np.ndarray:
    """No room computed (``harmonic``'s map has no use for one)."""
    return np.zeros((0, 0))


def _room(grid: nav.NavGrid) -> np.ndarray:
    """Distance from each node of ``grid`` to the nearest blocked node, m."""
    return np.asarray(ndimage.distance_transform_edt(~grid.blocked), dtype=float) * grid.cell


def _pull(params: PlannerParams, goal: np.ndarray, xy: np.ndarray, gx: float, gy: float) -> np.ndarray:
    """The modified attraction's magnitude (eqs (10)-(12), (44)-(47)) along ``(gx, gy)``
    (straight to the goal where the field gives no direction), N."""
    to_goal = goal - xy
    d = math.hypot(float(to_goal[0]), float(to_goal[1]))
    norm = math.hypot(gx, gy)
    if norm > 0 and math.isfinite(norm):
        ux, uy = gx / norm, gy / norm
    else:
        ux, uy = float(to_goal[0]) / max(d, 1e-12), float(to_goal[1]) / max(d, 1e-12)
    magnitude = params.k_a * min(d, params.d_l)
    return np.array([magnitude * ux, magnitude * uy])


def track(params: PlannerParams, pull: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The force, N, that flies along ``pull``'s direction at the speed the pull would
    reach against the damping (``|pull| / xi``): ``2 xi (v_des - v) + xi v``, the last
    term cancelling the damping the simulation adds, the whole capped at ``1.5 k_a d_l``.
    How fast it may go where obstacles are near is the governor's to say
    (:mod:`apf_viz.governor`): it brakes for each obstacle by its distance and the
    speed towards it, where a limit by the distance to the nearest one in any direction
    slowed the vehicle to 1 m/s along every corridor."""
    xi = params.damping
    magnitude = float(np.hypot(*pull))
    if magnitude == 0 or xi <= 0:
        return pull
    wanted = pull / xi  # the terminal speed |pull| / xi along it
    force = 2 * xi * (wanted - velocity) + xi * velocity
    limit = 1.5 * params.k_a * params.d_l if math.isfinite(params.d_l) else 1.5 * magnitude  # room to brake
    norm = float(np.hypot(*force))
    return force if norm <= limit else force * (limit / norm)


class HarmonicGuide:
    """``harmonic``: the harmonic potential of the sensed map, its direction always."""

    def __init__(self, bounds, obstacles: np.ndarray, goal, params: PlannerParams, body_radius: float,
                 solver: MapSolver | None = None):  # fmt: skip
        self.params = params
        self.goal = np.asarray(goal, dtype=float)
        self.map = _Map(bounds, obstacles, goal, body_radius + params.nav_margin, params.nav_cell, _harmonic,
                        _no_room, lineage="harmonic", solver=solver)  # fmt: skip
        self.mode = Mode(escaping=True)
        self.clock = 0.0
        """When its simulation began on the flight's clock, s (the app flies a flight in
        segments, one per edit; a guide's text that gives a time gives the flight's:
        ``escape``'s does, ``harmonic``'s gives none)."""
        self.last: tuple[np.ndarray, float] | None = None
        """The last pull, N, and potential, J, it gave."""

    def pull(self, xy: np.ndarray, velocity: np.ndarray, known: np.ndarray, t: float) -> tuple[np.ndarray, float]:
        """The force, N (:func:`track` along the field's direction), and the potential at
        ``xy``, J: ``-k_a d_l ln psi`` times 1 m, a navigation function (``psi`` taken as
        at least 1e-300 where it is 0, cut off from the goal: about 690.8 k_a d_l)."""
        self.map.update(known)
        grid, psi = self.map.grid, self.map.field
        assert grid is not None and psi is not None
        value, gx, gy = nav.sample(psi, grid.x0, grid.y0, grid.cell, float(xy[0]), float(xy[1]))
        potential = -self.params.k_a * self.params.d_l * math.log(max(value, 1e-300))
        return track(self.params, _pull(self.params, self.goal, xy, gx, gy), velocity), potential

    def connected(self, xy: np.ndarray) -> bool:
        """Is there a free path on the map from ``xy`` to the goal (``psi > 0`` there)?"""
        assert self.map.grid is not None
        grid = self.map.grid
        blocked = grid.blocked.copy()
        blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
        edged = nav.NavGrid(grid.x0, grid.y0, grid.cell, blocked)
        return nav.connected(edged, (float(xy[0]), float(xy[1])), (float(self.goal[0]), float(self.goal[1])))

    def guidance(self, xy: np.ndarray) -> Guidance:
        known = self.map.known_count
        solves = "once" if self.map.solves == 1 else f"{self.map.solves} times"
        text = f"climbing the harmonic field of {known} known obstacles (solved {solves})"
        force, potential = self.last if self.last is not None else (None, math.nan)
        return Guidance(force, potential, text, self.route(xy), None)

    def route(self, xy: np.ndarray) -> np.ndarray:
        """The route the field leads along from ``xy``, ``(K, 2)``, m (for drawing)."""
        if self.map.grid is None or self.map.field is None:
            return np.zeros((0, 2))
        return _cached_route(self, self.map.field, self.map.grid, xy, self.map.solves, ascending=True)


class EscapeGuide:
    """``escape``: the modified field, and the geodesic field of the sensed map while it
    escapes a trap (see the module's docstring)."""

    def __init__(self, bounds, obstacles: np.ndarray, goal, params: PlannerParams, body_radius: float,
                 solver: MapSolver | None = None):  # fmt: skip
        self.params = params
        self.bounds = bounds
        self.goal = np.asarray(goal, dtype=float)
        self.body_radius = body_radius
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        lineage = ("escape", float(body_radius), float(params.nav_keep_off))
        self.map = _Map(bounds, obstacles, goal, body_radius + params.nav_margin, params.nav_cell, self._solve,
                        self._room, lineage=lineage, solver=solver)  # fmt: skip
        self.mode = Mode()
        self.clock = 0.0
        """When its simulation began on the flight's clock, s (see :attr:`HarmonicGuide.clock`)."""
        self.last: tuple[np.ndarray, float] | None = None
        """The last pull, N, and potential, J, it gave (None: the modified field flies)."""

    def _free(self, grid: nav.NavGrid) -> nav.NavGrid:
        """``grid`` with the nodes within the airframe's half-size of the world's edge blocked too."""
        blocked = grid.blocked.copy()
        k = max(1, int(math.ceil(self.body_radius / grid.cell)))
        blocked[:k, :] = blocked[-k:, :] = True
        blocked[:, :k] = blocked[:, -k:] = True
        return nav.NavGrid(grid.x0, grid.y0, grid.cell, blocked)

    def _room(self, grid: nav.NavGrid) -> np.ndarray:
        """Distance from each node of ``grid`` to the nearest inflated obstacle or edge, m."""
        return _room(self._free(grid))

    def _solve(self, grid: nav.NavGrid, goal: tuple[float, float], room: np.ndarray) -> np.ndarray:
        """The geodesic field, a node dearer the nearer it is to an inflated obstacle
        (up to 4 times within ``nav_keep_off``): where there is room, the route keeps
        off them; where there is not, it goes through. (It reads only ``grid`` and the
        parameters: a :class:`MapSolver` runs it on its own thread.)"""
        free = self._free(grid)
        near = np.clip(1.0 - room / max(self.params.nav_keep_off, 1e-9), 0.0, 1.0)
        cost = np.where(free.blocked, nav.BLOCKED_COST, 1.0 + 3.0 * near * near)
        return nav.geodesic(free, goal, cost)

    def _open(self, xy: np.ndarray, known: np.ndarray) -> bool:
        """Is ``xy`` out of the repulsion range ``d_o`` of every known obstacle?"""
        discs = self.obstacles[known]
        if len(discs) == 0:
            return True
        surface = np.hypot(discs[:, 0] - xy[0], discs[:, 1] - xy[1]) - discs[:, 2]
        return bool(surface.min() > self.params.d_o)

    def connected(self, xy: np.ndarray) -> bool:
        """Is there a free path on the sensed map (the unknown free) from ``xy`` to the goal?"""
        assert self.map.grid is not None
        return nav.connected(self._free(self.map.grid), (float(xy[0]), float(xy[1])), (self.goal[0], self.goal[1]))

    def no_progress(self, xy: np.ndarray, t: float) -> bool:
        """On the modified field, has the vehicle come no nearer the goal by 1 m for
        ``patience`` s?"""
        m = self.mode
        d = math.hypot(float(xy[0] - self.goal[0]), float(xy[1] - self.goal[1]))
        if d < m.best_distance - 1.0:
            m.best_distance, m.best_time = d, t
        return t - m.best_time > self.params.patience

    def near_edge(self, xy: np.ndarray, velocity: np.ndarray) -> bool:
        """Is the vehicle within ``edge_guard`` of the world's edge, heading out?"""
        xmin, xmax, ymin, ymax = self.bounds
        g = self.params.edge_guard
        x, y, vx, vy = float(xy[0]), float(xy[1]), float(velocity[0]), float(velocity[1])
        return (
            (x - xmin < g and vx < 0)
            or (xmax - x < g and vx > 0)
            or (y - ymin < g and vy < 0)
            or (ymax - y < g and vy > 0)
        )

    def trap(self, xy: np.ndarray, known: np.ndarray, t: float, why: str) -> bool:
        """Trapped at ``xy`` (by ``why``): begin an escape by the map. False if there is no
        path to escape by (``no_path``)."""
        d = math.hypot(float(xy[0] - self.goal[0]), float(xy[1] - self.goal[1]))
        m = self.mode
        if d >= m.best_trap - self.params.leave_margin:
            m.keep = True  # no nearer than the last trap: keep to the map from now on
        m.escaping, m.since, m.why = True, t, why
        m.trapped_at, m.trap_distance, m.best_trap = (float(xy[0]), float(xy[1])), d, min(m.best_trap, d)
        m.escapes += 1
        self.map.update(known)
        return self.map.inherited or self.connected(xy)  # a stand-in map: asked again when the real one comes

    def pull(
        self, xy: np.ndarray, velocity: np.ndarray, known: np.ndarray, t: float
    ) -> tuple[np.ndarray, float] | None:
        """While escaping: the force, N, and the potential, J (the modified attraction's
        law of the geodesic distance), at ``xy``; None when the modified field flies."""
        m = self.mode
        if not m.escaping:
            return None
        d = math.hypot(float(xy[0] - self.goal[0]), float(xy[1] - self.goal[1]))
        self.map.update(known)
        grid, field = self.map.grid, self.map.field
        assert grid is not None and field is not None
        value, gx, gy = nav.sample(field, grid.x0, grid.y0, grid.cell, float(xy[0]), float(xy[1]))
        if not m.keep and d < m.trap_distance - self.params.leave_margin and self._open(xy, known):
            # Nearer the goal than where it was trapped, and out of every known
            # obstacle's repulsion, which made the trap: the field again.
            m.escaping = False
            m.best_distance, m.best_time = d, t  # the field's patience starts again
            return None
        ka, dl = self.params.k_a, self.params.d_l
        potential = 0.5 * ka * value * value if value <= dl else ka * dl * (value - 0.5 * dl)
        return track(self.params, _pull(self.params, self.goal, xy, -gx, -gy), velocity), potential

    def guidance(self, xy: np.ndarray) -> Guidance:
        m = self.mode
        where = "" if m.trapped_at is None else f"trapped at ({m.trapped_at[0]:.1f}, {m.trapped_at[1]:.1f}) m"
        why = {"local_minimum": "a local minimum", "limit_cycle": "a limit cycle", "edge": "the world's edge",
               "no_progress": "no progress"}  # fmt: skip
        if m.escaping:
            rule = (
                "until the goal"
                if m.keep
                else f"until {m.trap_distance - self.params.leave_margin:.1f} m from the goal"
            )
            since = m.since + self.clock
            text = f"escaping by its map since t = {since:.1f} s, {rule}; {where} by {why.get(m.why, m.why)}"
        elif m.escapes:
            text = f"on the modified field again after {m.escapes} escape{'s' if m.escapes > 1 else ''}; last {where}"
        else:
            text = "on the modified field"
        force, potential = self.last if (self.last is not None and m.escaping) else (None, math.nan)
        return Guidance(force, potential, text, self.route(xy), m.trapped_at)

    def route(self, xy: np.ndarray) -> np.ndarray:
        """The route of the escape from ``xy``, ``(K, 2)``, m (for drawing); empty when not escaping."""
        if not self.mode.escaping or self.map.grid is None or self.map.field is None:
            return np.zeros((0, 2))
        return _cached_route(self, self.map.field, self.map.grid, xy, self.map.solves, ascending=False)


Guide = HarmonicGuide | EscapeGuide


def harmonic_surface(bounds, obstacles: np.ndarray, goal, params: PlannerParams, body_radius: float,
                     x: np.ndarray, y: np.ndarray) -> np.ndarray:  # fmt: skip
    """``harmonic``'s potential, J, at the points ``x``, ``y`` (m, any equal shapes):
    ``-k_a d_l ln psi`` of the harmonic field of ``obstacles`` (``(M, 3)``, those the
    vehicle knows), as :meth:`HarmonicGuide.pull` gives it but infinite where ``psi`` is
    0 (inside the inflated obstacles, on the world's edge, cut off from the goal)."""
    m = _Map(bounds, np.asarray(obstacles, dtype=float).reshape(-1, 3), goal, body_radius + params.nav_margin,
             params.nav_cell, _harmonic, _no_room)  # fmt: skip
    m.update(np.ones(len(m.obstacles), dtype=bool))
    assert m.grid is not None and m.field is not None
    psi = nav.sample_many(m.field, m.grid, x, y)
    with np.errstate(divide="ignore"):
        return -params.k_a * params.d_l * np.log(psi)


def make_guide(planner_guide: str, bounds, obstacles: np.ndarray, goal, params: PlannerParams,
               body_radius: float, solver: MapSolver | None = None) -> Guide:  # fmt: skip
    """The guide of a vehicle flying a planner whose :attr:`~apf_viz.planners.Planner.guide`
    is ``planner_guide`` (``solver``: see :class:`MapSolver`)."""
    cls = HarmonicGuide if planner_guide == "harmonic" else EscapeGuide
    return cls(bounds, np.asarray(obstacles, dtype=float).reshape(-1, 3), goal, params, body_radius, solver)
