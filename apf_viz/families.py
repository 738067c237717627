"""Generated scene families for sweeps: clutter, pairs, rows, cups, walls, corridors,
zigzags.

A family makes one scene per seed; the same family, keys and seed give the same scene
on every machine (numpy's PCG64 generator, seeded from the family's name and the seed,
and coordinates rounded to the millimetre). Each scene has an id, ``FAMILY-sNNNN``
(``clutter-s0007``), or ``FAMILY+KEY=VALUE...-sNNNN`` when keys differ from the
family's defaults (``clutter+count=40-s0007``), from which :func:`generate` makes it
again (:func:`load_scene` takes an id wherever a scene is named). A key's value is a
number, or a range ``LOW..HIGH`` from which each seed draws its own (uniformly; an
integer key draws an integer).

Every family lives in a 100 m x 100 m world flown from near (50, 5) to near (50, 95),
its obstacles between, so that the straight line from the start to the goal meets
them: where and how they trap a planner is the family's point.

- ``clutter``: ``count`` round obstacles placed at random, surfaces at least
  ``spacing`` apart (every gap passable by the airframe when ``spacing`` >= 2 m).
- ``pair``: two obstacles ``gap`` apart (between surfaces) across the line, their axis
  turned by ``tilt``, the whole scene by ``rotation``: the paper's experiment, varied.
- ``row``: ``count`` obstacles ``gap`` apart in a row across the line, turned by ``tilt``.
- ``cup``: a U of touching discs, ``width`` x ``depth``, its mouth towards the start
  (turned by ``orientation``): a concave trap no gap closing removes.
- ``wall``: a wall of touching discs from edge to edge with one ``opening``.
- ``corridor``: two walls of discs ``spacing`` apart along them, ``width`` apart, a
  corridor of ``length`` along the line, turned by ``tilt``.
- ``zigzag``: ``walls`` walls from edge to edge, each with one ``opening``, on
  alternating sides: the path must weave through them.
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apf_viz import scene as scenes
from apf_viz.scene import Obstacle, Scene

BOUNDS = (0.0, 100.0, 0.0, 100.0)
"""The families' world, m."""
CENTRE = (50.0, 50.0)


class FamilyError(ValueError):
    """A family, key or value that cannot be used (one line, for exit status 2)."""


Value = float | tuple[float, float]
"""A key's value: a number, or a range ``(low, high)`` each seed draws from."""


@dataclass(frozen=True)
class Key:
    """One key of a family."""

    default: Value
    doc: str
    integer: bool = False
    low: float = 0.0
    """The smallest value allowed."""
    high: float = math.inf
    """The largest value allowed."""


@dataclass(frozen=True)
class Family:
    """A generated family: its keys with their defaults, and the function that makes a
    scene from a random generator and the keys' values (ranges already drawn)."""

    name: str
    doc: str
    keys: Mapping[str, Key]
    make: Callable[[np.random.Generator, Mapping[str, float]], tuple[tuple[Obstacle, ...], tuple[float, float],
                                                                     tuple[float, float]]]  # fmt: skip


@dataclass(frozen=True)
class FamilySpec:
    """A family with the keys given for it: what ``--family NAME:KEY=VALUE,...`` says."""

    family: Family
    values: Mapping[str, Value]
    """Only the keys that differ from the family's defaults."""

    @property
    def label(self) -> str:
        """``clutter`` or ``clutter+count=40``: the family column of a sweep's table and
        the first part of its scenes' ids."""
        return self.family.name + "".join(f"+{k}={_text(v)}" for k, v in sorted(self.values.items()))

    def value(self, key: str) -> Value:
        return self.values.get(key, self.family.keys[key].default)

    def scene_id(self, seed: int) -> str:
        return f"{self.label}-s{seed:04d}"


def _text(v: Value) -> str:
    if isinstance(v, tuple):
        return f"{_number(v[0])}..{_number(v[1])}"
    return _number(v)


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


# --- Shapes ----------------------------------------------------------------------------


def _rounded(x: float) -> float:
    return round(float(x), 3)


def _point(p) -> tuple[float, float]:
    return (_rounded(p[0]), _rounded(p[1]))


def _disc(x: float, y: float, r: float) -> Obstacle:
    return Obstacle(_rounded(x), _rounded(y), _rounded(r))


def _line(a: np.ndarray, b: np.ndarray, spacing: float) -> list[tuple[float, float]]:
    """Centres from ``a`` to ``b`` (m), both included, evenly at most ``spacing`` apart."""
    n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing - 1e-9)))
    return [(float(a[0] + (b[0] - a[0]) * k / n), float(a[1] + (b[1] - a[1]) * k / n)) for k in range(n + 1)]


def _turn(points: list[tuple[float, float]], angle_deg: float, about: tuple[float, float] = CENTRE):
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return [(about[0] + c * (x - about[0]) - s * (y - about[1]), about[1] + s * (x - about[0]) + c * (y - about[1]))
            for x, y in points]  # fmt: skip


def _inside(x: float, y: float, margin: float = 0.0) -> bool:
    return BOUNDS[0] + margin <= x <= BOUNDS[1] - margin and BOUNDS[2] + margin <= y <= BOUNDS[3] - margin


def _ends(rng: np.random.Generator, jitter: float = 5.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """A start near (50, 5) and a goal near (50, 95), m."""
    return (_rounded(50 + rng.uniform(-jitter, jitter)), 5.0), (_rounded(50 + rng.uniform(-jitter, jitter)), 95.0)


def _clutter(rng: np.random.Generator, k: Mapping[str, float]):
    start, goal = _ends(rng, 20.0)
    placed: list[Obstacle] = []
    count = int(k["count"])
    for _ in range(300 * max(count, 1)):
        if len(placed) == count:
            break
        r = float(rng.uniform(k["radius_min"], k["radius_max"]))
        x, y = float(rng.uniform(5, 95)), float(rng.uniform(15, 85))
        if any(math.hypot(x - px, y - py) < r + k["keep_clear"] for px, py in (start, goal)):
            continue
        if any(math.hypot(x - o.x, y - o.y) < r + o.radius + k["spacing"] for o in placed):
            continue
        placed.append(_disc(x, y, r))
    return tuple(placed), start, goal


def _pair(rng: np.random.Generator, k: Mapping[str, float]):
    r1, r2 = k["radius"], k["radius"]
    distance = k["gap"] + r1 + r2  # between centres
    axis = math.radians(k["tilt"])
    mid = np.array(CENTRE) + rng.uniform(-3, 3, size=2)
    half = 0.5 * distance * np.array([math.cos(axis), math.sin(axis)])
    start, goal = (50.0, 10.0), (50.0, 95.0)
    points = _turn([tuple(mid - half), tuple(mid + half), start, goal], k["rotation"])  # type: ignore[list-item]
    (a, b, here, there) = points
    return (_disc(*a, r1), _disc(*b, r2)), _point(here), _point(there)


def _row(rng: np.random.Generator, k: Mapping[str, float]):
    n, r = int(k["count"]), k["radius"]
    step = k["gap"] + 2 * r
    xs = (np.arange(n) - (n - 1) / 2) * step
    offset = float(rng.uniform(-0.5, 0.5)) * step  # the line meets a gap or an obstacle
    points = _turn([(CENTRE[0] + x + offset, CENTRE[1]) for x in xs], k["tilt"])
    start, goal = _ends(rng, 3.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _cup(rng: np.random.Generator, k: Mapping[str, float]):
    w, d, r, spacing = k["width"], k["depth"], k["radius"], k["spacing"]
    centre = np.array(CENTRE) + rng.uniform(-3, 3, size=2)
    # The mouth faces -y (the start); the bottom at +d/2, the sides down to -d/2.
    corners = [centre + (-w / 2, -d / 2), centre + (-w / 2, d / 2), centre + (w / 2, d / 2), centre + (w / 2, -d / 2)]
    points: list[tuple[float, float]] = []
    for a, b in zip(corners[:-1], corners[1:], strict=True):
        points += _line(a, b, spacing)[1 if points else 0 :]  # a corner once
    points = _turn(points, k["orientation"], (float(centre[0]), float(centre[1])))
    start, goal = _ends(rng, 3.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _wall_across(y: float, opening: float, at: float, r: float, spacing: float) -> list[tuple[float, float]]:
    """Centres of a wall of discs at height ``y``, m, with one opening of ``opening`` m
    (between surfaces) centred at ``x = at``, reaching well past both edges of the world
    (:func:`_reaching` keeps the discs that touch it, so that a turned wall still closes
    on the edges)."""
    left = np.arange(at - opening / 2 - r, BOUNDS[0] - 60.0, -spacing)
    right = np.arange(at + opening / 2 + r, BOUNDS[1] + 60.0, spacing)
    return [(float(x), y) for x in np.concatenate([left[::-1], right])]


def _reaching(points: list[tuple[float, float]], r: float) -> list[tuple[float, float]]:
    """The centres whose discs of radius ``r`` reach into the world: a wall cut there
    meets the edge with no gap the vehicle could slip through."""
    return [(x, y) for x, y in points if _inside(x, y, -r)]


def _wall(rng: np.random.Generator, k: Mapping[str, float]):
    r, spacing = k["radius"], k["spacing"]
    y = float(rng.uniform(40, 60))
    at = float(rng.uniform(15 + k["opening"] / 2, 85 - k["opening"] / 2))
    points = _reaching(_turn(_wall_across(y, k["opening"], at, r, spacing), k["tilt"], (50.0, y)), r)
    start, goal = _ends(rng, 10.0)
    return tuple(_disc(x, yy, r) for x, yy in points), start, goal


def _corridor(rng: np.random.Generator, k: Mapping[str, float]):
    r, spacing, length = k["radius"], k["spacing"], k["length"]
    half = k["width"] / 2 + r  # from the axis to the walls' centres
    y0 = 50.0 - length / 2 + float(rng.uniform(-5, 5))
    points: list[tuple[float, float]] = []
    for x in (50.0 - half, 50.0 + half):
        points += _line(np.array([x, y0]), np.array([x, y0 + length]), spacing)
    points = _turn(points, k["tilt"])
    start, goal = _ends(rng, 2.0)
    return tuple(_disc(x, y, r) for x, y in points if _inside(x, y, r)), start, goal


def _zigzag(rng: np.random.Generator, k: Mapping[str, float]):
    n, r, spacing, opening = int(k["walls"]), k["radius"], k["spacing"], k["opening"]
    ys = np.linspace(25, 75, n) if n > 1 else np.array([50.0])
    first = bool(rng.integers(0, 2))
    points: list[tuple[float, float]] = []
    for i, y in enumerate(ys):
        side = (i % 2 == 0) == first  # openings alternate: right, left, right...
        at = 80.0 - opening / 2 if side else 20.0 + opening / 2
        points += _wall_across(float(y), opening, at + float(rng.uniform(-5, 5)), r, spacing)
    start, goal = _ends(rng, 5.0)
    return tuple(_disc(x, y, r) for x, y in _reaching(points, r)), start, goal


_RADIUS = Key((0.5, 2.0), "obstacle radius, m", low=0.0, high=20.0)
_WALL_R = Key(2.0, "radius of a wall's discs, m", low=0.1, high=10.0)
_WALL_SPACING = Key(4.0, "centre spacing of a wall's discs, m (twice the radius: touching)", low=0.2, high=50.0)

FAMILIES: dict[str, Family] = {
    f.name: f
    for f in [
        Family("clutter", "random round obstacles", {
            "count": Key(20, "number of obstacles", integer=True, high=1000),
            "radius_min": Key(0.5, "smallest radius, m", high=20.0),
            "radius_max": Key(2.0, "largest radius, m", high=20.0),
            "spacing": Key(2.0, "least gap between surfaces, m", high=50.0),
            "keep_clear": Key(6.0, "least distance from the start and the goal, m", high=50.0),
        }, _clutter),
        Family("pair", "two obstacles across the line (the paper's experiment)", {
            "gap": Key((8.0, 22.0), "gap between the surfaces, m", high=90.0),
            "radius": Key(0.5, "obstacle radius, m", high=10.0),
            "tilt": Key((-30.0, 30.0), "turn of the pair's axis from square to the line, deg", low=-90, high=90),
            "rotation": Key((0.0, 360.0), "turn of the whole scene about the centre, deg", low=-360, high=360),
        }, _pair),
        Family("row", "a row of obstacles across the line", {
            "count": Key((3, 6), "number of obstacles", integer=True, low=1, high=30),
            "gap": Key((8.0, 16.0), "gap between neighbours' surfaces, m", high=50.0),
            "radius": _RADIUS,
            "tilt": Key((-20.0, 20.0), "turn of the row, deg", low=-90, high=90),
        }, _row),
        Family("cup", "a U of touching discs, its mouth towards the start", {
            "width": Key((15.0, 35.0), "width, m", low=1.0, high=90.0),
            "depth": Key((8.0, 20.0), "depth, m", low=1.0, high=90.0),
            "radius": Key(1.0, "radius of its discs, m", low=0.1, high=10.0),
            "spacing": Key(2.0, "centre spacing of its discs, m", low=0.2, high=20.0),
            "orientation": Key((-30.0, 30.0), "turn of the mouth from facing the start, deg", low=-180, high=180),
        }, _cup),
        Family("wall", "a wall from edge to edge with one opening", {
            "opening": Key((4.0, 12.0), "width of the opening between surfaces, m", low=0.0, high=70.0),
            "radius": _WALL_R,
            "spacing": _WALL_SPACING,
            "tilt": Key((-15.0, 15.0), "turn of the wall, deg", low=-45, high=45),
        }, _wall),
        Family("corridor", "two walls of discs along the line", {
            "width": Key((10.0, 30.0), "width between the walls' surfaces, m", low=0.0, high=80.0),
            "length": Key((30.0, 60.0), "length, m", low=1.0, high=80.0),
            "radius": Key(1.0, "radius of the walls' discs, m", low=0.1, high=10.0),
            "spacing": Key(5.0, "centre spacing along a wall, m", low=0.2, high=50.0),
            "tilt": Key((-15.0, 15.0), "turn of the corridor, deg", low=-45, high=45),
        }, _corridor),
        Family("zigzag", "staggered walls, openings on alternating sides", {
            "walls": Key(2, "number of walls", integer=True, low=1, high=5),
            "opening": Key((6.0, 12.0), "width of each opening, m", low=0.0, high=40.0),
            "radius": _WALL_R,
            "spacing": _WALL_SPACING,
        }, _zigzag),
    ]
}  # fmt: skip
"""Every family by name."""

DEFAULT_FAMILIES: tuple[str, ...] = (
    "clutter:count=10", "clutter", "clutter:count=40", "pair", "row", "cup", "wall", "corridor", "zigzag",
)  # fmt: skip
"""What a sweep flies when it is given neither scenes nor families: every family, the
clutter at 10, 20 and 40 obstacles."""


# --- Specs and ids ---------------------------------------------------------------------


def parse_spec(text: str) -> FamilySpec:
    """A family from ``NAME`` or ``NAME:KEY=VALUE,KEY=VALUE`` (also ``NAME+KEY=VALUE``,
    as ids write it). A value is a number or ``LOW..HIGH``. Raises :class:`FamilyError`."""
    split = re.search(r"[:+]", text)
    name, rest = (text[: split.start()], text[split.end() :]) if split else (text, "")
    name = name.strip()
    if name not in FAMILIES:
        raise FamilyError(f"unknown family {name[:40]!r} (choose from {', '.join(FAMILIES)})")
    family = FAMILIES[name]
    values: dict[str, Value] = {}
    for item in [x for x in re.split(r"[,+]", rest) if x.strip()]:
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise FamilyError(f"family {name}: expected KEY=VALUE, got {item[:40]!r}")
        if key not in family.keys:
            raise FamilyError(f"family {name}: unknown key {key[:40]!r} (known: {', '.join(family.keys)})")
        values[key] = _value(name, key, family.keys[key], raw.strip())
    return FamilySpec(family, {k: v for k, v in values.items() if v != family.keys[k].default})


def _value(family: str, key: str, spec: Key, raw: str) -> Value:
    parts = raw.split("..")
    if len(parts) > 2 or not raw:
        raise FamilyError(f"family {family}: {key} must be a number or LOW..HIGH, got {raw[:40]!r}")
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise FamilyError(f"family {family}: {key} must be a number or LOW..HIGH, got {raw[:40]!r}") from None
    for x in numbers:
        if not (math.isfinite(x) and spec.low <= x <= spec.high):
            raise FamilyError(
                f"family {family}: {key} must be in [{_number(spec.low)}, {_number(spec.high)}], got {x!r}"
            )
        if spec.integer and not x.is_integer():
            raise FamilyError(f"family {family}: {key} must be an integer, got {x!r}")
    if len(numbers) == 2:
        if numbers[0] > numbers[1]:
            raise FamilyError(f"family {family}: {key} range must be LOW..HIGH with LOW <= HIGH, got {raw[:40]!r}")
        return (numbers[0], numbers[1]) if numbers[0] < numbers[1] else numbers[0]
    return numbers[0]


ID = re.compile(r"^(?P<spec>[a-z]+(?:\+[A-Za-z_]+=[-0-9.e]+(?:\.\.[-0-9.e]+)?)*)-s(?P<seed>\d{4,})$")
"""A generated scene's id: ``FAMILY-sNNNN`` or ``FAMILY+KEY=VALUE...-sNNNN``."""


def parse_id(text: str) -> tuple[FamilySpec, int] | None:
    """The family and seed of the id ``text``, or None if it is not an id."""
    match = ID.match(text)
    if match is None or match.group("spec").split("+")[0] not in FAMILIES:
        return None
    return parse_spec(match.group("spec")), int(match.group("seed"))


def _rng(family: str, seed: int) -> np.random.Generator:
    """The family's generator for ``seed``: the same numbers on every machine (not
    Python's ``hash``, which changes from run to run)."""
    return np.random.default_rng([zlib.crc32(family.encode()), seed])


def generate(spec: FamilySpec, seed: int) -> Scene:
    """The scene of ``spec`` for ``seed`` (>= 0)."""
    if seed < 0:
        raise FamilyError(f"seed must be >= 0, got {seed}")
    rng = _rng(spec.family.name, seed)
    drawn: dict[str, float] = {}
    for key, k in spec.family.keys.items():  # every key draws, in order: a key given leaves the others' draws alone
        v = spec.value(key)
        if isinstance(v, tuple):
            x = float(rng.integers(int(v[0]), int(v[1]) + 1)) if k.integer else float(rng.uniform(*v))
        else:
            rng.uniform()
            x = float(v)
        drawn[key] = x
    obstacles, start, goal = spec.family.make(rng, drawn)
    keys = ", ".join(f"{k}={_number(round(v, 3))}" for k, v in drawn.items())
    sid = spec.scene_id(seed)
    return Scene(
        name=sid,
        description=f"Generated by the {spec.family.name} family ({spec.family.doc}), seed {seed}: {keys}.",
        bounds=BOUNDS,
        start=start,
        goal=goal,
        obstacles=tuple(o for o in obstacles if not _covers(o, start, goal)),
    )


def _covers(o: Obstacle, *points: tuple[float, float], clear: float = 1.5) -> bool:
    """Does ``o`` reach within ``clear`` m of any of ``points`` (a start or goal the
    vehicle could not start at)?"""
    return any(math.hypot(o.x - x, o.y - y) < o.radius + clear for x, y in points)


def describe() -> str:
    """Every family with its keys and defaults, for ``--help`` and the README."""
    lines = []
    for f in FAMILIES.values():
        keys = ", ".join(f"{k}={_text(v.default)}" for k, v in f.keys.items())
        lines.append(f"{f.name}: {f.doc} ({keys})")
    return "\n".join(lines)


def load_scene(ref: str | Path) -> Scene:
    """The scene ``ref`` names: a scene file (a path that exists), a shipped scene's name
    (``paper_fig7``), or a generated scene's id (``clutter-s0007``), in that order."""
    try:
        return scenes.load(ref)
    except scenes.SceneError:
        found = parse_id(str(ref)) if not Path(ref).exists() else None
        if found is None:
            raise
        return generate(*found)
