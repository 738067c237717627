"""``apf-viz import``: a Gazebo/SDF world or a ROS map_server map as a scene file.

:func:`import_source` reads the source, turns its obstacles into discs, builds the
document a scene file holds and passes it through :func:`apf_viz.worlds.scene.parse`, so an
imported scene is held to every limit a scene file is (obstacle count, coordinates,
start and goal clearance); its own refusals are :class:`~apf_viz.worlds.scene.SceneError`
too, one line naming the file, the key and the problem. Nothing here prints: what was
skipped comes back as :attr:`Imported.warning` for the command line to print.

**SDF** (``.world``, ``.sdf``; ``xml.etree.ElementTree``): the root ``<sdf>`` (or the
old ``<gazebo>``) holds ``<world>`` or ``<model>`` elements; every model, static or not,
nested ones included, contributes its links' ``<collision>`` geometry (``<visual>``
repeats it). A world's ``<state>`` block lists the models again and is not read. Poses
compose as 3D rigid transforms, world <- model(s) <- link <- collision (SDF's ``rpy``:
``R = Rz(yaw) Ry(pitch) Rx(roll)``; ``degrees="true"`` and ``rotation_format="quat_xyzw"``
taken; a pose ``relative_to`` a frame other than its parent's is skipped and counted).
A vertical cylinder, capsule or a sphere is one disc; a box, or a tilted cylinder or
capsule, becomes discs covering its projected footprint
(:func:`apf_viz.worlds.cover.cover_rectangle`). Meshes, heightmaps, planes, polylines, images
and ``<include>`` elements are skipped and counted.

**ROS map_server** (``.yaml``): the keys of map_server's YAML, the image read as its
image loader reads it (mean of the colour channels, ``negate``, thresholds, ``mode``),
occupied and unknown cells covered by discs (:func:`apf_viz.worlds.cover.cover_grid`).
Unknown cells are obstacles: a cell not known to be free (the grey outside of a
scanned building) must not be flown through.
"""

from __future__ import annotations

import io
import math
import os
import stat
import tempfile
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from scipy import ndimage

from apf_viz.checks import brief, shown
from apf_viz.vehicle.quadrotor import QuadrotorParams
from apf_viz.worlds import cover
from apf_viz.worlds import scene as scenes

SDF_SUFFIXES = (".world", ".sdf")
MAP_SUFFIXES = (".yaml", ".yml")
MAX_SDF_BYTES = 16 << 20
"""Largest SDF file read, bytes (16 MiB; a BARN world of 300 cylinders is about 0.6 MB)."""
MAX_YAML_BYTES = 1 << 20
"""Largest map YAML file read, bytes (1 MiB; map_server's are a few hundred bytes)."""
MAX_IMAGE_BYTES = 16 << 20
"""Largest map image file read, bytes (16 MiB: 4,000 x 4,000 grey cells as PGM)."""
MAX_IMAGE_SIDE = 4000
"""Most cells along either side of a map image (checked in its header, before it is decoded)."""
BOUNDS_MARGIN_M = 5.0
"""Room round the obstacles' discs, the start and the goal in an imported scene's
bounds, m: the planners' repulsion acts up to ``d_o`` beyond a surface, and a vehicle
steered round the outermost obstacle needs room not to leave the world."""
T_MAX_FLOOR_S = 240.0
"""Shortest ``[sim] t_max`` an imported scene gets, s (the default flight's length)."""
T_MAX_S_PER_M = 4.0
"""``[sim] t_max`` per metre of the bounds' half-perimeter, s/m (:func:`flight_time`)."""
T_MAX_CAP_S = 3600.0
"""Longest ``[sim] t_max`` an imported scene gets, s (the longest flight a scene may ask for)."""
VERTICAL_TOLERANCE_DEG = 1.0
"""A cylinder or capsule whose axis is within this of vertical is taken as vertical,
deg: one disc, its radius grown by what the tilt moves its ends (``L/2 sin(tilt)``)."""
BOX_CELL_M = 0.5
"""Largest cell of a box's cover, m before scaling: the discs reach at most 0.24 of it
(0.12 m) beyond the box (:func:`apf_viz.worlds.cover.rectangle_cells`)."""
BOX_MIN_CELL_M = 0.1
"""Smallest cell of a box's cover along its long side, m before scaling: a box thinner
than this takes cells this long (a 1 cm board of 10 m takes 100 discs, not 1,000)."""
SNAP_RADIUS_M = 1.0
"""How far a map's start or goal may be moved to clear the walls' discs, m in the
scene (about twice the airframe's radius)."""
SNAP_STEP_M = 0.01
"""Spacing of the points tried when moving a start or goal, m in the scene."""
_MM = 3
"""Decimals of the numbers written (the millimetre), unless a map's cells ask for more."""


@dataclass(frozen=True)
class Imported:
    """What :func:`import_source` made of a source."""

    scene: scenes.Scene
    text: str
    """The scene file's TOML text (what :func:`write_scene` writes)."""
    summary: str
    """What was written, in a few words, for the line the command prints:
    ``"300 obstacles, bounds [-10.0, 15.0, -5.0, 55.0] m, t_max 400 s"``."""
    warning: str = ""
    """One line counting what was skipped, merged or moved and why (``""``: nothing):
    ``"world_0.world: skipped 1 plane, 2 includes (ground_plane, sun); read 257 cylinders"``."""


def flight_time(bounds: tuple[float, float, float, float]) -> float:
    """``[sim] t_max`` of an imported scene, s: ``T_MAX_S_PER_M`` (4 s) per metre of the
    bounds' half-perimeter ``(xmax - xmin) + (ymax - ymin)``, at least
    :data:`T_MAX_FLOOR_S` (240 s) and at most :data:`T_MAX_CAP_S` (3600 s), in whole
    seconds. The vehicle cruises at 1 to 3 m/s; a way through rooms and corridors can
    be as long as the half-perimeter, and a planner that must escape a trap flies
    further still."""
    half = (bounds[1] - bounds[0]) + (bounds[3] - bounds[2])
    return float(min(T_MAX_CAP_S, max(T_MAX_FLOOR_S, math.ceil(T_MAX_S_PER_M * half))))


def kind_of(path: Path) -> str:
    """``"sdf"`` or ``"map"`` by the suffix of ``path``; a :class:`SceneError` for any other."""
    suffix = path.suffix.lower()
    if suffix in SDF_SUFFIXES:
        return "sdf"
    if suffix in MAP_SUFFIXES:
        return "map"
    raise scenes.SceneError(
        str(path), "", f"unknown format {brief(path.suffix, 20)!r}: give a Gazebo/SDF world (.world, .sdf) or a"
        " ROS map_server map (.yaml naming its image)",
    )  # fmt: skip


def import_source(
    path: str | Path,
    start: tuple[float, float],
    goal: tuple[float, float],
    scale: float = 1.0,
    name: str | None = None,
) -> Imported:
    """The scene of the SDF world or ROS map at ``path``: its obstacles as discs, the
    ``start`` and ``goal`` (m, in the source's frame, before scaling), every length
    multiplied by ``scale``; named ``name`` (default: the file's stem)."""
    path = Path(path)
    kind = kind_of(path)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
    read = _read_sdf(path, scale) if kind == "sdf" else _read_map(path, scale)
    points = {}
    notes: list[str] = list(read.notes)
    for part, xy in (("start", start), ("goal", goal)):
        p, note = read.place(part, (float(xy[0]), float(xy[1])))
        points[part] = p
        if note:
            notes.append(note)

    discs = read.discs
    xs = [points["start"][0], points["goal"][0]]
    ys = [points["start"][1], points["goal"][1]]
    if len(discs):
        xs += [float((discs[:, 0] - discs[:, 2]).min()), float((discs[:, 0] + discs[:, 2]).max())]
        ys += [float((discs[:, 1] - discs[:, 2]).min()), float((discs[:, 1] + discs[:, 2]).max())]
    bounds = (
        math.floor((min(xs) - BOUNDS_MARGIN_M) * 100) / 100,
        math.ceil((max(xs) + BOUNDS_MARGIN_M) * 100) / 100,
        math.floor((min(ys) - BOUNDS_MARGIN_M) * 100) / 100,
        math.ceil((max(ys) + BOUNDS_MARGIN_M) * 100) / 100,
    )
    t_max = flight_time(bounds)
    source = str(path)
    scaled = f", scaled by {scale:g}" if scale != 1 else ""
    start_given, goal_given = (f"({start[0]:g}, {start[1]:g})", f"({goal[0]:g}, {goal[1]:g})")
    description = (
        f"Imported by `apf-viz import` from {path.name}, {read.what}{scaled}: {read.read}."
        + (f" {read.detail}." if read.detail else "")
        + (f" Skipped: {read.skipped}." if read.skipped else "")
        + "".join(f" {n[0].upper()}{n[1:]}." for n in notes)
        + f" Start {start_given} and goal {goal_given} given in the source's frame"
        + (" before scaling;" if scaled else ";")
        + f" bounds: the discs, start and goal with {BOUNDS_MARGIN_M:g} m round them; t_max {t_max:g} s"
        f" ({T_MAX_S_PER_M:g} s per metre of the bounds' half-perimeter, {T_MAX_FLOOR_S:g} to {T_MAX_CAP_S:g} s)."
    )
    data: dict[str, Any] = {
        "name": name if name is not None else path.stem,
        "description": description,
        "world": {"bounds": list(bounds)},
        "start": {"position": list(points["start"])},
        "goal": {"position": list(points["goal"])},
        "obstacles": [{"position": [float(x), float(y)], "radius": float(r)} for x, y, r in discs],
        "sim": {"t_max": t_max},
    }
    scene = scenes.parse(data, source)  # the importer is held to a scene file's limits
    text = scenes.dumps(scene)
    size = len(text.encode("utf-8"))
    if size > scenes.MAX_FILE_BYTES:
        raise scenes.SceneError(source, "obstacles", f"{len(discs):,} obstacles make a scene file of {size:,} bytes,"
                                f" more than the {scenes.MAX_FILE_BYTES:,} (1 MiB) a scene file may hold")  # fmt: skip
    summary = (
        f"{_plural(len(scene.obstacles), 'obstacle')}, bounds [{', '.join(f'{b:g}' for b in bounds)}] m,"
        f" t_max {t_max:g} s"
        f" ({read.read}{scaled})"
    )
    warning = ""
    parts = ([f"skipped {read.skipped}"] if read.skipped else []) + notes
    if parts:
        warning = f"{brief(path.name, 60)}: {'; '.join(parts)}; read {read.read}"
    return Imported(scene, text, summary, warning)


def write_scene(text: str, path: str | Path) -> None:
    """Write ``text`` to ``path`` whole or not at all: into a temporary file beside it,
    then renamed over it (a link to a file is written through to its target, as a
    shell's ``>`` does). A new file gets the usual ``0o666`` less the umask; an existing
    one keeps its mode."""
    target = Path(path)
    if target.is_symlink():
        target = target.resolve()
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --- Reading files ------------------------------------------------------------------


def _read_bytes(path: Path, limit: int, source: str, key: str = "") -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` (its size checked
    before it is read); a :class:`SceneError` naming ``source`` and ``key`` otherwise."""
    what = f"{brief(str(path))}: " if key else ""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise scenes.SceneError(source, key, f"{what}{scenes.special_kind(st.st_mode)}, not a regular file")
        if st.st_size > limit:
            raise scenes.SceneError(source, key, f"{what}{st.st_size:,} bytes, more than the {limit:,}"
                                    f" ({limit >> 20} MiB) read")  # fmt: skip
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise scenes.SceneError(source, key, f"{what}not a regular file")
            content = f.read(limit + 1)
    except OSError as e:
        raise scenes.SceneError(source, key, f"{what}cannot read: {e.strerror or e}") from None
    if len(content) > limit:  # it grew since
        raise scenes.SceneError(source, key, f"{what}more than the {limit:,} bytes read")
    return content


@dataclass(frozen=True)
class _Read:
    """A source read: its discs in the scene's frame and how to place a start or goal."""

    discs: np.ndarray
    """``(K, 3)``: x, y, radius, m in the scene (scaled, rounded)."""
    what: str
    """The source's format in words (``"a Gazebo SDF world"``)."""
    read: str
    """What was read, in a few words (``"300 cylinders as 300 discs"``)."""
    place: Callable[[str, tuple[float, float]], tuple[tuple[float, float], str]]
    """``place(part, xy)``: the scene position of the start or goal (``part``) given at
    ``xy`` (m, the source's frame, before scaling) and a note if it had to be moved
    (``""`` if not); a :class:`SceneError` if it cannot be used."""
    detail: str = ""
    """More of what was read, a sentence for the description."""
    skipped: str = ""
    """What was skipped, in words (``"1 plane, 2 includes (ground_plane, sun)"``)."""
    notes: list[str] = field(default_factory=list)
    """Other things said in the warning line (``"merged 2 coincident discs ..."``)."""


def _round_out(discs: np.ndarray, decimals: int) -> tuple[np.ndarray, float]:
    """``discs`` ``(K, 3)`` with centres rounded to ``decimals`` and radii rounded up far
    enough that each rounded disc still contains the exact one; and the most any
    rounded disc reaches beyond its exact one (its radius's growth plus its centre's move)."""
    q = 10.0**decimals
    centres = np.round(discs[:, :2], decimals)
    moved = np.hypot(*(centres - discs[:, :2]).T)
    radii = np.ceil((discs[:, 2] + moved) * q - 1e-6) / q
    growth = float(np.max(radii - discs[:, 2] + moved)) if len(discs) else 0.0
    return np.column_stack([centres, radii]), growth


def _merge_coincident(discs: np.ndarray, labels: list[str]) -> tuple[np.ndarray, list[str], int]:
    """``discs`` with exact duplicates (the same centre) merged into one of the larger
    radius, first-seen order kept; their labels and how many were merged away."""
    best: dict[tuple[float, float], int] = {}
    for k, (x, y, r) in enumerate(discs):
        key = (float(x), float(y))
        if key not in best or r > discs[best[key], 2]:
            best[key] = k
    keep = sorted(best.values())
    return discs[keep].reshape(-1, 3), [labels[k] for k in keep], len(discs) - len(keep)


def _plural(n: int, word: str) -> str:
    if n == 1:
        return f"1 {word}"
    return f"{n:,} {word}es" if word.endswith(("sh", "s", "x")) else f"{n:,} {word}s"


def _surface_gaps(p: tuple[float, float], discs: np.ndarray) -> np.ndarray:
    return np.hypot(discs[:, 0] - p[0], discs[:, 1] - p[1]) - discs[:, 2]


# --- SDF ----------------------------------------------------------------------------

_SKIPPED_GEOMETRY = ("mesh", "heightmap", "plane", "polyline", "image")


@dataclass
class _Sdf:
    """What the walk through an SDF document found (source units, the world's frame):
    filled in as the walk goes, hence not frozen."""

    source: str
    discs: list[tuple[float, float, float]] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    read: Counter = field(default_factory=Counter)
    """Geometry elements read, by kind."""
    skipped: Counter = field(default_factory=Counter)
    """Elements skipped, by kind."""
    includes: list[str] = field(default_factory=list)
    """The skipped ``<include>`` elements' model names, in order."""


def _tag(e: ET.Element) -> str:
    """An element's tag without its XML namespace."""
    return e.tag.rpartition("}")[2] if isinstance(e.tag, str) else ""


def _child(e: ET.Element, tag: str) -> ET.Element | None:
    return next((c for c in e if _tag(c) == tag), None)


def _numbers(text: str | None, count: int | tuple[int, ...], sdf: _Sdf, key: str, what: str) -> list[float]:
    counts = (count,) if isinstance(count, int) else count
    parts = (text or "").split()
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        n = " or ".join(str(c) for c in counts)
        wanted = "a finite number" if counts == (1,) else f"{n} finite numbers"
        raise scenes.SceneError(sdf.source, key, f"<{what}> must be {wanted}, got {shown(text or '')}")
    return values


def _positive(e: ET.Element, tag: str, sdf: _Sdf, key: str, count: int = 1) -> list[float]:
    child = _child(e, tag)
    values = _numbers(child.text if child is not None else None, count, sdf, key, f"{_tag(e)}><{tag}")
    if not all(v > 0 for v in values):
        given = child.text if child is not None else ""
        raise scenes.SceneError(sdf.source, key, f"<{_tag(e)}><{tag}> must be > 0, got {shown(given)}")
    return values


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """SDF's roll-pitch-yaw (about the fixed x, then y, then z): ``Rz Ry Rx``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip


def _quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0:
        raise ValueError("a zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _pose(e: ET.Element, parents: tuple[str, ...], sdf: _Sdf, key: str) -> np.ndarray | None:
    """The 4 x 4 transform of ``e``'s ``<pose>`` (or SDF 1.0's ``<origin pose=...>``)
    relative to its parent; ``None`` when it is posed relative to another frame
    (``relative_to``, or SDF 1.5's ``frame``, naming none of ``parents``)."""
    pose = _child(e, "pose")
    text = None
    if pose is not None:
        frame = pose.get("relative_to", pose.get("frame", ""))
        if frame not in ("", *parents):
            return None
        text = pose.text
    else:
        origin = _child(e, "origin")
        if origin is not None:
            text = origin.get("pose")
    t = np.eye(4)
    if text is None or not text.strip():
        return t
    quat = pose is not None and pose.get("rotation_format", "euler_rpy") == "quat_xyzw"
    v = _numbers(text, 7 if quat else 6, sdf, key, "pose")
    t[:3, 3] = v[:3]
    if quat:
        try:
            t[:3, :3] = _quaternion(*v[3:])
        except ValueError:
            raise scenes.SceneError(sdf.source, key, f"<pose> has a zero quaternion: {shown(text)}") from None
    else:
        angles = [math.radians(a) for a in v[3:]] if pose is not None and pose.get("degrees") == "true" else v[3:]
        t[:3, :3] = _rotation(*angles)
    return t


def _include_name(e: ET.Element) -> str:
    name = _child(e, "name")
    if name is not None and (name.text or "").strip():
        return (name.text or "").strip()
    uri = (getattr(_child(e, "uri"), "text", "") or "").strip()
    return uri.removeprefix("model://").rstrip("/").rpartition("/")[2] or uri or "?"


def _walk_model(model: ET.Element, parent: np.ndarray, scope: str, parents: tuple[str, ...], sdf: _Sdf) -> None:
    name = model.get("name", "?")
    full = f"{scope}::{name}" if scope else name
    t = _pose(model, parents, sdf, full)
    if t is None:
        sdf.skipped["pose relative to another frame"] += 1
        return
    world = parent @ t
    for child in model:
        tag = _tag(child)
        if tag == "link":
            _walk_link(child, world, full, (name, "__model__"), sdf)
        elif tag == "model":
            _walk_model(child, world, full, (name, "__model__"), sdf)
        elif tag == "include":
            sdf.skipped["include"] += 1
            sdf.includes.append(_include_name(child))


def _walk_link(link: ET.Element, model: np.ndarray, scope: str, parents: tuple[str, ...], sdf: _Sdf) -> None:
    name = link.get("name", "?")
    full = f"{scope}::{name}"
    t = _pose(link, parents, sdf, full)
    if t is None:
        sdf.skipped["pose relative to another frame"] += 1
        return
    world = model @ t
    for collision in link:
        if _tag(collision) != "collision":
            continue
        key = f"{full}::{collision.get('name', '?')}"
        c = _pose(collision, (name,), sdf, key)
        if c is None:
            sdf.skipped["pose relative to another frame"] += 1
            continue
        geometry = _child(collision, "geometry")
        shape = next(iter(geometry), None) if geometry is not None else None
        if shape is not None:
            _shape(shape, world @ c, key, sdf)


def _shape(shape: ET.Element, t: np.ndarray, key: str, sdf: _Sdf) -> None:
    """The discs of one collision geometry ``shape`` posed at ``t`` (world <- shape)."""
    kind = _tag(shape)
    rot, at = t[:3, :3], t[:3, 3]
    label = key.partition("::")[0]
    added: list[tuple[float, float, float]] = []
    if kind == "sphere":
        (r,) = _positive(shape, "radius", sdf, key)
        added.append((at[0], at[1], r))
    elif kind in ("cylinder", "capsule"):
        (r,) = _positive(shape, "radius", sdf, key)
        (length,) = _positive(shape, "length", sdf, key)
        axis = rot[:, 2]
        across = math.hypot(axis[0], axis[1])  # sin(tilt)
        if across <= math.sin(math.radians(VERTICAL_TOLERANCE_DEG)):
            added.append((at[0], at[1], r + length / 2 * across))
        else:
            angle = math.atan2(axis[1], axis[0])
            if kind == "cylinder":  # the footprint of the tilted ends: ellipses r x r cos(tilt)
                long = length * across + 2 * r * abs(axis[2])
            else:  # the projected axis, with round ends of the radius
                long = length * across
                for s in (-0.5, 0.5):
                    added.append((at[0] + s * length * axis[0], at[1] + s * length * axis[1], r))
            discs, _ = cover.cover_rectangle((at[0], at[1]), long, 2 * r, angle, BOX_CELL_M, BOX_MIN_CELL_M)
            added += [tuple(d) for d in discs]
    elif kind in ("box", "ellipsoid"):
        if kind == "box":
            size = _positive(shape, "size", sdf, key, 3)
        else:  # the box round it: covered, if with corners to spare
            size = [2 * v for v in _positive(shape, "radii", sdf, key, 3)]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.array(size) / 2
        centre, long, short, angle = _min_rectangle((corners @ rot.T + at)[:, :2])
        discs, _ = cover.cover_rectangle(centre, long, short, angle, BOX_CELL_M, BOX_MIN_CELL_M)
        added += [tuple(d) for d in discs]
    elif kind in _SKIPPED_GEOMETRY:
        sdf.skipped[kind] += 1
        return
    elif kind == "empty":
        return
    else:
        sdf.skipped[f"{kind} geometry"] += 1
        return
    sdf.read[kind] += 1
    sdf.discs += [(float(x), float(y), float(r)) for x, y, r in added]
    sdf.labels += [label] * len(added)


def _min_rectangle(points: np.ndarray) -> tuple[tuple[float, float], float, float, float]:
    """The least-area rectangle round ``points`` ``(K, 2)``: centre, long and short
    sides, and the long side's direction (rad). One side of it lies along an edge of the
    points' convex hull, and every hull edge joins two of the points, so every pair's
    direction is tried (8 projected corners: 28 pairs)."""
    best = None
    k = len(points)
    for i in range(k):
        for j in range(i + 1, k):
            d = points[j] - points[i]
            n = math.hypot(d[0], d[1])
            if n < 1e-12:
                continue
            u = d / n
            v = np.array([-u[1], u[0]])
            a, b = points @ u, points @ v
            area = (a.max() - a.min()) * (b.max() - b.min())
            if best is None or area < best[0] - 1e-12:
                best = (area, u, v, a, b)
    if best is None:  # every point in one place
        return (float(points[0, 0]), float(points[0, 1])), 0.0, 0.0, 0.0
    _, u, v, a, b = best
    la, lb = float(a.max() - a.min()), float(b.max() - b.min())
    mid = u * (a.max() + a.min()) / 2 + v * (b.max() + b.min()) / 2
    if la >= lb:
        return (float(mid[0]), float(mid[1])), la, lb, math.atan2(u[1], u[0])
    return (float(mid[0]), float(mid[1])), lb, la, math.atan2(v[1], v[0])


def _read_sdf(path: Path, scale: float) -> _Read:
    source = str(path)
    content = _read_bytes(path, MAX_SDF_BYTES, source)
    try:
        root = ET.fromstring(content)
    except ET.ParseError as e:
        raise scenes.SceneError(source, "", f"not well-formed XML: {brief(str(e), 120)}") from None
    if _tag(root) not in ("sdf", "gazebo"):
        root_tag = brief(_tag(root), 40)
        raise scenes.SceneError(source, "", f"the root element is <{root_tag}>, not <sdf>: not an SDF world")
    sdf = _Sdf(source)
    top = [e for e in root if _tag(e) in ("world", "model")]
    if not top:
        raise scenes.SceneError(source, "", "no <world> or <model> in the <sdf> element")
    identity = np.eye(4)
    for e in top:
        if _tag(e) == "model":
            _walk_model(e, identity, "", ("world",), sdf)
            continue
        for child in e:  # a world's <state> block lists its models again: not read
            tag = _tag(child)
            if tag == "model":
                _walk_model(child, identity, "", ("world",), sdf)
            elif tag == "include":
                sdf.skipped["include"] += 1
                sdf.includes.append(_include_name(child))
            elif tag == "population":
                sdf.skipped["population"] += 1

    raw = np.array(sdf.discs, dtype=float).reshape(-1, 3) * scale
    discs, labels, merged = _merge_coincident(_round_out(raw, _MM)[0], sdf.labels)
    read = ", ".join(_plural(n, kind) for kind, n in sdf.read.items()) or "no collision geometry"
    read = f"{read} as {_plural(len(discs), 'disc')}"
    skipped = []
    for kind, n in sdf.skipped.items():
        if kind == "include":
            names = ", ".join(dict.fromkeys(sdf.includes))
            skipped.append(f"{_plural(n, 'include')} ({brief(names, 80)})")
        elif kind == "pose relative to another frame":
            skipped.append(f"{n:,} {'element' if n == 1 else 'elements'} posed relative to another frame")
        else:
            skipped.append(_plural(n, kind))
    notes = [f"merged {_plural(merged, 'coincident disc')} into the larger at the same centre"] if merged else []
    place = _sdf_placer(source, discs, labels, scale)
    return _Read(discs, "a Gazebo SDF world", read, place, skipped=", ".join(skipped), notes=notes)


def _sdf_placer(source: str, discs: np.ndarray, labels: list[str], scale: float) -> Callable:
    body = QuadrotorParams().body_radius

    def place(part: str, xy: tuple[float, float]) -> tuple[tuple[float, float], str]:
        p = (xy[0] * scale, xy[1] * scale)
        if len(discs):
            gaps = _surface_gaps(p, discs)
            k = int(np.argmin(gaps))
            if gaps[k] < 0:
                raise scenes.SceneError(source, f"--{part}", f"{list(xy)} is inside model {labels[k]!r}")
            if gaps[k] < body:
                raise scenes.SceneError(source, f"--{part}", f"{list(xy)} is {gaps[k]:.2f} m (in the scene) from"
                                        f" model {labels[k]!r}: the vehicle (radius {body:.2f} m) would touch"
                                        " it")  # fmt: skip
        return p, ""

    return place


# --- ROS map_server maps --------------------------------------------------------------


@dataclass(frozen=True)
class MapSpec:
    """The keys of a map_server YAML file, checked."""

    image: Path
    """The image file (resolved against the YAML file's folder)."""
    resolution: float
    """m per cell."""
    origin: tuple[float, float, float]
    """The lower-left cell's lower-left corner, m, and the map's yaw about it, rad."""
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"


def _map_number(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise scenes.SceneError(source, key, f"must be a number, got {shown(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise scenes.SceneError(source, key, "is too large") from None
    if not math.isfinite(v):
        raise scenes.SceneError(source, key, f"must be finite, got {shown(value)}")
    return v


def read_map_yaml(path: Path) -> MapSpec:
    """The :class:`MapSpec` of the map_server YAML file ``path`` (unknown keys ignored,
    as map_server ignores them)."""
    import yaml

    source = str(path)
    content = _read_bytes(path, MAX_YAML_BYTES, source)
    try:
        data = yaml.safe_load(content)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise scenes.SceneError(source, "", f"not valid YAML: {brief(str(problem), 120)}{where}") from None
    except (RecursionError, MemoryError):
        raise scenes.SceneError(source, "", "not valid YAML: too deeply nested or too large to read") from None
    if not isinstance(data, dict):
        raise scenes.SceneError(source, "", f"must be a YAML mapping of map_server's keys, got {type(data).__name__}")
    for key in ("image", "resolution", "origin"):
        if key not in data:
            raise scenes.SceneError(source, key, "missing (map_server's YAML needs image, resolution and origin)")
    image = data["image"]
    if not isinstance(image, str) or not image.strip():
        raise scenes.SceneError(source, "image", f"must be the image file's name, got {shown(image)}")
    resolution = _map_number(source, "resolution", data["resolution"])
    if resolution <= 0:
        raise scenes.SceneError(source, "resolution", f"must be > 0 (m per cell), got {shown(data['resolution'])}")
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise scenes.SceneError(source, "origin", f"must be [x, y, yaw] (m, m, rad), got {shown(origin)}")
    ox, oy, yaw = (_map_number(source, f"origin[{i}]", v) for i, v in enumerate(origin))
    negate = data.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise scenes.SceneError(source, "negate", f"must be 0 or 1, got {shown(negate)}")
    thresholds = {}
    for key, default in (("occupied_thresh", 0.65), ("free_thresh", 0.196)):
        v = _map_number(source, key, data.get(key, default))
        if not 0 <= v <= 1:
            raise scenes.SceneError(source, key, f"must be in 0..1, got {shown(data.get(key))}")
        thresholds[key] = v
    if thresholds["free_thresh"] > thresholds["occupied_thresh"]:
        raise scenes.SceneError(source, "free_thresh", f"{thresholds['free_thresh']:g} is above occupied_thresh"
                                f" {thresholds['occupied_thresh']:g}")  # fmt: skip
    mode = data.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise scenes.SceneError(source, "mode", f"must be trinary, scale or raw, got {shown(mode)}")
    image_path = Path(os.path.expanduser(image.strip()))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    return MapSpec(image_path, resolution, (ox, oy, yaw), bool(negate), thresholds["occupied_thresh"],
                   thresholds["free_thresh"], mode)  # fmt: skip


FREE, OCCUPIED, UNKNOWN = 0, 1, 2
"""A map cell's class (:func:`classify`)."""


def read_image(path: Path, source: str) -> np.ndarray:
    """The map image at ``path`` as an ``(H, W)`` or ``(H, W, C)`` array of 8-bit
    values (row 0 at the top): grey, grey + alpha, RGB or RGBA. Its file size and the
    dimensions its header gives are checked before it is decoded; any problem is a
    :class:`SceneError` naming ``source`` and the key ``image``."""
    from PIL import Image, UnidentifiedImageError

    content = _read_bytes(path, MAX_IMAGE_BYTES, source, "image")
    shown_path = brief(str(path))
    try:
        with Image.open(io.BytesIO(content)) as im:  # reads the header only
            w, h = im.size
            if w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE:
                raise scenes.SceneError(source, "image", f"{shown_path}: {w:,} x {h:,} cells, more than the"
                                        f" {MAX_IMAGE_SIDE:,} x {MAX_IMAGE_SIDE:,} read")  # fmt: skip
            if w == 0 or h == 0:
                raise scenes.SceneError(source, "image", f"{shown_path}: an empty image ({w} x {h})")
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA" if "transparency" in im.info else "RGB")
            elif mode == "PA":
                im = im.convert("RGBA")
            elif mode == "1":
                im = im.convert("L")
            elif mode not in ("L", "LA", "RGB", "RGBA"):
                raise scenes.SceneError(source, "image", f"{shown_path}: {mode} pixels; a map image is 8-bit grey,"
                                        " grey + alpha, RGB or RGBA")  # fmt: skip
            im.load()
            return np.asarray(im, dtype=np.uint8)
    except scenes.SceneError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, Image.DecompressionBombError) as e:
        raise scenes.SceneError(source, "image", f"{shown_path}: cannot read the image: {brief(str(e), 100)}") from None


def classify(pixels: np.ndarray, spec: MapSpec) -> np.ndarray:
    """Each cell's class, :data:`FREE`, :data:`OCCUPIED` or :data:`UNKNOWN` ``(H, W)``
    (row 0 at the top), as map_server's image loader decides it (ROS ``map_server``
    ``image_loader.cpp``): the mean of the colour channels (alpha left out),
    ``255 - mean`` when ``negate``; then ``occ = (255 - mean) / 255`` is occupied above
    ``occupied_thresh``, free below ``free_thresh``, unknown between (``scale`` mode's
    in-between shades are unknown here too). In ``raw`` mode the mean itself is the
    occupancy in percent, compared with the thresholds times 100, and a value above 100
    is unknown. A fully transparent pixel (alpha 0) is unknown."""
    if pixels.ndim == 2:
        sums, colour, alpha = pixels.astype(np.uint16), 1, None
    else:
        channels = pixels.shape[2]
        colour = channels - 1 if channels in (2, 4) else channels
        sums = pixels[..., :colour].sum(axis=2, dtype=np.uint16)
        alpha = pixels[..., -1] if channels in (2, 4) else None
    # One decision per possible sum of the colour channels, made in double precision as
    # map_server makes it per pixel (a table of at most 766 entries, not an image of floats).
    mean = np.arange(255 * colour + 1, dtype=np.float64) / colour
    if spec.negate:
        mean = 255.0 - mean
    table = np.full(mean.shape, UNKNOWN, dtype=np.uint8)
    if spec.mode == "raw":
        known = mean <= 100
        table[known & (mean > spec.occupied_thresh * 100)] = OCCUPIED
        table[known & (mean < spec.free_thresh * 100)] = FREE
    else:
        occ = (255.0 - mean) / 255.0
        table[occ > spec.occupied_thresh] = OCCUPIED
        table[occ < spec.free_thresh] = FREE
    cls = table[sums]
    if alpha is not None:
        cls[alpha == 0] = UNKNOWN
    return cls


def _decimals(cell_m: float) -> int:
    """Decimals that keep the rounding of a cover's numbers within 1/200 of a cell."""
    return max(_MM, math.ceil(-math.log10(cell_m / 200)))


def _read_map(path: Path, scale: float) -> _Read:
    source = str(path)
    spec = read_map_yaml(path)
    cls = classify(read_image(spec.image, source), spec)
    h, w = cls.shape
    up = cls[::-1]  # row 0 at the bottom: the map's y grows with the row
    solid = up != FREE
    # Each 8-connected piece of solid needs a disc of its own (a disc reaches 0.35 cell
    # beyond the solid at most, and two pieces are a cell apart): too many pieces is
    # refused before the cover is computed (a map of speckles would take a while).
    _, pieces = cast(tuple[np.ndarray, int], ndimage.label(solid, structure=np.ones((3, 3), bool)))
    if pieces > scenes.MAX_OBSTACLES:
        raise scenes.SceneError(source, "image", f"its occupied and unknown cells form {pieces:,} separate pieces,"
                                f" each needing a disc of its own: more than the {scenes.MAX_OBSTACLES:,} obstacles a"
                                " scene may hold")  # fmt: skip
    grid = cover.cover_grid(solid)
    res, (ox, oy, yaw) = spec.resolution, spec.origin
    cell = res * scale
    c, s = math.cos(yaw), math.sin(yaw)
    local = grid.centres * res
    raw = np.column_stack([
        scale * (ox + c * local[:, 0] - s * local[:, 1]),
        scale * (oy + s * local[:, 0] + c * local[:, 1]),
        grid.radii * cell,
    ]).reshape(-1, 3)  # fmt: skip
    discs, growth = _round_out(raw, _decimals(cell))
    overhang = grid.overhang + growth / cell  # cells: the cover's bound, plus what rounding added
    occupied, unknown = int((cls == OCCUPIED).sum()), int((cls == UNKNOWN).sum())
    what = (f"a ROS map_server map (image {brief(spec.image.name, 60)}, {w:,} x {h:,} cells of {res:g} m, mode"
            f" {spec.mode}{', negated' if spec.negate else ''}, origin [{ox:g}, {oy:g}, {yaw:g}])")  # fmt: skip
    read = f"{occupied:,} occupied and {unknown:,} unknown cells as {_plural(len(discs), 'disc')}"
    detail = (f"Cells of {cell:g} m in the scene. Unknown cells are obstacles (not known to be free). The discs cover"
              " every occupied or unknown cell that borders free space (the cells deeper inside are enclosed by those"
              f" and left hollow) and reach at most {overhang * cell:.3f} m ({overhang:.2f} cell) beyond the"
              " cells")  # fmt: skip
    body = QuadrotorParams().body_radius

    def cell_of(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows (bottom-up), columns and in-map flags of scene points ``p`` ``(K, 2)``."""
        dx, dy = p[:, 0] / scale - ox, p[:, 1] / scale - oy
        u, v = (c * dx + s * dy) / res, (-s * dx + c * dy) / res
        col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        return np.where(inside, row, 0), np.where(inside, col, 0), inside

    def place(part: str, xy: tuple[float, float]) -> tuple[tuple[float, float], str]:
        key = f"--{part}"
        p = np.array([[xy[0] * scale, xy[1] * scale]])
        at_i, at_j, inside = cell_of(p)
        if not inside[0]:
            raise scenes.SceneError(source, key, f"{list(xy)} is outside the map ({w:,} x {h:,} cells of {res:g} m"
                                    f" from its origin ({ox:g}, {oy:g}), yaw {yaw:g} rad)")  # fmt: skip
        kind = up[at_i[0], at_j[0]]
        if kind == OCCUPIED:
            raise scenes.SceneError(source, key, f"{list(xy)} is in an occupied cell of the map")
        if kind == UNKNOWN:
            raise scenes.SceneError(source, key, f"{list(xy)} is in an unknown cell of the map (neither free nor"
                                    " occupied): unknown cells are treated as obstacles")  # fmt: skip
        point = (float(p[0, 0]), float(p[0, 1]))
        if not len(discs) or _surface_gaps(point, discs).min() >= body:
            return point, ""
        # In a free cell but too near the walls' discs (their overhang, or a wall that
        # close): the nearest point with the airframe's clearance, in a free cell, not far.
        near = discs[np.hypot(discs[:, 0] - point[0], discs[:, 1] - point[1])
                     <= SNAP_RADIUS_M + body + float(discs[:, 2].max())]  # fmt: skip
        n = int(round(SNAP_RADIUS_M / SNAP_STEP_M))
        grid_x, grid_y = np.meshgrid(np.arange(-n, n + 1) * SNAP_STEP_M, np.arange(-n, n + 1) * SNAP_STEP_M)
        off = np.column_stack([grid_x.ravel(), grid_y.ravel()])
        dist = np.hypot(off[:, 0], off[:, 1])
        order = np.lexsort((off[:, 0], off[:, 1], dist))  # nearest first, ties the same way every time
        order = order[dist[order] <= SNAP_RADIUS_M]
        candidates = np.round(p + off[order], _MM)
        for lo in range(0, len(candidates), 2048):  # nearest first: usually the first chunk holds it
            cand = candidates[lo : lo + 2048]
            r, k, inside = cell_of(cand)
            ok = inside & (up[r, k] == FREE)
            gaps = np.hypot(cand[:, None, 0] - near[None, :, 0], cand[:, None, 1] - near[None, :, 1]) - near[None, :, 2]
            ok &= gaps.min(axis=1) >= body
            if ok.any():
                i = int(np.argmax(ok))
                moved = (float(cand[i, 0]), float(cand[i, 1]))
                by = math.hypot(moved[0] - point[0], moved[1] - point[1])
                return moved, f"{part} moved {by:.2f} m to ({moved[0]:g}, {moved[1]:g}) to clear the walls' discs"
        raise scenes.SceneError(source, key, f"{list(xy)} is in a free cell, but no point of a free cell within"
                                f" {SNAP_RADIUS_M:g} m of it is {body:.2f} m (the airframe's radius) clear of the"
                                " walls' discs: the free space there is narrower than the airframe")  # fmt: skip

    return _Read(discs, what, read, place, detail=detail)
