"""The frame pacer's rules, against a stand-in for viser's server (no browser): a frame
waits for every browser connected when the last was sent, for at most WAIT_S. The
browser tests hold the same against viser's real client."""

from __future__ import annotations

from types import SimpleNamespace

from viser import _messages

from apf_viz.app.pacing import REQUEST_ID, WAIT_S, Pacer


class FakeServer:
    def __init__(self, clients: list[int]):
        self.clients = clients
        self.queued: list = []
        self.handlers: dict = {}
        self._websock_server = SimpleNamespace(
            register_handler=lambda cls, cb: self.handlers.setdefault(cls, []).append(cb),
            queue_message=self.queued.append,
        )

    def get_clients(self) -> dict[int, object]:
        return {k: object() for k in self.clients}

    def answer(self, client_id: int, request_uuid: str = REQUEST_ID) -> None:
        message = _messages.LocalStorageGetItemResponseMessage(value=None, error=None, request_uuid=request_uuid)
        for cb in self.handlers[_messages.LocalStorageGetItemResponseMessage]:
            cb(client_id, message)


def test_a_frame_waits_for_every_browser_to_apply_the_last():
    now = [0.0]
    server = FakeServer([1, 2])
    pacer = Pacer(server, clock=lambda: now[0])
    assert pacer.ready()  # nothing sent yet
    pacer.sent()
    assert len(server.queued) == 1
    request = server.queued[0]
    assert isinstance(request, _messages.LocalStorageGetItemRequestMessage) and request.request_uuid == REQUEST_ID
    assert not pacer.ready()
    server.answer(1)
    assert not pacer.ready()  # browser 2 has not applied it
    server.answer(2, request_uuid="someone-else")  # another read's answer counts for nothing
    assert not pacer.ready()
    server.answer(2)
    assert pacer.ready() and pacer.answers == 2 and pacer.waits == 0
    # A browser that connects after a frame is not waited for until the next frame.
    pacer.sent()
    server.clients.append(3)
    server.answer(1)
    server.answer(2)
    assert pacer.ready()
    pacer.sent()
    server.answer(1)
    server.answer(2)
    assert not pacer.ready()  # 3 is asked now
    pacer.forget(3)  # and leaves
    assert pacer.ready()


def test_a_browser_that_does_not_answer_holds_the_frames_back_for_wait_s_at_most():
    now = [0.0]
    server = FakeServer([1])
    pacer = Pacer(server, clock=lambda: now[0])
    pacer.sent()
    now[0] = WAIT_S * 0.99
    assert not pacer.ready()
    now[0] = WAIT_S
    assert pacer.ready() and pacer.waits == 1
    assert pacer.ready() and pacer.waits == 1  # counted once


def test_no_browser_no_wait_and_no_request():
    server = FakeServer([])
    pacer = Pacer(server)
    pacer.sent()
    assert pacer.ready() and not server.queued


def test_wait_returns_when_the_last_browser_answers_not_at_its_timeout():
    import threading
    import time

    server = FakeServer([1, 2])
    pacer = Pacer(server)
    pacer.sent()
    threading.Timer(0.05, server.answer, args=(1,)).start()
    threading.Timer(0.1, server.answer, args=(2,)).start()
    t0 = time.monotonic()
    pacer.wait(30.0)
    assert time.monotonic() - t0 < 10.0 and pacer.ready()
    pacer.wait(30.0)  # nothing waited for: at once
    assert time.monotonic() - t0 < 10.0
