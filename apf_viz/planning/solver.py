"""Navigation maps solved on a thread of their own, for a world edited while it flies."""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

from apf_viz.planning import navigation as nav
from apf_viz.processes import main_not_reimported

log = logging.getLogger(__name__)

POLL_S = 0.02
"""How often a solve waited for on the caller's thread checks that its flight was not abandoned, s."""
APART_NODES = 250_000
"""A map of at least this many nodes (250 m x 250 m at 0.5 m: seconds of a sparse
solve) is solved in a process of its own (:meth:`MapSolver.run`), which is killed if
its flight is abandoned: a sparse solve cannot be stopped midway, and one left running
on a thread of the server takes a core, and ends the server with a segmentation fault
if it is still running when the server exits."""
ABANDONED_NICE = 19
"""The priority (Linux nice value) a thread solving an abandoned flight's map is lowered
to: the sparse solver cannot be stopped midway, so it runs on, but only on what CPU the
rest leaves (a 901 x 901 map took 18 s of a core of two from the world loaded after it)."""

Solved = tuple[Hashable, nav.NavGrid, np.ndarray, np.ndarray, int]
"""A navigation map: its key, its grid, its field, its room (each node's distance to
the nearest blocked node, m) and how many obstacles it knew."""
Solve = Callable[[], tuple[nav.NavGrid, np.ndarray, np.ndarray, int]]
"""What solves a map: its grid, its field, its room and how many obstacles it knows."""


class Abandoned(Exception):
    """The flight a :class:`MapSolver` serves was abandoned (a scene loaded in its place):
    no map of it is wanted any more, and the control period that asked for one is not
    finished (the flight is dropped, not flown on)."""


class MapSolver:
    """Solves navigation maps on a thread of its own, for a world edited while it flies
    (the app: an obstacle dragged across a harmonic vehicle's map made the flight, and
    the map sent to the browser, wait 0.4 s for each sparse solve).

    A guide made after an edit flies the map its *lineage* (its kind of field on these
    bounds at this spacing) had before the edit while the new one is solved here; it
    takes the new one at its first step after the solve. A request replaces the one of
    its lineage not yet begun (a drag: the newest world wins). A lineage's first map is
    solved where it is asked for, as without a solver, so a flight that is not edited
    flies exactly as it does headless; it is computed on a thread of its own all the
    same, and waited for (:meth:`solve_here`), so that the flight can be abandoned
    meanwhile (:meth:`abandon`: a scene loaded in its place does not wait for the old
    world's map, 18 s for 2,000 obstacles over 450 m x 450 m); a big map is solved in a
    process of its own (:meth:`run`), killed when its flight is abandoned.
    """

    def __init__(self) -> None:
        self._lock = threading.Condition()
        self._wanted: dict[Hashable, tuple[Hashable, Solve]] = {}
        self._solved: dict[Hashable, Solved] = {}
        self._busy = False
        self._abandoned = threading.Event()
        self._solving: set[int] = set()
        """The native ids of the threads solving a map now."""

    @property
    def abandoned(self) -> bool:
        """Was the flight it serves abandoned (:meth:`abandon`)?"""
        return self._abandoned.is_set()

    def abandon(self) -> None:
        """No map is wanted any more (from any thread): the requests not begun are
        dropped; a big map being solved (:meth:`run`, in a process of its own) is
        killed, and a small one (a fraction of a second) is dropped when it is done, its
        thread lowered to :data:`ABANDONED_NICE` meanwhile; a solve waited for
        (:meth:`solve_here`) raises :class:`Abandoned` within :data:`POLL_S`."""
        self._abandoned.set()
        with self._lock:
            self._wanted.clear()
            self._lock.notify_all()
            for tid in self._solving:
                _lower(tid)

    def solve_here(self, solve: Solve) -> tuple[nav.NavGrid, np.ndarray, np.ndarray, int]:
        """``solve()``, waited for on the caller's thread (the same map, to the bit, as if
        solved there), but computed on a thread of its own, so that :meth:`abandon`
        ends the wait: then this raises :class:`Abandoned`."""
        if self._abandoned.is_set():
            raise Abandoned
        out: list[Any] = []
        done = threading.Event()

        def run() -> None:
            try:
                with self._solving_here():
                    out.append(solve())
            except BaseException as e:  # handed to the waiting thread
                out.append(e)
            finally:
                done.set()

        threading.Thread(target=run, name="apf-viz-nav-solve", daemon=True).start()
        while not done.wait(POLL_S):
            if self._abandoned.is_set():
                raise Abandoned
        if isinstance(out[0], BaseException):
            raise out[0]
        return out[0]

    def run(self, job: Callable[[], Any], nodes: int) -> Any:
        """``job()`` (a map's solve, ``nodes`` nodes): here, or, from :data:`APART_NODES`
        nodes, in a spawned process of its own (``job`` must then pickle: a
        ``functools.partial`` of plain functions), waited for here and killed if the
        flight is abandoned meanwhile (then this raises :class:`Abandoned`). The same
        map to the bit either way: the same code on the same inputs."""
        if self._abandoned.is_set():
            raise Abandoned
        if nodes < APART_NODES:
            return job()
        ctx = multiprocessing.get_context("spawn")
        receive, send = ctx.Pipe(duplex=False)
        with main_not_reimported():  # a user's script without a main guard is not run again
            process = ctx.Process(target=_run_apart, args=(job, send), name="apf-viz-nav-solve", daemon=True)
            process.start()
        send.close()
        try:
            while not receive.poll(POLL_S):
                if self._abandoned.is_set():
                    process.kill()
                    raise Abandoned
                if not process.is_alive() and not receive.poll(0):
                    raise RuntimeError(f"the navigation map's process ended (exit code {process.exitcode})")
            out = receive.recv()
        finally:
            receive.close()
            process.join(timeout=5.0)
        if isinstance(out, BaseException):
            raise out
        return out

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
        if self._abandoned.is_set():
            return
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

    @contextlib.contextmanager
    def _solving_here(self):
        """Meanwhile this thread is one that :meth:`abandon` lowers (it is, at once, if
        the flight was abandoned already)."""
        tid = threading.get_native_id()
        with self._lock:
            self._solving.add(tid)
            if self._abandoned.is_set():
                _lower(tid)
        try:
            yield
        finally:
            with self._lock:
                self._solving.discard(tid)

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
                with self._solving_here():
                    grid, field, room, known = solve()
            except Abandoned:
                continue
            except Exception:  # a map that cannot be solved leaves the vehicle on its last one
                log.exception("navigation map not solved")
                continue
            with self._lock:
                if not self._abandoned.is_set():
                    self._solved[lineage] = (key, grid, field, room, known)


def _lower(tid: int) -> None:
    """Lower the thread ``tid`` of this process to :data:`ABANDONED_NICE` (Linux keeps a
    nice value per thread; elsewhere, or if refused, nothing changes)."""
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, tid, ABANDONED_NICE)


def _run_apart(job: Callable[[], Any], send: Any) -> None:
    """In the process :meth:`MapSolver.run` spawned: ``job()`` sent back (or what it
    raised). Ctrl-C, which reaches the whole process group, is the server's to handle."""
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        out = job()
    except Exception as e:
        out = e
    with contextlib.suppress(OSError):
        send.send(out)
        send.close()
