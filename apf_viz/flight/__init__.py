"""Flying: the simulation of a batch of vehicles (:mod:`~apf_viz.flight.simulation`),
its recorded columns (:mod:`~apf_viz.flight.trajectory`), a flight across edits and its
headless replay (:mod:`~apf_viz.flight.world`, :mod:`~apf_viz.flight.flightlog`) and how
a flight ended, in words (:mod:`~apf_viz.flight.outcomes`).

It stands on :mod:`apf_viz.worlds`, :mod:`apf_viz.planning` and :mod:`apf_viz.vehicle`.
"""
