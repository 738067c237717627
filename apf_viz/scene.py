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

from apf_viz import params, tomlscan
from apf_viz.checks import ParamError, brief, printable, shown, too_large
from apf_viz.planners import PLANNERS
from apf_viz.quadrotor import QuadrotorParams

DEFAULT_SCENE = "paper_fig7"
"""The shipped scene the app opens when none is named."""


def scenes_dir() -> Path:
    """The folder of the shipped scenes: the copy the installed package carries
    (``apf_viz/scenes`` in a wheel), else ``scenes/`` of the source tree (an editable
    install, where the package is the source folder)."""
    packaged = Path(str(importlib.resources.files("apf_viz").joinpath("scenes")))
    source = Path(__file__).resolve().parent.parent / "scenes"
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
pairs (:data:`apf_viz.planners.MAX_DISCS` bounds those): an occupancy map of 380 x 380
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

    def obstacle_array(self) -> np.ndarray:
        """Obstacles as ``(M, 3)``: x, y, radius in m."""
        return np.array([[o.x, o.y, o.radius] for o in self.obstacles], dtype=float).reshape(-1, 3)

    def params(self, table: str) -> Any:
        """The parameters of ``table`` (a key of :data:`apf_viz.params.TABLES`): the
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
    """The overrides of the parameter table ``table`` as :func:`apf_viz.params.override`
    takes them, checked against that table."""
    cls = params.table_of(table)
    try:
        checked = params.override(cls(), values)
    except ParamError as e:
        raise SceneError(source, f"{table}.{e.key}", e.problem) from None
    return {k: getattr(checked, k) for k in values}


def parse(data: dict, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from the parsed TOML ``data``; ``source`` names it in errors."""
    top = {"name", "description", "world", "start", "goal", "obstacles", *params.TABLES}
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
    )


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
    return data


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
