"""Flights as video: an MP4 or a GIF of a flight seen from above.

Each frame shows the chosen planner's potential map (the app's heat map with its
basins, :mod:`apf_viz.output.maps`) of the world as it was at that moment, the
obstacles as they were then (the flight's ``[[edits]]`` made at their times), the
virtual obstacles or Zhu's agents, the start and the goal, every vehicle's trail
(the part flown before the last edit paler: it was flown in the world before it), the
vehicle, the force arrows at the chosen planner's vehicle (2 m per newton, at most 20
m, in the app's colours), the time stamp and a legend of each planner's outcome so far.

Frames are drawn with matplotlib's Agg canvas: the parts that change only with the
world (map, obstacles, discs, marks) are drawn once per world and kept as a
background; each frame restores it and draws the moving artists on it (blitting).
MP4 is written through imageio by ffmpeg (``imageio-ffmpeg`` ships the binary) with
``libx264``; GIF by Pillow (imageio's own GIF writer), each frame's palette made by a
fast octree (the default median cut took 35 ms a frame). The frame rate is stated per simulated second: a video at
``rate`` frames per simulated second played at ``speed`` times real time runs at
``rate * speed`` frames per second.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.flight.simulation import RunResult
from apf_viz.flight.world import World
from apf_viz.output.colours import ARROW_COLORS
from apf_viz.planning import PLANNERS, build_or_refuse, get_planner
from apf_viz.worlds.scene import Scene

FORMATS = (".mp4", ".gif")
"""The video formats written, by file suffix."""
RATE = {".mp4": 20.0, ".gif": 5.0}
"""Default frames per simulated second, by format."""
MIN_RATE = {".mp4": 5.0, ".gif": 2.0}
"""The fewest frames per simulated second a video may have, by format."""
SIZE = {".mp4": 720, ".gif": 400}
"""Default width of a frame, px (the height follows the world's shape)."""
MIN_SIZE = 200
"""The smallest side of a frame, px."""
ARROW_SCALE_M_PER_N = 2.0
"""Arrow length per newton, m/N (as in the app)."""
ARROW_CAP_M = 20.0
"""Longest arrow, m."""
START_COLOR = (52, 152, 219)
GOAL_COLOR = (46, 204, 64)
OBSTACLE_COLOR = (90, 90, 100)
MINIMUM_COLOR = (220, 20, 60)


@dataclass(frozen=True)
class VideoInfo:
    """What was written."""

    path: Path
    frames: int
    rate: float
    """Frames per simulated second."""
    fps: float
    """Frames per second of video (``rate`` times the playback speed)."""
    duration_s: float
    """Simulated time the video covers, s (its first frame at 0 s)."""
    size: tuple[int, int]
    """Width and height of a frame, px."""
    wall_s: float
    """Wall time taken to draw and write it, s."""


def _rgb(c: Sequence[int], alpha: float | None = None) -> tuple[float, ...]:
    out = tuple(v / 255.0 for v in c[:3])
    return out if alpha is None else (*out, alpha)


def _rgb3(c: Sequence[int]) -> tuple[float, float, float]:
    return c[0] / 255.0, c[1] / 255.0, c[2] / 255.0


def _even(n: float) -> int:
    """``n`` rounded to a multiple of 16 (what the encoder's blocks want), at least :data:`MIN_SIZE`."""
    return max(MIN_SIZE + (-MIN_SIZE) % 16, int(round(n / 16.0)) * 16)


def worlds(scene: Scene, planners: Sequence[str], map_planner: str) -> list[tuple[float, World]]:
    """The world at the start and after each of ``scene``'s edits, with the time from
    which it holds, s, in order (edits at one time: the last world of them)."""
    together = len(planners) > 1
    world = World.open(scene, map_planner, compare=together, flown=tuple(planners) if together else ())
    out = [(0.0, world)]
    for edit in scene.edits:
        world = world.applied(edit)
        if out[-1][0] == edit.t:
            out[-1] = (edit.t, world)
        else:
            out.append((edit.t, world))
    return out


class _Frames:
    """Draws the frames of one flight (see the module's docstring)."""

    def __init__(self, scene: Scene, results: Sequence[RunResult], map_planner: str, width: int, height: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import PolyCollection
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D

        self.scene = scene
        self.results = list(results)
        self.map_planner = map_planner
        self.planners = [r.vehicle.planner for r in results]
        self.worlds = worlds(scene, self.planners, map_planner)
        self.edit_times = np.array(sorted({e.t for e in scene.edits}), dtype=float)
        self.fig = Figure(figsize=(width / 100.0, height / 100.0), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        xmin, xmax, ymin, ymax = scene.bounds
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        ax.set_aspect("auto")
        ax.set_axis_off()
        self.image = ax.imshow(np.zeros((2, 2, 3), dtype=np.uint8), origin="lower", extent=(xmin, xmax, ymin, ymax),
                               interpolation="bilinear", zorder=0)  # fmt: skip
        self._static: list[Any] = []
        self.world_index = -1
        self.background: Any = None
        # The moving artists, drawn on the background each frame.
        self.trails_before: list[Line2D] = []
        self.trails_after: list[Line2D] = []
        self.bodies: list[Line2D] = []
        self.columns = []
        for r in self.results:
            colour = _rgb(PLANNERS[r.vehicle.planner].color)
            (before,) = ax.plot([], [], color=colour, linewidth=1.4, alpha=0.4, zorder=4, animated=True)
            (after,) = ax.plot([], [], color=colour, linewidth=2.0, zorder=5, animated=True)
            (body,) = ax.plot([], [], marker="o", markersize=9, markerfacecolor=colour, markeredgecolor="white",
                              markeredgewidth=1.5, linestyle="none", zorder=8, animated=True)  # fmt: skip
            self.trails_before.append(before)
            self.trails_after.append(after)
            self.bodies.append(body)
            self.columns.append(r.columns())
        self.focus = next((i for i, p in enumerate(self.planners) if p == map_planner), 0)
        guided = not get_planner(self.planners[self.focus]).arrows  # its map's pull, not its field's
        self.arrow_kinds = [("navigation" if guided else "attraction", "F_att"), ("repulsion", "F_rep"),
                            ("virtual", "F_virtual"), ("total", "F")]  # fmt: skip
        self.arrow_colours = [_rgb3(ARROW_COLORS[kind]) for kind, _ in self.arrow_kinds]
        self.arrows = PolyCollection([], closed=True, edgecolors="black", linewidths=0.4, zorder=9, animated=True)
        ax.add_collection(self.arrows)
        self.metres_per_px = (xmax - xmin) / width
        box = {"boxstyle": "round,pad=0.3", "facecolor": (1, 1, 1, 0.85), "edgecolor": "none"}
        ax.text(0.985, 0.985, scene.name[:70], transform=ax.transAxes, ha="right", va="top", fontsize=8, zorder=19,
                bbox=box)  # fmt: skip
        self.legend = [
            ax.text(0.015, 0.015 + 0.035 * (len(self.results) - 1 - k), "", transform=ax.transAxes, ha="left",
                    va="bottom", fontsize=8, zorder=20, color=_rgb(PLANNERS[p].color), bbox=box, fontweight="bold")
            for k, p in enumerate(self.planners)
        ]  # fmt: skip
        shown = ", ".join(k for k, _ in self.arrow_kinds)
        ax.text(0.985, 0.015, f"arrows at {self.planners[self.focus]}: {shown} (2 m/N)", transform=ax.transAxes,
                ha="right", va="bottom", fontsize=7, zorder=20, bbox=box)  # fmt: skip
        self.moving = [*self.trails_before, *self.trails_after, self.arrows, *self.bodies]
        self.clock = _Clock(height)
        self.legend_shown: tuple[str, ...] = ()

    # The world, drawn once per world ----------------------------------------------------

    def _draw_world(self, index: int) -> None:
        from matplotlib.patches import Circle

        from apf_viz.output import maps as surfaces

        world = self.worlds[index][1]
        for artist in self._static:
            artist.remove()
        self._static = []
        scene = world.scene
        params = {"planner": dataclasses.asdict(world.vehicle(self.map_planner).params)}
        surface = surfaces.compute(scene, self.map_planner, params, resolution=101)
        basins = surfaces.basins(surface, scene)
        self.image.set_data(surfaces.ground_map(surface, basins))
        ax = self.ax
        for name in dict.fromkeys(self.planners):
            spec = get_planner(name)
            model, _ = build_or_refuse(spec, world.vehicle(name).params, scene.obstacle_array(), scene.goal)
            colour = spec.color
            for c, rad in zip(model.virtual_centres[0], model.virtual_radii[0], strict=True):
                self._static.append(ax.add_patch(Circle(tuple(c), float(rad), facecolor=_rgb(colour, 0.15),
                                                        edgecolor=_rgb(colour), linestyle="--", linewidth=0.8,
                                                        zorder=2)))  # fmt: skip
        for o in scene.obstacles:
            self._static.append(ax.add_patch(Circle((o.x, o.y), max(o.radius, 0.3), facecolor=_rgb(OBSTACLE_COLOR),
                                                    edgecolor="black", linewidth=0.6, zorder=3)))  # fmt: skip
        if len(surface.minima):
            self._static += ax.plot(
                surface.minima[:, 0],
                surface.minima[:, 1],
                marker="o",
                markersize=5,
                linestyle="none",
                color=_rgb(MINIMUM_COLOR),
                markeredgecolor="white",
                zorder=3,
            )
        self._static += ax.plot(*scene.start, marker="o", markersize=9, color=_rgb(START_COLOR),
                                markeredgecolor="black", zorder=6)  # fmt: skip
        self._static += ax.plot(*scene.goal, marker="*", markersize=14, color=_rgb(GOAL_COLOR),
                                markeredgecolor="black", zorder=6)  # fmt: skip
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        self.world_index = index

    # One frame ----------------------------------------------------------------------------

    def frame(self, t: float) -> np.ndarray:
        """The frame at ``t`` s of simulated time: ``(H, W, 4)`` uint8 RGBA, the canvas's
        own buffer (copy it to keep it past the next frame)."""
        index = max(k for k, (since, _) in enumerate(self.worlds) if since <= t + 1e-9)
        rows = [int(np.searchsorted(cols["t"], t + 1e-9, side="right")) for cols in self.columns]
        legend = tuple(_outcome_words(r) if n == len(r.trajectory) and r.outcome.value != "running" else "flying"
                       for r, n in zip(self.results, rows, strict=True))  # fmt: skip
        if legend != self.legend_shown:
            for text, r, state in zip(self.legend, self.results, legend, strict=True):
                text.set_text(f"\u25a0 {r.vehicle.planner}: {state}")
            self.legend_shown = legend
            self.world_index = -1  # the legend is drawn with the world
        if index != self.world_index:
            self._draw_world(index)
        self.canvas.restore_region(self.background)
        edits = self.edit_times[self.edit_times <= t + 1e-9]
        last_edit = float(edits[-1]) if len(edits) else -math.inf
        shapes: list[np.ndarray] = []
        colours: list[tuple[float, float, float]] = []
        for k, (cols, n) in enumerate(zip(self.columns, rows, strict=True)):
            split = int(np.searchsorted(cols["t"][:n], last_edit, side="left"))
            x, y = cols["x"], cols["y"]
            upto = split + 1 if split < n else split  # the paler part joins the rest at the edit
            self.trails_before[k].set_data(x[:upto], y[:upto])
            self.trails_after[k].set_data(x[split:n], y[split:n])
            if not n:
                continue
            self.bodies[k].set_data([x[n - 1]], [y[n - 1]])
            if k == self.focus:
                for (_, column), colour in zip(self.arrow_kinds, self.arrow_colours, strict=True):
                    force = (cols[f"{column}_x"][n - 1], cols[f"{column}_y"][n - 1])
                    shape = _arrow((x[n - 1], y[n - 1]), force, 0.8 if column == "F" else 0.55)
                    if shape is not None:
                        shapes.append(shape)
                        colours.append(colour)
        self.arrows.set_verts(shapes)
        self.arrows.set_facecolor(colours)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        image = np.asarray(self.canvas.buffer_rgba())  # the canvas itself: valid until the next frame
        self.clock.stamp(image, f"t = {t:6.2f} s")
        return image


def _arrow(origin: tuple[float, float], force: tuple[float, float], width: float) -> np.ndarray | None:
    """The outline of a force arrow from ``origin``, m, along ``force``, N:
    :data:`ARROW_SCALE_M_PER_N` long per newton, at most :data:`ARROW_CAP_M`; a shaft
    ``width`` m wide and a head 3 times as wide (None for no force)."""
    norm = math.hypot(force[0], force[1])
    if norm < 1e-9:
        return None
    length = min(norm * ARROW_SCALE_M_PER_N, ARROW_CAP_M)
    ux, uy = force[0] / norm, force[1] / norm
    nx, ny = -uy, ux
    head = min(0.35 * length, 3.0 * width + 1.0)
    shaft = length - head
    w, hw = width / 2, 1.5 * width
    along = np.array([0.0, shaft, shaft, length, shaft, shaft, 0.0])
    across = np.array([w, w, hw, 0.0, -hw, -w, -w])
    return np.column_stack([origin[0] + along * ux + across * nx, origin[1] + along * uy + across * ny])


class _Clock:
    """The time stamp, stamped on a frame with Pillow (matplotlib's text took most of a
    frame's drawing), in matplotlib's own monospace font."""

    def __init__(self, height: int):
        from matplotlib import font_manager
        from PIL import ImageFont

        size = max(12, round(height / 40))
        self.font = ImageFont.truetype(font_manager.findfont("DejaVu Sans Mono"), size)
        self.pad = max(4, size // 3)

    def stamp(self, image: np.ndarray, text: str) -> None:
        """Write ``text`` at the top left of ``image`` ``(H, W, 3 or 4)``, on a white box, in place."""
        from PIL import Image, ImageDraw

        left, top, right, bottom = self.font.getbbox(text)
        w, h = int(right) + 2 * self.pad, int(bottom) + 2 * self.pad
        box = Image.new("RGB", (w, h), (255, 255, 255))
        ImageDraw.Draw(box).text((self.pad, self.pad), text, font=self.font, fill=(0, 0, 0))
        y0, x0 = self.pad, self.pad
        patch = np.asarray(box)[: image.shape[0] - y0, : image.shape[1] - x0]
        image[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1], :3] = patch


def _outcome_words(r: RunResult) -> str:
    words = {"goal": "goal", "local_minimum": "trapped (local minimum)", "no_path": "no path"}
    return f"{words.get(r.outcome.value, r.outcome.value.replace('_', ' '))} at {r.time_s:.1f} s"


def write_video(
    path: str | Path,
    scene: Scene,
    results: Sequence[RunResult],
    *,
    map_planner: str | None = None,
    rate: float | None = None,
    speed: float = 1.0,
    width: int | None = None,
    progress: bool = True,
) -> VideoInfo:
    """Write the flight of ``results`` over ``scene`` (the scene it began in, its
    ``[[edits]]`` at the times they were made) to ``path``: MP4 or GIF by its suffix.
    ``rate``: frames per simulated second (default :data:`RATE`, at least
    :data:`MIN_RATE`); ``speed``: simulated seconds per second of video; ``width``:
    px (default :data:`SIZE`); the map and the arrows are ``map_planner``'s (default:
    the first planner). A progress bar goes to stderr if ``progress``."""
    from tqdm import tqdm

    start = time.perf_counter()
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown video format {suffix!r} (use {' or '.join(FORMATS)})")
    rate = RATE[suffix] if rate is None else float(rate)
    if not (math.isfinite(rate) and MIN_RATE[suffix] <= rate <= 120.0):
        raise ValueError(f"a {suffix} video takes {MIN_RATE[suffix]:g} to 120 frames a simulated second, not {rate:g}")
    if not (math.isfinite(speed) and 0.01 <= speed <= 100.0):
        raise ValueError(f"the playback speed must be in 0.01..100, got {speed:g}")
    xmin, xmax, ymin, ymax = scene.bounds
    w = _even(SIZE[suffix] if width is None else width)
    h = _even(min(2 * w, max(MIN_SIZE, w * (ymax - ymin) / (xmax - xmin))))
    planners = [r.vehicle.planner for r in results]
    drawer = _Frames(scene, results, map_planner or planners[0], w, h)
    duration = max(r.time_s for r in results)
    count = int(math.floor(duration * rate + 1e-9)) + 1
    fps = rate * speed
    bar = tqdm(total=count, desc=f"video {path.name}", unit="frame", file=sys.stderr, disable=not progress,
               leave=False)  # fmt: skip
    try:
        if suffix == ".mp4":
            import imageio.v2 as imageio

            writer = imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=7,
                                        pixelformat="yuv420p", macro_block_size=16, ffmpeg_log_level="error",
                                        output_params=["-preset", "veryfast"])  # fmt: skip
            try:
                for k in range(count):
                    writer.append_data(drawer.frame(k / rate))
                    bar.update()
            finally:
                writer.close()
        else:  # Pillow (imageio's GIF writer), each frame given its palette by a fast octree (median cut: 35 ms)
            from PIL import Image

            frames = []
            for k in range(count):
                rgb = Image.fromarray(np.ascontiguousarray(drawer.frame(k / rate)[..., :3]))
                frames.append(rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE))
                bar.update()
            frames[0].save(path, format="GIF", save_all=True, append_images=frames[1:], duration=1000.0 / fps,
                           loop=0)  # fmt: skip
    finally:
        bar.close()
    return VideoInfo(path, count, rate, fps, (count - 1) / rate, (w, h), time.perf_counter() - start)
