"""The app in a real browser: headless Chromium (software WebGL) against a server on a
free port. Each test acts as a user does (clicks, drags, typing) and checks what
reached the runner or came back as a download."""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_for
from matplotlib.image import imread

from apf_viz.app import commands as cmd
from apf_viz.app.server import App
from apf_viz.output import export
from apf_viz.planning import PLANNERS
from apf_viz.worlds import scene as sc

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parent.parent
VIEWPORT = {"width": 1280, "height": 800}


def near_obstacle_scene() -> sc.Scene:
    """Start 18 m from an obstacle's surface: sensed at once, out of the 15 m range."""
    return sc.Scene(
        name="near", bounds=(0.0, 100.0, 0.0, 100.0), start=(50.0, 10.0), goal=(50.0, 95.0),
        obstacles=(sc.Obstacle(50.0, 30.0, 2.0),),
    )  # fmt: skip


@pytest.fixture
def app(tmp_path):
    a = App(near_obstacle_scene(), port=0, exports=tmp_path / "exports", planner="modified").start()
    a.runner.submit(cmd.Pause())
    a.runner.submit(cmd.Step(0.1))  # the obstacle is sensed; the vehicle waits
    yield a
    a.stop()


def open_page(browser, app: App):
    before = set(app.server.get_clients())
    page = browser.new_page(viewport=VIEWPORT, accept_downloads=True)
    page.goto(app.url)
    page.wait_for_function("!document.body.innerText.includes('Connecting')", timeout=60_000)
    # This page's client: the one that was not there before (a second page must not be
    # checked against the first page's camera).
    client = wait_for(lambda: next((c for k, c in app.server.get_clients().items() if k not in before), None),
                      what="the page's client to register")  # fmt: skip
    # Wait until the world has reached this client's scene graph.
    page.wait_for_function("window.__viserMutable?.nodeRefFromName?.['/vehicles/modified/body'] !== undefined",
                           timeout=60_000)  # fmt: skip
    framed(page, app, client=client)
    return page


VIEW_JS = """() => { const m = window.__viserMutable, root = m.nodeRefFromName[""];
  root.updateWorldMatrix(true, false);
  const p = m.camera.position.clone().applyMatrix4(root.matrixWorld.clone().invert());
  return [p.x, p.y, p.z, m.canvas.width, m.canvas.height]; }"""


def framed(page, app: App, hold_s: float = 0.5, client=None) -> None:
    """Wait until the page's camera is where the server framed it for the canvas as it
    now is, and stays there for ``hold_s``: the control panel docks after the first
    report, the canvas narrows, and the server frames the world again for it (on a
    slow machine seconds later; a drag aimed before that lands elsewhere). ``client``
    is the page's (default: the last to connect)."""
    client = client if client is not None else client_of(app)
    deadline = time.monotonic() + 30
    since = None
    while True:
        x, y, z, w, h = page.evaluate(VIEW_JS)
        try:
            server = np.asarray(client.camera.position)
            reported = (client.camera.image_width, client.camera.image_height)
        except AssertionError:  # not reported yet
            server, reported = np.full(3, np.nan), (0, 0)
        ok = reported == (w, h) and np.allclose(server, (x, y, z), atol=1e-3)
        now = time.monotonic()
        if not ok:
            since = None
        elif since is None:
            since = now
        elif now - since >= hold_s:
            return
        assert now < deadline, f"the camera was not framed for the canvas within 30 s: {reported} vs {(w, h)}"
        time.sleep(0.05)


@pytest.fixture
def page(browser, app):
    p = open_page(browser, app)
    yield p
    p.close()


def client_of(app: App):
    clients = list(app.server.get_clients().values())
    assert len(clients) >= 1
    return clients[-1]


PROJECT_JS = """([x, y, z]) => {
  const m = window.__viserMutable, root = m.nodeRefFromName[""], cam = m.camera;
  root.updateWorldMatrix(true, false);
  cam.updateMatrixWorld();
  const v = cam.position.clone().set(x, y, z).applyMatrix4(root.matrixWorld).project(cam);
  const r = m.canvas.getBoundingClientRect();
  return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
}"""


def project(page, point: tuple[float, float, float]) -> tuple[float, float]:
    """Screen position (px) of a world point (m) as the page draws it: through its own
    three.js camera and the scene's root frame, once the camera holds still (the pose the
    server sets on connect may still be arriving or easing in)."""
    seen = page.evaluate(PROJECT_JS, list(point))
    deadline = time.monotonic() + 20
    while True:
        page.wait_for_timeout(150)
        now = page.evaluate(PROJECT_JS, list(point))
        if max(abs(now[0] - seen[0]), abs(now[1] - seen[1])) < 0.5:
            return now[0], now[1]
        assert time.monotonic() < deadline, "the camera did not settle within 20 s"
        seen = now


def choose(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def number_box(page, label: str):
    """The box where the value labelled ``label`` is typed: a slider's number box, or a
    gain's own box (the row of the label holds it)."""
    row = page.locator("label", has_text=label).first.locator(
        "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
    )
    return row.locator("input:not([type=hidden])").first


def test_the_page_connects_and_the_canvas_shows_the_rendered_world(page):
    deadline = time.monotonic() + 30  # software rendering on a loaded machine: the map may come late
    while True:
        time.sleep(2.0)  # a few frames of software rendering
        png = page.locator("canvas").first.screenshot()
        image = imread(io.BytesIO(png))[..., :3]
        flat = image.reshape(-1, 3)
        background = np.median(flat[:: max(1, len(flat) // 2000)], axis=0)
        differs = np.abs(flat - background).max(axis=1) > 0.05
        if differs.mean() > 0.10 or time.monotonic() > deadline:
            break
    assert differs.mean() > 0.10, "most of the canvas is blank"
    colours = len(np.unique((flat * 31).astype(int), axis=0))
    assert colours > 200, f"only {colours} colours: the surface and objects are not drawn"


def test_a_click_in_add_obstacle_mode_places_an_obstacle_where_the_ray_meets_the_ground(page, app):
    choose(page, "Click mode", "Add obstacle")
    wait_for(lambda: app.panels.mode.value == "Add obstacle", what="the mode to reach the server")
    page.mouse.click(*project(page, (30.0, 60.0, 0.0)))
    snap = wait_for(lambda: len(app.runner.snapshot.scene.obstacles) == 2 and app.runner.snapshot, what="an obstacle")
    added = snap.scene.obstacles[1]
    assert math.hypot(added.x - 30.0, added.y - 60.0) < 1.0 and added.radius == app.panels.radius.value
    name = f"/obstacles/{snap.obstacle_ids[1]}"
    page.wait_for_function(f"window.__viserMutable.nodeRefFromName['{name}'] !== undefined", timeout=20_000)


def test_dragging_an_obstacle_moves_it_and_changes_the_planners_force(page, app):
    before = app.runner.snapshot
    assert np.allclose(before.primary.repulsion, 0.0), "out of range at first"
    drag(page, project(page, (50.0, 30.0, 5.0)), project(page, (50.0, 20.0, 5.0)))
    snap = wait_for(lambda: (s := app.runner.snapshot).scene.obstacles[0].y < 22.0 and s, what="the obstacle to move")
    moved = snap.scene.obstacles[0]
    assert abs(moved.x - 50.0) < 1.0 and abs(moved.y - 20.0) < 1.0
    assert snap.primary.repulsion[0, 1] < -1.0, "the moved obstacle now pushes the vehicle back"
    assert np.linalg.norm(snap.primary.total - before.primary.total) > 1.0


LOCKS_JS = "window.__viserPointer.cameraLockReasons()"


def drag(page, start: tuple[float, float], end: tuple[float, float], steps: int = 8) -> None:
    """Press at ``start``, move to ``end`` in ``steps``, hold, release, as a user does;
    each stage waits until viser's client has taken it (software WebGL draws only a few
    frames a second): the press must grab a node (its camera lock says so), the first
    moves turn it into a drag, and the release ends it."""
    page.mouse.move(*start)
    page.wait_for_timeout(300)  # hovered, as a hand would be
    page.mouse.down()
    try:
        page.wait_for_function(f"{LOCKS_JS}.length > 0", timeout=10_000)
    except Exception as e:
        raise AssertionError(f"the press at {start} grabbed no draggable node") from e
    for k in range(1, steps + 1):
        page.mouse.move(start[0] + (end[0] - start[0]) * k / steps, start[1] + (end[1] - start[1]) * k / steps)
        if k == 1:
            page.wait_for_function(f"{LOCKS_JS}.includes('node-drag')", timeout=10_000)
        page.wait_for_timeout(30)
    page.wait_for_timeout(300)
    page.mouse.move(*end)
    page.mouse.up()
    page.wait_for_function(f"{LOCKS_JS}.length === 0", timeout=10_000)


def test_dragging_the_goal_past_the_bounds_keeps_it_inside_and_a_refused_start_goes_back(page, app):
    drag(page, project(page, (50.0, 95.0, 0.6)), project(page, (75.0, 130.0, 0.6)))
    wait_for(lambda: app.runner.snapshot.scene.goal[1] == 100.0, what="the goal to move to the bound")
    gx, gy = app.runner.snapshot.scene.goal
    assert 60.0 < gx < 90.0 and gy == 100.0, "clamped to the world's edge, not refused"
    assert page.get_by_text("Not applied").count() == 0
    # The start dropped onto the obstacle at (50, 30): refused, reported once, and its marker goes back.
    drag(page, project(page, (50.0, 10.0, 0.6)), project(page, (50.0, 30.0, 0.6)))
    page.get_by_text("Not applied").first.wait_for(timeout=20_000)
    assert page.get_by_text("Not applied").count() == 1
    assert app.runner.snapshot.scene.start == (50.0, 10.0)
    marker = "window.__viserMutable.nodeRefFromName['/markers/start'].position"
    page.wait_for_function(f"Math.abs({marker}.y - 10) < 1e-6", timeout=20_000)


def test_a_slider_change_reaches_the_runner(page, app):
    box = number_box(page, "K_r repulsion [N m^2]")
    box.fill("1234")
    box.press("Enter")
    wait_for(lambda: app.runner.snapshot.params.k_r == 1234.0, what="k_r = 1234 in the runner")
    assert app.runner.call(lambda r: r.world.planner_edits["modified"]["k_r"]) == 1234.0


def test_a_value_typed_beyond_a_sliders_range_applies_its_end_and_says_so_nowhere(page, app):
    box = number_box(page, "K_r repulsion [N m^2]")
    box.fill("-5")
    box.press("Enter")
    wait_for(lambda: app.runner.snapshot.params.k_r == 0.0, what="k_r = 0 (the slider's low end) in the runner")
    speed = number_box(page, "Speed (x real time)")
    speed.fill("1000")
    speed.press("Enter")
    wait_for(lambda: app.runner.snapshot.speed == 20.0, what="speed x20 (the slider's high end) in the runner")
    page.wait_for_timeout(1000)  # a refusal would show by now
    assert page.get_by_text("Not applied").count() == 0, "no refusal of what was applied"
    wait_for(lambda: float(box.input_value()) == 0.0 and float(speed.input_value()) == 20.0,
             what="the boxes showing what was applied")  # fmt: skip


def test_the_trajectory_download_is_a_csv_with_the_documented_header(page, app):
    app.runner.submit(cmd.Step(1.0))
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Trajectory CSV").click()
    download = info.value
    text = Path(download.path()).read_text()
    assert text.splitlines()[0] == ",".join(export.CSV_HEADER)
    assert download.suggested_filename.startswith("near_modified_") and download.suggested_filename.endswith(".csv")
    written = app.exporter.folder / download.suggested_filename
    assert written.read_text() == text, "the same file is written under exports/"
    assert len(export.read_csv(text)["modified"]) >= 20


def test_the_screenshot_download_is_a_png_of_the_view(page, app):
    with page.expect_download(timeout=120_000) as info:
        page.get_by_role("button", name="Screenshot PNG").click()
    download = info.value
    data = Path(download.path()).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and download.suggested_filename.endswith(".png")
    image = imread(io.BytesIO(data))
    canvas = page.evaluate("() => { const c = window.__viserMutable.canvas; return [c.clientHeight, c.clientWidth]; }")
    assert image.shape[:2] == tuple(canvas), "the size of the view in the browser"
    assert len(np.unique((image[..., :3] * 31).astype(int).reshape(-1, 3), axis=0)) > 100, "a rendered view"
    assert (app.exporter.folder / download.suggested_filename).read_bytes() == data


def test_compare_mode_shows_one_vehicle_per_planner(page, app):
    page.get_by_label("Compare all planners", exact=True).check()
    wait_for(lambda: app.runner.snapshot.compare, what="compare mode in the runner")
    names = [f"/vehicles/{p}/body" for p in PLANNERS]
    js = "names => names.every(n => window.__viserMutable.nodeRefFromName[n] !== undefined)"
    page.wait_for_function(js, arg=names, timeout=30_000)
    shown = page.evaluate(
        "() => Object.keys(window.__viserMutable.nodeRefFromName).filter(n => /^\\/vehicles\\/[^/]+$/.test(n))"
    )
    assert sorted(shown) == sorted(f"/vehicles/{p}" for p in PLANNERS)


def test_a_bad_upload_shows_a_notification_and_leaves_the_world_as_it_was(page, app, tmp_path):
    before = app.runner.snapshot
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "broken"\n[world]\nbounds = [0, 100, 0, 100]\n[start]\nposition = [10, 10]\n'
                   '[goal]\nposition = [90, 90]\n[[obstacles]]\nposition = [50, "fifty"]\n')  # fmt: skip
    page.locator("input[type=file]").set_input_files(str(bad))
    note = page.get_by_text("broken.toml: obstacles[0].position[1]: must be a number")
    note.wait_for(timeout=20_000)
    after = app.runner.snapshot
    assert after.scene == before.scene and after.loads == before.loads and after.world_version == before.world_version


def test_an_upload_of_a_good_scene_replaces_the_world(page, app):
    page.locator("input[type=file]").set_input_files(str(ROOT / "scenes" / "paper_fig9.toml"))
    wait_for(lambda: app.runner.snapshot.scene.name.startswith("Paper Fig. 9"), what="the uploaded scene")
    assert len(app.runner.snapshot.scene.obstacles) == 2


def test_clients_connected_at_once_see_the_same_world(browser, app, page):
    second = open_page(browser, app)
    try:
        app.runner.submit(cmd.AddObstacle(70.0, 40.0, 1.5))
        app.runner.submit(cmd.MoveObstacle(0, 45.0, 33.0))
        read = """() => { const m = window.__viserMutable.nodeRefFromName;
            const o = m['/obstacles/1'], z = m['/obstacles/0'], v = m['/vehicles/modified'];
            if (!o || !z || !v) return null;
            return [o.position.x, o.position.y, z.position.x, z.position.y, v.position.x, v.position.y]; }"""
        expected = [70.0, 40.0, 45.0, 33.0, *app.runner.snapshot.primary.xy]
        for p in (page, second):
            # A node just made can show at the origin for a frame before its position lands.
            p.wait_for_function(f"({read})()?.[0] === 70 && ({read})()?.[2] === 45", timeout=20_000)
            np.testing.assert_allclose(p.evaluate(read), expected, atol=1e-4)
        assert len(app.server.get_clients()) == 2
    finally:
        second.close()


def test_the_scene_download_is_the_edited_world_as_toml(page, app):
    app.runner.submit(cmd.AddObstacle(20.0, 70.0, 3.0))
    with page.expect_download(timeout=30_000) as info:
        page.get_by_role("button", name="Download scene (TOML)").click()
    download = info.value
    assert download.suggested_filename == "near.toml"
    scene = sc.loads(Path(download.path()).read_text(), "near.toml")
    assert scene == app.runner.call(lambda r: r.scene())
    assert scene.obstacles[-1] == sc.Obstacle(20.0, 70.0, 3.0)


def test_an_uploaded_scene_joins_the_scene_list_and_reload_undoes_edits(page, app):
    page.locator("input[type=file]").set_input_files(str(ROOT / "scenes" / "paper_fig9.toml"))
    wait_for(lambda: app.runner.snapshot.source == "paper_fig9 (uploaded)", what="the uploaded scene")
    # The runner publishes the loaded world before the upload handler lists the entry.
    wait_for(lambda: "paper_fig9 (uploaded)" in app.panels.scene_pick.options, what="the scene list entry")
    app.runner.submit(cmd.AddObstacle(20.0, 70.0, 1.0))
    wait_for(lambda: len(app.runner.snapshot.scene.obstacles) == 3, what="the added obstacle")
    page.get_by_role("button", name="Reload scene").click()
    wait_for(lambda: len(app.runner.snapshot.scene.obstacles) == 2, what="the reloaded scene")
    assert app.runner.snapshot.scene.obstacles == sc.load(ROOT / "scenes" / "paper_fig9.toml").obstacles


PINGS_JS = """() => {
  // Count the app's frame requests that reach the page between two animation frames
  // (the page applies its queue in its frame, so this is how many frames it takes in one).
  const m = window.__viserMutable, q = m.messageQueue, push = q.push.bind(q);
  window.__pings = {since: 0, max: 0, total: 0};
  q.push = (message) => {
    if (message.type === "LocalStorageGetItemRequestMessage" && message.request_uuid === "apf-viz-frame") {
      window.__pings.since += 1; window.__pings.total += 1;
    }
    return push(message);
  };
  const loop = () => {
    const p = window.__pings; p.max = Math.max(p.max, p.since); p.since = 0;
    requestAnimationFrame(loop);
  };
  requestAnimationFrame(loop);
}"""


def test_the_app_sends_frames_no_faster_than_the_browser_applies_them(browser, tmp_path):
    """In compare mode, flying, the app would draw 60 frames a second; a browser that
    renders in software draws a few. Each frame waits for the page to apply the last:
    the page never takes more than one frame between two of its own, unless the app
    gave up waiting (after WAIT_S), and the app's frames are the page's answers."""
    from apf_viz.app.pacing import WAIT_S

    a = App(sc.load(ROOT / "scenes" / "paper_fig7.toml"), port=0, exports=tmp_path, compare=True).start()
    try:
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(a.url)
        page.wait_for_function("window.__viserMutable?.nodeRefFromName?.['/vehicles/virtual/body'] !== undefined",
                               timeout=60_000)  # fmt: skip
        a.runner.submit(cmd.Play())
        page.wait_for_timeout(2000)
        page.evaluate(PINGS_JS)
        f0, n0, w0 = a.frames_drawn, a.pacer.answers, a.pacer.waits
        t0 = time.monotonic()
        page.wait_for_timeout(4000)
        # The app's counts first, then the page's: the page has seen every request the app
        # counts an answer to, but one (in flight when the hook was installed).
        frames, answers, waits = a.frames_drawn - f0, a.pacer.answers - n0, a.pacer.waits - w0
        elapsed = time.monotonic() - t0
        pings = page.evaluate("() => window.__pings")
        assert a.runner.snapshot.playing and answers >= 3, f"{answers} answers from the page in {elapsed:.1f} s"
        assert pings["total"] >= answers - 1, pings  # the page saw the requests it answered
        assert pings["max"] <= 1 + waits, pings
        assert frames <= answers + waits + 1
        assert waits <= elapsed / WAIT_S + 1
        page.close()
    finally:
        a.stop()
