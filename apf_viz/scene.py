"""Scene files: load, validate, save.

A scene is a TOML file; the schema (README, "Scene files") is a contract other tools
write to. Loading checks every key and value and raises :class:`SceneError`, which
names the file, the key and the problem. ``load(save(scene)) == scene``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.controller import ControllerParams
from apf_viz.planners import PLANNERS, PlannerParams
from apf_viz.quadrotor import QuadrotorParams
from apf_viz.simulation import SimParams

PARAMETER_TABLES: dict[str, type] = {
    "planner": PlannerParams,
    "quadrotor": QuadrotorParams,
    "controller": ControllerParams,
    "sim": SimParams,
}
"""The optional tables that override parameters, by the names of these dataclasses'
fields."""


def scenes_dir() -> Path:
    """The folder of the shipped scenes: ``scenes/`` of the source tree (an editable
    install), else the copy inside the installed package."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parent / "scenes", here / "scenes"):
        if (candidate / "paper_fig7.toml").is_file():
            return candidate
    raise FileNotFoundError(f"no shipped scenes next to {here}")


MAX_COORDINATE_M = 1e6
"""Largest distance from the origin of a bound, position or size in a scene file, m
(far beyond any world this tool is for; a world of 1e308 m has no room for a grid)."""


class SceneError(ValueError):
    """A scene that cannot be used: which file, which key, what is wrong."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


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
        """The parameters of ``table`` (a key of :data:`PARAMETER_TABLES`): the
        defaults with this scene's overrides applied."""
        return PARAMETER_TABLES[table](**dict(self.overrides.get(table, {})))


def _number(source: str, key: str, value: Any, *, integer: bool = False) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise SceneError(source, key, f"must be {kind}, got {type(value).__name__} {value!r}")
    if integer and not isinstance(value, int):
        raise SceneError(source, key, f"must be an integer, got {value!r}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond any float
        raise SceneError(source, key, f"is too large: an integer of {len(str(abs(value)))} digits") from None
    if not finite:
        raise SceneError(source, key, f"must be finite, got {value!r}")
    return value if integer else float(value)


def _length(source: str, key: str, value: Any) -> float:
    """A coordinate or a size, m, within :data:`MAX_COORDINATE_M` of the origin."""
    v = _number(source, key, value)
    if abs(v) > MAX_COORDINATE_M:
        raise SceneError(source, key, f"must be within +-{MAX_COORDINATE_M:,.0f} m, got {v!r}")
    return v


def _vector(source: str, key: str, value: Any, length: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise SceneError(source, key, f"must be a list of {length} numbers, got {value!r}")
    return tuple(_length(source, f"{key}[{i}]", v) for i, v in enumerate(value))


def _table(source: str, key: str, value: Any, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(value, dict):
        raise SceneError(source, key, f"must be a table, got {type(value).__name__}")
    for k in value:
        if k not in allowed:
            raise SceneError(source, f"{key}.{k}" if key else k, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required - set(value)):
        raise SceneError(source, f"{key}.{k}" if key else k, "missing")
    return value


def _overrides(source: str, table: str, values: dict) -> dict[str, float | int]:
    cls = PARAMETER_TABLES[table]
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    out: dict[str, float | int] = {}
    for k, v in values.items():
        if k not in types:
            raise SceneError(source, f"{table}.{k}", f"unknown parameter (known: {', '.join(types)})")
        if k == "d_l" and v == math.inf:  # TOML's inf: an attraction that never saturates
            out[k] = v
        else:
            out[k] = _number(source, f"{table}.{k}", v, integer=types[k] == "int")
    try:
        dataclasses.replace(cls(), **out)
    except ValueError as e:
        bad = next((k for k in out if str(e).startswith(k)), next(iter(out), ""))
        raise SceneError(source, f"{table}.{bad}", str(e).removeprefix(f"{bad} ")) from None
    return out


def parse(data: dict, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from the parsed TOML ``data``; ``source`` names it in errors."""
    top = {"name", "description", "world", "start", "goal", "obstacles", *PARAMETER_TABLES}
    _table(source, "", data, top, {"name", "world", "start", "goal"})
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise SceneError(source, "name", f"must be a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise SceneError(source, "description", f"must be a string, got {description!r}")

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
    parsed: list[Obstacle] = []
    for i, o in enumerate(obstacles):
        key = f"obstacles[{i}]"
        _table(source, key, o, {"position", "radius"}, {"position"})
        x, y = _vector(source, f"{key}.position", o["position"], 2)
        radius = _length(source, f"{key}.radius", o.get("radius", 0.5))
        if radius < 0:
            raise SceneError(source, f"{key}.radius", f"must be >= 0, got {radius}")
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
    for table in PARAMETER_TABLES:
        if table not in data:
            continue
        if not isinstance(data[table], dict):
            raise SceneError(source, table, f"must be a table, got {type(data[table]).__name__}")
        values = dict(data[table])
        if table == "planner" and "name" in values:
            planner = values.pop("name")
            if not isinstance(planner, str) or planner not in PLANNERS:
                choices = ", ".join(PLANNERS)
                raise SceneError(source, "planner.name", f"unknown planner {planner!r} (choose from {choices})")
        if values:
            overrides[table] = _overrides(source, table, values)

    body = dataclasses.replace(QuadrotorParams(), **overrides.get("quadrotor", {})).body_radius
    for i, o in enumerate(parsed):
        gap = math.hypot(points["start"][0] - o.x, points["start"][1] - o.y) - o.radius
        if 0 <= gap < body:
            raise SceneError(
                source,
                "start.position",
                f"{list(points['start'])} is {gap:.2f} m from obstacles[{i}]: the vehicle"
                f" (radius {body:.2f} m) would start touching it",
            )
    tolerance = _length(source, "goal.tolerance", data["goal"].get("tolerance", 0.5))
    if tolerance <= 0:
        raise SceneError(source, "goal.tolerance", f"must be > 0, got {tolerance}")

    return Scene(
        name=name,
        description=description,
        bounds=bounds,
        altitude=altitude,
        start=points["start"],
        goal=points["goal"],
        goal_tolerance=tolerance,
        obstacles=tuple(parsed),
        planner=planner,
        overrides=overrides,
    )


def loads(text: str, source: str = "<scene>") -> Scene:
    """A :class:`Scene` from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(source, "", f"not valid TOML: {e}") from None
    return parse(data, source)


def load(path: str | Path) -> Scene:
    """A :class:`Scene` from the TOML file at ``path``."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(str(path), "", f"cannot read: {getattr(e, 'strerror', None) or e}") from None
    return loads(text, str(path))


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
    for table in PARAMETER_TABLES:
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
