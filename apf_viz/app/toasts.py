"""The toast viser's upload button shows, told what became of the file.

viser 1.1's browser client shows a toast of its own while a file uploads and, once the
last byte has arrived, says "File uploaded successfully." before the app has read the
file; for a scene the app then refuses, the user saw that beside "Scene not loaded".
The toast's id is ``"upload-"`` and the transfer's uuid, which the browser sends when
the transfer starts. :class:`UploadToasts` notes it and rewrites that toast with the
app's outcome, so one toast tells the story ("Scene loaded" or "Scene not loaded" and
why). viser has no public API for this: it listens for the transfer's start message
and updates the notification through the client's connection (names checked against
viser 1.1.1, which pyproject pins below 1.2; the browser tests hold them).
"""

from __future__ import annotations

import threading
import warnings
from typing import Any

from viser import _messages

RESEND_S = 0.5
"""The outcome is sent again after this long, s: the browser sets its own text when it
handles the last part's acknowledgement, which can come after the app's message."""


class UploadToasts:
    """The upload toast of each client, by the client's id."""

    def __init__(self, server: Any):
        self._lock = threading.Lock()
        self._last: dict[int, str] = {}
        server._websock_server.register_handler(_messages.FileTransferStartUpload, self._started)

    def _started(self, client_id: int, message: _messages.FileTransferStartUpload) -> None:
        with self._lock:
            self._last[client_id] = f"upload-{message.transfer_uuid}"

    def tell(self, client: Any, title: str, body: str, *, error: bool, seconds: float = 8.0) -> None:
        """Show ``title`` and ``body`` to ``client`` in place of its last upload toast (a
        new notification if it has none): red if ``error``."""
        if client is None:
            return
        with self._lock:
            toast = self._last.pop(client.client_id, None)
        color = "red" if error else "green"
        if toast is None:
            client.add_notification(title, body, color=color, auto_close_seconds=seconds)
            return
        props = _messages.NotificationProps(title=title, body=body, loading=False, with_close_button=True,
                                            auto_close_seconds=seconds, color=color)  # fmt: skip

        def send() -> None:
            with warnings.catch_warnings():  # the tab may have closed meanwhile: nothing to tell
                warnings.simplefilter("ignore")
                client._websock_connection.queue_message(_messages.NotificationUpdateMessage(toast, props))

        send()
        timer = threading.Timer(RESEND_S, send)
        timer.daemon = True
        timer.start()
