"""What the app shows a student of the trap, without a browser: the map lined up with
the world (heat map, soft clip, the 3D surface's marks), the basins of attraction and
how often a flying quadrotor agrees with them, the camera's framing, the labels of
vehicles stuck together, and the small wrongs of issue 11 (the status after a flight,
the counts, a map that arrives while paused, the screenshot's size on a slow browser)."""

from __future__ import annotations

import dataclasses
import io
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_for
from PIL import Image

from apf_viz.app import commands as cmd
from apf_viz.app.view import hairlines
from apf_viz.flight.simulation import Outcome, Simulation, make_vehicle
from apf_viz.output import maps as surfaces
from apf_viz.planning import potential_grid
from apf_viz.worlds import scene as sc
from apf_viz.worlds.params import SimParams

ROOT = Path(__file__).resolve().parent.parent
FIG7, FIG9 = ROOT / "scenes" / "paper_fig7.toml", ROOT / "scenes" / "paper_fig9.toml"


@pytest.fixture(scope="module")
def fig7() -> sc.Scene:
    return sc.load(FIG7)


@pytest.fixture(scope="module")
def fig9_trapped() -> sc.Scene:
    """Fig. 9 with its right obstacle dragged from x = 59 to 54.6 m: the modified APF
    gets a local minimum at (52, 39) (the issue's scenario)."""
    fig9 = sc.load(FIG9)
    obstacles = list(fig9.obstacles)
    assert obstacles[1].x == 59.0
    obstacles[1] = dataclasses.replace(obstacles[1], x=54.6)
    return dataclasses.replace(fig9, obstacles=tuple(obstacles))


@pytest.fixture
def make_app(tmp_path):
    from apf_viz.app.server import App

    apps = []

    def make(scene: sc.Scene, **kw):
        a = App(scene, port=0, exports=tmp_path / "exports", **kw)
        apps.append(a)
        return a

    yield make
    for a in apps:
        a.stop()


# The map ----------------------------------------------------------------------------------


def test_the_heat_map_covers_the_bounds_with_row_zero_at_ymin_and_the_potentials_colours(fig7):
    drawn = surfaces.draw(fig7, "modified", None, surfaces.MapOptions(basins=False, glb=False))
    image, surf = drawn.image, drawn.surface
    h, w, _ = image.shape
    xmin, xmax, ymin, ymax = fig7.bounds
    table = surfaces._colour_table()
    rng = np.random.default_rng(7)
    model = surfaces.model_of(fig7, "modified")
    checked = 0
    for i, j in zip(rng.integers(0, h, 400), rng.integers(0, w, 400), strict=True):
        x = xmin + (j + 0.5) * (xmax - xmin) / w  # pixel centres span the bounds exactly
        y = ymin + (i + 0.5) * (ymax - ymin) / h  # row 0 at ymin
        if min(math.hypot(x - o.x, y - o.y) - o.radius for o in fig7.obstacles) < 3.0:
            continue  # the repulsion's steep walls: between grid points the colour is interpolated
        u = potential_grid(model, np.array([x]), np.array([y]))
        expected = table[int(round(float(surf.display.level(u)[0, 0]) * 255))]
        assert np.abs(image[i, j].astype(float) - expected).max() < 12, (x, y)
        checked += 1
    assert checked > 300


def test_the_soft_clip_has_no_plateau_and_the_colour_bar_reads_back_in_joules(fig7):
    """The repulsion peaks are far above the rest: clipped, a tenth of the map was one
    flat colour with stair-step edges; the soft clip keeps rising to the top."""
    surf = surfaces.compute(fig7, "modified")
    level = surf.level()
    assert (level >= 0.999).mean() < 0.002, "almost nothing at the very top colour"
    d = surf.display
    u = np.linspace(d.lo, d.hi, 10_001)
    lv = d.level(u)
    assert (np.diff(lv) > 0).all(), "strictly rising: every potential its own colour"
    assert d.value(lv) == pytest.approx(u, rel=1e-6, abs=1e-6)
    bar = surfaces.colour_bar(surf)
    positions, values = zip(*bar.ticks, strict=True)
    assert list(values) == sorted(values) and values[0] == pytest.approx(d.lo)
    assert "soft clip" in bar.note and "J" in bar.note


def test_on_the_3d_surface_the_marks_sit_on_it_at_the_minimum(fig7):
    drawn = surfaces.draw(fig7, "modified", None, surfaces.MapOptions(relief=True, depth=20.0))
    surf = drawn.surface
    assert len(surf.minima) == 1 and drawn.glb is not None
    (mx, my, mz), (x, y) = drawn.minima[0], surf.minima[0]
    assert (mx, my) == (x, y)
    assert mz == pytest.approx(surfaces.height_at(surf, 20.0, surf.minima)[0] + 0.6)
    assert -20.0 < mz < 0.0, "below the ground, on the surface"
    vertices, _, _ = surfaces.height_field(surf, 20.0)
    j, i = np.searchsorted(surf.xs, x), np.searchsorted(surf.ys, y)
    assert vertices[i * len(surf.xs) + j, 2] + 0.6 == pytest.approx(mz, abs=1e-9), "at a grid point: the mesh's height"


# Basins of attraction ---------------------------------------------------------------------


def test_the_basins_of_fig9_appear_when_the_obstacle_is_dragged_in(fig9_trapped):
    fig9 = sc.load(FIG9)
    free = surfaces.basins(surfaces.compute(fig9, "modified"), fig9)
    assert len(free.sinks) == 0 and free.trapped_share == 0.0, "as shipped, every start reaches the goal"
    surf = surfaces.compute(fig9_trapped, "modified")
    b = surfaces.basins(surf, fig9_trapped)
    assert len(b.sinks) == 1 and np.hypot(*(b.sinks[0] - surf.minima[0])) <= 2 * surf.cell
    assert b.sinks[0] == pytest.approx((52.0, 39.0), abs=2 * surf.cell)
    assert 0.02 < b.trapped_share < 0.5
    sink_cell = (np.searchsorted(surf.ys, surf.minima[0][1]), np.searchsorted(surf.xs, surf.minima[0][0]))
    assert b.label[sink_cell] == 1, "the minimum lies in its own basin"
    assert b.label[np.searchsorted(surf.ys, 95.0), np.searchsorted(surf.xs, 50.0)] == surfaces.GOAL
    drawn = surfaces.draw(fig9_trapped, "modified", None, surfaces.MapOptions(glb=False))
    plain = surfaces.draw(fig9_trapped, "modified", None, surfaces.MapOptions(glb=False, basins=False))
    tinted = np.abs(drawn.image.astype(int) - plain.image.astype(int)).max(axis=2) > 20
    assert 0.02 < tinted.mean() < 0.5, "the basin is tinted on the ground map"


@pytest.mark.slow
def test_the_basin_map_agrees_with_quadrotors_flown_from_a_sample_of_cells(fig9_trapped, record_property):
    """The map's basins come from a kinematic descent of the field from rest; the
    quadrotor has inertia, a controller and a stall test. From 30 cells of the trapped
    basin and 30 of the goal's (seeded; cells more than 3 m from an obstacle's
    surface), each flown from rest, most end as the map says: 59 of 60 did when this
    was written (all 30 trapped; one start the map sends to the goal was trapped too),
    and 78 of 80 in a trial with 40 of each."""
    surf = surfaces.compute(fig9_trapped, "modified")
    b = surfaces.basins(surf, fig9_trapped)
    ii, jj = np.nonzero(b.label != surfaces.BLOCKED)
    points = np.column_stack([surf.xs[jj], surf.ys[ii]])
    obs = fig9_trapped.obstacle_array()
    gap = np.hypot(points[:, None, 0] - obs[None, :, 0], points[:, None, 1] - obs[None, :, 1]) - obs[:, 2]
    clearance = gap.min(axis=1)
    label = b.label[ii, jj]
    rng = np.random.default_rng(11)
    picked = {
        kind: rng.choice(np.flatnonzero((clearance > 3.0) & sel), 30, replace=False)
        for kind, sel in (("trapped", label > 0), ("goal", label == surfaces.GOAL))
    }
    cells = np.concatenate(list(picked.values()))
    vehicles = [make_vehicle(dataclasses.replace(fig9_trapped, start=tuple(map(float, points[k]))), "modified")
                for k in cells]  # fmt: skip
    results = Simulation(vehicles, SimParams()).run()
    tally: Counter[tuple[str, str]] = Counter()
    for k, r in zip(cells, results, strict=True):
        said = "trapped" if label[k] > 0 else "goal"
        flew = {Outcome.GOAL: "goal", Outcome.LOCAL_MINIMUM: "trapped"}.get(r.outcome, r.outcome.value)
        tally[(said, flew)] += 1
        if said == flew == "trapped":
            # stuck by that minimum (a stuck quadrotor swings round it, here up to 5 m off)
            assert np.hypot(*(r.final_position[:2] - b.sinks[0])) < 8.0
    agree = {kind: tally[(kind, kind)] / len(picked[kind]) for kind in picked}
    record_property("basin_flight_agreement", agree)
    print(f"basin map vs flights: {dict(tally)}; agreement {agree}")
    assert agree["trapped"] >= 0.85 and agree["goal"] >= 0.85, dict(tally)


# The camera, the labels -------------------------------------------------------------------


def test_a_preset_frames_the_whole_world_inside_the_view_and_centres_it():
    from apf_viz.app import camera

    bounds = (0.0, 100.0, 0.0, 100.0)
    points = camera.world_points(bounds, 10.0)
    fov, aspect = math.radians(75.0), 956 / 800  # the canvas left of the docked panel at 1280 x 800
    for preset in ("Oblique", "Top-down"):
        position, look_at = camera.framing(points, camera.direction_of(preset), fov, aspect)
        forward, right, up = camera._basis(position - look_at, np.array([0.0, 0.0, 1.0]))
        rel = points - position
        z = rel @ forward
        u = (rel @ right) / z / (math.tan(fov / 2) * aspect)
        v = (rel @ up) / z / math.tan(fov / 2)
        assert (z > 0).all() and np.abs(u).max() <= 1 - 2 * camera.MARGIN + 1e-6
        assert np.abs(v).max() <= 1 - 2 * camera.MARGIN + 1e-6
        assert max(np.abs(u).max(), np.abs(v).max()) > 1 - 2 * camera.MARGIN - 0.01, "as large as fits"
        assert u.min() + u.max() == pytest.approx(0.0, abs=0.01) and v.min() + v.max() == pytest.approx(0.0, abs=0.01)


def test_labels_of_vehicles_stuck_together_do_not_overlap(fig7):
    from apf_viz.app.runner import Runner
    from apf_viz.app.view import LABEL_STEP, label_places

    runner = Runner(fig7, planner="modified", compare=True)
    while runner.snapshot.flying:
        runner.advance(20.0)
    snap = runner.snapshot
    stuck = [v for v in snap.vehicles if v.outcome is Outcome.LOCAL_MINIMUM]
    assert len(stuck) >= 2 and np.hypot(*(stuck[0].xy - stuck[1].xy)) < 8.0, "two stuck close together"
    places = label_places(snap)
    assert set(places) == {v.planner for v in snap.vehicles}
    at = np.array(list(places.values()))
    gaps = np.hypot(*(at[:, None, :2] - at[None, :, :2]).transpose(2, 0, 1)) + np.eye(len(at)) * 1e9
    assert gaps.min() >= LABEL_STEP - 1e-9, "apart on the ground plane: from above as from the side"


# Small wrongs ------------------------------------------------------------------------------


def test_the_status_says_the_flight_is_over_not_x0_achieved(make_app, fig7):
    app = make_app(fig7, planner="modified")
    app.runner.submit(cmd.Play())
    while app.runner.snapshot.primary.outcome is Outcome.RUNNING:
        app.runner.advance(20.0)
    app.draw()
    text = app.panels.status.content
    assert "achieved" not in text and "flight over" in text, text


def test_the_status_counts_one_local_minimum_and_one_saddle_in_the_singular(make_app, fig7):
    app = make_app(fig7, planner="modified")
    app.runner.advance(0.0)
    app.draw()
    wait_for(lambda: app.view.surface is not None, timeout=60.0, what="the map")
    app.runner.advance(0.1)  # a new snapshot: the status is written again, with the map
    app.draw()
    text = app.panels.status.content
    surf = app.view.surface
    assert len(surf.minima) == 1
    assert "1 local minimum at" in text and "1 local minima" not in text, text
    if len(surf.saddles) == 1:
        assert "1 saddle" in text and "1 saddles" not in text, text


def test_a_map_that_arrives_while_paused_reaches_the_status(make_app, fig9_trapped):
    """The frame loop drew only when the snapshot or the view's options changed; a
    map computed after the last snapshot (paused after an edit) left the status telling
    of the old map."""
    fig9 = sc.load(FIG9)
    app = make_app(fig9, planner="modified").start()
    app.runner.submit(cmd.Pause())
    wait_for(lambda: "every start reaches the goal" in app.panels.status.content, timeout=60.0,
             what="the first map in the status")  # fmt: skip
    app.runner.submit(cmd.MoveObstacle(app.runner.snapshot.obstacle_ids[1], 54.6, 50.0))
    wait_for(lambda: "% of starts end in a minimum" in app.panels.status.content, timeout=30.0,
             what="the new map in the status")  # fmt: skip


class _Camera:
    def __init__(self, w: int, h: int):
        self.image_width, self.image_height = w, h
        self.fov = math.radians(75.0)
        self.position, self.look_at, self.up_direction = (0.0, -80.0, 60.0), (50.0, 50.0, 0.0), (0.0, 0.0, 1.0)
        self._callbacks = []

    def on_update(self, cb):
        self._callbacks.append(cb)

    def report(self, w: int, h: int) -> None:
        self.image_width, self.image_height = w, h
        for cb in self._callbacks:
            cb(self)


class _Client:
    """What the app reads of a viser client: its camera, and a renderer that records the
    size asked for."""

    client_id = 1

    def __init__(self, w: int, h: int):
        self.camera = _Camera(w, h)
        self.rendered: list[tuple[int, int]] = []

    def atomic(self):
        import contextlib

        return contextlib.nullcontext()

    def get_render(self, height: int, width: int, **kw) -> np.ndarray:
        self.rendered.append((width, height))
        return np.zeros((height, width, 4), dtype=np.uint8)


def test_a_screenshot_is_the_canvas_size_while_slow_frames_shrink_the_reported_one(make_app, fig7):
    """A slow browser's client draws at 87.5 % (or 75 %) of its pixel ratio and reports
    that size: a 1400 x 900 view came out 1225 x 787."""
    app = make_app(fig7, planner="modified")
    client = _Client(1400, 900)
    app.cameras.watch(client)
    client.camera.report(1225, 787)  # 0.875: slow frames
    app.exporter.screenshot(client)
    client.camera.report(1050, 675)  # 0.75
    app.exporter.screenshot(client)
    assert client.rendered == [(1400, 900), (1400, 900)]
    client.camera.report(1000, 900)  # the window made narrower: a new size
    app.exporter.screenshot(client)
    assert client.rendered[-1] == (1000, 900)


class _SlowRenderer(_Client):
    """A browser that takes 0.4 s to render a frame (software WebGL does): it records
    the frames the app drew while it rendered."""

    def __init__(self, app):
        super().__init__(1280, 720)
        self.app = app
        self.drawn_while: list[int] = []

    def get_render(self, height: int, width: int, **kw) -> np.ndarray:
        before = self.app.frames_drawn
        time.sleep(0.4)
        self.drawn_while.append(self.app.frames_drawn - before)
        return super().get_render(height, width, **kw)


def test_a_screenshot_holds_the_view_while_the_browser_renders_and_the_flight_goes_on(make_app, fig7):
    """While the browser renders the screenshot, the app draws no frame (the browser
    renders the frame asked for, not a queue of newer ones); the flight goes on, and
    the view draws again as soon as the screenshot is taken."""
    app = make_app(fig7, planner="modified").start()
    app.runner.submit(cmd.SetSpeed(1.0))
    app.runner.submit(cmd.Play())
    deadline = time.monotonic() + 30.0
    while app.frames_drawn < 5 and time.monotonic() < deadline:
        time.sleep(0.05)
    client = _SlowRenderer(app)
    t0 = app.runner.snapshot.t
    app.exporter.screenshot(client)
    assert client.drawn_while == [0]
    assert app.runner.snapshot.t > t0  # the flight flew on meanwhile
    after = app.frames_drawn
    time.sleep(0.5)
    assert app.frames_drawn > after


def test_the_status_says_when_the_machine_cannot_keep_the_speed_asked(make_app, fig7):
    """A flight paced below the speed asked for (a loaded machine) says so, with both
    factors; at the speed asked it says what it achieved."""
    import dataclasses

    from apf_viz.app.panels import BUSY_SHARE, status_text

    app = make_app(fig7, planner="modified")
    app.runner.submit(cmd.Play())
    app.runner.advance(1.0)
    snap = app.runner.snapshot
    busy = dataclasses.replace(snap, playing=True, speed=5.0, rate=3.0)
    assert 3.0 < BUSY_SHARE * 5.0
    assert "x3.0 of x5 asked, the machine is busy" in status_text(busy, None)
    kept = dataclasses.replace(snap, playing=True, speed=5.0, rate=4.9)
    text = status_text(kept, None)
    assert "x4.9 achieved" in text and "busy" not in text


def test_hairlines_are_the_segments_as_flat_slivers():
    """Each segment of non-zero length is one triangle whose first edge is the segment
    and whose third corner lies a thousandth of its length to its left: the triangle
    faces +z (lit as the ground), and its wireframe draws the segment. A segment of no
    length is dropped (its triangle would have no normal)."""
    rng = np.random.default_rng(4)
    segments = rng.uniform(-50.0, 50.0, (200, 2, 3)).astype(np.float32)
    segments[:, :, 2] = rng.uniform(0.0, 1.0, (200, 1))  # level segments, at any height
    segments[7, 1] = segments[7, 0]
    vertices, faces = hairlines(segments)
    kept = np.delete(segments, 7, axis=0)
    assert vertices.dtype == np.float32 and faces.dtype == np.uint32 and faces.shape == (199, 3)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert np.array_equal(a, kept[:, 0]) and np.array_equal(b, kept[:, 1])
    length = np.linalg.norm(kept[:, 1] - kept[:, 0], axis=1)
    assert np.allclose(np.linalg.norm(c - b, axis=1), 1e-3 * length, rtol=1e-3)
    normal = np.cross(b - a, c - a)
    assert (normal[:, 2] > 0).all() and np.allclose(normal[:, :2], 0.0, atol=1e-3 * np.abs(normal[:, 2:]).max())
    empty_v, empty_f = hairlines(np.zeros((0, 2, 3)))
    assert empty_v.shape == (0, 3) and empty_f.shape == (0, 3)


def test_a_new_map_updates_the_nodes_of_the_last_one_in_place(make_app, fig9_trapped):
    """The map's nodes (heat map, contours, marks, the 3D surface) are updated through
    their handles when a new map comes, not removed and made again: the same handles,
    the same node names, no node added, and they hold the new map."""
    from apf_viz.app.viewstate import ViewOptions

    fig9 = sc.load(FIG9)
    app = make_app(fig9, planner="modified", options=ViewOptions(field_arrows=True))
    view = app.view
    view.notify(app.runner.snapshot)
    assert view.surfaces.sent(app.runner.snapshot.world_version, timeout=60.0) is not None
    first = view.drawn
    before = dict(view._map)
    glb = view._glb
    assert glb is not None and all(before[k] is not None for k in ("ground", "/map/contours", "/map/arrows", "minima"))
    added = Counter()
    for kind in ("add_image", "add_line_segments", "add_mesh_simple", "add_batched_meshes_simple", "add_glb"):
        made = getattr(view.scene, kind)
        setattr(view.scene, kind, lambda *a, _made=made, _kind=kind, **kw: (added.update([_kind]), _made(*a, **kw))[1])
    # The obstacle that makes the trap (as fig9_trapped moves it): another map, other
    # counts of contour segments and of minima.
    app.runner.submit(cmd.MoveObstacle(app.runner.snapshot.obstacle_ids[1], 54.6, 50.0))
    app.runner.advance(0.0)
    snap = app.runner.snapshot
    view.notify(snap)
    assert view.surfaces.sent(snap.world_version, timeout=60.0) is not None
    drawn = view.drawn
    assert drawn is not first and len(drawn.minima) != len(first.minima)
    assert len(drawn.contours) != len(first.contours)
    assert not added, f"nodes made again: {dict(added)}"
    for key, handle in before.items():
        if handle is not None:
            assert view._map[key] is handle and view._map[key].name == handle.name
    assert view._glb is glb
    assert view._map["ground"].image is drawn.image
    # The browser is sent the JPEG the map's worker encoded, and it is the map's image.
    ground = view._map["ground"]
    assert ground._format == "jpeg" and ground._data == drawn.jpeg
    decoded = np.asarray(Image.open(io.BytesIO(ground._data)).convert("RGB")).astype(int)
    assert decoded.shape == drawn.image.shape and np.abs(decoded - drawn.image).mean() < 2.0
    lifted = drawn.contours + np.array([0.0, 0.0, 0.02], dtype=np.float32)
    vertices, faces = hairlines(lifted)
    contours = view._map["/map/contours"]
    assert contours.wireframe and len(faces) == len(drawn.contours)
    assert np.array_equal(contours.vertices, vertices) and np.array_equal(contours.faces, faces)
    assert np.array_equal(view._map["/map/arrows"].points, drawn.arrows.astype(np.float32))
    minima = view._map["minima"]
    assert np.array_equal(minima.batched_positions, drawn.minima.astype(np.float32))
    assert minima.batched_wxyzs.shape == (len(drawn.minima), 4)
    # Drawn as the 3D surface: its GLB data replaced in the same node.
    app.state.update(relief=True)
    view.notify(snap)
    wait_for(lambda: view.drawn is not drawn and view.drawn.options.relief, timeout=60.0, what="the 3D surface")
    assert view.drawn.glb is not None
    assert view._glb is glb and glb.glb_data == view.drawn.glb and "add_glb" not in added
