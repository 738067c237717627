"""The surface service: potential surfaces computed in a worker process, off the server.

:class:`SurfaceService` takes requests (:meth:`SurfaceService.request`: the newest one
wins, one already asked for is not asked again), has each computed by
:func:`apf_viz.output.maps.draw` in a process of its own (so its numpy work never holds
the server's interpreter lock), at most one per ``period``, and hands the result to
``on_ready`` on a thread of the service's that does only that: while one map is put on
the scene the worker already draws the next (a drag's maps come at the pace of the
slower of the two, not of both in turn), and a map that a newer one overtook before it
was handed over is dropped. A map of a scene since replaced (a load) is not waited for
once it has taken :data:`OBSOLETE_AFTER_S`: the worker is stopped and another started.
The worker has a pipe of its own (no executor's threads between the service's thread
and the map), and stays awake a moment after each map (:data:`AWAKE_S`), since an
edit's maps come in bursts.
The maps a planner's map solves are solved here, where its flights solve the same,
and handed to the worker with the request (:func:`apf_viz.output.maps.solves_for`).
It records when each was handed over, for the benchmark and the tests
(:meth:`SurfaceService.sent`).

The worker is spawned, not forked (a fork of a threaded server is unsafe); two guards
keep the spawn harmless: the user's script is not imported again in the worker (a
script without an ``if __name__ == "__main__"`` guard would start a second app), and
the worker ignores Ctrl-C (which reaches the whole process group; the server stops it).
And the worker exits as soon as the server is gone, however it went: a server killed
with SIGKILL cannot stop it, and the worker would live on, adopted by init
(:func:`_watch_parent`).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import pickle
import signal
import threading
import time
import weakref
from collections.abc import Callable, Hashable
from multiprocessing import shared_memory
from typing import Any

from apf_viz.output import maps as surfaces
from apf_viz.processes import main_not_reimported

log = logging.getLogger(__name__)

PERIOD_S = 0.0
"""At least this long, s, from the start of one computation to the start of the next
while requests keep coming (a drag). None: the worker, a process of its own, takes the
newest request as soon as it is free, so a move made while it computes waits only for
that computation, not for a period (a limit of 100 ms held a drag's moves back by up to
that much); the server's threads only put the result on the scene."""
WORKER_TIMEOUT_S = 30.0
"""A surface the worker has not returned within this long, s, is computed here instead."""
OBSOLETE_AFTER_S = 0.5
"""A map of a world that is gone (a scene loaded since it was asked for) that the
worker has been drawing for this long, s, is not waited for: the worker is stopped
and another started (about 1 s on 2 cores) for the new world's map (a 2,000-obstacle
world's map can take the worker tens of seconds). A map of the same scene (a drag)
is always waited for: the next one would take as long."""
POLL_S = 0.02
"""How often the service checks, while the worker draws, whether that map is obsolete, s."""
AWAKE_S = 0.3
"""How long the worker stays awake after a map, s: it polls its pipe, giving the core
to any other process that wants it (``sched_yield``), instead of sleeping on it. The
maps of an edit come in bursts (a drag at 20 Hz, a slider's run, moves a few per
second), and a core that has slept is slow to draw the next one: on the 2-core
development machine a map drawn 250 ms after the last took 13-14.5 ms asleep between
the two and 9.3-9.9 ms awake (the same map, 8.5-9 ms back to back); its clock and caches
stay warm. Past this the worker sleeps until the next request."""
PARENT_POLL_S = 0.2
"""How often the worker checks that the server that started it is still there, s."""


class SurfaceService:
    """Computes requested surfaces on its own thread (in a worker process if ``worker``).

    Args:
        on_ready: called with ``(tag, drawn)`` for each surface computed (but one that
            a newer one overtook before it was handed over), on the service's hand-over
            thread; ``tag`` is the request's (a world version, say).
        worker: compute in a spawned worker process (else on the service's thread).
        period: at most one computation per period, s; the newest request wins.
    """

    def __init__(self, on_ready: Callable[[int, surfaces.Drawn], None], *, worker: bool = True,
                 period: float = PERIOD_S):  # fmt: skip
        self._on_ready = on_ready
        self._period = period
        self._lock = threading.Lock()
        self._done = threading.Condition(self._lock)
        self._wanted = threading.Event()
        self._key: Hashable | None = None
        self._job: tuple[int, tuple[Any, ...]] | None = None
        self._scene: Hashable = None
        """The scene (a load's count, say) of the newest request."""
        self._drawing: tuple[Hashable, float] | None = None
        """The scene of the map the worker draws now, and since when (perf_counter s)."""
        self.restarts = 0
        """How many times the worker was stopped for an obsolete map (the tests read it)."""
        self._sent: list[tuple[int, float]] = []
        """``(tag, when handed over)`` of each surface, perf_counter s."""
        self._closed = False
        self._pool: _Worker | None = None
        if worker:
            self._pool = _Worker()
        self._ready: tuple[int, surfaces.Drawn] | None = None
        """The newest computed map not yet handed over."""
        self._has_ready = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="apf-viz-surface", daemon=True)
        self._thread.start()
        self._hand = threading.Thread(target=self._hand_over, name="apf-viz-surface-ready", daemon=True)
        self._hand.start()

    @property
    def in_worker(self) -> bool:
        """Are surfaces computed in the worker process (it has not failed)?"""
        return self._pool is not None

    def request(self, key: Hashable, tag: int, args: tuple[Any, ...], scene: Hashable = None) -> None:
        """Ask for the surface ``surface.draw(*args)``, unless ``key`` is the key of the
        last one asked for. Cheap, from any thread. ``scene`` tells the scene's worlds
        from another's: a map of another scene than the newest request's is obsolete
        (:data:`OBSOLETE_AFTER_S`)."""
        with self._lock:
            if key == self._key:
                return
            self._key, self._job, self._scene = key, (tag, args), scene
        self._wanted.set()

    def sent(self, tag: int, timeout: float = 0.0) -> float | None:
        """When (perf_counter s) a surface of ``tag`` or a later one was first handed
        over; waits up to ``timeout`` s for it."""

        def first() -> float | None:
            return next((t for g, t in self._sent if g >= tag), None)

        with self._lock:
            return self._done.wait_for(first, timeout) if timeout > 0 else first()

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the next surface to be handed over."""
        with self._lock:
            return self._done.wait(timeout)

    def close(self) -> None:
        """Stop the threads (they finish a computation or a hand-over under way) and the worker."""
        self._closed = True
        self._wanted.set()
        self._has_ready.set()
        for thread in (self._thread, self._hand):
            if thread.is_alive():
                thread.join(timeout=10)
        if self._pool is not None:
            self._pool.stop()

    def _loop(self) -> None:
        last = 0.0
        while not self._closed:
            self._wanted.wait()
            if self._closed:
                return
            wait = last + self._period - time.perf_counter()
            if wait > 0:  # at most one computation per period: the newest request wins
                time.sleep(wait)
            if self._closed:
                return
            self._wanted.clear()
            with self._lock:
                job, scene = self._job, self._scene
            if job is None:
                continue
            tag, args = job
            last = time.perf_counter()
            try:
                drawn = self._compute(args, scene)
            except _Obsolete:  # a newer scene's map is wanted: the loop takes it
                self._wanted.set()
                continue
            except Exception:  # a bad world must not end the thread
                log.exception("surface not rebuilt")
                continue
            with self._lock:
                self._ready = (tag, drawn)  # overtakes one not yet handed over
            self._has_ready.set()

    def _hand_over(self) -> None:
        while not self._closed:
            self._has_ready.wait()
            if self._closed:
                return
            with self._lock:
                self._has_ready.clear()
                ready, self._ready = self._ready, None
            if ready is None:
                continue
            tag, drawn = ready
            try:
                self._on_ready(tag, drawn)
            except Exception:  # a map that cannot be shown must not end the thread
                log.exception("surface not shown")
                continue
            with self._lock:
                self._sent.append((tag, time.perf_counter()))
                del self._sent[:-1000]
                self._done.notify_all()

    def _compute(self, args: tuple[Any, ...], scene: Hashable = None) -> surfaces.Drawn:
        worker = self._pool
        if worker is not None:
            started = time.perf_counter()

            def give_up() -> bool:  # polled while the worker draws
                waited = time.perf_counter() - started
                if waited > WORKER_TIMEOUT_S:
                    raise TimeoutError
                return waited > OBSOLETE_AFTER_S and self._scene != scene and not self._closed

            try:
                return worker.draw(args, self._solves(args), give_up)
            except _Obsolete:
                self._restart(worker)
                raise
            except (_WorkerGone, TimeoutError, OSError, EOFError) as e:
                log.warning("surface worker failed (%s); computing surfaces in the server", type(e).__name__)
                worker.stop()
                self._pool = None
        return surfaces.draw(*args)

    @staticmethod
    def _solves(args: tuple[Any, ...]) -> list:
        """The maps the map of ``args`` solves, solved here, where the flight solves the
        same (:func:`apf_viz.output.maps.solves_for`): the worker does not solve them again."""
        try:
            return surfaces.solves_for(*args[:3])
        except Exception:  # the worker solves them (and says what is wrong)
            log.debug("map solves not shared", exc_info=True)
            return []

    def _restart(self, worker: _Worker) -> None:
        """Stop ``worker`` (it draws an obsolete map) and start another."""
        worker.stop()
        self._pool = _Worker()
        self.restarts += 1


class _Obsolete(Exception):
    """The map being drawn is of a scene that is gone."""


class _WorkerGone(Exception):
    """The worker process ended (it was killed, or it crashed)."""


class _Worker:
    """The worker process, spawned and started now (not at the first request), and the
    pipe of its own that a map's work goes down and the map comes back up: the thread
    that asks waits on the pipe itself, with no executor's threads between (each a hand
    to wait for the interpreter lock while the runner rebuilds a flight)."""

    def __init__(self) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        try:
            self._shared: shared_memory.SharedMemory | None = shared_memory.SharedMemory(create=True, size=SHARED_BYTES)
        except OSError:  # no shared memory here (a small /dev/shm): the maps come down the pipe
            self._shared = None
        name = self._shared.name if self._shared is not None else None
        # Unlinked when the worker is stopped, or at the latest as the program exits
        # (a script that never stops its app leaves nothing in /dev/shm, and no warning).
        self._release = weakref.finalize(self, _release, self._shared)
        self.process = context.Process(target=_serve, args=(child, os.getpid(), name), name="apf-viz-maps",
                                       daemon=True)  # fmt: skip
        with _interrupts_ignored(), main_not_reimported():  # the worker needs only apf_viz.output.maps
            self.process.start()
        child.close()

    def draw(self, args: tuple[Any, ...], solves: list, give_up: Callable[[], bool]) -> surfaces.Drawn:
        """``surfaces.draw(*args, solves=solves)`` in the worker; raises :class:`_Obsolete`
        as soon as ``give_up()`` (polled every :data:`POLL_S`) says so, the worker's
        exception if the map failed, :class:`_WorkerGone` if the worker ended."""
        self._conn.send((args, solves))
        while not self._conn.poll(POLL_S):
            if not self.process.is_alive():
                raise _WorkerGone
            if give_up():
                raise _Obsolete
        ok, value = _unpacked(self._conn.recv_bytes(), self._shared)
        if not ok:
            raise value
        return value

    def stop(self) -> None:
        """Kill the worker (whatever it draws is not needed) and close its pipe."""
        with contextlib.suppress(OSError, AttributeError, ValueError):
            self.process.kill()
            self.process.join(timeout=5)
        self._conn.close()
        self._release()


def _release(shared: shared_memory.SharedMemory | None) -> None:
    """Close and unlink ``shared`` (once: a finalizer)."""
    if shared is not None:
        with contextlib.suppress(OSError, BufferError):
            shared.close()
            shared.unlink()


def _serve(conn: Any, parent: int, shared_name: str | None = None) -> None:
    """The worker's loop: a map's work from ``conn``, its map (or the exception that
    stopped it) back, until the server closes the pipe; the map's arrays through the
    shared memory ``shared_name`` (:func:`_packed`)."""
    _worker_starts(parent)
    shared = shared_memory.SharedMemory(name=shared_name) if shared_name is not None else None
    while True:
        _stay_awake(conn, AWAKE_S)
        try:
            args, solves = conn.recv()
        except (EOFError, OSError):  # the server is gone, or closed the pipe
            return
        try:
            reply: tuple[bool, Any] = (True, surfaces.draw(*args, solves=solves))
        except Exception as e:  # the server logs it, and draws the next map
            reply = (False, e)
        try:
            message = _packed(reply, shared)
        except (pickle.PicklingError, TypeError, AttributeError):  # an exception that does not pickle
            message = _packed((False, RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}")), None)
        conn.send_bytes(message)


SHARED_BYTES = 16 << 20
"""The shared memory through which a map's arrays come from the worker, bytes (a
101 x 101 map's are some 0.7 MB; a bigger map comes down the pipe). Through the pipe,
0.7 MB took 1.6 ms more than a few bytes; a copy out of shared memory takes 0.1 ms."""


def _packed(reply: Any, shared: shared_memory.SharedMemory | None) -> bytes:
    """``reply`` pickled for the pipe, its arrays' data (pickle protocol 5's out-of-band
    buffers) written into ``shared`` one after another when they fit, else sent along."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps(reply, protocol=5, buffer_callback=buffers.append)
    views = [b.raw() for b in buffers]
    if shared is None or sum(v.nbytes for v in views) > shared.size:  # the arrays' data down the pipe too
        return pickle.dumps((None, data, [bytes(v) for v in views]))
    buf, at = shared.buf, 0
    assert buf is not None
    for v in views:
        buf[at : at + v.nbytes] = v
        at += v.nbytes
    return pickle.dumps(([v.nbytes for v in views], data, None))


def _unpacked(message: bytes, shared: shared_memory.SharedMemory | None) -> Any:
    """What :func:`_packed` packed: each array's data copied out of ``shared`` (the
    worker writes the next map there)."""
    sizes, data, inline = pickle.loads(message)
    if sizes is None:
        return pickle.loads(data, buffers=inline)
    buf = shared.buf if shared is not None else None
    assert buf is not None
    buffers, at = [], 0
    for n in sizes:
        buffers.append(bytearray(buf[at : at + n]))
        at += n
    return pickle.loads(data, buffers=buffers)


def _stay_awake(conn: Any, seconds: float) -> None:
    """Return when ``conn`` has something to read or ``seconds`` have passed, polling
    and yielding the core meanwhile (:data:`AWAKE_S`): a process that yields runs only
    while no other process wants the core."""
    give_way = getattr(os, "sched_yield", None) or (lambda: time.sleep(0))
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline and not conn.poll(0):
        give_way()


def _worker_starts(parent: int) -> None:
    """In the worker, as it starts: Ctrl-C ignored (it reaches the whole process group;
    the server stops the worker), whichever thread of the server started it, and
    :func:`_watch_parent`."""
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _watch_parent(parent)


def _watch_parent(parent: int) -> None:
    """In the worker, as it starts: a daemon thread that ends the worker once its parent
    ``parent`` (the server's pid) is no longer its parent, which is when the server has
    died, by a signal it could not catch or otherwise. Polling the parent's pid serves
    on any POSIX system; the kernel's parent-death signal (``PR_SET_PDEATHSIG``) would
    fire when the *thread* that started the worker ends, which may be long before the
    server does."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(0)  # nothing to save: the worker holds no state of its own

    threading.Thread(target=watch, name="apf-viz-parent-watch", daemon=True).start()


@contextlib.contextmanager
def _interrupts_ignored():
    """SIGINT ignored meanwhile (in the main thread; elsewhere nothing changes): a
    process started now inherits that, so Ctrl-C (which reaches the whole process
    group) cannot interrupt it; the server stops it."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
