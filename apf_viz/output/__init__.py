"""What a flight leaves behind: trajectory files and figures
(:mod:`~apf_viz.output.export`), videos (:mod:`~apf_viz.output.video`), the potential
maps with their minima and basins (:mod:`~apf_viz.output.maps`, which the app draws too)
and the colours they share (:mod:`~apf_viz.output.colours`).

It stands on :mod:`apf_viz.flight` and below.
"""
