"""One notification per scene load, and the toast viser's upload button shows put away.

A load (a scene picked, reloaded or uploaded) gets one notification of the app's own:
"Loading scene", then "Scene loaded" or "Scene not loaded" and why. For an upload,
viser 1.1's browser client shows a toast of its own while the file uploads and, once
the last byte has arrived, says "File uploaded successfully." before the app has read
the file; for a scene the app then refused, the user saw that beside "Scene not
loaded". The toast's id is ``"upload-"`` and the transfer's uuid, which the browser
sends when the transfer starts: :class:`UploadToasts` notes it, and the :class:`Notice`
of that upload hides that toast when it first speaks. (Rewriting the toast's text
instead lost a race on a slow machine: the browser sets its own text when it renders
the last part's acknowledgement, which can come after the app's message, and closes
it by itself a few seconds later, the app's last word with it; a toast hidden stays
hidden, as the client's update of an id it no longer has does nothing.) viser has no
public API for this: it listens for the transfer's start message and sends the removal
through the client's connection (names checked against viser 1.1.1, which pyproject
pins below 1.2; the browser tests hold them).
"""

from __future__ import annotations

import threading
import warnings
from typing import Any, Literal

from viser import _messages

HIDE_AGAIN_S = 1.0
"""The upload's toast is hidden again after this long, s, in case the browser had not
shown it yet when the first removal came."""


class Notice:
    """One notification that tells ``client`` (a viser client, or ``None``: nobody to
    tell) the stages of one load, each replacing the last; ``toast``, an upload's toast
    (by id), is hidden when it first speaks."""

    def __init__(self, client: Any, toast: str | None = None):
        self._client = client
        self._toast = toast
        self._handle: Any = None

    def show(self, title: str, body: str, *, color: Literal["red"] | None = None, loading: bool = False,
             seconds: float | None = None) -> None:  # fmt: skip
        """Say ``title`` and ``body`` (``color``: "red" for a refusal); a ``loading``
        notice has a spinner and no close button; it closes after ``seconds`` if given."""
        if self._client is None:
            return
        if self._toast is not None:
            self._hide(self._toast)
            timer = threading.Timer(HIDE_AGAIN_S, self._hide, (self._toast,))
            timer.daemon = True
            timer.start()
            self._toast = None
        h = self._handle
        if h is None:
            self._handle = self._client.add_notification(
                title, body, loading=loading, with_close_button=not loading, auto_close_seconds=seconds, color=color
            )
            return
        h.title, h.body, h.color = title, body, color
        h.loading, h.with_close_button, h.auto_close_seconds = loading, not loading, seconds

    def _hide(self, toast: str) -> None:
        with warnings.catch_warnings():  # the tab may have closed meanwhile: nothing to hide
            warnings.simplefilter("ignore")
            self._client._websock_connection.queue_message(_messages.RemoveNotificationMessage(toast))


class UploadToasts:
    """The upload toast of each client, by the client's id."""

    def __init__(self, server: Any):
        self._lock = threading.Lock()
        self._last: dict[int, str] = {}
        server._websock_server.register_handler(_messages.FileTransferStartUpload, self._started)

    def _started(self, client_id: int, message: _messages.FileTransferStartUpload) -> None:
        with self._lock:
            self._last[client_id] = f"upload-{message.transfer_uuid}"

    def notice(self, client: Any) -> Notice:
        """The notice of ``client``'s last upload (its toast put away)."""
        if client is None:
            return Notice(None)
        with self._lock:
            toast = self._last.pop(client.client_id, None)
        return Notice(client, toast)
