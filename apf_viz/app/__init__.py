"""The browser app: a viser server, the runner thread, the scene view and the GUI.

Only this package imports viser. :mod:`apf_viz.app.runner` owns the flight and
publishes immutable snapshots (:mod:`apf_viz.app.snapshot`); :mod:`apf_viz.app.view`
turns them into scene handles; :mod:`apf_viz.app.panels` builds the GUI and turns its
events into runner commands (:mod:`apf_viz.app.commands`); :mod:`apf_viz.app.server`
wires them together.
"""
