"""Starting worker processes safely from any program.

Workers are spawned, not forked (a fork of a process with threads, a server's or a
notebook's, can deadlock). A spawned process imports the program's main script again
unless that script guards itself with ``if __name__ == "__main__"``; a script that
does not would run twice. :func:`main_not_reimported` keeps the workers started
inside it from doing so: they need only apf-viz's own modules.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from typing import Any


@contextlib.contextmanager
def main_not_reimported() -> Iterator[None]:
    """Processes spawned meanwhile do not import this program's main script again."""
    main = sys.modules["__main__"]
    saved = {k: main.__dict__[k] for k in ("__file__", "__spec__") if k in main.__dict__}
    main.__dict__.pop("__file__", None)
    main.__spec__ = None
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(saved)


def spawned_pool(workers: int, **kwargs: Any) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, started now (inside
    :func:`main_not_reimported`), so that a script without a main guard can use it."""
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"), **kwargs)
    with main_not_reimported():
        for f in [pool.submit(int) for _ in range(workers)]:  # every worker up, while the guard holds
            f.result()
    return pool
