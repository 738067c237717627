"""The app: starts viser, wires the parts, stops them; ``serve``.

Three threads share the work. The runner (:mod:`apf_viz.app.runner`) steps the flight
and publishes snapshots; the frame loop (:meth:`App._frame_loop`) draws the newest one
at ``fps`` frames per second through the view (:mod:`apf_viz.app.view`) and the panels
(:mod:`apf_viz.app.panels`), no faster than the browsers apply them
(:mod:`apf_viz.app.pacing`); the surface service (:mod:`apf_viz.app.surface_service`)
has the potential surface computed in a worker process. viser's own threads deliver
GUI events, which become runner commands. Errors in these threads are logged with
their tracebacks (``logging``, logger ``apf_viz``).
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import viser

from apf_viz.app.camera import PRESETS, Cameras
from apf_viz.app.commands import Play
from apf_viz.app.exports import Exporter
from apf_viz.app.pacing import Pacer
from apf_viz.app.panels import Panels
from apf_viz.app.runner import Runner
from apf_viz.app.snapshot import Snapshot
from apf_viz.app.toasts import UploadToasts
from apf_viz.app.view import OBSTACLE_HEIGHT, SceneView
from apf_viz.app.viewstate import ViewOptions, ViewState
from apf_viz.vehicle.quadrotor import S
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.scene import Scene

log = logging.getLogger(__name__)


class App:
    """One running app. ``App(scene).start()`` serves it; :meth:`stop` frees the port.

    Args:
        scene: the world to open.
        scene_path: the file it came from (named in the scene dropdown).
        host: address to listen on (127.0.0.1: this machine only).
        port: port; 0 picks a free one (see :attr:`port`).
        exports: folder that exports are written to (made when first needed).
        fps: view frames per second at most (a frame is drawn only when the runner
            has published something new or the view's options changed).
        planner: planner to fly (default: the scene's, else the default planner).
        compare: fly every planner at once.
        options: what the view shows at first.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        scene_path: Path | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        exports: Path = Path("exports"),
        fps: float = 60.0,
        planner: str | None = None,
        compare: bool = False,
        options: ViewOptions | None = None,
    ):
        self.scene_path = scene_path
        self.fps = fps
        source = scene_path.stem if scene_path else ""
        self.runner = Runner(scene, planner=planner, compare=compare, source=source, playing=False)
        check_host(host)
        check_exports(Path(exports))
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        # The panel docked to the right: the 3D view is the canvas left of it, and the
        # world is framed in that (a floating panel covered the world's right side).
        self.server.gui.main_panel.dock_right()
        # Plain lighting: no shadows (the quadrotor's on the ground read as more vehicles)
        # and no environment map (a browser without a GPU freezes for 10 s or more to
        # prepare one, for every page it opens).
        self.server.scene.configure_default_lights(True, cast_shadow=False)
        self.server.scene.configure_environment_map(None)
        self.state = ViewState(options)
        """What the view shows and what is selected."""
        self.cameras = Cameras(height=OBSTACLE_HEIGHT)
        """The clients' cameras: presets, following, true view sizes."""
        self.exporter = Exporter(Path(exports), self.runner.call, lambda: self.runner.snapshot,
                                 view_size=self.cameras.view_size, hold=self.held)  # fmt: skip
        self.view = SceneView(
            self.server,
            self.runner.submit,
            self.state,
            on_obstacle_click=lambda oid, client: self.panels.obstacle_clicked(oid, client),
        )
        self.panels = Panels(
            self.server.gui,
            submit=self.runner.submit,
            call=self.runner.call,
            snapshot=lambda: self.runner.snapshot,
            state=self.state,
            drawn=lambda: self.view.drawn,
            exporter=self.exporter,
            cameras=self.cameras,
            toasts=UploadToasts(self.server),
            scene_path=scene_path,
            open_scene=self.runner.open,
        )
        self.runner.subscribe(self.view.notify)
        self.runner.on_world(self.view.notify_world)  # the map drawn while the flight is rebuilt
        self._stop = threading.Event()
        self.frames_drawn = 0
        """Frames drawn since the start."""
        self._frame_lock = threading.Lock()  # a frame is drawn whole, or held whole
        self._holds = 0
        self._shown: Snapshot | None = None  # the snapshot the view shows
        self.pacer = Pacer(self.server)
        """Holds the next frame until the browsers have applied the last."""
        self._thread = threading.Thread(target=self._frame_loop, name="apf-viz-frames", daemon=True)

        @self.server.scene.on_click()
        def _(event) -> None:
            self.panels.ground_clicked(np.asarray(event.ray_origin), np.asarray(event.ray_direction), event.client)

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            self.cameras.watch(client)
            snap = self.runner.snapshot
            self.cameras.preset(client, PRESETS[0], snap.scene.bounds)  # the world framed in the view
            self.runner.submit(Play(unless_touched=True))  # the flight starts when someone watches

        @self.server.on_client_disconnect
        def _(client: viser.ClientHandle) -> None:
            self.cameras.forget(client)
            self.pacer.forget(client.client_id)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The address a browser on this machine opens (a server listening on every
        interface, ``0.0.0.0`` or ``::``, is reached at the loopback address)."""
        return f"http://{browsable(self.server.get_host())}:{self.port}"

    def start(self) -> App:
        self.runner.start()
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the threads and the server; the port is free when this returns."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.runner.stop()
        self.view.close()
        self.server.stop()

    # The frame loop ----------------------------------------------------------------------

    def draw(self, snap: Snapshot | None = None) -> None:
        """Draw ``snap`` (default: the newest snapshot): the view and the status."""
        snap = snap or self.runner.snapshot
        self.view.update(snap)
        self.panels.update(snap)
        self.cameras.follow(list(self.server.get_clients().values()), snap.primary.state[S.POS])

    @contextlib.contextmanager
    def held(self) -> Iterator[Snapshot]:
        """The view kept as it is drawn now while the body runs; yields the snapshot it
        shows. The flight goes on, and the next frame draws its newest snapshot. A
        screenshot holds the view: a browser that renders a frame in half a second
        (software WebGL) then renders the frame asked for, not the frames queued behind
        it."""
        with self._frame_lock:  # a frame being drawn is finished first
            self._holds += 1
            shown = self._shown or self.runner.snapshot
        try:
            yield shown
        finally:
            with self._frame_lock:
                self._holds -= 1

    def _frame_loop(self) -> None:
        period = 1.0 / self.fps
        next_at = time.perf_counter()
        drawn: tuple = (-1, -1, None)  # the snapshot, the view state and the map last drawn
        while not self._stop.is_set():
            snap = self.runner.snapshot
            # A map arrives after the snapshot it was asked for: while paused, nothing
            # else changes, and the status must still tell of the new map.
            now = (snap.seq, self.state.version, self.view.drawn)
            changed = now[:2] != drawn[:2] or now[2] is not drawn[2]
            if changed and not self.pacer.ready():
                # A frame waits for the browsers to apply the last (:mod:`apf_viz.app.pacing`),
                # and is drawn as soon as they have.
                self.pacer.wait(period)
                continue
            if changed:
                with self._frame_lock:
                    if not self._holds:
                        try:
                            self.draw(snap)
                        except Exception:  # a frame that fails must not end the loop
                            log.exception("frame not drawn")
                        self.pacer.sent()
                        drawn, self._shown = now, snap
                        self.frames_drawn += 1
            next_at += period
            delay = next_at - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_at = time.perf_counter()


def check_host(host: str) -> None:
    """Raise OSError unless a server can listen on ``host`` (viser takes any failure to
    listen for a busy port and tries the next one, for ever)."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as e:
        raise OSError(f"unknown host ({getattr(e, 'strerror', None) or e})") from None
    with socket.socket(family, kind, proto) as probe:
        try:
            probe.bind(address)
        except OSError as e:
            raise OSError(f"cannot listen there ({e.strerror or e})") from None


def browsable(host: str) -> str:
    """``host`` as the host part of a URL that a browser on this machine opens: an
    unspecified address (``0.0.0.0``, ``0``, ``::``, or empty) becomes the loopback
    address of its family, an IPv6 address goes in brackets, a numeric shorthand
    (``127.1``) is written out; a name stays as it is."""
    if host in ("", "0"):
        return "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        try:  # a numeric shorthand that the resolver reads as an address ("127.1")
            ip = ipaddress.ip_address(socket.inet_ntoa(socket.inet_aton(host)))
        except OSError:
            return host  # a name: as given
    if ip.is_unspecified:
        return "127.0.0.1" if ip.version == 4 else "[::1]"
    return f"[{ip}]" if ip.version == 6 else str(ip)


def check_exports(folder: Path) -> None:
    """Raise ``OSError`` unless exports can be written under ``folder``: a folder this
    process can create files in, or one that can be made where it is named (its nearest
    existing parent a folder it can create folders in). Tried, not guessed from
    permissions (which say yes to root under ``/proc``): a temporary entry is made
    there and removed; nothing is left behind."""
    probe = Path(folder)
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise OSError(f"{probe} is not a directory")
    try:
        tempfile.TemporaryDirectory(dir=probe, prefix=".apf-viz-probe-").cleanup()
    except OSError as e:
        raise OSError(f"cannot write in {probe}: {e.strerror or e}") from None


def serve(
    scene_ref: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    exports: Path = Path("exports"),
    planner: str | None = None,
    compare: bool = False,
) -> None:
    """Serve the app until Ctrl-C; prints the address. ``scene_ref`` is a scene file or
    a shipped scene's name (default: :data:`apf_viz.worlds.scene.DEFAULT_SCENE`)."""
    path = scenes.find(scene_ref if scene_ref is not None else scenes.DEFAULT_SCENE)
    scene = scenes.load(path)
    if not logging.getLogger("apf_viz").handlers and not logging.getLogger().handlers:
        logging.basicConfig(format="apf-viz: %(name)s: %(message)s")
    # Ctrl-C and `kill` only raise a flag. A handler that raised KeyboardInterrupt could land
    # anywhere, even before the `try` below, and make the exit status a signal's; one that set
    # a threading.Event could deadlock on the event's own lock.
    stopping: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stopping.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}  # fmt: skip
    app = None
    try:
        app = App(scene, scene_path=Path(path), host=host, port=port, exports=exports, planner=planner,
                  compare=compare)  # fmt: skip
        app.start()
        print(f"apf-viz: serving {scene.name!r} on {app.url}  (Ctrl-C to stop)", flush=True)
        while not stopping:
            time.sleep(0.2)  # a signal cuts the sleep short and runs the handler
    finally:
        for sig, handler in previous.items():  # a second Ctrl-C while stopping stops at once
            signal.signal(sig, handler)
        if app is not None:  # None: it did not start (the caller reports why)
            app.stop()
            print("apf-viz: stopped", flush=True)
