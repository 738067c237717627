"""The app's soak: a server under viewers, reconnects, uploads and edits for minutes,
its memory, threads and open files measured at the start and the end.

``python tests/studies/run.py soak`` runs :func:`soak` (10 minutes) and prints its
figures; ``--tiny`` (the suite's smoke run) runs it for 9 s. The server is ``apf-viz serve`` in a process of
its own, so that what is measured is the server alone (``/proc/PID``: resident memory,
threads, open file descriptors) and its surface worker. The viewers speak viser's
websocket protocol as a browser does (:class:`WireViewer`): one decodes what it gets
and acts through the GUI (sliders, the planner, compare mode, Reset, clicks that add
obstacles, uploads of scene files, good and hostile ones), the others only take what
is sent, and one at a time of them is closed and connected again.

:func:`big_upload_memory` measures what a big scene costs the server and what is left
of it once another scene replaces it.
"""

from __future__ import annotations

import os
import queue
import random
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.worlds import scene as scenes

Figure = dict[str, Any]


class WireViewer:
    """A viewer over viser's websocket, without a browser: it reports a camera (which
    makes it a connected client) and reads every message sent to it. If ``decode``, it
    also keeps the GUI's inputs by label (so that it can change them, as a person does
    in the browser) and the notifications it was shown."""

    def __init__(self, url: str, *, decode: bool = False):
        import msgspec
        import viser
        import websockets.sync.client
        from websockets.typing import Subprotocol

        self._msgpack = msgspec.msgpack
        protocol = Subprotocol(f"viser-v{viser.__version__}")
        self.ws = websockets.sync.client.connect(url.replace("http", "ws"), subprotocols=[protocol], max_size=None)
        self.decode = decode
        self.inputs: dict[str, str] = {}
        """GUI inputs' uuids by label."""
        self.notes: list[tuple[str, str]] = []
        """``(title, body)`` of every notification shown or updated."""
        self.received = 0
        """Bytes received."""
        self.send(
            {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (50.0, -30.0, 60.0), "fov": 1.0,
             "near": 0.1, "far": 1000.0, "image_height": 720, "image_width": 1280, "look_at": (50.0, 50.0, 0.0),
             "up_direction": (0.0, 0.0, 1.0)}
        )  # fmt: skip
        self._thread = threading.Thread(target=self._receive, name="wire-viewer", daemon=True)
        self._thread.start()

    def send(self, message: dict[str, Any]) -> None:
        self.ws.send(self._msgpack.encode(message))

    def _receive(self) -> None:
        import websockets
        import zstandard

        try:
            for data in self.ws:
                self.received += len(data)
                if not self.decode or isinstance(data, str):  # viser sends bytes
                    continue
                size, packed = int.from_bytes(data[0:8], "little"), int.from_bytes(data[8:16], "little")
                frame = self._msgpack.decode(zstandard.ZstdDecompressor().decompress(data[16 : 16 + packed], size))
                for m in frame["messages"]:
                    self._note(m)
        except (websockets.ConnectionClosed, OSError):
            pass

    def _note(self, m: dict[str, Any]) -> None:
        kind, props = m.get("type", ""), m.get("props")
        if kind.startswith("Gui") and isinstance(props, dict) and "label" in props and "uuid" in m:
            self.inputs[props["label"]] = m["uuid"]
        elif kind in ("NotificationShowMessage", "NotificationUpdateMessage") and isinstance(props, dict):
            self.notes.append((str(props.get("title", "")), str(props.get("body", ""))))

    def set(self, label: str, value: Any) -> None:
        """Set the GUI input labelled ``label`` (a slider, a dropdown, a checkbox, a button) to ``value``."""
        self.send({"type": "GuiUpdateMessage", "uuid": self.inputs[label], "updates": {"value": value}})

    def click_ground(self, x: float, y: float) -> None:
        """A click on the scene whose ray meets the ground at ``(x, y)``."""
        self.send({"type": "ScenePointerMessage", "event_type": "click", "ray_origin": (x, y, 50.0),
                   "ray_direction": (0.0, 0.0, -1.0), "screen_pos": ((0.5, 0.5),), "modifier": None})  # fmt: skip

    def upload(self, label: str, name: str, content: bytes, part: int = 512 * 1024) -> None:
        """Upload ``content`` as the file ``name`` through the upload button ``label``, in parts as a browser does."""
        button, transfer = self.inputs[label], uuid.uuid4().hex
        parts = [content[i : i + part] for i in range(0, len(content), part)]
        self.send({"type": "FileTransferStartUpload", "source_component_uuid": button, "transfer_uuid": transfer,
                   "filename": name, "mime_type": "application/toml", "part_count": len(parts),
                   "size_bytes": len(content)})  # fmt: skip
        for i, p in enumerate(parts):
            self.send({"type": "FileTransferPart", "source_component_uuid": button, "transfer_uuid": transfer,
                       "part_index": i, "content": p})  # fmt: skip

    def wait_for(self, test: Callable[[WireViewer], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not test(self):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)


class Server:
    """``apf-viz serve SCENE --port 0`` in a process of its own (its own session)."""

    def __init__(self, scene: str = "paper_fig7", exports: Path | None = None, *extra: str):
        self._tmp = tempfile.TemporaryDirectory(prefix="apf-viz-soak-")
        folder = exports or Path(self._tmp.name) / "exports"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "apf_viz", "serve", scene, "--port", "0", "--exports", str(folder), *extra],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True, cwd=self._tmp.name,
        )  # fmt: skip
        self.output: queue.Queue[str] = queue.Queue()
        assert self.proc.stdout is not None
        stdout = self.proc.stdout
        threading.Thread(target=lambda: [self.output.put(line) for line in stdout], daemon=True).start()
        deadline = time.monotonic() + 90
        self.url = ""
        while not self.url:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.stop()
                raise RuntimeError("the server printed no address within 90 s")
            try:
                line = self.output.get(timeout=1.0)
            except queue.Empty:
                continue
            match = re.search(r"apf-viz: serving .* on (http://\S+)", line)
            if match:
                self.url = match.group(1)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def children(self) -> list[int]:
        """The server's child processes (the surface worker, multiprocessing's resource tracker)."""
        try:
            text = Path(f"/proc/{self.pid}/task/{self.pid}/children").read_text()
        except OSError:
            return []
        return [int(p) for p in text.split()]

    def answers(self) -> bool:
        try:
            with urllib.request.urlopen(self.url, timeout=10) as page:
                return page.status == 200
        except OSError:
            return False

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._tmp.cleanup()


def process_figures(pid: int) -> dict[str, float]:
    """Resident memory (MB), threads and open file descriptors of process ``pid``."""
    status = Path(f"/proc/{pid}/status").read_text()
    rss_kb = int(re.search(r"VmRSS:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
    threads = int(re.search(r"Threads:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
    return {"rss_mb": round(rss_kb / 1024, 1), "threads": threads, "open_files": len(os.listdir(f"/proc/{pid}/fd"))}


def big_scene(count: int = 1000, side: float = 300.0, seed: int = 3) -> bytes:
    """A scene file of ``count`` obstacles over ``side`` x ``side`` m (the size the
    limits are chosen to carry), flown by the ``virtual`` planner: one obstacle of
    radius 0.5 to 1.5 m in each of ``count`` cells of a 6 m grid drawn at random (away
    from the start and the goal), jittered within its cell, so that none touch."""
    rng = np.random.default_rng(seed)
    cell = 6.0
    n = int(side // cell)
    start, goal = (side / 2, 5.0), (side / 2, side - 5.0)
    centres = (np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2) + 0.5) * cell
    clear = np.minimum(np.hypot(*(centres - start).T), np.hypot(*(centres - goal).T)) > 12.0
    centres = centres[clear]
    if count > len(centres):
        raise ValueError(f"{count} obstacles do not fit {side:g} m x {side:g} m in {cell:g} m cells")
    chosen = centres[np.sort(rng.choice(len(centres), count, replace=False))]
    radii = rng.uniform(0.5, 1.5, count)
    jitter = rng.uniform(-1.0, 1.0, (count, 2)) * (cell / 2 - 1.5 - radii)[:, None]
    xy, radii = np.round(chosen + jitter, 3), np.round(radii, 3)
    obstacles = tuple(scenes.Obstacle(float(x), float(y), float(r)) for (x, y), r in zip(xy, radii, strict=True))
    scene = scenes.Scene(name=f"{count} obstacles over {side:g} m x {side:g} m (seed {seed})",
                         bounds=(0.0, side, 0.0, side), start=start, goal=goal, obstacles=obstacles,
                         planner="virtual")  # fmt: skip
    return scenes.dumps(scene).encode()


def hostile_uploads() -> list[tuple[str, bytes]]:
    """Uploads that must each be refused in one notification, the world unchanged."""
    base = scenes.dumps(scenes.load("paper_fig7"))
    return [
        ("deep.toml", (base + "x = " + "[" * 600 + "]" * 600 + "\n").encode()),
        ("dotted.toml", (base + "[" + ".".join(["k"] * 20_000) + "]\n").encode()),
        ("huge.toml", b"# " + b"x" * (2 << 20) + b"\n"),
        ("latin1.toml", base.encode() + b"# \xe9\xff\n"),
        ("coincident.toml", (base + '\n[[obstacles]]\nposition = [43.0, 50.0]\n').encode()),
        ("many.toml", (base + "".join(f"\n[[obstacles]]\nposition = [{i % 97 + 0.5}, 60.5]\n"
                                      for i in range(3000))).encode()),
        ("bigint.toml", (base + "\n[quadrotor]\nmass = 1" + "0" * 5000 + "\n").encode()),
        ("x" * 5000 + ".toml", b"not toml ["),
    ]  # fmt: skip


def big_upload_memory(big_count: int = 1000, settle_s: float = 10.0, side: float = 300.0) -> Figure:
    """RSS of a fresh server on ``paper_fig7`` (MB), after a scene of ``big_count``
    obstacles over ``side`` x ``side`` m is uploaded and flown in compare mode (a
    vehicle per planner, six), and after ``paper_fig7`` is uploaded to replace it; each read
    ``settle_s`` after the load, a viewer connected throughout."""
    server = Server("paper_fig7")
    viewer = None
    try:
        viewer = WireViewer(server.url, decode=True)
        viewer.wait_for(lambda v: "Upload scene (TOML)" in v.inputs, 30)
        time.sleep(settle_s)
        baseline = process_figures(server.pid)["rss_mb"]
        viewer.set("Compare all planners", True)
        viewer.upload("Upload scene (TOML)", "big.toml", big_scene(big_count, side))
        if not viewer.wait_for(lambda v: any(t in ("Scene loaded", "Scene not loaded") for t, _ in v.notes), 120):
            raise RuntimeError("the big scene was neither loaded nor refused within 120 s")
        if not any(t == "Scene loaded" for t, _ in viewer.notes):
            raise RuntimeError(f"the big scene was refused: {viewer.notes[-1][1]}")
        peak = 0.0
        for _ in range(int(settle_s / 0.5)):
            peak = max(peak, process_figures(server.pid)["rss_mb"])
            time.sleep(0.5)
        loaded = process_figures(server.pid)["rss_mb"]
        peak = max(peak, loaded)
        viewer.notes.clear()
        t0 = time.perf_counter()
        viewer.upload("Upload scene (TOML)", "paper_fig7.toml", scenes.shipped()["paper_fig7"].read_bytes())
        if not viewer.wait_for(lambda v: any(t == "Scene loaded" for t, _ in v.notes), 60):
            raise RuntimeError("paper_fig7 did not replace the big scene within 60 s")
        replace_s = time.perf_counter() - t0
        time.sleep(settle_s)
        after = process_figures(server.pid)["rss_mb"]
        return {
            "value": after,
            "unit": "MB (server RSS after the big scene is replaced)",
            "conditions": {"baseline_mb": baseline, "big_scene_mb": loaded, "big_scene_peak_mb": peak,
                           "replaced_mb": after, "big_obstacles": big_count, "world_m": f"{side:g}x{side:g}",
                           "compare_mode": True, "settle_s": settle_s, "viewers": 1,
                           "replace_s": round(replace_s, 2)},
        }  # fmt: skip
    finally:
        if viewer is not None:
            viewer.close()
        server.stop()


def soak(minutes: float = 10.0, viewers: int = 4, seed: int = 12, settle_s: float = 5.0,
         log: Callable[[str], None] | None = None) -> Figure:  # fmt: skip
    """Serve ``paper_fig7`` for ``minutes`` to ``viewers`` wire viewers (at least 2:
    one acts, the others watch and one of them reconnects every few seconds), with
    GUI edits every second or so and an upload every ten seconds (big scenes, shipped
    ones, hostile ones); seeded. The server's RSS, threads and open files at the start
    (``settle_s`` after every viewer connected) and at the end (``settle_s`` after the
    last action)."""
    rng = random.Random(seed)
    say = log or (lambda text: None)
    server = Server("paper_fig7")
    actor: WireViewer | None = None
    watchers: list[WireViewer] = []
    counts = {"edits": 0, "uploads": 0, "hostile_uploads": 0, "reconnects": 0, "refusals_seen": 0}
    try:
        actor = WireViewer(server.url, decode=True)
        if not actor.wait_for(lambda v: "Upload scene (TOML)" in v.inputs, 60):
            raise RuntimeError("the GUI never reached the viewer")
        watchers = [WireViewer(server.url) for _ in range(max(1, viewers - 1))]
        time.sleep(settle_s)
        start = process_figures(server.pid)
        start_worker = _worker_figures(server)
        say(f"start: {start}, worker {start_worker}")
        big = big_scene(1000)
        shipped = [p.read_bytes() for p in scenes.shipped().values()]
        hostile = hostile_uploads()
        peak = start["rss_mb"]
        t0 = time.monotonic()
        end_at = t0 + minutes * 60
        next_upload = next_reconnect = t0
        while time.monotonic() < end_at:
            now = time.monotonic()
            if now >= next_reconnect:
                k = rng.randrange(len(watchers))
                watchers[k].close()
                watchers[k] = WireViewer(server.url)
                counts["reconnects"] += 1
                next_reconnect = now + 5.0
            if now >= next_upload:
                choice = rng.random()
                if choice < 0.25:
                    actor.upload("Upload scene (TOML)", "big.toml", big)
                elif choice < 0.6:
                    name, content = hostile[rng.randrange(len(hostile))]
                    actor.upload("Upload scene (TOML)", name, content)
                    counts["hostile_uploads"] += 1
                else:
                    actor.upload("Upload scene (TOML)", "shipped.toml", shipped[rng.randrange(len(shipped))])
                counts["uploads"] += 1
                next_upload = now + 10.0
            _edit(actor, rng)
            counts["edits"] += 1
            peak = max(peak, process_figures(server.pid)["rss_mb"])
            time.sleep(rng.uniform(0.5, 1.5))
        time.sleep(settle_s)
        end = process_figures(server.pid)
        end_worker = _worker_figures(server)
        counts["refusals_seen"] = sum(t == "Scene not loaded" for t, _ in actor.notes)
        alive = server.answers() and server.proc.poll() is None
        say(f"end: {end}, worker {end_worker}, {counts}")
        return {
            "value": end["rss_mb"],
            "unit": "MB (server RSS at the end)",
            "conditions": {
                "minutes": minutes, "viewers": 1 + len(watchers), "seed": seed,
                "start": start, "end": end, "peak_rss_mb": peak,
                "worker_start": start_worker, "worker_end": end_worker,
                "server_answers_at_end": alive, **counts,
            },
        }  # fmt: skip
    finally:
        for v in [actor, *watchers]:
            if v is not None:
                v.close()
        server.stop()


def _worker_figures(server: Server) -> dict[str, float]:
    """The figures of the server's largest child (the surface worker), if any."""
    figures = [process_figures(p) for p in server.children() if Path(f"/proc/{p}").exists()]
    return max(figures, key=lambda f: f["rss_mb"], default={})


def _edit(actor: WireViewer, rng: random.Random) -> None:
    """One GUI action, as a person makes them: a gain, the planner, compare mode, the
    speed, Reset, a click that adds an obstacle."""
    kind = rng.randrange(7)
    if kind == 0:
        actor.set("K_r repulsion [N m^2]", round(rng.uniform(300, 1500), 1))
    elif kind == 1:
        actor.set("Planner", rng.choice(["khatib", "modified", "zhu", "virtual"]))
    elif kind == 2:
        actor.set("Compare all planners", rng.random() < 0.5)
    elif kind == 3:
        actor.set("Speed (x real time)", round(rng.uniform(1, 20), 1))
    elif kind == 4:
        actor.set("Run", "Reset")
    elif kind == 5:
        actor.set("Click mode", "Add obstacle")
        actor.click_ground(rng.uniform(10, 90), rng.uniform(20, 80))
    else:
        actor.set("d_o range [m]", round(rng.uniform(5, 25), 1))
