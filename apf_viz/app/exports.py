"""Exports from the app: trajectories (CSV, JSON), the flight's scene with its edits
(TOML, which ``apf-viz run`` replays), screenshots (PNG) and videos (MP4).

Each file is written under the exports folder with a name the app makes (scene,
planner, time: nothing the browser sends chooses a path) and sent to the browser that
asked as a download. The world is read on the runner's thread (:meth:`Runner.call`),
so an export is one consistent instant of the flight.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import viser

from apf_viz.app.snapshot import Snapshot
from apf_viz.output import export
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.scene import Scene

RENDER_TIMEOUT_S = 30.0
"""How long a screenshot waits for the browser's renderer, s (headless software
rendering takes up to about 13 s for its first frame)."""


class Exporter:
    """Writes and sends exports.

    Args:
        folder: where files are written (made when first needed).
        call: runs a function on the runner's thread and returns its result
            (:meth:`apf_viz.app.runner.Runner.call`).
        snapshot: the newest snapshot.
        view_size: a client's view size, px (None: as its camera reports it).
        hold: keeps the view as drawn while a screenshot renders, and yields the
            snapshot it shows (:meth:`apf_viz.app.server.App.held`); None: the view
            is not held, and the legend tells of the newest snapshot.
    """

    def __init__(self, folder: Path, call: Callable[[Callable[[Any], Any]], Any], snapshot: Callable[[], Snapshot],
                 view_size: Callable[[Any], tuple[int, int] | None] | None = None,
                 hold: Callable[[], contextlib.AbstractContextManager[Snapshot]] | None = None):  # fmt: skip
        self.folder = Path(folder)
        self._call = call
        self._snapshot = snapshot
        self._view_size = view_size
        self._hold = hold

    @staticmethod
    def slug(scene: Scene) -> str:
        """A file-name-safe short form of the scene's name."""
        return re.sub(r"[^A-Za-z0-9]+", "_", scene.name).strip("_").lower()[:48] or "scene"

    def name(self, scene: Scene, planner: str, suffix: str) -> Path:
        """A new file under :attr:`folder`: scene, planner (or ``compare``), time."""
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        base = f"{self.slug(scene)}_{planner}_{stamp}"
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{base}{suffix}"
        k = 1
        while path.exists():
            path = self.folder / f"{base}-{k}{suffix}"
            k += 1
        return path

    def trajectory(self, fmt: str) -> tuple[Path, bytes]:
        """The current run(s) as CSV or JSON, written under :attr:`folder`; its path and bytes."""

        def read(r: Any) -> tuple:
            spans = r.spans()  # a planner switched mid-flight: each stretch under its own planner
            flown = "+".join(dict.fromkeys(x.vehicle.planner for x in spans))
            world = r.world
            # The scene the flight began in, with its edits: the record replays (apf-viz run).
            return spans, world.sim_params, r.flight.scene(), ("compare" if world.compare else flown)

        results, sim, scene, who = self._call(read)
        results = [dataclasses.replace(x, vehicle=dataclasses.replace(x.vehicle, scene=scene)) for x in results]
        text = export.trajectory_csv(results) if fmt == "csv" else export.trajectory_json(results, sim)
        path = self.name(scene, who, f".{fmt}")
        data = text.encode("utf-8")
        path.write_bytes(data)
        return path, data

    def replay_scene(self) -> tuple[Path, bytes]:
        """The scene the current flight began in, with every edit made since in
        ``[[edits]]`` (TOML), written under :attr:`folder`: ``apf-viz run FILE`` (or
        ``compare``) flies it again, edit for edit; its path and bytes."""

        def read(r: Any) -> tuple:
            world = r.world
            return r.flight.scene(), ("compare" if world.compare else world.planner)

        scene, who = self._call(read)
        path = self.name(scene, who, ".toml")
        data = scenes.dumps(scene).encode("utf-8")
        path.write_bytes(data)
        return path, data

    def send_replay_scene(self, client: viser.ClientHandle | None) -> Path:
        path, data = self.replay_scene()
        if client is not None:
            client.send_file_download(path.name, data, save_immediately=True)
            client.add_notification("Flight exported as a scene", f"Written to {path}: apf-viz run {path.name} flies "
                                    "it again, edits and all", auto_close_seconds=8.0)  # fmt: skip
        return path

    def video(self, progress: Any = None) -> tuple[Path, bytes]:
        """The current flight seen from above as an MP4 (:func:`apf_viz.output.video.write_video`,
        as ``apf-viz run --video`` writes it), written under :attr:`folder`: read on the
        runner's thread, drawn on this one; its path and bytes."""
        from apf_viz.output import video

        def read(r: Any) -> tuple:
            world = r.world
            return r.flight.scene(), r.results(), world.planner, ("compare" if world.compare else world.planner)

        scene, results, planner, who = self._call(read)
        path = self.name(scene, who, ".mp4")
        video.write_video(path, scene, results, map_planner=planner, progress=False)
        return path, path.read_bytes()

    def send_video(self, client: Any) -> Path | None:
        """Write the video and send it to ``client``, saying so in one notification
        (a spinner while it is drawn: seconds per minute of flight)."""
        from apf_viz.app.toasts import Notice

        notice = Notice(client)
        notice.show("Writing the video", "The flight so far, seen from above, 20 frames per simulated second",
                    loading=True)  # fmt: skip
        try:
            path, data = self.video()
        except (OSError, ValueError) as e:
            notice.show("Video not written", str(e)[:300], color="red", seconds=8.0)
            return None
        if client is not None:
            client.send_file_download(path.name, data, save_immediately=True)
        notice.show("Video exported", f"Written to {path}", seconds=6.0)
        return path

    def send_trajectory(self, fmt: str, client: viser.ClientHandle | None) -> Path:
        path, data = self.trajectory(fmt)
        if client is not None:
            client.send_file_download(path.name, data, save_immediately=True)
            client.add_notification("Trajectory exported", f"Written to {path}", auto_close_seconds=5.0)
        return path

    def screenshot(self, client: Any, width: int | None = None, height: int | None = None) -> tuple[Path, bytes]:
        """A PNG of ``client``'s view from its browser's renderer, written under
        :attr:`folder`; by default the size of the view in that browser, px: its canvas
        times the device pixel ratio, whatever its frame rate (1280 x 720 if it has not
        reported one)."""
        from PIL import Image

        size = self._view_size(client) if self._view_size is not None else None
        view_w, view_h = size or _view_size(client)
        width, height = width or view_w, height or view_h
        held = self._hold() if self._hold is not None else contextlib.nullcontext(self._snapshot())
        with held as snap:  # the frame drawn at the click, its legend of the same snapshot
            image = client.get_render(height=height, width=width, transport_format="png", timeout=RENDER_TIMEOUT_S)
        image = np.asarray(image)
        if snap.compare:  # which colour is which planner, and how each ended
            image = with_legend(image, snap)
        buf = io.BytesIO()
        # zlib's fastest level: a 1280 x 800 view in some 40 ms, not matplotlib's 110 (the
        # same pixels, lossless either way; the file some 30 % larger).
        Image.fromarray(np.ascontiguousarray(image).astype(np.uint8)).save(buf, format="png", compress_level=1)
        data = buf.getvalue()
        path = self.name(snap.scene, "compare" if snap.compare else snap.planner, ".png")
        path.write_bytes(data)
        return path, data

    def send_screenshot(self, client: Any) -> Path | None:
        if client is None:
            return None
        try:
            path, data = self.screenshot(client)
        except TimeoutError:
            client.add_notification(
                "Screenshot failed",
                f"The browser did not render a frame within {RENDER_TIMEOUT_S:.0f} s "
                "(a tab in the background does not render). Nothing was written.",
                color="red",
                auto_close_seconds=8.0,
            )
            return None
        client.send_file_download(path.name, data, save_immediately=True)
        client.add_notification("Screenshot exported", f"Written to {path}", auto_close_seconds=5.0)
        return path


def _view_size(client: Any) -> tuple[int, int]:
    """The width and height of ``client``'s 3D view, px, as its camera last reported them
    (1280 x 720 before it has). A slow browser reports a smaller size (see
    :meth:`apf_viz.app.camera.Cameras.view_size`, which the app uses)."""
    try:
        w, h = int(client.camera.image_width), int(client.camera.image_height)
    except (AssertionError, AttributeError):  # viser asserts that the camera has reported
        return 1280, 720
    return (w, h) if w > 0 and h > 0 else (1280, 720)


def legend_lines(snap: Snapshot) -> list[tuple[tuple[int, int, int], str]]:
    """The screenshot's legend in compare mode: each planner's colour, and its outcome
    and time ("khatib: settling into a local minimum at 19.9 s", "zhu: flying, 12.0 s")."""
    out = []
    for v in snap.vehicles:
        state = f"{v.label} at {v.ended_at:.1f} s" if v.ended_at is not None else f"flying, {snap.t:.1f} s"
        out.append((v.color, f"{v.planner}: {state}"))
    return out


def with_legend(image: np.ndarray, snap: Snapshot) -> np.ndarray:
    """``image`` ``(H, W, 3 or 4)`` uint8 with the compare legend (:func:`legend_lines`)
    drawn in its top-left corner: a swatch of each planner's colour and its line of text."""
    from matplotlib import font_manager
    from PIL import Image, ImageDraw, ImageFont

    picture = Image.fromarray(np.ascontiguousarray(image[..., :3]).astype(np.uint8))
    size = max(11, picture.height // 50)
    font = ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)
    lines = legend_lines(snap)
    pad, gap = size // 2, size // 3
    width = max(int(font.getlength(text)) for _, text in lines) + size + 3 * pad
    height = len(lines) * (size + gap) + 2 * pad
    draw = ImageDraw.Draw(picture, "RGBA")
    draw.rectangle((pad, pad, pad + width, pad + height), fill=(255, 255, 255, 225), outline=(120, 120, 120, 255))
    for k, (colour, text) in enumerate(lines):
        top = 2 * pad + k * (size + gap)
        draw.rectangle((2 * pad, top, 2 * pad + size, top + size), fill=(*colour, 255))
        draw.text((3 * pad + size, top - size // 8), text, font=font, fill=(20, 20, 20, 255))
    return np.asarray(picture)
