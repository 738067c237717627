"""apf-viz: artificial-potential-field path planning of a quadrotor.

The public face of the package, for scripts and notebooks::

    from apf_viz import compare, fly, load_scene

    scene = load_scene("paper_fig7")      # a shipped scene by name, or a path
    result = fly(scene, "virtual")        # Corke's quadrotor in the loop, to the end
    result.outcome, result["x"], result["F"]

The headless core is :mod:`apf_viz.planning.fields` (potentials and forces),
:mod:`apf_viz.planning`, :mod:`apf_viz.vehicle.quadrotor`, :mod:`apf_viz.vehicle.controller`,
:mod:`apf_viz.flight.simulation`, :mod:`apf_viz.worlds.params` and :mod:`apf_viz.worlds.scene`;
:mod:`apf_viz.cli` is the command line and :mod:`apf_viz.app` the browser app.
"""

from apf_viz._version import __version__
from apf_viz.checks import ParamError
from apf_viz.flight.simulation import (
    Event,
    Outcome,
    RunResult,
    Simulation,
    Vehicle,
    compare,
    fly,
    make_vehicle,
    simulate,
)
from apf_viz.flight.trajectory import COLUMNS, Col
from apf_viz.planning import DEFAULT_PLANNER, PLANNERS, Planner, PlannerParams
from apf_viz.vehicle.controller import ControllerParams
from apf_viz.vehicle.quadrotor import QuadrotorParams, S
from apf_viz.worlds.params import SimParams
from apf_viz.worlds.scene import Obstacle, Scene, SceneError, shipped
from apf_viz.worlds.scene import load as load_scene

__all__ = [
    "COLUMNS",
    "DEFAULT_PLANNER",
    "PLANNERS",
    "Col",
    "ControllerParams",
    "Event",
    "Obstacle",
    "Outcome",
    "ParamError",
    "Planner",
    "PlannerParams",
    "QuadrotorParams",
    "RunResult",
    "S",
    "Scene",
    "SceneError",
    "SimParams",
    "Simulation",
    "Vehicle",
    "__version__",
    "compare",
    "fly",
    "load_scene",
    "make_vehicle",
    "shipped",
    "simulate",
]
