"""Benchmarks of the headless core; ``apf-viz bench`` prints them.

Each figure is printed with its unit and its conditions. Timings are the best of
``repeat`` runs in one process, after an untimed run that gives the outcome.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from typing import Any

from apf_viz import scene as scenes
from apf_viz.planners import PLANNERS
from apf_viz.simulation import SimParams, make_vehicle, simulate


def _best(fn: Any, repeat: int) -> float:
    """Best wall time of ``repeat`` calls, s (callers make one untimed call first)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def single_rtf(repeat: int = 3) -> dict[str, Any]:
    """Simulated seconds per wall-clock second of ``apf-viz run
    scenes/paper_fig7.toml --planner virtual`` (the simulation part)."""
    scene = scenes.load(scenes.scenes_dir() / "paper_fig7.toml")
    sim = SimParams()
    vehicle = make_vehicle(scene, "virtual")
    result = simulate([vehicle], sim)[0]
    wall = _best(lambda: simulate([vehicle], sim), repeat)
    return {
        "value": result.time_s / wall,
        "unit": "simulated s / wall s",
        "conditions": {
            "scene": "paper_fig7",
            "planner": "virtual",
            "vehicles": 1,
            "obstacles": 2,
            "physics_dt_s": sim.dt,
            "control_dt_s": sim.control_dt,
            "simulated_s": result.time_s,
            "wall_s": wall,
            "outcome": result.outcome.value,
        },
    }


def command_rtf(repeat: int = 3) -> dict[str, Any]:
    """The ratio for the whole command as a user runs it, ``apf-viz run
    scenes/paper_fig7.toml --planner virtual --json``: a new process, imports, scene
    file and all."""
    args = [sys.executable, "-m", "apf_viz", "run", str(scenes.scenes_dir() / "paper_fig7.toml"),
            "--planner", "virtual", "--json"]  # fmt: skip
    simulated = 0.0

    def once() -> None:
        nonlocal simulated
        out = subprocess.run(args, capture_output=True, text=True, check=True).stdout
        simulated = json.loads(out)["time_s"]

    once()
    wall = _best(once, repeat)
    return {
        "value": simulated / wall,
        "unit": "simulated s / wall s",
        "conditions": {"command": "apf-viz run scenes/paper_fig7.toml --planner virtual", "physics_dt_s": 0.001,
                       "simulated_s": simulated, "wall_s": wall},
    }  # fmt: skip


def compare_rtf(repeat: int = 3) -> dict[str, Any]:
    """The same with every planner flying paper_fig7 at once (compare mode)."""
    scene = scenes.load(scenes.scenes_dir() / "paper_fig7.toml")
    sim = SimParams()
    vehicles = [make_vehicle(scene, p) for p in PLANNERS]
    results = simulate(vehicles, sim)
    simulated = max(r.time_s for r in results)
    wall = _best(lambda: simulate(vehicles, sim), repeat)
    return {
        "value": simulated / wall,
        "unit": "simulated s / wall s",
        "conditions": {
            "scene": "paper_fig7",
            "planners": list(PLANNERS),
            "vehicles": len(vehicles),
            "obstacles": 2,
            "physics_dt_s": sim.dt,
            "simulated_s": simulated,
            "wall_s": wall,
        },
    }


def main(json_output: bool = False, repeat: int = 3) -> dict[str, Any]:
    figures = {
        "single_rtf": single_rtf(repeat),
        "command_rtf": command_rtf(repeat),
        "compare_rtf": compare_rtf(repeat),
    }
    machine = {"cores": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine()}
    if json_output:
        doc = {k: v["value"] for k, v in figures.items()}
        doc["details"] = figures
        doc["machine"] = machine
        print(json.dumps(doc))
    else:
        print(f"apf-viz benchmarks on {machine['cores']} cores ({machine['machine']}, Python {machine['python']})")
        for name, f in figures.items():
            cond = ", ".join(f"{k}={v}" for k, v in f["conditions"].items())
            print(f"  {name:<12} {f['value']:10.1f} {f['unit']}   [{cond}]")
    return figures
