"""Benchmarks of the browser app: frames per second, surface latency, bytes sent.

A real client is needed (the bytes and the frames go to it), so this drives Debian's
Chromium through Playwright, as the browser tests do; both must be installed
(``pip install -e '.[test]'``). ``apf-viz bench --view`` prints them after the core's.

- ``view_map_layers_ms_median``: the map's heat map, contour lines and basins of
  attraction together for a 101 x 101 grid over the 50-obstacle scene, for the planner
  whose map the app shows (the default, ``virtual``: 193 discs), drawn in this process;
  ``view_map_ms_median``: the whole map, the potential grid and its critical points
  too (the 3D mesh, built only when shown, left out).
- ``view_fps``: frames the app drew and sent per second, compare mode (a vehicle per planner), 50
  obstacles, while flying.
- ``view_surface_ms_median`` / ``view_surface_ms_p95``: from an obstacle move (a command
  submitted, as a drag does) to the rebuilt map (potential, heat map, contours, basins)
  being handed to the websocket, at the default grid; moves 250 ms apart.
  ``view_drag_surface_ms_*`` measures moves sent at a drag's 20 Hz, on a fixed schedule:
  the worker takes the newest world as soon as it is free (no rebuild period), so a
  move waits at most for the one map being drawn when it came.
- ``view_surface_ms_*_no_client``: the same before any browser connects, so that
  headless Chromium's software rendering does not share the two cores.
- ``view_surface_ms_p95_single`` / ``view_drag_surface_ms_p95_single``: the same two
  latencies for the app as it starts by default (one vehicle, the scene's planner), no
  browser; their medians are in the conditions.
- ``view_snapshots_per_s``: snapshots the runner published per second (a frame is
  drawn for each new one).
- ``view_bytes_per_s``: bytes the browser acknowledged per second on the app's
  connections while it flies: its websocket traffic to that browser.
- ``view_gain_ms_p95``: a slider's run of one gain (``K_r``, 10 values 50 ms apart, as
  a slider dragged at 20 Hz sends them) to the map of each value's world or a later one
  being sent, compare mode, the browser connected; three runs, ms.
- ``screenshot_ms``: the Screenshot PNG button clicked in the browser (the page's click
  event) to the PNG written under the exports folder (the file's modification time);
  the median of three clicks, ms. Most of it is the browser rendering the frame.
- ``view_pause_ms_p95`` / ``view_reset_ms_p95``: the app's latency of the Pause (Reset)
  button clicked in the browser while the compare flight flies: from the command the
  button's callback made on the server to the first snapshot published paused (with
  every vehicle back at its start, t = 0); five clicks each, ms.
- ``view_pause_click_ms_p95`` / ``view_reset_click_ms_p95``: the same from the page's
  click event, the browser's own delay in sending the click included (headless
  Chromium rendering in software on two loaded cores can take seconds to send it).

``apf-viz bench --view --load N`` measures the view's figures with N busy processes
(:func:`busy_processes`, a core's worth of pure Python each) spinning beside the app;
each figure's conditions say how many (``busy_processes``).

Headless Chromium renders WebGL in software on the same cores as the server, which a
browser with a GPU does not; by default its session is lowered to nice 10 once the page
is up (``--browser-nice``; 0 leaves it as started).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.app import commands as cmd
from apf_viz.app.browser import CHROMIUM_ARGS, require_chromium
from apf_viz.planning import choose_planner
from apf_viz.worlds import scene as scenes

GAIN = "k_r"
"""The gain whose slider's run :func:`_gain_runs` times (the repulsion's K_r, N m^2)."""


SPINNER = """
import os, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
parent = int(sys.argv[1])
while os.getppid() == parent:
    for _ in range(1_000_000):
        pass
"""
"""A busy process's program: a tight loop of pure Python on one core, for ever (Ctrl-C
is ignored: :func:`busy_processes` ends it), until its parent is gone (checked every
million iterations, some 20 ms), however the parent went; the parent's pid is its
argument (a parent gone before the spinner read its own parent would not be seen going)."""


@contextlib.contextmanager
def busy_processes(count: int) -> Iterator[list[subprocess.Popen]]:
    """``count`` busy processes (:data:`SPINNER`, each a core's worth of load) beside
    this one while the block runs; all killed and reaped when it ends, however it ends
    (an error, Ctrl-C). Yields the processes. They run in this process's session, the
    app's: with autogroup scheduling (``/proc/sys/kernel/sched_autogroup_enabled``) the
    CPUs are shared by session first, and spinners in sessions of their own took the
    browser's session (at nice 10) down to a few per cent of a core, where a click took
    minutes; so they load the app, which the figures are of."""
    if count < 0:
        raise ValueError(f"busy processes: must be >= 0, got {count}")
    spinners: list[subprocess.Popen] = []
    try:
        for _ in range(count):
            argv = [sys.executable, "-S", "-c", SPINNER, str(os.getpid())]
            spinners.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL))  # fmt: skip
        yield spinners
    finally:
        for proc in spinners:
            with contextlib.suppress(OSError):
                proc.send_signal(signal.SIGKILL)
        for proc in spinners:
            proc.wait()


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = max(0, min(len(ordered) - 1, math.ceil(q * len(ordered)) - 1))
    return ordered[k]


def _moves(app: Any, count: int, spacing_s: float) -> list[float]:
    """Latency, ms, from each obstacle move (submitted as a drag submits it) to the
    surface of the moved world being sent; each move ``spacing_s`` after the previous
    one's surface was sent."""
    out = []
    oid = app.runner.snapshot.obstacle_ids[0]
    o = app.runner.snapshot.scene.obstacles[0]
    for k in range(count):
        version = app.runner.snapshot.world_version
        t0 = time.perf_counter()
        app.runner.submit(cmd.MoveObstacle(oid, o.x + (1.5 if k % 2 == 0 else 0.0), o.y))
        sent = app.view.surfaces.sent(version + 1, timeout=10.0)  # the move makes version + 1
        if sent is None:
            raise RuntimeError("the surface was not rebuilt within 10 s")
        out.append((sent - t0) * 1e3)
        time.sleep(max(0.0, spacing_s - (time.perf_counter() - t0)))
    return out


def _drag(app: Any, count: int, spacing_s: float) -> list[float]:
    """As :func:`_moves`, but the moves on a fixed schedule ``spacing_s`` apart, as a
    drag sends them whatever the surface is doing; each move's latency runs to the first
    surface sent of its world or a later one (a rebuild takes the newest world)."""
    oid = app.runner.snapshot.obstacle_ids[0]
    o = app.runner.snapshot.scene.obstacles[0]
    moves = []
    start = time.perf_counter()
    for k in range(count):
        time.sleep(max(0.0, start + k * spacing_s - time.perf_counter()))
        version = app.runner.call(lambda r: r.snapshot.world_version)  # after the moves before it
        t0 = time.perf_counter()
        app.runner.submit(cmd.MoveObstacle(oid, o.x + 1.5 * (k % 2 == 0), o.y))
        moves.append((version + 1, t0))
    out = []
    for version, t0 in moves:
        sent = app.view.surfaces.sent(version, timeout=10.0)
        if sent is None:
            raise RuntimeError("the surface was not rebuilt within 10 s")
        out.append((sent - t0) * 1e3)
    return out


def _gain_runs(app: Any, key: str, runs: int = 3, values: int = 10, spacing_s: float = 0.05,
               rest_s: float = 1.0) -> list[float]:  # fmt: skip
    """Latency, ms, from each value of a slider's run of the gain ``key`` (``values``
    values ``spacing_s`` apart on a fixed schedule, as a slider dragged through them
    sends them) to the first map sent of its world or a later one; ``runs`` runs
    ``rest_s`` apart, each from the gain's value before it, up by 2 % a value."""
    out = []
    for _ in range(runs):
        base = float(getattr(app.runner.snapshot.params, key))
        sent_at = []
        start = time.perf_counter()
        for k in range(values):
            time.sleep(max(0.0, start + k * spacing_s - time.perf_counter()))
            version = app.runner.call(lambda r: r.snapshot.world_version)
            t0 = time.perf_counter()
            app.runner.submit(cmd.SetParam(key, base * (1.0 + 0.02 * (k + 1))))
            sent_at.append((version + 1, t0))
        for version, t0 in sent_at:
            sent = app.view.surfaces.sent(version, timeout=20.0)
            if sent is None:
                raise RuntimeError(f"the map of a change of {key} was not sent within 20 s")
            out.append((sent - t0) * 1e3)
        time.sleep(rest_s)
    return out


def _screenshots(page: Any, folder: Path, count: int = 3, timeout_s: float = 120.0) -> list[float]:
    """Wall time, ms, from a click on the Screenshot button (the page's click event,
    :func:`_click`) to its PNG written under ``folder`` (the file's modification time,
    once it is complete: a PNG's last chunk, IEND, read back), ``count`` times."""
    out = []
    page.evaluate(CLICKS_JS)
    for _ in range(count):
        before = set(folder.glob("*.png"))
        t0 = _click(page, "Screenshot PNG", timeout_s)
        while True:
            new = [p for p in set(folder.glob("*.png")) - before if p.read_bytes()[-8:-4] == b"IEND"]
            if new:
                out.append((new[0].stat().st_mtime - t0) * 1e3)
                break
            if time.time() - t0 > timeout_s:
                raise RuntimeError(f"the screenshot was not written within {timeout_s:g} s of the click")
            time.sleep(0.01)
        page.wait_for_timeout(500)
    return out


CLICKS_JS = """() => {
    if (window.__apfClicks !== undefined) return;  // installed once
    window.__apfClicks = [];
    document.addEventListener("click", (e) => {
        const button = e.target.closest("button");
        if (button) window.__apfClicks.push([button.innerText.trim(), performance.timeOrigin + performance.now()]);
    }, true);
}"""
"""Records, in the page, when each button is clicked (its text, and the click event's
dispatch in Unix ms, the clock the server's ``time.time()`` reads on this machine): the
capture phase on the document, before the button's own handler."""


def _click(page: Any, name: str, timeout_s: float = 120.0) -> float:
    """Click the button ``name`` of the page; when the page dispatched the click, Unix
    s (:data:`CLICKS_JS`, installed first). The click is forced once the button is
    visible: Playwright's own wait for it to stand still takes two animation frames in
    a row, which headless Chromium rendering in software on two loaded cores may not
    draw within minutes (the panel's buttons do not move). The figures run from the
    click, not from the wait.

    A click is tried up to 3 times: once, under ``--load 2``, a forced click on Play
    reached no button's click event (and nothing happened: a user clicks again). A
    likely cause, not confirmed: the panel re-rendered between the press and the
    release, so the click went to their common parent."""
    button = page.get_by_role("button", name=name, exact=True)
    for _ in range(3):
        before = page.evaluate("() => window.__apfClicks.length")
        button.wait_for(state="visible", timeout=timeout_s * 1000)
        button.click(timeout=timeout_s * 1000, no_wait_after=True, force=True)  # a click navigates nowhere
        clicks = page.evaluate("() => window.__apfClicks")
        mine = [at for text, at in clicks[before:] if text == name]
        if mine:
            return mine[0] / 1e3
    raise RuntimeError(f"the click on {name} was not dispatched in the page (3 tries)")


def _at_start(snap: Any) -> bool:
    """Is every vehicle of ``snap`` at the scene's start, the flight at t = 0?"""
    start = np.asarray(snap.scene.start, dtype=float)
    return snap.t == 0.0 and all(np.allclose(v.xy, start, atol=1e-9) for v in snap.vehicles)


def _transport(app: Any, page: Any, reps: int = 5, flying_s: float = 0.7,
               timeout_s: float = 30.0) -> tuple[dict[str, list[float]], dict[str, list[float]]]:  # fmt: skip
    """Latency, ms, of the Pause button and of the Reset button, clicked in the browser
    while the flight flies, ``reps`` times each, to the first snapshot published paused
    (after which none is further on in simulated time: that is checked, 0.3 s of them),
    resp. with every vehicle back at its start at t = 0. Each timed twice: from the
    page's click event (``"click"``: the browser's own delay in sending it included) and
    from the command that the button's callback made on the server (``"app"``)."""
    published: list[tuple[float, Any]] = []  # (Unix s, snapshot) of each publication
    issued: list[tuple[str, float]] = []  # (command, Unix s made) of each Pause and Reset applied
    recording = [True]
    app.runner.subscribe(lambda snap: recording[0] and published.append((time.time(), snap)))
    app.runner.on_applied(
        lambda c: recording[0] and isinstance(c, cmd.Pause | cmd.Reset) and issued.append((type(c).__name__, c.issued))
    )
    page.evaluate(CLICKS_JS)

    def first(since: int, test: Any, what: str) -> tuple[float, Any]:
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() < deadline:
            found = next(((t, s) for t, s in published[since:] if test(s)), None)
            if found is not None:
                return found
            time.sleep(0.002)
        snap = app.runner.snapshot
        raise RuntimeError(
            f"no snapshot {what} was published within {timeout_s:g} s of the click "
            f"(the last: t = {snap.t:.2f} s, playing {snap.playing}, flying {snap.flying})"
        )

    def flying() -> None:
        """The flight from the start (in this scene every vehicle ends within some 20 s, and
        a click can take seconds), played, flying ``flying_s``."""
        app.runner.submit(cmd.Reset())
        since = len(published)
        _click(page, "Play")
        first(since, lambda s: s.playing and s.t > 0.1, "flying")
        time.sleep(flying_s)

    def made(name: str, since: int) -> float:
        """When the command of the click was made on the server, Unix s."""
        mine = [at for what, at in issued[since:] if what == name]
        if not mine:
            raise RuntimeError(f"the click on {name} reached no command on the server")
        return mine[0]

    pauses: dict[str, list[float]] = {"click": [], "app": []}
    resets: dict[str, list[float]] = {"click": [], "app": []}
    try:
        for _ in range(reps):
            flying()
            since, commands = len(published), len(issued)
            t0 = _click(page, "Pause")
            t1, snap = first(since, lambda s: not s.playing, "paused")
            pauses["click"].append((t1 - t0) * 1e3)
            pauses["app"].append((t1 - made("Pause", commands)) * 1e3)
            time.sleep(0.3)
            later = max(s.t for _, s in published[since:])
            if later > snap.t:
                raise RuntimeError(f"the flight went on after its pause: t = {snap.t:.3f} s, then {later:.3f} s")
            flying()
            since, commands = len(published), len(issued)
            t0 = _click(page, "Reset")
            t1, _ = first(since, _at_start, "with every vehicle at its start")
            resets["click"].append((t1 - t0) * 1e3)
            resets["app"].append((t1 - made("Reset", commands)) * 1e3)
    finally:
        recording[0] = False
    return pauses, resets


def _map_times(scene: Any, planner: str, count: int, resolution: int = 101) -> tuple[list[float], list[float]]:
    """Wall time, ms, of the map's heat map, contours and basins together, and of the
    whole map (with the potential grid and its critical points), for ``scene`` on a
    ``resolution`` square grid, drawn ``count`` times in this process (after one
    drawing that compiles and caches)."""
    from apf_viz.output import maps as surfaces

    options = surfaces.MapOptions(resolution=resolution, glb=False)
    surfaces.draw(scene, planner, None, options)
    layers, whole = [], []
    for _ in range(count):
        t = surfaces.draw(scene, planner, None, options).timings
        layers.append(t["heat_map"] + t["contours"] + t["basins"])
        whole.append(sum(t.values()))
    return layers, whole


def _bytes_sent(port: int) -> int:
    """Bytes this process's connections from ``port`` have had acknowledged so far (the
    kernel's ``tcpi_bytes_acked`` of each socket's ``TCP_INFO``): while the app flies here
    with one browser connected, its websocket traffic to that browser, read without
    reaching into viser's websocket library (viser's client reads the messages in a web
    worker, out of reach of the page's network events; ``wchar`` of ``/proc/self/io``
    does not count what a socket sends)."""
    total = 0
    for fd in Path("/proc/self/fd").iterdir():
        try:
            if not os.readlink(fd).startswith("socket:"):
                continue
            with socket.socket(fileno=os.dup(int(fd.name))) as sock:
                inet = sock.family in (socket.AF_INET, socket.AF_INET6) and sock.type == socket.SOCK_STREAM
                if not inet or sock.getsockname()[1] != port:
                    continue
                sock.getpeername()  # connected (raises on the listening socket)
                info = sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 256)
        except OSError:
            continue
        total += int.from_bytes(info[_BYTES_ACKED : _BYTES_ACKED + 8], sys.byteorder)
    return total


_BYTES_ACKED = 120
"""Offset of ``tcpi_bytes_acked`` (u64) in Linux's ``struct tcp_info``: 8 one-byte
fields, 24 u32 ones, then ``tcpi_pacing_rate`` and ``tcpi_max_pacing_rate``."""


def _descendants(root: int) -> list[int]:
    """The process ids below ``root`` in the process tree (Linux ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])  # the name, in brackets, may hold spaces
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _renice_browser(niceness: int) -> int:
    """Lower the priority of the Chromium processes this process started (through
    Playwright's driver) to ``niceness``; how many. Headless Chromium renders WebGL in
    software (SwiftShader): on a 2-core machine it takes most of both cores from the
    server being measured, where a browser with a GPU would take little."""
    count = 0
    for pid in _descendants(os.getpid()):
        proc = Path("/proc") / str(pid)
        try:
            if "chrom" not in (proc / "comm").read_text():
                continue
            # Linux keeps a nice value per thread: each of the process's threads (the
            # renderer's and SwiftShader's among them), not only its first.
            for task in (proc / "task").iterdir():
                os.setpriority(os.PRIO_PROCESS, int(task.name), niceness)
            # Playwright starts the browser in a session of its own, and with autogroup
            # scheduling (/proc/sys/kernel/sched_autogroup_enabled) sessions share the
            # CPUs by their group's nice value, whatever their threads' own.
            autogroup = proc / "autogroup"
            if autogroup.exists():
                autogroup.write_text(str(niceness))
            count += 1
        except OSError:  # it ended meanwhile, or the kernel has no autogroups
            continue
    return count


def view_figures(
    seconds: float = 8.0,
    obstacles: int = 50,
    moves: int = 40,
    fps: float = 60.0,
    browser_nice: int | None = 10,
    viewport: tuple[int, int] = (1280, 800),
    load: int = 0,
) -> dict[str, Any]:
    """The view's figures as ``name -> {value, unit, conditions}``; ``browser_nice``
    (None: leave it) is the priority the browser's processes are given; ``load`` busy
    processes (:func:`busy_processes`) spin beside the app all the while, each figure's
    conditions say how many (``busy_processes``)."""
    with busy_processes(load):
        figures = _view_figures(seconds, obstacles, moves, fps, browser_nice, viewport)
    for f in figures.values():
        f["conditions"] = {**f["conditions"], "busy_processes": load}
    return figures


def _view_figures(seconds: float, obstacles: int, moves: int, fps: float, browser_nice: int | None,
                  viewport: tuple[int, int]) -> dict[str, Any]:  # fmt: skip
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise ImportError("needs Playwright, in the view extra: pip install 'apf-viz[view]'") from None

    from apf_viz.app.server import App

    scene = scenes.random_clutter(seed=10, count=obstacles)
    map_planner = choose_planner(None, scene.planner).name  # the app's, whose map the latencies time
    layers, whole = _map_times(scene, map_planner, 20)
    with tempfile.TemporaryDirectory() as tmp:
        app = App(scene, port=0, exports=Path(tmp), compare=True, fps=fps).start()
        app.runner.submit(cmd.Play())  # flying from the start, before any browser connects
        try:
            time.sleep(3.0)  # the surface worker starts
            alone = _moves(app, moves, 0.25)  # no client yet: the server's pipeline alone
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=require_chromium(), args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
                page.goto(app.url)
                page.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=60_000)
                page.wait_for_function(
                    "window.__viserMutable?.nodeRefFromName?.['/vehicles/virtual/body'] !== undefined", timeout=60_000
                )
                reniced = _renice_browser(browser_nice) if browser_nice is not None else 0
                # The flight again from the start: in this scene every vehicle has ended
                # (stuck or out of the world) within 20 s of simulated time, and an ended
                # flight draws no frames.
                app.runner.submit(cmd.Reset())
                app.runner.submit(cmd.Play())
                page.wait_for_timeout(3000)  # past the first frames of software rendering

                b0, t0 = _bytes_sent(app.port), time.perf_counter()
                s0, f0 = app.runner.snapshot.seq, app.frames_drawn
                page.wait_for_timeout(seconds * 1000)  # Playwright delivers the CDP events while it waits
                t1 = time.perf_counter()
                b1 = _bytes_sent(app.port)
                snapshots, frames = app.runner.snapshot.seq - s0, app.frames_drawn - f0
                fps_value = frames / (t1 - t0)
                rate = app.runner.snapshot.rate
                flying = sum(v.outcome.value == "running" for v in app.runner.snapshot.vehicles)
                vehicles = len(app.runner.snapshot.vehicles)

                isolated = _moves(app, moves, 0.25)
                dragging = _drag(app, moves, 0.05)
                gains = _gain_runs(app, GAIN)
                pauses, resets = _transport(app, page)
                shots = _screenshots(page, Path(tmp))
                browser.close()
        finally:
            app.stop()
        # The app as it starts by default: one vehicle, its planner's map; no browser.
        single = App(scene, port=0, exports=Path(tmp), fps=fps).start()
        single.runner.submit(cmd.Play())
        try:
            time.sleep(3.0)
            single_moves = _moves(single, moves, 0.25)
            single_drag = _drag(single, moves, 0.05)
        finally:
            single.stop()

    browser = (f"headless Chromium, software WebGL, {viewport[0]}x{viewport[1]}, session nice {browser_nice or 0} "
               f"({reniced} processes reniced)")  # fmt: skip
    common = {
        "vehicles": vehicles,
        "obstacles": obstacles,
        "compare": True,
        "cores": os.cpu_count(),
        "browser": browser,
    }
    res = app.state.options.surface_resolution
    surf = {**common, "grid": f"{res}x{res}", "planner": app.runner.snapshot.planner}
    alone_one = {**surf, "vehicles": 1, "compare": False, "browser": "none"}
    drawn = {"grid": "101x101", "planner": map_planner, "obstacles": obstacles, "draws": len(layers),
             "where": "this process, before the app starts"}  # fmt: skip
    gain_run = {**surf, "gain": GAIN, "values": 10, "spacing_ms": 50, "runs": len(gains) // 10,
                "schedule": "fixed", "median_ms": statistics.median(gains)}  # fmt: skip
    transport = {**common, "clicks": len(pauses["app"]), "flying": True}
    starts = {  # the timings' key: (the figure's suffix, where they run from)
        "app": ("", "the command the button's callback made on the server"),
        "click": ("_click", "the page's click event on the button"),
    }
    ends = {"pause": ("the first snapshot published paused", pauses),
            "reset": ("the first snapshot published with every vehicle at its start", resets)}  # fmt: skip
    clicks = {
        f"view_{button}{suffix}_ms_p95": {"value": _percentile(times[key], 0.95), "unit": "ms",
                                          "conditions": {**transport, "from": since, "to": to,
                                                         "each_ms": [round(x) for x in times[key]]}}
        for button, (to, times) in ends.items()
        for key, (suffix, since) in starts.items()
    }  # fmt: skip
    return {
        **clicks,
        "view_gain_ms_p95": {"value": _percentile(gains, 0.95), "unit": "ms", "conditions": gain_run},
        "screenshot_ms": {"value": statistics.median(shots), "unit": "ms",
                          "conditions": {**common, "clicks": len(shots), "each_ms": [round(x) for x in shots],
                                         "from": "the page's click event on Screenshot PNG",
                                         "to": "the PNG written in exports/ (its modification time)"}},
        "view_map_layers_ms_median": {"value": statistics.median(layers), "unit": "ms",
                                      "conditions": {**drawn, "layers": "heat map + contours + basins"}},
        "view_map_ms_median": {"value": statistics.median(whole), "unit": "ms",
                               "conditions": {**drawn, "layers": "potential grid, minima, saddles, heat map, "
                                                                 "contours, basins (no 3D mesh)"}},
        "view_fps": {"value": fps_value, "unit": "frames/s",
                     "conditions": {**common, "target_fps": fps, "window_s": seconds, "sim_rate": round(rate, 2),
                                    "flying_at_end": flying}},
        "view_snapshots_per_s": {"value": snapshots / (t1 - t0), "unit": "snapshots/s", "conditions": common},
        "view_bytes_per_s": {"value": (b1 - b0) / (t1 - t0), "unit": "B/s",
                             "conditions": {**common, "counted": "bytes acknowledged on the app's connections"}},
        "view_surface_ms_median": {"value": statistics.median(isolated), "unit": "ms",
                              "conditions": {**surf, "moves": moves, "spacing_ms": 250}},
        "view_surface_ms_p95": {"value": _percentile(isolated, 0.95), "unit": "ms",
                           "conditions": {**surf, "moves": moves, "spacing_ms": 250}},
        "view_surface_ms_median_no_client": {"value": statistics.median(alone), "unit": "ms",
                                             "conditions": {**surf, "browser": "none", "moves": moves,
                                                            "spacing_ms": 250}},
        "view_surface_ms_p95_no_client": {"value": _percentile(alone, 0.95), "unit": "ms",
                                          "conditions": {**surf, "browser": "none", "moves": moves, "spacing_ms": 250}},
        "view_drag_surface_ms_median": {"value": statistics.median(dragging), "unit": "ms",
                                   "conditions": {**surf, "moves": moves, "spacing_ms": 50, "schedule": "fixed"}},
        "view_drag_surface_ms_p95": {"value": _percentile(dragging, 0.95), "unit": "ms",
                                "conditions": {**surf, "moves": moves, "spacing_ms": 50, "schedule": "fixed"}},
        "view_surface_ms_p95_single": {"value": _percentile(single_moves, 0.95), "unit": "ms",
                                       "conditions": {**alone_one, "moves": moves, "spacing_ms": 250,
                                                      "median_ms": statistics.median(single_moves)}},
        "view_drag_surface_ms_p95_single": {"value": _percentile(single_drag, 0.95), "unit": "ms",
                                            "conditions": {**alone_one, "moves": moves, "spacing_ms": 50,
                                                           "schedule": "fixed",
                                                           "median_ms": statistics.median(single_drag)}},
    }  # fmt: skip


def main(json_output: bool = False, repeat: int = 3, browser_nice: int = 10, load: int = 0) -> None:
    """``apf-viz bench --view``: the core's figures, then the view's (``load`` busy
    processes beside the app while the view's are measured)."""
    from apf_viz.studies import bench

    view: dict[str, Any] = {}

    def figure(name: str) -> bench.Measure:
        def measure(_repeat: int, _size: bench.Sizes) -> dict[str, Any]:
            if not view:
                with contextlib.redirect_stdout(sys.stderr):  # viser's lines: stdout is the figures' (--json)
                    view.update(view_figures(browser_nice=browser_nice or None, load=load))
            return view[name]

        return measure

    names = (
        "view_map_layers_ms_median", "view_map_ms_median",
        "view_fps", "view_snapshots_per_s", "view_bytes_per_s", "view_surface_ms_median",
        "view_surface_ms_p95", "view_surface_ms_median_no_client", "view_surface_ms_p95_no_client",
        "view_drag_surface_ms_median", "view_drag_surface_ms_p95",
        "view_surface_ms_p95_single", "view_drag_surface_ms_p95_single", "view_gain_ms_p95", "screenshot_ms",
        "view_pause_ms_p95", "view_reset_ms_p95", "view_pause_click_ms_p95", "view_reset_click_ms_p95",
    )  # fmt: skip
    bench.main(json_output, repeat, {**bench.FIGURES, **{n: figure(n) for n in names}})


if __name__ == "__main__":
    main()
