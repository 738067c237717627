"""The runner: the one writer of the world and the flight; the queue, the loop, the pacing.

GUI callbacks only :meth:`Runner.submit` commands (:mod:`apf_viz.app.commands`). The
runner thread applies them in order, steps the flight (:mod:`apf_viz.flight.flightlog`)
at its fixed step, paced to real time times the speed factor, and publishes an
immutable snapshot (:mod:`apf_viz.app.snapshot`) that the view and the status panel
read. An edit gives a new :class:`~apf_viz.flight.world.World` and rebuilds the flight from
where every vehicle is. Nothing here imports viser: the same runner is driven headless
in the tests, without its thread (:meth:`Runner.advance`), and then flies exactly what
``apf-viz run`` flies.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from apf_viz.app import snapshot as snapshots
from apf_viz.app.commands import (
    AddObstacle,
    Call,
    Command,
    DeleteObstacle,
    LoadScene,
    MoveGoal,
    MoveObstacle,
    MoveStart,
    Pause,
    Play,
    Redo,
    Reset,
    SetCompare,
    SetParam,
    SetPlanner,
    SetSpeed,
    Step,
    Undo,
)
from apf_viz.app.snapshot import Snapshot
from apf_viz.flight.flightlog import Flight
from apf_viz.flight.simulation import Outcome, RunResult
from apf_viz.flight.world import World
from apf_viz.planning.solver import Abandoned
from apf_viz.worlds.scene import Scene

log = logging.getLogger(__name__)

FRAME_S = 1 / 60
"""The loop's period, s: it steps what is due and publishes at up to 60 Hz."""
GESTURE_S = 1.0
"""Changes of one gain at most this far apart, s (a slider dragged through its values),
are one step to undo; the moves of one drag are one step however long it lasts."""
UNDO_DEPTH = 200
"""Edits that can be undone, at most."""
OPEN_POLL_S = 0.02
"""How often :meth:`Runner.open` abandons the runner's flight until its load is taken, s."""


class Runner:
    """Owns the world and the flight; applies commands; publishes snapshots.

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
        self._swap = threading.Lock()
        """Held while :meth:`open` abandons the flight, and while its load replaces it."""
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._seq = 0
        self._listeners: list[Callable[[Snapshot], None]] = []
        self._world_listeners: list[Callable[[World], None]] = []
        self._applied_listeners: list[Callable[[Command], None]] = []
        self.playing = playing
        self._touched = False
        """Has a Play, Pause or Step been applied?"""
        self.speed = float(speed)
        self._rate_window: list[tuple[float, float]] = []
        self._dirty = False
        """Something changed since the last publication."""
        self.world = World.open(scene, planner, compare=compare, source=source)
        """The world as it is now (replaced, never changed, by an edit)."""
        self._undo: list[World] = []
        """The worlds before each edit, oldest first (an undo goes back to the last)."""
        self._redo: list[World] = []
        """The worlds undone, newest last."""
        self._gesture: tuple[Any, float] | None = None
        """The gesture of the last edit recorded, and when (perf_counter s)."""
        self.flight = Flight(self.world)
        """Every vehicle's flight in it."""
        self._snapshot: Snapshot = self._build()

    # Commands in ---------------------------------------------------------------------

    def submit(self, command: Command) -> None:
        """Queue ``command`` (from any thread); the runner applies it in order."""
        self._commands.put(command)
        self._wake.set()

    def call(self, fn: Callable[[Runner], Any], timeout: float = 10.0) -> Any:
        """The result of ``fn(runner)``, run on the runner's thread after every command
        queued before it (or here, if the thread is not running).

        If the runner has not started ``fn`` within ``timeout`` s, ``fn`` never runs and
        this raises ``TimeoutError``; once started, it is waited for to its end (what it
        does is bounded: a load, an export), so that a caller never reports as not done
        what is done after all."""
        if self._thread is None:
            self.process()
            return fn(self)
        if not self._thread.is_alive():
            raise RuntimeError("the runner has stopped")
        cmd = Call(fn=fn)
        self.submit(cmd)
        if not cmd.done.wait(timeout):
            if cmd.claim.acquire(blocking=False):  # not started: now it never will
                raise TimeoutError(f"the runner was busy for {timeout:g} s; nothing was done")
            cmd.done.wait()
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
            except (ValueError, OverflowError) as e:  # SceneError and ParamError are ValueErrors
                if cmd.reply is not None:
                    cmd.reply("Not applied", str(e))
            except Exception as e:  # a defect: logged with its traceback, and the runner goes on
                log.exception("command %s failed", type(cmd).__name__)
                if cmd.reply is not None:
                    cmd.reply("Not applied", f"internal error: {type(e).__name__}: {e}")
            finally:
                if isinstance(cmd, Call):
                    cmd.done.set()
                for fn in self._applied_listeners:
                    fn(cmd)

    # Snapshots out -------------------------------------------------------------------

    @property
    def snapshot(self) -> Snapshot:
        """The latest published snapshot."""
        with self._lock:
            return self._snapshot

    def subscribe(self, fn: Callable[[Snapshot], None]) -> None:
        """Call ``fn(snapshot)`` on the runner thread after each publication; keep it short."""
        self._listeners.append(fn)

    def on_world(self, fn: Callable[[World], None]) -> None:
        """Call ``fn(world)`` on the runner thread as soon as an edit makes ``world`` the
        world, before the flight is rebuilt in it (tens of ms for a compare flight) and
        published: the potential map depends on the world alone, so it can be drawn
        meanwhile. Should the flight not be rebuilt after all (a world that cannot be
        flown), ``fn`` is called again with the world as it stays. Keep it short."""
        self._world_listeners.append(fn)

    def on_applied(self, fn: Callable[[Command], None]) -> None:
        """Call ``fn(command)`` on the runner thread as each command has been applied (or
        rejected), before the snapshot it leads to is published. Keep it short."""
        self._applied_listeners.append(fn)

    def _build(self) -> Snapshot:
        self._seq += 1
        return snapshots.build(self._seq, self.world, self.flight, playing=self.playing, speed=self.speed,
                               rate=self.rate, undo=len(self._undo), redo=len(self._redo))  # fmt: skip

    def _publish(self) -> None:
        self._dirty = False
        snap = self._build()
        with self._lock:
            self._snapshot = snap
        for fn in self._listeners:
            fn(snap)

    # Stepping ------------------------------------------------------------------------

    @property
    def t(self) -> float:
        """Simulated time since the start, s."""
        return self.flight.t

    def advance(self, seconds: float) -> None:
        """Apply queued commands, step ``seconds`` of simulated time, publish (for
        driving the runner without its thread)."""
        self.process()
        self._step_for(seconds)
        self._publish()

    def _step_for(self, seconds: float, deadline: float = math.inf, interruptible: bool = False) -> float:
        """Step the whole control periods in ``seconds``, stopping early at the
        wall-clock ``deadline`` or, if ``interruptible``, when a command arrives (a
        Pause, a Reset or an edit is applied after the run of periods under way);
        returns the simulated time stepped, s."""
        dt = self.flight.sim_params.control_dt
        n = int(seconds / dt + 1e-9)
        done = 0
        while done < n and self.flight.flying and not self.flight.abandoned:
            try:
                flown = self.flight.advance(min(8, n - done))  # 8 periods (40 ms simulated) in one compiled run
            except Abandoned:  # a scene is being loaded in its place (:meth:`open`): that step is not done
                break
            done += flown
            # After every run of 8 periods (compiled: well under a millisecond for a compare
            # flight): a Pause or a Reset clicked takes effect within that of its arrival.
            if flown == 0 or time.perf_counter() > deadline or (interruptible and self._wake.is_set()):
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
        owed = 0.0  # simulated time due, s
        last = next_at = time.perf_counter()
        while not self._stop.is_set():
            try:
                next_at, last, owed = self._turn(next_at, last, owed)
            except Exception:  # a defect: logged; the flight pauses, the app stays alive
                log.exception("runner step failed; the flight is paused")
                self.playing = False
                self._dirty = True
                next_at = time.perf_counter() + FRAME_S

    def _turn(self, next_at: float, last: float, owed: float) -> tuple[float, float, float]:
        """One turn of the loop: wait for the next frame or a command, apply commands,
        step what is due, publish."""
        self._wake.wait(max(0.0, next_at - time.perf_counter()))  # the next frame, or a command
        self._wake.clear()
        edited = self.process()
        if self.flight.abandoned and self._commands.empty():  # its load gave up before it began (:meth:`open`)
            log.warning("a load gave up; the flight starts again in the world as it is")
            self._restart()
        if edited and not self.flight.abandoned:  # an edit reaches the view, its map asked for, before the steps due
            self._publish()
        now = time.perf_counter()
        ticked = now >= next_at
        if ticked:  # on a fixed 60 Hz schedule; a late frame is skipped, not made up
            next_at = next_at + FRAME_S if next_at + FRAME_S > now else now + FRAME_S
        stepped = 0.0
        if self.playing and self.flight.flying:
            # At most a quarter second behind: a slow machine runs slower, not in bursts.
            owed = min(owed + (now - last) * self.speed, 0.25 * max(self.speed, 1.0))
            stepped = self._step_for(owed, deadline=now + 0.8 * FRAME_S, interruptible=True)
            owed -= stepped
        else:
            owed = 0.0
        last = now
        self._rate_window = [(t, s) for t, s in self._rate_window if now - t < 1.0] + [(now, stepped)]
        if ticked and self._dirty and not self.flight.abandoned:  # an abandoned flight is not read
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
        :meth:`call`; from another, :meth:`open`), flown by its own planner if it names
        one; if it cannot be flown, raise and leave the world and the flight as they were."""
        self._install(*self._opened(scene, source, self.world))

    def open(self, scene: Scene, source: str = "", timeout: float = 10.0) -> None:
        """:meth:`load` ``scene`` from any thread, however busy the runner is with the
        world it replaces; returns once it is the world. Raises as :meth:`load` does
        (the world as it was), or ``TimeoutError`` if the runner has not taken the load
        within ``timeout`` s (then it never does).

        The new world and its flight are made here, on the caller's thread, while the
        old one flies on; then the old flight is abandoned (:meth:`Flight.abandon`): a
        control period of it that waits for a navigation map (18 s for 2,000 obstacles
        over 450 m x 450 m) ends at once and the runner takes the new flight, instead of
        finishing the old world's work first. Should the load not be taken after all
        (the wait ran out), the runner flies its world again from the start."""
        thread = self._thread
        if thread is None or not thread.is_alive():
            self.call(lambda r: r.load(scene, source), timeout)
            return
        base = self.world
        world, flight = self._opened(scene, source, base)  # raises if it cannot be flown: nothing has changed
        taken = [False]

        def take(r: Runner) -> None:
            with r._swap:
                taken[0] = True
                if r.world is base:
                    r._install(world, flight)
                else:  # the world changed meanwhile (compare mode, say): opened again after it
                    r.load(scene, source)

        cmd = Call(fn=take)
        self.submit(cmd)
        deadline = time.perf_counter() + timeout
        while not cmd.done.wait(OPEN_POLL_S):
            with self._swap:
                if not taken[0]:  # whatever flight the runner flies now (a Reset may have made another)
                    self.flight.abandon()
            if time.perf_counter() > deadline and cmd.claim.acquire(blocking=False):  # not started: now it never will
                raise TimeoutError(f"the runner was busy for {timeout:g} s; nothing was done")
        value = cmd.result[0] if cmd.result else None
        if isinstance(value, BaseException):
            raise value

    def _opened(self, scene: Scene, source: str, base: World) -> tuple[World, Flight]:
        """The world of ``scene`` loaded after ``base`` (its planner if it names one, else
        ``base``'s; ``base``'s compare mode) and its flight from the start; raises if it
        cannot be flown. Changes nothing: from any thread."""
        world = World.open(scene, scene.planner or base.planner, compare=base.compare, source=source, after=base)
        return world, Flight(world, loaded=source or scene.name)

    def _install(self, world: World, flight: Flight) -> None:
        """Make ``world``, just opened, the world, and ``flight`` its flight (the runner's thread)."""
        old = self.flight
        self.world, self.flight = world, flight
        if old is not flight:
            old.abandon()  # its maps still being solved are not wanted
        self._undo.clear()
        self._redo.clear()
        self._gesture = None
        self._dirty = True

    def _edit(self, world: World, *, restart: bool = False) -> None:
        """Make ``world`` the world: the flight flies on in it from where each vehicle
        is (or from the start, if ``restart``)."""
        if world is self.world:
            return
        for fn in self._world_listeners:
            fn(world)
        flight = self.flight
        try:
            if restart:  # a flight not yet begun keeps its opening (the scene just loaded)
                flight = Flight(world, loaded=flight.loaded if flight.t == 0 else None)
            else:
                flight.rebuild(world)
        except BaseException:  # the world stays as it was
            for fn in self._world_listeners:
                fn(self.world)
            raise
        self.world, self.flight = world, flight
        self._dirty = True

    def _edited(self, world: World, *, gesture: Any = None, window: float | None = None, restart: bool = False) -> None:
        """Make ``world`` the world, as an edit the user can undo: the world before it
        is kept, once per ``gesture`` (the moves of one drag are one step; with a
        ``window``, s, edits of the gesture that far apart are steps of their own)."""
        before = self.world
        self._edit(world, restart=restart)
        if self.world is before:
            return
        now = time.perf_counter()
        last = self._gesture
        same = gesture is not None and last is not None and last[0] == gesture
        if not (same and last is not None and (window is None or now - last[1] < window)):
            self._undo.append(before)
            del self._undo[:-UNDO_DEPTH]
        self._gesture = (gesture, now) if gesture is not None else None
        self._redo.clear()

    def _go_back(self, source: list[World], target: list[World]) -> None:
        """Undo (``source`` the undo list) or redo (the redo list): the world goes to
        the edits of the last world of ``source``; the present goes on ``target``."""
        if not source:
            return
        past = source.pop()
        target.append(self.world)
        restored = self.world.restored(past)
        self._edit(restored, restart=restored.scene.start != self.world.scene.start)
        self._gesture = None

    def _apply(self, cmd: Command) -> None:
        world = self.world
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
                self._restart()
            case SetSpeed(factor=f):
                if not (math.isfinite(f) and 0 < f <= 100):
                    raise ValueError(f"speed must be in (0, 100], got {f!r}")
                self.speed = float(f)
            case SetPlanner(name=name):
                new = world.with_planner(name)
                if new is world:
                    return
                if world.compare:  # the sliders and the surface follow the chosen planner
                    self.world = new
                    self._dirty = True
                elif self._flying_alone() and self.flight.t > 0:  # the vehicle flies on under the new planner
                    self._edit(new)
                else:  # not begun, or ended: the new planner flies from the start
                    self._edit(new, restart=True)
            case SetCompare(on=on):
                self._edit(world.with_compare(on), restart=True)
            case SetParam(key=key, value=value):
                self._edited(world.with_param(key, value), gesture=("param", key), window=GESTURE_S)
            case LoadScene(scene=scene, source=source):
                self.load(scene, source)
            case AddObstacle(x=x, y=y, radius=r):
                self._edited(world.with_obstacle(x, y, r))
            case MoveObstacle(id=oid, x=x, y=y, gesture=g, radius=r):
                self._edited(world.with_obstacle_moved(oid, x, y, r), gesture=None if g is None else ("drag", g))
            case DeleteObstacle(id=oid):
                self._edited(world.without_obstacle(oid))
            case MoveGoal(x=x, y=y, gesture=g):
                self._edited(world.with_goal(x, y), gesture=None if g is None else ("drag", g))
            case MoveStart(x=x, y=y):
                self._edited(world.with_start(x, y), restart=True)
            case Undo():
                self._go_back(self._undo, self._redo)
            case Redo():
                self._go_back(self._redo, self._undo)
            case Call(fn=fn, result=result, claim=claim):
                if not claim.acquire(blocking=False):  # the caller gave up before it started
                    return
                try:
                    result.append(fn(self))
                except Exception as e:  # handed back to the calling thread
                    result.append(e)
            case _:
                raise ValueError(f"unknown command {cmd!r}")

    def _restart(self) -> None:
        """Fly again from the start, in the same world."""
        self.flight = Flight(self.world)
        self._dirty = True

    def _flying_alone(self) -> bool:
        """Outside compare mode: is the one vehicle still flying?"""
        (track,) = self.flight.tracks
        return track.live and self.flight.result(track).outcome is Outcome.RUNNING

    # Reading -------------------------------------------------------------------------

    def results(self) -> list[RunResult]:
        """Every vehicle's flight since the start, in the planners' order."""
        return self.flight.results()

    def spans(self) -> list[RunResult]:
        """Every vehicle's flight, cut where its planner was switched mid-flight."""
        return self.flight.spans()

    def scene(self) -> Scene:
        """The current world as a scene file holds it (:meth:`World.as_scene`)."""
        return self.world.as_scene()
