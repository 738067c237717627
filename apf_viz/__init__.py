"""apf-viz: artificial-potential-field path planning of a quadrotor.

The headless core (numpy and the standard library) is :mod:`apf_viz.fields`,
:mod:`apf_viz.planners`, :mod:`apf_viz.quadrotor`, :mod:`apf_viz.controller`,
:mod:`apf_viz.simulation` and :mod:`apf_viz.scene`; :mod:`apf_viz.cli` is the command
line.
"""

__version__ = "0.1.0"
