"""What the view shows and what is selected: one small state object behind one lock.

The GUI's callbacks (viser's thread pool) change it; the frame thread and the surface
requests read it. :class:`ViewOptions` is an immutable value, so a reader takes one
consistent set of options per frame; :attr:`ViewState.version` increases with every
change, which is how the frame loop knows to draw again.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Any

ARROW_KINDS: tuple[str, ...] = ("attraction", "repulsion", "virtual", "navigation", "total")
"""The force arrows, in the legend's order (``navigation``: the pull of ``harmonic``'s
field, or of ``escape``'s map while it escapes, in place of attraction and repulsion)."""


@dataclass(frozen=True)
class ViewOptions:
    """What the view shows, and at what scale."""

    arrows: frozenset[str] = frozenset(ARROW_KINDS)
    """The force arrows shown (:data:`ARROW_KINDS`)."""
    arrow_scale: float = 2.0
    """Arrow length per newton, m/N."""
    arrow_cap: float = 20.0
    """Longest arrow, m."""
    vehicle_scale: float = 6.0
    """The quadrotor is drawn this many times its size (it is 1 m across in a 100 m world)."""
    surface: bool = True
    """Draw the potential map (its form below)."""
    relief: bool = False
    """The potential as a 3D surface below the ground, instead of a heat map on it."""
    heat: bool = True
    """Colour the ground by the potential (else plain, for the basins and contours alone)."""
    contours: bool = True
    """Contour lines of the potential."""
    basins: bool = True
    """Tint the starts that end in a local minimum (there is nothing to tint without one)."""
    field_arrows: bool = False
    """A sparse grid of arrows along the field's force."""
    surface_depth: float = 20.0
    """Height span of the 3D surface, m (drawn below the ground)."""
    surface_resolution: int = 101
    """Grid points along each side of the bounds."""
    sensing: bool = True
    """Draw the circle of the sensing range."""
    trails: bool = True
    """Draw the trails."""


class ViewState:
    """The view options and the selected obstacle, shared by threads."""

    def __init__(self, options: ViewOptions | None = None):
        self._lock = threading.Lock()
        self._options = options or ViewOptions()
        self._selected: int | None = None
        self._version = 0

    @property
    def options(self) -> ViewOptions:
        with self._lock:
            return self._options

    @property
    def selected(self) -> int | None:
        """The id of the selected obstacle, if any."""
        with self._lock:
            return self._selected

    @property
    def version(self) -> int:
        """Increases with every change of the options or the selection."""
        with self._lock:
            return self._version

    def update(self, **changes: Any) -> None:
        """Change options by name (``update(surface=False)``)."""
        with self._lock:
            new = dataclasses.replace(self._options, **changes)
            if new != self._options:
                self._options = new
                self._version += 1

    def show_arrow(self, kind: str, on: bool) -> None:
        """Show or hide the arrow ``kind``."""
        with self._lock:
            arrows = self._options.arrows | {kind} if on else self._options.arrows - {kind}
            if arrows != self._options.arrows:
                self._options = dataclasses.replace(self._options, arrows=frozenset(arrows))
                self._version += 1

    def select(self, oid: int | None) -> None:
        """Select obstacle ``oid`` (``None``: nothing)."""
        with self._lock:
            if oid != self._selected:
                self._selected = oid
                self._version += 1
