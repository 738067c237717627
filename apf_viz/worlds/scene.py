"""Scene files: load, validate, save; the shipped scenes by name.

A scene is a TOML file; the schema (README, "Scene files") is a contract other tools
write to. Loading checks every key and value and raises :class:`SceneError`, which
names the file, the key and the problem. ``load(save(scene)) == scene``.

The scenes shipped with the package (the top-level ``scenes/`` folder, carried inside
the wheel as ``apf_viz/scenes``) are found by name from any folder: :func:`load`
takes a path, or the name of a shipped scene (``"paper_fig7"``) where no such file
exists; :func:`shipped` lists them.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import math
import os
import re
import stat
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.checks import ParamError, brief, printable, shown, too_large
from apf_viz.planning import PLANNERS
from apf_viz.vehicle.quadrotor import QuadrotorParams
from apf_viz.worlds import params, tomlscan

DEFAULT_SCENE = "paper_fig7"
"""The shipped scene the app opens when none is named."""


def scenes_dir() -> Path:
    """The folder of the shipped scenes: the copy the installed package carries
    (``apf_viz/scenes`` in a wheel), else ``scenes/`` of the source tree (an editable
    install, where the package is the source folder)."""
    packaged = Path(str(importlib.resources.files("apf_viz").joinpath("scenes")))
    source = Path(__file__).resolve().parents[2] / "scenes"
    for candidate in (packaged, source):
        if (candidate / f"{DEFAULT_SCENE}.toml").is_file():
            return candidate
    raise FileNotFoundError(f"no shipped scenes in {packaged} or {source}")


def shipped() -> dict[str, Path]:
    """The shipped scenes' files by name (the file's stem), sorted by name."""
    return {p.stem: p for p in sorted(scenes_dir().glob("*.toml"))}


def find(ref: str | Path) -> Path:
    """The scene file ``ref`` names: a path if that file (or anything) exists there,
    else the shipped scene of that name (``"paper_fig7"``, or ``"paper_fig7.toml"``).
    A name that is neither, or one the file system refuses (too long), is a
    :class:`SceneError`."""
    path = Path(ref)
    try:
        if path.exists() or path.is_symlink():
            return path
    except OSError as e:  # a name the file system refuses, too long say
        raise SceneError(str(ref), "", f"cannot read: {e.strerror or e}") from None
    text = str(ref)
    name = text.removesuffix(".toml")
    if "/" not in text and "\\" not in text:
        found = shipped().get(name)
        if found is not None:
            return found
        raise SceneError(text, "", f"no such file, nor a shipped scene of that name (shipped: {', '.join(shipped())})")
    return path  # a path that does not exist: load says so


MAX_COORDINATE_M = 1e6
"""Largest distance from the origin of a bound, position or size in a scene file, m
(far beyond any world this tool is for; a world of 1e308 m has no room for a grid)."""
MAX_FILE_BYTES = 1 << 20
"""Largest scene file, bytes (1 MiB): 1,000 obstacles take about 60 KB."""
MAX_DEPTH = 16
"""Most arrays and inline tables nested in one another in a scene file (the schema
needs 2: ``obstacles = [{position = [x, y]}]``)."""
MAX_KEY_PARTS = 8
"""Most dotted parts of a key or table header (the schema needs 2: ``planner.k_r``)."""
MAX_OBSTACLES = 10_000
"""Most obstacles in a scene. The planners' cost grows with them (every control period
evaluates every disc, in a compiled loop) and the paper's discs with their neighbouring
pairs (:data:`apf_viz.planning.MAX_DISCS` bounds those): an occupancy map of 380 x 380
cells whose walls are covered by discs (``apf-viz import``) makes several thousand."""
MAX_NAME_CHARS = 200
"""Longest scene name, characters (it titles tables, figures and file names)."""
MAX_DESCRIPTION_CHARS = 20_000
"""Longest description, characters."""
MAX_KEY_CHARS = 40
"""A key longer than this is shown cut in an error line."""


class SceneError(ValueError):
    """A scene that cannot be used: which file, which key, what is wrong.

    The message names the file (its middle cut out if the name is long) and the key
    (cut if long); :attr:`source` and :attr:`key` keep them whole."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        where, what = brief(source), _short_key(key)
        super().__init__(f"{where}: {what}: {problem}" if key else f"{where}: {problem}")

    def __reduce__(self):  # pickled as its own arguments (a worker's error reaches the parent as itself)
        return (type(self), (self.source, self.key, self.problem))


def _short_key(key: str) -> str:
    """``key`` escaped (:func:`~apf_viz.checks.printable`), then cut to :data:`MAX_KEY_CHARS`."""
    key = printable(key)
    return key if len(key) <= MAX_KEY_CHARS else key[: MAX_KEY_CHARS - 3] + "..."


@dataclass(frozen=True)
class Obstacle:
    """A round obstacle: a vertical cylinder seen from above."""

    x: float
    """Centre x, m."""
    y: float
    """Centre y, m."""
    radius: float = 0.5
    """Radius of the physical body, m."""


EDIT_KINDS: dict[str, tuple[set[str], set[str]]] = {
    "add": ({"position"}, {"radius", "obstacle"}),
    "move": ({"obstacle"}, {"position", "radius"}),
    "delete": ({"obstacle"}, set()),
    "goal": ({"position"}, set()),
    "set": ({"key", "value"}, set()),
    "planner": ({"planner"}, set()),
}
"""The kinds of edit (``what``) of an ``[[edits]]`` table: the keys each requires and
those it may have besides ``t`` and ``what``."""
EDIT_CONTROLLER_KEYS = ("controller.max_tilt_deg",)
"""The controller parameters an edit may set (the app's Gains panel has them too)."""
MAX_EDITS = 20_000
"""Most edits in a scene (a drag in the app is an edit every 50 ms: 20,000 are 17 minutes of dragging)."""


@dataclass(frozen=True)
class Edit:
    """A change of the world at a time of the flight: one entry of ``[[edits]]``. The
    app records one for each change made while it flies, and ``apf-viz run`` and
    ``compare`` make it at that time, as the app did (README, "Scene files")."""

    t: float
    """Simulated time since the start, s: the edit is made before the first control
    period that begins at or after it."""
    what: str
    """``add``, ``move``, ``delete`` (an obstacle), ``goal`` (the goal moved), ``set``
    (a gain) or ``planner`` (the vehicle flies on under another planner)."""
    obstacle: int | None = None
    """Which obstacle: its index in the obstacles as they are at ``t`` (``add``: the
    index it takes, default the end)."""
    position: tuple[float, float] | None = None
    """The new position of the obstacle or the goal, m."""
    radius: float | None = None
    """The obstacle's new radius, m (``add``: default 0.5)."""
    key: str | None = None
    """``set``: a planner parameter (``k_r``) or ``controller.max_tilt_deg``."""
    value: float | int | None = None
    """``set``: its new value, in the parameter's unit."""
    planner: str | None = None
    """``planner``: the planner that flies from ``t`` on."""


@dataclass(frozen=True)
class Scene:
    """A world, a start, a goal, obstacles and parameter overrides."""

    name: str
    bounds: tuple[float, float, float, float]
    """``xmin, xmax, ymin, ymax``, m."""
    start: tuple[float, float]
    """Start position, m."""
    goal: tuple[float, float]
    """Goal position, m."""
    description: str = ""
    altitude: float = 5.0
    """Flight altitude, m."""
    goal_tolerance: float = 0.5
    """The goal is reached within this horizontal distance, m."""
    obstacles: tuple[Obstacle, ...] = ()
    planner: str | None = None
    """Name of the planner the scene is meant for, if any."""
    overrides: Mapping[str, Mapping[str, float | int]] = field(default_factory=dict)
    """Parameter overrides by table (``planner``, ``quadrotor``, ``controller``,
    ``sim``) and field name."""
    edits: tuple[Edit, ...] = ()
    """Changes made at times of the flight, in time order (``[[edits]]``)."""

    def obstacle_array(self) -> np.ndarray:
        """Obstacles as ``(M, 3)``: x, y, radius in m."""
        return np.array([[o.x, o.y, o.radius] for o in self.obstacles], dtype=float).reshape(-1, 3)

    def params(self, table: str) -> Any:
        """The parameters of ``table`` (a key of :data:`apf_viz.worlds.params.TABLES`): the
        defaults with this scene's overrides applied."""
        return params.override(params.table_of(table)(), self.overrides.get(table, {}))


def stated_outcomes(scene: Scene) -> dict[str, str]:
    """The outcomes a scene's description states, by planner, from its line
    ``Expected outcomes: khatib=goal, modified=local_minimum, ...`` (empty if it has none)."""
    match = re.search(r"Expected outcomes:(.*)", scene.description)
    if match is None:
        return {}
    pairs = (pair.strip().partition("=") for pair in match.group(1).strip().rstrip(".").split(","))
    return {name.strip(): outcome.strip() for name, _, outcome in pairs if name.strip()}


def _number(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneError(source, key, f"must be a number, got {type(value).__name__} {shown(value)}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond any float
        raise SceneError(source, key, too_large(int(value))) from None
    if not finite:
        raise SceneError(source, key, f"must be finite, got {value!r}")
    return float(value)


def _length(source: str, key: str, value: Any) -> float:
    """A coordinate or a size, m, within :data:`MAX_COORDINATE_M` of the origin."""
    v = _number(source, key, value)
    if abs(v) > MAX_COORDINATE_M:
        raise SceneError(source, key, f"must be within +-{MAX_COORDINATE_M:,.0f} m, got {v!r}")
    return v


def _vector(source: str, key: str, value: Any, length: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise SceneError(source, key, f"must be a list of {length} numbers, got {shown(value)}")
    return tuple(_length(source, f"{key}[{i}]", v) for i, v in enumerate(value))


def _table(source: str, key: str, value: Any, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(value, dict):
        raise SceneError(source, key, f"must be a table, got {type(value).__name__}")
    for k in value:
        if k not in allowed:
            name = _short_key(k)
            raise SceneError(
                source, f"{key}.{name}" if key else name, f"unknown key (allowed: {', '.join(sorted(allowed))})"
            )
    for k in sorted(required - set(value)):
        raise SceneError(source, f"{key}.{k}" if key else k, "missing")
    return value


def _overrides(source: str, table: str, values: dict) -> dict[str, float | int]:
    """The overrides of the parameter table ``table`` as :func:`apf_viz.worlds.params.override`
    takes them, checked against that table."""
    cls = params.table_of(table)
    try:
        checked = params.override(cls(), values)
    except ParamError as e:
        raise SceneError(source, f"{table}.{e.key}", e.problem) from None
    return {k: getattr(checked, k) for k in values}


def parse(data: dict, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from the parsed TOML ``data``; ``source`` names it in errors."""
    top = {"name", "description", "world", "start", "goal", "obstacles", "edits", *params.TABLES}
    _table(source, "", data, top, {"name", "world", "start", "goal"})
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise SceneError(source, "name", f"must be a non-empty string, got {shown(name)}")
    if len(name) > MAX_NAME_CHARS:
        raise SceneError(
            source, "name", f"a string of {len(name):,} characters, more than the {MAX_NAME_CHARS} a name may have"
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SceneError(source, "description", f"must be a string, got {shown(description)}")
    if len(description) > MAX_DESCRIPTION_CHARS:
        raise SceneError(source, "description", f"a string of {len(description):,} characters, more than the"
                         f" {MAX_DESCRIPTION_CHARS:,} a description may have")  # fmt: skip

    world = _table(source, "world", data["world"], {"bounds", "altitude"}, {"bounds"})
    bounds = _vector(source, "world.bounds", world["bounds"], 4)
    if not (bounds[0] < bounds[1] and bounds[2] < bounds[3]):
        raise SceneError(source, "world.bounds", f"must be xmin < xmax, ymin < ymax, got {list(bounds)}")
    altitude = _length(source, "world.altitude", world.get("altitude", 5.0))
    if altitude <= 0:
        raise SceneError(source, "world.altitude", f"must be > 0, got {altitude}")

    obstacles = data.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise SceneError(source, "obstacles", "must be an array of tables ([[obstacles]])")
    if len(obstacles) > MAX_OBSTACLES:
        raise SceneError(
            source, "obstacles", f"{len(obstacles):,} obstacles, more than the {MAX_OBSTACLES:,} a scene may hold"
        )
    parsed: list[Obstacle] = []
    where: dict[tuple[float, float], int] = {}
    for i, o in enumerate(obstacles):
        key = f"obstacles[{i}]"
        _table(source, key, o, {"position", "radius"}, {"position"})
        x, y = _vector(source, f"{key}.position", o["position"], 2)
        radius = _length(source, f"{key}.radius", o.get("radius", 0.5))
        if radius < 0:
            raise SceneError(source, f"{key}.radius", f"must be >= 0, got {radius}")
        first = where.setdefault((x, y), i)
        if first != i:  # two bodies in one place: refused rather than merged (which radius?)
            raise SceneError(source, f"{key}.position", f"{[x, y]} is where obstacles[{first}] is: coincident"
                             " obstacles are refused (give each body once)")  # fmt: skip
        parsed.append(Obstacle(x, y, radius))

    points = {}
    for part in ("start", "goal"):
        allowed = {"position", "tolerance"} if part == "goal" else {"position"}
        table = _table(source, part, data[part], allowed, {"position"})
        p = _vector(source, f"{part}.position", table["position"], 2)
        if not (bounds[0] <= p[0] <= bounds[1] and bounds[2] <= p[1] <= bounds[3]):
            raise SceneError(source, f"{part}.position", f"{list(p)} is outside the world bounds {list(bounds)}")
        for i, o in enumerate(parsed):
            if math.hypot(p[0] - o.x, p[1] - o.y) < o.radius:
                raise SceneError(source, f"{part}.position", f"{list(p)} is inside obstacles[{i}]")
        points[part] = p
    overrides: dict[str, dict] = {}
    planner = None
    for table in params.TABLES:
        if table not in data:
            continue
        if not isinstance(data[table], dict):
            raise SceneError(source, table, f"must be a table, got {type(data[table]).__name__}")
        values = dict(data[table])
        if table == "planner" and "name" in values:
            planner = values.pop("name")
            if not isinstance(planner, str) or planner not in PLANNERS:
                choices = ", ".join(PLANNERS)
                raise SceneError(source, "planner.name", f"unknown planner {shown(planner)} (choose from {choices})")
        if values:
            overrides[table] = _overrides(source, table, values)

    body = params.override(QuadrotorParams(), overrides.get("quadrotor", {})).body_radius
    for part, verb in (("start", "would start touching it"), ("goal", "could not stop there without touching it")):
        p = points[part]
        for i, o in enumerate(parsed):
            gap = math.hypot(p[0] - o.x, p[1] - o.y) - o.radius
            if 0 <= gap < body:
                raise SceneError(
                    source,
                    f"{part}.position",
                    f"{list(p)} is {gap:.2f} m from obstacles[{i}]: the vehicle (radius {body:.2f} m) {verb}",
                )
    tolerance = _length(source, "goal.tolerance", data["goal"].get("tolerance", 0.5))
    if tolerance <= 0:
        raise SceneError(source, "goal.tolerance", f"must be > 0, got {tolerance}")
    edits = _edits(source, data.get("edits", []), bounds, points["start"], points["goal"], parsed, overrides, body)

    return Scene(
        name=name,
        description=description,
        bounds=(bounds[0], bounds[1], bounds[2], bounds[3]),
        altitude=altitude,
        start=(points["start"][0], points["start"][1]),
        goal=(points["goal"][0], points["goal"][1]),
        goal_tolerance=tolerance,
        obstacles=tuple(parsed),
        planner=planner,
        overrides=overrides,
        edits=edits,
    )


def _edits(source: str, entries: Any, bounds: tuple[float, ...], start: tuple[float, ...], goal: tuple[float, ...],
           obstacles: list[Obstacle], overrides: dict[str, dict], body: float) -> tuple[Edit, ...]:  # fmt: skip
    """The ``[[edits]]`` of a scene, checked in order against the world as the edits
    before each leave it: times in order within ``[0, t_max]``, obstacles that exist at
    that time, and every position by the rules the scene's own obstacles and goal obey."""
    if not isinstance(entries, list):
        raise SceneError(source, "edits", "must be an array of tables ([[edits]])")
    if len(entries) > MAX_EDITS:
        raise SceneError(source, "edits", f"{len(entries):,} edits, more than the {MAX_EDITS:,} a scene may hold")
    t_max = params.override(params.table_of("sim")(), overrides.get("sim", {})).t_max
    world = [(o.x, o.y, o.radius) for o in obstacles]
    where: dict[tuple[float, float], int] = {}
    for x, y, _ in world:
        where[(x, y)] = where.get((x, y), 0) + 1
    out: list[Edit] = []
    last = 0.0
    for i, entry in enumerate(entries):
        key = f"edits[{i}]"
        if not isinstance(entry, dict):
            raise SceneError(source, key, f"must be a table, got {type(entry).__name__}")
        what = entry.get("what")
        if not isinstance(what, str) or what not in EDIT_KINDS:
            raise SceneError(source, f"{key}.what", f"unknown edit {shown(what)} (choose from {', '.join(EDIT_KINDS)})")
        required, optional = EDIT_KINDS[what]
        _table(source, key, entry, {"t", "what", *required, *optional}, {"t", *required})
        if what == "move" and not {"position", "radius"} & set(entry):
            raise SceneError(source, key, "a move gives a position, a radius or both")
        t = _number(source, f"{key}.t", entry["t"])
        if not 0.0 <= t <= t_max:
            raise SceneError(source, f"{key}.t", f"{t!r} is outside the flight, [0, t_max = {t_max!r}] s")
        if t < last:
            raise SceneError(source, f"{key}.t", f"{t!r} is before the edit above ({last!r}): edits go in time order")
        last = t
        index = None
        if "obstacle" in entry:
            index = entry["obstacle"]
            top = len(world) if what == "add" else len(world) - 1
            if isinstance(index, bool) or not isinstance(index, int):
                raise SceneError(source, f"{key}.obstacle", f"must be an index (an integer), got {shown(index)}")
            if not 0 <= index <= top:
                raise SceneError(source, f"{key}.obstacle", f"no obstacle {index} at {t!r} s: there are {len(world)}"
                                 " then (indices from 0)" if what != "add" else
                                 f"{index} is not where an obstacle can go at {t!r} s (0 to {top})")  # fmt: skip
        position = None
        if "position" in entry:
            p = _vector(source, f"{key}.position", entry["position"], 2)
            position = (p[0], p[1])
        radius = None
        if "radius" in entry:
            radius = _length(source, f"{key}.radius", entry["radius"])
            if radius < 0:
                raise SceneError(source, f"{key}.radius", f"must be >= 0, got {radius}")
        value = None
        name = entry.get("key")
        if what == "set":
            value = _edit_value(source, key, name, entry["value"])
        planner = entry.get("planner")
        if what == "planner" and (not isinstance(planner, str) or planner not in PLANNERS):
            raise SceneError(source, f"{key}.planner", f"unknown planner {shown(planner)} (choose from"
                             f" {', '.join(PLANNERS)})")  # fmt: skip
        if what in ("add", "move"):
            old = world[index] if what == "move" and index is not None else None
            x, y = position if position is not None else (old[0], old[1]) if old is not None else (0.0, 0.0)
            r = radius if radius is not None else old[2] if old is not None else 0.5
            if old is not None:
                where[(old[0], old[1])] -= 1
            if where.get((x, y), 0) > 0:
                raise SceneError(source, f"{key}.position", f"{[x, y]} is where another obstacle is: coincident"
                                 " obstacles are refused")  # fmt: skip
            for part, p in (("start", start), ("goal", goal)):
                gap = math.hypot(p[0] - x, p[1] - y) - r
                if gap < body:
                    raise SceneError(source, f"{key}.position" if position is not None else f"{key}.radius",
                                     f"the obstacle ({x!r}, {y!r}, radius {r!r} m) would be {max(gap, 0.0):.2f} m from"
                                     f" the {part} {list(p)}, within the vehicle's {body:.2f} m")  # fmt: skip
            where[(x, y)] = where.get((x, y), 0) + 1
            if what == "add":
                if len(world) >= MAX_OBSTACLES:
                    raise SceneError(source, key, f"one obstacle more than the {MAX_OBSTACLES:,} a scene may hold")
                world.insert(len(world) if index is None else index, (x, y, r))
            else:
                assert index is not None
                world[index] = (x, y, r)
        elif what == "delete":
            assert index is not None
            gone = world.pop(index)
            where[(gone[0], gone[1])] -= 1
        elif what == "goal":
            assert position is not None
            if not (bounds[0] <= position[0] <= bounds[1] and bounds[2] <= position[1] <= bounds[3]):
                raise SceneError(source, f"{key}.position", f"{list(position)} is outside the world bounds"
                                 f" {list(bounds)}")  # fmt: skip
            for j, (x, y, r) in enumerate(world):
                if math.hypot(position[0] - x, position[1] - y) - r < body:
                    raise SceneError(source, f"{key}.position", f"{list(position)} is within the vehicle's"
                                     f" {body:.2f} m of obstacle {j} at {t!r} s")  # fmt: skip
            goal = position
        out.append(Edit(t, what, index, position, radius, name if what == "set" else None, value, planner))
    return tuple(out)


def _edit_value(source: str, key: str, name: Any, value: Any) -> float | int:
    """The value of a ``set`` edit, checked as the parameter ``name`` is in its table."""
    table, dot, field_name = name.rpartition(".") if isinstance(name, str) else ("", "", "")
    if not isinstance(name, str) or (dot and name not in EDIT_CONTROLLER_KEYS):
        raise SceneError(source, f"{key}.key", f"must be a planner parameter (k_r) or one of"
                         f" {', '.join(EDIT_CONTROLLER_KEYS)}, got {shown(name)}")  # fmt: skip
    cls = params.table_of(table if dot else "planner")
    try:
        checked = params.override(cls(), {field_name: value})
    except ParamError as e:
        raise SceneError(source, f"{key}.key" if e.key == field_name and "unknown" in e.problem else f"{key}.value",
                         e.problem) from None  # fmt: skip
    return getattr(checked, field_name)


def loads(text: str, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from TOML text, within the limits of a scene file
    (:data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH`, :data:`MAX_KEY_PARTS`, checked before
    the text is parsed; then those of :func:`parse`)."""
    size = len(text) if len(text) > MAX_FILE_BYTES else len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_FILE_BYTES:
        raise SceneError(source, "", _too_big(size))
    try:
        tomlscan.scan(text, max_depth=MAX_DEPTH, max_key_parts=MAX_KEY_PARTS)
    except tomlscan.TooComplex as e:
        raise SceneError(source, "", str(e)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, "", f"not valid TOML: {brief(str(e), 200)}") from None
    except ValueError as e:  # Python's own limit on the digits of an integer it reads
        raise SceneError(source, "", f"not a number this reader takes: {brief(str(e).split(':')[0], 200)}") from None
    except (RecursionError, MemoryError):  # not expected past the scan: say so in one line all the same
        raise SceneError(source, "", "too deeply nested or too large to read") from None
    return parse(data, source)


def from_bytes(content: bytes, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from the bytes of a scene file (an upload, say): at most
    :data:`MAX_FILE_BYTES` of UTF-8 TOML."""
    if len(content) > MAX_FILE_BYTES:
        raise SceneError(source, "", _too_big(len(content)))
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SceneError(source, "", f"not UTF-8 text (byte {e.start:,})") from None
    return loads(text, source)


def _too_big(size: int) -> str:
    return f"{size:,} bytes, more than the {MAX_FILE_BYTES:,} (1 MiB) a scene file may hold"


def load(ref: str | Path) -> Scene:
    """A :class:`Scene` from the TOML file ``ref``: a path, or a shipped scene's name
    (:func:`find`). Only a regular file (or a link to one) is read: a directory, a
    FIFO, a device or a socket is refused before it is opened (a FIFO would wait for a
    writer for ever, ``/dev/zero`` never ends), and so is a file over
    :data:`MAX_FILE_BYTES`."""
    path = find(ref)
    source = str(ref)
    try:
        _regular(path)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        try:
            _regular(path, os.fstat(fd))  # the file opened is the one checked
            with os.fdopen(fd, "rb", closefd=False) as f:
                content = f.read(MAX_FILE_BYTES + 1)
        finally:
            os.close(fd)
    except OSError as e:
        raise SceneError(source, "", f"cannot read: {e.strerror or e}") from None
    return from_bytes(content, source)


def _regular(path: Path, st: os.stat_result | None = None) -> None:
    """Raise ``OSError`` unless ``path`` (``st``: its status, if at hand) is a regular
    file, saying what it is instead."""
    st = st if st is not None else os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise OSError(f"not a regular file: {special_kind(st.st_mode)}")


def special_kind(mode: int) -> str:
    """What a file of ``mode`` (``st_mode``) is, in words: ``a directory``, ``a FIFO``..."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISREG, "a regular file")):  # fmt: skip
        if test(mode):
            return name
    return "not a regular file"


def to_dict(scene: Scene) -> dict:
    """The TOML document of ``scene`` as a dict (what :func:`parse` reads)."""
    data: dict[str, Any] = {"name": scene.name}
    if scene.description:
        data["description"] = scene.description
    data["world"] = {"bounds": list(scene.bounds), "altitude": scene.altitude}
    data["start"] = {"position": list(scene.start)}
    data["goal"] = {"position": list(scene.goal), "tolerance": scene.goal_tolerance}
    if scene.obstacles:
        data["obstacles"] = [{"position": [o.x, o.y], "radius": o.radius} for o in scene.obstacles]
    planner: dict[str, Any] = {"name": scene.planner} if scene.planner else {}
    planner.update(scene.overrides.get("planner", {}))
    for table in params.TABLES:
        values = planner if table == "planner" else dict(scene.overrides.get(table, {}))
        if values:
            data[table] = values
    if scene.edits:
        data["edits"] = [edit_dict(e) for e in scene.edits]
    return data


def edit_dict(edit: Edit) -> dict[str, Any]:
    """One ``[[edits]]`` table: ``t`` and ``what``, then the keys the edit gives."""
    out: dict[str, Any] = {"t": edit.t, "what": edit.what}
    for name in ("obstacle", "position", "radius", "key", "value", "planner"):
        value = getattr(edit, name)
        if value is not None:
            out[name] = list(value) if name == "position" else value
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            raise ValueError("TOML scenes hold no nan")
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        plain = all(c in "\n\t" or ord(c) >= 0x20 for c in value) and "\x7f" not in value
        if plain and "\n" in value.strip("\n"):  # a multi-line basic string, readable
            body = value.replace("\\", "\\\\").replace('"""', '""\\"')
            return '"""\n' + body + ("" if body.endswith("\n") else "\\\n") + '"""'
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")  # TOML bans a raw DEL
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to a scene file")


def dumps(scene: Scene) -> str:
    """``scene`` as TOML text, laid out as the files in ``scenes/`` are."""
    data = to_dict(scene)
    lines = [f"{k} = {_toml_value(data[k])}" for k in ("name", "description") if k in data]
    for key, table in data.items():
        if key in ("name", "description"):
            continue
        for entry in table if isinstance(table, list) else [table]:
            lines += ["", f"[[{key}]]" if isinstance(table, list) else f"[{key}]"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


def save(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` to ``path`` as TOML."""
    Path(path).write_text(dumps(scene), encoding="utf-8")


def transformed(scene: Scene, angle_deg: float = 0.0, offset: tuple[float, float] = (0.0, 0.0)) -> Scene:
    """``scene`` rotated by ``angle_deg`` about the centre of its bounds, then moved by
    ``offset`` (m), as a whole. The bounds become the box around the rotated bounds."""
    xmin, xmax, ymin, ymax = scene.bounds
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    def move(p: tuple[float, float]) -> tuple[float, float]:
        q = rot @ (np.asarray(p, dtype=float) - centre) + centre + np.asarray(offset, dtype=float)
        return float(q[0]), float(q[1])

    corners = np.array([move(c) for c in [(xmin, ymin), (xmin, ymax), (xmax, ymin), (xmax, ymax)]])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return dataclasses.replace(
        scene,
        bounds=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
        start=move(scene.start),
        goal=move(scene.goal),
        obstacles=tuple(Obstacle(*move((o.x, o.y)), o.radius) for o in scene.obstacles),
        edits=tuple(
            e if e.position is None else dataclasses.replace(e, position=move(e.position)) for e in scene.edits
        ),
    )


def random_clutter(
    seed: int,
    count: int,
    bounds: tuple[float, float, float, float] = (0.0, 100.0, 0.0, 100.0),
    start: tuple[float, float] = (50.0, 5.0),
    goal: tuple[float, float] = (50.0, 95.0),
    radius_range: tuple[float, float] = (0.5, 2.0),
    spacing: float = 2.0,
    keep_clear: float = 6.0,
) -> Scene:
    """A scene of ``count`` round obstacles placed at random from ``seed``.

    Radii are uniform in ``radius_range`` (m); surfaces stay at least ``spacing`` (m)
    apart and at least ``keep_clear`` (m) from the start and the goal. The same
    arguments give the same scene."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = bounds
    placed: list[Obstacle] = []
    for _ in range(200 * max(count, 1)):
        if len(placed) == count:
            break
        r = float(rng.uniform(*radius_range))
        x = float(rng.uniform(xmin + 5, xmax - 5))
        y = float(rng.uniform(ymin + 15, ymax - 15))
        if any(math.hypot(x - px, y - py) < r + keep_clear for px, py in (start, goal)):
            continue
        if any(math.hypot(x - o.x, y - o.y) < r + o.radius + spacing for o in placed):
            continue
        placed.append(Obstacle(round(x, 3), round(y, 3), round(r, 3)))
    return Scene(
        name=f"Random clutter: {len(placed)} obstacles (seed {seed})",
        description=f"Generated by `apf-viz clutter --seed {seed} --count {count}`.",
        bounds=bounds,
        start=start,
        goal=goal,
        obstacles=tuple(placed),
    )
