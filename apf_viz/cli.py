"""The command line: ``apf-viz [serve] | run | compare | scenes | sweep | bench | clutter | import``.

Every command exits 0 after a simulation whatever its outcome, and 2 for bad input (a
bad scene file, an unknown planner or parameter) with one line on stderr that names
the file or option, the key and the problem. A scene argument is a path if that file
exists, else the name of a shipped scene (``apf-viz scenes`` lists them). Repeated
flags accumulate: ``--set k_r=950 --set sim.t_max=60`` applies both, in order.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import stat
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from apf_viz.checks import ParamError, brief, printable
from apf_viz.flight import outcomes
from apf_viz.flight.flightlog import event_words
from apf_viz.flight.simulation import Outcome, RunResult, Simulation, Vehicle, make_vehicle, sim_params
from apf_viz.output import export
from apf_viz.planning import PLANNERS, UnknownPlanner, choose_planner, get_planner
from apf_viz.studies.families import load_scene
from apf_viz.worlds import params
from apf_viz.worlds import scene as scenes
from apf_viz.worlds.params import SimParams

SceneArg = Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="SCENE")]
"""A scene file, or a shipped scene's name (``paper_fig7``)."""
Sets = Annotated[tuple[tuple[str, ...], ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="KEY=VALUE")]
"""``--set`` given any number of times, each with one or more ``KEY=VALUE`` pairs."""


class UsageError(ValueError):
    """Bad input on the command line: reported in one line, exit status 2."""


@dataclass(frozen=True)
class Run:
    """Fly one planner on a scene; print a summary; optionally write the trajectory."""

    scene: SceneArg
    """Scene file (TOML), or a shipped scene's name (apf-viz scenes lists them)."""
    planner: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="")] = None
    """A planner's name (apf-viz scenes and the README list them; default: the scene's [planner] name, else
    virtual)."""
    set: Sets = ()
    """Parameter overrides, repeatable: a planner gain (k_r=900) or TABLE.KEY with TABLE one of planner, quadrotor,
    controller, sim (sim.dt=0.0005)."""
    out: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Write the trajectory here: .csv (header row with units) or .json (with scene and parameters)."""
    video: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Write the flight seen from above as a video: .mp4 or .gif (a progress bar on stderr)."""
    video_rate: Annotated[float | None, tyro.conf.arg(metavar="N", help_behavior_hint="")] = None
    """Frames per simulated second of the video (default 20 for MP4, 5 for GIF; at least 5 and 2)."""
    video_speed: Annotated[float, tyro.conf.arg(metavar="X")] = 1.0
    """Simulated seconds per second of video (1: real time)."""
    json: bool = False
    """Print the summary as one JSON object."""


@dataclass(frozen=True)
class Compare:
    """Fly every planner on a scene at once; print a table; optionally draw a figure."""

    scene: SceneArg
    """Scene file (TOML), or a shipped scene's name."""
    planner: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="NAME")] = ()
    """Fly only these planners, repeatable (default: every planner)."""
    set: Sets = ()
    """Parameter overrides, repeatable, applied to every planner that uses the key."""
    out: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Write every planner's trajectory here (.csv or .json)."""
    figure: Annotated[Path | None, tyro.conf.arg(metavar="FILE.png", help_behavior_hint="(optional)")] = None
    """Draw a top-down figure of the paths (PNG), as in the paper's Figs. 7-9."""
    video: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Write the flights seen from above as a video: .mp4 or .gif (a progress bar on stderr)."""
    video_rate: Annotated[float | None, tyro.conf.arg(metavar="N", help_behavior_hint="")] = None
    """Frames per simulated second of the video (default 20 for MP4, 5 for GIF; at least 5 and 2)."""
    video_speed: Annotated[float, tyro.conf.arg(metavar="X")] = 1.0
    """Simulated seconds per second of video (1: real time)."""
    json: bool = False
    """Print a JSON list of summaries."""


@dataclass(frozen=True)
class Scenes:
    """List the shipped scenes: name, title and the outcomes each states."""

    json: bool = False
    """Print them as a JSON list of {"name", "title", "outcomes"}."""


@dataclass(frozen=True)
class Bench:
    """Benchmarks: simulated-to-wall-clock ratio of the headless core."""

    json: bool = False
    """Print the figures as one JSON object."""
    repeat: int = 3
    """Timed repetitions of each figure (the best is reported)."""
    view: bool = False
    """Also the browser app's figures: frames/s, surface latency, bytes/s (needs Chromium and Playwright, the
    view extra)."""
    tiny: bool = False
    """Tiny cases (2 s flights, 16 vehicles, 32x32 grids): a smoke run that checks every figure runs; its
    numbers mean nothing."""
    browser_nice: int = 10
    """With --view: the nice value (0-19) the browser's session runs at; 0 leaves it as
    started. Headless Chromium renders WebGL in software on the server's own cores."""
    load: Annotated[int, tyro.conf.arg(metavar="N")] = 0
    """With --view: N busy processes (a core's worth of pure Python each) spin beside the app while the view's
    figures are measured; all are ended with the run."""
    only: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="FIGURE")] = ()
    """Measure only these figures, repeatable (flip_study, soak, big_upload_memory, single_rtf...; default: all)."""


@dataclass(frozen=True)
class Clutter:
    """Write a scene of random obstacles, reproducible from its seed."""

    out: Annotated[Path, tyro.conf.arg(metavar="FILE")]
    """Scene file to write (TOML)."""
    seed: int = 7
    """Seed of the random generator."""
    count: int = 40
    """Number of obstacles."""


@dataclass(frozen=True)
class Import:
    """Write a scene file from a Gazebo/SDF world or a ROS map_server map (README, Bringing your own world)."""

    source: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="SOURCE")]
    """A Gazebo/SDF world (.world, .sdf) or a ROS map_server map (.yaml naming its PGM or PNG image)."""
    out: Annotated[Path, tyro.conf.arg(metavar="FILE.toml")]
    """Scene file to write (TOML)."""
    start: Annotated[tuple[float, float] | None, tyro.conf.arg(metavar="X Y", help_behavior_hint="(required)")] = None
    """Start position, m, in the source's frame (a map: the frame its origin is given in), before --scale."""
    goal: Annotated[tuple[float, float] | None, tyro.conf.arg(metavar="X Y", help_behavior_hint="(required)")] = None
    """Goal position, m, in the source's frame, before --scale."""
    scale: float = 1.0
    """Multiplies every length of the source: positions, radii, a map's resolution and origin."""
    name: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="")] = None
    """The scene's name (default: the source file's stem)."""


@dataclass(frozen=True)
class Serve:
    """Serve the browser app (what `apf-viz` with no arguments does)."""

    scene: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="SCENE")] = scenes.DEFAULT_SCENE
    """Scene file (TOML) or shipped scene's name to open."""
    host: str = "127.0.0.1"
    """Address to listen on: 127.0.0.1 is this machine only; 0.0.0.0 is every interface."""
    port: int = 8080
    """Port (if busy, the next free one is taken and printed)."""
    exports: Path = Path("exports")
    """Folder that trajectory and screenshot exports are written to."""
    planner: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="")] = None
    """Planner to fly first (default: the scene's [planner] name, else virtual)."""
    compare: bool = False
    """Start in compare mode: every planner flies at once."""


@dataclass(frozen=True)
class Sweep:
    """Fly many scenes with every planner: which scenes were solvable, how often and where each planner is trapped.

    Scenes are scene files, folders of them, shipped scenes' names, generated scenes' ids (clutter-s0007) and
    --family NAME[:KEY=VALUE,...] (each --seeds scenes); with none, every family. Families: clutter (count,
    radius_min, radius_max, spacing, keep_clear), pair (gap, radius, tilt, rotation), row (count, gap, radius,
    tilt), cup (width, depth, radius, spacing, orientation), wall (opening, radius, spacing, tilt), corridor
    (width, length, radius, spacing, tilt), zigzag (walls, opening, radius, spacing), enclosure (cell, fill, smooth),
    maze (rows, cols, cell, radius, loops), forest (count, radius_min, radius_max, spacing, keep_clear); a value is a
    number or LOW..HIGH (apf-viz sweep --families lists the defaults)."""

    scenes: Annotated[tuple[str, ...], tyro.conf.Positional, tyro.conf.arg(metavar="SCENE")] = ()
    """Scene files, folders of .toml files, shipped scenes' names or generated scenes' ids."""
    family: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="NAME[:KEY=VALUE,...]")] = ()
    """A generated family, repeatable: clutter:count=40, pair:gap=8..12..."""
    seeds: int = 20
    """Scenes per family: seeds FIRST-SEED .. FIRST-SEED + SEEDS - 1."""
    first_seed: int = 0
    """The first seed of each family."""
    planner: Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="NAME")] = ()
    """Fly only these planners, repeatable (default: every planner)."""
    set: Sets = ()
    """Parameter overrides, repeatable, applied to every planner that uses the key."""
    margin: float = 0.5
    """Room kept round the airframe when checking for a collision-free path, m."""
    workers: Annotated[int | None, tyro.conf.arg(metavar="N", help_behavior_hint="")] = None
    """Local worker processes (default: the core count; 1 flies in this process)."""
    scheduler: Annotated[str | None, tyro.conf.arg(metavar="ADDRESS", help_behavior_hint="(optional)")] = None
    """A Dask distributed scheduler (tcp://HOST:8786), or 'local' for a LocalCluster here (needs apf-viz[cluster])."""
    out: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Write the runs here, .csv or .json, as they finish and at the end."""
    resume: Annotated[Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="(optional)")] = None
    """Keep the runs of this file (a sweep's --out) and fly only the others."""
    figure: Annotated[Path | None, tyro.conf.arg(metavar="FILE.png", help_behavior_hint="")] = None
    """Draw the success rates per family and planner, and the failed scenes of one planner (PNG)."""
    figure_planner: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="")] = None
    """The planner whose failed scenes the figure shows (default: the last planner flown)."""
    scenes_dir: Annotated[Path | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="(optional)")] = None
    """Write the generated scenes here as ID.toml (a failure can then be opened in the app)."""
    strict: bool = False
    """A scene file that fails to load is an error (exit 2), not a line under the table."""
    families: bool = False
    """List the families with their keys and defaults, and stop."""
    json: bool = False
    """Print {"schema": 1, "runs": [...], "summary": [...], "errors": [...]} (no progress bar)."""


Command = (
    Annotated[Run, tyro.conf.subcommand("run")]
    | Annotated[Compare, tyro.conf.subcommand("compare")]
    | Annotated[Scenes, tyro.conf.subcommand("scenes")]
    | Annotated[Sweep, tyro.conf.subcommand("sweep")]
    | Annotated[Bench, tyro.conf.subcommand("bench")]
    | Annotated[Clutter, tyro.conf.subcommand("clutter")]
    | Annotated[Import, tyro.conf.subcommand("import")]
    | Annotated[Serve, tyro.conf.subcommand("serve")]
)


SUBCOMMANDS: tuple[str, ...] = ("run", "compare", "scenes", "sweep", "bench", "clutter", "import", "serve")
"""The commands' names; a command line that starts with none of them is ``serve``'s."""


def parse_sets(items: Iterable[str]) -> dict[str, dict[str, float | int]]:
    """``KEY=VALUE`` overrides by table, in order (a key given twice keeps the last);
    bare keys are planner parameters. Each value is read by :func:`apf_viz.worlds.params.parse`
    and each table checked as a whole, so a bad key, value or combination is refused
    here, before anything flies."""
    out: dict[str, dict[str, float | int]] = {}
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key:
            raise UsageError(f"--set {_short(item)}: expected KEY=VALUE")
        table, dot, name = key.rpartition(".")
        table = table if dot else "planner"
        try:
            cls = params.table_of(table)
        except ParamError as e:
            raise UsageError(f"--set {_short(item)}: unknown table {_short(table)!r} ({e.problem})") from None
        try:
            params.kind_of(cls, name)
        except ParamError as e:
            known = e.problem.removeprefix("unknown parameter ")
            raise UsageError(f"--set {_short(item)}: unknown {table} parameter {_short(name)!r} {known}") from None
        try:
            out.setdefault(table, {})[name] = params.parse(cls, name, text)
        except ParamError as e:
            raise UsageError(f"--set {_short(item)}: {e}") from None
    for table, values in out.items():  # ranges, and constraints between fields
        try:
            params.override(params.table_of(table)(), values)
        except ParamError as e:
            prefix = "" if table == "planner" else f"{table}."
            given = " ".join(f"{prefix}{k}={v}" for k, v in values.items())
            raise UsageError(f"--set {given}: {e}") from None
    return out


def _short(text: str, limit: int = 60) -> str:
    """``text`` cut to ``limit`` characters: an error line stays short."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _flat(sets: Iterable[Iterable[str]]) -> list[str]:
    """The pairs of every ``--set``, in the order given."""
    return [pair for group in sets for pair in group]


def _vehicle(scene: scenes.Scene, planner: str, sets: dict[str, dict], *, strict: bool) -> Vehicle:
    spec = get_planner(planner)
    planner_sets = dict(sets.get("planner", {}))
    for key in list(planner_sets):
        if key not in spec.uses:
            if strict:
                uses = ", ".join(spec.uses)
                raise UsageError(f"--set {key}: planner {planner!r} does not use {key} (it uses: {uses})")
            del planner_sets[key]
    try:
        return make_vehicle(scene, planner, {**sets, "planner": planner_sets})
    except ParamError as e:
        raise UsageError(f"--set: {e}") from None


def _sim(scene: scenes.Scene, sets: dict[str, dict]) -> SimParams:
    try:
        return sim_params(scene, sets.get("sim"))
    except ParamError as e:
        raise UsageError(f"--set sim: {e}") from None


def _replay(scene_ref: str, scene: scenes.Scene, planners: list[str], sets: dict[str, dict],
            compare: bool) -> tuple[list[RunResult], scenes.Scene]:  # fmt: skip
    """Fly ``scene``'s ``[[edits]]`` at their times, as the app made them
    (:func:`apf_viz.flight.flightlog.replay_flight`), with the ``--set`` overrides over the
    scene's: the results (their scene ``scene``) and the scene with each edit at the
    time it was made (an edit listed after the flight ended is made when it ended)."""
    from apf_viz.flight.flightlog import replay_flight

    tables = {t: {**dict(scene.overrides.get(t, {})), **sets.get(t, {})} for t in {*scene.overrides, *sets}}
    flown = dataclasses.replace(scene, overrides={t: v for t, v in tables.items() if v})
    try:
        flight = replay_flight(flown, planners, compare=compare)
    except ParamError as e:
        raise UsageError(f"{brief(scene_ref)}: planner.{e.key}: {e.problem}") from None
    except ValueError as e:  # an edit the world refuses once the --set overrides apply
        raise UsageError(f"{brief(scene_ref)}: edits: {e}") from None
    results = [dataclasses.replace(r, vehicle=dataclasses.replace(r.vehicle, scene=scene)) for r in flight.results()]
    return results, dataclasses.replace(scene, edits=tuple(flight.edits))


def _flown(scene_ref: str, scene: scenes.Scene, vehicles: list[Vehicle], sim: SimParams, sets: dict[str, dict],
           compare: bool, *, refuse: bool) -> tuple[list[RunResult], scenes.Scene]:  # fmt: skip
    """The flight of ``vehicles``: replayed edit for edit if ``scene`` has ``[[edits]]``.
    A planner that cannot be built for the scene (more discs than
    :data:`apf_viz.planning.MAX_DISCS`, a grid beyond its limit) is a run with the outcome
    ``refused``; with ``refuse`` (``run``: the one planner asked for) it is an error
    naming the scene, the parameter and the planner."""
    if scene.edits:
        results, flown = _replay(scene_ref, scene, [v.planner for v in vehicles], sets, compare)
    else:
        results, flown = Simulation(vehicles, sim).run(), scene
    for r in results if refuse else ():
        if r.outcome is Outcome.REFUSED:
            raise UsageError(f"{brief(scene_ref)}: {r.reason} (planner {r.vehicle.planner})")
    return results, flown


def _check_video(path: Path | None, rate: float | None, speed: float) -> None:
    """Refuse a video path or rate before anything is simulated."""
    if path is None:
        return
    from apf_viz.output import video

    _check_output("--video", path, video.FORMATS)
    suffix = path.suffix.lower()
    low = video.MIN_RATE[suffix]
    if rate is not None and not (math.isfinite(rate) and low <= rate <= 120):
        raise UsageError(f"--video-rate: a {suffix} video takes {low:g} to 120 frames a simulated second, got {rate:g}")
    if not (math.isfinite(speed) and 0.01 <= speed <= 100):
        raise UsageError(f"--video-speed: must be in 0.01..100 simulated seconds per second of video, got {speed:g}")


def _write_video(path: Path, scene: scenes.Scene, results: list[RunResult], rate: float | None, speed: float,
                 map_planner: str) -> None:  # fmt: skip
    """Write the video (a progress bar, then one line saying what was written, on stderr)."""
    from apf_viz.output import video

    try:
        info = video.write_video(path, scene, results, map_planner=map_planner, rate=rate, speed=speed)
    except OSError as e:
        raise UsageError(f"--video {brief(str(path))}: cannot write: {e.strerror or e}") from None
    w, h = info.size
    print(f"apf-viz: wrote {brief(str(path))}: {info.frames} frames, {info.rate:g} per simulated second over"
          f" {info.duration_s:.2f} s, played at {info.fps:g} frames/s, {w} x {h} px, in {info.wall_s:.1f} s",
          file=sys.stderr)  # fmt: skip


def _planner(name: str | None, scene: scenes.Scene) -> str:
    try:
        return choose_planner(name, scene.planner).name
    except UnknownPlanner as e:
        raise UsageError(f"--planner: {e}") from None


def _describe(r: RunResult) -> str:
    where = f"({r.final_position[0]:.2f}, {r.final_position[1]:.2f})"
    speed = float(math.hypot(r["vx"][-1], r["vy"][-1])) if len(r.trajectory) else 0.0
    return {
        "goal": f"goal: reached in {r.time_s:.2f} s",
        "local_minimum": f"local_minimum: {outcomes.trapped(r.final_position[:2], speed, r.events, 2)},"
        f" after {r.time_s:.2f} s",
        "collision": f"collision at {where} after {r.time_s:.2f} s",
        "out_of_bounds": f"out_of_bounds: left the world at {where} after {r.time_s:.2f} s",
        "diverged": f"diverged at {where} after {r.time_s:.2f} s",
        "timeout": f"timeout: still flying at {r.time_s:.2f} s, at {where}",
        "no_path": f"no_path: no way to the goal on its map, found at {where} after {r.time_s:.2f} s",
        "refused": f"refused: {r.reason}",
        "running": "running",
    }[r.outcome.value]


def _clearance(r: RunResult, unit: bool = True) -> str:
    if not math.isfinite(r.min_clearance_m):
        return "none (no obstacles)" if unit else "none"
    return f"{r.min_clearance_m:.2f}" + (" m" if unit else "")


def print_summary(r: RunResult) -> None:
    x, y, z = r.final_position
    lines = [
        f"{r.vehicle.scene.name}: {r.vehicle.planner}, {PLANNERS[r.vehicle.planner].title}",
        f"  outcome         {_describe(r)}",
        f"  path length     {r.path_length_m:.2f} m",
        f"  min clearance   {_clearance(r)}",
        f"  max tilt        {r.max_tilt_deg:.2f} deg",
        f"  final position  ({x:.2f}, {y:.2f}, {z:.2f}) m",
        f"  physics steps   {r.steps}",
    ]
    for e in r.events:
        lines.append(f"  {e.t:8.2f} s      {event_words(e)}")
    print("\n".join(lines))


def print_table(results: list[RunResult]) -> None:
    print(results[0].vehicle.scene.name)
    head = (
        f"{'planner':<9} {'outcome':<14} {'time [s]':>8} {'path [m]':>9} {'clearance [m]':>13} {'tilt [deg]':>10}"
        f" {'steps':>7}  final (x, y, z) [m]"
    )
    print(head)
    print("-" * len(head))
    for r in results:
        x, y, z = r.final_position
        if r.outcome is Outcome.REFUSED:  # not flown: the reason in place of the figures
            print(f"{r.vehicle.planner:<9} {r.outcome.value:<14} {r.reason}")
            continue
        print(
            f"{r.vehicle.planner:<9} {r.outcome.value:<14} {r.time_s:>8.2f} {r.path_length_m:>9.2f}"
            f" {_clearance(r, unit=False):>13} {r.max_tilt_deg:>10.2f} {r.steps:>7}  ({x:.2f}, {y:.2f}, {z:.2f})"
        )


def _check_output(option: str, path: Path | None, suffixes: tuple[str, ...] | None) -> None:
    """Refuse an output path before the simulation rather than after it: an unknown
    format (``suffixes``; ``None`` takes any), a folder that does not exist, a name the
    file system refuses (too long), anything but a regular file where the path points
    (a directory, a FIFO, a device, a socket: refused before it is opened, since a FIFO
    would block for ever), a symbolic link to nothing, or a file that cannot be written.
    A link to a regular file is written through, as a shell's ``>`` does."""
    if path is None:
        return
    shown_path = brief(str(path))
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise UsageError(
            f"{option} {shown_path}: unknown format {brief(path.suffix, 20)!r} (use {' or '.join(suffixes)})"
        )
    try:
        if path.is_symlink() and not path.exists():
            raise UsageError(f"{option} {shown_path}: a symbolic link to a missing file ({brief(os.readlink(path))})")
        if not path.parent.is_dir():
            raise UsageError(f"{option} {shown_path}: no such directory {brief(str(path.parent))!r}")
        existed = path.exists()
        if existed and not stat.S_ISREG(path.stat().st_mode):
            raise UsageError(f"{option} {shown_path}: {scenes.special_kind(path.stat().st_mode)}, not a regular file")
        # Can it be written? Opened to append, nothing written (made and removed if new).
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
        os.close(fd)
    except OSError as e:
        raise UsageError(f"{option} {shown_path}: cannot write: {e.strerror or e}") from None
    if not existed:
        path.unlink(missing_ok=True)


def _write(path: Path, results: list[RunResult], sim: SimParams) -> None:
    try:
        export.write_trajectory(path, results, sim)
    except OSError as e:
        raise UsageError(f"--out {brief(str(path))}: cannot write: {e.strerror or e}") from None


def run(cmd: Run) -> None:
    scene = load_scene(cmd.scene)
    planner = _planner(cmd.planner, scene)
    sets = parse_sets(_flat(cmd.set))
    vehicle = _vehicle(scene, planner, sets, strict=True)
    sim = _sim(scene, sets)
    _check_output("--out", cmd.out, export.TRAJECTORY_FORMATS)
    _check_video(cmd.video, cmd.video_rate, cmd.video_speed)
    (result,), flown = _flown(cmd.scene, scene, [vehicle], sim, sets, False, refuse=True)
    if cmd.out is not None:
        _write(cmd.out, [result], sim)
    if cmd.video is not None:
        _write_video(cmd.video, flown, [result], cmd.video_rate, cmd.video_speed, planner)
    if cmd.json:
        print(json.dumps(result.summary(), allow_nan=False))
    else:
        print_summary(result)


def compare(cmd: Compare) -> None:
    scene = load_scene(cmd.scene)
    names = list(dict.fromkeys(_planner(name, scene) for name in cmd.planner)) or list(PLANNERS)
    sets = parse_sets(_flat(cmd.set))
    for key in sets.get("planner", {}):
        if not any(key in PLANNERS[name].uses for name in names):
            raise UsageError(f"--set {key}: no planner flown uses {key}")
    vehicles = [_vehicle(scene, name, sets, strict=False) for name in names]
    sim = _sim(scene, sets)
    _check_output("--out", cmd.out, export.TRAJECTORY_FORMATS)
    _check_output("--figure", cmd.figure, (".png",))
    _check_video(cmd.video, cmd.video_rate, cmd.video_speed)
    results, flown = _flown(cmd.scene, scene, vehicles, sim, sets, True, refuse=False)
    if cmd.out is not None:
        _write(cmd.out, results, sim)
    if cmd.video is not None:
        chosen = scene.planner if scene.planner in names else names[0]
        _write_video(cmd.video, flown, results, cmd.video_rate, cmd.video_speed, chosen)
    if cmd.figure is not None:
        try:
            export.figure(results, cmd.figure)
        except OSError as e:
            raise UsageError(f"--figure {brief(str(cmd.figure))}: cannot write: {e.strerror or e}") from None
    if cmd.json:
        print(json.dumps([r.summary() for r in results], allow_nan=False))
    else:
        print_table(results)


def list_scenes(cmd: Scenes) -> None:
    rows = []
    for name, path in scenes.shipped().items():
        scene = scenes.load(path)
        rows.append({"name": name, "title": scene.name, "outcomes": scenes.stated_outcomes(scene)})
    if cmd.json:
        print(json.dumps(rows))
        return
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        print(f"{r['name']:<{width}}  {r['title']}")
        stated = ", ".join(f"{p}={o}" for p, o in r["outcomes"].items())
        print(f"{'':<{width}}  {stated}")


def run_sweep(cmd: Sweep) -> None:
    from apf_viz.studies import families as fams
    from apf_viz.studies import sweep as sweeps

    if cmd.families:
        print(fams.describe())
        return
    if cmd.workers is not None and cmd.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {cmd.workers}")
    if not 0 <= cmd.margin <= 10:
        raise UsageError(f"--margin: must be in 0..10 m, got {cmd.margin}")
    if not 0 <= cmd.seeds <= 100_000 or cmd.first_seed < 0:
        raise UsageError(f"--seeds must be in 0..100000 and --first-seed >= 0, got {cmd.seeds} and {cmd.first_seed}")
    planners = [_planner(name, _NO_SCENE) for name in cmd.planner] or None
    sets = parse_sets(_flat(cmd.set))
    for key in sets.get("planner", {}):
        if not any(key in PLANNERS[name].uses for name in planners or PLANNERS):
            raise UsageError(f"--set {key}: no planner flown uses {key}")
    _check_output("--out", cmd.out, (".csv", ".json"))
    _check_output("--figure", cmd.figure, (".png",))
    if cmd.figure_planner is not None:
        _planner(cmd.figure_planner, _NO_SCENE)
    try:
        specs = [fams.parse_spec(text) for text in cmd.family]
        result = sweeps.sweep(cmd.scenes, [s.label for s in specs], seeds=cmd.seeds, first_seed=cmd.first_seed,
                              planners=planners, overrides=sets, margin=cmd.margin, workers=cmd.workers,
                              scheduler=cmd.scheduler, out=cmd.out, resume=cmd.resume, strict=cmd.strict,
                              progress=not cmd.json)  # fmt: skip
    except (fams.FamilyError, sweeps.SweepError) as e:
        raise UsageError(str(e)) from None
    if cmd.scenes_dir is not None:
        try:
            sweeps.write_scenes(result.items.values(), cmd.scenes_dir)
        except OSError as e:
            raise UsageError(f"--scenes-dir {cmd.scenes_dir}: cannot write: {e.strerror or e}") from None
    if cmd.figure is not None:
        try:
            sweeps.figure(result, cmd.figure, cmd.figure_planner)
        except OSError as e:
            raise UsageError(f"--figure {cmd.figure}: cannot write: {e.strerror or e}") from None
    if cmd.json:
        print(json.dumps(result.to_json(), allow_nan=False))
    else:
        print(sweeps.table(result))


_NO_SCENE = scenes.Scene(name="-", bounds=(0.0, 1.0, 0.0, 1.0), start=(0.0, 0.0), goal=(1.0, 1.0))
"""A scene that names no planner: :func:`_planner` then checks a name alone."""


def bench(cmd: Bench) -> None:
    from apf_viz.studies import bench as benchmarks

    if cmd.repeat < 1:
        raise UsageError(f"--repeat: must be >= 1, got {cmd.repeat}")
    if not 0 <= cmd.browser_nice <= 19:
        raise UsageError(f"--browser-nice: must be in 0..19, got {cmd.browser_nice}")
    if not 0 <= cmd.load <= 64:
        raise UsageError(f"--load: must be in 0..64, got {cmd.load}")
    if cmd.load and not cmd.view:
        raise UsageError("--load: only with --view (the busy processes spin beside the app)")
    if cmd.view:
        from apf_viz.app import bench as view_benchmarks

        try:
            view_benchmarks.main(json_output=cmd.json, repeat=cmd.repeat, browser_nice=cmd.browser_nice, load=cmd.load)
        except (ImportError, RuntimeError) as e:
            raise UsageError(f"--view: {e}") from None
        return
    figures = None
    if cmd.only:
        unknown = [name for name in cmd.only if name not in benchmarks.FIGURES]
        if unknown:
            raise UsageError(f"--only {brief(unknown[0], 60)}: unknown figure (known: {', '.join(benchmarks.FIGURES)})")
        figures = {name: benchmarks.FIGURES[name] for name in cmd.only}
    benchmarks.main(json_output=cmd.json, repeat=cmd.repeat, figures=figures,
                    size=benchmarks.TINY if cmd.tiny else benchmarks.FULL)  # fmt: skip


def clutter(cmd: Clutter) -> None:
    if not 0 <= cmd.count <= 1000:
        raise UsageError(f"--count: must be in 0..1000 (the 100 m world holds about 300), got {cmd.count}")
    if cmd.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {cmd.seed}")
    _check_output("--out", cmd.out, None)
    scene = scenes.random_clutter(cmd.seed, cmd.count)
    try:
        scenes.save(scene, cmd.out)
    except OSError as e:
        raise UsageError(f"--out {brief(str(cmd.out))}: cannot write: {e.strerror or e}") from None
    print(f"wrote {cmd.out}: {len(scene.obstacles)} obstacles, seed {cmd.seed}")


def import_source(cmd: Import) -> None:
    from apf_viz.worlds import importer

    kind = importer.kind_of(cmd.source)  # an unknown format: one line, before anything else
    if not (math.isfinite(cmd.scale) and cmd.scale > 0):
        raise UsageError(f"--scale: must be a finite number > 0, got {cmd.scale!r}")
    frame = "the world's frame" if kind == "sdf" else "the map's frame (where its origin is given)"
    for option, value in (("--start", cmd.start), ("--goal", cmd.goal)):
        if value is None:
            raise UsageError(f"{option}: missing: {'an SDF world' if kind == 'sdf' else 'a map'} names no start or"
                             f" goal; give {option} X Y (m, in {frame}, before --scale)")  # fmt: skip
    assert cmd.start is not None and cmd.goal is not None
    _check_output("--out", cmd.out, (".toml",))
    done = importer.import_source(cmd.source, cmd.start, cmd.goal, scale=cmd.scale, name=cmd.name)
    try:
        importer.write_scene(done.text, cmd.out)
    except OSError as e:
        raise UsageError(f"--out {brief(str(cmd.out))}: cannot write: {e.strerror or e}") from None
    print(f"wrote {cmd.out}: {done.summary}")
    if done.warning:
        print(f"apf-viz: warning: {printable(done.warning)}", file=sys.stderr)


def serve(cmd: Serve) -> None:
    if cmd.planner is not None and cmd.planner not in PLANNERS:
        raise UsageError(f"--planner: {UnknownPlanner(cmd.planner)}")
    if not 0 <= cmd.port <= 65535:
        raise UsageError(f"--port: must be in 0..65535, got {cmd.port}")
    scenes.load(cmd.scene)  # a bad file: one line and exit 2, before the server starts
    from apf_viz.app.server import check_exports
    from apf_viz.app.server import serve as serve_app

    try:  # at start, not at the first export
        check_exports(cmd.exports)
    except OSError as e:
        raise UsageError(f"--exports {brief(str(cmd.exports))}: exports cannot be written there: {e}") from None

    try:
        serve_app(cmd.scene, host=cmd.host, port=cmd.port, exports=cmd.exports, planner=cmd.planner,
                  compare=cmd.compare)  # fmt: skip
    except OSError as e:
        raise UsageError(f"--host {cmd.host} --port {cmd.port}: cannot serve: {e.strerror or e}") from None


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``apf-viz`` console script; no arguments serves the app."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help")):
        argv = ["serve", *argv]  # the default command, its options and scene without the word
    cmd = tyro.cli(Command, args=argv, prog="apf-viz", config=(tyro.conf.FlagCreatePairsOff,))
    handlers = {Run: run, Compare: compare, Scenes: list_scenes, Sweep: run_sweep, Bench: bench, Clutter: clutter,
                Import: import_source, Serve: serve}  # fmt: skip
    try:
        handlers[type(cmd)](cmd)
    except (scenes.SceneError, UsageError) as e:
        print(f"apf-viz: error: {printable(str(e))}", file=sys.stderr)
        raise SystemExit(2) from None
    except BrokenPipeError:  # the reader went away (`apf-viz scenes | head`)
        sys.stderr.close()
        raise SystemExit(0) from None


if __name__ == "__main__":
    main()
