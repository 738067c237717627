"""The surface service follows the hand: while a map is drawn, the requests that come
are not queued; the newest one wins, and the overtaken ones are never drawn."""

from __future__ import annotations

import threading
import time

import pytest
from helpers import wait_for

from apf_viz.app import surface_service
from apf_viz.app.surface_service import SurfaceService

DRAW_S = 0.2
"""How long the stand-in map takes to draw, s."""


def test_a_drag_draws_the_newest_world_and_drops_the_overtaken_ones(monkeypatch):
    drawn: list[tuple[int, float]] = []
    """Each map drawn: its world and when its drawing began (perf_counter s)."""
    asked: list[tuple[int, float]] = []
    """Each world asked for and when (after the request)."""
    shown: list[int] = []
    lock = threading.Lock()

    def draw(tag: int) -> str:  # a map that takes DRAW_S to draw: the world of ``tag``
        began = time.perf_counter()
        time.sleep(DRAW_S)
        with lock:
            drawn.append((tag, began))
        return f"map {tag}"

    monkeypatch.setattr(surface_service.surfaces, "draw", draw)
    service = SurfaceService(lambda tag, map_: shown.append(tag), worker=False)
    try:
        t0 = time.perf_counter()
        for tag in range(1, 21):  # a drag at 20 Hz for 1 s: 20 worlds, each drawn in 0.2 s
            service.request(("world", tag), tag, (tag,))
            asked.append((tag, time.perf_counter()))
            time.sleep(0.05)
        dragged = time.perf_counter() - t0
        assert service.sent(20, timeout=5.0) is not None, "the newest world's map was not sent"
        time.sleep(2 * DRAW_S)  # nothing more comes
    finally:
        service.close()
    tags = [t for t, _ in drawn]
    assert tags[-1] == 20 and shown[-1] == 20
    assert tags == sorted(tags) and len(set(tags)) == len(tags), tags  # never an older world, none twice
    # One map under way at a time, each of the newest world asked for when it began:
    # not a queue of every world (20 maps, 4 s).
    assert len(tags) <= dragged / DRAW_S + 2, tags
    for tag, began in drawn:
        newest = max(t for t, at in asked if at <= began - 0.03) if asked[0][1] <= began - 0.03 else tag
        assert tag >= newest, f"drew world {tag} when world {newest} had been asked for"
    assert shown == sorted(shown) and set(shown) <= set(tags)


def test_a_request_for_the_map_asked_for_last_is_not_drawn_again(monkeypatch):
    drawn: list[int] = []
    monkeypatch.setattr(surface_service.surfaces, "draw", lambda tag: drawn.append(tag) or f"map {tag}")
    service = SurfaceService(lambda tag, map_: None, worker=False)
    try:
        service.request(("world", 1), 1, (1,))
        assert service.sent(1, timeout=5.0) is not None
        service.request(("world", 1), 1, (1,))  # the same world again (a frame drawn meanwhile)
        time.sleep(0.2)
    finally:
        service.close()
    assert drawn == [1]


@pytest.mark.slow
def test_the_map_of_a_scene_loaded_over_a_big_one_does_not_wait_for_the_big_ones():
    from studies.soak import big_scene

    from apf_viz.output.maps import MapOptions
    from apf_viz.planning import choose_planner, get_planner
    from apf_viz.worlds import scene as sc

    big = sc.from_bytes(big_scene(2000, 450.0), "big.toml")
    fig7 = sc.load("paper_fig7")
    shown: list[int] = []
    service = SurfaceService(lambda tag, drawn: shown.append(tag), worker=True)
    options = MapOptions(glb=False)
    try:
        service.request("warm", 0, (fig7, choose_planner(None, fig7.planner), None, options), scene=0)
        assert service.sent(0, timeout=60.0) is not None  # the worker's loops compiled (or read from numba's cache)
        # The map of a planner that solves a map of its own, over 901 x 901 nodes: about
        # 20 s of the worker's.
        service.request("big", 1, (big, get_planner("harmonic"), None, options), scene=1)
        time.sleep(1.5)
        t0 = time.perf_counter()
        service.request("fig7", 2, (fig7, choose_planner(None, fig7.planner), None, options), scene=2)
        sent = service.sent(2, timeout=30.0)
        assert sent is not None, "paper_fig7's map was not sent within 30 s"
        took = sent - t0
    finally:
        service.close()
    assert service.restarts == 1 and shown == [0, 2], (service.restarts, shown)
    assert took < 6.0, f"paper_fig7's map took {took:.1f} s"


def test_an_edits_map_is_asked_for_before_the_flight_is_rebuilt_and_never_an_older_one_after(tmp_path):
    """The map depends on the world alone: it is asked for as soon as an edit makes the
    world, while the runner rebuilds the flight (tens of ms in compare mode); a frame
    drawn from the snapshot before the edit asks for no map of the older world."""
    from apf_viz.app import commands as cmd
    from apf_viz.app.server import App
    from apf_viz.worlds import scene as sc

    app = App(sc.random_clutter(seed=10, count=20), port=0, exports=tmp_path, compare=True)
    try:
        old = app.runner.snapshot
        asked: list[tuple[int, int]] = []  # (world version asked for, the runner's flight's world's version then)
        request = app.view.surfaces.request

        def record(key, tag, args, scene=None):
            if key != app.view.surfaces._key:  # the service asks only for a map not asked for last
                asked.append((tag, app.runner.flight.world.version))
            request(key, tag, args, scene)

        app.view.surfaces.request = record
        oid, o = old.obstacle_ids[0], old.scene.obstacles[0]
        app.runner.submit(cmd.MoveObstacle(oid, o.x + 1.5, o.y))
        app.runner.advance(0.0)
        new = app.runner.snapshot
        assert new.world_version == old.world_version + 1
        # Asked for once, before the flight was rebuilt in the new world; the publication
        # after asks again for nothing (the same map).
        assert asked == [(new.world_version, old.world_version)]
        app.view.notify(old)  # a frame drawn from the snapshot before the edit
        assert asked == [(new.world_version, old.world_version)]
        assert app.view.surfaces.sent(new.world_version, timeout=60.0) is not None
        # While the flight is rebuilt in a world announced, the newest snapshot is of the
        # world before it: a frame drawn from it asks for no map.
        future = app.runner.world.with_obstacle_moved(oid, o.x, o.y, None)
        app.view.notify_world(future)
        app.view.notify(new)
        assert [tag for tag, _ in asked] == [new.world_version, future.version]
    finally:
        app.stop()


@pytest.mark.slow
def test_the_worker_survives_a_map_that_fails_and_the_service_a_worker_that_dies(caplog):
    """A map whose drawing raises in the worker is logged and not shown, and the worker
    draws the next; a worker that dies (killed) leaves the service drawing in the server."""
    from apf_viz.output.maps import MapOptions
    from apf_viz.planning import choose_planner
    from apf_viz.worlds import scene as sc

    fig7 = sc.load("paper_fig7")
    args = (fig7, choose_planner(None, fig7.planner), None, MapOptions(glb=False))
    shown: list[int] = []
    service = SurfaceService(lambda tag, drawn: shown.append(tag), worker=True)
    try:
        service.request("first", 1, args)
        assert service.sent(1, timeout=60.0) is not None
        with caplog.at_level("ERROR", logger=surface_service.__name__):
            service.request("bad", 2, (*args[:3], "not options"))  # the worker's draw raises
            wait_for(lambda: any("surface not rebuilt" in r.message for r in caplog.records), timeout=30.0,
                     what="the failed map logged")  # fmt: skip
            service.request("after", 3, args)
            assert service.sent(3, timeout=30.0) is not None
        assert service.in_worker and shown[-1] == 3 and 2 not in shown, shown
        assert any("not options" in r.exc_text or "AttributeError" in r.exc_text for r in caplog.records if r.exc_text)
        service._pool.process.kill()  # the worker dies: the next map is drawn here
        service._pool.process.join(timeout=10)
        service.request("orphan", 4, args)
        assert service.sent(4, timeout=30.0) is not None
        assert not service.in_worker and shown[-1] == 4
    finally:
        service.close()


def test_the_worker_stays_awake_for_a_while_and_wakes_for_a_request():
    import multiprocessing

    mine, theirs = multiprocessing.Pipe()
    try:
        t0 = time.perf_counter()
        surface_service._stay_awake(theirs, 0.2)  # nothing comes: awake for 0.2 s, then back
        idle = time.perf_counter() - t0
        mine.send("work")
        t0 = time.perf_counter()
        surface_service._stay_awake(theirs, 5.0)  # something to read: back at once
        woken = time.perf_counter() - t0
    finally:
        mine.close()
        theirs.close()
    assert 0.2 <= idle < 1.0, idle
    assert woken < 0.5, woken


def test_a_maps_arrays_come_through_shared_memory_or_down_the_pipe_when_they_do_not_fit():
    from multiprocessing import shared_memory

    import numpy as np

    reply = (True, {"image": np.arange(3 * 4 * 3, dtype=np.uint8).reshape(3, 4, 3), "u": np.linspace(0, 1, 7),
                    "note": "a map"})  # fmt: skip
    shared = shared_memory.SharedMemory(create=True, size=1024)
    try:
        small = surface_service._packed(reply, shared)
        assert len(small) < 300  # the arrays' 92 bytes went to shared memory, only their pickle down the pipe
        ok, got = surface_service._unpacked(small, shared)
        shared.buf[:128] = bytes(128)  # the worker writes the next map there: what came out is a copy
        assert ok and got["note"] == "a map"
        assert np.array_equal(got["image"], reply[1]["image"]) and np.array_equal(got["u"], reply[1]["u"])
        big = (True, np.ones(1000))  # 8,000 bytes do not fit in 1,024
        ok, got = surface_service._unpacked(surface_service._packed(big, shared), shared)
        assert ok and np.array_equal(got, np.ones(1000))
    finally:
        shared.close()
        shared.unlink()
