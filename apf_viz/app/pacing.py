"""Frames no faster than the browsers apply them.

The app draws a frame whenever the flight has moved, up to 60 times a second, and
viser sends each one to every browser at once. A browser that renders without a GPU
shows two or three frames a second; it then applies the messages of twenty frames or
more before each one it draws (1,000 messages a frame in compare mode), which doubled
its frame time, and anything the user asked for (a screenshot, the map of a move)
waited behind that queue.

:class:`Pacer` asks each browser, after a frame, to say when it has reached it: the
frame's messages are followed by a read of the browser's local storage, which viser's
client answers when its render loop applies the messages in front of it. The next
frame is drawn when every browser has answered, or when :data:`WAIT_S` have passed
(a tab that does not answer holds the others back no longer than that). A browser
that keeps up answers within one of its frames, and is sent every frame the app draws.

viser 1.1 has no public API for a message the whole audience receives in order with
the scene's: the read goes through the server's broadcast buffer, and its answer
comes to a handler of the server's websocket (names checked against viser 1.1.1,
which pyproject pins below 1.2; a browser test holds them). The request's id is
always the same, so the buffer keeps only the newest read (a browser that connects
later is asked once, and answers once).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from viser import _messages

WAIT_S = 2.0
"""The longest a frame waits for a browser to apply the one before, s: a tab whose
renderer has stopped (or is busy for seconds) slows the others to one frame in this
long, not to none."""
REQUEST_ID = "apf-viz-frame"
"""The id of every frame's read (constant: the buffer keeps one)."""


class Pacer:
    """Whether the next frame may be drawn: every browser that was connected at the last
    frame has applied it, or :data:`WAIT_S` have passed since.

    Args:
        server: the app's viser server.
        clock: a monotonic clock, s.
    """

    def __init__(self, server: Any, clock: Callable[[], float] = time.monotonic):
        self._server = server
        self._clock = clock
        self._lock = threading.Lock()
        self._waiting: set[int] = set()  # browsers that have not yet applied the last frame
        self._since = -float("inf")  # when the last frame was sent
        self._answered_all = threading.Event()  # set when no browser is waited for
        self._answered_all.set()
        self.answers = 0
        """Answers received since the start (a browser's frame applied)."""
        self.waits = 0
        """Frames sent after :data:`WAIT_S` without every answer."""
        server._websock_server.register_handler(_messages.LocalStorageGetItemResponseMessage, self._answered)

    def ready(self) -> bool:
        """True when the next frame may be drawn."""
        with self._lock:
            if not self._waiting:
                return True
            if self._clock() - self._since >= WAIT_S:
                self.waits += 1
                self._waiting.clear()
                self._answered_all.set()
                return True
            return False

    def wait(self, timeout: float) -> None:
        """Block until every browser has answered, or for ``timeout`` s at most: the frame
        loop draws as soon as the last answer comes, not at its next tick (waiting for
        the tick as well could halve the frames of a browser that keeps up)."""
        self._answered_all.wait(timeout)

    def sent(self) -> None:
        """A frame has been drawn: ask every browser connected now to say when it has
        applied it (after the frame's messages, in the same buffer)."""
        clients = set(self._server.get_clients())
        with self._lock:
            self._waiting = clients
            self._since = self._clock()
            if clients:
                self._answered_all.clear()
        if clients:
            request = _messages.LocalStorageGetItemRequestMessage(key=REQUEST_ID, request_uuid=REQUEST_ID)
            self._server._websock_server.queue_message(request)

    def forget(self, client_id: int) -> None:
        """A browser has gone: no frame waits for it."""
        with self._lock:
            self._waiting.discard(client_id)
            if not self._waiting:
                self._answered_all.set()

    def _answered(self, client_id: int, message: Any) -> None:
        if message.request_uuid != REQUEST_ID:
            return  # someone else's read
        with self._lock:
            self.answers += 1
            self._waiting.discard(client_id)
            if not self._waiting:
                self._answered_all.set()
