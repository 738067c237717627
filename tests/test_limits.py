"""Hostile input, huge scenes and faults (issue 12): each case ends in one short line
and exit 2, or is refused before it costs time or memory, and nothing is left half
done (a world replaced though the load was reported refused, a file written at a
link's target, a worker outliving its server).

The command line is driven in-process (:func:`apf_here`, as ``tests/test_cli.py``
does); the cases that blocked for ever before (a FIFO, a server that starts) run under
:func:`no_hang`, which turns a hang into a failure instead of a stuck suite.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from helpers import apf_here

from apf_viz.app.runner import Runner
from apf_viz.flight.simulation import Outcome
from apf_viz.planning import MAX_DISCS, get_planner, virtual_discs
from apf_viz.worlds import scene as sc

ROOT = Path(__file__).resolve().parent.parent
FIG7 = (ROOT / "scenes" / "paper_fig7.toml").read_text()
SHORT = 300
"""An error line is at most this long, characters (a 10 MB value gave a 10 MB line)."""


def refused(capsys, *args: str, words: tuple[str, ...] = ()) -> str:
    """Run ``apf-viz ARGS``; assert exit 2, one short line on stderr naming ``words``,
    nothing on stdout; return the line."""
    code, out, err = apf_here(capsys, *args)
    lines = err.strip().splitlines()
    assert code == 2, (code, err[-2000:])
    assert len(lines) == 1 and "Traceback" not in err, err[-2000:]
    assert len(lines[0]) <= SHORT, f"{len(lines[0])} characters: {lines[0][:200]}..."
    assert out == ""
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


@contextlib.contextmanager
def no_hang(seconds: float):
    """Fail (``TimeoutError`` in the main thread) if the block takes longer than
    ``seconds``: a blocking ``open`` of a FIFO is interrupted by the alarm."""

    def ring(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: it hangs")

    previous = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def scene_file(tmp_path: Path, text: str, name: str = "s.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def with_obstacles(points, radius: float = 0.5) -> str:
    """Fig. 7's file with these obstacles added."""
    return FIG7 + "".join(f"\n[[obstacles]]\nposition = [{x!r}, {y!r}]\nradius = {radius}\n" for x, y in points)


# --- 3. Parse errors of any depth or size: one line --------------------------------------


@pytest.mark.parametrize(
    "tail, words",
    [
        ("x = " + "[" * 500 + "]" * 500 + "\n", ("nested",)),  # RecursionError before
        ("x = " + "{a = " * 400 + "1" + "}" * 400 + "\n", ("nested",)),
        ("[" + ".".join(["k"] * 5000) + "]\n", ("dotted",)),  # 88 s and 2.4 GB before
    ],
    ids=["arrays-500-deep", "inline-tables-400-deep", "dotted-key-5000-parts"],
)
def test_deeply_nested_scene_files_are_refused_in_one_line(tail, words, tmp_path, capsys):
    path = scene_file(tmp_path, FIG7 + tail)
    t0 = time.perf_counter()
    refused(capsys, "run", path, words=(path, *words))
    assert time.perf_counter() - t0 < 10, "refused before it is parsed, not after minutes"


def test_an_integer_of_4301_digits_is_refused_in_one_line(tmp_path, capsys):
    path = scene_file(tmp_path, FIG7 + "\n[quadrotor]\nmass = " + "1" * 4301 + "\n")
    refused(capsys, "run", path, words=(path, "number"))


def test_a_wrong_typed_value_or_an_unknown_key_is_echoed_cut_short(tmp_path, capsys):
    huge = "x" * 200_000
    path = scene_file(tmp_path, FIG7.replace("altitude = 5.0", f'altitude = "{huge}"'))
    line = refused(capsys, "run", path, words=("world.altitude", "must be a number", "xxx"))
    assert "x" * 100 not in line
    path = scene_file(tmp_path, f'"{huge}" = 1\n' + FIG7)  # before: the key whole in the line
    line = refused(capsys, "run", path, words=("unknown key", "xxx"))
    assert "x" * 100 not in line
    path = scene_file(tmp_path, FIG7.replace("altitude = 5.0", f'{huge} = 5.0'))
    line = refused(capsys, "run", path, words=("world.xxx", "unknown key"))
    assert "x" * 100 not in line
    line = refused(capsys, "run", "paper_fig7", "--set", "k_r=" + "y" * 100_000, words=("k_r",))
    assert "y" * 100 not in line


def test_control_characters_from_a_file_are_escaped_in_the_error_line(tmp_path, capsys):
    # Found by the fuzz test: a key of "\x1e" (which splits lines) or an escape
    # sequence was printed raw.
    path = scene_file(tmp_path, FIG7 + '"\\u001e\\u001b[31m\\u2028" = 1\n')
    line = refused(capsys, "run", path, words=("unknown parameter", "\\x1e\\x1b[31m\\u2028"))
    assert line.isprintable()
    # A key of 200 separators: each escape is 6 characters, so one cut before the
    # escaping made a 366-character line.
    path = scene_file(tmp_path, '"' + "\\u2028" * 200 + '" = 1\n' + FIG7)
    line = refused(capsys, "run", path, words=("unknown key", "\\u2028"))
    assert line.isprintable()


# --- 2. Cost without a limit: refused before it starts -----------------------------------


def test_a_scene_of_100000_obstacles_is_refused_fast(tmp_path, capsys):
    # Before: numpy was asked for a 100,000 x 100,000 array (9.3 GiB), a MemoryError.
    compact = FIG7 + "\n" + "\n".join(f"[[obstacles]]\nposition = [{i % 90 + 5}, {i // 90 % 80 + 15}]"
                                      for i in range(100_000))  # fmt: skip
    path = scene_file(tmp_path, compact)
    t0 = time.perf_counter()
    refused(capsys, "run", path, words=(path, "bytes", "1 MiB"))
    with pytest.raises(sc.SceneError, match="obstacles"):  # under 1 MiB, inline: the count refuses it
        sc.loads(FIG7.replace("[[obstacles]]\nposition = [43.0, 50.0]\nradius = 0.5\n", "", 1).replace(
            "[[obstacles]]\nposition = [57.0, 50.0]\nradius = 0.5\n", "obstacles = [" + ",".join(
                f"{{position=[{i % 90 + 5},{i // 90 + 15}]}}" for i in range(sc.MAX_OBSTACLES + 1)) + "]\n", 1))
    assert time.perf_counter() - t0 < 10


def test_coincident_obstacles_are_refused_quickly(tmp_path, capsys):
    # Before: 3,000 stacked obstacles flew 0.5 simulated s in 68 s of wall time.
    t0 = time.perf_counter()
    path = scene_file(tmp_path, with_obstacles([(30.0, 30.0)] * 3000), "three_thousand.toml")
    with no_hang(60):
        refused(capsys, "run", path, words=(path, "obstacles"))
    path = scene_file(tmp_path, with_obstacles([(30.0, 30.0)] * 1500), "stacked.toml")
    with no_hang(60):
        refused(capsys, "run", path, words=(path, "obstacles[3].position", "coincident"))
    assert time.perf_counter() - t0 < 10


def test_a_field_of_more_discs_than_allowed_is_refused_before_the_flight(tmp_path, capsys):
    # 1,500 obstacles within a few metres, all distinct: 100 of Zhu's agents for each
    # neighbouring pair would be some 400,000 discs, beyond what a field may hold.
    cluster = [(30.0 + (i % 40) * 0.05, 30.0 + (i // 40) * 0.05) for i in range(1500)]
    path = scene_file(tmp_path, with_obstacles(cluster, radius=0.01))
    t0 = time.perf_counter()
    with no_hang(60):
        refused(capsys, "run", path, "--planner", "zhu", "--set", "zhu_agents=100",
                words=("zhu_agents", f"{MAX_DISCS:,}"))
    assert time.perf_counter() - t0 < 20
    # The paper's discs close neighbouring pairs only (fewer than three an obstacle): the
    # same cluster is within the virtual planner's limits, where every pair closer than
    # its robot width (1.1 million) was not.
    discs = virtual_discs(sc.load(path).obstacle_array(), get_planner("virtual").defaults)
    assert 1500 <= len(discs.radii) < 3 * 1500


def test_a_recording_or_physics_step_beyond_the_budget_is_refused(capsys):
    refused(capsys, "run", "paper_fig7", "--set", "sim.dt=1e-5", "sim.control_dt=1e-5", "sim.record_dt=1e-5",
            words=("physics steps",))  # fmt: skip  # some 24 GB of recording before
    refused(capsys, "run", "paper_fig7", "--set", "sim.t_max=3600", "sim.record_dt=0.005", words=("record_dt",))


# --- 3. Numbers and names the system refuses ---------------------------------------------


def test_a_set_value_that_overflows_is_refused_in_one_line(capsys):
    refused(capsys, "run", "paper_fig7", "--set", "sim.max_escapes=" + "9" * 400, words=("max_escapes", "too large"))
    refused(capsys, "run", "paper_fig7", "--set", "k_r=1" + "0" * 400, words=("k_r",))


def test_an_out_name_of_300_characters_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(capsys, "run", "paper_fig7", "--out", "t" * 300 + ".csv", words=("--out", "cannot write"))
    assert list(tmp_path.iterdir()) == []


def test_a_scene_name_the_file_system_refuses_is_one_line(capsys):
    refused(capsys, "run", "d/" + "s" * 300 + ".toml")


# --- 3-4. Special files: refused before they are opened ----------------------------------


def test_dev_zero_as_a_scene_is_refused(capsys):
    with no_hang(20):  # a MemoryError after reading for ever before
        refused(capsys, "run", "/dev/zero", words=("/dev/zero", "character device"))


def test_a_fifo_as_the_scene_is_refused_without_blocking(tmp_path, capsys):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    with no_hang(20):
        refused(capsys, "run", str(fifo), words=(str(fifo), "FIFO"))
        refused(capsys, "serve", str(fifo), "--port", "0", words=(str(fifo), "FIFO"))


@pytest.mark.parametrize("command", ["run", "compare", "clutter"])
def test_a_fifo_as_out_is_refused_without_blocking(command, tmp_path, capsys):
    fifo = tmp_path / "out.csv"
    os.mkfifo(fifo)
    if command == "clutter":
        args = ["clutter", "--out", str(fifo)]
    else:
        args = [command, "paper_fig7", "--set", "sim.t_max=1", "--out", str(fifo)]
    with no_hang(30):  # before: the run flew, then blocked for ever opening the FIFO
        refused(capsys, *args, words=("--out", "FIFO"))


def test_a_device_or_a_folder_as_out_is_refused(tmp_path, capsys):
    device = tmp_path / "null.csv"
    device.symlink_to("/dev/null")
    refused(capsys, "run", "paper_fig7", "--out", str(device), words=("--out", "character device"))
    folder = tmp_path / "x.csv"
    folder.mkdir()
    refused(capsys, "run", "paper_fig7", "--out", str(folder), words=("--out", "directory"))


def test_out_at_a_dangling_symlink_is_refused_and_nothing_is_written(tmp_path, capsys):
    link, target = tmp_path / "t.csv", tmp_path / "elsewhere.csv"
    link.symlink_to(target)
    refused(capsys, "run", "paper_fig7", "--set", "sim.t_max=1", "--out", str(link), words=("--out", "symbolic link"))
    assert link.is_symlink() and not target.exists(), "the link is kept and nothing appears at its target"


def test_out_through_a_link_to_a_regular_file_writes_the_file(tmp_path, capsys):
    target = tmp_path / "real.csv"
    target.write_text("")
    link = tmp_path / "t.csv"
    link.symlink_to(target)
    code, _, err = apf_here(capsys, "run", "paper_fig7", "--set", "sim.t_max=1", "--out", str(link))
    assert code == 0, err
    assert link.is_symlink() and target.read_text().startswith("planner,")


# --- 7. Smaller items --------------------------------------------------------------------


def test_an_empty_planner_name_is_refused(capsys):
    refused(capsys, "run", "paper_fig7", "--planner", "", words=("--planner", "unknown planner"))
    refused(capsys, "compare", "paper_fig7", "--planner", "", words=("--planner",))


@pytest.mark.parametrize(
    "obstacle, words",
    [
        ("position = [50.0, 97.0]\nradius = 2.0", ("goal.position", "could not stop there")),  # goal on its rim
        ("position = [50.0, 95.0]\nradius = 0.0", ("goal.position", "could not stop there")),  # zero radius at the goal
        ("position = [50.0, 95.3]\nradius = 0.0", ("goal.position", "could not stop there")),  # within the airframe
    ],
    ids=["goal-on-a-rim", "zero-radius-at-the-goal", "zero-radius-by-the-goal"],
)
def test_a_goal_the_vehicle_cannot_stop_at_is_refused(obstacle, words, tmp_path, capsys):
    # Before: accepted, and the flight ended 10 m short as a local minimum.
    path = scene_file(tmp_path, FIG7 + f"\n[[obstacles]]\n{obstacle}\n")
    refused(capsys, "run", path, words=(path, *words))


@pytest.mark.parametrize(
    "pair, key",
    [("k_a=1e300", "k_a"), ("quadrotor.mass=1e-300", "mass"), ("quadrotor.jx=1e-300", "jx"),
     ("controller.kp_att=1e300", "kp_att"), ("d_o=1e-300", "d_o")],
)  # fmt: skip
def test_gains_and_masses_no_run_could_use_are_refused(pair, key, tmp_path, capsys):
    # Before: a RuntimeWarning, and the vehicle never moved.
    refused(capsys, "run", "paper_fig7", "--set", pair, words=(key,))
    table, _, rest = pair.rpartition(".")
    name, _, value = rest.partition("=")
    path = scene_file(tmp_path, FIG7.replace('[planner]\nname = "virtual"', f"[{table or 'planner'}]\n{name} = {value}")
                      if table else FIG7 + f"{name} = {value}\n")  # fmt: skip
    refused(capsys, "run", path, words=(path, key))


def test_a_control_period_longer_than_the_flight_is_refused(capsys):
    # Before: control_dt = 3600 ran past t_max (one control period of an hour).
    refused(capsys, "run", "paper_fig7", "--set", "sim.control_dt=3600", "sim.record_dt=3600",
            words=("control_dt", "t_max"))  # fmt: skip


def test_a_tilt_limit_beyond_60_degrees_is_refused(capsys):
    refused(capsys, "run", "paper_fig7", "--set", "controller.max_tilt_deg=79", words=("max_tilt_deg", "60"))
    code, out, err = apf_here(capsys, "run", "paper_fig7", "--set", "controller.max_tilt_deg=60", "sim.t_max=1")
    assert code == 0, err


# --- 5. --set repeatable -----------------------------------------------------------------


def test_every_set_is_applied_in_order(capsys):
    # Before: `--set sim.t_max=1 --set k_r=900` kept only the last and flew 51 s.
    code, out, err = apf_here(capsys, "run", "paper_fig7", "--set", "sim.t_max=1", "--set", "k_r=900", "--json")
    assert code == 0, err
    assert json.loads(out)["time_s"] == 1.0
    code, out, err = apf_here(capsys, "run", "paper_fig7", "--set", "sim.t_max=1", "--set", "sim.t_max=2",
                              "--json")  # fmt: skip
    assert code == 0, err
    assert json.loads(out)["time_s"] == 2.0, "the later one wins"


# --- serve ---------------------------------------------------------------------------------


def test_serve_refuses_an_exports_folder_it_cannot_write_at_start(tmp_path, capsys):
    # Before: it started, and every export then failed.
    afile = tmp_path / "a-file"
    afile.write_text("")
    with no_hang(30):
        refused(capsys, "serve", "--port", "0", "--exports", "/proc/x", words=("--exports /proc/x",))
        refused(capsys, "serve", "--port", "0", "--exports", str(afile / "sub"), words=("--exports",))


@pytest.mark.parametrize("host, loopback", [("0", "127.0.0.1"), ("::", "[::1]")])
def test_a_server_on_every_interface_prints_the_loopback_address(host, loopback, tmp_path):
    # Before: --host 0 printed http://0:PORT and --host :: printed http://:::PORT.
    from apf_viz.app.server import App

    app = App(sc.load("paper_fig7"), host=host, port=0, exports=tmp_path)
    try:
        assert app.url == f"http://{loopback}:{app.port}"
    finally:
        app.stop()


# --- The runner never lies -----------------------------------------------------------------


def crowded_scene() -> sc.Scene:
    """1,500 distinct obstacles in a 2 m patch, flown by Zhu's planner with 100 agents a
    chain: more discs than a field may hold."""
    cluster = tuple(sc.Obstacle(30.0 + (i % 40) * 0.05, 30.0 + (i // 40) * 0.05, 0.01) for i in range(1500))
    return sc.Scene(name="crowded", bounds=(0.0, 100.0, 0.0, 100.0), start=(50.0, 5.0), goal=(50.0, 95.0),
                    obstacles=cluster, planner="zhu", overrides={"planner": {"zhu_agents": 100}})  # fmt: skip


def test_a_world_beyond_its_planners_limits_loads_and_the_planner_says_it_is_refused():
    # Before, the load itself was refused; now the world loads and the planner that cannot
    # be built for it is reported, in its status, as not flown (the others fly).
    runner = Runner(sc.load("paper_fig7"), planner="virtual", compare=True)
    runner.advance(1.0)
    t0 = time.perf_counter()
    with no_hang(60):
        runner.call(lambda r: r.load(crowded_scene(), "crowded"))
        runner.advance(0.5)
    assert time.perf_counter() - t0 < 30, "refused before the field is built"
    views = {v.planner: v for v in runner.snapshot.vehicles}
    assert runner.snapshot.scene.name == "crowded" and runner.snapshot.primary.planner == "zhu"
    assert views["zhu"].outcome is Outcome.REFUSED
    assert views["zhu"].message.startswith("Not flown") and "planner.zhu_agents" in views["zhu"].message
    assert views["modified"].outcome is Outcome.RUNNING and views["harmonic"].outcome is not Outcome.REFUSED


def test_a_load_the_runner_had_not_started_when_the_wait_ran_out_never_happens():
    # Before: the caller was told "the runner did not answer" and the world was
    # replaced all the same, a moment later.
    runner = Runner(sc.load("paper_fig7"), planner="virtual", playing=False)
    runner.start()
    started, release = threading.Event(), threading.Event()

    def hold(r: Runner) -> None:  # keeps the runner busy until released
        started.set()
        release.wait(30)

    try:
        busy = threading.Thread(target=lambda: runner.call(hold, timeout=30))
        busy.start()
        assert started.wait(30)
        loads = runner.snapshot.loads
        with pytest.raises(TimeoutError):
            runner.call(lambda r: r.load(sc.load("paper_fig9"), "fig9"), timeout=0.3)
        release.set()
        busy.join()
        runner.call(lambda r: None, timeout=30)  # every command queued before this one has been applied
        assert runner.world.loads == loads and runner.world.scene.name.startswith("Paper Fig. 7")
        runner.call(lambda r: r.load(sc.load("paper_fig9"), "fig9"), timeout=30)  # a load that runs is done
        assert runner.world.loads == loads + 1 and runner.world.scene.name.startswith("Paper Fig. 9")
        deadline = time.monotonic() + 10
        while runner.snapshot.loads != loads + 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert runner.snapshot.loads == loads + 1, "and announced"
    finally:
        release.set()
        runner.stop()


@pytest.fixture(scope="module")
def one_app(tmp_path_factory):
    """An app on Fig. 7, its runner driven by hand, shared by the upload cases."""
    from apf_viz.app.server import App

    app = App(sc.load("paper_fig7"), port=0, exports=tmp_path_factory.mktemp("exports"))
    yield app
    app.stop()


class _Client:
    """A viser client as the panels see it: its notifications, kept."""

    _ids = iter(range(1_000_000, 2_000_000))

    def __init__(self) -> None:
        self.notes: list[SimpleNamespace] = []
        self.client_id = next(self._ids)  # as viser's ClientHandle has

    def add_notification(self, title: str, body: str, **kwargs):
        note = SimpleNamespace(title=title, body=body, **kwargs)
        self.notes.append(note)
        return note


@pytest.mark.parametrize(
    "name, content, words",
    [
        ("deep.toml", (FIG7 + "x = " + "[" * 600 + "]" * 600 + "\n").encode(), "nested"),
        ("huge.toml", b"# " + b"x" * (3 << 20) + b"\n", "1 MiB"),
        ("latin1.toml", FIG7.encode() + b"# \xe9\xff\n", "UTF-8"),
        ("bigint.toml", (FIG7 + "\n[quadrotor]\nmass = 1" + "0" * 5000 + "\n").encode(), "number"),
        ("n" * 5000 + ".toml", b'name = 3\n', "missing"),
        ("many.toml", (FIG7 + "\n" + "\n".join(f"[[obstacles]]\nposition = [{i % 90 + 5}, {i // 90 + 1}]"
                                                for i in range(sc.MAX_OBSTACLES + 1))).encode(), "10,000"),  # fmt: skip
    ],
    ids=["deep", "huge", "latin1", "bigint", "long-name", "many"],
)
def test_a_hostile_upload_is_one_short_notification_and_the_world_is_unchanged(name, content, words, one_app):
    app = one_app
    client, before = _Client(), app.runner.snapshot
    options = tuple(app.panels.scene_pick.options)
    with no_hang(60):
        assert app.panels.upload_scene(name, content, client) is False
    final = client.notes[-1]
    assert final.title == "Scene not loaded" and words in final.body, final.body[:400]
    assert len(final.body) <= 300 and "Traceback" not in final.body
    with no_hang(60):
        app.runner.advance(0.1)
    assert app.runner.snapshot.loads == before.loads and app.runner.snapshot.scene.name == before.scene.name
    assert tuple(app.panels.scene_pick.options) == options, "not listed in the dropdown"


# --- Process hygiene -------------------------------------------------------------------------


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    """Is ``pid`` a process that has not exited (a zombie has)?"""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def _wait_idle(pid: int, timeout: float = 120.0) -> None:
    """Wait until ``pid`` has used no CPU for a whole second."""
    deadline = time.monotonic() + timeout
    last = _cpu_ticks(pid)
    while time.monotonic() < deadline:
        time.sleep(1.0)
        now = _cpu_ticks(pid)
        if now == last:
            return
        last = now
    raise AssertionError(f"process {pid} still busy after {timeout} s")


@pytest.mark.slow
def test_the_surface_worker_exits_when_the_server_is_killed(tmp_path):
    # Before: after kill -9 of the server its surface worker lived on, adopted by init.
    proc = subprocess.Popen([sys.executable, "-m", "apf_viz", "serve", "paper_fig7", "--port", "0", "--exports",
                             str(tmp_path / "exports")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path, start_new_session=True)  # fmt: skip
    workers: list[int] = []
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 120
        for line in proc.stdout:
            if "serving" in line or time.monotonic() > deadline:
                break
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            workers = [p for p in _children(proc.pid)
                       if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]  # fmt: skip
            if workers:
                break
            time.sleep(0.2)
        assert workers, f"no surface worker among the server's children {_children(proc.pid)}"
        _wait_idle(workers[0])  # started: past its imports, waiting for work
        proc.kill()  # SIGKILL: nothing of the server runs after it
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "the worker outlived its server by more than 5 s"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in workers:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


# --- 6. The controller holds its tilt limit ------------------------------------------------


def test_random_valid_flights_stay_within_their_tilt_limit_plus_the_margin():
    # Before: of 8,000 random flights 486 flipped past 80 deg, 109 of them with a limit of
    # 60 deg or less. The flip study (tests/studies/run.py flip_study) flies 3,000; here 50, seeded.
    from studies import flipstudy

    flights = flipstudy.fly(50, seed=3, t_max=8.0)
    found = flipstudy.figures(flights)
    assert found["flights"] == 50 and found["non_finite"] == 0
    assert found["flips_past_limit_plus_margin"] == 0, max(flights, key=lambda f: f.over_deg)
    assert found["diverged"] == 0, found["outcomes"]
    assert max(f.limit_deg for f in flights) > 50, "the limits drawn reach the top of the range"
