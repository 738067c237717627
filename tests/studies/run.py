"""Run the long studies and print their figures as ``apf-viz bench`` prints its own.

From the repository's top::

    python tests/studies/run.py                      # all three, at full size (about 20 min)
    python tests/studies/run.py flip_study --json    # one, as one JSON object
    python tests/studies/run.py --tiny               # a smoke run: every study runs, its numbers mean nothing

- ``flip_study``: of 3,000 random valid flights (seed 12), how many tilted past their
  limit plus :data:`studies.flipstudy.MARGIN_DEG` (:mod:`studies.flipstudy`).
- ``soak``: ``apf-viz serve`` for 10 minutes under 4 websocket viewers, one of them
  reconnecting every 5 s, GUI edits about every second and uploads every 10 s; its
  memory, threads and open files at the start and the end (:func:`studies.soak.soak`).
- ``big_upload_memory``: the server's memory after a scene of 2,000 obstacles over
  450 m x 450 m is uploaded, flown in compare mode and replaced by ``paper_fig7``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/: `studies` is a package there

from apf_viz.studies import bench  # noqa: E402
from apf_viz.vehicle.controller import MAX_TILT_DEG  # noqa: E402
from studies import flipstudy  # noqa: E402
from studies import soak as soaks  # noqa: E402


def flip_study(tiny: bool) -> dict[str, Any]:
    flights, t_max = (16, 2.0) if tiny else (3000, 12.0)
    t0 = time.perf_counter()
    found = flipstudy.study(flights, seed=12, t_max=t_max)
    return {
        "value": found["flips_past_limit_plus_margin"],
        "unit": f"flights tilted past limit + {flipstudy.MARGIN_DEG:g} deg",
        "conditions": {**found, "seed": 12, "t_max_s": t_max, "tilt_limits_deg": [1.0, MAX_TILT_DEG],
                       "wall_s": round(time.perf_counter() - t0, 1)},
    }  # fmt: skip


def soak(tiny: bool) -> dict[str, Any]:
    return soaks.soak(minutes=0.15 if tiny else 10.0, viewers=4, settle_s=2.0 if tiny else 5.0)


def big_upload_memory(tiny: bool) -> dict[str, Any]:
    if tiny:
        return soaks.big_upload_memory(big_count=200, side=150.0, settle_s=3.0)
    return soaks.big_upload_memory(big_count=2000, side=450.0, settle_s=10.0)


STUDIES: dict[str, Callable[[bool], dict[str, Any]]] = {
    "flip_study": flip_study,
    "soak": soak,
    "big_upload_memory": big_upload_memory,
}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(prog="python tests/studies/run.py", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", choices=[*STUDIES, []], metavar="NAME", help=", ".join(STUDIES))
    parser.add_argument("--tiny", action="store_true", help="a smoke run: every study runs, its numbers mean nothing")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    measured = {name: STUDIES[name](args.tiny) for name in (args.names or STUDIES)}
    bench.report(measured, args.json, bench.TINY if args.tiny else bench.FULL)
    return measured


if __name__ == "__main__":
    main()
