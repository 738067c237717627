"""Navigation maps solved on a thread of their own, for a world edited while it flies."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Hashable

import numpy as np

from apf_viz.planning import navigation as nav

log = logging.getLogger(__name__)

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
