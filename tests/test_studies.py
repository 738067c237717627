"""The long studies of the test harness (``tests/studies``): their command runs each
of them on tiny cases and prints their figures (the figures themselves are the
studies', at full size)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

RUN = Path(__file__).resolve().parent / "studies" / "run.py"


@pytest.mark.slow
def test_the_studies_command_runs_every_study_on_tiny_cases():
    proc = subprocess.run([sys.executable, str(RUN), "--tiny", "--json"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout)
    assert doc["tiny"] is True and set(doc) >= {"flip_study", "soak", "big_upload_memory"}
    flips = doc["details"]["flip_study"]["conditions"]
    assert flips["flights"] == 16 and doc["flip_study"] == 0 and flips["non_finite"] == 0
    soak = doc["details"]["soak"]["conditions"]
    assert soak["viewers"] == 4 and soak["server_answers_at_end"] is True and soak["reconnects"] >= 1
    assert {"rss_mb", "threads", "open_files"} <= soak["start"].keys() and soak["end"]["threads"] > 0
    memory = doc["details"]["big_upload_memory"]["conditions"]
    assert 0 < memory["baseline_mb"] and 0 < memory["replaced_mb"] and memory["big_obstacles"] == 200


def test_an_unknown_study_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, str(RUN), "flips"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
