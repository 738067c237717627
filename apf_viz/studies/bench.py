"""Benchmarks of the headless core; ``apf-viz bench`` prints them.

Each figure is a dict ``{"value", "unit", "conditions"}``: its conditions say what was
run (vehicles, obstacles, grid, physics step) and how it was timed. Timings are the best
of ``repeat`` runs in one process after an untimed run (which also gives the outcome,
and compiles the physics on a first use); ``conditions["spread"]`` gives the worst of
them too, since the machine may be shared. :data:`FIGURES` lists the figures by name; a
caller adds its own (the app's view figures, say) by passing a longer table to
:func:`main`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from apf_viz.flight.simulation import SimParams, Simulation, make_vehicle, simulate
from apf_viz.planning import (
    BASE_PLANNER,
    DEFAULT_PLANNER,
    PAPER_PLANNERS,
    PLANNERS,
    PlannerParams,
    build_model,
    get_planner,
    potential_grid,
)
from apf_viz.worlds import scene as scenes

Figure = dict[str, Any]
"""``{"value": float, "unit": str, "conditions": dict}``."""


@dataclass(frozen=True)
class Sizes:
    """How big each benchmark case is: :data:`FULL` for the figures, :data:`TINY` for a
    smoke run (``apf-viz bench --tiny``) that checks every figure runs, whose numbers
    mean nothing."""

    t_max: float | None
    """Simulated time of the flights, s (``None``: to their ends)."""
    batch: int
    """Vehicles in the batch figures."""
    batch_periods: int
    """Control periods timed in the batch figures."""
    grid: int
    """Points along each side of the large surface figures."""
    small_grid: int
    """Points along each side of the small surface figure."""
    surface_calls: int
    """Least number of timed calls of a surface figure."""


FULL = Sizes(t_max=None, batch=1024, batch_periods=100, grid=256, small_grid=128, surface_calls=20)
TINY = Sizes(t_max=2.0, batch=16, batch_periods=5, grid=32, small_grid=16, surface_calls=3)


def _sim(size: Sizes) -> SimParams:
    return SimParams() if size.t_max is None else SimParams(t_max=size.t_max)


def _timings(fn: Callable[[], Any], repeat: int) -> tuple[list[float], list[float]]:
    """Wall times and this process's CPU times of ``repeat`` calls, s (callers make one
    untimed call first). A CPU time well below the wall time means the core was shared."""
    walls, cpus = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return walls, cpus


def _fig7() -> scenes.Scene:
    return scenes.load("paper_fig7")


def single_rtf(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """Simulated seconds per wall-clock second of ``apf-viz run paper_fig7 --planner
    virtual`` (the default planner; the simulation part)."""
    sim = _sim(size)
    vehicle = make_vehicle(_fig7(), DEFAULT_PLANNER)
    result = simulate([vehicle], sim)[0]
    walls, cpus = _timings(lambda: simulate([vehicle], sim), repeat)
    return {
        "value": result.time_s / min(walls),
        "unit": "simulated s / wall s",
        "conditions": {
            "scene": "paper_fig7",
            "planner": DEFAULT_PLANNER,
            "vehicles": 1,
            "obstacles": 2,
            "physics_dt_s": sim.dt,
            "control_dt_s": sim.control_dt,
            "simulated_s": result.time_s,
            "wall_s": min(walls),
            "cpu_s": cpus[walls.index(min(walls))],
            "spread": [result.time_s / max(walls), result.time_s / min(walls)],
            "outcome": result.outcome.value,
        },
    }


def _run_command(size: Sizes, env: Mapping[str, str] | None = None) -> tuple[float, float]:
    """``apf-viz run paper_fig7 --planner virtual --json`` in a new process: simulated
    time, s, and wall time, s."""
    args = [sys.executable, "-m", "apf_viz", "run", "paper_fig7", "--planner", DEFAULT_PLANNER, "--json"]
    if size.t_max is not None:
        args += ["--set", f"sim.t_max={size.t_max}"]
    t0 = time.perf_counter()
    out = subprocess.run(args, capture_output=True, text=True, check=True, env=env).stdout
    return json.loads(out)["time_s"], time.perf_counter() - t0


def command_rtf(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """The ratio for the whole command as a user runs it, ``apf-viz run paper_fig7
    --planner virtual --json``: a new process, imports, scene file and all (the
    compiled physics loaded from numba's cache)."""
    simulated, _ = _run_command(size)
    walls = [_run_command(size)[1] for _ in range(repeat)]
    return {
        "value": simulated / min(walls),
        "unit": "simulated s / wall s",
        "conditions": {"command": "apf-viz run paper_fig7 --planner virtual", "vehicles": 1,
                       "obstacles": 2, "physics_dt_s": 0.001, "simulated_s": simulated, "wall_s": min(walls),
                       "spread": [simulated / max(walls), simulated / min(walls)]},
    }  # fmt: skip


def cold_run_s(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """Wall time of ``apf-viz run paper_fig7`` from a cold start: a new process whose
    numba cache is an empty folder, so the physics is compiled afresh."""
    walls, simulated = [], 0.0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="apf-viz-numba-") as cache:
            simulated, wall = _run_command(size, {**os.environ, "NUMBA_CACHE_DIR": cache})
        walls.append(wall)
    return {
        "value": min(walls),
        "unit": "s",
        "conditions": {"command": "apf-viz run paper_fig7 --planner virtual", "vehicles": 1,
                       "obstacles": 2, "physics_dt_s": 0.001, "simulated_s": simulated, "numba_cache": "empty",
                       "spread": [min(walls), max(walls)]},
    }  # fmt: skip


def compare_rtf(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """The same with the paper's four planners flying paper_fig7 at once (compare mode
    as it was; the two planners beyond the paper have their own figures)."""
    sim = _sim(size)
    vehicles = [make_vehicle(_fig7(), p) for p in PAPER_PLANNERS]
    results = simulate(vehicles, sim)
    simulated = max(r.time_s for r in results)
    walls, cpus = _timings(lambda: simulate(vehicles, sim), repeat)
    return {
        "value": simulated / min(walls),
        "unit": "simulated s / wall s",
        "conditions": {
            "scene": "paper_fig7",
            "planners": list(PAPER_PLANNERS),
            "vehicles": len(vehicles),
            "obstacles": 2,
            "physics_dt_s": sim.dt,
            "simulated_s": simulated,
            "wall_s": min(walls),
            "cpu_s": cpus[walls.index(min(walls))],
            "spread": [simulated / max(walls), simulated / min(walls)],
        },
    }


def _batch(vehicles: list, repeat: int, size: Sizes, conditions: dict[str, Any]) -> Figure:
    """Vehicle-steps per wall-clock second of :meth:`Simulation.advance` on ``vehicles``:
    a vehicle-step is one vehicle advanced one physics step, sensing, planner, control
    and stall test included (each control period counts its running vehicles times its
    physics steps)."""
    sim_params = SimParams()
    rates = []
    for _ in range(repeat):
        sim = Simulation(vehicles, sim_params)
        sim.step()  # untimed: compiles the physics on a first use
        first = sim.end_tick.copy()
        first[sim.outcome == 0] = sim.ticks
        t0 = time.perf_counter()
        sim.advance(size.batch_periods)  # as run() flies: compiled periods, Python for samples and events
        elapsed = time.perf_counter() - t0
        last = sim.end_tick.copy()
        last[sim.outcome == 0] = sim.ticks
        rates.append(int((last - first).sum()) * sim_params.substeps / elapsed)
    return {
        "value": max(rates),
        "unit": "vehicle-steps / wall s",
        "conditions": {
            "vehicles": len(vehicles),
            **conditions,
            "physics_dt_s": sim_params.dt,
            "control_dt_s": sim_params.control_dt,
            "timed_physics_steps": size.batch_periods * sim_params.substeps,
            "vehicle_step": "one vehicle advanced one physics step, sensing, planner, control and stall test included",
            "spread": [min(rates), max(rates)],
        },
    }


def batch_vehicle_steps_per_s(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """1024 vehicles on paper_fig7, 256 with each planner, starts spread 10 m either
    side of the scene's."""
    scene = _fig7()
    starts = np.linspace(-10.0, 10.0, size.batch // len(PAPER_PLANNERS))
    vehicles = [
        make_vehicle(dataclasses.replace(scene, start=(scene.start[0] + dx, scene.start[1])), p)
        for dx in starts
        for p in PAPER_PLANNERS
    ]
    return _batch(vehicles, repeat, size, {"scene": "paper_fig7", "planners": list(PAPER_PLANNERS), "obstacles": 2})


def batch_clutter_vehicle_steps_per_s(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """1024 vehicles: 256 random clutter scenes of 15 obstacles (seeds 0-255), each
    flown by every planner; obstacle and virtual-obstacle lists padded to the longest."""
    count = size.batch // len(PAPER_PLANNERS)
    clutter = [scenes.random_clutter(seed, 15) for seed in range(count)]
    vehicles = [make_vehicle(s, p) for s in clutter for p in PAPER_PLANNERS]
    discs = Simulation(vehicles).model.disc_radii.shape[1]
    conditions = {"scenes": f"random_clutter seeds 0-{count - 1}", "planners": list(PAPER_PLANNERS), "obstacles": 15,
                  "discs_padded": discs}  # fmt: skip
    return _batch(vehicles, repeat, size, conditions)


def _surface(scene: scenes.Scene, planner: str, n: int, repeat: int, size: Sizes) -> Figure:
    """Median wall time of :func:`potential_grid` on an ``n`` x ``n`` grid over the
    scene's bounds, every obstacle known."""
    spec = get_planner(planner)
    model = build_model(spec, spec.defaults, scene.obstacle_array(), scene.goal)
    xmin, xmax, ymin, ymax = scene.bounds
    xs, ys = np.linspace(xmin, xmax, n), np.linspace(ymin, ymax, n)
    potential_grid(model, xs, ys)
    times, _ = _timings(lambda: potential_grid(model, xs, ys), max(size.surface_calls, 10 * repeat))
    return {
        "value": 1e3 * float(np.median(times)),
        "unit": "ms (median)",
        "conditions": {
            "grid": f"{n}x{n}",
            "bounds_m": list(scene.bounds),
            "scene": scene.name,
            "planner": planner,
            "obstacles": len(scene.obstacles),
            "virtual_discs": int(model.virtual_radii.shape[1]),
            "d_o_m": spec.defaults.d_o,
            "calls": len(times),
            "spread": [1e3 * min(times), 1e3 * max(times)],
        },
    }


def surface_ms(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """The potential on a 256 x 256 grid, 50 obstacles (the modified planner: 50 discs)."""
    return _surface(scenes.random_clutter(7, 50), BASE_PLANNER, size.grid, repeat, size)


def surface_ms_virtual(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """The same with the virtual planner: the 50 obstacles and their virtual discs."""
    return _surface(scenes.random_clutter(7, 50), DEFAULT_PLANNER, size.grid, repeat, size)


def surface_ms_small(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """The potential on a 128 x 128 grid over paper_fig7 (two obstacles, virtual planner)."""
    return _surface(_fig7(), DEFAULT_PLANNER, size.small_grid, repeat, size)


SWEEP_FAMILIES: tuple[str, ...] = (
    "clutter:count=10", "clutter", "clutter:count=40", "pair", "row", "cup", "wall", "corridor", "zigzag",
)  # fmt: skip
"""The families :func:`sweep_flights_per_s` flies: the nine the figure has always measured
(the dense families, which a default sweep flies too, would change the work measured)."""


def sweep_flights_per_s(repeat: int = 1, size: Sizes = FULL) -> Figure:
    """Flights per wall-clock second of a sweep of :data:`SWEEP_FAMILIES` (40 seeds each,
    360 scenes) with every paper planner, on as many local worker processes as there are
    cores, the solvability check included; and the vehicle-steps per second it flew.
    Timed once (a sweep takes minutes); the batches are the sweep's own."""
    from apf_viz.studies import sweep

    seeds = 40 if size == FULL else 1
    overrides = {} if size.t_max is None else {"sim": {"t_max": size.t_max}}
    workers = os.cpu_count() or 1
    t0 = time.perf_counter()
    result = sweep.sweep(families=list(SWEEP_FAMILIES), seeds=seeds, planners=list(PAPER_PLANNERS),
                         overrides=overrides, workers=workers if size == FULL else 1)  # fmt: skip
    wall = time.perf_counter() - t0
    steps = sum(round(r["time_s"] / SimParams().dt) for r in result.runs)
    return {
        "value": len(result.runs) / wall,
        "unit": "flights / wall s",
        "conditions": {
            "families": list(SWEEP_FAMILIES),
            "scenes": len(result.items),
            "planners": list(PAPER_PLANNERS),
            "flights": len(result.runs),
            "workers": workers if size == FULL else 1,
            "cores": os.cpu_count(),
            "wall_s": round(wall, 1),
            "vehicle_steps_per_s": round(steps / wall),
            "solvable": sum(1 for i in result.items if not any(u["scene"] == i for u in result.unsolvable)),
            "batch_vehicles": sweep.BATCH_VEHICLES,
        },
    }


def _period_us(planner: str, sim: SimParams, repeat: int) -> tuple[float, float, str]:
    """Wall time per control period of one vehicle flying ``planner`` on paper_fig7, us
    (best of ``repeat`` flights), its simulated time, s, and its outcome."""
    vehicle = make_vehicle(_fig7(), planner)
    result = simulate([vehicle], sim)[0]  # untimed: compiles, warms the caches
    walls, _cpus = _timings(lambda: simulate([vehicle], sim), repeat)
    periods = max(1, round(result.time_s / sim.control_dt))
    return 1e6 * min(walls) / periods, result.time_s, result.outcome.value


def _period_ratio(planner: str, repeat: int, size: Sizes) -> Figure:
    sim = _sim(size)
    base, base_s, base_outcome = _period_us(BASE_PLANNER, sim, repeat)
    cost, flown_s, outcome = _period_us(planner, sim, repeat)
    return {
        "value": cost / base,
        "unit": f"x {BASE_PLANNER}'s cost per control period",
        "conditions": {
            "scene": "paper_fig7",
            "vehicles": 1,
            f"{planner}_us_per_period": round(cost, 1),
            f"{BASE_PLANNER}_us_per_period": round(base, 1),
            f"{planner}_simulated_s": flown_s,
            f"{BASE_PLANNER}_simulated_s": base_s,
            f"{planner}_outcome": outcome,
            f"{BASE_PLANNER}_outcome": base_outcome,
            "control_dt_s": sim.control_dt,
            "physics_dt_s": sim.dt,
            "timing": "whole flights (sensing, planner, control, physics), best of repeat, one run for both",
        },
    }


def _period_ratio_of(planner: str) -> Callable[[int, Sizes], Figure]:
    def measure(repeat: int = 3, size: Sizes = FULL) -> Figure:
        return _period_ratio(planner, repeat, size)

    measure.__doc__ = (f"Wall time per control period of ``{planner}`` over the modified field's, one vehicle on "
                       "paper_fig7, measured in one run; its navigation maps' solves included.")  # fmt: skip
    return measure


def harmonic_solve_ms(repeat: int = 3, size: Sizes = FULL) -> Figure:
    """Wall time of one harmonic solve (:func:`apf_viz.planning.navigation.harmonic`, a sparse LU
    factorisation and solve) at the default resolution (``nav_cell``) over a 100 x 100 m
    world of 40 random obstacles (clutter:count=40, seed 0); TINY: a 4 m grid."""
    from apf_viz.planning import navigation as nav
    from apf_viz.studies.families import generate, parse_spec
    from apf_viz.vehicle.quadrotor import QuadrotorParams

    params = PlannerParams()  # the navigation grid's defaults, which every planner that keeps one reads
    cell = params.nav_cell if size == FULL else 4.0
    scene = generate(parse_spec("clutter:count=40"), 0)
    grid = nav.nav_grid(scene.bounds, scene.obstacle_array(), QuadrotorParams().body_radius + params.nav_margin, cell)
    nav.harmonic(grid, scene.goal)
    walls, _cpus = _timings(lambda: nav.harmonic(grid, scene.goal), max(repeat, 3))
    ny, nx = grid.shape
    return {
        "value": 1e3 * float(np.median(walls)),
        "unit": "ms (median)",
        "conditions": {
            "scene": scene.name,
            "obstacles": len(scene.obstacles),
            "grid": f"{nx} x {ny}",
            "cell_m": cell,
            "free_nodes": int((~grid.blocked).sum()),
            "spread_ms": [round(1e3 * min(walls), 1), round(1e3 * max(walls), 1)],
        },
    }


Measure = Callable[[int, Sizes], Figure]
"""A figure's function: ``measure(repeat, size)``."""

FIGURES: dict[str, Measure] = {
    "single_rtf": single_rtf,
    "command_rtf": command_rtf,
    "cold_run_s": cold_run_s,
    "compare_rtf": compare_rtf,
    "batch_vehicle_steps_per_s": batch_vehicle_steps_per_s,
    "batch_clutter_vehicle_steps_per_s": batch_clutter_vehicle_steps_per_s,
    "surface_ms": surface_ms,
    "surface_ms_small": surface_ms_small,
    "surface_ms_virtual": surface_ms_virtual,
    "sweep_flights_per_s": sweep_flights_per_s,
    **{f"{name}_period_ratio": _period_ratio_of(name) for name, p in PLANNERS.items() if p.steers},
    "harmonic_solve_ms": harmonic_solve_ms,
}
"""Every figure of ``apf-viz bench`` by name: a :data:`Measure` giving a :data:`Figure`."""


def machine() -> dict[str, Any]:
    """The machine the figures come from."""
    return {
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }


def _value(v: float) -> str:
    return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def _condition(v: Any) -> str:
    if isinstance(v, float):
        return _value(v) if abs(v) >= 1000 else f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_condition(x) for x in v) + "]"
    return str(v)


def report(figures: Mapping[str, Figure], json_output: bool = False, size: Sizes = FULL) -> None:
    """Print ``figures``: one line each (value, unit, conditions), or one JSON object
    with each value by name, the figures in full under ``details`` and the machine."""
    where = machine()
    if json_output:
        doc: dict[str, Any] = {k: v["value"] for k, v in figures.items()}
        doc["details"] = dict(figures)
        doc["machine"] = where
        doc["tiny"] = size == TINY
        print(json.dumps(doc))
        return
    print(
        f"apf-viz benchmarks on {where['cores']} cores ({where['machine']}, Python {where['python']},"
        f" numpy {where['numpy']}; load average {where['load_average_1min']})"
    )
    if size == TINY:
        print("  (tiny cases: a smoke run, these figures mean nothing)")
    for name, f in figures.items():
        cond = ", ".join(f"{k}={_condition(v)}" for k, v in f["conditions"].items())
        print(f"  {name:<34} {_value(f['value']):>12} {f['unit']}   [{cond}]")


def main(
    json_output: bool = False,
    repeat: int = 3,
    figures: Mapping[str, Measure] | None = None,
    size: Sizes = FULL,
) -> dict[str, Figure]:
    """Measure ``figures`` (default :data:`FIGURES`) at ``size``, print them, return them."""
    measured = {name: fn(repeat, size) for name, fn in (FIGURES if figures is None else figures).items()}
    report(measured, json_output, size)
    return measured
