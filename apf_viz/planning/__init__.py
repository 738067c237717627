"""The planners: the fields they fly and everything a planner decides.

- :mod:`~apf_viz.planning.fields`: the attraction and repulsion laws, vectorised (the
  paper's eqs (5)-(17), (44)-(53)).
- :mod:`~apf_viz.planning.model`: the field of a batch of vehicles as arrays, and the
  compiled loops that evaluate it.
- :mod:`~apf_viz.planning.planner`: what a planner is (one interface), its parameters,
  and the table the planners are registered in.
- :mod:`~apf_viz.planning.paper`: the paper's four planners, its virtual discs and Zhu's
  agents.
- :mod:`~apf_viz.planning.harmonic`, :mod:`~apf_viz.planning.escape`: the two planners
  that fly by a map of their own, on :mod:`~apf_viz.planning.guides` and
  :mod:`~apf_viz.planning.navigation`.
- :mod:`~apf_viz.planning.governor`: the speed governor of the planners that claim
  never to collide.

Importing any of them registers the six planners in :data:`PLANNERS`, in the paper's
order and then the two beyond it. It imports nothing of the package but
:mod:`apf_viz.checks`.
"""

# The order of these three is the order the planners are registered in.
# isort: off
from apf_viz.planning import paper as paper
from apf_viz.planning import harmonic as harmonic
from apf_viz.planning import escape as escape

# isort: on
from apf_viz.planning.model import FieldEval as FieldEval
from apf_viz.planning.model import FieldModel as FieldModel
from apf_viz.planning.model import FieldSums as FieldSums
from apf_viz.planning.model import VirtualDiscs as VirtualDiscs
from apf_viz.planning.model import evaluate as evaluate
from apf_viz.planning.model import field_sums as field_sums
from apf_viz.planning.model import potential_grid as potential_grid
from apf_viz.planning.model import potentials as potentials
from apf_viz.planning.model import stack_models as stack_models
from apf_viz.planning.paper import MAX_DISCS as MAX_DISCS
from apf_viz.planning.paper import close_pairs as close_pairs
from apf_viz.planning.paper import virtual_discs as virtual_discs
from apf_viz.planning.paper import zhu_agents as zhu_agents
from apf_viz.planning.planner import BASE_PLANNER as BASE_PLANNER
from apf_viz.planning.planner import DEFAULT_PLANNER as DEFAULT_PLANNER
from apf_viz.planning.planner import ESCAPE_EVENT as ESCAPE_EVENT
from apf_viz.planning.planner import PAPER_PLANNERS as PAPER_PLANNERS
from apf_viz.planning.planner import PLANNERS as PLANNERS
from apf_viz.planning.planner import Compiled as Compiled
from apf_viz.planning.planner import Crew as Crew
from apf_viz.planning.planner import FieldPlanner as FieldPlanner
from apf_viz.planning.planner import Guidance as Guidance
from apf_viz.planning.planner import Member as Member
from apf_viz.planning.planner import Planner as Planner
from apf_viz.planning.planner import PlannerParams as PlannerParams
from apf_viz.planning.planner import Reaction as Reaction
from apf_viz.planning.planner import State as State
from apf_viz.planning.planner import Steered as Steered
from apf_viz.planning.planner import UnknownPlanner as UnknownPlanner
from apf_viz.planning.planner import adopt as adopt
from apf_viz.planning.planner import build_model as build_model
from apf_viz.planning.planner import build_or_refuse as build_or_refuse
from apf_viz.planning.planner import choose_planner as choose_planner
from apf_viz.planning.planner import get_planner as get_planner
from apf_viz.planning.planner import refusal as refusal
from apf_viz.planning.planner import register as register
