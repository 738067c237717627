"""What the planners that fly by a map of their own share: their navigation maps, solved
again as the vehicle senses more (off the simulation's thread after an edit,
:class:`MapSolver`), the mode of a guide, what it says of itself (:class:`Guidance`),
how it flies a pull (:func:`map_pull`), and the :class:`Guide` and :class:`GuidedCrew` that
hand a batch of guided vehicles to the simulation.

A guide flies by a navigation field (:mod:`apf_viz.planning.navigation`) computed on a
grid of the obstacles the vehicle has sensed, the unknown taken as free, and computed
again when it senses a new one. Its pull has the modified attraction's magnitude (eqs
(10)-(12), (44)-(47): ``k_a d`` within ``d_l`` of the goal, ``k_a d_l`` beyond) along
the field's direction: a harmonic potential is nearly flat far from the goal (it falls
like a power of the distance in the open and exponentially along a corridor), but its
direction is as good there as anywhere, so the force stays usable everywhere. The
force flown is :func:`map_pull`'s: the speed that pull would reach against the damping,
along its direction; the simulation's speed governor (:mod:`apf_viz.planning.governor`)
then holds it to what lets the vehicle stop before every obstacle it knows.

The guides themselves are the planners': :mod:`apf_viz.planning.harmonic` and
:mod:`apf_viz.planning.escape`.
"""

from __future__ import annotations

import copy
import functools
import math
import threading
import types
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from scipy import ndimage

from apf_viz.checks import ParamError
from apf_viz.planning import navigation as nav
from apf_viz.planning.planner import (
    ASCENT_LOG,
    Compiled,
    Crew,
    FieldPlanner,
    Guidance,
    Member,
    PlannerParams,
    Reaction,
    State,
    Steered,
    refusal,
)
from apf_viz.planning.solver import MapSolver, Solved

MAX_NODES = 4_000_000
"""Most nodes in a navigation grid (a 1,000 m world at 0.5 m): a larger one is refused."""
SOLVES_BUDGET_BYTES = 32 << 20
"""The navigation maps kept for reuse in a process (:data:`SOLVES`) take at most this
many bytes, B (a 450 m x 450 m world at 0.5 m: 7 MB a map)."""


class Solves:
    """Navigation maps solved in this process, kept by everything their solve reads (its
    functions, the bounds, the obstacles' bytes, the goal, the inflation and the cell),
    so that a map asked for again is the same arrays, not solved again: a flight started
    again (Reset, compare mode, undo) and the app's map of a planner that shows its own
    (each gain's change, each option's, in the map worker) reuse the solve. Exact: a
    map is reused only for the very inputs it was solved from, and only where its solve
    is a plain function (a guide's bound method may read its own parameters: not kept).
    The oldest go first past :data:`SOLVES_BUDGET_BYTES`. The arrays are shared: no
    reader writes to them (a guide that edits its grid copies it first)."""

    def __init__(self, budget: int = SOLVES_BUDGET_BYTES):
        self.budget = budget
        self._lock = threading.Lock()
        self._maps: OrderedDict[Hashable, tuple[nav.NavGrid, np.ndarray, np.ndarray]] = OrderedDict()
        self._pending: dict[Hashable, threading.Event] = {}
        """The maps being solved now, by a thread of this process: another asking waits."""
        self.hits = 0
        """How many maps were reused (the tests read it)."""

    @staticmethod
    def key(solve: Callable, room: Callable, bounds: Sequence[float], obstacles: np.ndarray, goal: Sequence[float],
            inflate: float, cell: float) -> Hashable | None:  # fmt: skip
        """The key of a map, or None if it is not kept (a solve not a plain function)."""
        if not (isinstance(solve, types.FunctionType) and isinstance(room, types.FunctionType)):
            return None
        xy = np.ascontiguousarray(obstacles, dtype=float)
        return (solve, room, tuple(map(float, bounds)), xy.shape, xy.tobytes(), tuple(map(float, goal)),
                float(inflate), float(cell))  # fmt: skip

    def get(self, key: Hashable) -> tuple[nav.NavGrid, np.ndarray, np.ndarray] | None:
        with self._lock:
            found = self._maps.get(key)
            if found is not None:
                self._maps.move_to_end(key)
                self.hits += 1
            return found

    def obtain(self, key: Hashable, make: Callable[[], tuple[nav.NavGrid, np.ndarray, np.ndarray]]
               ) -> tuple[nav.NavGrid, np.ndarray, np.ndarray]:  # fmt: skip
        """The map of ``key``: kept; or, if another thread of this process is solving
        it now, that one, waited for (the flight's solve and the app's map's are one);
        else ``make()``, kept. If the other's solve fails (its flight abandoned), this
        one solves it."""
        while True:
            with self._lock:
                found = self._maps.get(key)
                if found is not None:
                    self._maps.move_to_end(key)
                    self.hits += 1
                    return found
                underway = self._pending.get(key)
                if underway is None:  # solved here
                    mine = threading.Event()
                    self._pending[key] = mine
                    break
            underway.wait()  # then kept, or (it failed, or is over the budget) solved here
        try:
            made = make()
            self.put(key, *made)
            return made
        finally:
            with self._lock:
                self._pending.pop(key, None)
            mine.set()

    def entries(self, keys: Sequence[Hashable]) -> list[tuple[Hashable, tuple[nav.NavGrid, np.ndarray, np.ndarray]]]:
        """The kept maps of ``keys``, as ``(key, (grid, field, room))`` (to hand to another process's :meth:`put`)."""
        with self._lock:
            return [(k, self._maps[k]) for k in keys if k in self._maps]

    def put(self, key: Hashable, grid: nav.NavGrid, field: np.ndarray, room: np.ndarray) -> None:
        size = grid.blocked.nbytes + field.nbytes + room.nbytes
        if size > self.budget:
            return
        with self._lock:
            self._maps[key] = (grid, field, room)
            self._maps.move_to_end(key)
            total = sum(g.blocked.nbytes + f.nbytes + r.nbytes for g, f, r in self._maps.values())
            while total > self.budget:
                _, (g, f, r) = self._maps.popitem(last=False)
                total -= g.blocked.nbytes + f.nbytes + r.nbytes

    def clear(self) -> None:
        with self._lock:
            self._maps.clear()


SOLVES = Solves()
"""This process's navigation maps kept for reuse."""


@dataclass
class Mode(State):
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


def cached_route(holder: Any, field: np.ndarray, grid: nav.NavGrid, xy: np.ndarray, solves: int,
                  ascending: bool) -> np.ndarray:  # fmt: skip
    """:func:`apf_viz.planning.navigation.route` from ``xy``, computed again only when the vehicle
    reaches another node or the field is solved again (the app asks at every publication)."""
    key = (solves, grid.node(float(xy[0]), float(xy[1])))
    cached = getattr(holder, "_route", None)
    if cached is None or cached[0] != key:
        cached = (key, nav.route(field, grid, (float(xy[0]), float(xy[1])), ascending=ascending))
        holder._route = cached
    return cached[1]


def solve_map(solve: Callable[[nav.NavGrid, tuple[float, float], np.ndarray], np.ndarray],
              room: Callable[[nav.NavGrid], np.ndarray], bounds: tuple[float, float, float, float],
              obstacles: np.ndarray, goal: tuple[float, float], inflate: float, cell: float
              ) -> tuple[nav.NavGrid, np.ndarray, np.ndarray]:  # fmt: skip
    """The grid of ``obstacles`` (``(M, 3)``, m) inflated by ``inflate`` m at ``cell`` m,
    its room (``room(grid)``) and its field (``solve(grid, goal, room)``)."""
    grid = nav.nav_grid(bounds, obstacles, inflate, cell)
    made = room(grid)
    return grid, solve(grid, goal, made), made


def shared_map(bounds: tuple[float, float, float, float], obstacles: np.ndarray, goal: tuple[float, float],
               inflate: float, cell: float, solve: Callable[[nav.NavGrid, tuple[float, float], np.ndarray], np.ndarray],
               room: Callable[[nav.NavGrid], np.ndarray], most_nodes: int
               ) -> list[tuple[Hashable, tuple[nav.NavGrid, np.ndarray, np.ndarray]]]:  # fmt: skip
    """The map of every one of ``obstacles`` known, as :data:`SOLVES` keeps it, for a
    planner's :meth:`~apf_viz.planning.planner.Planner.map_solves`: kept, or being
    solved by a flight of this process (waited for), or solved here; none (``[]``) if
    its grid has more than ``most_nodes`` nodes or its solve is not kept."""
    m = NavMap(bounds, np.asarray(obstacles, dtype=float).reshape(-1, 3), goal, inflate, cell, solve, room)
    key = Solves.key(solve, room, bounds, m.obstacles, goal, inflate, cell)
    if key is None or m.nodes > most_nodes:
        return []
    m.update(np.ones(len(m.obstacles), dtype=bool))
    return SOLVES.entries([key])


class NavMap:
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
        self.nodes = nodes
        """Nodes of its grid."""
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

    def _solved(self, known: np.ndarray, run: Callable[[Callable[[], Any], int], Any] | None = None
                ) -> tuple[nav.NavGrid, np.ndarray, np.ndarray, int]:  # fmt: skip
        """The map of the ``known`` obstacles: kept (:data:`SOLVES`), or solved, by
        ``run(job, nodes)`` if given (:meth:`MapSolver.run`: a big one in a process of
        its own, if its solve is made of plain functions, which pickle)."""
        obstacles = self.obstacles[known]
        key = Solves.key(self._solve, self._room, self.bounds, obstacles, self.goal, self.inflate, self.cell)
        job = functools.partial(solve_map, self._solve, self._room, self.bounds, obstacles, self.goal, self.inflate,
                                self.cell)  # fmt: skip

        def make() -> tuple[nav.NavGrid, np.ndarray, np.ndarray]:
            return job() if run is None else run(job, self.nodes if key is not None else 0)

        grid, field, room = make() if key is None else SOLVES.obtain(key, make)
        return grid, field, room, int(known.sum())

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
                solver.request(self.lineage, key, lambda: self._solved(mask, run=solver.run))
                if self.field is None:
                    self._install(last, inherited=True)
                    return True
                return False
        try:  # where it is asked for (a flight not edited flies as headless), abandonable with its flight
            grid, field, room, count = (
                self._solved(known)
                if solver is None
                else solver.solve_here(lambda: self._solved(known, run=solver.run))
            )
        except BaseException:
            self._mask = None  # not installed: asked for again
            raise
        self._install((key, grid, field, room, count), inherited=False)
        if solver is not None:
            solver.keep(self.lineage, (key, grid, field, room, count))
        return True


def no_room(grid: nav.NavGrid) -> np.ndarray:
    """No room computed (``harmonic``'s map has no use for one)."""
    return np.zeros((0, 0))


def room(grid: nav.NavGrid) -> np.ndarray:
    """Distance from each node of ``grid`` to the nearest blocked node, m."""
    return np.asarray(ndimage.distance_transform_edt(~grid.blocked), dtype=float) * grid.cell


@numba.njit(cache=True, nogil=True)
def map_pull(law, fields, offset, ny, nx, x0, y0, cell, x, y, vx, vy, goal_x, goal_y, k_a, d_l, xi):
    """The force, N, and potential, J, a vehicle at ``(x, y)``, m, moving at ``(vx, vy)``,
    m/s, flies by its map (``fields[offset:]`` in ``(ny, nx)`` nodes ``cell`` m apart
    from ``(x0, y0)``): the guides' pull, in Python (:meth:`Guide.pull_by_map`) and in
    the simulation's compiled loop alike. Returns ``(fx, fy, potential)``.

    1. The map's value and gradient at ``(x, y)``: bilinear, as
       :func:`apf_viz.planning.navigation.sample` (the nearest cell's patch outside).
    2. ``law`` :data:`~apf_viz.planning.planner.ASCENT_LOG`: climb ``psi``, potential
       ``-k_a d_l ln psi`` (``psi`` at least 1e-300, about 690.8 k_a d_l cut off from
       the goal); else descend the distance ``D``, potential the modified attraction's
       law of it (``k_a D^2 / 2`` within ``d_l``, ``k_a d_l (D - d_l / 2)`` beyond; eqs
       (10)-(12), (44)-(47)).
    3. The pull: the modified attraction's magnitude, ``k_a min(d, d_l)`` with ``d``
       the distance to the goal, along that direction (straight to the goal where the
       map gives none).
    4. The force flown: the speed that pull would reach against the damping ``xi``
       (``|pull| / xi``) along its direction, ``2 xi (v_des - v) + xi v``, the last term
       cancelling the damping the simulation adds, the whole capped at ``1.5 k_a d_l``
       (room to brake). How fast it may go where obstacles are near is the governor's
       to say (:mod:`apf_viz.planning.governor`): it brakes for each obstacle by its
       distance and the speed towards it, where a limit by the distance to the nearest
       one in any direction slowed the vehicle to 1 m/s along every corridor."""
    field = fields[offset : offset + ny * nx].reshape((ny, nx))  # a view of its map
    value, gx, gy = nav.sample(field, x0, y0, cell, x, y)
    if law == ASCENT_LOG:
        potential = -k_a * d_l * math.log(max(value, 1e-300))
    else:
        gx, gy = -gx, -gy
        potential = 0.5 * k_a * value * value if value <= d_l else k_a * d_l * (value - 0.5 * d_l)
    # The pull: the modified attraction's magnitude along the field's direction.
    tx, ty = goal_x - x, goal_y - y
    dist = math.hypot(tx, ty)
    norm = math.hypot(gx, gy)
    if norm > 0 and math.isfinite(norm):
        ux, uy = gx / norm, gy / norm
    else:
        ux, uy = tx / max(dist, 1e-12), ty / max(dist, 1e-12)
    magnitude = k_a * min(dist, d_l)
    px, py = magnitude * ux, magnitude * uy
    # The force flown: the pull's terminal speed along it, capped.
    pull = math.hypot(px, py)
    if pull == 0 or xi <= 0:
        return px, py, potential
    fx = 2 * xi * (px / xi - vx) + xi * vx
    fy = 2 * xi * (py / xi - vy) + xi * vy
    limit = 1.5 * k_a * d_l if math.isfinite(d_l) else 1.5 * pull
    f = math.hypot(fx, fy)
    if f > limit:
        fx, fy = fx * (limit / f), fy * (limit / f)
    return fx, fy, potential


class Guide:
    """One vehicle's navigation: the per-vehicle state a :class:`GuidedCrew` keeps. A
    planner's guide defines :meth:`pull` and :meth:`guidance`, and its own
    :meth:`check` and :meth:`trapped` where it reacts to traps."""

    map: NavMap
    mode: Mode
    params: PlannerParams
    goal: np.ndarray
    clock: float = 0.0
    """When its simulation began on the flight's clock, s (the app flies a flight in
    segments, one per edit; a guide's text that gives a time gives the flight's)."""
    last: tuple[np.ndarray, float] | None = None
    """The last pull, N, and potential, J, it gave (None: its field flies)."""

    def check(self, xy: np.ndarray, velocity: np.ndarray, t: float) -> str | None:
        """A trap of its own found now (the reason), or None."""
        return None

    def pull(self, xy: np.ndarray, velocity: np.ndarray, known: np.ndarray, t: float
             ) -> tuple[np.ndarray, float] | None:  # fmt: skip
        """The force, N, it flies at ``xy`` and its potential, J; None: the field flies."""
        raise NotImplementedError

    def connected(self, xy: np.ndarray) -> bool:
        """Is there a free path on its map from ``xy`` to the goal?"""
        raise NotImplementedError

    def trapped(self, xy: np.ndarray, known: np.ndarray, t: float, why: str) -> Reaction:
        """Trapped at ``xy`` by ``why``: what it does (by default the run ends)."""
        return Reaction.ENDS

    def guidance(self, xy: np.ndarray) -> Guidance:
        raise NotImplementedError

    def pull_by_map(self, law: int, xy: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, float]:
        """The force, N, and potential, J, of its map at ``xy`` by ``law`` (:func:`map_pull`)."""
        grid, field = self.map.grid, self.map.field
        assert grid is not None and field is not None
        p = self.params
        fx, fy, potential = map_pull(law, field.ravel(), 0, field.shape[0], field.shape[1], grid.x0, grid.y0,
                                     grid.cell, float(xy[0]), float(xy[1]), float(velocity[0]), float(velocity[1]),
                                     float(self.goal[0]), float(self.goal[1]), p.k_a, p.d_l, p.damping)  # fmt: skip
        return np.array([fx, fy]), potential

    def compiled_row(self) -> tuple[bool, int, float, bool, float, float] | None:
        """Its row of :class:`~apf_viz.planning.planner.Compiled`: ``(steering, law,
        leave_at, watches, edge_guard, patience)``; None while a map it flies by is not
        yet its own (unsolved, or a stand-in from before an edit). By default it flies
        by its map always, by :data:`~apf_viz.planning.planner.ASCENT_LOG`."""
        if self.map.field is None or self.map.inherited:
            return None
        return True, ASCENT_LOG, -math.inf, False, 0.0, 0.0


class GuidedCrew(Crew):
    """The guides of one planner's vehicles in one simulation, handed the batch's arrays
    each control period (a :class:`~apf_viz.planning.planner.Crew`)."""

    def __init__(self, guides: dict[int, Guide]):
        self.guides = guides
        """Each vehicle's guide, by vehicle."""

    def check(self, vids, xy, velocity, t):
        found = []
        for k, vid in enumerate(vids):
            why = self.guides[vid].check(xy[k], velocity[k], t)
            if why is not None:
                found.append((vid, why))
        return found

    def steer(self, vids, xy, velocity, known, t):
        n = len(vids)
        flies, force, potential, lost = np.zeros(n, dtype=bool), np.zeros((n, 2)), np.zeros(n), []
        for k, vid in enumerate(vids):
            guide = self.guides[vid]
            solves = guide.map.solves
            pulled = guide.pull(xy[k], velocity[k], known[k], t)
            guide.last = pulled
            if pulled is None:
                continue
            if guide.map.solves != solves and not guide.map.inherited and not guide.connected(xy[k]):
                lost.append(vid)  # a new map (not a stand-in) on which the goal cannot be reached
            flies[k] = True
            force[k], potential[k] = pulled
        return Steered(flies, force, potential, lost)

    def trapped(self, vid, where, known, t, why):
        return self.guides[vid].trapped(where, known, t, why)

    def compiled(self, vids):
        c = Compiled.empty(len(vids))
        maps: dict[int, int] = {}  # the index of each map by the field's identity: a shared map handed once
        for r, vid in enumerate(vids):
            guide = self.guides[vid]
            row = guide.compiled_row()
            if row is None:
                return None
            c.steering[r], c.law[r], c.leave_at[r], c.watches[r], c.edge_guard[r], c.patience[r] = row
            c.best_distance[r], c.best_time[r] = guide.mode.best_distance, guide.mode.best_time
            if guide.last is not None:
                c.pulled[r], c.pulled_potential[r] = guide.last
            if c.steering[r]:
                grid, field = guide.map.grid, guide.map.field
                assert grid is not None and field is not None
                if id(field) not in maps:
                    maps[id(field)] = len(c.maps)
                    c.maps.append(field)
                c.map_of[r], c.origin[r], c.cell[r] = maps[id(field)], (grid.x0, grid.y0), grid.cell
        return c

    def flown(self, vids, compiled):
        for r, vid in enumerate(vids):
            guide = self.guides[vid]
            if compiled.watches[r]:
                guide.mode.best_distance = float(compiled.best_distance[r])
                guide.mode.best_time = float(compiled.best_time[r])
            if compiled.steering[r]:
                if not np.isnan(compiled.pulled[r]).any():  # NaN: no period flown by its map yet
                    guide.last = (compiled.pulled[r].copy(), float(compiled.pulled_potential[r]))
            else:
                guide.last = None

    def guidance(self, vid, xy):
        return self.guides[vid].guidance(xy)

    def mode(self, vid):
        return self.guides[vid].mode

    def set_clock(self, offset):
        for guide in self.guides.values():
            guide.clock = offset


def guided_crew(members: Sequence[Member], make: Callable[[Member], Guide]) -> tuple[GuidedCrew | None, dict[int, str]]:
    """The :class:`GuidedCrew` of a guide ``make(member)`` for each of ``members`` (each
    resumes its member's mode), and the reason, by vehicle, of each member it cannot fly
    (:class:`~apf_viz.checks.ParamError`: a navigation grid beyond its limit)."""
    guides: dict[int, Guide] = {}
    refused: dict[int, str] = {}
    for m in members:
        try:
            guide = make(m)
        except ParamError as e:
            refused[m.vid] = refusal(e)
            continue
        if m.mode is not None:
            guide.mode = copy.copy(m.mode)  # type: ignore[assignment]  # a guide's own Mode, resumed
        guides[m.vid] = guide
    return (GuidedCrew(guides) if guides else None), refused


@dataclass(frozen=True)
class GuidedPlanner(FieldPlanner):
    """A planner whose vehicles each keep a :class:`Guide` (made by :meth:`guide`): its
    field, and a crew of guides that steers by their maps."""

    @property
    def steers(self) -> bool:
        return True

    def guide(self, member: Member, solver: MapSolver | None) -> Guide:
        """The guide of one vehicle (may raise :class:`~apf_viz.checks.ParamError`: refused)."""
        raise NotImplementedError

    def crew(self, members: Sequence[Member], solver: MapSolver | None) -> tuple[GuidedCrew | None, dict[int, str]]:
        return guided_crew(members, lambda m: self.guide(m, solver))
