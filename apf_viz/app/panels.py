"""The GUI panels: inputs become runner commands; the status panel reads snapshots.

Every callback only builds a command and submits it (viser runs ``def`` callbacks in a
thread pool, concurrently); reading the world for a download goes through the
runner's ``call``, which runs on the runner's thread. Values set here from a snapshot
(after a scene load or a planner change) fire callbacks without a client, which are
ignored, so the GUI never echoes a stale value back to the runner.

:class:`Panels` is given the few things it needs (the GUI, the runner's ``submit``
and ``call``, the newest snapshot, the view's state and map, the exporter, the
cameras, the upload toasts); it knows nothing of the server that wires them.
"""

from __future__ import annotations

import dataclasses
import html
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import viser

from apf_viz.app import commands as cmd
from apf_viz.app.camera import PRESETS, Cameras
from apf_viz.app.commands import Command, Reply, reply_to
from apf_viz.app.exports import Exporter
from apf_viz.app.snapshot import Snapshot
from apf_viz.app.toasts import Notice, UploadToasts
from apf_viz.app.view import (
    MINIMUM_COLOR,
    OBSTACLE_COLOR,
    SADDLE_COLOR,
    SELECTED_COLOR,
    UNKNOWN_COLOR,
    UNKNOWN_OPACITY,
    ground_point,
)
from apf_viz.app.viewstate import ViewOptions, ViewState
from apf_viz.checks import brief, printable
from apf_viz.flight.simulation import Outcome
from apf_viz.output.colours import ARROW_COLORS
from apf_viz.output.maps import EDGE_COLOR, TRAP_COLORS, Drawn
from apf_viz.planning import PLANNERS
from apf_viz.vehicle.controller import MAX_TILT_DEG
from apf_viz.vehicle.quadrotor import S
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.scene import Scene, SceneError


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
"""The planner's gains; each is shown while the chosen planner uses its key."""
TILT = SliderSpec("max_tilt_deg", "max tilt", 1.0, MAX_TILT_DEG, 1.0, "deg")
"""The controller's tilt limit, in the Gains panel too."""

MODES = ("Drag", "Add obstacle", "Delete")
"""Edit modes: drag obstacles, start and goal (a click selects); a click on the
ground adds an obstacle; a click on an obstacle deletes it."""
MAP_FORMS = ("Heat map", "3D surface")
"""How the potential is drawn: on the ground, or as a surface hung below it."""
NOT_A_NUMBER_S = 1.0
"""How long, s, a gain's box must hold the same text before the app corrects it: text
that is not a number is reported and the box shows the gain again; a number beyond
the slider's range shows the range's end, which was applied (a number being typed,
"-" or "0." on the way to "0.5", is not interrupted)."""


def _plot(gui, title: str, *curves: tuple[str, str]) -> viser.GuiUplotHandle:
    """A uPlot of ``curves`` (label, colour) against simulated time, s."""
    series = ({"label": "t [s]"}, *({"label": label, "stroke": color} for label, color in curves))
    data = tuple(np.zeros(1) for _ in series)
    return gui.add_uplot(data=data, series=series, title=title, aspect=2.0, scales={"x": {"time": False}})


MESSAGE_CHARS = 300
"""A notification's text is cut to this many characters (the file and key come first)."""


def readable(text: str) -> str:
    """``text`` cut to :data:`MESSAGE_CHARS` for a notification, its unprintable
    characters escaped (:func:`~apf_viz.checks.printable`)."""
    text = printable(text)
    return text if len(text) <= MESSAGE_CHARS else text[: MESSAGE_CHARS - 3] + "..."


def _swatch(rgb: tuple[int, int, int]) -> str:
    return f'<span style="color: rgb{rgb}; font-size: 1.2em">&#9632;</span>'


def _count(n: int, one: str, many: str) -> str:
    """``n`` and the noun, singular or plural: "1 local minimum", "2 saddles"."""
    return f"{n} {one if n == 1 else many}"


def _text(s: str) -> str:
    """``s`` safe to show in markdown: no HTML, no markdown syntax (a scene's name and
    description come from its file, which anyone may upload)."""
    return re.sub(r"([\\`*_{}\[\]()#+\-!|~>])", r"\\\1", html.escape(s, quote=False))


def _number(value: float) -> str:
    """A gain as its box shows it."""
    return f"{value:g}" if math.isfinite(value) else str(value)


def scene_info(scene: Scene, source: str, changes: str = "", loaded: Scene | None = None) -> str:
    """The Scene panel: the scene's name, description and stated outcomes (markdown),
    and the page's title, which names the app and the scene. After edits (``changes``,
    in words) it says so first, and that the description and outcomes are those of the
    scene as it was loaded (``loaded``), which the edits may have made untrue."""
    name = scene.name or source or "scene"
    shown = loaded if loaded is not None else scene
    lines = [f"<title>apf-viz: {html.escape(name)}</title>", "", f"**{_text(name)}**", ""]
    if changes:
        lines += [f"**Edited**: {_text(changes)}. As loaded, the scene was described so:", ""]
    body = re.sub(r"Expected outcomes:.*", "", shown.description).strip()
    if body:
        lines += [" ".join(_text(p) for p in body.split()), ""]
    stated = scenes.stated_outcomes(shown)
    if stated:
        outcomes = ", ".join(f"{_text(p)} {_text(o.replace('_', ' '))}" for p, o in stated.items())
        lines.append(f"Stated outcomes{' (as loaded)' if changes else ''}: {outcomes}.")
    if source:
        lines.append(f"  \nFrom {_text(source)}.")
    return "\n".join(lines)


def _dot(rgb: tuple[int, int, int], glyph: str = "&#9679;", opacity: float = 1.0) -> str:
    return f'<span style="color:rgb{rgb}; opacity:{opacity:g}; font-size:1.15em">{glyph}</span>'


def key_html(snap: Snapshot, drawn: Drawn | None, options: ViewOptions) -> str:
    """The Key (HTML): what each mark, colour and arrow on the canvas is, in words; in
    compare mode each planner's colour and outcome; the map's colour bar."""
    mine = snap.primary.color
    discs = " / ".join(f"{_dot(q.color, '&#11044;', 0.45)} {q.discs} ({q.name})" for q in PLANNERS.values() if q.discs)
    steering = ", ".join(q.name for q in PLANNERS.values() if q.steers)
    items = [
        f"{_dot((52, 152, 219))} start",
        f"{_dot((46, 204, 64))} goal",
        f"{_dot(OBSTACLE_COLOR, '&#9646;')} obstacle, sensed",
        f"{_dot(UNKNOWN_COLOR, '&#9646;', UNKNOWN_OPACITY + 0.2)} obstacle, not yet sensed (pale, see-through)",
        f"{_dot(SELECTED_COLOR, '&#9646;')} obstacle, selected",
        f"{_dot((150, 150, 150), '&#9711;')} obstacle's base ring: click or drag it",
        f"{_dot(mine, '&#9711;')} sensing ring (its range)",
        discs,
        *(f"{_dot(c, '&#10230;')} {k} force" for k, c in ARROW_COLORS.items()),
        f"{_dot(TRAP_COLORS[0], '&#9632;')} basin: starts that end in a minimum",
        f"{_dot(MINIMUM_COLOR)} local minimum {_dot(SADDLE_COLOR)} saddle",
        f"{_dot(mine, '&#9473;')} route of {steering}",
        f"{_dot(mine, '&#9473;')} trail, {_dot(mine, '&#9473;', 0.4)} before the last edit",
    ]
    cells = "".join(f"<div>{item}</div>" for item in items)
    parts = ['<div style="font-size:0.75em; line-height:1.3; padding:0 0.6em 0.3em 0.6em">',
             f'<div style="display:grid; grid-template-columns:1fr 1fr; column-gap:0.5em">{cells}</div>']  # fmt: skip
    rows = []
    for v in snap.vehicles:
        state = f"{v.label} at {v.ended_at:.1f} s" if v.ended_at is not None else "flying"
        rows.append(f"<div>{_dot(v.color, '&#9632;')} <b>{html.escape(v.planner)}</b>: {html.escape(state)}</div>")
    title = "Planners (each in its colour, a ring round it)" if snap.compare else "Planner"
    parts.append(
        f'<div style="margin-top:0.3em"><i>{title}</i></div>'
        f'<div style="display:grid; grid-template-columns:1fr 1fr; column-gap:0.5em">{"".join(rows)}</div>'
    )
    if drawn is not None and options.surface:
        parts.append(colour_bar_html(drawn, options, compact=True))
    parts.append("</div>")
    return "".join(parts)


BUSY_SHARE = 0.8
"""Below this share of the speed asked for, the status says the machine is busy: the
runner flies as fast as it can and never in bursts, so a loaded machine shows as a
lower real-time factor, said in words."""


def status_text(snap: Snapshot, drawn: Drawn | None, map_shown: bool = True) -> str:
    """The status panel's text (markdown) for ``snap`` and the map last ``drawn``."""
    p = snap.primary
    goal = np.asarray(snap.scene.goal)
    if not snap.flying:
        clock = "flight over"
    elif snap.playing and 0 < snap.rate < BUSY_SHARE * snap.speed:  # the flight keeps the pace it can afford
        clock = f"playing, x{snap.rate:.1f} of x{snap.speed:g} asked, the machine is busy"
    elif snap.playing:
        clock = f"playing, x{snap.rate:.1f} achieved"
    else:
        clock = "paused"
    title = PLANNERS[snap.planner].title
    head = f"**Compare mode**, details of **{snap.planner}** ({title})  " if snap.compare else f"**{title}**  "
    lines = [
        head,
        f"t = {snap.t:.1f} s ({clock})  ",
        f"distance to goal {math.hypot(*(p.xy - goal)):.1f} m, |F| = {p.force:.2f} N, "
        f"U = {p.potential:.1f} J, speed {p.speed:.2f} m/s  ",
    ]
    for v in snap.vehicles:
        lines.append(f"{_swatch(v.color)} {v.planner}: {v.message}  ")
        if v.guidance is not None and (v.outcome is Outcome.RUNNING or v.guidance.trapped_at is not None):
            lines.append(f"&nbsp;&nbsp;{v.planner} is {_text(v.guidance.text)}  ")
    if drawn is not None and map_shown:
        s, b = drawn.surface, drawn.basins
        where = ", ".join(f"({x:.1f}, {y:.1f})" for x, y in s.minima[:4])
        whose = f"Map, basins and plots of **{snap.planner}**" if snap.compare else "Map"
        share = b.trapped_share * 100
        trapped = f"{share:.0f} % of starts end in a minimum" if len(b.sinks) else "every start reaches the goal"
        lines.append(f"{whose}: {_count(len(s.minima), 'local minimum', 'local minima')}"
                     f"{' at ' + where if where else ''}, {_count(len(s.saddles), 'saddle', 'saddles')}; "
                     f"{trapped}  ")  # fmt: skip
    return "\n".join(lines)


def colour_bar_html(drawn: Drawn, options: ViewOptions, compact: bool = False) -> str:
    """The map's legend (HTML): the colour bar with values in J and what it shows in
    words (low to high potential, soft-clipped above a stated value), the basins' tints."""
    bar = drawn.colour_bar
    gradient = ", ".join(bar.stops)
    ticks = "".join(
        f'<span style="position:absolute; left:{100 * pos:.1f}%; transform:translateX(-{100 * pos:.0f}%)">'
        f"{value:,.0f}</span>"
        for pos, value in bar.ticks
    )
    parts = [
        '<div style="padding-top:0.3em">' if compact else '<div style="font-size:0.8em; padding:0 0.75em 0.5em">',
        "<div><i>Heat map: the potential U [J] of the chosen planner, low to high</i></div>",
        f'<div style="height:0.9em; border-radius:2px; background:linear-gradient(to right, {gradient})"></div>',
        f'<div style="position:relative; height:1.3em">{ticks}</div>',
        f'<div style="opacity:0.75">{html.escape(bar.note)}</div>',
    ]
    if options.basins:
        tints = TRAP_COLORS[: max(1, min(len(drawn.basins.sinks), len(TRAP_COLORS)))]
        swatches = " ".join(f'<span style="color:rgb{c}">&#9632;</span>' for c in tints)
        parts.append(f"<div>{swatches} starts that end in a local minimum (its basin); "
                     f'<span style="color:rgb{EDGE_COLOR}">&#9632;</span> leave the map</div>')  # fmt: skip
    parts.append("</div>")
    return "".join(parts)


@dataclass
class _Gain:
    """One gain in the Gains panel: a box that shows and takes its value (typed text
    reaches the app, which says when it is not a number) and a slider to drag it."""

    spec: SliderSpec
    box: viser.GuiTextHandle
    slider: viser.GuiMultiSliderHandle
    timer: threading.Timer | None = None

    @property
    def value(self) -> float:
        return float(self.slider.value[0])

    def show(self, value: float) -> float:
        """Show ``value`` (within the slider's range: the value applied); returns it."""
        inside = min(max(value if math.isfinite(value) else self.spec.high, self.spec.low), self.spec.high)
        self.slider.value = (inside,)
        self.box.value = _number(inside)
        return inside


class Panels:
    """The GUI of one app (shared by every client: ``server.gui``).

    Args:
        gui: where the panels go (``server.gui``).
        submit: queues a command for the runner.
        call: runs a function on the runner's thread and returns its result.
        snapshot: the newest snapshot.
        state: the view's options and selection.
        drawn: the map the view shows now, if any.
        exporter: writes and sends the exports.
        cameras: the clients' cameras (the View panel's presets).
        toasts: the upload toasts (a scene uploaded is reported in its toast).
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
        drawn: Callable[[], Drawn | None],
        exporter: Exporter,
        cameras: Cameras | None = None,
        toasts: UploadToasts | None = None,
        scene_path: Path | None = None,
        open_scene: Callable[[Scene, str], None] | None = None,
    ):
        self._submit = submit
        self._call = call
        self._open: Callable[[Scene, str], None] = open_scene or (lambda sc, src: call(lambda r: r.load(sc, src)))
        """Loads a scene in place of the world (:meth:`apf_viz.app.runner.Runner.open`)."""
        self._snapshot = snapshot
        self._state = state
        self._drawn = drawn
        self._exporter = exporter
        self._cameras = cameras or Cameras()
        self._toasts = toasts
        snap = snapshot()
        self._planner_synced: tuple | None = None
        self._status_seq = -1
        self._plotted, self._plotted_at = 0, 0.0
        self._status_messages: tuple[str, ...] = ()
        self._status_at = 0.0
        self._status_map: Drawn | None = None
        self._scene_shown: tuple | None = None
        self._history: tuple[int, int] | None = None

        with gui.add_folder("Key"):
            self.key = gui.add_html(key_html(snap, None, state.options))
        self._key = ""

        with gui.add_folder("Scene"):
            self.scene_info = gui.add_markdown(scene_info(snap.scene, snap.source))

        with gui.add_folder("Simulation"):
            self.transport = gui.add_button_group("Run", ("Play", "Pause", "Step", "Reset"))
            self.speed = gui.add_slider("Speed (x real time)", 0.1, 20.0, 0.1, snap.speed)
            self.planner = gui.add_dropdown("Planner", tuple(PLANNERS), initial_value=snap.planner,
                                            visible=not snap.compare)  # fmt: skip
            self.surface_of = gui.add_dropdown(
                "Surface of", tuple(PLANNERS), initial_value=snap.planner, visible=snap.compare,
                hint="Whose map, basins, plots and sensing circle are shown, and whose gains the sliders show",
            )  # fmt: skip
            self.compare = gui.add_checkbox("Compare all planners", snap.compare)

        with gui.add_folder("Status"):
            self.status = gui.add_markdown("")
            self.plot_attitude = _plot(gui, "Attitude", ("roll [deg]", "#e74c3c"), ("pitch [deg]", "#3498db"))
            self.plot_speed = _plot(gui, "Speed and force", ("speed [m/s]", "#2ecc71"), ("|F| [N]", "#f1c40f"))

        with gui.add_folder("Gains"):
            self.gains: dict[str, _Gain] = {}
            for spec in (*SLIDERS, TILT):
                value = getattr(snap.controller if spec is TILT else snap.params, spec.key)
                label = f"{spec.label} [{spec.unit}]" if spec.unit else spec.label
                inside = min(max(value if math.isfinite(value) else spec.high, spec.low), spec.high)
                box = gui.add_text(label, _number(inside), hint="A number; the slider below drags it")
                slider = gui.add_multi_slider("", spec.low, spec.high, spec.step, (inside,))
                self.gains[spec.key] = _Gain(spec, box, slider)
            self.tilt = self.gains[TILT.key]

        with gui.add_folder("Edit"):
            self.mode = gui.add_dropdown("Click mode", MODES, initial_value=MODES[0])
            self.radius = gui.add_slider("New obstacle radius [m]", 0.2, 10.0, 0.1, 0.5)
            self.obstacle_x = gui.add_number("Selected x [m]", 0.0, step=0.1, visible=False,
                                             hint="The selected obstacle's centre: type to move it")  # fmt: skip
            self.obstacle_y = gui.add_number("Selected y [m]", 0.0, step=0.1, visible=False)
            self.obstacle_r = gui.add_number("Selected radius [m]", 0.5, min=0.05, max=1000.0, step=0.1, visible=False)
            self._fields_shown: tuple | None = None
            self.delete = gui.add_button("Delete selected obstacle", disabled=True)
            self.undo = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP, disabled=True,
                                       hint="Undo the last edit (Ctrl+Z, or Cmd+Z)")  # fmt: skip
            self.redo = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP, disabled=True,
                                       hint="Make the edit undone again (Ctrl+Shift+Z or Ctrl+Y)")  # fmt: skip
            self.scene_names: dict[str, Path | Scene] = dict(scenes.shipped())
            """The scenes to pick, by entry: a file, or a scene uploaded in this session."""
            if scene_path is not None and scene_path.stem not in self.scene_names:
                self.scene_names[scene_path.stem] = scene_path
            initial = scene_path.stem if scene_path is not None else next(iter(self.scene_names))
            self.scene_pick = gui.add_dropdown("Scene", tuple(self.scene_names), initial_value=initial)
            reload_hint = "The picked scene as its file has it, edits undone; the planner stays"
            self.reload = gui.add_button("Reload scene", icon=viser.Icon.REFRESH, hint=reload_hint)
            self.upload = gui.add_upload_button("Upload scene (TOML)", icon=viser.Icon.UPLOAD, mime_type=".toml")
            self.download = gui.add_button("Download scene (TOML)", icon=viser.Icon.DOWNLOAD)
        self.commands = {
            "undo": gui.add_command("Undo the last edit", hotkey="Z", modifier="cmd/ctrl"),
            "redo": gui.add_command("Redo the edit undone", hotkey="Z", modifier="cmd/ctrl+shift"),
            "redo_y": gui.add_command("Redo (Y)", hotkey="Y", modifier="cmd/ctrl"),
        }

        with gui.add_folder("View"):
            opt = state.options
            self.camera = gui.add_button_group("Camera", PRESETS)
            self.surface = gui.add_checkbox("Potential map", opt.surface)
            self.map_form = gui.add_dropdown("Drawn as", MAP_FORMS, initial_value=MAP_FORMS[int(opt.relief)])
            self.contours = gui.add_checkbox("Contour lines", opt.contours)
            self.basins = gui.add_checkbox("Basins of attraction", opt.basins)
            self.field_arrows = gui.add_checkbox("Field arrows", opt.field_arrows)
            self.depth = gui.add_slider("Surface depth [m]", 2.0, 60.0, 1.0, opt.surface_depth)
            self.resolution = gui.add_slider("Surface grid", 21, 251, 10, opt.surface_resolution)
            self.arrow_boxes = {k: gui.add_checkbox(f"{k} arrows", True) for k in ARROW_COLORS}
            self.arrow_scale = gui.add_slider("Arrow length [m/N]", 0.05, 5.0, 0.05, opt.arrow_scale)
            self.vehicle_scale = gui.add_slider("Vehicle drawn x", 1.0, 20.0, 0.5, opt.vehicle_scale)
            self.sensing = gui.add_checkbox("Sensing range", opt.sensing)
            self.trails = gui.add_checkbox("Trails", opt.trails)

        with gui.add_folder("Export"):
            self.export_csv = gui.add_button("Trajectory CSV", icon=viser.Icon.FILE_SPREADSHEET)
            self.export_json = gui.add_button("Trajectory JSON", icon=viser.Icon.FILE_CODE)
            self.export_png = gui.add_button("Screenshot PNG", icon=viser.Icon.CAMERA)
            self.export_video = gui.add_button("Export video (MP4)", icon=viser.Icon.MOVIE,
                                               hint="The flight so far seen from above, 20 frames per simulated "
                                               "second, as apf-viz run --video writes it")  # fmt: skip
            self.export_replay = gui.add_button("Flight replay (TOML)", icon=viser.Icon.FILE_CODE,
                                                hint="The scene the flight began in with its edits: apf-viz run "
                                                "FILE flies it again")  # fmt: skip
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
        self.surface_of.on_update(
            from_user(lambda e: submit(cmd.SetPlanner(self.surface_of.value, reply=self.reply(e))))
        )
        self.compare.on_update(from_user(lambda e: submit(cmd.SetCompare(self.compare.value))))
        for gain in self.gains.values():
            gain.box.on_update(from_user(lambda e, g=gain: self._typed(g, e)))
            gain.slider.on_update(from_user(lambda e, g=gain: self._dragged(g, e)))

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

        self.undo.on_click(lambda e: submit(cmd.Undo()))
        self.redo.on_click(lambda e: submit(cmd.Redo()))
        self.commands["undo"].on_trigger(lambda e: submit(cmd.Undo()))
        self.commands["redo"].on_trigger(lambda e: submit(cmd.Redo()))
        self.commands["redo_y"].on_trigger(lambda e: submit(cmd.Redo()))

        def load_picked(event: Any) -> None:
            entry = self.scene_names[self.scene_pick.value]
            try:
                scene = entry if isinstance(entry, Scene) else scenes.load(entry)
            except SceneError as e:
                say = self.reply(event)
                if say is not None:
                    say("Scene not loaded", readable(str(e)))
                return
            # A pick or a reload keeps the planner the user chose; the notice says if the
            # file names another.
            chosen = self._snapshot().planner
            note = ""
            if scene.planner is not None and scene.planner != chosen:
                note = f"; its file names {scene.planner}, {chosen} (your choice) flies: pick {scene.planner} to fly it"
            scene = dataclasses.replace(scene, planner=chosen)
            what = str(entry if isinstance(entry, Path) else scene.name)
            self.open_scene(scene, self.scene_pick.value, what, Notice(getattr(event, "client", None)), note)

        self.scene_pick.on_update(from_user(load_picked))
        self.reload.on_click(load_picked)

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

        @self.export_video.on_click
        def _(event) -> None:
            self._exporter.send_video(event.client)

        @self.export_replay.on_click
        def _(event) -> None:
            self._exporter.send_replay_scene(event.client)

        def field_moved(event: Any) -> None:
            """A number typed in the selected obstacle's fields: it moves (or takes the radius) exactly."""
            oid = state.selected
            x, y, r = self.obstacle_x.value, self.obstacle_y.value, self.obstacle_r.value
            if oid is None or not all(math.isfinite(v) for v in (x, y, r)):
                return
            submit(cmd.MoveObstacle(oid, float(x), float(y), radius=float(r), reply=self.reply(event)))

        for number in (self.obstacle_x, self.obstacle_y, self.obstacle_r):
            number.on_update(from_user(field_moved))

        @self.camera.on_click
        def _(event) -> None:
            if event.client is not None:
                snap = self._snapshot()
                self._cameras.preset(event.client, self.camera.value, snap.scene.bounds, snap.primary.state[S.POS])

        for kind, box in self.arrow_boxes.items():
            box.on_update(lambda e, k=kind, b=box: state.show_arrow(k, bool(b.value)))

        def setter(attr: str, slider: viser.GuiSliderHandle, cast: Callable[[float], Any] = float) -> None:
            slider.on_update(lambda e: state.update(**{attr: cast(bounded(slider))}))

        def toggle(attr: str, box: viser.GuiCheckboxHandle) -> None:
            box.on_update(lambda e: state.update(**{attr: bool(box.value)}))

        setter("arrow_scale", self.arrow_scale)
        setter("vehicle_scale", self.vehicle_scale)
        toggle("surface", self.surface)
        self.map_form.on_update(lambda e: state.update(relief=self.map_form.value == MAP_FORMS[1]))
        toggle("contours", self.contours)
        toggle("basins", self.basins)
        toggle("field_arrows", self.field_arrows)
        setter("surface_depth", self.depth)
        setter("surface_resolution", self.resolution, int)
        toggle("sensing", self.sensing)
        toggle("trails", self.trails)

    def _set_gain(self, gain: _Gain, value: float, event: Any) -> None:
        self._submit(cmd.SetParam(gain.spec.key, value, reply=self.reply(event)))

    def _dragged(self, gain: _Gain, event: Any) -> None:
        """The slider of ``gain`` moved: its box follows, and the gain is set."""
        value = gain.show(gain.value)
        self._set_gain(gain, value, event)

    def _typed(self, gain: _Gain, event: Any) -> None:
        """Text typed in the box of ``gain``: a number is applied at once (beyond the
        slider's range, the range's end); what the box holds is left to the user while
        they type, and once it has stood for :data:`NOT_A_NUMBER_S` the box shows what
        was applied (the range's end), or, if it is not a number, the gain as it is, and
        says so."""
        text = gain.box.value
        if gain.timer is not None:
            gain.timer.cancel()
            gain.timer = None
        try:
            value = float(text.strip().replace(",", ""))
        except ValueError:
            value = math.nan
        if math.isfinite(value):
            inside = min(max(value, gain.spec.low), gain.spec.high)
            gain.slider.value = (inside,)
            self._set_gain(gain, inside, event)
            if inside == value:
                return

        def settle() -> None:
            if gain.box.value != text:
                return  # typed on meanwhile
            if not math.isfinite(value):
                say = self.reply(event)
                label = f"{gain.spec.label} [{gain.spec.unit}]" if gain.spec.unit else gain.spec.label
                if say is not None:
                    typed = text.strip()[:40]
                    say("Not applied", f"{label}: {typed!r} is not a number; it stays {_number(gain.value)}")
            gain.box.value = _number(gain.value)

        gain.timer = threading.Timer(NOT_A_NUMBER_S, settle)
        gain.timer.daemon = True
        gain.timer.start()

    def ground_clicked(self, origin: np.ndarray, direction: np.ndarray, client: Any) -> None:
        """A click on the scene along the ray ``origin + s direction``: in add-obstacle
        mode, an obstacle where it meets the ground, if that is inside the world's
        bounds (else a notice says where the click was, and nothing is added)."""
        if self.mode.value != "Add obstacle":
            return
        hit = ground_point(np.asarray(origin), np.asarray(direction))
        xmin, xmax, ymin, ymax = self._snapshot().scene.bounds
        if hit is None or not (xmin <= hit[0] <= xmax and ymin <= hit[1] <= ymax):
            say = reply_to(client)
            where = "above the horizon" if hit is None else f"at ({hit[0]:.1f}, {hit[1]:.1f}) m"
            if say is not None:
                say("Not added", f"The click was {where}, outside the world's bounds [{xmin:g}, {xmax:g}] x "
                    f"[{ymin:g}, {ymax:g}] m: click on the ground inside them to add an obstacle")  # fmt: skip
            return
        self._submit(cmd.AddObstacle(float(hit[0]), float(hit[1]), float(self.radius.value), reply=reply_to(client)))

    def obstacle_clicked(self, oid: int, client: Any) -> None:
        """A click on obstacle ``oid``: delete it in delete mode, else select it."""
        if self.mode.value == "Delete":
            self._submit(cmd.DeleteObstacle(oid, reply=reply_to(client)))
        elif self.mode.value == "Drag":
            self.select(None if self._state.selected == oid else oid)

    def open_scene(self, scene: Scene, source: str, what: str, notice: Notice, note: str = "") -> bool:
        """Open ``scene`` in the runner now. ``notice`` says "Loading scene", which
        becomes "Scene loaded" when the world is replaced, or "Scene not loaded"
        (``what`` names it) when it is refused, and then the world is as it was: the
        runner either loads it whole or not at all, and a load it had not started when
        the wait ran out never happens (:meth:`Runner.call`)."""
        notice.show("Loading scene", readable(f"{what}: {len(scene.obstacles):,} obstacles"), loading=True)
        try:
            self._open(scene, source)
        except (ValueError, OverflowError, MemoryError, TimeoutError, RuntimeError) as e:
            notice.show("Scene not loaded", readable(f"{what}: cannot be flown: {e}"), color="red", seconds=8.0)
            return False
        if scene.edits:
            note += f"; its {len(scene.edits)} edits are not made here (apf-viz run or compare replays them)"
        notice.show("Scene loaded", readable(f"{what}: {scene.name}{note}"), seconds=8.0 if note else 4.0)
        self.select(None)
        return True

    def upload_scene(self, name: str, content: bytes, client: Any) -> bool:
        """Open the uploaded scene file ``name`` of ``content``: read by the scene
        file's rules and limits (:func:`apf_viz.worlds.scene.from_bytes`), then loaded by the
        runner, and listed in the scene dropdown. ``client`` is told what came of it,
        in the toast its browser opened for the upload."""
        notice = self._toasts.notice(client) if self._toasts is not None else Notice(client)
        shown = brief(name, 60)
        try:
            scene = scenes.from_bytes(content, source=shown)
        except SceneError as e:
            notice.show("Scene not loaded", readable(str(e)), color="red", seconds=8.0)
            return False
        entry = f"{brief(Path(name).stem, 48)} (uploaded)"
        chosen = self._snapshot().planner
        note = f"; flown by {scene.planner}, the planner its file names" if scene.planner not in (None, chosen) else ""
        if not self.open_scene(scene, entry, shown, notice, note):
            return False
        self.scene_names[entry] = scene
        self.scene_pick.options = tuple(self.scene_names)
        return True

    def select(self, oid: int | None) -> None:
        self._state.select(oid)
        self.delete.disabled = oid is None
        self._sync_fields(self._snapshot())

    def _sync_fields(self, snap: Snapshot) -> None:
        """The selected obstacle's x, y and radius in its fields (hidden when none is)."""
        oid = self._state.selected
        o = None
        if oid is not None and oid in snap.obstacle_ids:
            o = snap.scene.obstacles[snap.obstacle_ids.index(oid)]
        shown = (oid, None if o is None else (o.x, o.y, o.radius))
        if shown == self._fields_shown:
            return
        self._fields_shown = shown
        for number in (self.obstacle_x, self.obstacle_y, self.obstacle_r):
            number.visible = o is not None
        if o is not None:
            self.obstacle_x.value, self.obstacle_y.value, self.obstacle_r.value = o.x, o.y, o.radius

    @staticmethod
    def reply(event: Any) -> Reply | None:
        return reply_to(getattr(event, "client", None))

    # Snapshot -> status -------------------------------------------------------------------

    def update(self, snap: Snapshot) -> None:
        """Status text, plots, legend, and (after a load or a planner change) the inputs."""
        sync = (snap.planner, snap.compare, snap.loads)
        if sync != self._planner_synced:
            self._planner_synced = sync
            uses = set(PLANNERS[snap.planner].uses)
            for key, gain in self.gains.items():
                gain.box.visible = gain.slider.visible = key in uses or gain.spec is TILT
                value = snap.controller.max_tilt_deg if gain.spec is TILT else getattr(snap.params, key)
                if math.isfinite(value) or gain.spec is TILT:
                    gain.show(value)
            self.planner.value = snap.planner
            self.surface_of.value = snap.planner
            self.planner.visible = not snap.compare
            self.surface_of.visible = snap.compare
            self.compare.value = snap.compare
            name = snap.source
            if name in self.scene_names:
                self.scene_pick.value = name
        shown = (snap.scene.name, snap.scene.description, snap.source, snap.loads, snap.changes)
        if shown != self._scene_shown:
            self._scene_shown = shown
            self.scene_info.content = scene_info(snap.scene, snap.source, snap.changes, snap.loaded)
        self._sync_fields(snap)
        history = (snap.undo, snap.redo)
        if history != self._history:
            self._history = history
            self.undo.disabled = snap.undo == 0
            self.redo.disabled = snap.redo == 0
            for name, command in self.commands.items():
                command.disabled = (snap.undo if name == "undo" else snap.redo) == 0
        drawn = self._drawn()
        options = self._state.options
        key = key_html(snap, drawn, options)
        if key != self._key:
            self._key = key
            self.key.content = key
        if snap.seq == self._status_seq and drawn is self._status_map:
            return
        self._status_seq = snap.seq
        now = time.monotonic()
        messages = tuple(v.message for v in snap.vehicles)
        if messages == self._status_messages and drawn is self._status_map and now - self._status_at < 0.1:
            return  # the text at 10 Hz (an outcome at once): each change re-renders it in every browser
        self._status_messages, self._status_at, self._status_map = messages, now, drawn
        self.status.content = status_text(snap, drawn, options.surface)
        h = snap.history
        shrank = len(h) < self._plotted  # a reset or a new scene: clear the old curves at once
        if len(h) != self._plotted and (shrank or now - self._plotted_at >= 0.2):  # plots at 5 Hz at most
            self.plot_attitude.data = (h.t, h.roll, h.pitch)
            self.plot_speed.data = (h.t, h.speed, h.force)
            self._plotted, self._plotted_at = len(h), now
