"""Helpers the test files share."""

from __future__ import annotations

import time

from apf_viz import cli


def wait_for(predicate, timeout: float = 30.0, what: str = "condition"):
    """``predicate()``'s first true value, polled every 50 ms; fails after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def apf_here(capsys, *args: str) -> tuple[int, str, str]:
    """``apf-viz ARGS`` in this process (the same entry point, without a new interpreter):
    exit status, stdout, stderr."""
    try:
        cli.main(list(args))
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out = capsys.readouterr()
    return code, out.out, out.err
