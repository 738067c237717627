"""The cameras of the app's clients: presets that frame the world, a camera that follows
the vehicle, and each browser's true view size.

:func:`framing` is pure geometry (a pinhole camera, numpy): where to put a camera so
that the world fits its view. :class:`Cameras` applies it to viser clients, one per
browser tab; it keeps which tabs follow the vehicle, and the size each tab's canvas
really has (:meth:`Cameras.view_size`): viser's client lowers its drawing resolution to
75 or 87.5 % of the device pixel ratio while frames are slow, and reports the smaller
size.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

PRESETS: tuple[str, ...] = ("Oblique", "Top-down", "Follow")
"""The camera presets of the View panel; the first frames a browser when it connects."""
OBLIQUE_ELEVATION_DEG = 50.0
"""How far above the horizon the oblique camera looks down, deg (from the -y side)."""
FOLLOW_DISTANCE_M = 45.0
"""The follow camera's distance from the vehicle when it starts, m."""
MARGIN = 0.04
"""The share of the view left free at its edges round the framed world."""
REFRAME_S = 10.0
"""A preset is put again when the view changes shape this soon after it, s, unless the
user has moved the camera (the control panel docks after a browser's first report)."""
SCALE_STEPS: tuple[float, ...] = (0.75, 0.875)
"""The factors by which viser's client scales its canvas's pixels when frames are slow
(``devicePixelRatio * (0.75 + 0.25 * factor)``, factor 0, 0.5 or 1), and their ratio."""


def _basis(direction: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's forward, right and up unit vectors, looking along ``-direction``."""
    forward = -direction / np.linalg.norm(direction)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:  # looking straight down: screen-up is +y
        right = np.cross(forward, np.array([0.0, 1.0, 0.0]))
    right = right / np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def framing(
    points: np.ndarray, direction: np.ndarray | Sequence[float], fov_y: float, aspect: float, margin: float = MARGIN
) -> tuple[np.ndarray, np.ndarray]:
    """Where a camera looking along ``-direction`` (a vector from the scene to the
    camera) must stand so that every one of ``points`` ``(K, 3)``, m, is in view, with
    ``margin`` of the view free at the edges, and the points centred in it: its
    ``(position, look_at)``, m. ``fov_y`` is the vertical field of view, rad;
    ``aspect`` the view's width over its height.

    For a trial look-at point the nearest distance that fits is found by bisection;
    the look-at point is then moved so that the points' projection is centred, and
    the distance found again (perspective makes the nearer side look larger)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    d = np.asarray(direction, dtype=float)
    forward, right, up = _basis(d, np.array([0.0, 0.0, 1.0]))
    tan_y = math.tan(fov_y / 2) * (1 - 2 * margin)
    tan_x = math.tan(fov_y / 2) * aspect * (1 - 2 * margin)
    target = points.mean(axis=0)
    span = float(np.ptp(points, axis=0).max()) or 1.0

    def projected(dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rel = points - (target - forward * dist)
        z = rel @ forward
        return (rel @ right) / np.maximum(z, 1e-9) / tan_x, (rel @ up) / np.maximum(z, 1e-9) / tan_y, z

    def fits(dist: float) -> bool:
        u, v, z = projected(dist)
        return bool((z > 0).all() and np.abs(u).max() <= 1 and np.abs(v).max() <= 1)

    dist = span
    for _ in range(4):
        lo, hi = 1e-3 * span, 1e3 * span
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if fits(mid) else (mid, hi)
        dist = hi
        u, v, _ = projected(dist)
        target = target + right * (u.min() + u.max()) / 2 * tan_x * dist + up * (v.min() + v.max()) / 2 * tan_y * dist
    lo, hi = 1e-3 * span, 1e3 * span
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return target - forward * hi, target


def world_points(bounds: Sequence[float], height: float) -> np.ndarray:
    """The corners of the world's bounds on the ground and at ``height``, m: what a
    preset frames (the obstacles stand up to that height)."""
    xmin, xmax, ymin, ymax = bounds
    corners = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]], dtype=float)
    return np.concatenate([np.column_stack([corners, np.zeros(4)]), np.column_stack([corners, np.full(4, height)])])


def direction_of(preset: str) -> np.ndarray:
    """From the scene towards the camera, for ``preset``."""
    if preset == "Top-down":
        return np.array([0.0, -1e-4, 1.0])
    el = math.radians(OBLIQUE_ELEVATION_DEG)
    return np.array([0.0, -math.cos(el), math.sin(el)])


@dataclass
class _Framed:
    """A preset put on a client's camera: it is put again if the view's shape changes
    before the user has moved the camera (the panel docks after the first report)."""

    name: str
    bounds: tuple[float, ...]
    aspect: float
    position: np.ndarray
    at: float


@dataclass
class _Follow:
    offset: np.ndarray
    """Camera position minus the vehicle's, m."""
    look: np.ndarray
    """Look-at point minus the vehicle's, m."""
    sent: np.ndarray
    """The camera position last set, m (a report far from it: the user moved the camera)."""
    at: float = 0.0
    """When it was last set, perf_counter s."""


class Cameras:
    """The camera of every client of one app: presets, following, view sizes.

    Args:
        height: how high the world's contents stand, m (a preset frames the bounds
            from the ground up to it).
    """

    def __init__(self, height: float = 10.0, rate_hz: float = 30.0):
        self.height = height
        self._period = 1.0 / rate_hz
        self._lock = threading.Lock()
        self._follow: dict[int, _Follow] = {}
        self._sizes: dict[int, tuple[int, int]] = {}
        """The largest size each client reported at its current aspect ratio, px."""
        self._framed: dict[int, _Framed] = {}

    # Sizes -------------------------------------------------------------------------------

    def watch(self, client: Any) -> None:
        """Track ``client``'s view size (and, while it follows, its camera moves)."""
        self.reported(client)
        client.camera.on_update(lambda camera: self.reported(client))

    def reported(self, client: Any) -> None:
        """``client``'s camera reported: keep its true view size. A size smaller than the
        last by one of :data:`SCALE_STEPS` (or their ratio) at the same aspect ratio is
        the slow-frame scaling, not a smaller view."""
        try:
            w, h = int(client.camera.image_width), int(client.camera.image_height)
        except (AssertionError, AttributeError):
            return
        if w <= 0 or h <= 0:
            return
        with self._lock:
            full = self._sizes.get(_key(client))
            if full is not None and _scaled_down(full, (w, h)):
                return
            self._sizes[_key(client)] = (w, h)
            framed = self._framed.pop(_key(client), None)
        if framed is not None and abs(w / h - framed.aspect) > 0.01 * framed.aspect:
            try:
                untouched = np.linalg.norm(np.asarray(client.camera.position) - framed.position) < 1e-3 * (
                    1 + np.linalg.norm(framed.position)
                )
            except AssertionError:
                untouched = True
            if untouched and time.perf_counter() - framed.at < REFRAME_S:
                self.preset(client, framed.name, framed.bounds)
        elif framed is not None:
            with self._lock:
                self._framed.setdefault(_key(client), framed)

    def view_size(self, client: Any) -> tuple[int, int] | None:
        """The width and height of ``client``'s 3D view, px (its canvas times the
        device pixel ratio), whatever its frame rate; None before it has reported."""
        with self._lock:
            size = self._sizes.get(_key(client))
        if size is None:
            self.reported(client)
            with self._lock:
                size = self._sizes.get(_key(client))
        return size

    def forget(self, client: Any) -> None:
        with self._lock:
            self._follow.pop(_key(client), None)
            self._sizes.pop(_key(client), None)
            self._framed.pop(_key(client), None)

    # Presets -----------------------------------------------------------------------------

    def preset(self, client: Any, name: str, bounds: Sequence[float], vehicle: np.ndarray | None = None) -> None:
        """Put ``client``'s camera at the preset ``name`` (:data:`PRESETS`): the world
        framed obliquely or from straight above, or following ``vehicle`` (x, y, z, m)."""
        camera = client.camera
        fov = float(camera.fov) if camera.fov > 0 else math.radians(75.0)
        size = self.view_size(client) or (1280, 720)
        aspect = size[0] / size[1]
        if name == "Follow" and vehicle is not None:
            v = np.asarray(vehicle, dtype=float)
            offset = direction_of("Oblique") * FOLLOW_DISTANCE_M
            position, look_at = v + offset, v
            with self._lock:
                self._follow[_key(client)] = _Follow(offset, np.zeros(3), position, time.perf_counter())
        else:
            position, look_at = framing(world_points(bounds, self.height), direction_of(name), fov, aspect)
            with self._lock:
                self._follow.pop(_key(client), None)
                self._framed[_key(client)] = _Framed(name, tuple(bounds), aspect, position, time.perf_counter())
        with client.atomic():
            camera.up_direction = (0.0, 0.0, 1.0)
            camera.position = tuple(position)
            camera.look_at = tuple(look_at)

    def following(self, client: Any) -> bool:
        with self._lock:
            return _key(client) in self._follow

    def follow(self, clients: Sequence[Any], vehicle: np.ndarray) -> None:
        """Move the camera of each following client with ``vehicle`` (x, y, z, m), at
        most ``rate_hz`` times a second. A client whose camera was moved meanwhile (by
        its user) keeps the new view and follows from it."""
        v = np.asarray(vehicle, dtype=float)
        now = time.perf_counter()
        for client in clients:
            with self._lock:
                f = self._follow.get(_key(client))
            if f is None or now - f.at < self._period:
                continue
            try:
                here, look = np.asarray(client.camera.position), np.asarray(client.camera.look_at)
            except AssertionError:  # not reported yet
                continue
            if np.linalg.norm(here - f.sent) > 0.5 and now - f.at > 0.3:  # the user moved it
                f.offset, f.look = here - (f.sent - f.offset), look - (f.sent - f.offset)
            position = v + f.offset
            if np.linalg.norm(position - f.sent) < 1e-3:
                continue
            with client.atomic():
                client.camera.position = tuple(position)
                client.camera.look_at = tuple(v + f.look)
            f.sent, f.at = position, now


def _key(client: Any) -> int:
    """The client's id (anything that stands for one: its identity)."""
    return getattr(client, "client_id", id(client))


def _scaled_down(full: tuple[int, int], now: tuple[int, int]) -> bool:
    """Is ``now`` the size ``full`` scaled down by viser's slow-frame factor?"""
    for factor in (*SCALE_STEPS, SCALE_STEPS[0] / SCALE_STEPS[1]):
        if all(abs(n - math.floor(f * factor)) <= 1 for n, f in zip(now, full, strict=True)):
            return True
    return False
