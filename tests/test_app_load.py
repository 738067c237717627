"""A scene loaded over a big world replaces it at once: the old world's work (its
navigation maps being solved, its potential map being drawn) is dropped, not finished."""

from __future__ import annotations

import time

import pytest
from studies.soak import big_scene

from apf_viz.app import commands as cmd
from apf_viz.worlds import scene as sc

REPLACE_S = 2.0
"""A load replaces any world within this long, s (issue 17)."""
FLIES_S = 5.0
"""And the world loaded flies within this long after, s (its own first maps solved)."""


def _is(scene: sc.Scene, other: sc.Scene) -> bool:
    return scene.name == other.name and scene.obstacles == other.obstacles


@pytest.mark.slow
def test_paper_fig7_replaces_a_flying_2000_obstacle_world_in_compare_mode_within_2_s(tmp_path):
    from apf_viz.app.server import App

    fig7 = sc.load("paper_fig7")
    big = sc.from_bytes(big_scene(2000, 450.0), "big.toml")  # 2,000 obstacles over 450 m x 450 m
    app = App(fig7, port=0, exports=tmp_path, compare=True).start()
    try:
        app.runner.submit(cmd.Play())
        deadline = time.perf_counter() + 60.0
        while app.runner.snapshot.t < 0.5:  # paper_fig7 flies first (its loops compiled, or read from numba's cache)
            assert time.perf_counter() < deadline, "paper_fig7 did not fly"
            time.sleep(0.05)
        app.runner.open(big, "big", timeout=60.0)
        deadline = time.perf_counter() + 30.0
        while not _is(app.runner.snapshot.scene, big):
            assert time.perf_counter() < deadline, "the big world was not published"
            time.sleep(0.05)
        assert app.runner.snapshot.compare
        time.sleep(3.0)  # it flies (its harmonic map, 901 x 901 nodes, takes longer than that to solve) and is drawn
        assert len(app.runner.snapshot.scene.obstacles) == 2000
        t0 = time.perf_counter()
        app.runner.open(fig7, "paper_fig7", timeout=60.0)
        while not _is(app.runner.snapshot.scene, fig7):
            assert time.perf_counter() - t0 < REPLACE_S, "paper_fig7 was not published within 2 s"
            time.sleep(0.01)
        took = time.perf_counter() - t0
        assert took < REPLACE_S, f"paper_fig7 took {took:.2f} s to replace the big world"
        snap = app.runner.snapshot
        assert snap.compare and len(snap.vehicles) > 1  # still in compare mode, a vehicle per planner
        t1 = snap.t
        deadline = time.perf_counter() + FLIES_S
        while app.runner.snapshot.t <= t1:  # and it flies
            assert time.perf_counter() < deadline, "paper_fig7 does not fly"
            time.sleep(0.01)
    finally:
        app.stop()
