"""Sweeps: many scenes times many planners, which scenes were solvable, and how often
and where each planner is trapped.

:func:`sweep` gathers the scenes (scene files, folders of them, shipped scenes by
name, and generated families, :mod:`apf_viz.studies.families`), checks each for a
collision-free path (:mod:`apf_viz.studies.solvability`), flies every planner asked for on
every scene, and tabulates the outcomes per planner and family. The work is cut into
*batches* (one planner, one set of simulation parameters, scenes of similar obstacle
counts, at most :data:`BATCH_VEHICLES` vehicles, flown together by one
:class:`~apf_viz.flight.simulation.Simulation`), formed from the sorted scene list alone, so
the same sweep gives the same runs, to the bit, whatever the number of workers or
wherever they run: local processes, or a Dask cluster.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import statistics
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from apf_viz.flight.simulation import Outcome, RunResult, Simulation, make_vehicle, sim_params
from apf_viz.planning import PLANNERS, get_planner
from apf_viz.processes import spawned_pool
from apf_viz.studies import families as fams
from apf_viz.studies import solvability
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams
from apf_viz.worlds.scene import Scene

SCHEMA = 2
"""The version of :func:`SweepResult.to_json`'s document."""
BATCH_VEHICLES = 64
"""Most vehicles flown together in one batch."""
SOLVE_CHUNK = 24
"""Scenes checked for a path in one task."""
OUTCOMES: tuple[str, ...] = tuple(o.value for o in Outcome if o is not Outcome.RUNNING)
"""Every outcome a flight can end with, in the table's order."""
RUN_KEYS: tuple[str, ...] = (
    "scene", "family", "seed", "planner", "outcome", "solvable", "shortest_path_m", "path_length_m", "path_ratio",
    "time_s", "min_clearance_m", "final_x_m", "final_y_m", "events", "reason",
)  # fmt: skip
"""The fields of a run record, in the CSV's order."""


class SweepError(ValueError):
    """Bad input to a sweep (one line, exit status 2)."""


@dataclass(frozen=True)
class Item:
    """One scene of a sweep."""

    scene_id: str
    """The file's stem, or the generated scene's id (``clutter-s0007``)."""
    family: str
    """The family's label (``clutter``, ``clutter+count=40``); for scene files, the name
    of the folder they were swept from (``worlds`` for ``sweep worlds/``), or ``"file"``
    for a file named alone."""
    seed: int | None
    scene: Scene

    @property
    def key(self) -> tuple:
        """Where the item sorts: family, seed, scene."""
        return (self.family, -1 if self.seed is None else self.seed, self.scene_id)


@dataclass(frozen=True)
class Batch:
    """Flights flown together: one planner on several scenes, one set of simulation
    parameters. The unit of work sent to a worker (picklable)."""

    planner: str
    items: tuple[Item, ...]
    overrides: Mapping[str, Mapping[str, Any]]
    sim: SimParams


@dataclass
class SweepResult:
    """What a sweep found."""

    runs: list[dict[str, Any]]
    """One record per flight (:data:`RUN_KEYS`), sorted by family, seed, scene and
    planner (the planners in the order given)."""
    summary: list[dict[str, Any]]
    """One record per planner and family (:func:`summarize`)."""
    errors: list[dict[str, str]]
    """Each scene file that failed to load: ``{"file", "message"}``."""
    unsolvable: list[dict[str, Any]] = field(default_factory=list)
    """Each scene without a collision-free path: ``{"scene", "family", "seed", "reason"}``."""
    paths: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    """The flown paths ``(T, 2)``, m, every second, by (scene, planner), for figures
    (only the flights flown in this call, not those resumed)."""
    items: dict[str, Item] = field(default_factory=dict)
    """The scenes by id."""

    def to_json(self) -> dict[str, Any]:
        """``{"schema": 2, "runs": [...], "summary": [...], "errors": [...], "unsolvable": [...]}``."""
        return {"schema": SCHEMA, "runs": self.runs, "summary": self.summary, "errors": self.errors,
                "unsolvable": self.unsolvable}  # fmt: skip


# --- Scenes ----------------------------------------------------------------------------


def gather(
    refs: Sequence[str | Path] = (),
    families: Sequence[str] = (),
    seeds: int = 20,
    first_seed: int = 0,
) -> tuple[list[Item], list[dict[str, str]]]:
    """The sweep's scenes, sorted, and the scene files that failed to load.

    ``refs`` are scene files, folders of ``.toml`` files, shipped scenes' names or
    generated scenes' ids; ``families`` are family specs (``clutter:count=40``), each
    giving ``seeds`` scenes from ``first_seed``. With neither, every family of
    :data:`~apf_viz.studies.families.DEFAULT_FAMILIES`. A ref that names nothing, an unknown
    family or key, a bad value and a folder without scenes raise :class:`SweepError`."""
    if seeds < 0 or first_seed < 0:
        raise SweepError(f"--seeds and --first-seed must be >= 0, got {seeds} and {first_seed}")
    items: dict[str, Item] = {}
    errors: list[dict[str, str]] = []

    def add(item: Item, where: str) -> None:
        old = items.get(item.scene_id)
        if old is not None and old.scene != item.scene:
            raise SweepError(f"{where}: two different scenes are called {item.scene_id!r}")
        items[item.scene_id] = item

    for ref in refs:
        path = Path(ref)
        family = "file"
        if path.is_dir():
            files = sorted(path.glob("*.toml"))
            if not files:
                raise SweepError(f"{path}: a folder with no scene files (*.toml)")
            family = path.resolve().name or "file"  # a set of files reads as a set: its folder's name
        elif path.exists():
            files = [path]
        else:
            found = fams.parse_id(str(ref))
            if found is not None:
                spec, seed = found
                add(Item(spec.scene_id(seed), spec.label, seed, fams.generate(spec, seed)), str(ref))
                continue
            if str(ref).removesuffix(".toml") in scenes.shipped():
                files = [scenes.shipped()[str(ref).removesuffix(".toml")]]
            else:
                raise SweepError(f"{ref}: no such file or folder, shipped scene or generated scene id")
        for f in files:
            try:
                scene = scenes.load(f)
            except scenes.SceneError as e:
                errors.append({"file": str(f), "message": str(e)})
                continue
            add(Item(f.stem, family, None, scene), str(f))
    specs = [fams.parse_spec(text) for text in families] if families or refs else []
    if not families and not refs:
        specs = [fams.parse_spec(text) for text in fams.DEFAULT_FAMILIES]
    for spec in specs:
        for seed in range(first_seed, first_seed + seeds):
            add(Item(spec.scene_id(seed), spec.label, seed, fams.generate(spec, seed)), spec.label)
    return sorted(items.values(), key=lambda i: i.key), errors


def write_scenes(items: Iterable[Item], folder: Path) -> int:
    """Write the generated scenes of ``items`` to ``folder`` as ``ID.toml``; how many."""
    folder.mkdir(parents=True, exist_ok=True)
    n = 0
    for item in items:
        if item.seed is not None:  # generated (a scene file has no seed)
            scenes.save(item.scene, folder / f"{item.scene_id}.toml")
            n += 1
    return n


# --- Work ------------------------------------------------------------------------------


def plan(items: Sequence[Item], planners: Sequence[str], overrides: Mapping[str, Mapping[str, Any]]) -> list[Batch]:
    """The batches of a sweep, from the sorted ``items`` alone: for each planner and each
    set of simulation parameters, the scenes in order of obstacle count (so that a
    batch pads its obstacle lists little), cut every :data:`BATCH_VEHICLES`."""
    groups: dict[tuple[str, SimParams], list[Item]] = {}
    for item in items:
        sim = sim_params(item.scene, overrides.get("sim"))
        for planner in planners:
            groups.setdefault((planner, sim), []).append(item)
    batches = []
    for (planner, sim), group in groups.items():
        group = sorted(group, key=lambda i: (len(i.scene.obstacles), i.key))
        for k in range(0, len(group), BATCH_VEHICLES):
            batches.append(Batch(planner, tuple(group[k : k + BATCH_VEHICLES]), overrides, sim))
    return batches


def fly_batch(batch: Batch) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Fly a batch: one record per flight (without the solvability fields) and each
    flight's path, m, one point a second, by scene id. A worker's task."""
    spec = get_planner(batch.planner)
    planner_overrides = {k: v for k, v in batch.overrides.get("planner", {}).items() if k in spec.uses}
    table = {**batch.overrides, "planner": planner_overrides}
    vehicles = [make_vehicle(item.scene, batch.planner, table) for item in batch.items]
    results = Simulation(vehicles, batch.sim).run()
    every = max(1, round(1.0 / batch.sim.record_dt))
    records, paths = [], {}
    for item, r in zip(batch.items, results, strict=True):
        records.append(_record(item, r))
        paths[item.scene_id] = np.asarray(r["xy"][::every], dtype=np.float32)
    return records, paths


def solve_chunk(items: Sequence[Item], margin: float) -> list[dict[str, Any]]:
    """Check each scene of ``items`` for a path: ``{"scene", "solvable",
    "shortest_path_m", "reason"}`` each. A worker's task."""
    out = []
    for item in items:
        s = solvability.check(item.scene, margin=margin)
        out.append({"scene": item.scene_id, "solvable": s.solvable, "shortest_path_m": _num(s.shortest_m, 4),
                    "reason": s.reason})  # fmt: skip
    return out


def _num(x: float | None, digits: int) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), digits)


def _record(item: Item, r: RunResult) -> dict[str, Any]:
    x, y, _ = r.final_position
    return {
        "scene": item.scene_id,
        "family": item.family,
        "seed": item.seed,
        "planner": r.vehicle.planner,
        "outcome": r.outcome.value,
        "path_length_m": _num(r.path_length_m, 4),
        "time_s": _num(r.time_s, 6),
        "min_clearance_m": _num(r.min_clearance_m, 4),
        "final_x_m": _num(x, 4),
        "final_y_m": _num(y, 4),
        "events": [e.kind for e in r.events],
        "reason": r.reason or None,
    }


# --- The sweep -------------------------------------------------------------------------


def sweep(
    refs: Sequence[str | Path] = (),
    families: Sequence[str] = (),
    *,
    seeds: int = 20,
    first_seed: int = 0,
    planners: Sequence[str] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    margin: float = solvability.MARGIN_M,
    workers: int | None = None,
    scheduler: str | None = None,
    out: Path | None = None,
    resume: Path | None = None,
    strict: bool = False,
    progress: bool = False,
    on_run: Callable[[dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Fly every planner of ``planners`` (default: all) on every scene of ``refs`` and
    ``families`` (:func:`gather`), with ``overrides`` by table over each scene's own
    parameters; check each scene for a path for the airframe plus ``margin``, m.

    ``workers`` local processes (default: the core count; 1 flies here, in this
    process), or ``scheduler``, the address of a Dask distributed scheduler
    (``tcp://host:8786``; ``"local"`` starts a ``LocalCluster`` here). ``out`` (.csv or
    .json) is written as runs finish and at the end; ``resume`` names such a file whose
    runs are kept and not flown again. ``strict``: a scene file that fails to load is
    an error (:class:`SweepError`) rather than a line in ``errors``."""
    planners = list(dict.fromkeys(planners)) if planners else list(PLANNERS)
    for name in planners:
        get_planner(name)
    overrides = {k: dict(v) for k, v in (overrides or {}).items()}
    items, errors = gather(refs, families, seeds, first_seed)
    if errors and strict:
        raise SweepError(f"{errors[0]['file']}: {errors[0]['message'].split(': ', 1)[-1]} (--strict)")
    if not items:
        raise SweepError("nothing to fly: no scene loaded")
    by_id = {i.scene_id: i for i in items}
    done = _read_runs(resume) if resume is not None else {}
    done = {k: v for k, v in done.items() if k[0] in by_id and k[1] in planners}
    todo = []
    for b in plan(items, planners, overrides):  # what is left to fly, in the batches a whole sweep has
        left = tuple(i for i in b.items if (i.scene_id, b.planner) not in done)
        if left:
            todo.append(dataclasses.replace(b, items=left))
    solve_items = [i for i in items if not any((i.scene_id, p) in done for p in planners)]
    solved: dict[str, Mapping[str, Any]] = {v["scene"]: v for v in done.values()}

    records: dict[tuple[str, str], dict[str, Any]] = dict(done)
    paths: dict[tuple[str, str], np.ndarray] = {}
    writer = _Writer(out) if out is not None else None
    chunks = [solve_items[k : k + SOLVE_CHUNK] for k in range(0, len(solve_items), SOLVE_CHUNK)]
    bar = _progress(sum(len(b.items) for b in todo), progress)
    with _Executor(workers, scheduler) as ex:
        solving = [ex.submit(solve_chunk, chunk, margin) for chunk in chunks]
        flying = {ex.submit(fly_batch, b): b for b in todo}  # queued behind the checks: no worker waits
        for f in solving:
            for s in f.result():
                solved[s["scene"]] = s
        for f in ex.as_completed(list(flying)):
            batch_records, batch_paths = f.result()
            for rec in batch_records:
                full = _with_solvability(rec, solved[rec["scene"]])
                records[(rec["scene"], rec["planner"])] = full
                if on_run is not None:
                    on_run(full)
                if writer is not None:
                    writer.add(full)
            for sid, path in batch_paths.items():
                paths[(sid, flying[f].planner)] = path
            if bar is not None:
                bar.update(len(batch_records))
    if bar is not None:
        bar.close()
    order = {p: k for k, p in enumerate(planners)}
    runs = sorted(records.values(), key=lambda r: (*by_id[r["scene"]].key, order[r["planner"]]))
    result = SweepResult(runs, summarize(runs, planners), errors, _unsolvable(items, solved), paths, by_id)
    if writer is not None:
        writer.finish(result)
    return result


def _with_solvability(rec: dict[str, Any], solved: Mapping[str, Any]) -> dict[str, Any]:
    shortest = solved["shortest_path_m"] if solved["solvable"] else None
    length = rec["path_length_m"]
    ratio = None if shortest is None or length is None or shortest <= 0 else round(length / shortest, 4)
    full = {**rec, "solvable": bool(solved["solvable"]), "shortest_path_m": shortest, "path_ratio": ratio}
    return {k: full[k] for k in RUN_KEYS}


def _unsolvable(items: Sequence[Item], solved: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [{"scene": i.scene_id, "family": i.family, "seed": i.seed, "reason": solved[i.scene_id].get("reason", "")}
            for i in items if not solved[i.scene_id]["solvable"]]  # fmt: skip


# --- Summary ---------------------------------------------------------------------------


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a proportion (95 % by default): ``(low, high)``."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(runs: Sequence[Mapping[str, Any]], planners: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One record per planner and family: ``scenes``, ``solvable``, the count of each
    outcome on the solvable scenes (so ``goal`` counts the solvable scenes reached),
    ``success_rate`` (``goal / solvable``, None when nothing is solvable) with its 95 %
    Wilson interval (``success_low``, ``success_high``), and the median path ratio and
    time over the successes."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r["planner"], r["family"]), []).append(r)
    order = {p: k for k, p in enumerate(planners or dict.fromkeys(r["planner"] for r in runs))}
    out = []
    for (planner, family), rs in sorted(groups.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][1])):
        ok = [r for r in rs if r["solvable"]]
        goals = [r for r in ok if r["outcome"] == "goal"]
        low, high = wilson(len(goals), len(ok))
        ratios = [r["path_ratio"] for r in goals if r["path_ratio"] is not None]
        row: dict[str, Any] = {"planner": planner, "family": family, "scenes": len(rs), "solvable": len(ok)}
        row.update({o: sum(r["outcome"] == o for r in ok) for o in OUTCOMES})
        row.update({
            "success_rate": round(len(goals) / len(ok), 4) if ok else None,
            "success_low": round(low, 4) if ok else None,
            "success_high": round(high, 4) if ok else None,
            "median_path_ratio": round(statistics.median(ratios), 4) if ratios else None,
            "median_time_s": round(statistics.median(r["time_s"] for r in goals), 3) if goals else None,
        })  # fmt: skip
        out.append(row)
    return out


def table(result: SweepResult) -> str:
    """The summary as a text table, the unsolvable scenes and the files that failed under it."""
    head = ["planner", "family", "scenes", "solvable", *OUTCOMES, "success [95 % CI]", "ratio", "time [s]"]
    cells = [head]
    for s in result.summary:
        rate = "-"
        if s["success_rate"] is not None:
            rate = f"{100 * s['success_rate']:5.1f} % [{100 * s['success_low']:.0f}-{100 * s['success_high']:.0f}]"
        ratio = "-" if s["median_path_ratio"] is None else f"{s['median_path_ratio']:.2f}"
        time = "-" if s["median_time_s"] is None else f"{s['median_time_s']:.1f}"
        counts = [s[o] for o in OUTCOMES]
        cells.append([s["planner"], s["family"], s["scenes"], s["solvable"], *counts, rate, ratio, time])
    widths = [max(len(str(r[k])) for r in cells) for k in range(len(head))]

    def line(cells: list[Any]) -> str:
        pairs = enumerate(zip(cells, widths, strict=True))
        return "  ".join(str(c).ljust(w) if k < 2 else str(c).rjust(w) for k, (c, w) in pairs)

    lines = [line(head), "-" * len(line(head)), *(line(r) for r in cells[1:])]
    lines.append("success: goal / solvable scenes; ratio: median flown path / shortest path over the successes;"
                 " time: median time to the goal")  # fmt: skip
    if result.unsolvable:
        names = ", ".join(u["scene"] for u in result.unsolvable[:20])
        more = f" and {len(result.unsolvable) - 20} more" if len(result.unsolvable) > 20 else ""
        lines.append(f"unsolvable (left out of the rates): {names}{more}")
    for e in result.errors:
        lines.append(f"not flown: {e['message']}")
    return "\n".join(lines)


# --- Files -----------------------------------------------------------------------------


class _Writer:
    """``--out``: the runs so far rewritten every 16 runs as they finish, then the whole
    sweep, sorted, at the end; each write goes to a temporary file first and then takes
    the file's place, so an interrupted sweep leaves a whole file to resume from."""

    def __init__(self, path: Path):
        self.path = path
        self.runs: list[dict[str, Any]] = []

    def add(self, run: dict[str, Any]) -> None:
        self.runs.append(run)
        if len(self.runs) % 16 == 0:
            self._write({"schema": SCHEMA, "runs": self.runs})

    def finish(self, result: SweepResult) -> None:
        self._write(result.to_json())

    def _write(self, doc: dict[str, Any]) -> None:
        text = json.dumps(doc, allow_nan=False) if self.path.suffix.lower() == ".json" else runs_csv(doc["runs"])
        tmp = self.path.with_name(self.path.name + ".part")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, self.path)


def runs_csv(runs: Sequence[Mapping[str, Any]]) -> str:
    """Run records as CSV: a header of :data:`RUN_KEYS`; ``events`` joined by ``;``,
    ``None`` as an empty field."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RUN_KEYS)
    for r in runs:
        w.writerow(["" if r[k] is None else (";".join(r[k]) if k == "events" else r[k]) for k in RUN_KEYS])
    return buf.getvalue()


def read_runs_csv(text: str) -> list[dict[str, Any]]:
    """Run records from :func:`runs_csv` text."""
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) != RUN_KEYS:
        raise SweepError(f"not a sweep's runs: header {(reader.fieldnames or [])[:4]}...")
    out = []
    for row in reader:
        rec: dict[str, Any] = {}
        for k in RUN_KEYS:
            v = row[k]
            if k == "events":
                rec[k] = [e for e in v.split(";") if e]
            elif k in ("scene", "family", "planner", "outcome"):
                rec[k] = v
            elif k == "reason":
                rec[k] = v or None
            elif k == "solvable":
                rec[k] = v == "True"
            elif k == "seed":
                rec[k] = None if v == "" else int(v)
            else:
                rec[k] = None if v == "" else float(v)
        out.append(rec)
    return out


def _read_runs(path: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """The runs of a ``--resume`` file, by (scene, planner); none if it does not exist yet."""
    if not path.exists():
        return {}
    try:
        text = path.read_text(encoding="utf-8")
        runs = json.loads(text)["runs"] if path.suffix.lower() == ".json" else read_runs_csv(text)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as e:
        raise SweepError(f"--resume {path}: cannot read its runs: {e}") from None
    return {(r["scene"], r["planner"]): {k: r[k] for k in RUN_KEYS} for r in runs}


# --- Workers ---------------------------------------------------------------------------


class _Executor:
    """Where the tasks run: here (``workers == 1``), in local processes, or on Dask."""

    def __init__(self, workers: int | None, scheduler: str | None):
        self.workers = workers
        self.scheduler = scheduler
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> _Executor:
        if self.scheduler is not None:
            self._client, self._cluster = connect(self.scheduler, self.workers)
        elif (self.workers if self.workers is not None else (os.cpu_count() or 1)) > 1:
            self._pool = spawned_pool(self.workers or os.cpu_count() or 1)
        return self

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if self._client is not None:
            return self._client.submit(fn, *args, pure=False)
        if self._pool is not None:
            return self._pool.submit(fn, *args)
        return _here(fn, *args)

    def as_completed(self, futures: list[Any]) -> Iterable[Any]:
        if self._client is not None:
            from dask.distributed import as_completed as dask_completed

            return dask_completed(futures)
        return as_completed(futures)

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def _here(fn: Callable[..., Any], *args: Any) -> Future:
    """``fn(*args)`` run now, as a finished future."""
    f: Future = Future()
    try:
        f.set_result(fn(*args))
    except BaseException as e:  # handed to the caller through the future
        f.set_exception(e)
    return f


def connect(scheduler: str, workers: int | None = None, timeout_s: float = 5.0) -> tuple[Any, Any]:
    """A Dask client of the scheduler at ``scheduler`` (``"local"``: a ``LocalCluster`` of
    ``workers`` processes started here), and the cluster it started (or None). Dask is
    an optional extra; an unreachable scheduler fails within ``timeout_s``."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("--scheduler needs Dask: pip install 'apf-viz[cluster]'") from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(n_workers=workers or (os.cpu_count() or 1), threads_per_worker=1,
                                   processes=True, dashboard_address=":0")  # fmt: skip
            return Client(cluster, timeout=f"{timeout_s}s"), cluster
        return Client(scheduler, timeout=f"{timeout_s}s"), None
    except (OSError, TimeoutError, ValueError) as e:
        if cluster is not None:
            cluster.close()
        raise SweepError(f"--scheduler {scheduler}: cannot connect: {str(e).splitlines()[0][:200]}") from None


def _progress(total: int, show: bool) -> Any:
    if not show or not total or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="flight", desc="apf-viz sweep", file=sys.stderr, leave=False)


# --- Figure ----------------------------------------------------------------------------


def figure(
    result: SweepResult, path: str | Path | None = None, planner: str | None = None, thumbnails: int = 24
) -> Any:
    """The sweep at a glance: on the left, each family's success rate per planner
    (bars, with their 95 % intervals); on the right, top-down thumbnails of up to
    ``thumbnails`` scenes where ``planner`` (default: the last planner flown) failed,
    each with its obstacles, start, goal, the path flown (when this call flew it) and
    where it stopped. Saved to ``path`` (PNG) if given; returns the matplotlib figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    planners = list(dict.fromkeys(s["planner"] for s in result.summary))
    families = sorted(dict.fromkeys(s["family"] for s in result.summary))
    planner = planner or (planners[-1] if planners else None)
    failed = [r for r in result.runs if r["planner"] == planner and r["solvable"] and r["outcome"] != "goal"]
    shown = failed[:thumbnails]
    cols = max(1, min(6, math.ceil(math.sqrt(max(len(shown), 1)))))
    rows_ = max(1, math.ceil(len(shown) / cols))
    fig = Figure(figsize=(6 + 2.0 * cols, max(4.5, 2.0 * rows_)))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(rows_, cols + 3)
    bars = fig.add_subplot(grid[:, :3])
    width = 0.8 / max(1, len(planners))
    rates = {(s["planner"], s["family"]): s for s in result.summary}
    for k, p in enumerate(planners):
        color = tuple(c / 255 for c in PLANNERS[p].color) if p in PLANNERS else None
        ys, lo, hi = [], [], []
        for f in families:
            s = rates.get((p, f))
            r = s["success_rate"] if s and s["success_rate"] is not None else math.nan
            ys.append(100 * r)
            lo.append(100 * (r - s["success_low"]) if s and s["success_low"] is not None else 0.0)
            hi.append(100 * (s["success_high"] - r) if s and s["success_high"] is not None else 0.0)
        xs = np.arange(len(families)) + (k - (len(planners) - 1) / 2) * width
        bars.barh(xs, ys, height=width, xerr=[lo, hi], color=color, label=p, error_kw={"lw": 0.6})
    bars.set_yticks(np.arange(len(families)), families, fontsize=7)
    bars.invert_yaxis()
    bars.set_xlim(0, 100)
    bars.set_xlabel("goal reached, % of solvable scenes (95 % interval)")
    bars.legend(fontsize=7, loc="lower right")
    bars.grid(True, axis="x", alpha=0.3)
    for n, r in enumerate(shown):
        ax = fig.add_subplot(grid[n // cols, 3 + n % cols])
        item = result.items.get(r["scene"])
        if item is not None:
            scene = item.scene
            for o in scene.obstacles:
                ax.add_patch(Circle((o.x, o.y), max(o.radius, 0.4), color="0.35", lw=0))
            trail = result.paths.get((r["scene"], r["planner"]))
            if trail is not None:
                ax.plot(trail[:, 0], trail[:, 1], lw=0.8, color=tuple(c / 255 for c in PLANNERS[r["planner"]].color))
            ax.plot(*scene.start, "o", ms=3, color="black")
            ax.plot(*scene.goal, "*", ms=6, color="gold", mec="black", mew=0.4)
            ax.set_xlim(scene.bounds[0], scene.bounds[1])
            ax.set_ylim(scene.bounds[2], scene.bounds[3])
        if r["final_x_m"] is not None:
            ax.plot(r["final_x_m"], r["final_y_m"], "x", ms=6, mew=1.5, color="red")
        ax.set_title(f"{r['scene']}\n{r['outcome']}", fontsize=6)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    solvable = sum(1 for r in result.runs if r["planner"] == planner and r["solvable"])
    where = " (right)" if shown else ""  # the thumbnails' panel is there only when a scene failed
    fig.suptitle(f"apf-viz sweep: {len(result.items)} scenes, {len(result.runs)} flights; {planner} failed on"
                 f" {len(failed)} of {solvable} solvable scenes{where}", fontsize=9)  # fmt: skip
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
