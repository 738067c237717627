"""One notification per load, and the toast viser's upload button shows told the outcome.

A scene picked or reloaded gets a notification of the app's own ("Loading scene", then
"Scene loaded" or "Scene not loaded" and why). An uploaded scene gets that story in the
toast viser's browser client already shows: it opens one while a file uploads and,
once the last byte has arrived, says "File uploaded successfully." before the app has
read the file; for a scene the app then refused, the user saw that beside "Scene not
loaded". The toast's id is ``"upload-"`` and the transfer's uuid, which the browser
sends when the transfer starts. :class:`UploadToasts` notes it, and the :class:`Notice`
of that upload rewrites that toast. viser has no public API for this: it listens for
the transfer's start message and updates the notification through the client's
connection (names checked against viser 1.1.1, which pyproject pins below 1.2; the
browser tests hold them).
"""

from __future__ import annotations

import threading
import warnings
from typing import Any, Literal

from viser import _messages

RESEND_S = 0.5
"""What an upload's toast says is sent again after this long, s: the browser sets its
own text when it handles the last part's acknowledgement, which can come after the
app's message."""


class Notice:
    """One notification that tells ``client`` (a viser client, or ``None``: nobody to
    tell) the stages of one load, each replacing the last: the toast ``toast`` (an
    upload's, by id) if given, else one the app opens on the first :meth:`show`."""

    def __init__(self, client: Any, toast: str | None = None):
        self._client = client
        self._toast = toast
        self._handle: Any = None
        self._lock = threading.Lock()
        self._props: _messages.NotificationProps | None = None

    def show(self, title: str, body: str, *, color: Literal["red"] | None = None, loading: bool = False,
             seconds: float | None = None) -> None:  # fmt: skip
        """Say ``title`` and ``body`` (``color``: "red" for a refusal); a ``loading``
        notice has a spinner and no close button; it closes after ``seconds`` if given."""
        if self._client is None:
            return
        if self._toast is None:
            h = self._handle
            if h is None:
                self._handle = self._client.add_notification(
                    title, body, loading=loading, with_close_button=not loading, auto_close_seconds=seconds, color=color
                )
                return
            h.title, h.body, h.color = title, body, color
            h.loading, h.with_close_button, h.auto_close_seconds = loading, not loading, seconds
            return
        props = _messages.NotificationProps(title=title, body=body, loading=loading, with_close_button=not loading,
                                            auto_close_seconds=seconds, color=color or "green")  # fmt: skip
        with self._lock:
            self._props = props
        self._send(props)
        timer = threading.Timer(RESEND_S, self._send, (props,))
        timer.daemon = True
        timer.start()

    def _send(self, props: _messages.NotificationProps) -> None:
        assert self._toast is not None
        with self._lock:
            if props is not self._props:
                return  # something newer was said
        with warnings.catch_warnings():  # the tab may have closed meanwhile: nothing to tell
            warnings.simplefilter("ignore")
            self._client._websock_connection.queue_message(_messages.NotificationUpdateMessage(self._toast, props))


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
        """The notice of ``client``'s last upload: in its toast (a new notification if
        it has none)."""
        if client is None:
            return Notice(None)
        with self._lock:
            toast = self._last.pop(client.client_id, None)
        return Notice(client, toast)
