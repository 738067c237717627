"""The scene view: turns runner snapshots into viser scene handles.

:class:`SceneView` creates and owns every handle of the 3D world and exposes one call,
:meth:`SceneView.update`, that brings them to a :class:`~apf_viz.app.snapshot.Snapshot`.
It only sends what changed since the last call: vehicle poses, arrows and trails every
frame; obstacles, markers and the surface when the world changes. The surface is
computed by the :class:`~apf_viz.app.surface_service.SurfaceService` off the frame
thread, so dragging stays live; the view only puts the result on the scene.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
import viser

from apf_viz.app.commands import Command, MoveGoal, MoveObstacle, MoveStart, reply_to
from apf_viz.app.snapshot import Snapshot, VehicleView
from apf_viz.app.surface_service import SurfaceService
from apf_viz.app.viewstate import ViewOptions, ViewState
from apf_viz.flight.world import World
from apf_viz.output import maps as surfaces
from apf_viz.output.colours import ARROW_PAINT
from apf_viz.planning import get_planner
from apf_viz.vehicle.quadrotor import QuadrotorParams, S
from apf_viz.worlds.scene import Scene

ARROW_RADIUS: dict[str, float] = {"attraction": 0.35, "repulsion": 0.35, "virtual": 0.35, "navigation": 0.35,
                                  "total": 0.5}  # fmt: skip
"""Shaft radius of each arrow, m (the head is 2.5 times as wide and 6 times as long)."""
OBSTACLE_COLOR = (120, 120, 130)
UNKNOWN_COLOR = (185, 185, 195)
"""Obstacles the chosen planner's vehicle has not sensed yet (drawn translucent, :data:`UNKNOWN_OPACITY`)."""
UNKNOWN_OPACITY = 0.45
BASE_MARGIN = 1.5
"""An obstacle's base ring, a flat disc on the ground, reaches this far beyond its body, m
(at least :data:`BASE_MIN_RADIUS`): what a click or a drag grabs at the default zoom."""
BASE_MIN_RADIUS = 2.0
BASE_OPACITY = 0.45
BASE_EDGE_COLOR = (255, 255, 255)
"""The outline drawn round each base ring, 2.5 px wide: white shows on the map's colours
and apart from its black contour lines."""
SELECTED_COLOR = (255, 140, 0)
MINIMUM_COLOR = (220, 20, 60)
"""Local minima of the potential surface."""
SADDLE_COLOR = (255, 165, 0)
"""Its saddles."""
OBSTACLE_HEIGHT = 10.0
"""Drawn height of the obstacle cylinders, m."""
TRAIL_CHUNK = 128
"""Trail points per line-segments node; only the newest node changes as it grows."""
RING_RADIUS = 3.5
"""In compare mode a ring of the planner's colour circles each vehicle on the ground, m;
the rings of vehicles within :data:`RING_NEAR` of one another are :data:`RING_STEP` apart
in radius, so that vehicles stuck in one place are told apart by their nested rings."""
RING_STEP = 1.5
RING_NEAR = 3.0
CONTOUR_COLOR = (0, 0, 0)
"""The map's contour lines: 1-px hairlines (:func:`hairlines`), black (a hairline is
antialiased lighter than a line of the same width)."""
FIELD_ARROW_COLOR = (250, 250, 250)
STEM_COLOR = (60, 60, 60)
"""The thin vertical lines that join a mark on the 3D surface to the ground."""
MAP_Z = -0.05
"""Height of the ground map, m: just below the ground's grid lines and the markers."""
LABEL_HEIGHT = 9.0
"""Height of an ended vehicle's label above the ground, m; labels of vehicles that
ended close together are set :data:`LABEL_STEP` apart towards -y, each joined to its
vehicle by a line, so that none hides another from any side or from above."""
LABEL_STEP = 6.0


def quadrotor_parts(params: QuadrotorParams) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """A quadrotor of ``params``' size, m, built with trimesh, in the body frame (z up):
    the airframe (a body and four arms along +-x and +-y, Corke's '+' layout) and the
    four rotor discs, each as ``(vertices (V, 3), faces (F, 3))``. Two meshes of one
    colour each: the airframe takes its planner's colour."""
    d, r = params.arm_length, params.rotor_radius
    frame = [trimesh.creation.box((0.16, 0.16, 0.06))]
    for angle in (0.0, math.pi / 2):
        arm = trimesh.creation.box((2 * d, 0.03, 0.02))
        arm.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
        frame.append(arm)
    rotors = []
    for x, y in ((d, 0.0), (0.0, d), (-d, 0.0), (0.0, -d)):
        disc = trimesh.creation.cylinder(radius=r, height=0.01, sections=24)
        disc.apply_translation((x, y, 0.04))
        rotors.append(disc)

    def joined(parts: list) -> tuple[np.ndarray, np.ndarray]:
        vertices, faces, offset = [], [], 0
        for part in parts:  # one mesh of the parts (trimesh.util.concatenate, without its loose typing)
            vertices.append(np.asarray(part.vertices))
            faces.append(np.asarray(part.faces) + offset)
            offset += len(part.vertices)
        return np.concatenate(vertices).astype(np.float32), np.concatenate(faces).astype(np.uint32)

    return joined(frame), joined(rotors)


def wxyz_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of Z-Y-X Euler angles, rad (the state's convention)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])  # fmt: skip


def ground_point(origin: np.ndarray, direction: np.ndarray, z: float = 0.0) -> np.ndarray | None:
    """Where the ray ``origin + s direction`` (s > 0) meets the plane at height ``z``, m."""
    o, d = np.asarray(origin, dtype=float), np.asarray(direction, dtype=float)
    if abs(d[2]) < 1e-9:
        return None
    s = (z - o[2]) / d[2]
    return None if s <= 0 else o + s * d


def _circle(radius: float, n: int = 72) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n + 1)
    p = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n + 1)])
    return np.stack([p[:-1], p[1:]], axis=1)


RADIAL_SEGMENTS = 20
"""Sides of the cylinders drawn (obstacles, their bases, virtual discs): a 20-gon is
within 1.2 % of its radius of the circle (4.3 cm for a 3.5 m base ring), with 80
triangles to viser's default 32-gon's 128. A browser without a GPU spends its frame on
triangles and line segments, not on pixels or draw calls: a frame of the 50-obstacle
benchmark scene took 375-393 ms at a sixteenth of its 956 x 800 pixels against
471-490 ms at all of them, and the same with its obstacles in two batches (110 draw
calls, not 257)."""


def hairlines(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line segments ``(K, 2, 3)``, m, as a mesh to be drawn as a wireframe (1-px lines
    of the GPU's own): its vertices ``(3K', 3)`` float32 and faces ``(K', 3)`` uint32,
    three vertices to a face. Each segment of non-zero length is a sliver triangle
    lying flat: its third corner is a thousandth of its length beside its end, to its
    left, so the triangle faces +z and is lit as the ground is. A sliver's edges are its
    segment, drawn twice a hair apart, and a stub too short to show.

    Why not viser's line segments: each of those is a quad of 8 vertices through a heavy
    shader, and the browser's software renderer (no GPU) spent 240 of a frame's 480 ms on
    a map's 9,714 contour segments; as hairlines they took some 45 ms."""
    segments = np.asarray(segments, dtype=np.float32).reshape(-1, 2, 3)
    dx = segments[:, 1, 0] - segments[:, 0, 0]
    dy = segments[:, 1, 1] - segments[:, 0, 1]
    keep = (dx != 0.0) | (dy != 0.0)
    if not keep.all():
        segments, dx, dy = segments[keep], dx[keep], dy[keep]
    k = len(segments)
    vertices = np.empty((k, 3, 3), dtype=np.float32)  # each segment's triangle: its ends, its third corner
    vertices[:, :2] = segments
    vertices[:, 2] = segments[:, 1]
    vertices[:, 2, 0] -= np.float32(1e-3) * dy
    vertices[:, 2, 1] += np.float32(1e-3) * dx
    return vertices.reshape(3 * k, 3), np.arange(3 * k, dtype=np.uint32).reshape(k, 3)


@functools.cache
def _sphere(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` float32, m, and faces ``(F, 3)`` uint32 of a small sphere of
    ``radius`` (made once: a new icosphere took 3 ms of each map's hand-over)."""
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    vertices, faces = sphere.vertices.astype(np.float32), sphere.faces.astype(np.uint32)
    vertices.setflags(write=False)  # shared by every map's marks
    faces.setflags(write=False)
    return vertices, faces


def _force_arrows(origin: np.ndarray, forces: np.ndarray, scale: float, cap: float) -> np.ndarray:
    """Arrows ``(K, 2, 3)`` from ``origin`` along the horizontal ``forces`` ``(K, 2)``, N:
    length ``scale`` m/N times |F|, at most ``cap`` m."""
    f = np.asarray(forces, dtype=float).reshape(-1, 2)
    norm = np.hypot(f[:, 0], f[:, 1])
    length = np.minimum(norm * scale, cap)
    unit = f / np.maximum(norm, 1e-12)[:, None]
    tips = np.empty((len(f), 3))
    tips[:, 0:2] = origin[0:2] + unit * length[:, None]
    tips[:, 2] = origin[2]
    return np.stack([np.broadcast_to(origin, tips.shape), tips], axis=1)


@dataclass
class _VehicleNodes:
    frame: viser.FrameHandle
    body: viser.MeshHandle
    """The airframe, in the planner's colour."""
    rotors: viser.MeshHandle
    marker: viser.IcosphereHandle
    """The vehicle's point on the 3D surface."""
    stem: viser.LineSegmentsHandle
    """The line from :attr:`marker` up to the ground below the vehicle."""
    sensing: viser.LineSegmentsHandle
    sensing_radius: float
    label: viser.LabelHandle
    """The outcome, once the vehicle has ended."""
    leader: viser.LineSegmentsHandle
    """The line from the vehicle to its label."""
    ring: viser.LineSegmentsHandle
    """Compare mode: the ring of the planner's colour round the vehicle."""
    ring_radius: float = RING_RADIUS
    arrows: dict[str, viser.ArrowsHandle | None] = field(default_factory=dict)
    trails: list[viser.LineSegmentsHandle] = field(default_factory=list)
    trail_len: int = 0
    before: viser.LineSegmentsHandle | None = None
    """The trail flown before the last edit (paler), its first :attr:`trail_split` points."""
    trail_split: int = 0
    discs: list[viser.CylinderHandle] = field(default_factory=list)
    disc_key: bytes = b""
    route: viser.LineSegmentsHandle | None = None
    """``harmonic``'s or ``escape``'s route from the vehicle."""
    trapped: viser.IcosphereHandle | None = None
    """Where ``escape`` was trapped last."""
    shown: dict[str, object] = field(default_factory=dict)
    """The last value given to each cheap property (a frame sends only changes)."""

    def set(self, handle: Any, prop: str, value: Any, key: str | None = None) -> None:
        """``handle.prop = value`` unless that was the last value given."""
        key = key or f"{id(handle)}.{prop}"
        if self.shown.get(key, object()) != value:
            setattr(handle, prop, value)
            self.shown[key] = value


class SceneView:
    """The 3D world of one app: every client sees the same handles (``server.scene``).

    Args:
        server: the viser server.
        submit: where edits made by dragging go (the runner's ``submit``).
        state: what to show, and the selection.
        on_obstacle_click: called with an obstacle's id when it is clicked (the GUI
            decides: select it, or delete it in delete mode).
        surface_worker: compute the potential surface in a worker process (else on
            the surface service's thread, in this process).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        submit: Callable[[Command], None],
        state: ViewState | None = None,
        on_obstacle_click: Callable[[int, viser.ClientHandle | None], None] | None = None,
        surface_worker: bool = True,
    ):
        self.server = server
        self.scene = server.scene
        self.submit = submit
        self.state = state or ViewState()
        self.on_obstacle_click = on_obstacle_click
        self._obstacles: dict[int, tuple[viser.CylinderHandle, tuple[float, float, float], tuple]] = {}
        """By id: the body, its x, y and radius, and its colour and opacity as drawn."""
        self._bases: dict[int, tuple[viser.CylinderHandle, viser.LineSegmentsHandle]] = {}
        """By id: the obstacle's base ring (a larger target to click and drag) and its outline."""
        self._vehicles: dict[str, _VehicleNodes] = {}
        self._world: tuple | None = None
        self._bounds: tuple[float, float, float, float] | None = None
        self._last: Snapshot | None = None
        self._surface: surfaces.Surface | None = None
        self._drawn: surfaces.Drawn | None = None
        self._map: dict[str, Any] = {}
        """The map's handles by part: ``ground``, ``minima``, ``saddles`` and the line nodes by name."""
        self._glb: viser.GlbHandle | None = None
        """The 3D surface (kept, hidden, while the heat map is shown)."""
        self._relief_drawn = False
        """The map last drawn is the 3D surface."""
        self._surface_lock = threading.Lock()
        """Held while the surface's handles are replaced or shown."""
        self._surface_snap: Snapshot | None = None
        """The newest snapshot whose surface was asked for."""
        self._announced = -1
        """The version of the world last announced by the runner before its flight was
        rebuilt (:meth:`notify_world`)."""
        self._surface_shown = self.state.options.surface
        self._gestures = itertools.count(1)
        """Ids of drags (their moves are one step to undo)."""
        self.scene.set_up_direction("+z")
        self._start = self.scene.add_icosphere("/markers/start", radius=1.2, color=(52, 152, 219))
        self._goal = self.scene.add_icosphere("/markers/goal", radius=1.2, color=(46, 204, 64))
        self._drag_marker(self._start, "start")
        self._drag_marker(self._goal, "goal")
        self.surfaces = SurfaceService(self._show_surface, worker=surface_worker)
        """Computes the surfaces this view shows."""

    def close(self) -> None:
        """Stop the surface service (it finishes a surface under way first)."""
        self.surfaces.close()

    # One frame -------------------------------------------------------------------------

    def update(self, snap: Snapshot) -> None:
        """Bring every handle to ``snap``."""
        opt = self.state.options
        selected = self.state.selected
        with self.server.atomic():
            scene = snap.scene
            if scene.bounds != self._bounds:
                self._draw_bounds(scene)
            world = (scene.obstacles, snap.obstacle_ids, scene.start, scene.goal, selected)
            known = snap.primary.known
            if world != self._world or self._last is None or not np.array_equal(known, self._last.primary.known):
                self._draw_world(snap, selected)
                self._world = world
            if {v.planner for v in snap.vehicles} != set(self._vehicles):
                self._drop_vehicles()
            labels = label_places(snap)
            rings = ring_radii(snap) if snap.compare else {}
            for v in snap.vehicles:
                self._draw_vehicle(v, opt, v.planner == snap.planner, labels.get(v.planner), rings.get(v.planner))
            self._last = snap
        self.notify(snap)
        if opt.surface != self._surface_shown:
            with self._surface_lock:
                self._surface_shown = opt.surface
                self._show_map_handles()

    def notify(self, snap: Snapshot) -> None:
        """Ask for the map of ``snap`` if its world (or the map options) differ from the
        last one asked for. Cheap, from any thread: the runner calls it as it
        publishes, so a rebuild does not wait for the next frame. A snapshot older than
        the one last asked for (a frame drawn while the runner published) stands for
        the newer one, and one of a world older than the world last announced
        (:meth:`notify_world`) is not asked for: the map never goes back to an older world."""
        if not self.state.options.surface:
            return
        with self._surface_lock:
            if self._surface_snap is not None and snap.seq < self._surface_snap.seq:
                snap = self._surface_snap
            self._surface_snap = snap
            if snap.world_version < self._announced:  # a newer world's map is asked for already
                return
        self._request(snap.world_version, snap.scene, snap.planner, snap.params, snap.loads)

    def notify_world(self, world: World) -> None:
        """Ask for the map of ``world``, which an edit has just made the world, before
        the runner has rebuilt the flight in it and published it
        (:meth:`~apf_viz.app.runner.Runner.on_world`): the map is drawn in the worker
        meanwhile. From the runner's thread."""
        if not self.state.options.surface:
            return
        with self._surface_lock:
            self._announced = world.version
        self._request(world.version, world.as_scene(), world.planner, world.vehicle(world.planner).params,
                      world.loads)  # fmt: skip

    def _request(self, version: int, scene: Scene, planner: str, params: Any, loads: int) -> None:
        """Ask the surface service for the map of the world ``version`` (``scene``, its
        chosen ``planner`` and that planner's ``params``; ``loads`` tells its scene from
        another's), as the view's options say."""
        opt = self.state.options
        with self._surface_lock:
            build_glb = opt.relief or self._glb is None  # the first map has one, so the 3D surface is ready
        options = surfaces.MapOptions(
            resolution=opt.surface_resolution, heat=opt.heat, relief=opt.relief, depth=opt.surface_depth,
            contours=opt.contours, basins=opt.basins, arrows=opt.field_arrows, glb=build_glb,
        )  # fmt: skip
        key = (version, planner, dataclasses.replace(options, glb=False))
        # The planner itself, not its name: it travels to the map worker (a planner a user's
        # script registered is not registered there).
        args = (scene, get_planner(planner), {"planner": dataclasses.asdict(params)}, options)
        # A map of a scene since replaced is not waited for (the loads tell the scenes apart).
        self.surfaces.request(key, version, args, scene=loads)

    def _draw_bounds(self, scene: Scene) -> None:
        xmin, xmax, ymin, ymax = scene.bounds
        w, h = xmax - xmin, ymax - ymin
        centre = ((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0)
        self.scene.add_grid(
            "/ground", width=w, height=h, cell_size=max(w, h) / 20, section_size=max(w, h) / 4,
            position=centre, plane_color=(235, 235, 240), plane_opacity=0.0, fade_distance=4 * max(w, h),
        )  # fmt: skip
        corners = np.array([[xmin, ymin, 0], [xmax, ymin, 0], [xmax, ymax, 0], [xmin, ymax, 0]], dtype=float)
        segs = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
        self.scene.add_line_segments("/bounds", segs, colors=(60, 60, 60), thickness=3.0, thickness_units="screen")
        self._bounds = scene.bounds

    def _draw_world(self, snap: Snapshot, selected: int | None) -> None:
        scene = snap.scene
        known = snap.primary.known
        ids = set(snap.obstacle_ids)
        for oid in list(self._obstacles):
            if oid not in ids:
                handle = self._obstacles.pop(oid)[0]
                for part in self._bases.pop(oid):
                    part.remove()
                handle.remove()
        for i, (oid, o) in enumerate(zip(snap.obstacle_ids, scene.obstacles, strict=True)):
            color = SELECTED_COLOR if oid == selected else OBSTACLE_COLOR if known[i] else UNKNOWN_COLOR
            opacity = None if known[i] or oid == selected else UNKNOWN_OPACITY
            geom = (o.x, o.y, o.radius)
            have = self._obstacles.get(oid)
            if have is not None and have[1][2] == o.radius:
                handle, (base, edge) = have[0], self._bases[oid]
                if have[1] != geom:
                    handle.position = (o.x, o.y, OBSTACLE_HEIGHT / 2)
                    base.position = (o.x, o.y, 0.15)
                    edge.position = (o.x, o.y, 0.32)
                if have[2] != (color, opacity):
                    handle.color = color
                    handle.opacity = opacity
                    base.color = color
            else:
                if have is not None:
                    have[0].remove()
                    for part in self._bases.pop(oid):
                        part.remove()
                handle = self.scene.add_cylinder(
                    f"/obstacles/{oid}", radius=max(o.radius, 0.05), height=OBSTACLE_HEIGHT, color=color,
                    position=(o.x, o.y, OBSTACLE_HEIGHT / 2), opacity=opacity, radial_segments=RADIAL_SEGMENTS,
                )  # fmt: skip
                base = self.scene.add_cylinder(
                    f"/obstacle_bases/{oid}", radius=max(o.radius + BASE_MARGIN, BASE_MIN_RADIUS), height=0.3,
                    color=color, opacity=BASE_OPACITY, position=(o.x, o.y, 0.15), cast_shadow=False,
                    receive_shadow=False, radial_segments=RADIAL_SEGMENTS,
                )  # fmt: skip
                edge = self.scene.add_line_segments(
                    f"/obstacle_edges/{oid}", _circle(max(o.radius + BASE_MARGIN, BASE_MIN_RADIUS), 32),
                    colors=BASE_EDGE_COLOR, thickness=2.5, thickness_units="screen", position=(o.x, o.y, 0.32),
                )  # fmt: skip
                self._bind_obstacle(handle, oid)
                self._bind_obstacle(base, oid, anchor=handle)
                self._bases[oid] = (base, edge)
            self._obstacles[oid] = (handle, geom, (color, opacity))
        self._start.position = (*scene.start, 0.6)
        self._goal.position = (*scene.goal, 0.6)

    def _bind_obstacle(self, handle: viser.CylinderHandle, oid: int,
                       anchor: viser.CylinderHandle | None = None) -> None:  # fmt: skip
        """A click on ``handle`` selects (or deletes) obstacle ``oid``; a drag moves it.
        ``anchor``: the handle whose position is the obstacle's (the body, for its base ring)."""
        grab: dict[str, Any] = {}
        anchor = anchor or handle

        @handle.on_click
        def _(event) -> None:
            if self.on_obstacle_click is not None:
                self.on_obstacle_click(oid, event.client)

        @handle.on_drag
        async def _(event) -> None:  # async: phases arrive in order
            camera = np.asarray(event.client.camera.position, dtype=float)
            if event.phase == "start":
                point = np.asarray(event.start_position, dtype=float)
                grab["offset"] = np.asarray(anchor.position[:2]) - point[:2]
                grab["z"] = point[2:3]
                grab["gesture"] = next(self._gestures)  # the moves of one drag: one step to undo
                return
            if "offset" not in grab:
                return
            hit = ground_point(camera, np.asarray(event.end_position) - camera, float(grab["z"][0]))
            end = event.phase == "end"
            if hit is not None:  # a rejected position is reported once, on release
                x, y = hit[:2] + grab["offset"]
                reply = reply_to(event.client) if end else None
                self.submit(MoveObstacle(oid, float(x), float(y), gesture=grab["gesture"], reply=reply))
            if end:
                grab.clear()

    def _drag_marker(self, handle: viser.IcosphereHandle, which: str) -> None:
        grab: dict[str, Any] = {}

        @handle.on_drag
        async def _(event) -> None:
            camera = np.asarray(event.client.camera.position, dtype=float)
            if event.phase == "start":
                grab["offset"] = np.asarray(handle.position[:2]) - np.asarray(event.start_position[:2])
                grab["z"] = np.asarray(event.start_position[2:3], dtype=float)
                grab["gesture"] = next(self._gestures)
                return
            if "offset" not in grab:
                return
            hit = ground_point(camera, np.asarray(event.end_position) - camera, float(grab["z"][0]))
            if hit is None:
                return
            xmin, xmax, ymin, ymax = self._bounds or (-math.inf, math.inf, -math.inf, math.inf)
            x, y = (hit[:2] + grab["offset"]).tolist()
            x, y = min(max(x, xmin), xmax), min(max(y, ymin), ymax)  # start and goal stay in the world
            end = event.phase == "end"
            reply = reply_to(event.client) if end else None  # a rejection is reported once, on release
            if which == "goal":
                self.submit(MoveGoal(x, y, gesture=grab["gesture"], reply=reply))
            elif end:  # a new start restarts the flight: only on release
                self.submit(MoveStart(x, y, reply=reply))
                self._world = None  # redraw the markers from the world, whether the move is taken or not
            else:
                handle.position = (x, y, handle.position[2])
            if end:
                grab.clear()

    def _drop_vehicles(self) -> None:
        for nodes in self._vehicles.values():
            for h in [nodes.frame, nodes.marker, nodes.stem, nodes.sensing, nodes.label, nodes.leader, nodes.ring,
                      nodes.route, nodes.trapped, nodes.before, *nodes.arrows.values(), *nodes.trails,
                      *nodes.discs]:  # fmt: skip
                if h is not None:
                    h.remove()
        self._vehicles.clear()

    def _vehicle_nodes(self, v: VehicleView, opt: ViewOptions) -> _VehicleNodes:
        name = f"/vehicles/{v.planner}"
        frame = self.scene.add_frame(name, show_axes=False)
        (fv, ff), (rv, rf) = quadrotor_parts(QuadrotorParams())
        body = self.scene.add_mesh_simple(f"{name}/body", fv, ff, color=v.color, scale=opt.vehicle_scale,
                                          cast_shadow=False, receive_shadow=False)  # fmt: skip
        rotors = self.scene.add_mesh_simple(f"{name}/rotors", rv, rf, color=v.color, scale=opt.vehicle_scale,
                                            cast_shadow=False, receive_shadow=False)  # fmt: skip
        marker = self.scene.add_icosphere(f"/surface_marks/{v.planner}", radius=0.8, color=v.color, visible=False)
        stem = self.scene.add_line_segments(f"/surface_stems/{v.planner}", np.zeros((1, 2, 3), np.float32),
                                            colors=v.color, thickness=1.0, thickness_units="screen",
                                            visible=False)  # fmt: skip
        sensing = self.scene.add_line_segments(f"/sensing/{v.planner}", _circle(v.sensing_range),
                                               colors=v.color, thickness=1.5, thickness_units="screen")  # fmt: skip
        label = self.scene.add_label(f"/labels/{v.planner}", "", anchor="bottom-center", visible=False)
        leader = self.scene.add_line_segments(f"/leaders/{v.planner}", np.zeros((1, 2, 3), np.float32),
                                              colors=v.color, thickness=1.0, thickness_units="screen",
                                              visible=False)  # fmt: skip
        ring = self.scene.add_line_segments(f"/rings/{v.planner}", _circle(RING_RADIUS, 48), colors=v.color,
                                            thickness=3.0, thickness_units="screen", visible=False)  # fmt: skip
        return _VehicleNodes(frame, body, rotors, marker, stem, sensing, v.sensing_range, label, leader, ring)

    def _draw_vehicle(self, v: VehicleView, opt: ViewOptions, primary: bool, label_at: np.ndarray | None,
                      ring: float | None = None) -> None:  # fmt: skip
        nodes = self._vehicles.get(v.planner)
        if nodes is None:
            nodes = self._vehicles[v.planner] = self._vehicle_nodes(v, opt)
        key = (v.state.tobytes(), v.total.tobytes(), v.repulsion.tobytes(), len(v.trail), v.discs.tobytes(),
               v.sensing_range, opt, id(self._surface), primary, None if label_at is None else label_at.tobytes(),
               v.message, ring, v.trail_split,
               None if v.guidance is None else (v.guidance.route.tobytes(), v.guidance.trapped_at))  # fmt: skip
        if key == nodes.shown.get("frame"):
            return  # a vehicle that has ended: nothing to send
        nodes.shown["frame"] = key
        s = v.state
        pos = (float(s[S.X]), float(s[S.Y]), float(s[S.Z]))
        nodes.frame.position = pos
        nodes.frame.wxyz = wxyz_from_euler(float(s[S.ROLL]), float(s[S.PITCH]), float(s[S.YAW]))
        nodes.set(nodes.body, "scale", opt.vehicle_scale)
        nodes.set(nodes.rotors, "scale", opt.vehicle_scale)
        nodes.sensing.position = (pos[0], pos[1], 0.05)
        if ring is not None:
            nodes.ring.position = (pos[0], pos[1], 0.12)
            if ring != nodes.ring_radius:
                nodes.ring.points = _circle(ring, 48).astype(np.float32)
                nodes.ring_radius = ring
        nodes.set(nodes.ring, "visible", ring is not None)
        nodes.set(nodes.sensing, "visible", opt.sensing and primary)  # one circle: the chosen planner's
        if v.sensing_range != nodes.sensing_radius:
            nodes.sensing.points = _circle(v.sensing_range).astype(np.float32)
            nodes.sensing_radius = v.sensing_range
        surf = self._surface
        on_relief = surf is not None and opt.surface and opt.relief and self._relief_drawn
        if on_relief:
            assert surf is not None
            z = float(surfaces.height_at(surf, opt.surface_depth, np.array(pos[:2]))[0])
            nodes.marker.position = (pos[0], pos[1], z + 0.8)
            nodes.stem.points = np.array([[[pos[0], pos[1], z + 0.8], [pos[0], pos[1], 0.0]]], dtype=np.float32)
        nodes.set(nodes.marker, "visible", on_relief)
        nodes.set(nodes.stem, "visible", on_relief)
        if label_at is None:
            nodes.set(nodes.label, "visible", False)
            nodes.set(nodes.leader, "visible", False)
        else:
            text = f"{v.planner}: {v.label}"
            nodes.set(nodes.label, "text", text, key="label.text")
            nodes.label.position = tuple(label_at)
            nodes.leader.points = np.array([[pos, label_at]], dtype=np.float32)
            nodes.set(nodes.label, "visible", True)
            nodes.set(nodes.leader, "visible", True)
        self._draw_arrows(v, nodes, np.array(pos), opt)
        self._draw_trail(v, nodes, opt)
        self._draw_discs(v, nodes)
        self._draw_guidance(v, nodes, opt)

    def _draw_guidance(self, v: VehicleView, nodes: _VehicleNodes, opt: ViewOptions) -> None:
        """``harmonic``'s and ``escape``'s route (the way its field leads from where the
        vehicle is) as a line on the ground, and where ``escape`` was trapped last."""
        g = v.guidance
        route = np.zeros((0, 2)) if g is None else g.route
        if len(route) >= 2 and opt.trails:
            pts = np.column_stack([route, np.full(len(route), 0.15)])
            segs = np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)
            if nodes.route is None:
                nodes.route = self.scene.add_line_segments(f"/guides/{v.planner}/route", segs, colors=v.color,
                                                           thickness=2.0, thickness_units="screen")  # fmt: skip
            else:
                nodes.route.points = segs
                nodes.set(nodes.route, "visible", True)
        elif nodes.route is not None:
            nodes.set(nodes.route, "visible", False)
        trapped = None if g is None else g.trapped_at
        if trapped is not None:
            if nodes.trapped is None:
                nodes.trapped = self.scene.add_icosphere(f"/guides/{v.planner}/trapped", radius=0.9,
                                                         color=MINIMUM_COLOR, position=(*trapped, 0.9))  # fmt: skip
            else:
                nodes.trapped.position = (*trapped, 0.9)
                nodes.set(nodes.trapped, "visible", True)
        elif nodes.trapped is not None:
            nodes.set(nodes.trapped, "visible", False)

    def _draw_arrows(self, v: VehicleView, nodes: _VehicleNodes, origin: np.ndarray, opt: ViewOptions) -> None:
        rep = v.repulsion[np.hypot(v.repulsion[:, 0], v.repulsion[:, 1]) > 1e-9]
        wanted = {
            "attraction": v.attraction.reshape(1, 2),
            "repulsion": rep,
            "virtual": v.virtual.reshape(1, 2) if np.hypot(*v.virtual) > 1e-9 else np.zeros((0, 2)),
            "navigation": (
                np.zeros((0, 2)) if v.guidance is None or v.guidance.force is None else v.guidance.force.reshape(1, 2)
            ),  # fmt: skip
            "total": v.total.reshape(1, 2),
        }
        for kind, forces in wanted.items():
            handle = nodes.arrows.get(kind)
            show = kind in opt.arrows and len(forces) > 0
            if not show:
                if handle is not None:
                    nodes.set(handle, "visible", False)
                continue
            points = _force_arrows(origin, forces, opt.arrow_scale, opt.arrow_cap).astype(np.float32)
            if handle is None or handle.points.shape != points.shape:
                if handle is not None:
                    handle.remove()
                radius = ARROW_RADIUS[kind]
                handle = self.scene.add_arrows(
                    f"/arrows/{v.planner}/{kind}", points, colors=ARROW_PAINT[kind],
                    shaft_radius=radius, head_radius=2.5 * radius, head_length=6 * radius,
                )  # fmt: skip
                nodes.arrows[kind] = handle
                nodes.shown[f"{id(handle)}.visible"] = True
            else:
                handle.points = points
                nodes.set(handle, "visible", True)

    def _draw_trail(self, v: VehicleView, nodes: _VehicleNodes, opt: ViewOptions) -> None:
        """The trail in chunks of :data:`TRAIL_CHUNK` points (only the newest changes as it
        grows); the part flown before the last edit as one paler line (it was flown in
        the world before the edit: an obstacle added since may stand on it)."""
        trail = v.trail
        n = len(trail)
        split = min(v.trail_split, n)
        if n < nodes.trail_len or split != nodes.trail_split:  # a reset, or an edit: drawn again from the split
            for h in nodes.trails:
                h.remove()
            nodes.trails, nodes.trail_len = [], split
            if nodes.before is not None:
                nodes.before.remove()
                nodes.before = None
            if split >= 2:
                segs = np.stack([trail[: split - 1], trail[1:split]], axis=1).astype(np.float32)
                nodes.before = self.scene.add_line_segments(f"/trails/{v.planner}/before", segs, colors=_paler(v.color),
                                                            thickness=1.5, thickness_units="screen")  # fmt: skip
            nodes.trail_split = split
        start = max(split - 1, 0)  # the newer part joins the paler one at the edit
        if n != nodes.trail_len and n - start >= 2:
            done = max(nodes.trail_len - start, 0)
            first_dirty = max(0, (done - 1) // TRAIL_CHUNK)
            for k in range(first_dirty, (n - start - 2) // TRAIL_CHUNK + 1):
                chunk = trail[start + k * TRAIL_CHUNK : min(n, start + (k + 1) * TRAIL_CHUNK + 1)]
                segs = np.stack([chunk[:-1], chunk[1:]], axis=1).astype(np.float32)
                if k < len(nodes.trails):
                    nodes.trails[k].points = segs
                else:
                    name = f"/trails/{v.planner}/{split}-{k}"
                    trail_handle = self.scene.add_line_segments(
                        name, segs, colors=v.color, thickness=2.5, thickness_units="screen"
                    )
                    nodes.trails.append(trail_handle)
            nodes.trail_len = n
        shown = (opt.trails, len(nodes.trails), nodes.before is not None)
        if nodes.shown.get("trails") != shown:
            for h in [*nodes.trails, *([nodes.before] if nodes.before is not None else [])]:
                h.visible = opt.trails
            nodes.shown["trails"] = shown

    def _draw_discs(self, v: VehicleView, nodes: _VehicleNodes) -> None:
        key = v.discs.tobytes()
        if key == nodes.disc_key:
            return
        for h in nodes.discs:
            h.remove()
        nodes.discs = [
            self.scene.add_cylinder(
                f"/virtual/{v.planner}/{k}",
                radius=float(r),
                height=0.4,
                color=v.color,
                opacity=0.35,
                position=(float(x), float(y), 0.2),
                cast_shadow=False,
                radial_segments=RADIAL_SEGMENTS,
            )  # fmt: skip
            for k, (x, y, r) in enumerate(v.discs)
        ]
        nodes.disc_key = key

    # The potential map ---------------------------------------------------------------

    def _marks(self, key: str, name: str, points: np.ndarray, color: tuple[int, int, int], radius: float,
               visible: bool) -> Any:  # fmt: skip
        """Spheres of ``radius``, m, at ``points`` ``(K, 3)``, one batched mesh (the node
        ``name``, the map's part ``key``) (a point
        cloud of a few points slows headless Chromium's software renderer to 3 frames a
        second, and its size is in pixels). The node of the last map is updated in
        place, however many points (viser's client resizes a batch as its positions
        do); made only the first time."""
        points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        wxyzs = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (len(points), 1))
        old = self._map.get(key)
        if old is not None:
            old.batched_wxyzs = wxyzs  # before the positions: the two counts agree once both are set
            old.batched_positions = points
            old.visible = visible
            return old
        vertices, faces = _sphere(radius)
        return self.scene.add_batched_meshes_simple(
            name, vertices, faces, wxyzs, points,
            batched_colors=color, cast_shadow=False, receive_shadow=False, visible=visible,
        )  # fmt: skip

    def _lines(self, name: str, segments: np.ndarray, color: tuple[int, int, int], thickness: float,
               visible: bool) -> Any:  # fmt: skip
        """Line segments ``(K, 2, 3)``, m, of ``thickness`` px; ``None`` (the node removed)
        if there are none. The node of the last map is updated in place, however many
        segments (viser's client builds a line's geometry from its points whatever their
        count); made when there was none."""
        old = self._map.get(name)
        if not len(segments):
            if old is not None:
                old.remove()
            return None
        segments = np.asarray(segments, dtype=np.float32)
        if old is not None:
            old.points = segments
            old.visible = visible
            return old
        return self.scene.add_line_segments(name, segments, colors=color, thickness=thickness,
                                            thickness_units="screen", visible=visible)  # fmt: skip

    def _hairlines(self, name: str, segments: np.ndarray, color: tuple[int, int, int], visible: bool) -> Any:
        """Line segments ``(K, 2, 3)``, m, as 1-px lines (:func:`hairlines`); ``None``
        (the node removed) if there are none. The node of the last map is updated in
        place, its faces and vertices in one message batch (the faces first when they
        are fewer, so that none points past the vertices); made when there was none."""
        old = self._map.get(name)
        vertices, faces = hairlines(segments)
        if not len(faces):
            if old is not None:
                old.remove()
            return None
        if old is not None:
            if len(faces) < len(old.faces):
                old.faces, old.vertices = faces, vertices
            else:
                old.vertices, old.faces = vertices, faces
            old.visible = visible
            return old
        return self.scene.add_mesh_simple(name, vertices, faces, color=color, wireframe=True, visible=visible,
                                          cast_shadow=False, receive_shadow=False)  # fmt: skip

    def _ground(self, drawn: surfaces.Drawn, visible: bool) -> Any:
        """The heat map on the ground, an image over the map's bounds (row 0 at -y); the
        node of the last map updated in place (its image, bounds and place), made the
        first time."""
        xs, ys = drawn.surface.xs, drawn.surface.ys
        width, height = float(xs[-1] - xs[0]), float(ys[-1] - ys[0])
        centre = ((xs[0] + xs[-1]) / 2, (ys[0] + ys[-1]) / 2, MAP_Z)
        old = self._map.get("ground")
        if old is not None:
            _set_image(old, drawn)
            old.render_width, old.render_height = width, height
            old.position = centre
            old.visible = visible
            return old
        return self.scene.add_image(
            "/map/ground", drawn.image, render_width=width, render_height=height, format="jpeg",
            jpeg_quality=surfaces.JPEG_QUALITY,
            cast_shadow=False, receive_shadow=False, visible=visible, position=centre,
        )  # fmt: skip

    @property
    def surface(self) -> surfaces.Surface | None:
        """The potential grid of the map last drawn."""
        return self._surface

    @property
    def drawn(self) -> surfaces.Drawn | None:
        """The map last drawn: its basins, colour bar and timings."""
        return self._drawn

    def _show_surface(self, version: int, drawn: surfaces.Drawn) -> None:
        """Put a computed map on the scene (the surface service's hand-over thread): the
        nodes of the last map are updated in place (:meth:`_ground`, :meth:`_hairlines`,
        :meth:`_lines`, :meth:`_marks`; the 3D surface's GLB data), not removed and made again."""
        opt = drawn.options
        with self._surface_lock, self.server.atomic():
            shown = self._surface_shown
            handles: dict[str, Any] = {}
            if not opt.relief:  # the ground map: an image lies in its node's xy plane, row 0 at -y
                handles["ground"] = self._ground(drawn, shown)
            elif "ground" in self._map:
                self._map["ground"].visible = False
            if drawn.glb is not None:
                if self._glb is None:
                    self._glb = self.scene.add_glb("/surface/mesh", drawn.glb, visible=shown and opt.relief,
                                                   cast_shadow=False, receive_shadow=False)  # fmt: skip
                else:
                    self._glb.glb_data = drawn.glb
                    self._glb.visible = shown and opt.relief
            elif self._glb is not None:
                self._glb.visible = False
            lifted = drawn.contours + np.array([0.0, 0.0, 0.05 if opt.relief else 0.02], dtype=np.float32)
            handles["/map/contours"] = self._hairlines("/map/contours", lifted, CONTOUR_COLOR, shown)
            handles["/map/arrows"] = self._lines("/map/arrows", drawn.arrows, FIELD_ARROW_COLOR, 1.5, shown)
            handles["minima"] = self._marks("minima", "/surface/minima", drawn.minima, MINIMUM_COLOR, 1.0, shown)
            handles["saddles"] = self._marks("saddles", "/surface/saddles", drawn.saddles, SADDLE_COLOR, 0.6, shown)
            marks = np.concatenate([drawn.minima, drawn.saddles])
            stems = np.stack([marks, marks * np.array([1.0, 1.0, 0.0])], axis=1) if opt.relief else np.zeros((0, 2, 3))
            handles["/surface/stems"] = self._lines("/surface/stems", stems, STEM_COLOR, 1.0, shown)
            if "ground" not in handles and "ground" in self._map:
                handles["ground"] = self._map["ground"]
            self._map = handles
            self._relief_drawn = opt.relief
            self._surface = drawn.surface
            self._drawn = drawn

    def _show_map_handles(self) -> None:
        """Show or hide the whole map as :attr:`ViewOptions.surface` says (lock held)."""
        shown = self._surface_shown
        for name, h in self._map.items():
            if h is not None and not (name == "ground" and self._relief_drawn):
                h.visible = shown
        if self._glb is not None:
            self._glb.visible = shown and self._relief_drawn

    @property
    def _surface_handles(self) -> list:
        """Every handle of the map on the scene (the tests read their names)."""
        return [h for h in [*self._map.values(), self._glb] if h is not None]


def _set_image(handle: viser.ImageHandle, drawn: surfaces.Drawn) -> None:
    """Give the ground map's node ``handle`` the image of ``drawn``, sending the JPEG the
    map's worker encoded (:attr:`~apf_viz.output.maps.Drawn.jpeg`) as viser's own
    ``image`` setter sends the one it encodes (viser 1.1: the ``_format`` and ``_data``
    props)."""
    handle._image = drawn.image
    handle._format = "jpeg"
    handle._data = drawn.jpeg


def _paler(rgb: tuple[int, int, int], keep: float = 0.45) -> tuple[int, int, int]:
    """``rgb`` mixed with white, ``keep`` of it left."""
    r, g, b = (int(round(255 - keep * (255 - c))) for c in rgb)
    return r, g, b


def ring_radii(snap: Snapshot) -> dict[str, float]:
    """The radius of each vehicle's ring in compare mode, m: :data:`RING_RADIUS`, and
    :data:`RING_STEP` more for each vehicle before it (in the planners' order) within
    :data:`RING_NEAR` of it, so that the rings of vehicles in one place nest."""
    out: dict[str, float] = {}
    placed: list[tuple[np.ndarray, float]] = []
    for v in snap.vehicles:
        radius = RING_RADIUS
        while any(np.hypot(*(v.xy - xy)) < RING_NEAR and abs(r - radius) < 1e-9 for xy, r in placed):
            radius += RING_STEP
        placed.append((v.xy, radius))
        out[v.planner] = radius
    return out


def label_places(snap: Snapshot) -> dict[str, np.ndarray]:
    """Where each ended vehicle's label goes, m: :data:`LABEL_HEIGHT` above it; the
    labels of vehicles that ended within 8 m of one another (the planners stuck in one
    minimum) :data:`LABEL_STEP` apart towards -y, so that none hides another."""
    out: dict[str, np.ndarray] = {}
    for v in snap.vehicles:
        if v.outcome.value == "running":
            continue
        at = np.array([v.xy[0], v.xy[1], LABEL_HEIGHT])
        while any(np.hypot(*(at[:2] - p[:2])) < LABEL_STEP - 1e-9 for p in out.values()):
            at[1] -= LABEL_STEP
        out[v.planner] = at
    return out
