"""A flight across edits: every vehicle's track across the rebuilds that edits make.

The app and ``apf-viz run`` fly the same :class:`~apf_viz.flight.simulation.Simulation`. An
edit mid-flight ends the current *segment*; the vehicles that can fly on resume in a
new simulation of the edited world, from their state and with what they had sensed
(``Simulation(state=..., known=...)``), so the planner reacts at once. A vehicle
stopped in a local minimum, or at a goal that moved away, flies on; one that
collided, diverged or ran out of time stays where it ended until a new flight.

:class:`Flight` keeps the segments and stitches them: :meth:`Flight.results` gives one
result per vehicle since the start, :meth:`Flight.spans` the same cut where the
planner was switched mid-flight (each stretch labelled with the planner that flew it),
and each track keeps its trail and the status plots' history. Every edit is kept as
data (:class:`~apf_viz.worlds.scene.Edit`, :attr:`Flight.edits`) and as an event of every
vehicle's record at its time (:class:`EditEvent`): :meth:`Flight.scene` is the scene
the flight began in with its edits, which :func:`replay` flies again headless, edit
for edit at the same control periods, to the same trajectory.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from apf_viz.flight.simulation import Event, Outcome, RunResult, Simulation, Vehicle
from apf_viz.flight.trajectory import COLUMNS, Col
from apf_viz.flight.world import World
from apf_viz.planning import FieldModel, Guidance, State, build_or_refuse, evaluate, get_planner
from apf_viz.planning.solver import MapSolver
from apf_viz.vehicle.quadrotor import S
from apf_viz.worlds.params import SimParams
from apf_viz.worlds.scene import Edit, Scene

TRAIL_DT = 0.1
"""Simulated time between two points of a trail, and of the status plots, s."""
HISTORY_LEN = 600
"""Samples of the status plots kept (at :data:`TRAIL_DT`: the last 60 s)."""


EDIT_KINDS: dict[str, str] = {
    "add": "obstacle_added",
    "move": "obstacle_moved",
    "delete": "obstacle_deleted",
    "goal": "goal_moved",
    "set": "gain_changed",
    "planner": "planner_switched",
}
"""The event of a flight's record for each kind of :class:`~apf_viz.worlds.scene.Edit`."""


@dataclass(frozen=True)
class EditEvent(Event):
    """An edit made during the flight, as an event of each vehicle's record (the JSON
    export's ``events``): ``kind`` one of :data:`EDIT_KINDS`' values, or
    ``scene_loaded`` at 0 s for a flight begun by loading a scene. ``position``, m, is
    the obstacle's (its new one; a deleted obstacle's where it was) or the goal's, and
    for a gain, a planner or a scene the vehicle's own."""

    obstacle: int | None = None
    """The obstacle's index in the obstacles as they were when it was edited (added: the index it took)."""
    radius: float | None = None
    """The obstacle's radius, m."""
    key: str | None = None
    """The gain set (``k_r``, ``controller.max_tilt_deg``)."""
    value: float | int | str | None = None
    """The gain's new value in its unit; the planner that flies on; the scene loaded."""

    @staticmethod
    def of(edit: Edit, where: tuple[float, float], gone: tuple[float, float, float] | None = None) -> EditEvent:
        """The event of ``edit`` for a vehicle at ``where``, m; ``gone``: a deleted
        obstacle's x, y and radius, m."""
        position = edit.position if edit.position is not None else gone[:2] if gone is not None else where
        radius = edit.radius if edit.radius is not None else gone[2] if gone is not None else None
        value = edit.planner if edit.what == "planner" else edit.value
        return EditEvent(edit.t, EDIT_KINDS[edit.what], (float(position[0]), float(position[1])), None,
                         edit.obstacle, radius, edit.key, value)  # fmt: skip


def event_words(e: Event, digits: int = 2) -> str:
    """An event of a record in words (``apf-viz run``'s summary): "obstacle 2 added at
    (30.00, 60.00), radius 1.00 m", "k_r set to 270", "local minimum at (50.00, 39.29)"."""
    x, y = e.position
    at = f"({x:.{digits}f}, {y:.{digits}f})"
    if not isinstance(e, EditEvent):
        return f"{e.kind.replace('_', ' ')} at {at}"
    size = f", radius {e.radius:.{digits}f} m" if e.radius is not None else ""
    return {
        "obstacle_added": f"obstacle {e.obstacle} added at {at}{size}",
        "obstacle_moved": f"obstacle {e.obstacle} moved to {at}{size}",
        "obstacle_deleted": f"obstacle {e.obstacle} deleted at {at}",
        "goal_moved": f"goal moved to {at}",
        "gain_changed": f"{e.key} set to {e.value!r}, the vehicle at {at}",
        "planner_switched": f"planner switched to {e.value}, the vehicle at {at}",
        "scene_loaded": f"scene loaded: {e.value}",
    }.get(e.kind, f"{e.kind.replace('_', ' ')} at {at}")


def event_text(e: Event) -> str:
    """An event as the CSV's ``events`` column writes it: its kind, time and details as
    ``key=value`` separated by spaces (no commas)."""
    parts = [e.kind, f"t={e.t!r}", f"x={e.position[0]!r}", f"y={e.position[1]!r}"]
    if e.direction is not None:
        parts += [f"dx={e.direction[0]!r}", f"dy={e.direction[1]!r}"]
    if isinstance(e, EditEvent):
        parts += [f"{k}={v!r}" if not isinstance(v, str) else f"{k}={v}"
                  for k, v in (("obstacle", e.obstacle), ("radius", e.radius), ("key", e.key), ("value", e.value))
                  if v is not None]  # fmt: skip
    return " ".join(parts)


class Trail:
    """Past positions of a vehicle, m, in an array grown by doubling; rows once written
    are never written again, so :attr:`points` can hand out views, not copies."""

    def __init__(self) -> None:
        self._points = np.empty((256, 3))
        self._len = 0

    def add(self, point: np.ndarray) -> None:
        if self._len == len(self._points):
            self._points = np.concatenate([self._points, np.empty_like(self._points)])
        self._points[self._len] = point
        self._len += 1

    @property
    def points(self) -> np.ndarray:
        """The trail so far, ``(T, 3)``, read-only (a snapshot's trail stays as it was)."""
        view = self._points[: self._len]
        view.flags.writeable = False
        return view


@dataclass(frozen=True)
class HistorySample:
    """One point of the status plots."""

    t: float
    """Simulated time since the start, s."""
    roll: float
    """deg."""
    pitch: float
    """deg."""
    speed: float
    """Horizontal speed, m/s."""
    force: float
    """|F|, N: the resultant the planner asks for."""


@dataclass(frozen=True)
class FieldAt:
    """The field acting on a vehicle at one state, broken down as the view draws it:
    what an ended vehicle keeps showing (at a local minimum, the balance of the pull
    and the push is the lesson). Arrays are read-only."""

    attraction: np.ndarray
    """N, ``(2,)``."""
    repulsion: np.ndarray
    """Each real obstacle's repulsion, N, ``(M, 2)``, in the world's obstacle order."""
    virtual: np.ndarray
    """The virtual obstacles' (or Zhu's agents') repulsion summed, N, ``(2,)``."""
    total: np.ndarray
    """The resultant the planner asks for (field and damping), N, ``(2,)``."""
    potential: float
    """J."""
    discs: np.ndarray
    """The virtual obstacles (or agents) that count, ``(K, 3)``: x, y, radius in m."""

    @staticmethod
    def of(model: FieldModel, state: np.ndarray, known: np.ndarray) -> list[FieldAt]:
        """The field of each vehicle of ``model`` at its ``state`` ``(N, 12)`` with
        the obstacles it has sensed, ``known`` ``(N, M)``."""
        m = known.shape[1]
        ev = evaluate(model, state[:, S.XY], known, state[:, S.VXY])
        active = model.virtual_active(known)

        def frozen(a: np.ndarray) -> np.ndarray:
            a = np.array(a)
            a.flags.writeable = False
            return a

        out = []
        for i in range(len(state)):
            on = active[i]
            discs = np.column_stack([model.virtual_centres[i][on], model.virtual_radii[i][on]])
            out.append(FieldAt(frozen(ev.attraction[i]), frozen(ev.repulsion[i, :m]), frozen(ev.virtual[i].sum(axis=0)),
                               frozen(ev.total[i]), float(ev.potential[i]), frozen(discs)))  # fmt: skip
        return out

    def guided(self, guidance: Guidance | None, damping: float, velocity: np.ndarray) -> FieldAt:
        """The forces of a vehicle that flies by its navigation field's pull now
        (``harmonic``; ``escape`` while escaping): no attraction, repulsion or virtual
        push, the total its pull less the damping ``damping`` N s/m times ``velocity``,
        and the field's potential, J. Itself when the field of forces flies."""
        if guidance is None or guidance.force is None:
            return self
        zero = np.zeros(2)
        return dataclasses.replace(self, attraction=zero, virtual=zero, repulsion=np.zeros_like(self.repulsion),
                                   total=guidance.force - damping * velocity, potential=guidance.potential)  # fmt: skip


@dataclass
class Track:
    """One vehicle's flight across rebuilds of the simulation."""

    planner: str
    vehicle: Vehicle
    live: bool = True
    """In the current simulation (else it ended before the last rebuild)."""
    segments: list[RunResult] = field(default_factory=list)
    """Finished segments of the flight, their times shifted to time since the start."""
    final_state: np.ndarray | None = None
    """State at the end of the last finished segment, ``(12,)``."""
    known_ids: frozenset[int] = frozenset()
    """Ids of the obstacles sensed by the end of the last finished segment."""
    at_end: FieldAt | None = None
    """The field at :attr:`final_state` in the world as it is now (the view shows it
    while the track is not flying)."""
    mode: State | None = None
    """Its guide's mode at the end of the last finished segment (escaping, where it was
    trapped), times on the flight's clock; None for an unguided planner."""
    trail: Trail = field(default_factory=Trail)
    trail_split: int = 0
    """Points of :attr:`trail` flown before the last edit (drawn as flown in the world before it)."""
    history: deque[HistorySample] = field(default_factory=lambda: deque(maxlen=HISTORY_LEN))


def shifted(r: RunResult, offset: float) -> RunResult:
    """``r`` with its times moved ``offset`` s later."""
    traj = r.trajectory.copy()
    traj[:, Col.t] += offset
    events = tuple(dataclasses.replace(e, t=e.t + offset) for e in r.events)
    return dataclasses.replace(r, time_s=r.time_s + offset, trajectory=traj, events=events)


def joined(vehicle: Vehicle, parts: list[RunResult]) -> RunResult:
    """One result of a flight flown in ``parts`` (segments between edits)."""
    if not parts:
        start = (*vehicle.scene.start, vehicle.scene.altitude)
        return RunResult(vehicle, Outcome.RUNNING, 0.0, 0, 0.0, math.inf, 0.0, start, np.zeros((0, len(COLUMNS))))
    last = parts[-1]
    return RunResult(
        vehicle=vehicle,
        outcome=last.outcome,
        time_s=last.time_s,
        steps=sum(p.steps for p in parts),
        path_length_m=sum(p.path_length_m for p in parts),
        min_clearance_m=min(p.min_clearance_m for p in parts),
        max_tilt_deg=max(p.max_tilt_deg for p in parts),
        final_position=last.final_position,
        trajectory=np.concatenate([p.trajectory for p in parts]),
        events=tuple(e for p in parts for e in p.events),
    )


class Flight:
    """Every vehicle of ``world`` flying from its start; :meth:`rebuild` after an edit.

    ``loaded`` names the scene file of a flight begun by loading it (an event
    ``scene_loaded`` at 0 s opens every record). With ``background_maps`` (the app) the
    navigation maps of an edited world are solved on a thread of their own while the
    vehicles fly on (:class:`~apf_viz.planning.guides.MapSolver`); without (``apf-viz run``)
    each is solved at the step that needs it, so a replay is the same on every machine."""

    def __init__(self, world: World, *, loaded: str | None = None, background_maps: bool = True):
        self.sim_params: SimParams = world.sim_params
        self.tracks = [Track(p, world.vehicle(p)) for p in world.planners]
        self.origin = world
        """The world the flight began in."""
        self.world = world
        """The world it flies now (each :meth:`rebuild` gives the next)."""
        self.edits: list[Edit] = []
        """The edits made since the start, in order, each at its time (:meth:`scene`)."""
        self.loaded = loaded
        self.offset = 0.0
        """Time since the start at which the current segment began, s."""
        self.sim: Simulation | None = None
        self.live: list[Track] = []
        """The tracks of :attr:`sim`, in its vehicles' order."""
        self.sim_ids: tuple[int, ...] = ()
        """The ids of the obstacles of :attr:`sim`, in its columns' order."""
        self.maps = MapSolver() if background_maps else None
        """Solves the navigation maps of an edited world while the vehicles fly on (harmonic, escape)."""
        self._start(world, state=None, known=None)
        self._sample()

    @property
    def t(self) -> float:
        """Simulated time since the start, s."""
        return self.offset + (self.sim.t if self.sim is not None else 0.0)

    def abandon(self) -> None:
        """Drop this flight's pending work, from any thread (a scene is loaded in its
        place): the navigation maps asked for are not solved, and a step waiting for
        one raises :class:`~apf_viz.planning.solver.Abandoned` (the flight is then not
        to be flown on, nor read: that step was left unfinished)."""
        if self.maps is not None:
            self.maps.abandon()

    @property
    def abandoned(self) -> bool:
        """Was :meth:`abandon` called?"""
        return self.maps is not None and self.maps.abandoned

    @property
    def flying(self) -> bool:
        return self.sim is not None

    @property
    def ticks(self) -> int:
        """Control periods since the start."""
        return round(self.t / self.sim_params.control_dt)

    def scene(self) -> Scene:
        """The scene the flight began in, with every edit made since in ``[[edits]]``:
        ``apf-viz run`` flies it again, edit for edit (:func:`replay`)."""
        return dataclasses.replace(self.origin.as_scene(), edits=tuple(self.edits))

    def step(self) -> None:
        """One control period of every vehicle still flying."""
        self.advance(1)

    def advance(self, periods: int) -> int:
        """Up to ``periods`` control periods of every vehicle still flying, in compiled
        runs of the simulation (:meth:`Simulation.advance`) broken only at the trail's
        samples; returns the periods flown (fewer if the flight ends)."""
        done = 0
        every = max(1, round(TRAIL_DT / self.sim_params.control_dt))
        while done < periods and self.sim is not None:
            sim = self.sim
            flown = sim.advance(min(periods - done, every - sim.ticks % every))
            done += flown
            if sim.ticks % every == 0:
                self._sample()
            if not sim.running:
                self._end()
            elif flown == 0:
                break
        return done

    def _end(self) -> None:
        """The last vehicle has ended: the flight is closed."""
        self._close()
        # The control period in which the last vehicle ended is over: the flight's clock
        # stands after it, so that an edit made now is told from one made before it.
        self.offset += self.sim_params.control_dt
        for tr in self.tracks:
            tr.live = False

    def rebuild(self, world: World) -> None:
        """The world changed: rebuild the fields and resume every vehicle that can fly
        on, from where it is, with what it has sensed. Outside compare mode the vehicle
        flies on under the world's planner (a planner switched mid-flight). If the new
        world cannot be flown (a field too large to build), this raises and the flight
        is as it was."""
        edits = self.world.edits_to(world, self.t)
        saved = (self.sim, self.live, self.sim_ids, self.offset,
                 [(tr.live, tr.planner, tr.vehicle, len(tr.segments), tr.final_state, tr.known_ids, tr.mode)
                  for tr in self.tracks])  # fmt: skip
        where = {id(tr): self._where(tr) for tr in self.tracks}
        try:
            self._rebuild(world)
        except BaseException:
            self.sim, self.live, self.sim_ids, self.offset, tracks = saved
            for tr, (live, planner, vehicle, segments, final_state, known_ids, mode) in zip(
                self.tracks, tracks, strict=True
            ):
                tr.live, tr.planner, tr.vehicle, tr.final_state, tr.known_ids, tr.mode = (
                    live,
                    planner,
                    vehicle,
                    final_state,
                    known_ids,
                    mode,
                )
                del tr.segments[segments:]
            raise
        self._record(self.world, edits, where)
        self.world = world

    def _where(self, tr: Track) -> tuple[float, float]:
        """Where ``tr``'s vehicle is now, m."""
        if tr.live and self.sim is not None:
            s = self.sim.snapshot_state()[self.live.index(tr)]
        elif tr.final_state is not None:
            s = tr.final_state
        else:
            s = np.array([*tr.vehicle.scene.start, tr.vehicle.scene.altitude, *np.zeros(S.SIZE - 3)])
        return float(s[S.X]), float(s[S.Y])

    def _record(self, before: World, edits: list[Edit], where: dict[int, tuple[float, float]]) -> None:
        """Keep ``edits`` (made to ``before``) and add their events to every vehicle's
        record, at the end of its last segment (the one the edit closed, or where it
        ended); the trails flown so far are flown in the world before them."""
        if not edits:
            return
        self.edits.extend(edits)
        obstacles = [(o.x, o.y, o.radius) for o in before.scene.obstacles]
        gone: list[tuple[float, float, float] | None] = []
        named: list[Edit] = []
        for e in edits:  # the obstacles as each edit finds them
            gone.append(obstacles[e.obstacle] if e.what == "delete" and e.obstacle is not None else None)
            if e.what == "delete" and e.obstacle is not None:
                del obstacles[e.obstacle]
            elif e.what == "add" and e.position is not None:
                at = len(obstacles) if e.obstacle is None else e.obstacle
                obstacles.insert(at, (*e.position, 0.5 if e.radius is None else e.radius))
                e = dataclasses.replace(e, obstacle=at)  # the event names the index it took
            named.append(e)
        for tr in self.tracks:
            tr.trail_split = len(tr.trail.points)
            if not tr.segments:
                continue
            events = tuple(EditEvent.of(e, where[id(tr)], g) for e, g in zip(named, gone, strict=True))
            last = tr.segments[-1]
            tr.segments[-1] = dataclasses.replace(last, events=last.events + events)

    def _rebuild(self, world: World) -> None:
        self._close()
        for tr in self.tracks:
            tr.live = self._resumes(tr, world)
            if tr.live:
                if not world.compare:
                    if tr.planner != world.planner:
                        tr.mode = None  # another planner: its guide starts afresh
                    tr.planner = world.planner
                tr.vehicle = world.vehicle(tr.planner)
        for tr in self.tracks:
            if not tr.live and tr.final_state is not None:  # it stays where it ended, in the edited world
                tr.at_end = self._field_at(world, tr)
        live = [tr for tr in self.tracks if tr.live]
        if not live:
            self._start(world, None, None)
            return
        state = np.array([tr.final_state for tr in live])
        known = np.array([[oid in tr.known_ids for oid in world.obstacle_ids] for tr in live], dtype=bool)
        self._start(world, state, known.reshape(len(live), len(world.obstacle_ids)))

    def _start(self, world: World, state: np.ndarray | None, known: np.ndarray | None) -> None:
        """A simulation of the live tracks from ``state`` (default: the start)."""
        self.sim_ids = world.obstacle_ids
        self.live = [tr for tr in self.tracks if tr.live]
        if not self.live:
            self.sim = None
            return
        remaining = max(self.sim_params.t_max - self.offset, self.sim_params.control_dt)
        sim = dataclasses.replace(self.sim_params, t_max=remaining)
        modes = None
        if state is not None:  # resumed after an edit: each guide as it was, on the new segment's clock
            modes = [tr.mode.shifted(-self.offset) if tr.mode is not None else None for tr in self.live]
        self.sim = Simulation([tr.vehicle for tr in self.live], sim, state=state, known=known, solver=self.maps,
                              modes=modes)  # fmt: skip
        self.sim.set_clock(self.offset)

    def _close(self) -> None:
        """End the current segment: each live track keeps its result, final state and
        what it sensed."""
        sim = self.sim
        if sim is None:
            return
        state, known = sim.snapshot_state(), sim.known()
        at = FieldAt.of(sim.model, state, known)
        fields = [at[i].guided(sim.guidance(i), tr.vehicle.params.damping, state[i, S.VXY])
                  for i, tr in enumerate(self.live)]  # fmt: skip
        for i, (tr, r) in enumerate(zip(self.live, sim.results(), strict=True)):
            mode = sim.mode(i)
            tr.mode = mode.shifted(self.offset) if mode is not None else None
            tr.segments.append(shifted(r, self.offset))
            tr.final_state = state[i]
            tr.known_ids = frozenset(oid for j, oid in enumerate(self.sim_ids) if known[i, j])
            tr.at_end = fields[i]
        self.offset += sim.t
        self.sim = None

    @staticmethod
    def _field_at(world: World, tr: Track) -> FieldAt:
        """The field of ``tr``'s planner in ``world`` at its final state, with what it
        had sensed."""
        assert tr.final_state is not None
        v = world.vehicle(tr.planner)
        model, _ = build_or_refuse(get_planner(tr.planner), v.params, world.scene.obstacle_array(), world.scene.goal)
        known = np.array([[oid in tr.known_ids for oid in world.obstacle_ids]], dtype=bool)
        return FieldAt.of(model, tr.final_state[None, :], known.reshape(1, len(world.obstacle_ids)))[0]

    @staticmethod
    def _resumes(tr: Track, world: World) -> bool:
        """Does ``tr`` fly on after an edit? Not after a collision, a divergence or the
        time limit, nor at the goal unless the goal moved away."""
        if not tr.segments or tr.final_state is None:
            return False
        outcome = tr.segments[-1].outcome
        if outcome is Outcome.GOAL:
            x, y = tr.final_state[S.X], tr.final_state[S.Y]
            gx, gy = world.scene.goal
            return math.hypot(x - gx, y - gy) > world.scene.goal_tolerance
        # An edit may open a way, or bring a refused planner's world within its limits.
        return outcome in (Outcome.RUNNING, Outcome.LOCAL_MINIMUM, Outcome.NO_PATH, Outcome.REFUSED)

    def _sample(self) -> None:
        """Add the current point to every flying vehicle's trail and plots."""
        sim = self.sim
        if sim is None:
            return
        state = sim.snapshot_state()
        ev = evaluate(sim.model, state[:, S.XY], sim.known(), state[:, S.VXY])
        force = np.hypot(ev.total[:, 0], ev.total[:, 1])
        outcomes = sim.outcomes()
        t = self.t
        for i, tr in enumerate(self.live):
            if outcomes[i] is not Outcome.RUNNING:
                continue
            s = state[i]
            tr.trail.add(s[S.POS])
            tr.history.append(HistorySample(t, math.degrees(s[S.ROLL]), math.degrees(s[S.PITCH]),
                                            float(np.hypot(s[S.VX], s[S.VY])), float(force[i])))  # fmt: skip

    # Reading ----------------------------------------------------------------------------

    def parts(self, tr: Track) -> list[RunResult]:
        """``tr``'s flight in its segments (between edits), the one flying now included."""
        parts = list(tr.segments)
        if tr.live and self.sim is not None:
            parts.append(shifted(self.sim.results()[self.live.index(tr)], self.offset))
        return parts

    def result(self, tr: Track) -> RunResult:
        """``tr``'s flight since the start as one :class:`RunResult`."""
        return self._opened(joined(tr.vehicle, self.parts(tr)), tr)

    def _opened(self, r: RunResult, tr: Track) -> RunResult:
        """``r`` with the event ``scene_loaded`` first, for a flight begun by a load."""
        if self.loaded is None:
            return r
        start = (float(self.origin.scene.start[0]), float(self.origin.scene.start[1]))
        return dataclasses.replace(r, events=(EditEvent(0.0, "scene_loaded", start, value=self.loaded), *r.events))

    def results(self) -> list[RunResult]:
        """Every vehicle's flight since the start, in the planners' order."""
        return [self.result(tr) for tr in self.tracks]

    def spans(self) -> list[RunResult]:
        """Every vehicle's flight as :meth:`results` has it, but cut where its planner
        was switched mid-flight: one result for each stretch flown under one planner,
        in order, so that each is labelled with the planner that flew it."""
        out = []
        for tr in self.tracks:
            stretches: list[list[RunResult]] = []
            for part in self.parts(tr):
                if stretches and stretches[-1][-1].vehicle.planner == part.vehicle.planner:
                    stretches[-1].append(part)
                elif part.steps > 0 or not stretches:
                    stretches.append([part])
            if not stretches:
                out.append(self._opened(joined(tr.vehicle, []), tr))
            for k, group in enumerate(stretches):
                r = joined(group[-1].vehicle, group)
                out.append(self._opened(r, tr) if k == 0 else r)
        return out


def replay(scene: Scene, planners: list[str], *, compare: bool | None = None) -> list[RunResult]:
    """The results of :func:`replay_flight`, each with ``scene`` as its scene."""
    flight = replay_flight(scene, planners, compare=compare)
    return [dataclasses.replace(r, vehicle=dataclasses.replace(r.vehicle, scene=scene)) for r in flight.results()]


def replay_flight(scene: Scene, planners: list[str], *, compare: bool | None = None) -> Flight:
    """Fly ``scene`` with ``planners`` (one: as ``apf-viz run``; several, or
    ``compare``: as ``apf-viz compare`` and the app's compare mode) to the end, making
    its ``[[edits]]`` at their times: each at the first control period at or after its
    time (every vehicle has ended: at once, the flight's clock stands still then), each
    one a rebuild of the flight as the app makes it (:meth:`Flight.rebuild`). The
    flight, flown (its :meth:`Flight.scene` has each edit at the time it was made);
    raises ``ValueError`` for an edit the world refuses."""
    together = len(planners) > 1 if compare is None else compare
    world = World.open(scene, planners[0], compare=together, flown=tuple(planners) if together else ())
    flight = Flight(world, background_maps=False)
    dt = flight.sim_params.control_dt
    for edit in scene.edits:
        due = math.ceil(edit.t / dt - 1e-6)  # the first control period at or after it (times written as flown)
        if flight.flying and flight.ticks < due:
            flight.advance(due - flight.ticks)
        world = world.applied(edit)
        flight.rebuild(world)
    while flight.flying:
        flight.advance(1 << 30)
    return flight
