"""Worlds as files: the parameter tables by name (:mod:`~apf_viz.worlds.params`), the
scene files and their checks (:mod:`~apf_viz.worlds.scene`,
:mod:`~apf_viz.worlds.tomlscan`), and the worlds other tools write, imported as scene
files (:mod:`~apf_viz.worlds.importer`, :mod:`~apf_viz.worlds.cover`).

It stands on :mod:`apf_viz.planning` and :mod:`apf_viz.vehicle` (whose parameter
tables a scene file overrides).
"""
