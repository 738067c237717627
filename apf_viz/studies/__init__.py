"""Studies of many flights: the generated scene families
(:mod:`~apf_viz.studies.families`), whether a scene is solvable
(:mod:`~apf_viz.studies.solvability`), sweeps over scenes and planners
(:mod:`~apf_viz.studies.sweep`, on :mod:`apf_viz.processes`) and the headless
benchmarks (:mod:`~apf_viz.studies.bench`).

It stands on :mod:`apf_viz.flight` and below.
"""
