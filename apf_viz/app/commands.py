"""What a GUI event asks of the runner: small frozen dataclasses, applied in order.

GUI callbacks (viser runs them in a thread pool, concurrently and out of order) build
one of these and hand it to :meth:`apf_viz.app.runner.Runner.submit`; the runner thread
applies each in turn (one ``match`` over these types). A command that cannot be
applied changes nothing and is reported to its ``reply``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from apf_viz.worlds.scene import Scene

Reply = Callable[[str, str], None]
"""Where a rejected command is reported: ``reply(title, message)``."""


def reply_to(client: Any) -> Reply | None:
    """A command's reply that shows a rejection to ``client`` (a viser client, or
    ``None``: nobody to tell) as a red notification."""
    if client is None:
        return None

    def reply(title: str, message: str) -> None:
        client.add_notification(title, message, color="red", auto_close_seconds=8.0)

    return reply


@dataclass(frozen=True)
class Command:
    """Something the user asked for; applied by the runner thread, in order."""

    reply: Reply | None = field(default=None, kw_only=True, compare=False)
    """Told if the command is rejected (a notification to the client that sent it)."""
    issued: float = field(default_factory=time.time, kw_only=True, compare=False, repr=False)
    """When it was made, Unix s: for a GUI event, when its callback ran on the server
    (what the app's own latency is timed from)."""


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
    gesture: int | None = field(default=None, kw_only=True)
    """The drag this move belongs to: the moves of one drag are one step to undo."""
    radius: float | None = field(default=None, kw_only=True)
    """A new radius, m (None: as it is)."""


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
    gesture: int | None = field(default=None, kw_only=True)
    """The drag this move belongs to (see :class:`MoveObstacle`)."""


@dataclass(frozen=True)
class Undo(Command):
    """Go back to the world before the last edit (an obstacle added, moved or deleted,
    the start or the goal moved, a gain changed); the vehicles fly on from where they
    are, or from the start if the start moved."""


@dataclass(frozen=True)
class Redo(Command):
    """Make again the edit the last :class:`Undo` took back."""


@dataclass(frozen=True)
class Call(Command):
    """Run ``fn(runner)`` on the runner thread (exports read a consistent world); the
    runner puts the result, or the exception raised, in ``result`` and sets ``done``.

    Whoever takes ``claim`` first decides: the runner, to run ``fn``, or the caller, who
    gave up waiting for it to start, so that it never runs (a load that the caller has
    reported as not done must not happen later)."""

    fn: Callable[[Any], Any] = field(default=lambda r: None)
    """Called with the :class:`~apf_viz.app.runner.Runner`."""
    done: threading.Event = field(default_factory=threading.Event, compare=False)
    result: list = field(default_factory=list, compare=False)
    claim: threading.Lock = field(default_factory=threading.Lock, compare=False)
