"""Trajectories to CSV and JSON (and back), and top-down figures of runs.

CSV: one header row, ``planner`` then every column of
:data:`apf_viz.flight.trajectory.COLUMNS` as ``name [unit]``, then ``events``; one row per
recorded sample, floats written with the shortest text that reads back to the same
number; ``events`` holds what happened since the row before (an edit, a saddle
escape, the trap), each as ``kind t=... x=... y=...`` and its details, ``; `` apart.

JSON: one object, ``{"apf_viz": version, "scene": <the scene's TOML tables>,
"runs": [{"planner", "params", "sim", "summary", "events", "columns", "trajectory"}]}``.
Non-finite numbers (``d_l = inf``) are written as the strings ``"inf"``/``"-inf"``;
``min_clearance_m`` is ``null`` in a world without obstacles.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz._version import __version__
from apf_viz.flight.flightlog import event_text
from apf_viz.flight.simulation import RunResult
from apf_viz.flight.trajectory import COLUMNS, Col
from apf_viz.planning import PLANNERS, build_or_refuse, get_planner
from apf_viz.worlds import params
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams

HEADER: tuple[str, ...] = ("planner", *(f"{name} [{unit}]" for name, unit in COLUMNS))
"""The planner and the trajectory's columns as the CSV's header names them (the JSON's ``columns``)."""
CSV_HEADER: tuple[str, ...] = (*HEADER, "events")
"""The CSV header row."""

TRAJECTORY_FORMATS = (".csv", ".json")
"""The file suffixes :func:`write_trajectory` writes."""


def trajectory_csv(results: Sequence[RunResult]) -> str:
    """The trajectories of ``results`` as CSV text (one block of rows per run)."""
    out = io.StringIO()
    out.write(",".join(CSV_HEADER) + "\n")
    for r in results:
        prefix = r.vehicle.planner + ","
        rows = r.trajectory.tolist()
        times = r.trajectory[:, Col.t] if len(rows) else np.zeros(0)
        # Each event in the first row at or after it (after the last row: in the last row).
        at = np.minimum(np.searchsorted(times, [e.t - 1e-9 for e in r.events]), max(len(rows) - 1, 0))
        notes: dict[int, list[str]] = {}
        for k, e in zip(at.tolist(), r.events, strict=True):
            notes.setdefault(k, []).append(event_text(e))
        for k, row in enumerate(rows):
            out.write(prefix + ",".join(map(repr, row)) + "," + "; ".join(notes.get(k, ())) + "\n")
    return out.getvalue()


def read_csv(text: str) -> dict[str, np.ndarray]:
    """Trajectories from :func:`trajectory_csv` text, by planner: ``(T, len(COLUMNS))``
    (the ``events`` column is not read)."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader)
    if tuple(header) not in (CSV_HEADER, HEADER):
        raise ValueError(f"not an apf-viz trajectory CSV: header {header[:3]}...")
    rows: dict[str, list[list[float]]] = {}
    for line in reader:
        rows.setdefault(line[0], []).append([float(v) for v in line[1 : len(HEADER)]])
    return {k: np.array(v) for k, v in rows.items()}


def read_csv_events(text: str) -> dict[str, list[str]]:
    """The ``events`` column of :func:`trajectory_csv` text, by planner: every event's text, in order."""
    reader = csv.reader(io.StringIO(text))
    next(reader)
    out: dict[str, list[str]] = {}
    for line in reader:
        events = out.setdefault(line[0], [])
        if len(line) > len(HEADER):
            events.extend(e for e in line[len(HEADER)].split("; ") if e)
    return out


def _finite(value: Any) -> Any:
    """JSON-safe: non-finite floats as strings, recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def run_record(result: RunResult, sim: SimParams) -> dict[str, Any]:
    """One run as the JSON object of the ``runs`` list."""
    v = result.vehicle
    return {
        "planner": v.planner,
        "params": {
            "planner": dataclasses.asdict(v.params),
            "quadrotor": dataclasses.asdict(v.quadrotor),
            "controller": dataclasses.asdict(v.controller),
        },
        "sim": dataclasses.asdict(sim),
        "summary": result.summary(),
        "events": [dataclasses.asdict(e) for e in result.events],
        "columns": list(HEADER[1:]),
        "trajectory": result.trajectory.tolist(),
    }


def trajectory_json(results: Sequence[RunResult], sim: SimParams) -> str:
    """The runs of ``results`` (one scene) as JSON text, with scene and parameters."""
    doc = {
        "apf_viz": __version__,
        "scene": scenes.to_dict(results[0].vehicle.scene),
        "runs": [run_record(r, sim) for r in results],
    }
    return json.dumps(_finite(doc), allow_nan=False)


def read_json(text: str) -> tuple[scenes.Scene, dict[str, np.ndarray], list[dict[str, Any]]]:
    """Scene, trajectories by planner and run records from :func:`trajectory_json` text."""
    doc = json.loads(text)
    data = dict(doc["scene"])
    for table in params.TABLES:  # the only numbers that can be "inf"
        if isinstance(data.get(table), dict):
            data[table] = {k: (v if k == "name" else _unfinite(v)) for k, v in data[table].items()}
    if isinstance(data.get("edits"), list):  # a gain set to inf
        data["edits"] = [{k: (_unfinite(v) if k == "value" else v) for k, v in e.items()} if isinstance(e, dict) else e
                         for e in data["edits"]]  # fmt: skip
    scene = scenes.parse(data, "<json scene>")
    runs = doc["runs"]
    return scene, {r["planner"]: np.array(r["trajectory"], dtype=float).reshape(-1, len(COLUMNS)) for r in runs}, runs


def _unfinite(value: Any) -> Any:
    return float(value) if value in ("inf", "-inf") else value


def write_trajectory(path: str | Path, results: Sequence[RunResult], sim: SimParams) -> None:
    """Write ``results`` to ``path``: CSV if it ends in ``.csv``, JSON if ``.json``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        path.write_text(trajectory_csv(results), encoding="utf-8")
    elif suffix == ".json":
        path.write_text(trajectory_json(results, sim), encoding="utf-8")
    else:
        raise ValueError(f"{path}: unknown trajectory format {suffix!r} (use {' or '.join(TRAJECTORY_FORMATS)})")


def _rgb(color: tuple[int, int, int]) -> tuple[float, float, float]:
    return tuple(c / 255 for c in color)  # type: ignore[return-value]


def figure(results: Sequence[RunResult], path: str | Path | None = None, *, dpi: int = 150) -> Any:
    """A top-down plot of ``results`` (one scene) in the style of the paper's
    Figs. 7-9: obstacles, virtual obstacles, each planner's path in its colour, where
    each stopped, start and goal. Saved to ``path`` (PNG) if given; returns the
    matplotlib figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    scene = results[0].vehicle.scene
    xmin, xmax, ymin, ymax = scene.bounds
    fig = Figure(figsize=(6.4, 6.4 * min(2.0, max(0.5, (ymax - ymin) / (xmax - xmin)))))
    FigureCanvasAgg(fig)  # renders without pyplot, so the caller's backend is left alone
    ax = fig.subplots()
    obstacles = scene.obstacle_array()
    drawn: set[str] = set()
    for r in results:
        spec = get_planner(r.vehicle.planner)
        if spec.name in drawn:
            continue
        drawn.add(spec.name)
        model, _ = build_or_refuse(spec, r.vehicle.params, obstacles, scene.goal)  # its discs beside the obstacles
        for c, rad in zip(model.virtual_centres[0], model.virtual_radii[0], strict=True):
            ax.add_patch(
                Circle(
                    c,
                    rad,
                    facecolor=(*_rgb(spec.color), 0.12),
                    edgecolor=_rgb(spec.color),
                    linestyle="--",
                    linewidth=0.8,
                )
            )
    for x, y, rad in obstacles:
        ax.add_patch(Circle((x, y), max(rad, 0.3), color="0.2", zorder=3))
    for r in results:
        spec = PLANNERS[r.vehicle.planner]
        label = f"{spec.name}: {r.outcome.value.replace('_', ' ')} ({r.time_s:.1f} s)"
        ax.plot(r["x"], r["y"], color=_rgb(spec.color), linewidth=1.6, label=label, zorder=4)
        if r.outcome.value != "goal":
            ax.plot(*r.final_position[:2], marker="x", markersize=9, mew=2, color=_rgb(spec.color), zorder=5)
    ax.plot(*scene.start, marker="o", markersize=8, color="black", zorder=6, linestyle="none", label="start")
    ax.plot(*scene.goal, marker="*", markersize=14, color="gold", mec="black", zorder=6, linestyle="none", label="goal")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(scene.name, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig
