"""``escape``: the paper's modified field, and the geodesic field of the sensed map while
it escapes a trap.

A reactive planner that knows only what it has sensed. It flies the modified field
(eqs (10)-(17), (44)-(53)) until it is trapped: a true local minimum or a limit cycle
(the simulation's tests), no progress for ``patience``, or the world's edge ahead (its
own, :meth:`EscapeGuide.check`). Then it flies the geodesic field of its sensed map
(the shortest path's length, :func:`apf_viz.planning.navigation.geodesic`) until it is
``leave_margin`` nearer the goal than where it was trapped and out of every known
obstacle's repulsion range, then the modified field again: TangentBug's rule for
leaving an obstacle (Kamon, Rivlin and Rimon 1998), with the sensed map in place of one
boundary, so the way out is the shortest the vehicle knows of rather than a side chosen
in advance. Trapped again no nearer the goal than before, it keeps to the map until the
goal. Where even the optimistic map (the unknown free) joins the vehicle to the goal by
no free path, no path exists: the outcome ``no_path``. Every force, in every mode, goes
through the governor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apf_viz.planning import navigation as nav
from apf_viz.planning.guides import (
    Guidance,
    Guide,
    GuidedPlanner,
    MapSolver,
    Mode,
    NavMap,
    cached_route,
    room,
)
from apf_viz.planning.planner import (
    DESCENT_DISTANCE,
    MODIFIED_USES,
    Member,
    PlannerParams,
    Reaction,
    register,
)


class EscapeGuide(Guide):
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
        self.map = NavMap(bounds, obstacles, goal, body_radius + params.nav_margin, params.nav_cell, self._solve,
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
        return room(self._free(grid))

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

    def check(self, xy: np.ndarray, velocity: np.ndarray, t: float) -> str | None:
        """On the modified field: the world's edge ahead (``edge``) or no progress for
        ``patience`` (``no_progress``); None while it escapes, or when neither."""
        if self.mode.escaping:
            return None
        if self.near_edge(xy, velocity):
            return "edge"
        if self.no_progress(xy, t):
            return "no_progress"
        return None

    def trapped(self, xy: np.ndarray, known: np.ndarray, t: float, why: str) -> Reaction:
        """Trapped while escaping (slowed on its map): no trap there, it keeps to its map
        until the goal. Trapped on the field: it escapes by its map, or finds no path."""
        if self.mode.escaping:
            self.mode.keep = True
            return Reaction.FLIES_ON
        return Reaction.ESCAPES if self.trap(xy, known, t, why) else Reaction.NO_PATH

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
        if not m.keep and d < m.trap_distance - self.params.leave_margin and self._open(xy, known):
            # Nearer the goal than where it was trapped, and out of every known
            # obstacle's repulsion, which made the trap: the field again.
            m.escaping = False
            m.best_distance, m.best_time = d, t  # the field's patience starts again
            return None
        return self.pull_by_map(DESCENT_DISTANCE, xy, velocity)

    def compiled_row(self) -> tuple[bool, int, float, bool, float, float] | None:
        """While it escapes: its geodesic map, left nearer the goal than where it was
        trapped by ``leave_margin`` (unless it keeps to the map); on the field: its watch
        for the edge and for progress (:meth:`check`)."""
        m = self.mode
        if not m.escaping:
            return False, DESCENT_DISTANCE, -math.inf, True, self.params.edge_guard, self.params.patience
        if self.map.field is None or self.map.inherited:
            return None
        leave_at = -math.inf if m.keep else m.trap_distance - self.params.leave_margin
        return True, DESCENT_DISTANCE, leave_at, False, 0.0, 0.0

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
        return cached_route(self, self.map.field, self.map.grid, xy, self.map.solves, ascending=False)


@dataclass(frozen=True)
class EscapePlanner(GuidedPlanner):
    """``escape`` (see the module): the modified field, each vehicle with its escape."""

    def guide(self, member: Member, solver: MapSolver | None) -> EscapeGuide:
        m = member
        return EscapeGuide(m.bounds, m.obstacles, m.goal, m.params, m.body_radius, solver)


ESCAPE = register(EscapePlanner(
    "escape", "Modified APF, escaping traps by its sensed map", (75, 90, 30),
    MODIFIED_USES + ("nav_cell", "nav_margin", "nav_keep_off", "leave_margin", "edge_guard", "patience", "brake",
                     "stop_margin"),
    PlannerParams(), governed=True,
))  # fmt: skip
