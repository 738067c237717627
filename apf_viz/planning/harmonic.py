"""``harmonic``: a complete global reference, the direction of a harmonic potential of
the map (Connolly, Burns and Weiss 1990; Kim and Khosla 1992).

Laplace's equation on a grid of the obstacles the vehicle knows (the 5-point
Laplacian, :func:`apf_viz.planning.navigation.harmonic`), the inflated obstacles and
the world's edge held at 0, the goal at 1: the discrete field has no maximum but the
goal, so climbing it reaches the goal from every node joined to it. Only its gradient's
direction is flown (:func:`~apf_viz.planning.guides.map_pull`, with the modified
attraction's magnitude); the obstacles do not repel, and every force goes through the
governor. By default it senses the whole world at once (``sensing_range`` 1,000 m):
solved once; with a shorter range it is solved again as it senses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from apf_viz.planning import navigation as nav
from apf_viz.planning.guides import (
    ASCENT_LOG,
    Guidance,
    Guide,
    GuidedPlanner,
    MapSolver,
    Mode,
    NavMap,
    cached_route,
    no_room,
    shared_map,
)
from apf_viz.planning.planner import Member, PlannerParams, register
from apf_viz.planning.solver import APART_NODES


def _solve(grid: nav.NavGrid, goal: tuple[float, float], room: np.ndarray) -> np.ndarray:
    """:func:`apf_viz.planning.navigation.harmonic` as a map's solve (it has no use for the room)."""
    return nav.harmonic(grid, goal)


class HarmonicGuide(Guide):
    """``harmonic``: the harmonic potential of the sensed map, its direction always."""

    def __init__(self, bounds, obstacles: np.ndarray, goal, params: PlannerParams, body_radius: float,
                 solver: MapSolver | None = None):  # fmt: skip
        self.params = params
        self.goal = np.asarray(goal, dtype=float)
        self.map = NavMap(bounds, obstacles, goal, body_radius + params.nav_margin, params.nav_cell, _solve,
                        no_room, lineage="harmonic", solver=solver)  # fmt: skip
        self.mode = Mode(escaping=True)
        self.clock = 0.0
        """When its simulation began on the flight's clock, s (the app flies a flight in
        segments, one per edit; a guide's text that gives a time gives the flight's:
        ``escape``'s does, ``harmonic``'s gives none)."""
        self.last: tuple[np.ndarray, float] | None = None
        """The last pull, N, and potential, J, it gave."""

    def pull(self, xy: np.ndarray, velocity: np.ndarray, known: np.ndarray, t: float) -> tuple[np.ndarray, float]:
        """The force, N, along the field's direction, and the potential at ``xy``, J:
        ``-k_a d_l ln psi`` times 1 m, a navigation function (:func:`~apf_viz.planning.guides.map_pull`)."""
        self.map.update(known)
        return self.pull_by_map(ASCENT_LOG, xy, velocity)

    def connected(self, xy: np.ndarray) -> bool:
        """Is there a free path on the map from ``xy`` to the goal (``psi > 0`` there)?"""
        assert self.map.grid is not None
        grid = self.map.grid
        blocked = grid.blocked.copy()
        blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
        edged = nav.NavGrid(grid.x0, grid.y0, grid.cell, blocked)
        return nav.connected(edged, (float(xy[0]), float(xy[1])), (float(self.goal[0]), float(self.goal[1])))

    def guidance(self, xy: np.ndarray) -> Guidance:
        known = self.map.known_count
        solves = "once" if self.map.solves == 1 else f"{self.map.solves} times"
        text = f"climbing the harmonic field of {known} known obstacles (solved {solves})"
        force, potential = self.last if self.last is not None else (None, math.nan)
        return Guidance(force, potential, text, self.route(xy), None)

    def route(self, xy: np.ndarray) -> np.ndarray:
        """The route the field leads along from ``xy``, ``(K, 2)``, m (for drawing)."""
        if self.map.grid is None or self.map.field is None:
            return np.zeros((0, 2))
        return cached_route(self, self.map.field, self.map.grid, xy, self.map.solves, ascending=True)


def harmonic_surface(bounds, obstacles: np.ndarray, goal, params: PlannerParams, body_radius: float,
                     x: np.ndarray, y: np.ndarray) -> np.ndarray:  # fmt: skip
    """``harmonic``'s potential, J, at the points ``x``, ``y`` (m, any equal shapes):
    ``-k_a d_l ln psi`` of the harmonic field of ``obstacles`` (``(M, 3)``, those the
    vehicle knows), as :meth:`HarmonicGuide.pull` gives it but infinite where ``psi`` is
    0 (inside the inflated obstacles, on the world's edge, cut off from the goal)."""
    m = NavMap(bounds, np.asarray(obstacles, dtype=float).reshape(-1, 3), goal, body_radius + params.nav_margin,
             params.nav_cell, _solve, no_room)  # fmt: skip
    m.update(np.ones(len(m.obstacles), dtype=bool))
    assert m.grid is not None and m.field is not None
    psi = nav.sample_many(m.field, m.grid, x, y)
    with np.errstate(divide="ignore"):
        return -params.k_a * params.d_l * np.log(psi)


@dataclass(frozen=True)
class HarmonicPlanner(GuidedPlanner):
    """``harmonic`` (see the module): the attraction's field without repulsion, steered by
    the harmonic map of each vehicle."""

    repels: bool = False

    def guide(self, member: Member, solver: MapSolver | None) -> HarmonicGuide:
        m = member
        return HarmonicGuide(m.bounds, m.obstacles, m.goal, m.params, m.body_radius, solver)

    @property
    def arrows(self) -> bool:
        return False  # its map steers it: the field model's forces are not what it flies

    def map_potential(self, bounds, obstacles, goal, params, body_radius, x, y):
        return harmonic_surface(bounds, obstacles, goal, params, body_radius, x, y)

    def map_solves(self, bounds, obstacles, goal, params, body_radius):
        # A map past APART_NODES is the worker's to solve (stopped if it is obsolete).
        at = (float(goal[0]), float(goal[1]))
        return shared_map(
            bounds,
            obstacles,
            at,
            body_radius + params.nav_margin,
            params.nav_cell,
            _solve,
            no_room,
            most_nodes=APART_NODES,
        )


HARMONIC = register(HarmonicPlanner(
    "harmonic", "Harmonic potential of the map (Connolly et al. 1990)", (60, 60, 255),
    ("k_a", "d_l", "damping", "sensing_range", "nav_cell", "nav_margin", "brake", "stop_margin"),
    PlannerParams(sensing_range=1000.0), governed=True,
))  # fmt: skip
