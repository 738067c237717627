"""The command line as a user runs it: a subprocess, its stdout, its files, its exit status."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import apf_here

from apf_viz.flight import trajectory
from apf_viz.flight.simulation import make_vehicle, simulate
from apf_viz.flight.trajectory import COLUMNS
from apf_viz.output import export
from apf_viz.studies import bench
from apf_viz.worlds import scene as sc
from apf_viz.worlds.params import SimParams

ROOT = Path(__file__).resolve().parent.parent
FIG = {i: str(ROOT / "scenes" / f"paper_fig{i}.toml") for i in (7, 8, 9)}
SUMMARY_KEYS = {
    "scene",
    "planner",
    "outcome",
    "time_s",
    "path_length_m",
    "min_clearance_m",
    "max_tilt_deg",
    "final_position",
    "steps",
}


def apf(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``apf-viz ARGS`` as a user runs it: a new process."""
    return subprocess.run([sys.executable, "-m", "apf_viz", *args], capture_output=True, text=True, cwd=cwd)


def test_compare_prints_the_papers_fig7_as_published():
    # The whole table (Figs. 7-9, and their variants) is flown in test_simulation; here
    # the command prints one row of it.
    proc = apf("compare", "paper_fig7", "--json")
    assert proc.returncode == 0, proc.stderr
    runs = json.loads(proc.stdout)
    assert [r["planner"] for r in runs] == ["khatib", "modified", "zhu", "virtual", "harmonic", "escape"]
    assert [r["outcome"] for r in runs] == ["local_minimum", "local_minimum", "goal", "goal", "goal", "goal"]
    for r in runs:
        assert SUMMARY_KEYS <= r.keys()


def test_run_json_and_csv_export(tmp_path):
    out = tmp_path / "t.csv"
    proc = apf("run", FIG[7], "--planner", "virtual", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert SUMMARY_KEYS <= summary.keys()
    assert summary["planner"] == "virtual" and summary["outcome"] == "goal"
    assert summary["steps"] == round(summary["time_s"] / 0.001)
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["planner"] + [f"{n} [{u}]" for n, u in COLUMNS] + ["events"]
    assert header[:4] == ["planner", "t [s]", "x [m]", "y [m]"]
    data = export.read_csv(out.read_text())["virtual"]
    assert data[-1, trajectory.XY] == pytest.approx(summary["final_position"][:2], abs=1e-3)
    assert np.hypot(*(data[-1, trajectory.XY] - (50.0, 95.0))) <= 0.5


def test_run_text_summary_and_json_trajectory(tmp_path):
    out = tmp_path / "t.json"
    proc = apf("run", FIG[8], "--planner", "modified", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "local_minimum: stalled at (50.00," in proc.stdout and "min clearance" in proc.stdout
    assert "from the minimum at (50.00," in proc.stdout and "it is settling into, still moving at" in proc.stdout
    scene, trajectories, runs = export.read_json(out.read_text())
    assert scene == sc.load(FIG[8])
    assert runs[0]["params"]["planner"]["k_r"] == 900.0 and runs[0]["sim"]["dt"] == 0.001
    assert trajectories["modified"].shape[1] == len(COLUMNS)


def test_compare_figure_and_table(tmp_path, capsys):
    short = tmp_path / "short.toml"  # Fig. 9's pair, with the goal short of it: every planner gets there soon
    short.write_text(FIG9_SHORT)
    fig = tmp_path / "fig.png"
    code, out, err = apf_here(capsys, "compare", str(short), "--figure", str(fig))
    assert code == 0, err
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 20_000
    lines = out.splitlines()
    assert lines[0] == "Short of Fig. 9"
    assert sum(line.split()[1] == "goal" for line in lines[3:]) == 6  # the six planners


FIG9_SHORT = """
name = "Short of Fig. 9"
[world]
bounds = [0.0, 100.0, 0.0, 100.0]
[start]
position = [50.0, 10.0]
[goal]
position = [50.0, 30.0]
[[obstacles]]
position = [41.0, 50.0]
[[obstacles]]
position = [59.0, 50.0]
"""


def test_set_overrides_change_the_run_and_repeated_sets_add_up(capsys):
    code, out, err = apf_here(capsys, "run", "paper_fig9", "--planner", "modified", "--set", "k_r=1400",
                              "--set", "sim.t_max=80", "--json")  # fmt: skip
    assert code == 0, err
    summary = json.loads(out)
    assert summary["outcome"] == "local_minimum", "k_r = 1400 closes the 18 m gap"
    assert summary["time_s"] < 80
    code, out, err = apf_here(capsys, "run", "paper_fig9", "--planner", "modified", "--set",
                              "controller.max_tilt_deg=10", "sim.t_max=20", "--json")  # fmt: skip
    assert code == 0, err
    assert json.loads(out)["max_tilt_deg"] < 11 and json.loads(out)["time_s"] == 20.0


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", FIG[7], "--planner", "astar"], ["--planner", "unknown planner 'astar'"]),
        (["run", FIG[7], "--set", "k_q=3"], ["k_q", "unknown planner parameter"]),
        (["run", FIG[7], "--set", "k_r=big"], ["k_r", "must be a number"]),
        (["run", FIG[7], "--set", "k_r=-5"], ["k_r", ">= 0"]),
        (["run", FIG[7], "--set", "k_r"], ["k_r", "KEY=VALUE"]),
        (["run", FIG[7], "--set", "wing.span=3"], ["wing", "unknown table"]),
        (["run", FIG[7], "--set", "sim.dt=0"], ["dt", ">= 1e-05 s"]),
        (["run", FIG[7], "--planner", "khatib", "--set", "d_l=5"], ["d_l", "does not use"]),
        (["run", FIG[7], "--out", "x.txt"], ["x.txt", "unknown format"]),
        (["compare", FIG[7], "--figure", "x.jpg"], ["--figure", "x.jpg", "unknown format"]),
        (["compare", FIG[7], "--out", "no/such/dir/t.csv"], ["--out", "no such directory"]),
        (["run", FIG[7], "--out", "/proc/t.csv"], ["--out /proc/t.csv", "cannot write"]),  # refused before the run
        (["bench", "--view", "--browser-nice", "25"], ["--browser-nice", "0..19"]),
        (["clutter", "--out", "c.toml", "--seed", "-1"], ["--seed", ">= 0"]),
        (["clutter", "--out", "c.toml", "--count", "100000"], ["--count", "0..1000"]),
        (["serve", "--host", "nonexistent.invalid", "--port", "0"], ["--host nonexistent.invalid", "unknown host"]),
        (["serve", "--host", "256.1.1.1", "--port", "0"], ["--host 256.1.1.1", "unknown host"]),
    ],
)
def test_bad_command_line_exits_2_with_one_line(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = apf_here(capsys, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0]
    assert out == ""


def test_bad_command_lines_exit_2_in_one_line_from_a_new_process_too(tmp_path):
    for args, word in [(["run", FIG[7], "--set", "k_r=-5"], ">= 0"), (["run", FIG[7], "--frobnicate"], "--help")]:
        proc = apf(*args, cwd=tmp_path)
        assert proc.returncode == 2 and word in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
        assert proc.stdout == ""


def test_clutter_writes_a_reproducible_scene(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    assert apf("clutter", "--seed", "5", "--count", "12", "--out", str(a)).returncode == 0
    assert apf("clutter", "--seed", "5", "--count", "12", "--out", str(b)).returncode == 0
    assert a.read_text() == b.read_text()
    assert len(sc.load(a).obstacles) == 12


def test_bench_prints_its_figures():
    # A smoke run on tiny cases: every figure runs and reports its conditions (the
    # figures themselves are the benchmark's, at full size).
    proc = apf("bench", "--json", "--repeat", "1", "--tiny")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["tiny"] is True
    assert doc["single_rtf"] > 0 and doc["compare_rtf"] > 0
    assert doc["details"]["single_rtf"]["conditions"]["physics_dt_s"] == 0.001
    assert doc["machine"]["cores"] >= 1
    assert doc["details"]["sweep_flights_per_s"]["conditions"]["flights"] == 9 * 4  # one scene of each family
    for key in ("command_rtf", "cold_run_s", "batch_vehicle_steps_per_s", "surface_ms", "surface_ms_small",
                "sweep_flights_per_s", "harmonic_period_ratio", "escape_period_ratio",
                "harmonic_solve_ms"):  # fmt: skip
        assert doc[key] > 0 and doc["details"][key]["unit"], key
    assert doc["details"]["batch_vehicle_steps_per_s"]["conditions"]["vehicles"] == bench.TINY.batch
    assert doc["details"]["surface_ms"]["conditions"]["grid"] == f"{bench.TINY.grid}x{bench.TINY.grid}"
    assert doc["details"]["surface_ms"]["conditions"]["obstacles"] == 50
    assert (
        doc["details"]["surface_ms_small"]["conditions"]["grid"] == f"{bench.TINY.small_grid}x{bench.TINY.small_grid}"
    )
    assert (bench.FULL.batch, bench.FULL.grid, bench.FULL.small_grid) == (1024, 256, 128)  # the figures' sizes
    assert doc["details"]["harmonic_period_ratio"]["conditions"]["modified_us_per_period"] > 0
    assert doc["details"]["harmonic_solve_ms"]["conditions"]["cell_m"] == 4.0
    assert not {"flip_study", "soak", "big_upload_memory"} & doc.keys()  # the test harness's studies, not the product's


def test_bench_prints_each_figure_with_its_unit_and_conditions(capsys):
    figures = {
        "single_rtf": {"value": 39.4, "unit": "simulated s / wall s", "conditions": {"vehicles": 1, "obstacles": 2}},
        "surface_ms": {"value": 3.96, "unit": "ms (median)", "conditions": {"grid": "256x256", "obstacles": 50}},
    }
    bench.report(figures)
    out = capsys.readouterr().out
    assert re.search(r"on \d+ cores", out.splitlines()[0])
    for key, figure in figures.items():
        line = next(x for x in out.splitlines() if x.split()[0] == key)
        assert figure["unit"] in line and str(figure["value"]) in line, line
        assert all(f"{k}={v}" in line for k, v in figure["conditions"].items()), line
    bench.report(figures, json_output=True)
    doc = json.loads(capsys.readouterr().out)
    assert doc["surface_ms"] == 3.96 and doc["details"] == figures and doc["machine"]["cores"] >= 1


def test_exports_round_trip():
    scene = sc.load(FIG[7])
    results = simulate([make_vehicle(scene, p) for p in ("khatib", "virtual")], SimParams(t_max=10.0))
    by_planner = export.read_csv(export.trajectory_csv(results))
    for r in results:
        np.testing.assert_array_equal(by_planner[r.vehicle.planner], r.trajectory)
    back_scene, trajectories, runs = export.read_json(export.trajectory_json(results, SimParams(t_max=10.0)))
    assert back_scene == scene
    for r, run in zip(results, runs, strict=True):
        np.testing.assert_array_equal(trajectories[r.vehicle.planner], r.trajectory)
        assert run["summary"]["outcome"] == r.outcome.value
    assert runs[0]["params"]["planner"]["d_l"] == "inf"  # JSON has no infinity
