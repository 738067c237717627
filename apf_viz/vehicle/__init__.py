"""The vehicle: Corke's quadrotor (:mod:`~apf_viz.vehicle.quadrotor`) and the
controller that flies a planner's force with it (:mod:`~apf_viz.vehicle.controller`).

It imports nothing of the package but :mod:`apf_viz.checks`.
"""
