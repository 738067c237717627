"""How a vehicle ended, in words: the same words in the app's status and on ``apf-viz run``.

A trapped vehicle is reported where it is, and the minimum where it is. The stall test
(README, "Outcomes, stalls and saddles"; :meth:`apf_viz.flight.simulation.Simulation._classify_stall`)
ends a run once the vehicle has stayed within ``stall_radius`` (3 m) of a point for
``stall_time`` (5 s) with a small mean force, so it ends while the vehicle still swings
through its minimum at up to about 1 m/s, tens of centimetres or metres from it; the
run's ``local_minimum`` event holds the minimum the test's descent of the potential
found (a ``limit_cycle`` event the centre of the orbit). The two agree when the vehicle
is within :data:`AGREE_M` of the minimum and slower than :data:`STALL_SPEED`: it is
*stuck* there. Otherwise the words say both and join them: it *stalled* where it is,
so far from the minimum it is settling into, and how fast it still moves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from apf_viz.flight.simulation import Event

STALL_SPEED = 0.1
"""m/s: a trapped vehicle is called stuck only below this horizontal speed (the
paper's trapped vehicles end their runs at 0.13-1.3 m/s: settling, not stuck)."""
AGREE_M = 0.5
"""m: a trapped vehicle this near the minimum is in it (the descent's grid is 0.25 m)."""
TRAPS = ("local_minimum", "limit_cycle")
"""The events that end a run as ``local_minimum``."""


def trap(events: Sequence[Event]) -> Event | None:
    """The last event of ``events`` that trapped the vehicle (an edit may follow it)."""
    return next((e for e in reversed(events) if e.kind in TRAPS), None)


def _at(p: Sequence[float], digits: int) -> str:
    return f"({p[0]:.{digits}f}, {p[1]:.{digits}f})"


def stuck(xy: Sequence[float], speed: float, events: Sequence[Event]) -> bool:
    """Is a vehicle at ``xy``, m, moving at ``speed``, m/s, that ended with ``events``
    stuck in its minimum (within :data:`AGREE_M` of it, slower than :data:`STALL_SPEED`)?"""
    e = trap(events)
    if e is None or e.kind != "local_minimum":
        return False
    return math.hypot(xy[0] - e.position[0], xy[1] - e.position[1]) <= AGREE_M and speed < STALL_SPEED


def trapped(xy: Sequence[float], speed: float, events: Sequence[Event], digits: int = 1) -> str:
    """A trapped vehicle at ``xy``, m, moving at ``speed``, m/s, in words, positions to
    ``digits`` decimals: "stuck in a local minimum at (48.0, 39.1)", or "stalled at
    (51.5, 39.2), 3.5 m from the minimum at (48.0, 39.1) it is settling into, still
    moving at 0.62 m/s", or "trapped in a limit cycle round (50.0, 17.7)"."""
    e = trap(events)
    if e is None:  # not expected: every trap has its event
        return f"stuck at {_at(xy, digits)}"
    if e.kind == "limit_cycle":
        return f"trapped in a limit cycle round {_at(e.position, digits)}"
    if stuck(xy, speed, events):
        return f"stuck in a local minimum at {_at(e.position, digits)}"
    gap = math.hypot(xy[0] - e.position[0], xy[1] - e.position[1])
    text = (f"stalled at {_at(xy, digits)}, {gap:.{digits}f} m from the minimum at {_at(e.position, digits)}"
            " it is settling into")  # fmt: skip
    return text + (f", still moving at {speed:.2f} m/s" if speed >= STALL_SPEED else "")


def label(xy: Sequence[float], speed: float, events: Sequence[Event]) -> str:
    """A trapped vehicle's outcome in a few words, for its label on the canvas."""
    e = trap(events)
    if e is not None and e.kind == "limit_cycle":
        return "trapped in a limit cycle"
    return "stuck in a local minimum" if stuck(xy, speed, events) else "settling into a local minimum"
