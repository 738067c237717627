"""The runner: the one writer of the world and the simulation.

GUI callbacks (viser runs them in a thread pool, concurrently and out of order) only
:meth:`Runner.submit` commands. The runner thread applies them in order, steps the
simulation at its fixed step, paced to real time times the speed factor, and publishes
an immutable :class:`Snapshot` that the view and the status panel read. Nothing here
imports viser: the same runner is driven headless in the tests.

An edit mid-flight (an obstacle placed, dragged or deleted, the goal moved, a gain
changed, another planner chosen) rebuilds the field and resumes every vehicle from its
state and from what it has sensed (:class:`apf_viz.simulation.Simulation` with
``state=`` and ``known=``): the planner reacts at once. A vehicle stopped in a local
minimum, or at a goal that moved away, flies on if the edit lets it; one that
collided, diverged or ran out of time stays where it ended until a reset.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apf_viz import scene as scenes
from apf_viz.controller import ControllerParams
from apf_viz.planners import PLANNERS, PlannerParams, evaluate, get_planner
from apf_viz.scene import Obstacle, Scene, SceneError
from apf_viz.simulation import COLUMNS, Event, Outcome, RunResult, SimParams, Simulation, Vehicle, make_vehicle

Reply = Callable[[str, str], None]
"""Where a rejected command is reported: ``reply(title, message)``."""

PLANNER_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(PlannerParams))
CONTROLLER_KEYS: tuple[str, ...] = ("max_tilt_deg",)
TRAIL_DT = 0.1
"""Simulated time between two points of a trail, s."""
HISTORY_LEN = 600
"""Samples of the status plots kept (at ``TRAIL_DT``: the last 60 s)."""


# --- Commands ------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    """Something the user asked for; applied by the runner thread, in order."""

    reply: Reply | None = field(default=None, kw_only=True, compare=False)
    """Told if the command is rejected (a notification to the client that sent it)."""


@dataclass(frozen=True)
class Play(Command):
    unless_touched: bool = False
    """Only if nobody has played, paused or stepped yet (the app starts the flight
    when the first browser connects, not when the server starts)."""


@dataclass(frozen=True)
class Pause(Command):
    pass


@dataclass(frozen=True)
class Step(Command):
    """Advance paused time by ``seconds`` of simulated time."""

    seconds: float = 0.1


@dataclass(frozen=True)
class Reset(Command):
    """Fly again from the start."""


@dataclass(frozen=True)
class SetSpeed(Command):
    factor: float
    """Simulated seconds per wall-clock second."""


@dataclass(frozen=True)
class SetPlanner(Command):
    name: str


@dataclass(frozen=True)
class SetCompare(Command):
    """Fly every planner at once (``on``) or only the chosen one."""

    on: bool


@dataclass(frozen=True)
class SetParam(Command):
    """A gain or range of the chosen planner (a :class:`PlannerParams` field) or the
    controller's ``max_tilt_deg``. In compare mode a planner parameter applies to every
    planner that uses it."""

    key: str
    value: float


@dataclass(frozen=True)
class LoadScene(Command):
    """Replace the world (and its parameter overrides) and fly from its start."""

    scene: Scene
    source: str = ""
    """The scene file's name without suffix, if it came from one (the scene dropdown)."""


@dataclass(frozen=True)
class AddObstacle(Command):
    x: float
    y: float
    radius: float = 0.5


@dataclass(frozen=True)
class MoveObstacle(Command):
    id: int
    x: float
    y: float


@dataclass(frozen=True)
class DeleteObstacle(Command):
    id: int


@dataclass(frozen=True)
class MoveStart(Command):
    """Move the start; the flight starts again from it."""

    x: float
    y: float


@dataclass(frozen=True)
class MoveGoal(Command):
    x: float
    y: float


@dataclass(frozen=True)
class Call(Command):
    """Run ``fn(runner)`` on the runner thread (exports read a consistent world)."""

    fn: Callable[[Runner], Any] = field(default=lambda r: None)
    done: threading.Event = field(default_factory=threading.Event, compare=False)
    result: list = field(default_factory=list, compare=False)


# --- Snapshots -----------------------------------------------------------------------


def _frozen(a: np.ndarray, dtype: type = float) -> np.ndarray:
    """A read-only copy of ``a``."""
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class VehicleView:
    """One vehicle at one instant, as the view draws it. Arrays are read-only."""

    planner: str
    color: tuple[int, int, int]
    state: np.ndarray
    """``(12,)``: position m, velocity m/s, roll/pitch/yaw rad, body rates rad/s."""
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
    """Past positions, m, ``(T, 3)``, one every :data:`TRAIL_DT` of simulated time."""

    @property
    def speed(self) -> float:
        """Horizontal speed, m/s."""
        return float(np.hypot(self.state[3], self.state[4]))

    @property
    def force(self) -> float:
        """|F|, N."""
        return float(np.hypot(*self.total))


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
    history: np.ndarray
    """Status plots of the chosen planner's vehicle: ``(K, 5)`` t s, roll deg, pitch
    deg, speed m/s, |F| N."""

    @property
    def primary(self) -> VehicleView:
        """The chosen planner's vehicle."""
        return next((v for v in self.vehicles if v.planner == self.planner), self.vehicles[0])


# --- The runner ----------------------------------------------------------------------


@dataclass
class _Track:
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
    trail_points: np.ndarray = field(default_factory=lambda: np.empty((256, 3)))
    """Past positions, m: the first ``trail_len`` rows (grown by doubling, never rewritten)."""
    trail_len: int = 0
    history: list[tuple[float, float, float, float, float]] = field(default_factory=list)

    def add_to_trail(self, point: np.ndarray) -> None:
        if self.trail_len == len(self.trail_points):
            self.trail_points = np.concatenate([self.trail_points, np.empty_like(self.trail_points)])
        self.trail_points[self.trail_len] = point
        self.trail_len += 1

    @property
    def trail(self) -> np.ndarray:
        """The trail so far, ``(T, 3)``, read-only: a view, not a copy, since rows that
        are written are never written again (a snapshot's trail stays as it was)."""
        view = self.trail_points[: self.trail_len]
        view.flags.writeable = False
        return view


def _message(outcome: Outcome, t: float, xy: np.ndarray, events: tuple[Event, ...]) -> str:
    x, y = float(xy[0]), float(xy[1])
    if outcome is Outcome.GOAL:
        return f"Goal reached in {t:.1f} s"
    if outcome is Outcome.LOCAL_MINIMUM:
        where = next((e.position for e in reversed(events) if e.kind == "local_minimum"), (x, y))
        return f"Stuck in a local minimum at ({where[0]:.1f}, {where[1]:.1f}) m"
    if outcome is Outcome.COLLISION:
        return f"Collided with an obstacle at ({x:.1f}, {y:.1f}) m"
    if outcome is Outcome.DIVERGED:
        return f"Diverged at ({x:.1f}, {y:.1f}) m"
    if outcome is Outcome.TIMEOUT:
        return f"Timed out after {t:.1f} s"
    return "Flying"


def _shifted(r: RunResult, offset: float) -> RunResult:
    """``r`` with its times moved ``offset`` s later."""
    traj = r.trajectory.copy()
    traj[:, 0] += offset
    events = tuple(dataclasses.replace(e, t=e.t + offset) for e in r.events)
    return dataclasses.replace(r, time_s=r.time_s + offset, trajectory=traj, events=events)


def _joined(vehicle: Vehicle, parts: list[RunResult]) -> RunResult:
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


class Runner:
    """Owns the world and the simulation; applies commands; publishes snapshots.

    Use :meth:`start` for the background thread paced to real time, or drive it by
    hand (tests) with :meth:`submit`, :meth:`process` and :meth:`advance`.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        planner: str | None = None,
        compare: bool = False,
        speed: float = 1.0,
        source: str = "",
        playing: bool = True,
    ):
        self._commands: queue.Queue[Command] = queue.Queue()
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._snapshot: Snapshot | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._seq = 0
        self._version = 0
        self._listeners: list[Callable[[Snapshot], None]] = []
        self.playing = playing
        self._touched = False
        """Has a Play, Pause or Step been applied?"""
        self.speed = float(speed)
        self._rate_window: list[tuple[float, float]] = []
        self._loads = 0
        self._load(scene, planner or scene.planner or "virtual", compare, source)
        self._publish()

    # Commands in ---------------------------------------------------------------------

    def submit(self, command: Command) -> None:
        """Queue ``command`` (from any thread); the runner applies it in order."""
        self._commands.put(command)
        self._wake.set()

    def call(self, fn: Callable[[Runner], Any], timeout: float = 10.0) -> Any:
        """The result of ``fn(runner)``, run on the runner's thread after every command
        queued before it (or here, if the thread is not running)."""
        if self._thread is None:
            self.process()
            return fn(self)
        if not self._thread.is_alive():
            raise RuntimeError("the runner has stopped")
        cmd = Call(fn=fn)
        self.submit(cmd)
        if not cmd.done.wait(timeout):
            raise TimeoutError("the runner did not answer")
        value = cmd.result[0]
        if isinstance(value, BaseException):
            raise value
        return value

    def process(self) -> int:
        """Apply every queued command, in order; returns how many. A command that is
        rejected changes nothing and is reported to its ``reply``."""
        n = 0
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return n
            n += 1
            try:
                self._apply(cmd)
            except (ValueError, SceneError, OverflowError) as e:
                if cmd.reply is not None:
                    cmd.reply("Not applied", str(e))
            except Exception as e:  # a defect: reported, and the runner goes on
                print(f"apf-viz: command {type(cmd).__name__} failed: {type(e).__name__}: {e}", flush=True)
                if cmd.reply is not None:
                    cmd.reply("Not applied", f"internal error: {type(e).__name__}: {e}")
            finally:
                if isinstance(cmd, Call):
                    cmd.done.set()

    # Snapshots out -------------------------------------------------------------------

    @property
    def snapshot(self) -> Snapshot:
        """The latest published snapshot."""
        with self._lock:
            assert self._snapshot is not None
            return self._snapshot

    def subscribe(self, fn: Callable[[Snapshot], None]) -> None:
        """Call ``fn(snapshot)`` on the runner thread after each publication; keep it short."""
        self._listeners.append(fn)

    # Stepping ------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Simulated time since the start, s."""
        return self._offset + (self._sim.t if self._sim is not None else 0.0)

    def advance(self, seconds: float) -> None:
        """Apply queued commands, step ``seconds`` of simulated time, publish (for
        driving the runner without its thread)."""
        self.process()
        self._step_for(seconds)
        self._publish()

    def _step_for(self, seconds: float, deadline: float = math.inf, interruptible: bool = False) -> float:
        """Step the whole control periods in ``seconds``, stopping early at the
        wall-clock ``deadline`` or, if ``interruptible``, when a command arrives (an
        edit is applied within a few control periods); returns the simulated time
        stepped, s."""
        dt = self.sim_params.control_dt
        n = int(seconds / dt + 1e-9)
        every = max(1, round(TRAIL_DT / dt))
        done = 0
        while done < n and self._sim is not None:
            self._sim.step()
            done += 1
            if round(self._sim.t / dt) % every == 0:
                self._sample()
            if not self._sim.running:
                self._close_segment()
                for tr in self._tracks:
                    tr.live = False
                self._sim = None
            if done % 8 == 0 and (time.perf_counter() > deadline or (interruptible and self._wake.is_set())):
                break
        self._dirty = self._dirty or done > 0
        return done * dt

    def start(self) -> None:
        """Run the loop in a daemon thread: apply commands, step at real time times the
        speed factor, publish at up to 60 Hz."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="apf-viz-runner", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread (it finishes the step it is in)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def _loop(self) -> None:
        frame = 1 / 60
        owed = 0.0  # simulated time due, s
        last = next_at = time.perf_counter()
        while not self._stop.is_set():
            try:
                next_at, last, owed = self._turn(frame, next_at, last, owed)
            except Exception as e:  # a defect: reported; the flight pauses, the app stays alive
                print(f"apf-viz: runner step failed: {type(e).__name__}: {e}", flush=True)
                self.playing = False
                self._dirty = True
                next_at = time.perf_counter() + frame

    def _turn(self, frame: float, next_at: float, last: float, owed: float) -> tuple[float, float, float]:
        """One turn of the loop: wait for the next frame or a command, apply commands,
        step what is due, publish."""
        self._wake.wait(max(0.0, next_at - time.perf_counter()))  # the next frame, or a command
        self._wake.clear()
        edited = self.process()
        now = time.perf_counter()
        ticked = now >= next_at
        if ticked:  # on a fixed 60 Hz schedule; a late frame is skipped, not made up
            next_at = next_at + frame if next_at + frame > now else now + frame
        stepped = 0.0
        if self.playing and self._sim is not None:
            # At most a quarter second behind: a slow machine runs slower, not in bursts.
            owed = min(owed + (now - last) * self.speed, 0.25 * max(self.speed, 1.0))
            stepped = self._step_for(owed, deadline=now + 0.8 * frame, interruptible=True)
            owed -= stepped
        else:
            owed = 0.0
        last = now
        self._rate_window = [(t, s) for t, s in self._rate_window if now - t < 1.0] + [(now, stepped)]
        if edited or (ticked and self._dirty):
            self._publish()
        return next_at, last, owed

    @property
    def rate(self) -> float:
        """Simulated seconds stepped per wall-clock second over the last second."""
        if len(self._rate_window) < 2:
            return 0.0
        span = self._rate_window[-1][0] - self._rate_window[0][0]
        return sum(s for _, s in self._rate_window[1:]) / span if span > 0 else 0.0

    # The world -----------------------------------------------------------------------

    def load(self, scene: Scene, source: str = "") -> None:
        """Open ``scene`` (on the runner's thread: through :class:`LoadScene` or
        :meth:`call`), flown by its own planner if it names one; if it cannot be flown,
        raise and leave the world as it was."""
        saved = dict(self.__dict__)
        try:
            self._load(scene, scene.planner or self.planner, self.compare, source)
        except BaseException:
            self.__dict__.clear()  # _load only rebinds attributes: the old ones are the old world
            self.__dict__.update(saved)
            raise

    def _load(self, scene: Scene, planner: str, compare: bool, source: str = "") -> None:
        get_planner(planner)
        self._loads += 1
        self.source = source
        self.base = scene
        """The world as loaded and edited, with the scene file's own overrides."""
        first = getattr(self, "_next_id", 0)  # ids never repeat, so a stale edit cannot hit a new obstacle
        self.obstacle_ids = list(range(first, first + len(scene.obstacles)))
        self._next_id = first + len(scene.obstacles)
        self.planner = planner
        self.compare = compare
        self.planner_edits: dict[str, dict[str, float]] = {p: {} for p in PLANNERS}
        """Parameters edited in the app, by planner."""
        self.controller_edits: dict[str, float] = {}
        self.sim_params: SimParams = scene.params("sim")
        self._reset()

    def _planners(self) -> list[str]:
        return list(PLANNERS) if self.compare else [self.planner]

    def _vehicle(self, planner: str) -> Vehicle:
        edits = {"planner": self.planner_edits[planner], "controller": self.controller_edits}
        return make_vehicle(self.base, planner, edits)

    def _reset(self) -> None:
        self._version += 1
        self._tracks = [_Track(p, self._vehicle(p)) for p in self._planners()]
        self._offset = 0.0
        self._start_simulation(state=None, known=None)
        self._sample()

    def _start_simulation(self, state: np.ndarray | None, known: np.ndarray | None) -> None:
        """A simulation of the live tracks from ``state`` (default: the start)."""
        self._dirty = True
        self._sim_ids = list(self.obstacle_ids)
        live = [tr for tr in self._tracks if tr.live]
        self._live = live
        if not live:
            self._sim = None
            return
        remaining = max(self.sim_params.t_max - self._offset, self.sim_params.control_dt)
        params = dataclasses.replace(self.sim_params, t_max=remaining)
        self._sim = Simulation([tr.vehicle for tr in live], params, state=state, known=known)

    def _close_segment(self) -> None:
        """End the current segment: each live track keeps its results, final state and
        what it sensed."""
        if self._sim is None:
            return
        state, known = self._sim.snapshot_state(), self._sim.known()
        for i, (tr, r) in enumerate(zip(self._live, self._sim.results(), strict=True)):
            tr.segments.append(_shifted(r, self._offset))
            tr.final_state = state[i]
            tr.known_ids = frozenset(oid for j, oid in enumerate(self._sim_ids) if known[i, j])
        self._offset += self._sim.t

    def _resumes(self, tr: _Track) -> bool:
        """Does ``tr`` fly on after an edit? Not after a collision, a divergence or the
        time limit, nor at the goal unless the goal moved away."""
        outcome = self.result(tr).outcome
        if outcome is Outcome.GOAL:
            xy = tr.final_state[0:2]
            return math.hypot(xy[0] - self.base.goal[0], xy[1] - self.base.goal[1]) > self.base.goal_tolerance
        return outcome in (Outcome.RUNNING, Outcome.LOCAL_MINIMUM)

    def _rebuild(self) -> None:
        """The world changed: rebuild the fields and resume every vehicle that can fly
        on, from where it is, with what it has sensed."""
        self._version += 1
        self._close_segment()
        for tr in self._tracks:
            tr.live = self._resumes(tr)
            if tr.live:
                tr.vehicle = self._vehicle(tr.planner)
        live = [tr for tr in self._tracks if tr.live]
        if not live:
            self._start_simulation(None, None)
            return
        state = np.array([tr.final_state for tr in live])
        known = np.array([[oid in tr.known_ids for oid in self.obstacle_ids] for tr in live], dtype=bool)
        self._start_simulation(state, known.reshape(len(live), len(self.obstacle_ids)))

    def _apply(self, cmd: Command) -> None:
        match cmd:
            case Play(unless_touched=unless):
                if not (unless and self._touched):
                    self.playing = True
                self._touched = True
            case Pause():
                self.playing = False
                self._touched = True
            case Step(seconds=s):
                self.playing = False
                self._touched = True
                self._step_for(s)
            case Reset():
                self._reset()
            case SetSpeed(factor=f):
                if not (math.isfinite(f) and 0 < f <= 100):
                    raise ValueError(f"speed must be in (0, 100], got {f!r}")
                self.speed = float(f)
            case SetPlanner(name=name):
                get_planner(name)
                if name == self.planner:
                    return
                self.planner = name
                if self.compare:  # the sliders and the surface follow the chosen planner
                    self._version += 1
                    self._dirty = True
                elif self._tracks[0].live and self.result(self._tracks[0]).outcome is Outcome.RUNNING:
                    self._tracks[0].planner = name  # the vehicle flies on under the new planner
                    self._rebuild()
                else:  # the flight has ended: the new planner flies from the start
                    self._reset()
            case SetCompare(on=on):
                if on != self.compare:
                    self.compare = on
                    self._reset()
            case SetParam(key=key, value=value):
                self._set_param(key, value)
            case LoadScene(scene=scene, source=source):
                self.load(scene, source)
            case AddObstacle(x=x, y=y, radius=r):
                obstacles = (*self.base.obstacles, Obstacle(float(x), float(y), float(r)))
                self._edit(dataclasses.replace(self.base, obstacles=obstacles), [*self.obstacle_ids, self._next_id])
                self._next_id += 1
            case MoveObstacle(id=oid, x=x, y=y):
                i = self._index(oid)
                obstacles = list(self.base.obstacles)
                obstacles[i] = dataclasses.replace(obstacles[i], x=float(x), y=float(y))
                self._edit(dataclasses.replace(self.base, obstacles=tuple(obstacles)), self.obstacle_ids)
            case DeleteObstacle(id=oid):
                i = self._index(oid)
                obstacles = self.base.obstacles[:i] + self.base.obstacles[i + 1 :]
                ids = self.obstacle_ids[:i] + self.obstacle_ids[i + 1 :]
                self._edit(dataclasses.replace(self.base, obstacles=obstacles), ids)
            case MoveGoal(x=x, y=y):
                self._edit(dataclasses.replace(self.base, goal=(float(x), float(y))), self.obstacle_ids)
            case MoveStart(x=x, y=y):
                self._edit(dataclasses.replace(self.base, start=(float(x), float(y))), self.obstacle_ids, reset=True)
            case Call(fn=fn, result=result):
                try:
                    result.append(fn(self))
                except Exception as e:  # handed back to the calling thread
                    result.append(e)
            case _:
                raise ValueError(f"unknown command {cmd!r}")

    def _index(self, oid: int) -> int:
        try:
            return self.obstacle_ids.index(oid)
        except ValueError:
            raise ValueError(f"no obstacle with id {oid}") from None

    def _edit(self, scene: Scene, ids: list[int], *, reset: bool = False) -> None:
        """Make ``scene`` the world if the scene file's own checks pass (start and goal
        inside the bounds and clear of obstacles ...); else change nothing."""
        self.base = scenes.parse(scenes.to_dict(scene), "edit")
        self.obstacle_ids = list(ids)
        if reset:
            self._reset()
        else:
            self._rebuild()

    def _set_param(self, key: str, value: float) -> None:
        if key in CONTROLLER_KEYS:
            value = float(value)
            dataclasses.replace(self._vehicle(self.planner).controller, **{key: value})  # validates
            if self.controller_edits.get(key) == value:
                return
            self.controller_edits[key] = value
        elif key in PLANNER_KEYS:
            new: float | int = int(value) if key == "zhu_agents" else float(value)
            targets = [p for p in self._planners() if key in PLANNERS[p].uses] or [self.planner]
            for p in targets:
                dataclasses.replace(self._vehicle(p).params, **{key: new})  # validates before any change
            changed = [p for p in targets if getattr(self._vehicle(p).params, key) != new]
            if not changed:
                return
            for p in changed:
                self.planner_edits[p][key] = new
        else:
            raise ValueError(f"unknown parameter {key!r}")
        self._rebuild()

    # Reading -------------------------------------------------------------------------

    def _parts(self, tr: _Track) -> list[RunResult]:
        """``tr``'s flight in its segments (between edits), the one flying now included."""
        parts = list(tr.segments)
        if tr.live and self._sim is not None:
            parts.append(_shifted(self._sim.results()[self._live.index(tr)], self._offset))
        return parts

    def result(self, tr: _Track) -> RunResult:
        """``tr``'s flight since the start as one :class:`RunResult`."""
        return _joined(tr.vehicle, self._parts(tr))

    def results(self) -> list[RunResult]:
        """Every vehicle's flight since the start, in the planners' order."""
        return [self.result(tr) for tr in self._tracks]

    def spans(self) -> list[RunResult]:
        """Every vehicle's flight as :meth:`results` has it, but cut where its planner
        was switched mid-flight: one result for each stretch flown under one planner,
        in order, so that each is labelled with the planner that flew it."""
        out = []
        for tr in self._tracks:
            stretches: list[list[RunResult]] = []
            for part in self._parts(tr):
                if stretches and stretches[-1][-1].vehicle.planner == part.vehicle.planner:
                    stretches[-1].append(part)
                elif part.steps > 0 or not stretches:
                    stretches.append([part])
            if not stretches:
                out.append(_joined(tr.vehicle, []))
            out.extend(_joined(group[-1].vehicle, group) for group in stretches)
        return out

    def scene(self) -> Scene:
        """The current world as a scene file holds it: the chosen planner, with its
        parameters and the controller's as edited in the app.

        A scene has one ``[planner]`` table, so the chosen planner's edits go in for every
        key it uses, and another planner's for a key only that planner uses (``eta``,
        ``zhu_agents``, ``robot_width``...): compare mode reloads as it was flown. An edit
        to a shared key made for another planner alone has no place in the file."""
        overrides: dict[str, Mapping[str, Any]] = {k: dict(v) for k, v in self.base.overrides.items()}
        uses = PLANNERS[self.planner].uses
        planner = dict(overrides.get("planner", {}))
        for name, edits in self.planner_edits.items():
            for key, value in edits.items():
                users = [p for p in PLANNERS if key in PLANNERS[p].uses]
                if (key in uses and name == self.planner) or (key not in uses and users == [name]):
                    planner[key] = value
        if planner:
            overrides["planner"] = planner
        if self.controller_edits:
            overrides["controller"] = {**dict(overrides.get("controller", {})), **self.controller_edits}
        return dataclasses.replace(self.base, planner=self.planner, overrides=overrides)

    def _sample(self) -> None:
        """Add the current point to every live vehicle's trail and plots."""
        if self._sim is None:
            return
        state = self._sim.snapshot_state()
        ev = evaluate(self._sim.model, state[:, 0:2], self._sim.known(), state[:, 3:5])
        force = np.hypot(*ev.total.T)
        flying = [o is Outcome.RUNNING for o in self._sim.outcomes()]
        t = self.t
        for i, tr in enumerate(self._live):
            if not flying[i]:
                continue
            s = state[i]
            tr.add_to_trail(s[0:3])
            tr.history.append((t, math.degrees(s[6]), math.degrees(s[7]), float(np.hypot(s[3], s[4])), float(force[i])))
            if len(tr.history) > HISTORY_LEN:
                del tr.history[0]

    def _publish(self) -> None:
        self._seq += 1
        self._dirty = False
        m = len(self.base.obstacles)
        sim = self._sim
        if sim is not None:
            state, known = sim.snapshot_state(), sim.known()
            ev = evaluate(sim.model, state[:, 0:2], known, state[:, 3:5])
            active = sim.model.virtual_active(known)
            outcomes = sim.outcomes()
        views = []
        for tr in self._tracks:
            if tr.live and sim is not None:
                i = self._live.index(tr)
                s, kn = state[i], known[i, :m]
                att, rep, virt = ev.attraction[i], ev.repulsion[i, :m], ev.virtual[i].sum(axis=0)
                total, pot = ev.total[i], float(ev.potential[i])
                on = active[i]
                discs = np.column_stack([sim.model.virtual_centres[i][on], sim.model.virtual_radii[i][on]])
                outcome, events = outcomes[i], tuple(sim.events[i])
                t = self.t if outcome is Outcome.RUNNING else self._offset + sim.end_tick[i] * sim.params.control_dt
            else:  # ended before the last rebuild: as its last segment ended
                r = tr.segments[-1] if tr.segments else self.result(tr)
                row = r.trajectory[-1] if len(r.trajectory) else np.zeros(len(COLUMNS))
                s = tr.final_state if tr.final_state is not None else np.zeros(12)
                kn = np.array([oid in tr.known_ids for oid in self.obstacle_ids], dtype=bool)
                att, rep, virt = row[17:19], np.zeros((m, 2)), row[21:23]
                total, pot = row[25:27], float(row[27])
                discs = np.zeros((0, 3))
                outcome, t, events = r.outcome, r.time_s, r.events
            views.append(
                VehicleView(
                    planner=tr.planner,
                    color=PLANNERS[tr.planner].color,
                    state=_frozen(s),
                    attraction=_frozen(att),
                    repulsion=_frozen(np.reshape(rep, (m, 2))),
                    virtual=_frozen(virt),
                    total=_frozen(total),
                    potential=pot,
                    known=_frozen(np.reshape(kn, m), bool),
                    discs=_frozen(np.reshape(discs, (-1, 3))),
                    sensing_range=tr.vehicle.params.sensing_range,
                    outcome=outcome,
                    message=_message(outcome, t, s[0:2], events),
                    trail=tr.trail,
                )
            )
        primary = next((tr for tr in self._tracks if tr.planner == self.planner), self._tracks[0])
        chosen = self._vehicle(self.planner)
        snap = Snapshot(
            seq=self._seq,
            world_version=self._version,
            t=self.t,
            playing=self.playing,
            speed=self.speed,
            rate=self.rate,
            scene=self.scene(),
            obstacle_ids=tuple(self.obstacle_ids),
            planner=self.planner,
            compare=self.compare,
            params=chosen.params,
            controller=chosen.controller,
            vehicles=tuple(views),
            loads=self._loads,
            source=self.source,
            history=_frozen(np.reshape(primary.history, (-1, 5))),
        )
        with self._lock:
            self._snapshot = snap
        for fn in self._listeners:
            fn(snap)
