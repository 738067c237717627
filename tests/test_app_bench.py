"""The view benchmark's busy processes (``apf-viz bench --view --load N``): they spin
while the figures are measured and none is left behind, however the run ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from apf_viz import cli
from apf_viz.app.bench import busy_processes


def _cpu_s(pid: int) -> float:
    """CPU time of process ``pid`` so far, user and system, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _gone(pid: int) -> bool:
    """Has process ``pid`` ended and been reaped (no entry left in /proc)?"""
    return not Path(f"/proc/{pid}").exists()


def _ended(pid: int) -> bool:
    """Has process ``pid`` ended (reaped, or a zombie that its adopter has not reaped)?"""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


def test_the_busy_processes_spin_while_the_block_runs_and_are_all_gone_after():
    with busy_processes(2) as spinners:
        pids = [p.pid for p in spinners]
        assert len(set(pids)) == 2 and all(p.poll() is None for p in spinners)
        before = [_cpu_s(pid) for pid in pids]
        time.sleep(0.6)
        spent = [_cpu_s(pid) - b for pid, b in zip(pids, before, strict=True)]
        # Busy, not asleep: each took CPU time (a shared 2-core machine may give them little of the 0.6 s).
        assert all(s > 0.02 for s in spent), spent
        assert all(os.getsid(pid) == os.getsid(0) for pid in pids)  # in this process's session: they load it
    assert all(_gone(pid) for pid in pids)


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_no_busy_process_is_left_when_the_measurement_fails_or_is_interrupted(error):
    pids = []
    with pytest.raises(error):
        with busy_processes(3) as spinners:
            pids = [p.pid for p in spinners]
            raise error("the measurement failed")
    assert len(pids) == 3 and all(_gone(pid) for pid in pids)


def test_the_busy_processes_end_when_the_process_that_started_them_is_killed():
    code = ("from apf_viz.app.bench import busy_processes\n"
            "import time\n"
            "with busy_processes(2) as s:\n"
            "    print(*(p.pid for p in s), flush=True)\n"
            "    time.sleep(60)\n")  # fmt: skip
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(Path(cli.__file__).parents[1])})  # fmt: skip
    assert parent.stdout is not None
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2 and not any(_ended(pid) for pid in pids)
    parent.send_signal(signal.SIGKILL)  # no finally runs: each spinner sees its parent gone
    parent.wait()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not all(_ended(pid) for pid in pids):
        time.sleep(0.05)  # adopted by init (or a subreaper), which may not reap them
    assert all(_ended(pid) for pid in pids)


def test_zero_busy_processes_is_no_load_and_a_negative_count_is_refused():
    with busy_processes(0) as spinners:
        assert spinners == []
    with pytest.raises(ValueError, match=">= 0"):
        with busy_processes(-1):
            pass


@pytest.mark.parametrize(
    ("args", "words"),
    [(["bench", "--load", "2"], ["--load", "only with --view"]),
     (["bench", "--view", "--load", "-1"], ["--load", "0..64"])],
)  # fmt: skip
def test_load_is_refused_without_view_or_out_of_range(args, words, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(args)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
