"""The flip study: does the controller hold its tilt limit whatever the planner asks?

Random valid flights, seeded: a random scene (clutter of 0 to 40 obstacles, the start
and goal anywhere clear of them), a random planner of the paper's four, its gains drawn log-uniformly over
wide but valid ranges (an attraction from 0.01 to 100 N/m, a repulsion from 1 to
100,000 N m^2...), an altitude hold from soft to stiff, and a tilt limit from 1 to
:data:`~apf_viz.vehicle.controller.MAX_TILT_DEG` degrees. Each flight's largest tilt is set
against its limit: a flight that tilts past ``limit + margin`` is a flip past the limit.

``python tests/studies/run.py flip_study`` runs :func:`study` on a few thousand flights;
the test suite on 50. The margin (:data:`MARGIN_DEG`) is the overshoot the attitude loop
may have while it settles on the commanded tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_viz.flight.simulation import Outcome, RunResult, Vehicle, make_vehicle, simulate
from apf_viz.planning import PAPER_PLANNERS
from apf_viz.vehicle.controller import MAX_TILT_DEG
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams

MARGIN_DEG = 5.0
"""The overshoot allowed past the tilt limit, deg: a flight whose largest tilt exceeds
its limit by more has flipped past it."""

BATCH = 256
"""Flights flown together (one :class:`~apf_viz.flight.simulation.Simulation`)."""


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_flight(rng: np.random.Generator) -> Vehicle:
    """One random valid flight: scene, planner, gains and tilt limit drawn from ``rng``."""
    count = int(rng.integers(0, 41))
    start = (float(rng.uniform(10, 90)), float(rng.uniform(2, 20)))
    goal = (float(rng.uniform(10, 90)), float(rng.uniform(80, 98)))
    scene = scenes.random_clutter(int(rng.integers(0, 2**31)), count, start=start, goal=goal,
                                  keep_clear=float(rng.uniform(1.5, 8.0)))  # fmt: skip
    planner = str(rng.choice(list(PAPER_PLANNERS)))  # the four the study was measured with (seeded)
    gains: dict[str, float] = {
        "k_a": _log_uniform(rng, 0.01, 100.0),
        "d_o": float(rng.uniform(1.0, 40.0)),
        "damping": float(rng.uniform(0.0, 20.0)),
        "sensing_range": float(rng.uniform(5.0, 60.0)),
    }
    if planner == "khatib":
        gains["eta"] = _log_uniform(rng, 10.0, 1e6)
    else:
        gains["k_r"] = _log_uniform(rng, 1.0, 1e5)
        gains["d_l"] = _log_uniform(rng, 0.5, 100.0)
    controller = {
        "max_tilt_deg": float(rng.uniform(1.0, MAX_TILT_DEG)),
        "kp_z": _log_uniform(rng, 0.5, 50.0),
        "kd_z": _log_uniform(rng, 0.5, 30.0),
    }
    return make_vehicle(scene, planner, {"planner": gains, "controller": controller})


@dataclass(frozen=True)
class Flight:
    """One flight of the study: its limit and what came of it."""

    planner: str
    limit_deg: float
    max_tilt_deg: float
    outcome: str
    finite: bool
    """No recorded number is nan, no position infinite (a clearance is infinite where
    no obstacle is known)."""

    @property
    def over_deg(self) -> float:
        """How far the largest tilt went past the limit, deg (negative: within it)."""
        return self.max_tilt_deg - self.limit_deg


def _flight(r: RunResult) -> Flight:
    finite = not np.isnan(r.trajectory).any() and np.isfinite(r["xy"]).all() and math.isfinite(r.max_tilt_deg)
    return Flight(r.vehicle.planner, r.vehicle.controller.max_tilt_deg, r.max_tilt_deg, r.outcome.value, bool(finite))


def fly(count: int, seed: int = 12, t_max: float = 30.0) -> list[Flight]:
    """``count`` random flights from ``seed``, each of at most ``t_max`` s, flown
    :data:`BATCH` at a time; the same arguments give the same flights."""
    rng = np.random.default_rng(seed)
    vehicles = [random_flight(rng) for _ in range(count)]
    sim = SimParams(t_max=t_max)
    flights: list[Flight] = []
    for at in range(0, count, BATCH):
        flights += [_flight(r) for r in simulate(vehicles[at : at + BATCH], sim)]
    return flights


def figures(flights: list[Flight], margin: float = MARGIN_DEG) -> dict[str, Any]:
    """What the study found: flips past ``limit + margin``, diverged flights, the
    largest tilt past a limit (deg) and at which limit, the outcomes."""
    over = [f.over_deg for f in flights]
    worst = int(np.argmax(over)) if flights else 0
    outcomes: dict[str, int] = {}
    for f in flights:
        outcomes[f.outcome] = outcomes.get(f.outcome, 0) + 1
    return {
        "flights": len(flights),
        "margin_deg": margin,
        "flips_past_limit_plus_margin": sum(o > margin for o in over),
        "diverged": outcomes.get(Outcome.DIVERGED.value, 0),
        "non_finite": sum(not f.finite for f in flights),
        "max_over_limit_deg": round(max(over), 3) if flights else 0.0,
        "at_limit_deg": round(flights[worst].limit_deg, 2) if flights else 0.0,
        "max_tilt_deg": round(max(f.max_tilt_deg for f in flights), 3) if flights else 0.0,
        "outcomes": dict(sorted(outcomes.items())),
    }


def study(count: int = 4000, seed: int = 12, t_max: float = 30.0) -> dict[str, Any]:
    """:func:`fly` then :func:`figures`."""
    return figures(fly(count, seed, t_max))
