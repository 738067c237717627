"""``apf-viz import``: Gazebo/SDF worlds and ROS map_server maps as scene files.

Every source here is written by the test itself (XML, PGM, PNG, YAML in ``tmp_path``),
and the obstacles imported are checked exactly (positions, radii) or, for covers, by
sampling: every point of a covered cell or footprint inside a disc, no point of a disc
further from the solid than the overhang bound.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import apf_here
from PIL import Image
from scipy import ndimage
from scipy.spatial import cKDTree

from apf_viz.worlds import cover, importer
from apf_viz.worlds import scene as sc

# --- Sources, written here ------------------------------------------------------------


def sdf_world(body: str, version: str = "1.6") -> str:
    return f"<?xml version='1.0'?>\n<sdf version='{version}'>\n  <world name='default'>\n{body}  </world>\n</sdf>\n"


def cylinder_model(name: str, pose: str, radius: float, *, link_pose: str = "", collision_pose: str = "",
                   length: float = 1.0, pose_attrs: str = "") -> str:  # fmt: skip
    """A model as Gazebo saves one: dynamic (no <static>), inertial, collision and visual."""
    lp = f"<pose frame=''>{link_pose}</pose>" if link_pose else ""
    cp = f"<pose>{collision_pose}</pose>" if collision_pose else ""
    geometry = f"<geometry><cylinder><radius>{radius}</radius><length>{length}</length></cylinder></geometry>"
    return (
        f"    <model name='{name}'>\n      <pose frame=''{pose_attrs}>{pose}</pose>\n"
        f"      <link name='link'>{lp}\n        <inertial><mass>1</mass></inertial>\n"
        f"        <collision name='collision'>{cp}{geometry}<max_contacts>10</max_contacts></collision>\n"
        # The visual repeats the geometry, bigger here: it must not be read.
        f"        <visual name='visual'><geometry><cylinder><radius>{radius * 3}</radius><length>1</length>"
        "</cylinder></geometry></visual>\n      </link>\n    </model>\n"
    )


def shape_model(name: str, pose: str, geometry: str) -> str:
    return (
        f"    <model name='{name}'><static>1</static><pose>{pose}</pose><link name='link'>"
        f"<collision name='c'><geometry>{geometry}</geometry></collision></link></model>\n"
    )


def barn_world(count: int = 300, seed: int = 0) -> tuple[str, list[tuple[float, float]]]:
    """A world like the BARN benchmark's (Perille et al. 2020): cylinders of radius
    0.075 m on a 0.15 m lattice, as dynamic models, a ground plane, a sun, and the
    ``<state>`` block a saved world carries (every model listed again)."""
    rng = np.random.default_rng(seed)
    cells = rng.choice(30 * 66, count, replace=False)
    xy = [(round(-4.425 + 0.15 * (c % 30), 6), round(0.075 + 0.15 * (c // 30), 6)) for c in cells]
    body = ("    <light name='sun' type='directional'><pose frame=''>0 0 10 0 -0 0</pose></light>\n"
            "    <model name='ground_plane'><static>1</static><link name='link'><collision name='collision'>"
            "<geometry><plane><normal>0 0 1</normal><size>100 100</size></plane></geometry></collision>"
            "</link></model>\n")  # fmt: skip
    body += "".join(cylinder_model(f"unit_cylinder_{i}", f"{x:.6f} {y:.6f} 0 0 0 0", 0.075)
                    for i, (x, y) in enumerate(xy))  # fmt: skip
    state = "".join(
        f"      <model name='unit_cylinder_{i}'><pose frame=''>{x:.6f} {y:.6f} 0 0 0 0</pose><scale>1 1 1</scale>"
        f"<link name='link'><pose frame=''>{x:.6f} {y:.6f} 0 0 0 0</pose><velocity>0 0 0 0 -0 0</velocity></link>"
        "</model>\n"
        for i, (x, y) in enumerate(xy)
    )
    body += f"    <state world_name='default'>\n      <sim_time>0 0</sim_time>\n{state}    </state>\n"
    return sdf_world(body), xy


def write_pgm(path: Path, img: np.ndarray) -> None:
    h, w = img.shape
    path.write_bytes(b"P5\n%d %d\n255\n" % (w, h) + img.astype(np.uint8).tobytes())


def write_map(tmp_path: Path, img: np.ndarray, *, name: str = "map", resolution: float = 0.5,
              origin: str = "[0.0, 0.0, 0.0]", extra: str = "", suffix: str = ".pgm") -> Path:  # fmt: skip
    image = tmp_path / f"{name}{suffix}"
    if suffix == ".pgm":
        write_pgm(image, img)
    else:
        Image.fromarray(img).save(image)
    yaml = tmp_path / f"{name}.yaml"
    yaml.write_text(f"image: {image.name}\nresolution: {resolution}\norigin: {origin}\n{extra}")
    return yaml


def office_map(size: int = 380, seed: int = 3) -> np.ndarray:
    """An office-like map image (row 0 at the top; 0 occupied, 254 free, 205 unknown):
    a building 300 cells square, exterior walls 4 cells thick, interior walls 2 to 4
    thick each way with a door 10 cells wide in every stretch between crossings, a
    pillar in each room, noise speckles, a few unknown patches, unknown outside."""
    rng = np.random.default_rng(seed)
    img = np.full((size, size), 205, np.uint8)
    lo, hi = 40, size - 40
    img[lo:hi, lo:hi] = 0
    img[lo + 4 : hi - 4, lo + 4 : hi - 4] = 254
    walls = [(78, 2), (118, 3), (160, 2), (200, 4), (240, 3), (282, 2)]
    for at, t in walls:
        img[at : at + t, lo + 4 : hi - 4] = 0
        img[lo + 4 : hi - 4, at : at + t] = 0
    edges, ends = [lo + 4] + [a + t for a, t in walls], [a for a, _ in walls] + [hi - 4]
    for at, t in walls:
        for a, b in zip(edges, ends, strict=True):
            mid = (a + b) // 2 - 5
            img[at : at + t, mid : mid + 10] = 254
            img[mid : mid + 10, at : at + t] = 254
    for a, b in zip(edges, ends, strict=True):
        for c, d in zip(edges, ends, strict=True):
            img[(a + b) // 2 - 1 : (a + b) // 2 + 2, (c + d) // 2 - 1 : (c + d) // 2 + 2] = 0
    img[hi - 4 : hi, 180:192] = 254
    free = np.argwhere(img == 254)
    for i, j in free[rng.choice(len(free), 40, replace=False)]:
        img[i, j] = 0
    for i, j in free[rng.choice(len(free), 6, replace=False)]:
        img[i : i + 3, j : j + 3] = 205
    return img


# --- Running the command ----------------------------------------------------------------


def run_import(capsys, source: Path, *args: str, out: Path | None = None) -> tuple[int, str, str, Path]:
    out = out or source.with_name("out.toml")
    code, stdout, stderr = apf_here(capsys, "import", str(source), "--out", str(out), *args)
    return code, stdout, stderr, out


def imported(capsys, source: Path, *args: str) -> tuple[np.ndarray, sc.Scene, str, str]:
    """Import ``source``; its obstacles ``(M, 3)``, the scene, stdout and stderr."""
    code, stdout, stderr, out = run_import(capsys, source, *args)
    assert code == 0, stderr
    scene = sc.load(out)
    return scene.obstacle_array(), scene, stdout, stderr


def inside_some(points: np.ndarray, discs: np.ndarray, slack: float = 1e-9) -> np.ndarray:
    """Which of ``points`` ``(K, 2)`` lie inside (or on) some disc of ``discs`` ``(M, 3)``."""
    out = np.zeros(len(points), bool)
    hits = cKDTree(points).query_ball_point(discs[:, :2], discs[:, 2] + slack)
    if len(hits):
        out[np.concatenate([np.asarray(h, dtype=np.int64) for h in hits])] = True
    return out


def rectangle_points(centre, length, width, angle, n: int = 25) -> np.ndarray:
    """Sample points of a rectangle, its edges and corners included."""
    u, v = np.meshgrid(np.linspace(-length / 2, length / 2, n), np.linspace(-width / 2, width / 2, n))
    c, s = math.cos(angle), math.sin(angle)
    return np.column_stack([centre[0] + c * u.ravel() - s * v.ravel(), centre[1] + s * u.ravel() + c * v.ravel()])


def circle_points(discs: np.ndarray, n: int = 64) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([
        (discs[:, None, 0] + discs[:, None, 2] * np.cos(a)).ravel(),
        (discs[:, None, 1] + discs[:, None, 2] * np.sin(a)).ravel(),
    ])  # fmt: skip


def rectangle_distance(points: np.ndarray, centre, length, width, angle) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    d = points - np.asarray(centre)
    u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return np.hypot(np.maximum(np.abs(u) - length / 2, 0), np.maximum(np.abs(v) - width / 2, 0))


def grid_uncovered(cells: np.ndarray, discs: np.ndarray, n: int = 5) -> np.ndarray:
    """The sample points (``n`` x ``n`` per cell, corners included) of ``cells`` ``(K, 2)``
    (row, column; cell units, row 0 at the bottom) that no disc contains."""
    t = np.linspace(0, 1, n)
    u, v = np.meshgrid(t, t)
    pts = (cells[:, None, ::-1] + np.column_stack([u.ravel(), v.ravel()])[None]).reshape(-1, 2)
    return pts[~inside_some(pts, discs, 1e-7)]


def grid_overhang(solid: np.ndarray, discs: np.ndarray) -> float:
    """The largest distance from a point of a disc (its circle and three rings inside)
    to the solid squares, cells (exact for each point: its 3 x 3 cells round it)."""
    h, w = solid.shape
    worst = 0.0
    for f in (1.0, 0.9, 0.75, 0.5):
        pts = circle_points(np.column_stack([discs[:, :2], f * discs[:, 2]]), 48)
        px, py = pts[:, 0], pts[:, 1]
        best = np.full(len(pts), np.inf)
        ci, cj = np.floor(py).astype(int), np.floor(px).astype(int)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                i, j = ci + di, cj + dj
                ok = (i >= 0) & (i < h) & (j >= 0) & (j < w)
                hit = np.zeros(len(pts), bool)
                hit[ok] = solid[i[ok], j[ok]]
                dx = np.maximum(np.maximum(j - px, px - j - 1), 0)
                d = np.hypot(dx, np.maximum(np.maximum(i - py, py - i - 1), 0))
                best = np.minimum(best, np.where(hit, d, np.inf))
        worst = max(worst, float(best.max()))
    return worst


# --- SDF worlds -------------------------------------------------------------------------


def test_cylinders_model_and_link_poses_compose_with_yaw_and_scale(tmp_path, capsys):
    world = tmp_path / "poses.world"
    world.write_text(sdf_world(
        cylinder_model("plain", "3 -1 0 0 0 0", 0.25)
        + cylinder_model("posed", "1 2 0.5 0 0 1.5707963267948966", 0.3, link_pose="1 0 0 0 0 0.3",
                         collision_pose="0.5 0 0 0 0 0")
    ))  # fmt: skip
    discs, scene, stdout, stderr = imported(capsys, world, "--start", "-3", "0", "--goal", "6", "4", "--scale", "2")
    # world <- model (yaw 90 deg at (1, 2)) <- link (1, 0; yaw 0.3) <- collision (0.5, 0)
    link = np.array([1.0, 2.0]) + np.array([0.0, 1.0])  # the model's yaw turns the link's x into y
    yaw = math.pi / 2 + 0.3
    posed = link + 0.5 * np.array([math.cos(yaw), math.sin(yaw)])
    expected = np.array([[3.0, -1.0, 0.25], [*posed, 0.3]]) * 2
    np.testing.assert_allclose(discs, expected, atol=1.5e-3)
    assert scene.start == (-6.0, 0.0) and scene.goal == (12.0, 8.0)
    assert scene.name == "poses" and "poses.world" in scene.description and "scaled by 2" in scene.description
    assert stdout.startswith(f"wrote {tmp_path / 'out.toml'}: 2 obstacles") and stderr == ""


def test_a_rotated_model_yaw_90_and_30_degrees(tmp_path, capsys):
    world = tmp_path / "turned.sdf"
    world.write_text(sdf_world(
        cylinder_model("ninety", "0 0 0 0 0 1.5707963267948966", 0.2, link_pose="2 0 0 0 0 0")
        + cylinder_model("thirty", "10 0 0 0 0 30", 0.2, link_pose="2 0 0 0 0 0", pose_attrs=" degrees='true'")
        + cylinder_model("quat", "0 10 0 0 0 0.25881904510252074 0.9659258262890683", 0.2,
                         link_pose="2 0 0 0 0 0", pose_attrs=" rotation_format='quat_xyzw'")
    ))  # fmt: skip
    discs, *_ = imported(capsys, world, "--start", "5", "-5", "--goal", "5", "5")
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(discs, [[0, 2, 0.2], [10 + 2 * c30, 2 * s30, 0.2], [2 * c30, 10 + 2 * s30, 0.2]],
                               atol=1.5e-3)  # fmt: skip


def test_nested_models_compose_and_the_old_gazebo_root_is_read(tmp_path, capsys):
    nested = tmp_path / "nested.sdf"
    nested.write_text(sdf_world(
        "    <model name='outer'><pose>10 0 0 0 0 1.5707963267948966</pose>\n"
        "      <model name='inner'><pose>2 0 0 0 0 0</pose><link name='link'><pose>1 0 0 0 0 0</pose>"
        "<collision name='c'><geometry><sphere><radius>0.5</radius></sphere></geometry></collision></link></model>\n"
        "      <include><uri>model://oak_tree</uri><pose>0 5 0 0 0 0</pose></include>\n    </model>\n"
    ))  # fmt: skip
    discs, _, _, stderr = imported(capsys, nested, "--start", "0", "0", "--goal", "0", "9")
    np.testing.assert_allclose(discs, [[10, 3, 0.5]], atol=1e-3)  # outer (yaw 90) <- inner (2, 0) <- link (1, 0)
    assert "skipped 1 include (oak_tree)" in stderr
    old = tmp_path / "old.world"
    old.write_text("<gazebo version='1.0'><world name='default'><model name='m'><origin pose='1 2 0 0 0 0'/>"
                   "<link name='l'><collision name='c'><geometry><sphere><radius>0.3</radius></sphere></geometry>"
                   "</collision></link></model></world></gazebo>")  # fmt: skip
    discs, *_ = imported(capsys, old, "--start", "5", "5", "--goal", "-5", "-5")
    assert discs.tolist() == [[1.0, 2.0, 0.3]]


def test_a_box_is_covered_with_a_bounded_overhang(tmp_path, capsys):
    # 4 m x 1 m, turned by 30 deg (its model) and 10 deg more (its own pose): every point
    # of its footprint is inside a disc, and no disc reaches more than 0.21 of a cell
    # (cells of at most 0.5 m) beyond it.
    world = tmp_path / "box.world"
    world.write_text(sdf_world(
        "    <model name='crate'><pose degrees='true'>2 3 0 0 0 30</pose><link name='link'>"
        "<collision name='c'><pose degrees='true'>0 0 0.5 0 0 10</pose><geometry><box><size>4 1 1</size></box>"
        "</geometry></collision></link></model>\n"
    ))  # fmt: skip
    discs, *_ = imported(capsys, world, "--start", "-5", "-5", "--goal", "9", "9")
    angle = math.radians(40)
    assert inside_some(rectangle_points((2, 3), 4, 1, angle, 41), discs, 1e-9).all()
    reach = rectangle_distance(circle_points(discs), (2, 3), 4, 1, angle).max()
    assert reach <= 0.5 * (math.sqrt(2) - 1) / 2 + 2e-3  # the cells are 0.5 m squares
    assert len(discs) == 2 * 8 + 2 * 2 - 4  # the border of 8 x 2 cells: nothing inside


def test_a_large_box_is_filled_and_tilted_shapes_cover_their_footprints(tmp_path, capsys):
    world = tmp_path / "shapes.world"
    world.write_text(sdf_world(
        shape_model("slab", "0 0 0 0 0 0", "<box><size>6 4 1</size></box>")
        # A cylinder lying along y (rolled 90 deg about x), a capsule lying along x, a sphere.
        + shape_model("log", "10 0 0.2 1.5707963267948966 0 0",
                      "<cylinder><radius>0.2</radius><length>2</length></cylinder>")
        + shape_model("pill", "0 10 0.2 0 1.5707963267948966 0",
                      "<capsule><radius>0.3</radius><length>1</length></capsule>")
        + shape_model("ball", "10 10 1 0 0 0", "<sphere><radius>0.4</radius></sphere>")
        + shape_model("plank", "20 0 0 0 0 0", "<box><size>1 0.6 0.1</size></box>")
    ))  # fmt: skip
    discs, scene, _, stderr = imported(capsys, world, "--start", "5", "-5", "--goal", "5", "15")
    plank = discs[np.abs(discs[:, 0] - 20) < 1]
    assert inside_some(rectangle_points((20, 0), 1, 0.6, 0, 41), plank).all()
    # 2 x 2 cells of 0.5 x 0.3 m would reach 0.14 m beyond it; 3 x 2 of 0.33 x 0.3 reach 0.05 m
    assert rectangle_distance(circle_points(plank), (20, 0), 1, 0.6, 0).max() <= 0.24 * 0.5 + 2e-3
    assert len(plank) == 3 * 2
    assert inside_some(rectangle_points((0, 0), 6, 4, 0, 61), discs).all()  # the interior too: filled
    assert rectangle_distance(circle_points(discs), (0, 0), 6, 4, 0)[: 64 * 36].max() < 0.11
    assert inside_some(rectangle_points((10, 0), 0.4, 2, 0, 21), discs).all()
    ends = circle_points(np.array([[-0.5, 10, 0.3], [0.5, 10, 0.3]]))
    cap = np.vstack([rectangle_points((0, 10), 1, 0.6, 0, 21), ends])
    assert inside_some(cap, discs, 1e-6).all()
    assert [10, 10, 0.4] in discs.tolist()
    assert "a box, a cylinder, a capsule, a sphere" not in scene.description  # counted, not listed
    assert "2 boxes, 1 cylinder, 1 capsule, 1 sphere as" in scene.description and stderr == ""


def test_a_saved_worlds_state_block_counts_each_obstacle_once(tmp_path, capsys):
    text, xy = barn_world(count=25, seed=4)
    world = tmp_path / "world_0.world"
    world.write_text(text)
    discs, scene, stdout, stderr = imported(capsys, world, "--scale", "5", "--start", "-2.25", "-3",
                                            "--goal", "-2.25", "13")  # fmt: skip
    expected = np.array([[5 * x, 5 * y, 0.375] for x, y in xy])
    np.testing.assert_allclose(discs, expected, atol=1e-6)
    assert stderr.splitlines() == ["apf-viz: warning: world_0.world: skipped 1 plane; read 25 cylinders as 25 discs"]
    assert "25 obstacles" in stdout


def test_includes_meshes_planes_are_skipped_and_counted_in_one_warning_line(tmp_path, capsys):
    world = tmp_path / "mixed.world"
    world.write_text(sdf_world(
        "    <include><uri>model://ground_plane</uri></include>\n"
        "    <include><uri>model://sun</uri></include>\n"
        + shape_model("floor", "0 0 0 0 0 0", "<plane><normal>0 0 1</normal><size>50 50</size></plane>")
        + shape_model("statue", "3 3 0 0 0 0", "<mesh><uri>model://statue/meshes/statue.dae</uri></mesh>")
        + shape_model("hills", "0 0 0 0 0 0", "<heightmap><uri>file://h.png</uri></heightmap>")
        + "    <model name='elsewhere'><link name='link'><pose relative_to='floor'>1 1 0 0 0 0</pose>"
          "<collision name='c'><geometry><sphere><radius>1</radius></sphere></geometry></collision></link></model>\n"
        + cylinder_model("post", "5 5 0 0 0 0", 0.5)
        + "    <light name='lamp' type='point'><pose>0 0 3 0 0 0</pose></light>\n"
    ))  # fmt: skip
    discs, scene, _, stderr = imported(capsys, world, "--start", "0", "0", "--goal", "9", "9")
    assert discs.tolist() == [[5.0, 5.0, 0.5]]
    assert stderr.splitlines() == [
        "apf-viz: warning: mixed.world: skipped 2 includes (ground_plane, sun), 1 plane, 1 mesh, 1 heightmap,"
        " 1 element posed relative to another frame; read 1 cylinder as 1 disc"
    ]
    assert "Skipped: 2 includes (ground_plane, sun), 1 plane" in scene.description


def test_coincident_models_are_merged_and_said_so(tmp_path, capsys):
    world = tmp_path / "twice.world"
    world.write_text(sdf_world(cylinder_model("a", "1 1 0 0 0 0", 0.2) + cylinder_model("b", "1 1 2 0 0 0", 0.3)))
    discs, _, _, stderr = imported(capsys, world, "--start", "-3", "0", "--goal", "5", "0")
    assert discs.tolist() == [[1.0, 1.0, 0.3]]
    assert "merged 1 coincident disc into the larger at the same centre" in stderr and len(stderr.splitlines()) == 1


# --- ROS map_server maps --------------------------------------------------------------


def one_cell_map(value: int = 0, background: int = 254) -> np.ndarray:
    img = np.full((10, 20), background, np.uint8)
    img[2, 3] = value  # row 2 from the TOP, column 3
    return img


def test_a_pgm_map_row_zero_is_the_top_and_origin_the_lower_left_corner(tmp_path, capsys):
    keys = "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\nfoo: ignored\n"
    yaml = write_map(tmp_path, one_cell_map(), origin="[1.0, 2.0, 0.0]", extra=keys)
    discs, scene, stdout, stderr = imported(capsys, yaml, "--start", "3", "3", "--goal", "9", "6")
    # x = 1 + (3 + 0.5) 0.5, y = 2 + (10 - 1 - 2 + 0.5) 0.5; a lone cell's circumscribed disc
    assert discs.tolist() == [[2.75, 5.75, math.ceil(0.5 / math.sqrt(2) * 1000) / 1000]]
    assert "1 occupied and 0 unknown cells as 1 disc" in scene.description and stderr == ""


def test_a_negated_map_reads_the_same(tmp_path, capsys):
    plain = write_map(tmp_path, one_cell_map(), name="plain")
    negated = write_map(tmp_path, 255 - one_cell_map(), name="negated", extra="negate: 1\n")
    a, *_ = imported(capsys, plain, "--start", "1", "1", "--goal", "8", "4")
    b, *_ = imported(capsys, negated, "--start", "1", "1", "--goal", "8", "4")
    assert a.tolist() == b.tolist() and len(a) == 1


def test_png_maps_rgb_and_rgba_with_transparent_cells(tmp_path, capsys):
    rgb = np.full((10, 20, 3), 255, np.uint8)
    rgb[2, 3] = (10, 0, 20)  # dark: occupied (mean 10)
    rgb_yaml = write_map(tmp_path, rgb, name="rgb", suffix=".png")
    a, *_ = imported(capsys, rgb_yaml, "--start", "1", "1", "--goal", "8", "4")
    rgba = np.full((10, 20, 4), 255, np.uint8)
    rgba[2, 3] = (0, 0, 0, 255)
    rgba[7, 15, 3] = 0  # white but fully transparent: unknown, an obstacle
    yaml = write_map(tmp_path, rgba, name="rgba", suffix=".png")
    b, scene, *_ = imported(capsys, yaml, "--start", "1", "1", "--goal", "8", "4")
    assert a.tolist() == [[1.75, 3.75, 0.354]]
    assert sorted(b.tolist()) == [[1.75, 3.75, 0.354], [7.75, 1.25, 0.354]]
    assert "1 occupied and 1 unknown cells" in scene.description
    refused = tmp_path / "refused.toml"
    code, _, stderr, out = run_import(capsys, yaml, "--start", "7.9", "1.1", "--goal", "8", "4", out=refused)
    assert code == 2 and "unknown cell" in stderr and not out.exists()


def test_unknown_cells_become_obstacles_and_a_start_in_one_is_refused(tmp_path, capsys):
    img = np.full((20, 20), 254, np.uint8)
    img[:, :4] = 205  # map_server's grey: occ = 50/255 = 0.196, above free_thresh 0.196
    img[10, 12] = 0
    yaml = write_map(tmp_path, img, resolution=0.25)
    discs, scene, *_ = imported(capsys, yaml, "--start", "2", "0.5", "--goal", "4.5", "4.5")
    solid = (img != 254)[::-1]
    boundary = cover.boundary_cells(solid)
    assert len(grid_uncovered(np.argwhere(boundary), np.column_stack([discs[:, :2] / 0.25, discs[:, 2] / 0.25]))) == 0
    assert "1 occupied and 80 unknown cells" in scene.description
    assert "Unknown cells are obstacles" in scene.description
    refused = tmp_path / "refused.toml"
    code, _, stderr, out = run_import(capsys, yaml, "--start", "0.5", "2", "--goal", "4.5", "4.5", out=refused)
    assert code == 2 and len(stderr.splitlines()) == 1 and not out.exists()
    assert stderr.startswith("apf-viz: error: ") and "--start: [0.5, 2.0] is in an unknown cell" in stderr


def test_map_origin_with_yaw_and_scale(tmp_path, capsys):
    # Turned a quarter turn about the origin (1, 2): the map's x is the scene's y.
    yaml = write_map(tmp_path, one_cell_map(), origin=f"[1.0, 2.0, {math.pi / 2!r}]")
    discs, scene, *_ = imported(capsys, yaml, "--start", "0", "3", "--goal", "-2", "10", "--scale", "2")
    local = np.array([3.5 * 0.5, 7.5 * 0.5])
    expected = 2 * (np.array([1.0, 2.0]) + np.array([-local[1], local[0]]))
    np.testing.assert_allclose(discs[:, :2], [expected], atol=1e-3)
    assert discs[0, 2] == pytest.approx(2 * 0.5 / math.sqrt(2), abs=2e-3)
    assert scene.start == (0.0, 6.0) and scene.goal == (-4.0, 20.0)
    code, _, stderr, _ = run_import(capsys, yaml, "--start", "5", "3", "--goal", "-2", "10")  # x > 1: below the map
    assert code == 2 and "outside the map" in stderr


@pytest.mark.parametrize(
    ("pixel", "mode", "negate", "expected"),
    [
        (0, "trinary", 0, importer.OCCUPIED),
        (254, "trinary", 0, importer.FREE),
        (205, "trinary", 0, importer.UNKNOWN),  # occ 0.19608: not below free_thresh 0.196
        (206, "trinary", 0, importer.FREE),
        (89, "trinary", 0, importer.OCCUPIED),  # occ 0.651
        (90, "trinary", 0, importer.UNKNOWN),  # occ 0.647
        (150, "scale", 0, importer.UNKNOWN),
        (254, "trinary", 1, importer.OCCUPIED),
        (100, "raw", 0, importer.OCCUPIED),
        (0, "raw", 0, importer.FREE),
        (40, "raw", 0, importer.UNKNOWN),
        (101, "raw", 0, importer.UNKNOWN),
    ],
)
def test_cells_are_classified_as_map_server_does(pixel, mode, negate, expected):
    spec = importer.MapSpec(Path("m.pgm"), 0.05, (0.0, 0.0, 0.0), bool(negate), 0.65, 0.196, mode)
    assert importer.classify(np.array([[pixel]], np.uint8), spec)[0, 0] == expected


def test_a_start_too_near_a_wall_is_moved_and_a_too_narrow_gap_refused(tmp_path, capsys):
    img = np.full((40, 40), 254, np.uint8)
    img[:, 20] = 0  # a wall one cell (0.1 m) thick at x = 2.0 .. 2.1
    img[5:35, 30:34] = 0
    img[5:35, 35:39] = 0  # a slot one cell wide between two blocks at x = 3.4 .. 3.5
    yaml = write_map(tmp_path, img, resolution=0.1)
    discs, scene, _, stderr = imported(capsys, yaml, "--start", "1.8", "2", "--goal", "1", "3.5")
    gap = math.hypot(scene.start[0] - 2.0, 0) - 0  # the wall's face is at x = 2.0
    assert scene.start[1] == 2.0 and scene.start[0] < 1.8 and gap > 0.48
    assert np.min(np.hypot(discs[:, 0] - scene.start[0], discs[:, 1] - scene.start[1]) - discs[:, 2]) >= 0.48
    (line,) = stderr.splitlines()
    assert line.startswith("apf-viz: warning: map.yaml: start moved 0.") and "to clear the walls' discs" in line
    code, _, stderr, out = run_import(capsys, yaml, "--start", "3.45", "2", "--goal", "1", "3.5")
    assert code == 2 and "narrower than the airframe" in stderr and len(stderr.splitlines()) == 1


# --- The cover's guarantees, on an office-like map ---------------------------------------


def leaks(solid: np.ndarray, hollow: np.ndarray, discs: np.ndarray, fine: int = 4, pad: int = 2) -> bool:
    """Does free space (the free cells, and the outside of the grid) reach a ``hollow``
    cell without entering a disc? On a raster of ``fine`` points per cell, ``pad``
    cells of outside round the grid."""
    h, w = solid.shape
    blocked = np.zeros(((h + 2 * pad) * fine, (w + 2 * pad) * fine), bool)
    for x, y, r in discs + [pad, pad, 0]:
        i0, i1 = max(int((y - r) * fine), 0), min(int((y + r) * fine) + 1, blocked.shape[0])
        j0, j1 = max(int((x - r) * fine), 0), min(int((x + r) * fine) + 1, blocked.shape[1])
        yy, xx = np.mgrid[i0:i1, j0:j1]
        blocked[i0:i1, j0:j1] |= np.hypot((xx + 0.5) / fine - x, (yy + 0.5) / fine - y) <= r
    cells = np.ones((fine, fine), bool)
    free = np.kron(np.pad(~solid, pad, constant_values=True), cells) & ~blocked
    labels, _ = ndimage.label(~blocked)
    reached = np.isin(labels, np.unique(labels[free]))
    return bool((reached & np.kron(np.pad(hollow, pad), cells)).any())


@pytest.fixture(scope="module")
def office():
    img = office_map()
    solid = (img != 254)[::-1]
    t = time.perf_counter()
    grid = cover.cover_grid(solid)
    return img, solid, grid, time.perf_counter() - t


def test_the_office_cover_is_watertight_bounded_hollow_and_deterministic(office):
    img, solid, grid, seconds = office
    assert (img == 0).sum() == 12_017 and (img == 205).sum() == 54_454
    discs = np.column_stack([grid.centres, grid.radii])
    # (1) every boundary cell's square, corners included, inside a disc
    assert len(grid_uncovered(np.argwhere(grid.boundary), discs)) == 0
    # (2) no point of a disc more than 0.35 cell from the solid squares; no free centre inside
    worst = grid_overhang(solid, discs)
    assert worst <= grid.overhang + 1e-9 <= cover.OVERHANG_CELLS
    free = cKDTree(np.argwhere(~solid)[:, ::-1] + 0.5)
    assert sum(len(hit) for hit in free.query_ball_point(discs[:, :2], discs[:, 2])) == 0
    # (3) hollow: the deep cells need no disc, and nothing reaches them from free space
    hollow = solid & ~grid.boundary
    assert hollow.sum() > 40_000 and len(discs) <= 6_000
    assert not leaks(solid, hollow, discs)
    assert leaks(solid, hollow, np.delete(discs, np.argmax(discs[:, 2]), axis=0))  # the check can fail
    # (4) the same grid, the same discs
    again = cover.cover_grid(solid.copy())
    assert np.array_equal(again.centres, grid.centres) and np.array_equal(again.radii, grid.radii)
    assert seconds < 3.0  # about 0.2 s on an idle machine


def test_the_office_map_imports_within_the_limits(tmp_path, capsys):
    yaml = write_map(tmp_path, office_map(), name="office", resolution=0.1, origin="[-10.0, -5.0, 0.0]")
    t = time.perf_counter()
    discs, scene, stdout, stderr = imported(capsys, yaml, "--scale", "2.5", "--start", "0", "0", "--goal", "5", "20")
    seconds = time.perf_counter() - t
    assert 2_000 < len(discs) <= 6_000 and (tmp_path / "out.toml").stat().st_size < sc.MAX_FILE_BYTES
    assert stdout.startswith(f"wrote {tmp_path / 'out.toml'}: {len(discs):,} obstacles, bounds [")
    assert "12,017 occupied and 54,454 unknown cells" in stdout
    assert scene.params("sim").t_max == importer.flight_time(scene.bounds)
    assert len(stderr.splitlines()) <= 1 and seconds < 5.0


def test_flight_time_rule():
    assert importer.flight_time((0, 10, 0, 10)) == 240.0
    assert importer.flight_time((0, 100, 0, 50)) == 600.0
    assert importer.flight_time((0, 1000, 0, 1000)) == 3600.0


# --- Bad input: one line, exit 2, nothing written ---------------------------------------


def _bad_world(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "bad.world"
    p.write_text("<sdf version='1.6'><world name='w'><model name='a'></world></sdf>")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _bad_yaml(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "bad.yaml"
    p.write_text("image: map.pgm\nresolution: [0.05\norigin: [0, 0, 0]\n")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _missing_key(tmp_path: Path) -> tuple[Path, list[str]]:
    write_pgm(tmp_path / "map.pgm", np.full((10, 10), 254, np.uint8))
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\norigin: [0, 0, 0]\n")
    return p, ["--start", "1", "1", "--goal", "2", "2"]


def _bad_value(tmp_path: Path) -> tuple[Path, list[str]]:
    p = write_map(tmp_path, np.full((10, 10), 254, np.uint8), extra="mode: fancy\n")
    return p, ["--start", "1", "1", "--goal", "2", "2"]


def _missing_image(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "map.yaml"
    p.write_text("image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _garbage_image(tmp_path: Path) -> tuple[Path, list[str]]:
    (tmp_path / "map.pgm").write_bytes(bytes(range(256)) * 8)
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _huge_header(tmp_path: Path) -> tuple[Path, list[str]]:
    (tmp_path / "map.pgm").write_bytes(b"P5\n4001 10\n255\n")  # no pixels: refused before decoding
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _huge_world(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "huge.world"
    with open(p, "wb") as f:
        f.truncate(16 * 2**20 + 1)  # sparse: refused by its size, never read
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _huge_image(tmp_path: Path) -> tuple[Path, list[str]]:
    with open(tmp_path / "map.pgm", "wb") as f:
        f.truncate(16 * 2**20 + 1)
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    return p, ["--start", "0", "0", "--goal", "1", "1"]


def _start_inside(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "w.world"
    p.write_text(sdf_world(cylinder_model("pillar", "2 2 0 0 0 0", 0.5)))
    return p, ["--start", "2.1", "2", "--goal", "8", "8"]


def _no_start(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "w.world"
    p.write_text(sdf_world(cylinder_model("pillar", "2 2 0 0 0 0", 0.5)))
    return p, ["--goal", "8", "8"]


def _no_goal_map(tmp_path: Path) -> tuple[Path, list[str]]:
    return write_map(tmp_path, np.full((10, 10), 254, np.uint8)), ["--start", "1", "1"]


def _unknown_suffix(tmp_path: Path) -> tuple[Path, list[str]]:
    p = tmp_path / "w.txt"
    p.write_text("hello")
    return p, ["--start", "1", "1", "--goal", "2", "2"]


def _too_many(tmp_path: Path) -> tuple[Path, list[str]]:
    # Speckles two cells apart: more separate pieces than a scene may hold obstacles,
    # refused before the cover is computed.
    side = 2 * int(math.ceil(math.sqrt(sc.MAX_OBSTACLES + 1))) + 2
    img = np.full((side, side), 254, np.uint8)
    img[1::2, 1::2] = 0
    return write_map(tmp_path, img, resolution=1.0), ["--start", "0.5", "0.5", "--goal", "0.5", "5.5"]


def _too_many_discs(tmp_path: Path) -> tuple[Path, list[str]]:
    # Walls 1 cell thick, a disc per cell: one piece each, but more discs than a scene may hold.
    rows = int(math.ceil((sc.MAX_OBSTACLES + 1) / 200)) + 1
    img = np.full((2 * rows + 1, 202), 254, np.uint8)
    img[1::2, 1:201] = 0
    return write_map(tmp_path, img, resolution=1.0), ["--start", "0.5", "0.5", "--goal", "201.5", "0.5"]


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (_bad_world, "bad.world: not well-formed XML: mismatched tag: line 1"),
        (_bad_yaml, "bad.yaml: not valid YAML:"),
        (_missing_key, "map.yaml: resolution: missing"),
        (_bad_value, "map.yaml: mode: must be trinary, scale or raw, got 'fancy'"),
        (_missing_image, "map.yaml: image: "),
        (_garbage_image, "map.yaml: image: "),
        (_huge_header, "4,001 x 10 cells, more than the 4,000 x 4,000 read"),
        (_huge_world, "huge.world: 16,777,217 bytes, more than the 16,777,216 (16 MiB) read"),
        (_huge_image, "map.yaml: image: "),
        (_start_inside, "w.world: --start: [2.1, 2.0] is inside model 'pillar'"),
        (_no_start, "--start: missing: an SDF world names no start or goal"),
        (_no_goal_map, "--goal: missing: a map names no start or goal"),
        (_unknown_suffix, "w.txt: unknown format '.txt'"),
        (_too_many, "separate pieces, each needing a disc of its own: more than the"),
        (_too_many_discs, "obstacles, more than the"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, make, says):
    source, args = make(tmp_path)
    out = tmp_path / "scene.toml"
    code, stdout, stderr, _ = run_import(capsys, source, *args, out=out)
    assert code == 2 and stdout == ""
    (line,) = stderr.splitlines()
    assert line.startswith("apf-viz: error: ") and says in line, line
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".scene.toml")] == []
    if make is _missing_image:
        assert "no such file" in line.lower() or "No such file" in line
    if make is _huge_image:
        assert "more than the 16,777,216 (16 MiB) read" in line


def test_a_refused_import_leaves_an_existing_file_as_it_was(tmp_path, capsys):
    source, args = _start_inside(tmp_path)
    out = tmp_path / "scene.toml"
    out.write_text("kept")
    code, *_ = run_import(capsys, source, *args, out=out)
    assert code == 2 and out.read_text() == "kept"
    code, _, stderr, _ = run_import(capsys, source, "--start", "0", "0", "--goal", "8", "8", out=tmp_path / "x.csv")
    assert code == 2 and "--out" in stderr and "unknown format" in stderr


# --- Imported scenes fly; a BARN-sized world is quick -------------------------------------


def test_imported_scenes_run_with_the_harmonic_planner(tmp_path, capsys):
    text, _ = barn_world(count=40, seed=1)
    world = tmp_path / "world_1.world"
    world.write_text(text)
    img = np.full((60, 60), 205, np.uint8)
    img[5:55, 5:55] = 254
    img[25:27, 5:40] = 0
    map_yaml = write_map(tmp_path, img, name="room", resolution=0.2)
    for source, args in ((world, ["--scale", "5", "--start", "-2.25", "-3", "--goal", "-2.25", "13"]),
                         (map_yaml, ["--start", "2", "2", "--goal", "9", "9"])):  # fmt: skip
        code, _, stderr, out = run_import(capsys, source, *args, out=tmp_path / f"{source.stem}.toml")
        assert code == 0, stderr
        code, stdout, stderr = apf_here(capsys, "run", str(out), "--planner", "harmonic", "--set", "sim.t_max=5")
        assert code == 0, stderr
        assert "harmonic" in stdout


def test_a_300_cylinder_world_imports_quickly(tmp_path, capsys):
    text, xy = barn_world(count=300)
    world = tmp_path / "world_0.world"
    world.write_text(text)
    t = time.perf_counter()
    discs, scene, stdout, _ = imported(capsys, world, "--scale", "5", "--start", "-2.25", "-3",
                                       "--goal", "-2.25", "13", "--name", "BARN world 0 x5")  # fmt: skip
    seconds = time.perf_counter() - t
    assert len(discs) == 300 and scene.name == "BARN world 0 x5"
    assert "300 obstacles" in stdout and seconds < 2.0  # about 0.1 s
