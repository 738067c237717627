"""The dense families (enclosure, maze, forest): the same scene for the same seed, scenes
the loader takes, their obstacle counts, the narrowest passage each claims, and a way
through for the airframe (the solvability check) in nearly every seed."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from apf_viz.studies import families as fams
from apf_viz.studies import solvability as sv
from apf_viz.worlds import scene as sc

DENSE = ("enclosure", "maze", "forest")
SEEDS = range(20)
COUNTS = {"enclosure": (150, 400), "maze": (100, 1500), "forest": (200, 400)}
"""Obstacles a scene of each family holds with the default keys."""

_cache: dict[tuple[str, int], sc.Scene] = {}


def scene(name: str, seed: int) -> sc.Scene:
    if (name, seed) not in _cache:
        _cache[(name, seed)] = fams.generate(fams.parse_spec(name), seed)
    return _cache[(name, seed)]


def drawn(s: sc.Scene) -> dict[str, float]:
    """The keys' values a generated scene's description states (as used)."""
    keys = s.description.split(": ", 1)[1].rstrip(".")
    return {k: float(v) for k, v in (item.split("=") for item in keys.split(", "))}


def surfaces(s: sc.Scene) -> np.ndarray:
    """Gaps between every pair of obstacles' surfaces, m (``inf`` on the diagonal)."""
    o = s.obstacle_array()
    gaps = np.hypot(*(o[:, None, :2] - o[None, :, :2]).transpose(2, 0, 1)) - o[:, None, 2] - o[None, :, 2]
    np.fill_diagonal(gaps, np.inf)
    return gaps


def nearest_surface(s: sc.Scene, p: tuple[float, float]) -> float:
    o = s.obstacle_array()
    return float((np.hypot(o[:, 0] - p[0], o[:, 1] - p[1]) - o[:, 2]).min())


@pytest.mark.parametrize("name", DENSE)
def test_a_dense_family_is_the_same_for_the_same_seed_and_loads(name):
    assert fams.generate(fams.parse_spec(name), 3) == scene(name, 3)
    assert scene(name, 3) != scene(name, 4)
    assert fams.load_scene(f"{name}-s0003") == scene(name, 3)
    assert name in fams.FAMILIES and name in fams.DEFAULT_FAMILIES
    low, high = COUNTS[name]
    for seed in SEEDS:
        s = scene(name, seed)
        if seed < 4:  # the scene file's checks: clear start and goal, no coincident discs
            assert sc.loads(sc.dumps(s)) == s
        assert low <= len(s.obstacles) <= high, (seed, len(s.obstacles))
        xmin, xmax, ymin, ymax = s.bounds
        o = s.obstacle_array()
        assert (o[:, 0] - o[:, 2] >= xmin).all() and (o[:, 0] + o[:, 2] <= xmax).all()
        assert (o[:, 1] - o[:, 2] >= ymin).all() and (o[:, 1] + o[:, 2] <= ymax).all()
        assert nearest_surface(s, s.start) >= 0.98 and nearest_surface(s, s.goal) >= 0.98


@pytest.mark.parametrize("name", DENSE)
def test_nearly_every_seed_has_a_way_through_for_the_airframe(name):
    solvable = sum(sv.check(scene(name, seed)).solvable for seed in SEEDS)
    assert solvable >= 18, f"{name}: {solvable} of {len(SEEDS)} solvable"


def test_the_forest_keeps_its_trunks_spacing_apart_and_clear_of_the_ends():
    for seed in SEEDS:
        s = scene("forest", seed)
        k = drawn(s)
        assert len(s.obstacles) == k["count"]
        assert surfaces(s).min() >= k["spacing"] - 1e-9  # tested as stored, to the millimetre
        assert 1.96 <= k["spacing"] <= 3.96
        assert min(nearest_surface(s, s.start), nearest_surface(s, s.goal)) >= k["keep_clear"] - 1e-9
        radii = s.obstacle_array()[:, 2]
        assert radii.min() >= 0.25 and radii.max() <= 0.6
    assert scene("forest", 0).bounds == fams.FOREST_BOUNDS


def test_the_forest_holds_fewer_trunks_only_when_no_more_fit():
    crowded = fams.generate(fams.parse_spec("forest:count=1500,spacing=3.96"), 0)
    assert 300 < len(crowded.obstacles) < 1500
    assert surfaces(crowded).min() >= 3.96 - 1e-9


def test_a_maze_corridor_is_its_narrowest_passage():
    for seed in range(6):
        s = scene("maze", seed)
        k = drawn(s)
        corridor = k["cell"] - 2 * k["radius"]
        assert 1.96 - 1e-9 <= corridor <= 3.96 + 1e-9
        assert nearest_surface(s, s.start) >= corridor / 2 - 2e-3  # the corner cell's centre
        # The walls have no gap: a vehicle a little wider than a corridor finds no way;
        # one a little narrower does.
        room = corridor / 2 - 0.48
        assert not sv.check(s, margin=room + 0.05).solvable
        assert sv.check(s, margin=room - 0.2).solvable
        assert k["rows"] * k["cell"] + 6 == pytest.approx(s.bounds[3], abs=2e-3)
        # Along each grid line, the next disc is within 2 radius (the wall goes on) or a
        # whole cell away (an opening, as wide as a corridor).
        o = s.obstacle_array()
        for axis in (0, 1):
            for line in np.unique(o[:, axis]):
                on = np.sort(o[np.abs(o[:, axis] - line) < 1e-6, 1 - axis])
                steps = np.diff(on)
                assert ((steps <= 2 * k["radius"] + 1e-3) | (steps >= k["cell"] - 2e-3)).all()


def test_a_maze_cell_is_made_to_keep_its_corridors_passable():
    for text, cell in [("maze:cell=20,radius=0.5", 4.96), ("maze:cell=1,radius=0.5", 2.96)]:
        s = fams.generate(fams.parse_spec(text), 1)
        assert drawn(s)["cell"] == pytest.approx(cell)
        assert sc.loads(sc.dumps(s)) == s


def test_a_perfect_maze_has_one_route_and_loops_add_others():
    rng = np.random.default_rng(5)
    across, along = fams._maze_walls(rng, 7, 8, 0.0)
    cells, walls = 7 * 8, int(across.sum() + along.sum())
    edges = 2 * 7 * 8 + 7 + 8  # every wall of a 7 x 8 grid
    assert edges - walls == cells - 1  # a spanning tree: one route between any two cells
    assert across[[0, -1]].all() and along[:, [0, -1]].all()  # the outer wall
    looped = fams._maze_walls(np.random.default_rng(5), 7, 8, 0.3)
    assert int(looped[0].sum() + looped[1].sum()) < walls


def test_the_enclosure_route_is_carved_where_the_field_has_none():
    kernel = fams._kernel(0.75)
    assert kernel == 3 and 1.96 <= kernel * 0.75 <= 3.96
    carved = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        filled, route = fams._enclosure_cells(rng, {"cell": 0.75, "fill": 0.45, "smooth": 3})
        assert filled[:, [0, -1]].all()  # the side walls
        if not route:
            continue
        carved += 1
        rows = [i for i, _ in route]
        assert rows[0] < 0 and rows[-1] >= fams._GRID  # from before the field to beyond it
        for (i, j), (a, b) in zip(route[:-1], route[1:], strict=True):
            assert abs(i - a) + abs(j - b) == 1
        for i, j in route:
            block = filled[max(0, i - 1) : max(0, i + 2), j - 1 : j + 2]
            assert not block.any() and 2 <= j <= fams._GRID - 3
    assert carved >= 6  # a field this full seldom has a way through of its own
    s = fams.generate(fams.parse_spec("enclosure:fill=0.45"), 2)
    assert sv.check(s).solvable


def test_the_enclosure_leaves_one_way_out_of_its_chamber_and_not_a_roomy_one():
    for seed in range(5):
        s = scene("enclosure", seed)
        assert nearest_surface(s, s.start) >= 4.5 - 1e-9
        assert s.goal[1] - s.start[1] == pytest.approx(50.0, abs=2e-3)
        assert not sv.check(s, margin=1.5).solvable  # no route with more than 1.5 m each side
        # A row of touching discs across the field's face closes the only way out.
        front = 0.75 * (fams._EDGE + fams._CHAMBER + 1)
        face = tuple(sc.Obstacle(round(0.75 * (fams._EDGE + j + 0.5), 3), front - 0.375, 0.375)
                     for j in range(1, fams._GRID - 1))  # fmt: skip
        closed = sc.Scene(**{**s.__dict__, "obstacles": s.obstacles + face})
        assert not sv.check(closed).solvable


def test_the_existing_families_keep_the_common_world():
    for name in ("clutter", "pair", "row", "cup", "wall", "corridor", "zigzag"):
        assert fams.generate(fams.parse_spec(name), 0).bounds == fams.BOUNDS
    assert re.search(r"^enclosure: .*\(cell=0\.75, fill=", fams.describe(), re.MULTILINE)
    assert math.isclose(fams.NARROWEST_M, 1.96) and math.isclose(fams.WIDEST_M, 3.96)
