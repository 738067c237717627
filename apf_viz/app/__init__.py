"""The browser app: a viser server, the runner thread, the scene view and the GUI.

Only this package imports viser. :mod:`apf_viz.app.runner` owns the simulation and
publishes snapshots; :mod:`apf_viz.app.view` turns them into scene handles;
:mod:`apf_viz.app.gui` turns GUI events into runner commands.
"""
