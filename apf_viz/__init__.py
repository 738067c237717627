"""apf-viz: artificial-potential-field path planning of a quadrotor.

The public face of the package, for scripts and notebooks::

    from apf_viz import compare, fly, load_scene

    scene = load_scene("paper_fig7")      # a shipped scene by name, or a path
    result = fly(scene, "virtual")        # Corke's quadrotor in the loop, to the end
    result.outcome, result["x"], result["F"]

The headless core is :mod:`apf_viz.fields` (potentials and forces),
:mod:`apf_viz.planners`, :mod:`apf_viz.quadrotor`, :mod:`apf_viz.controller`,
:mod:`apf_viz.simulation`, :mod:`apf_viz.params` and :mod:`apf_viz.scene`;
:mod:`apf_viz.cli` is the command line and :mod:`apf_viz.app` the browser app.
"""

from apf_viz._version import __version__
from apf_viz.checks import ParamError
from apf_viz.controller import ControllerParams
from apf_viz.params import SimParams
from apf_viz.planners import DEFAULT_PLANNER, PLANNERS, Planner, PlannerParams
from apf_viz.quadrotor import QuadrotorParams, S
from apf_viz.scene import Obstacle, Scene, SceneError, shipped
from apf_viz.scene import load as load_scene
from apf_viz.simulation import Event, Outcome, RunResult, Simulation, Vehicle, compare, fly, make_vehicle, simulate
from apf_viz.trajectory import COLUMNS, Col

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
