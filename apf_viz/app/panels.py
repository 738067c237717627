"""The GUI panels: inputs become runner commands; the status panel reads snapshots.

Every callback only builds a command and submits it (viser runs ``def`` callbacks in a
thread pool, concurrently); reading the world for a download goes through the
runner's ``call``, which runs on the runner's thread. Values set here from a snapshot
(after a scene load or a planner change) fire callbacks without a client, which are
ignored, so the GUI never echoes a stale value back to the runner.

:class:`Panels` is given the few things it needs (the GUI, the runner's ``submit``
and ``call``, the newest snapshot, the view's state and surface, the exporter); it
knows nothing of the server that wires them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from apf_viz import scene as scenes
from apf_viz.app import commands as cmd
from apf_viz.app.commands import Command, Reply, reply_to
from apf_viz.app.exports import Exporter
from apf_viz.app.snapshot import Snapshot
from apf_viz.app.surface import Surface
from apf_viz.app.view import ARROW_COLORS, ground_point
from apf_viz.app.viewstate import ViewState
from apf_viz.checks import brief
from apf_viz.controller import MAX_TILT_DEG
from apf_viz.planners import PLANNERS
from apf_viz.scene import Scene, SceneError


@dataclass(frozen=True)
class SliderSpec:
    key: str
    label: str
    low: float
    high: float
    step: float
    unit: str


SLIDERS: tuple[SliderSpec, ...] = (
    SliderSpec("k_a", "k_a attraction", 0.01, 3.0, 0.01, "N/m"),
    SliderSpec("d_l", "d_l saturation", 1.0, 60.0, 0.5, "m"),
    SliderSpec("k_r", "K_r repulsion", 0.0, 3000.0, 10.0, "N m^2"),
    SliderSpec("eta", "eta repulsion", 0.0, 60000.0, 250.0, "N m^3"),
    SliderSpec("d_o", "d_o range", 1.0, 40.0, 0.5, "m"),
    SliderSpec("robot_width", "robot width", 0.0, 40.0, 0.5, "m"),
    SliderSpec("zhu_agents", "Zhu agents", 0, 6, 1, ""),
    SliderSpec("zhu_agent_radius", "Zhu agent radius", 0.5, 10.0, 0.1, "m"),
    SliderSpec("damping", "damping xi", 0.0, 10.0, 0.1, "N s/m"),
    SliderSpec("sensing_range", "sensing range", 1.0, 100.0, 1.0, "m"),
)
"""The planner sliders; each is shown while the chosen planner uses its key."""

MODES = ("Drag", "Add obstacle", "Delete")
"""Edit modes: drag obstacles, start and goal (a click selects); a click on the
ground adds an obstacle; a click on an obstacle deletes it."""


def _plot(gui, title: str, *curves: tuple[str, str]) -> viser.GuiUplotHandle:
    """A uPlot of ``curves`` (label, colour) against simulated time, s."""
    series = ({"label": "t [s]"}, *({"label": label, "stroke": color} for label, color in curves))
    data = tuple(np.zeros(1) for _ in series)
    return gui.add_uplot(data=data, series=series, title=title, aspect=2.0, scales={"x": {"time": False}})


MESSAGE_CHARS = 300
"""A notification's text is cut to this many characters (the file and key come first)."""


def readable(text: str) -> str:
    """``text`` cut to :data:`MESSAGE_CHARS` for a notification."""
    return text if len(text) <= MESSAGE_CHARS else text[: MESSAGE_CHARS - 3] + "..."


def _swatch(rgb: tuple[int, int, int]) -> str:
    return f'<span style="color: rgb{rgb}; font-size: 1.2em">&#9632;</span>'


class Panels:
    """The GUI of one app (shared by every client: ``server.gui``).

    Args:
        gui: where the panels go (``server.gui``).
        submit: queues a command for the runner.
        call: runs a function on the runner's thread and returns its result.
        snapshot: the newest snapshot.
        state: the view's options and selection.
        surface: the surface the view shows now, if any.
        exporter: writes and sends the exports.
        scene_path: the file the app opened, listed in the scene dropdown.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        *,
        submit: Callable[[Command], None],
        call: Callable[[Callable[[Any], Any]], Any],
        snapshot: Callable[[], Snapshot],
        state: ViewState,
        surface: Callable[[], Surface | None],
        exporter: Exporter,
        scene_path: Path | None = None,
    ):
        self._submit = submit
        self._call = call
        self._state = state
        self._surface = surface
        self._exporter = exporter
        snap = snapshot()
        self._planner_synced: tuple | None = None
        self._status_seq = -1
        self._plotted, self._plotted_at = 0, 0.0
        self._status_messages: tuple[str, ...] = ()
        self._status_at = 0.0

        with gui.add_folder("Simulation"):
            self.transport = gui.add_button_group("Run", ("Play", "Pause", "Step", "Reset"))
            self.speed = gui.add_slider("Speed (x real time)", 0.1, 20.0, 0.1, snap.speed)
            self.planner = gui.add_dropdown("Planner", tuple(PLANNERS), initial_value=snap.planner)
            self.compare = gui.add_checkbox("Compare all planners", snap.compare)

        with gui.add_folder("Status"):
            self.status = gui.add_markdown("")
            self.plot_attitude = _plot(gui, "Attitude", ("roll [deg]", "#e74c3c"), ("pitch [deg]", "#3498db"))
            self.plot_speed = _plot(gui, "Speed and force", ("speed [m/s]", "#2ecc71"), ("|F| [N]", "#f1c40f"))

        with gui.add_folder("Gains"):
            self.sliders: dict[str, viser.GuiSliderHandle] = {}
            for spec in SLIDERS:
                value = getattr(snap.params, spec.key)
                label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
                value = min(max(value if math.isfinite(value) else spec.high, spec.low), spec.high)
                self.sliders[spec.key] = gui.add_slider(label, spec.low, spec.high, spec.step, value)
            self.tilt = gui.add_slider("max tilt [deg]", 1.0, MAX_TILT_DEG, 1.0, snap.controller.max_tilt_deg)

        with gui.add_folder("Edit"):
            self.mode = gui.add_dropdown("Click mode", MODES, initial_value=MODES[0])
            self.radius = gui.add_slider("New obstacle radius [m]", 0.2, 10.0, 0.1, 0.5)
            self.delete = gui.add_button("Delete selected obstacle", disabled=True)
            self.scene_names: dict[str, Path | Scene] = dict(scenes.shipped())
            """The scenes to pick, by entry: a file, or a scene uploaded in this session."""
            if scene_path is not None and scene_path.stem not in self.scene_names:
                self.scene_names[scene_path.stem] = scene_path
            initial = scene_path.stem if scene_path is not None else next(iter(self.scene_names))
            self.scene_pick = gui.add_dropdown("Scene", tuple(self.scene_names), initial_value=initial)
            self.reload = gui.add_button("Reload scene", icon=viser.Icon.REFRESH)
            self.upload = gui.add_upload_button("Upload scene (TOML)", icon=viser.Icon.UPLOAD, mime_type=".toml")
            self.download = gui.add_button("Download scene (TOML)", icon=viser.Icon.DOWNLOAD)

        with gui.add_folder("View"):
            legend = " ".join(f"{_swatch(c)} {k}" for k, c in ARROW_COLORS.items())
            gui.add_markdown(f"Force arrows: {legend}")
            self.arrow_boxes = {k: gui.add_checkbox(f"{k} arrows", True) for k in ARROW_COLORS}
            opt = state.options
            self.arrow_scale = gui.add_slider("Arrow length [m/N]", 0.05, 5.0, 0.05, opt.arrow_scale)
            self.vehicle_scale = gui.add_slider("Vehicle drawn x", 1.0, 20.0, 0.5, opt.vehicle_scale)
            self.surface = gui.add_checkbox("Potential surface", opt.surface)
            self.depth = gui.add_slider("Surface depth [m]", 2.0, 60.0, 1.0, opt.surface_depth)
            self.resolution = gui.add_slider("Surface grid", 21, 251, 10, opt.surface_resolution)
            self.sensing = gui.add_checkbox("Sensing range", opt.sensing)
            self.trails = gui.add_checkbox("Trails", opt.trails)
            gui.add_markdown(f"Surface marks: {_swatch((220, 20, 60))} local minimum {_swatch((255, 165, 0))} saddle")

        with gui.add_folder("Export"):
            self.export_csv = gui.add_button("Trajectory CSV", icon=viser.Icon.FILE_SPREADSHEET)
            self.export_json = gui.add_button("Trajectory JSON", icon=viser.Icon.FILE_CODE)
            self.export_png = gui.add_button("Screenshot PNG", icon=viser.Icon.CAMERA)
            self.export_note = gui.add_markdown(f"Files are also written to `{exporter.folder}`.")

        self._bind()

    # Events -> commands -----------------------------------------------------------------

    def _bind(self) -> None:
        submit, state = self._submit, self._state

        def bounded(slider: viser.GuiSliderHandle) -> float:
            """The slider's value within its range: a number typed into its box can lie
            outside, and the box then shows the nearest end, which is what is applied."""
            value = slider.value
            inside = min(max(value, slider.min), slider.max) if math.isfinite(value) else slider.max
            if inside != value:
                slider.value = inside
            return inside

        def from_user(fn: Callable[[Any], None]) -> Callable[[Any], None]:
            def cb(event: Any) -> None:
                if event.client is not None:  # not a value set here from a snapshot
                    fn(event)

            return cb

        @self.transport.on_click
        def _(event) -> None:
            value = self.transport.value
            submit({"Play": cmd.Play(), "Pause": cmd.Pause(), "Step": cmd.Step(0.1), "Reset": cmd.Reset()}[value])

        self.speed.on_update(from_user(lambda e: submit(cmd.SetSpeed(bounded(self.speed), reply=self.reply(e)))))
        self.planner.on_update(from_user(lambda e: submit(cmd.SetPlanner(self.planner.value, reply=self.reply(e)))))
        self.compare.on_update(from_user(lambda e: submit(cmd.SetCompare(self.compare.value))))
        for key, slider in self.sliders.items():
            slider.on_update(
                from_user(lambda e, k=key, s=slider: submit(cmd.SetParam(k, bounded(s), reply=self.reply(e))))
            )
        self.tilt.on_update(from_user(lambda e: submit(cmd.SetParam("max_tilt_deg", bounded(self.tilt),
                                                                     reply=self.reply(e)))))  # fmt: skip

        @self.mode.on_update
        def _(event) -> None:
            if self.mode.value != "Drag":
                self.select(None)

        @self.delete.on_click
        def _(event) -> None:
            selected = state.selected
            if selected is not None:
                submit(cmd.DeleteObstacle(selected, reply=self.reply(event)))
                self.select(None)

        def load_picked(event: Any) -> None:
            entry = self.scene_names[self.scene_pick.value]
            try:
                scene = entry if isinstance(entry, Scene) else scenes.load(entry)
            except SceneError as e:
                say = self.reply(event)
                if say is not None:
                    say("Scene not loaded", readable(str(e)))
                return
            what = str(entry if isinstance(entry, Path) else scene.name)
            self.open_scene(scene, self.scene_pick.value, what, getattr(event, "client", None))

        self.scene_pick.on_update(from_user(load_picked))
        self.reload.on_click(load_picked)  # the picked scene as its file has it, edits undone

        @self.upload.on_upload
        def _(event) -> None:
            file = self.upload.value
            # viser keeps the last upload as the button's value, bytes and all, until the next
            # one: drop them (a refused upload of many MB would otherwise stay in memory).
            self.upload._impl.value = viser.UploadedFile(name="", content=b"")
            self.upload_scene(file.name, file.content, event.client)

        @self.download.on_click
        def _(event) -> None:
            name, text = self._call(lambda r: (Exporter.slug(r.scene()), scenes.dumps(r.scene())))
            if event.client is not None:
                event.client.send_file_download(f"{name}.toml", text.encode("utf-8"), save_immediately=True)

        @self.export_csv.on_click
        def _(event) -> None:
            self._exporter.send_trajectory("csv", event.client)

        @self.export_json.on_click
        def _(event) -> None:
            self._exporter.send_trajectory("json", event.client)

        @self.export_png.on_click
        def _(event) -> None:
            self._exporter.send_screenshot(event.client)

        for kind, box in self.arrow_boxes.items():
            box.on_update(lambda e, k=kind, b=box: state.show_arrow(k, bool(b.value)))

        def setter(attr: str, slider: viser.GuiSliderHandle, cast: Callable[[float], Any] = float) -> None:
            slider.on_update(lambda e: state.update(**{attr: cast(bounded(slider))}))

        def toggle(attr: str, box: viser.GuiCheckboxHandle) -> None:
            box.on_update(lambda e: state.update(**{attr: bool(box.value)}))

        setter("arrow_scale", self.arrow_scale)
        setter("vehicle_scale", self.vehicle_scale)
        toggle("surface", self.surface)
        setter("surface_depth", self.depth)
        setter("surface_resolution", self.resolution, int)
        toggle("sensing", self.sensing)
        toggle("trails", self.trails)

    def ground_clicked(self, origin: np.ndarray, direction: np.ndarray, client: Any) -> None:
        """A click on the scene along the ray ``origin + s direction``: in add-obstacle
        mode, an obstacle where it meets the ground."""
        if self.mode.value != "Add obstacle":
            return
        hit = ground_point(np.asarray(origin), np.asarray(direction))
        if hit is None:
            return
        self._submit(cmd.AddObstacle(float(hit[0]), float(hit[1]), float(self.radius.value), reply=reply_to(client)))

    def obstacle_clicked(self, oid: int, client: Any) -> None:
        """A click on obstacle ``oid``: delete it in delete mode, else select it."""
        if self.mode.value == "Delete":
            self._submit(cmd.DeleteObstacle(oid, reply=reply_to(client)))
        elif self.mode.value == "Drag":
            self.select(None if self._state.selected == oid else oid)

    def open_scene(self, scene: Scene, source: str, what: str, client: Any) -> bool:
        """Open ``scene`` in the runner now. ``client`` (if any) sees a "Loading scene"
        notification that becomes "Scene loaded" when the world is replaced, or "Scene
        not loaded" (``what`` names it) when it is refused, and then the world is as it
        was: the runner either loads it whole or not at all, and a load it had not
        started when the wait ran out never happens (:meth:`Runner.call`)."""
        note = None
        if client is not None:
            note = client.add_notification("Loading scene", readable(f"{what}: {len(scene.obstacles):,} obstacles"),
                                           loading=True, with_close_button=False)  # fmt: skip
        try:
            self._call(lambda r: r.load(scene, source))
        except (ValueError, OverflowError, MemoryError, TimeoutError, RuntimeError) as e:
            if note is not None:
                note.title, note.body, note.color = "Scene not loaded", readable(f"{what}: cannot be flown: {e}"), "red"
                note.loading, note.with_close_button, note.auto_close_seconds = False, True, 8.0
            return False
        if note is not None:
            note.title, note.body = "Scene loaded", readable(f"{what}: {scene.name}")
            note.loading, note.with_close_button, note.auto_close_seconds = False, True, 4.0
        self.select(None)
        return True

    def upload_scene(self, name: str, content: bytes, client: Any) -> bool:
        """Open the uploaded scene file ``name`` of ``content``: read by the scene
        file's rules and limits (:func:`apf_viz.scene.from_bytes`), then loaded by the
        runner, and listed in the scene dropdown. ``client`` is told what came of it."""
        shown = brief(name, 60)
        try:
            scene = scenes.from_bytes(content, source=shown)
        except SceneError as e:
            say = reply_to(client)
            if say is not None:
                say("Scene not loaded", readable(str(e)))
            return False
        entry = f"{brief(Path(name).stem, 48)} (uploaded)"
        if not self.open_scene(scene, entry, shown, client):
            return False
        self.scene_names[entry] = scene
        self.scene_pick.options = tuple(self.scene_names)
        return True

    def select(self, oid: int | None) -> None:
        self._state.select(oid)
        self.delete.disabled = oid is None

    @staticmethod
    def reply(event: Any) -> Reply | None:
        return reply_to(getattr(event, "client", None))

    # Snapshot -> status -------------------------------------------------------------------

    def update(self, snap: Snapshot) -> None:
        """Status text, plots, and (after a load or a planner change) the inputs."""
        sync = (snap.planner, snap.compare, snap.loads)
        if sync != self._planner_synced:
            self._planner_synced = sync
            uses = set(PLANNERS[snap.planner].uses)
            for key, slider in self.sliders.items():
                slider.visible = key in uses
                value = getattr(snap.params, key)
                if math.isfinite(value):
                    slider.value = min(max(value, slider.min), slider.max)
            self.tilt.value = min(max(snap.controller.max_tilt_deg, self.tilt.min), self.tilt.max)
            self.planner.value = snap.planner
            self.compare.value = snap.compare
            name = snap.source
            if name in self.scene_names:
                self.scene_pick.value = name
        if snap.seq == self._status_seq:
            return
        self._status_seq = snap.seq
        now = time.monotonic()
        messages = tuple(v.message for v in snap.vehicles)
        if messages == self._status_messages and now - self._status_at < 0.1:
            return  # the text at 10 Hz (an outcome at once): each change re-renders it in every browser
        self._status_messages, self._status_at = messages, now
        p = snap.primary
        goal = np.asarray(snap.scene.goal)
        lines = [
            f"**{PLANNERS[snap.planner].title}**  ",
            f"t = {snap.t:.1f} s ({'playing' if snap.playing else 'paused'}, x{snap.rate:.1f} achieved)  ",
            f"distance to goal {math.hypot(*(p.xy - goal)):.1f} m, |F| = {p.force:.2f} N, "
            f"U = {p.potential:.1f} J, speed {p.speed:.2f} m/s  ",
        ]
        for v in snap.vehicles:
            lines.append(f"{_swatch(v.color)} {v.planner}: {v.message}  ")
        s = self._surface()
        if s is not None and self._state.options.surface:
            where = ", ".join(f"({x:.1f}, {y:.1f})" for x, y in s.minima[:4])
            lines.append(f"Surface: {len(s.minima)} local minima{' at ' + where if where else ''}, "
                         f"{len(s.saddles)} saddles  ")  # fmt: skip
        self.status.content = "\n".join(lines)
        h = snap.history
        shrank = len(h) < self._plotted  # a reset or a new scene: clear the old curves at once
        if len(h) != self._plotted and (shrank or now - self._plotted_at >= 0.2):  # plots at 5 Hz at most
            self.plot_attitude.data = (h.t, h.roll, h.pitch)
            self.plot_speed.data = (h.t, h.speed, h.force)
            self._plotted, self._plotted_at = len(h), now
