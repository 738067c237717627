"""What every client is shown: an immutable :class:`Snapshot` of the world and the
flight at one instant, made by :func:`build`, a pure function of the two.

The runner publishes one after each step it takes (at up to 60 Hz) and after each
command; the view and the status panel read the newest. Every array in a snapshot is
read-only, so a reader on another thread never sees it change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apf_viz.flight import outcomes
from apf_viz.flight.flightlog import FieldAt, Flight, HistorySample, Track
from apf_viz.flight.simulation import Event, Outcome
from apf_viz.flight.world import World
from apf_viz.planning import PLANNERS, Guidance, PlannerParams
from apf_viz.vehicle.controller import ControllerParams
from apf_viz.vehicle.quadrotor import S
from apf_viz.worlds.scene import Scene


def _frozen(a: np.ndarray | list | tuple, dtype: type = float) -> np.ndarray:
    """A read-only copy of ``a``."""
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class VehicleView:
    """One vehicle at one instant, as the view draws it. Arrays are read-only."""

    planner: str
    color: tuple[int, int, int]
    state: np.ndarray
    """``(12,)``, columns :class:`~apf_viz.vehicle.quadrotor.S`: position m, velocity m/s,
    roll/pitch/yaw rad, body rates rad/s."""
    attraction: np.ndarray
    """Attraction, N, ``(2,)``."""
    repulsion: np.ndarray
    """Each real obstacle's repulsion, N, ``(M, 2)`` in the scene's obstacle order."""
    virtual: np.ndarray
    """The virtual obstacles' repulsion summed, N, ``(2,)``."""
    total: np.ndarray
    """The resultant the planner asks for (field and damping), N, ``(2,)``."""
    potential: float
    """J."""
    known: np.ndarray
    """Which obstacles this vehicle has sensed, ``(M,)`` bool."""
    discs: np.ndarray
    """Its active virtual obstacles (or Zhu's agents), ``(K, 3)``: x, y, radius in m."""
    sensing_range: float
    """m."""
    outcome: Outcome
    message: str
    """The outcome in words: "Goal reached in 31.2 s", "Stuck in a local minimum at (50.0, 34.1)"."""
    trail: np.ndarray
    """Past positions, m, ``(T, 3)``, one every :data:`~apf_viz.flight.flightlog.TRAIL_DT`
    of simulated time."""
    label: str = ""
    """Its outcome in a few words for its label on the canvas ("" while it flies)."""
    ended_at: float | None = None
    """When it ended, s since the start (None while it flies)."""
    trail_split: int = 0
    """The first points of :attr:`trail`, this many, were flown before the last edit."""
    guidance: Guidance | None = None
    """What its navigation field is doing (``harmonic``, ``escape``; None for the others,
    and for a guided vehicle that ended before the last edit):
    the mode in words, the route, where it was trapped, the pull while it flies by it."""

    @property
    def xy(self) -> np.ndarray:
        """Horizontal position, m, ``(2,)``."""
        return self.state[S.XY]

    @property
    def speed(self) -> float:
        """Horizontal speed, m/s."""
        return float(np.hypot(self.state[S.VX], self.state[S.VY]))

    @property
    def force(self) -> float:
        """|F|, N."""
        return float(np.hypot(*self.total))


@dataclass(frozen=True)
class History:
    """The status plots of one vehicle: the last samples, read-only arrays ``(K,)``."""

    t: np.ndarray
    """Simulated time, s."""
    roll: np.ndarray
    """deg."""
    pitch: np.ndarray
    """deg."""
    speed: np.ndarray
    """m/s."""
    force: np.ndarray
    """|F|, N."""

    @staticmethod
    def of(samples: list[HistorySample]) -> History:
        def column(name: str) -> np.ndarray:
            return _frozen([getattr(s, name) for s in samples])

        return History(column("t"), column("roll"), column("pitch"), column("speed"), column("force"))

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class Snapshot:
    """The whole world at one instant, immutable: what every client is shown."""

    seq: int
    """Increases with every publication."""
    world_version: int
    """Increases when obstacles, start, goal, planner or a parameter change (the
    potential surface depends on nothing else)."""
    t: float
    """Simulated time since the start, s."""
    playing: bool
    speed: float
    """Requested simulated seconds per wall-clock second."""
    rate: float
    """Achieved simulated seconds per wall-clock second over the last second."""
    scene: Scene
    """The current world, with the chosen planner's edited parameters as overrides."""
    obstacle_ids: tuple[int, ...]
    """A stable id for each of ``scene.obstacles``, for handles and drags."""
    planner: str
    """The chosen planner (the one the sliders and the surface show)."""
    compare: bool
    params: PlannerParams
    """The chosen planner's parameters."""
    controller: ControllerParams
    vehicles: tuple[VehicleView, ...]
    loads: int
    """Increases when a scene is loaded (the GUI then shows its parameters)."""
    source: str
    """Name of the scene file loaded last, without suffix ("" if uploaded or built)."""
    history: History
    """Status plots of the chosen planner's vehicle."""
    flying: bool = True
    """Some vehicle is still flying (else the flight is over until an edit or Reset)."""
    undo: int = 0
    """Edits that can be undone."""
    redo: int = 0
    """Edits undone that can be made again."""
    changes: str = ""
    """What was edited since the scene was loaded, in words ("1 obstacle added, 2 moved"; "" if nothing)."""
    loaded: Scene | None = None
    """The scene as it was loaded (its description is of that scene)."""

    @property
    def primary(self) -> VehicleView:
        """The chosen planner's vehicle."""
        return next((v for v in self.vehicles if v.planner == self.planner), self.vehicles[0])


def message(outcome: Outcome, t: float, xy: np.ndarray, events: tuple[Event, ...], speed: float = 0.0,
            reason: str = "") -> str:  # fmt: skip
    """The outcome of a vehicle at ``xy``, m, moving at ``speed``, m/s, at ``t``, s, in
    words for the status, as ``apf-viz run`` prints it (to a decimetre here). A trapped
    vehicle is named where it is and the minimum where it is, and "stuck" only when it
    is in the minimum and slower than :data:`apf_viz.flight.outcomes.STALL_SPEED`
    (:func:`apf_viz.flight.outcomes.trapped`); a limit cycle by the centre of the orbit; a
    refused planner by its ``reason``."""
    x, y = float(xy[0]), float(xy[1])
    where = f"({x:.1f}, {y:.1f}) m"
    if outcome is Outcome.GOAL:
        return f"Goal reached in {t:.1f} s"
    if outcome is Outcome.LOCAL_MINIMUM:
        words = outcomes.trapped((x, y), speed, events)
        return words[0].upper() + words[1:]
    if outcome is Outcome.COLLISION:
        return f"Collided with an obstacle at {where}"
    if outcome is Outcome.OUT_OF_BOUNDS:
        return f"Left the world at {where}"
    if outcome is Outcome.DIVERGED:
        return f"Diverged at {where}"
    if outcome is Outcome.TIMEOUT:
        return f"Timed out after {t:.1f} s"
    if outcome is Outcome.NO_PATH:
        return f"No path to the goal on its map: found at ({x:.1f}, {y:.1f}) m"
    if outcome is Outcome.REFUSED:
        return f"Not flown: this world is beyond the planner ({reason})"
    return "Flying"


LABELS = {
    "goal": "goal reached",
    "collision": "collided",
    "out_of_bounds": "left the world",
    "diverged": "diverged",
    "timeout": "timed out",
    "no_path": "no path",
    "refused": "not flown",
}
"""An ended vehicle's outcome in a few words, for its label (a trap: :func:`apf_viz.flight.outcomes.label`)."""


def label(outcome: Outcome, xy: np.ndarray, events: tuple[Event, ...], speed: float) -> str:
    """The words on an ended vehicle's label ("" while it flies)."""
    if outcome is Outcome.RUNNING:
        return ""
    if outcome is Outcome.LOCAL_MINIMUM:
        return outcomes.label((float(xy[0]), float(xy[1])), speed, events)
    return LABELS.get(outcome.value, outcome.value.replace("_", " "))


def _flying_views(world: World, flight: Flight) -> dict[int, VehicleView]:
    """The views of the tracks in the current simulation, by ``id`` of the track."""
    sim = flight.sim
    if sim is None:
        return {}
    m = len(world.scene.obstacles)
    state, known = sim.snapshot_state(), sim.known()
    fields = FieldAt.of(sim.model, state, known)
    outcomes = sim.outcomes()
    views = {}
    for i, tr in enumerate(flight.live):
        s = state[i]
        outcome, events = outcomes[i], tuple(sim.events[i])
        t = flight.t if outcome is Outcome.RUNNING else flight.offset + sim.end_tick[i] * sim.params.control_dt
        speed = float(np.hypot(s[S.VX], s[S.VY]))
        text = message(outcome, t, s[S.XY], events, speed, sim.reasons[i])
        words = label(outcome, s[S.XY], events, speed)
        guidance = sim.guidance(i)
        f = fields[i].guided(guidance, tr.vehicle.params.damping, s[S.VXY])  # its map's pull, if it flies by it
        views[id(tr)] = _view(tr, s, f.attraction, f.repulsion, f.virtual, f.total, f.potential, known[i, :m],
                              f.discs, outcome, text, m, guidance, words,
                              None if outcome is Outcome.RUNNING else t)  # fmt: skip
    return views


def _ended_view(world: World, flight: Flight, tr: Track) -> VehicleView:
    """The view of a track that ended before the last rebuild: where its last segment
    ended, with the field acting on it there (its arrows and discs stay drawn)."""
    m = len(world.scene.obstacles)
    r = tr.segments[-1] if tr.segments else flight.result(tr)
    s = tr.final_state if tr.final_state is not None else np.zeros(S.SIZE)
    known = np.array([oid in tr.known_ids for oid in world.obstacle_ids], dtype=bool)
    speed = float(np.hypot(s[S.VX], s[S.VY]))
    text = message(r.outcome, r.time_s, s[S.XY], r.events, speed, r.reason)
    words = label(r.outcome, s[S.XY], r.events, speed)
    f = tr.at_end
    if f is None:  # never flown (no segment yet): nothing acts on it
        zero = np.zeros(2)
        return _view(tr, s, zero, np.zeros((m, 2)), zero, zero, 0.0, known, np.zeros((0, 3)), r.outcome, text, m,
                     words=words, ended_at=r.time_s)  # fmt: skip
    return _view(tr, s, f.attraction, f.repulsion, f.virtual, f.total, f.potential, known, f.discs, r.outcome, text, m,
                 words=words, ended_at=r.time_s)  # fmt: skip


def _view(
    tr: Track,
    s: np.ndarray,
    attraction: np.ndarray,
    repulsion: np.ndarray,
    virtual: np.ndarray,
    total: np.ndarray,
    potential: float,
    known: np.ndarray,
    discs: np.ndarray,
    outcome: Outcome,
    text: str,
    m: int,
    guidance: Guidance | None = None,
    words: str = "",
    ended_at: float | None = None,
) -> VehicleView:
    return VehicleView(
        planner=tr.planner,
        color=PLANNERS[tr.planner].color,
        state=_frozen(s),
        attraction=_frozen(attraction),
        repulsion=_frozen(np.reshape(repulsion, (m, 2))),
        virtual=_frozen(virtual),
        total=_frozen(total),
        potential=potential,
        known=_frozen(np.reshape(known, m), bool),
        discs=_frozen(np.reshape(discs, (-1, 3))),
        sensing_range=tr.vehicle.params.sensing_range,
        outcome=outcome,
        message=text,
        trail=tr.trail.points,
        guidance=guidance,
        label=words,
        ended_at=ended_at,
        trail_split=tr.trail_split,
    )


def build(seq: int, world: World, flight: Flight, *, playing: bool, speed: float, rate: float, undo: int = 0,
          redo: int = 0) -> Snapshot:  # fmt: skip
    """The snapshot of ``world`` and ``flight`` now; ``seq`` numbers it. Reads both,
    changes neither."""
    flying = _flying_views(world, flight)
    views = tuple(flying[id(tr)] if id(tr) in flying else _ended_view(world, flight, tr) for tr in flight.tracks)
    primary = next((tr for tr in flight.tracks if tr.planner == world.planner), flight.tracks[0])
    chosen = world.vehicle(world.planner)
    return Snapshot(
        seq=seq,
        world_version=world.version,
        t=flight.t,
        playing=playing,
        speed=speed,
        rate=rate,
        scene=world.as_scene(),
        obstacle_ids=world.obstacle_ids,
        planner=world.planner,
        compare=world.compare,
        params=chosen.params,
        controller=chosen.controller,
        vehicles=views,
        loads=world.loads,
        source=world.source,
        history=History.of(list(primary.history)),
        flying=flight.flying,
        undo=undo,
        redo=redo,
        changes=world.changes,
        loaded=world.loaded,
    )
