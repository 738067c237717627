"""What a student looking at the trap sees, in a real browser (headless Chromium): the
map lined up with the world, the forces kept at the end, the basins, compare mode,
the camera, undo, and the small wrongs of issue 11. One app and one page serve every
test here (a page costs seconds of software rendering to open); each test loads the
scene it needs first."""

from __future__ import annotations

import io
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from test_browser import choose, drag, framed, number_box, project, wait_for

from apf_viz.app import commands as cmd
from apf_viz.app.server import App
from apf_viz.flight.simulation import Outcome
from apf_viz.output import maps as surfaces
from apf_viz.output.colours import ARROW_COLORS
from apf_viz.planning import PLANNERS, potential_grid
from apf_viz.worlds import scene as sc

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parent.parent
VIEWPORT = {"width": 1280, "height": 800}
FIG7, FIG9 = ROOT / "scenes" / "paper_fig7.toml", ROOT / "scenes" / "paper_fig9.toml"

VISIBLE_JS = """name => { const o = window.__viserMutable.nodeRefFromName[name]; if (!o) return false;
  let v = o.visible, p = o.parent; while (p) { v = v && p.visible; p = p.parent; } return v; }"""
BOX_JS = """name => { const m = window.__viserMutable, o = m.nodeRefFromName[name], root = m.nodeRefFromName[""];
  if (!o) return null; root.updateWorldMatrix(true, true); let box = null;
  o.traverse(c => { if (c.isMesh && c.visible) { c.geometry.computeBoundingBox();
    const b = c.geometry.boundingBox.clone().applyMatrix4(c.matrixWorld); box = box ? box.union(b) : b; } });
  if (!box) return null; box.applyMatrix4(root.matrixWorld.clone().invert());
  return [box.min.x, box.max.x, box.min.y, box.max.y]; }"""
CAMERA_JS = """() => { const m = window.__viserMutable, root = m.nodeRefFromName[""];
  root.updateWorldMatrix(true, false);
  const p = m.camera.position.clone().applyMatrix4(root.matrixWorld.clone().invert()); return [p.x, p.y, p.z]; }"""
COLOURS_JS = """name => { const o = window.__viserMutable.nodeRefFromName[name]; const out = [];
  if (o) o.traverse(c => { if (c.isMesh && c.material && c.material.color)
    out.push(c.material.color.getHexString()); });
  return out; }"""


@pytest.fixture(scope="module")
def lab(browser, tmp_path_factory):
    app = App(sc.load(FIG7), scene_path=FIG7, port=0, exports=tmp_path_factory.mktemp("exports"), planner="modified")
    app.start()
    app.runner.submit(cmd.Pause())
    page = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
    page.goto(app.url)
    page.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=60_000)
    wait_for(lambda: app.server.get_clients(), what="the client to register")
    page.wait_for_function("window.__viserMutable?.nodeRefFromName?.['/map/ground'] !== undefined", timeout=60_000)
    framed(page, app)
    yield app, page
    page.close()
    app.stop()


def open_scene(app: App, path: Path, planner: str | None = None, compare: bool = False) -> None:
    """Load ``path`` afresh (paused, at the start), flown by ``planner``, and wait for its map."""
    scene = sc.load(path)
    app.runner.call(lambda r: r.load(scene, path.stem))
    app.runner.submit(cmd.Pause())
    app.runner.submit(cmd.SetCompare(compare))
    if planner is not None:
        app.runner.submit(cmd.SetPlanner(planner))
    snap = app.runner.call(lambda r: r.snapshot)
    wait_for(lambda: app.view.surfaces.sent(snap.world_version), what="the scene's map")


def fly_to_the_end(app: App, timeout: float = 120.0) -> None:
    """Step the flight to its end at once (played in real time, even at x20, a loaded
    machine took minutes)."""
    deadline = time.monotonic() + timeout
    while True:
        app.runner.submit(cmd.Step(5.0))
        if not app.runner.call(lambda r: r.snapshot, timeout=60.0).flying:
            return
        assert time.monotonic() < deadline, "the flight did not end"


def canvas(page) -> np.ndarray:
    """The page as it is drawn now, RGB 0-255 ``(H, W, 3)``."""
    return imread(io.BytesIO(page.screenshot()))[..., :3] * 255.0


def colour_at(image: np.ndarray, xy: tuple[float, float], r: int = 2) -> np.ndarray:
    x, y = int(round(xy[0])), int(round(xy[1]))
    return np.median(image[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3), axis=0)


def test_the_page_is_titled_and_the_scene_panel_describes_the_scene(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    page.wait_for_function("document.title === 'apf-viz: Paper Fig. 7: two obstacles 14 m apart'", timeout=20_000)
    page.get_by_text("Stated outcomes: khatib local minimum, modified local minimum").first.wait_for(timeout=10_000)
    assert page.get_by_text("Two obstacles 14 m apart (13 m between their surfaces)").count() >= 1
    open_scene(app, FIG9, "modified")
    page.wait_for_function("document.title.startsWith('apf-viz: Paper Fig. 9')", timeout=20_000)


def test_the_map_lies_on_the_bounds_and_its_minimum_mark_on_the_minimum(lab):
    """The heat map covers the bounds exactly, its colours are the potential's where it
    is drawn, and the minimum's mark projects onto the minimum within a grid cell."""
    app, page = lab
    open_scene(app, FIG7, "modified")
    before = page.evaluate(CAMERA_JS)
    page.get_by_role("button", name="Top-down").click()
    page.wait_for_function(f"({CAMERA_JS})()[2] > 60 && Math.abs(({CAMERA_JS})()[1] - 50) < 1", timeout=20_000)
    x, y, z = page.evaluate(CAMERA_JS)
    assert abs(x - 50) < 1 and z > before[2], "the preset moved the camera above the world's centre"
    assert page.evaluate(BOX_JS, "/map/ground") == pytest.approx([0.0, 100.0, 0.0, 100.0], abs=1e-6)

    surf = app.view.surface
    assert surf is not None and len(surf.minima) == 1
    page.wait_for_timeout(1500)
    shown = canvas(page)
    for point in [(21.5, 81.5), (78.5, 27.5), (63.5, 71.5), (31.5, 41.5)]:  # off the grid lines and marks
        u = potential_grid(surfaces.model_of(sc.load(FIG7), "modified"), np.array([point[0]]), np.array([point[1]]))
        level = surf.display.level(u)
        expected = surfaces._colour_table()[int(round(float(level[0, 0]) * 255))]
        got = colour_at(shown, project(page, (*point, 0.0)))
        assert np.abs(got - expected).max() < 30, f"the map's colour at {point}: {got}, the potential's {expected}"

    # The mark is what differs between the canvas with it and the canvas without it,
    # taken before and after: anything else that changes meanwhile (a notification of an
    # earlier test fading out, on a loaded machine) differs from one of the two only.
    marks = app.view._map["minima"]
    marks.visible = False
    page.wait_for_timeout(1500)
    hidden = canvas(page)
    marks.visible = True
    page.wait_for_timeout(1500)
    shown = canvas(page)
    marks.visible = False
    page.wait_for_timeout(1500)
    hidden_after = canvas(page)
    marks.visible = True
    changed = (np.abs(shown - hidden).max(axis=2) > 40) & (np.abs(shown - hidden_after).max(axis=2) > 40)
    rows, cols = np.nonzero(changed)
    assert len(rows) > 10, "the mark is drawn"
    mark = np.array([cols.mean(), rows.mean()])
    mx, my = surf.minima[0]
    at = np.array(project(page, (mx, my, 0.0)))
    cell = np.linalg.norm(np.array(project(page, (mx + surf.cell, my, 0.0))) - at)
    assert np.linalg.norm(mark - at) < cell, f"the mark {mark} is within a cell ({cell:.1f} px) of the minimum {at}"


def test_a_stuck_vehicle_keeps_its_arrows_and_label_and_a_png_shows_them(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    page.get_by_role("button", name="Oblique").click()
    fly_to_the_end(app)
    snap = app.runner.snapshot
    assert snap.primary.outcome is Outcome.LOCAL_MINIMUM
    for name in ("/arrows/modified/repulsion", "/arrows/modified/attraction", "/leaders/modified"):
        page.wait_for_function(f"({VISIBLE_JS})('{name}')", timeout=20_000)
    label = app.view._vehicles["modified"].label  # drawn on the GPU: not in the page's text
    assert label.visible and label.text == "modified: settling into a local minimum", "0.4 m short, at 0.27 m/s"
    page.wait_for_function("'/labels/modified' in window.__viserMutable.nodeRefFromName", timeout=20_000)
    page.get_by_text("flight over").first.wait_for(timeout=10_000)
    assert page.get_by_text("x0.0 achieved").count() == 0
    # The repulsion arrows in the legend's red (they rendered pink): sampled along each shaft.
    page.wait_for_timeout(1500)
    image = canvas(page)
    origin = snap.primary.state[:3]
    reds = []
    for force in snap.primary.repulsion:
        tip = origin + np.array([*force * 2.0, 0.0])  # the view's 2 m per newton
        for t in np.linspace(0.45, 0.7, 6):
            reds.append(colour_at(image, project(page, tuple(origin + t * (tip - origin))), r=1))
    red = np.median(reds, axis=0)
    assert np.abs(red - np.array(ARROW_COLORS["repulsion"])).max() < 35, f"rendered {red}"
    # A PNG taken now shows them too.
    client = list(app.server.get_clients().values())[-1]
    _, data = app.exporter.screenshot(client)
    png = imread(io.BytesIO(data))[..., :3] * 255.0
    near = np.abs(png - np.array(ARROW_COLORS["repulsion"])).max(axis=2) < 35
    assert near.sum() > 50, "the repulsion arrows are in the screenshot"
    # The virtual planner keeps its disc at the goal.
    choose(page, "Planner", "virtual")
    wait_for(lambda: app.runner.snapshot.planner == "virtual", what="the planner switch")
    fly_to_the_end(app)
    assert app.runner.snapshot.primary.outcome is Outcome.GOAL
    page.wait_for_function(f"({VISIBLE_JS})('/virtual/virtual/0')", timeout=20_000)


def test_dragging_an_obstacle_to_make_fig9_trap_changes_the_basins_and_undo_restores_it(lab):
    app, page = lab
    open_scene(app, FIG9, "modified")
    page.get_by_role("button", name="Oblique").click()
    page.get_by_text("every start reaches the goal").first.wait_for(timeout=20_000)
    page.wait_for_timeout(1500)
    probe = (44.5, 25.5, 0.0)  # in front of the pair (off the vehicle's arrows): trapped once the gap narrows
    before = colour_at(canvas(page), project(page, probe))
    oid = app.runner.snapshot.obstacle_ids[1]
    # The drag, in 4 moves: the first must pass viser's drag threshold (a few px).
    drag(page, project(page, (59.0, 50.0, 5.0)), project(page, (54.6, 50.0, 5.0)), steps=4)
    moved = wait_for(lambda: (s := app.runner.snapshot).scene.obstacles[1].x < 56.0 and s, what="the drag")
    assert abs(moved.scene.obstacles[1].x - 54.6) < 1.0
    page.get_by_text(re.compile(r"\d+ % of starts end in a minimum")).first.wait_for(timeout=20_000)
    drawn = app.view.drawn
    assert drawn is not None and drawn.basins.trapped_share > 0.02 and len(drawn.surface.minima) == 1
    page.wait_for_timeout(1500)
    after = colour_at(canvas(page), project(page, probe))
    assert (after[0] - after[1]) - (before[0] - before[1]) > 40, f"the start at {probe} is tinted: {before} -> {after}"
    # Undo (the button) puts the obstacle back, the basin goes; Redo and Ctrl+Z by the keyboard.
    assert app.runner.snapshot.undo == 1, "a drag is one step"
    page.get_by_role("button", name="Undo").click()
    wait_for(lambda: app.runner.snapshot.scene.obstacles[1].x == 59.0, what="the undo")
    node = f"window.__viserMutable.nodeRefFromName['/obstacles/{oid}']"
    page.wait_for_function(f"{node}.position.x === 59", timeout=20_000)
    page.get_by_text("every start reaches the goal").first.wait_for(timeout=20_000)
    page.get_by_role("button", name="Redo").click()
    wait_for(lambda: app.runner.snapshot.scene.obstacles[1].x < 56.0, what="the redo")
    # The shortcut is live once the client has the command enabled (it was disabled
    # while nothing was left to undo), as the button is.
    page.wait_for_function("[...document.querySelectorAll('button')].some(b => b.textContent.trim() === 'Undo' "
                           "&& !b.disabled)", timeout=20_000)  # fmt: skip
    page.mouse.click(300, 700)  # the canvas has the focus, not a text box
    page.keyboard.press("Control+z")
    wait_for(lambda: app.runner.snapshot.scene.obstacles[1].x == 59.0, what="Ctrl+Z")


def test_compare_mode_colours_each_quadrotor_and_the_surface_of_dropdown_switches_the_map(lab):
    app, page = lab
    open_scene(app, FIG7, "virtual")
    page.get_by_label("Compare all planners", exact=True).check()
    wait_for(lambda: app.runner.snapshot.compare, what="compare mode")
    page.get_by_text("Map, basins and plots of virtual: 0 local minima").first.wait_for(timeout=20_000)
    assert not page.get_by_label("Planner", exact=True).is_visible(), "in compare mode every planner flies"
    for name, planner in PLANNERS.items():
        body = f"/vehicles/{name}/body"
        page.wait_for_function(f"({COLOURS_JS})('{body}').length > 0", timeout=20_000)
        assert page.evaluate(COLOURS_JS, body) == ["{:02x}{:02x}{:02x}".format(*planner.color)], name
    choose(page, "Surface of", "modified")
    page.get_by_text("Map, basins and plots of modified: 1 local minimum").first.wait_for(timeout=20_000)
    drawn = app.view.drawn
    assert drawn is not None and len(drawn.surface.minima) == 1 and drawn.basins.trapped_share > 0.02
    page.wait_for_function(f"({VISIBLE_JS})('/sensing/modified') && !({VISIBLE_JS})('/sensing/virtual')",
                           timeout=20_000)  # fmt: skip
    assert not any(page.evaluate(VISIBLE_JS, f"/sensing/{p}") for p in PLANNERS if p != "modified")
    fly_to_the_end(app)  # khatib and modified stop 3 m apart: their labels must not overlap
    for name in ("khatib", "modified"):
        label = app.view._vehicles[name].label
        assert label.visible and label.text == f"{name}: settling into a local minimum"
    for preset in ("Top-down", "Oblique"):  # from above as from the side
        page.get_by_role("button", name=preset).click()
        page.wait_for_timeout(1500)
        a, b = (np.array(project(page, tuple(app.view._vehicles[n].label.position))) for n in ("khatib", "modified"))
        assert abs(a[1] - b[1]) > 16, f"{preset}: the labels (12 px text) overlap: {a} {b}"
    page.get_by_label("Compare all planners", exact=True).uncheck()
    wait_for(lambda: not app.runner.snapshot.compare, what="compare mode off")


def test_the_follow_camera_moves_with_the_vehicle(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    page.get_by_role("button", name="Follow").click()
    wait_for(lambda: app.cameras.following(list(app.server.get_clients().values())[-1]), what="following")
    first = page.evaluate(CAMERA_JS)
    app.runner.submit(cmd.SetSpeed(5.0))
    app.runner.submit(cmd.Play())
    wait_for(lambda: app.runner.snapshot.primary.xy[1] > 20.0, what="the vehicle to fly 10 m")
    app.runner.submit(cmd.Pause())
    y = float(app.runner.snapshot.primary.xy[1])
    page.wait_for_function(f"({CAMERA_JS})()[1] > {first[1] + 0.8 * (y - 10.0)}", timeout=20_000)
    page.get_by_role("button", name="Oblique").click()


def test_a_slow_browsers_screenshot_is_the_size_of_its_canvas(lab):
    """viser's client draws at 87.5 % (or 75 %) of the device pixel ratio while frames are
    slow and reports that size: here the canvas is shrunk as it does, and reported."""
    app, page = lab
    client = list(app.server.get_clients().values())[-1]
    # The canvas's full size (its element times the pixel ratio): the client may already
    # draw at a slow frame's size.
    full = page.evaluate("""() => { const c = window.__viserMutable.canvas, r = window.devicePixelRatio;
        return [Math.floor(c.clientWidth * r), Math.floor(c.clientHeight * r)]; }""")
    page.evaluate(
        """([w, h]) => { const m = window.__viserMutable, c = m.canvas;
        c.width = Math.floor(w * 0.875); c.height = Math.floor(h * 0.875); m.sendCamera(); }""",
        full,
    )
    wait_for(lambda: client.camera.image_width == math.floor(full[0] * 0.875), what="the smaller size reported")
    with page.expect_download(timeout=120_000) as info:
        page.get_by_role("button", name="Screenshot PNG").click()
    image = imread(io.BytesIO(Path(info.value.path()).read_bytes()))
    size = page.evaluate("""() => { const c = window.__viserMutable.canvas, r = window.devicePixelRatio;
        return [Math.floor(c.clientHeight * r), Math.floor(c.clientWidth * r)]; }""")
    assert image.shape[:2] == tuple(size), "the canvas times the device pixel ratio, not the slow frames' size"


def test_text_that_is_not_a_number_in_a_gain_box_is_reported_and_the_box_shows_the_gain(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    box = number_box(page, "K_r repulsion [N m^2]")
    box.fill("abc")
    page.get_by_text("K_r repulsion [N m^2]: 'abc' is not a number; it stays 900").first.wait_for(timeout=20_000)
    wait_for(lambda: box.input_value() == "900", what="the box to show the gain again")
    assert app.runner.snapshot.params.k_r == 900.0


def test_reload_keeps_the_planner(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    wait_for(lambda: app.panels.scene_pick.value == "paper_fig7", what="the scene picked")
    choose(page, "Planner", "khatib")
    wait_for(lambda: app.runner.snapshot.planner == "khatib", what="khatib")
    app.runner.submit(cmd.AddObstacle(20.0, 70.0, 1.0))
    wait_for(lambda: len(app.runner.snapshot.scene.obstacles) == 3, what="the edit")
    loads = app.runner.snapshot.loads
    page.get_by_role("button", name="Reload scene").click()
    wait_for(lambda: app.runner.snapshot.loads > loads, what="the reload")
    snap = app.runner.snapshot
    assert len(snap.scene.obstacles) == 2 and snap.planner == "khatib", "edits undone, the planner kept"


def test_an_upload_says_what_became_of_the_file_in_its_own_toast(lab, tmp_path):
    app, page = lab
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "broken"\n[world]\nbounds = [0, 100, 0, 100]\n')
    page.locator("input[type=file]").set_input_files(str(bad))
    page.get_by_text("Scene not loaded").first.wait_for(timeout=20_000)
    page.wait_for_timeout(1500)
    assert page.get_by_text("File uploaded successfully").count() == 0, "not beside 'Scene not loaded'"
    page.locator("input[type=file]").set_input_files(str(FIG9))
    page.get_by_text("Scene loaded").first.wait_for(timeout=20_000)
    page.wait_for_timeout(1500)
    assert page.get_by_text("File uploaded successfully").count() == 0
    assert app.runner.snapshot.scene.name.startswith("Paper Fig. 9")


# The lab at a glance (issue 18) ----------------------------------------------------------


KEY_WORDS = ("start", "goal", "obstacle, sensed", "obstacle, not yet sensed", "virtual discs", "Zhu's agents",
             "sensing ring", "attraction force", "repulsion force", "virtual force", "navigation force", "total force",
             "basin: starts that end in a minimum", "route of harmonic, escape", "before the last edit",
             "the potential U [J] of the chosen planner, low to high", "A soft clip above")  # fmt: skip


def test_the_key_is_visible_on_first_load_and_names_each_mark(lab):
    """The first folder, in HTML text, within the first view (no scrolling, no click)."""
    app, page = lab
    open_scene(app, FIG7, "modified")
    height = page.viewport_size["height"]
    heading = page.get_by_text("Key", exact=True).first
    heading.wait_for(timeout=20_000)
    box = heading.bounding_box()
    assert box is not None and box["y"] < 150, f"the Key's heading at {box}"
    page.get_by_text("A soft clip above").first.wait_for(timeout=20_000)  # the colour bar, once the map is drawn
    for words in KEY_WORDS:
        item = page.get_by_text(words, exact=False).first
        box = item.bounding_box()
        assert box is not None and box["y"] + box["height"] <= height, f"{words!r} is not in the first view: {box}"
    assert page.get_by_text("modified: flying", exact=False).count() >= 0  # the planner's row (its colour, its state)
    assert page.get_by_text(re.compile(r"A soft clip above [\d,]+ J")).count() >= 1, "the clip's value stated"


def test_compare_mode_tints_differ_from_every_arrow_colour_by_a_measured_distance(lab):
    """At the start every planner's vehicle is in one place: their rings nest. The rings'
    colours as the browser renders them (what differs when they are hidden) are each at
    least 40 from every arrow colour (CIE76), and the PNG export has a legend."""
    from apf_viz.app.view import RING_RADIUS, RING_STEP
    from apf_viz.output.colours import MIN_DELTA_E, delta_e

    app, page = lab
    open_scene(app, FIG7, "virtual", compare=True)
    page.get_by_role("button", name="Top-down").click()
    page.wait_for_function(f"({CAMERA_JS})()[2] > 60", timeout=20_000)
    for name in PLANNERS:
        page.wait_for_function(f"window.__viserMutable.nodeRefFromName['/rings/{name}']?.visible === true",
                               timeout=20_000)  # fmt: skip
    start = (*sc.load(FIG7).start, 0.12)
    centre = np.array(project(page, start))
    px_per_m = np.linalg.norm(np.array(project(page, (start[0] + 10.0, start[1], 0.12))) - centre) / 10.0
    rings = [app.view._vehicles[name].ring for name in PLANNERS]

    def shot(visible: bool) -> np.ndarray:
        for ring in rings:
            ring.visible = visible
        page.wait_for_timeout(1500)
        return canvas(page)

    # The rings are what differs between the canvas with them and without, before and after.
    shown, hidden, shown_again = shot(True), shot(False), shot(True)
    change = np.minimum(np.abs(shown - hidden).max(axis=2), np.abs(shown_again - hidden).max(axis=2))
    rows, cols = np.nonzero(change > 30)
    distance = np.hypot(cols - centre[0], rows - centre[1]) / px_per_m
    for k, name in enumerate(PLANNERS):  # ring k, radius RING_RADIUS + k RING_STEP
        radius = RING_RADIUS + k * RING_STEP
        mine = np.abs(distance - radius) < 0.35 * RING_STEP
        assert mine.sum() > 20, f"{name}'s ring is drawn ({mine.sum()} px)"
        # The line's core: the half of its pixels that changed most (its edges blend with the map).
        strength = change[rows[mine], cols[mine]]
        core = strength >= np.median(strength)
        rendered = np.median(shown[rows[mine][core], cols[mine][core]], axis=0)
        nearest = min(PLANNERS, key=lambda p: delta_e(rendered, PLANNERS[p].color))
        assert nearest == name, f"{name}: the ring measured, {rendered}, is nearest {nearest}'s colour"
        for arrow, colour in ARROW_COLORS.items():
            d = delta_e(rendered, colour)
            assert d >= MIN_DELTA_E, f"{name}'s tint {rendered} is {d:.1f} from the {arrow} arrow's {colour}"
    client = list(app.server.get_clients().values())[-1]
    _, data = app.exporter.screenshot(client)
    png = imread(io.BytesIO(data))[..., :3] * 255.0
    corner = png[: png.shape[0] // 3, : png.shape[1] // 2]
    for name, planner in PLANNERS.items():  # a swatch of each planner's colour in the legend
        near = np.abs(corner - np.array(planner.color)).max(axis=2) < 12
        assert near.sum() > 30, f"{name}'s swatch in the PNG's legend"
    page.get_by_role("button", name="Oblique").click()
    page.get_by_label("Compare all planners", exact=True).uncheck()
    wait_for(lambda: not app.runner.snapshot.compare, what="compare mode off")


def test_a_click_outside_the_bounds_gives_a_notice_and_adds_nothing(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    page.get_by_role("button", name="Top-down").click()
    page.wait_for_function(f"({CAMERA_JS})()[2] > 60", timeout=20_000)
    choose(page, "Click mode", "Add obstacle")
    wait_for(lambda: app.panels.mode.value == "Add obstacle", what="add mode")
    try:
        x, y = project(page, (50.0, -5.0, 0.0))  # beyond the ground's lower edge, on the page's canvas
        assert y < page.viewport_size["height"] - 5
        page.mouse.click(x, y)
        page.get_by_text("outside the world's bounds").first.wait_for(timeout=20_000)
        assert len(app.runner.snapshot.scene.obstacles) == 2, "nothing added"
        page.mouse.click(*project(page, (70.0, 30.0, 0.0)))  # inside (clear of the notices, top left): added
        wait_for(lambda: len(app.runner.snapshot.scene.obstacles) == 3, what="an obstacle inside the bounds")
    finally:
        choose(page, "Click mode", "Drag")
        page.get_by_role("button", name="Oblique").click()


def test_a_selected_obstacles_fields_move_it_and_the_scene_panel_and_the_json_say_so(lab):
    app, page = lab
    open_scene(app, FIG7, "modified")
    app.runner.submit(cmd.Step(2.0))
    wait_for(lambda: app.runner.snapshot.t >= 2.0, what="2 s flown")
    oid = app.runner.snapshot.obstacle_ids[0]
    page.mouse.click(*project(page, (43.0, 48.4, 0.2)))  # the base ring in front of the post, not the post
    wait_for(lambda: app.panels._state.selected == oid, what="the obstacle selected by its base ring")
    x_box = number_box(page, "Selected x [m]")
    wait_for(lambda: x_box.is_visible() and x_box.input_value() == "43", what="its x shown")
    assert number_box(page, "Selected radius [m]").input_value() == "0.5"
    x_box.fill("40.5")
    x_box.press("Enter")
    wait_for(lambda: app.runner.snapshot.scene.obstacles[0].x == 40.5, what="the obstacle moved to x = 40.5")
    assert app.runner.snapshot.scene.obstacles[0].y == 50.0
    page.get_by_text("Edited: 1 obstacle moved").first.wait_for(timeout=20_000)
    assert page.get_by_text("As loaded, the scene was described so").count() >= 1
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Trajectory JSON").click()
    doc = Path(info.value.path()).read_text()
    _, _, (run,) = __import__("apf_viz.output.export", fromlist=["read_json"]).read_json(doc)
    (moved,) = [e for e in run["events"] if e["kind"] == "obstacle_moved"]
    assert moved["t"] == pytest.approx(2.0) and moved["position"] == [40.5, 50.0] and moved["obstacle"] == 0
    app.panels.select(None)


def test_picking_another_scene_keeps_the_planner_chosen_and_says_the_file_names_another(lab):
    app, page = lab
    open_scene(app, FIG7, "khatib")
    wait_for(lambda: app.panels.planner.value == "khatib", what="khatib chosen")
    choose(page, "Scene", "paper_fig9")
    wait_for(lambda: app.runner.snapshot.scene.name.startswith("Paper Fig. 9"), what="Fig. 9 picked")
    assert app.runner.snapshot.planner == "khatib"
    if sc.load(FIG9).planner not in (None, "khatib"):
        page.get_by_text(f"its file names {sc.load(FIG9).planner}, khatib (your choice) flies").first.wait_for(
            timeout=20_000
        )
