"""A planner that cannot be built for a scene is a run with the outcome ``refused``,
not a crash: in a simulation, ``compare``, ``run``, a sweep on local workers and on
Dask; and every exception the package defines survives pickling, so an error raised in
a worker reaches the parent as itself."""

from __future__ import annotations

import importlib
import inspect
import json
import pickle
import pkgutil

import pytest
from helpers import apf_here

import apf_viz
from apf_viz.flight.simulation import Outcome, compare
from apf_viz.studies import sweep as sw
from apf_viz.worlds import scene as sc

TOO_FINE = {"planner": {"nav_cell": 0.05}}
"""A navigation grid of 2,001 x 2,001 nodes over the paper's 100 m world: more than the
4,000,000 a grid may hold, so ``harmonic`` and ``escape`` cannot be built."""


def test_a_planner_that_cannot_be_built_is_refused_and_the_others_fly():
    results = compare("paper_fig7", ["harmonic", "modified", "escape"], overrides=TOO_FINE)
    for name in ("harmonic", "escape"):
        r = results[name]
        assert r.outcome is Outcome.REFUSED and r.time_s == 0 and r.steps == 0 and len(r.trajectory) == 0
        assert r.reason.startswith("planner.nav_cell: 0.05 m over a 100 x 100 m world makes 4,004,001 grid nodes")
        assert [e.kind for e in r.events] == ["refused"]
        assert r.summary()["outcome"] == "refused" and r.summary()["reason"] == r.reason
    flown = results["modified"]  # flies as it does alone: the paper's Fig. 7 minimum
    assert flown.outcome is Outcome.LOCAL_MINIMUM and flown.reason == "" and flown.summary()["reason"] is None
    alone = compare("paper_fig7", ["modified"])["modified"]
    assert flown.time_s == alone.time_s and flown.final_position == alone.final_position


def test_compare_prints_the_refusal_in_its_row_and_run_exits_2(capsys):
    code, out, err = apf_here(capsys, "compare", "paper_fig7", "--set", "nav_cell=0.05")
    assert code == 0 and err == ""
    rows = {line.split()[0]: line for line in out.splitlines()[3:]}
    assert set(rows) == set(apf_viz.PLANNERS)
    assert "refused" in rows["harmonic"] and "planner.nav_cell" in rows["harmonic"]
    assert rows["khatib"].split()[1] == "local_minimum" and rows["virtual"].split()[1] == "goal"
    code, out, _ = apf_here(capsys, "compare", "paper_fig7", "--set", "nav_cell=0.05", "--json")
    doc = {r["planner"]: r for r in json.loads(out)}
    assert doc["escape"]["outcome"] == "refused" and doc["escape"]["reason"].startswith("planner.nav_cell")
    code, out, err = apf_here(capsys, "run", "paper_fig7", "--planner", "harmonic", "--set", "nav_cell=0.05")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert err.startswith("apf-viz: error: paper_fig7: planner.nav_cell: ") and "(planner harmonic)" in err


@pytest.mark.slow
def test_a_sweep_counts_a_refused_planner_in_its_own_column_on_two_workers(tmp_path):
    # 100 agents a pair over a grid of 300 posts 3 m apart: Zhu's chains would be more
    # discs than a field may hold; the sweep goes on and every scene gets its run.
    wall = [sc.Obstacle(20.0 + 3.0 * (k % 20), 30.0 + 3.0 * (k // 20), 0.5) for k in range(300)]
    for k in range(3):
        scene = sc.Scene(name=f"wall {k}", bounds=(0.0, 100.0, 0.0, 100.0), start=(50.0 + k, 10.0), goal=(50.0, 90.0),
                         obstacles=tuple(wall))  # fmt: skip
        sc.save(scene, tmp_path / f"wall{k}.toml")
    out = tmp_path / "runs.csv"
    result = sw.sweep([tmp_path], planners=["zhu", "modified"], overrides={"planner": {"zhu_agents": 100},
                      "sim": {"t_max": 10.0}}, workers=2, out=out)  # fmt: skip
    runs = {(r["scene"], r["planner"]): r for r in result.runs}
    assert len(runs) == 6
    for k in range(3):
        refused, flown = runs[(f"wall{k}", "zhu")], runs[(f"wall{k}", "modified")]
        assert refused["outcome"] == "refused" and refused["reason"].startswith("planner.zhu_agents: 100 agents")
        assert flown["outcome"] != "refused" and flown["reason"] is None
    (row,) = [s for s in result.summary if s["planner"] == "zhu"]
    assert row["family"] == tmp_path.name and row["refused"] == row["solvable"] == 3 and row["goal"] == 0
    assert "refused" in sw.table(result).splitlines()[0]
    again = {(r["scene"], r["planner"]): r for r in sw.read_runs_csv(out.read_text())}
    assert again == runs  # the reason survives the CSV


def _package_exceptions() -> list[type[BaseException]]:
    found = []
    for info in pkgutil.walk_packages(apf_viz.__path__, "apf_viz."):
        if info.name.endswith(".soak") or info.name.endswith(".bench"):
            continue  # need the browser's extras
        module = importlib.import_module(info.name)
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, BaseException) and obj.__module__ == module.__name__:
                found.append(obj)
    return found


EXAMPLES = {
    "ParamError": ("k_r", "must be finite and >= 0, got -5.0"),
    "SceneError": ("bad.toml", "obstacles[1].radius", "must be >= 0, got -1.0"),
    "TooManyPairs": (20_000,),
    "UnknownPlanner": ("astar",),
    "TooComplex": (12, "arrays nested more than 16 deep"),
    "FamilyError": ("unknown family 'ring'",),
    "SweepError": ("nothing to fly: no scene loaded",),
    "UsageError": ("--port: must be in 0..65535, got 70000",),
    "Abandoned": ("the flight was abandoned: a scene was loaded in its place",),
    "_Obsolete": (),
    "_WorkerGone": (),
}
"""An instance of every exception the package defines, by class name (a new one must
be added here: the test fails on a class it has no example for)."""


def test_every_exception_of_the_package_survives_pickling():
    classes = _package_exceptions()
    assert {c.__name__ for c in classes} >= {"ParamError", "SceneError", "SweepError"}
    for cls in classes:
        assert cls.__name__ in EXAMPLES, f"{cls.__module__}.{cls.__name__}: add an example to EXAMPLES"
        error = cls(*EXAMPLES[cls.__name__])
        again = pickle.loads(pickle.dumps(error))
        assert type(again) is cls and str(again) == str(error) and again.args == error.args
        assert vars(again) == vars(error)  # the key, the file, the problem: as data, as raised
