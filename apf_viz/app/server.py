"""The app: a viser server, the runner thread, the scene view, the GUI and exports.

Three threads share the work. The runner steps the simulation and publishes
snapshots; the frame loop (:meth:`App._frame_loop`) draws the newest one at
``fps`` frames per second; the view's surface thread rebuilds the potential surface.
viser's own threads deliver GUI events, which become runner commands.
"""

from __future__ import annotations

import dataclasses
import io
import re
import signal
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import viser

from apf_viz import export
from apf_viz import scene as scenes
from apf_viz.app.gui import Panels
from apf_viz.app.runner import Play, Runner, Snapshot
from apf_viz.app.view import SceneView, ViewOptions, reply_to
from apf_viz.scene import Scene

DEFAULT_SCENE = "paper_fig7.toml"
RENDER_TIMEOUT_S = 30.0
"""How long a screenshot waits for the browser's renderer, s (headless software
rendering takes up to about 13 s for its first frame)."""


class App:
    """One running app. ``App(scene).start()`` serves it; :meth:`stop` frees the port.

    Args:
        scene: the world to open.
        scene_path: the file it came from (named in the scene dropdown).
        host: address to listen on (127.0.0.1: this machine only).
        port: port; 0 picks a free one (see :attr:`port`).
        exports: folder that exports are written to (made when first needed).
        fps: view frames per second at most (a frame is drawn only when the runner
            has published something new; it publishes at up to 60 Hz).
        planner: planner to fly (default: the scene's, else ``virtual``).
        compare: fly every planner at once.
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
        self.exports = Path(exports)
        self.fps = fps
        source = scene_path.stem if scene_path else ""
        self.runner = Runner(scene, planner=planner, compare=compare, source=source, playing=False)
        check_host(host)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.view = SceneView(self.server, self.runner.submit, options, on_obstacle_click=self._obstacle_clicked)
        self.panels = Panels(self)
        self.runner.subscribe(self.view.notify)
        self._stop = threading.Event()
        self.frames_drawn = 0
        """Frames drawn since the start."""
        self._thread = threading.Thread(target=self._frame_loop, name="apf-viz-frames", daemon=True)

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            xmin, xmax, ymin, ymax = self.runner.snapshot.scene.bounds
            span = max(xmax - xmin, ymax - ymin)
            centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(centre + np.array([0.0, -0.8 * span, 0.65 * span]))
            client.camera.look_at = tuple(centre)
            self.runner.submit(Play(unless_touched=True))  # the flight starts when someone watches

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"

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

    def _obstacle_clicked(self, oid: int, client: viser.ClientHandle | None) -> None:
        self.panels.obstacle_clicked(oid, client)

    # The frame loop ----------------------------------------------------------------------

    def draw(self, snap: Snapshot | None = None) -> None:
        """Draw ``snap`` (default: the newest snapshot): the view and the status."""
        snap = snap or self.runner.snapshot
        self.view.update(snap)
        self.panels.update(snap)

    def _frame_loop(self) -> None:
        period = 1.0 / self.fps
        next_at = time.perf_counter()
        last_seq = -1
        while not self._stop.is_set():
            snap = self.runner.snapshot
            if snap.seq != last_seq or self.view.options_changed():
                try:
                    self.draw(snap)
                except Exception as e:  # a frame that fails must not end the loop
                    print(f"apf-viz: frame not drawn: {type(e).__name__}: {e}")
                last_seq = snap.seq
                self.frames_drawn += 1
            next_at += period
            delay = next_at - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_at = time.perf_counter()

    # Exports -----------------------------------------------------------------------------

    @staticmethod
    def slug(scene: Scene) -> str:
        """A file-name-safe short form of the scene's name."""
        return re.sub(r"[^A-Za-z0-9]+", "_", scene.name).strip("_").lower()[:48] or "scene"

    def export_name(self, scene: Scene, planner: str, suffix: str) -> Path:
        """A new file under :attr:`exports`: scene, planner (or ``compare``), time."""
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        base = f"{self.slug(scene)}_{planner}_{stamp}"
        self.exports.mkdir(parents=True, exist_ok=True)
        path = self.exports / f"{base}{suffix}"
        k = 1
        while path.exists():
            path = self.exports / f"{base}-{k}{suffix}"
            k += 1
        return path

    def trajectory(self, fmt: str) -> tuple[Path, bytes]:
        """The current run(s) as CSV or JSON, written under :attr:`exports`; its path and bytes."""

        def read(r: Runner):
            spans = r.spans()  # a planner switched mid-flight: each stretch under its own planner
            flown = "+".join(dict.fromkeys(x.vehicle.planner for x in spans))
            return spans, r.sim_params, r.scene(), ("compare" if r.compare else flown)

        results, sim, scene, who = self.runner.call(read)
        results = [dataclasses.replace(x, vehicle=dataclasses.replace(x.vehicle, scene=scene)) for x in results]
        text = export.trajectory_csv(results) if fmt == "csv" else export.trajectory_json(results, sim)
        path = self.export_name(scene, who, f".{fmt}")
        data = text.encode("utf-8")
        path.write_bytes(data)
        return path, data

    def export_trajectory(self, fmt: str, client: viser.ClientHandle | None) -> Path:
        path, data = self.trajectory(fmt)
        if client is not None:
            client.send_file_download(path.name, data, save_immediately=True)
            client.add_notification("Trajectory exported", f"Written to {path}", auto_close_seconds=5.0)
        return path

    def screenshot(
        self, client: viser.ClientHandle, width: int | None = None, height: int | None = None
    ) -> tuple[Path, bytes]:
        """A PNG of ``client``'s view from its browser's renderer, written under
        :attr:`exports`; by default the size of the view in that browser, px (1280 x 720
        if it has not reported one)."""
        from matplotlib.image import imsave

        view_w, view_h = _view_size(client)
        width, height = width or view_w, height or view_h
        image = client.get_render(height=height, width=width, transport_format="png", timeout=RENDER_TIMEOUT_S)
        buf = io.BytesIO()
        imsave(buf, np.asarray(image), format="png")
        data = buf.getvalue()
        snap = self.runner.snapshot
        path = self.export_name(snap.scene, "compare" if snap.compare else snap.planner, ".png")
        path.write_bytes(data)
        return path, data

    def export_screenshot(self, client: viser.ClientHandle | None) -> Path | None:
        if client is None:
            return None
        try:
            path, data = self.screenshot(client)
        except TimeoutError:
            reply_to(client)(
                "Screenshot failed",
                f"The browser did not render a frame within {RENDER_TIMEOUT_S:.0f} s "
                "(a tab in the background does not render). Nothing was written.",
            )
            return None
        client.send_file_download(path.name, data, save_immediately=True)
        client.add_notification("Screenshot exported", f"Written to {path}", auto_close_seconds=5.0)
        return path


def check_host(host: str) -> None:
    """Raise OSError unless a server can listen on ``host`` (viser takes any failure to
    listen for a busy port and tries the next one, for ever)."""
    import socket

    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)[0]
    except (socket.gaierror, UnicodeError) as e:
        raise OSError(f"unknown host ({getattr(e, 'strerror', None) or e})") from None
    with socket.socket(family, kind, proto) as probe:
        try:
            probe.bind(address)
        except OSError as e:
            raise OSError(f"cannot listen there ({e.strerror or e})") from None


def _view_size(client: viser.ClientHandle) -> tuple[int, int]:
    """The width and height of ``client``'s 3D view, px, as its camera last reported them
    (1280 x 720 before it has)."""
    try:
        w, h = int(client.camera.image_width), int(client.camera.image_height)
    except (AssertionError, AttributeError):  # viser asserts that the camera has reported
        return 1280, 720
    return (w, h) if w > 0 and h > 0 else (1280, 720)


def serve(
    scene_path: Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    exports: Path = Path("exports"),
    planner: str | None = None,
    compare: bool = False,
) -> None:
    """Serve the app until Ctrl-C; prints the address."""
    path = scene_path or scenes.scenes_dir() / DEFAULT_SCENE
    scene = scenes.load(path)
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
