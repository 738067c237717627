"""Fuzzed scene files through ``apf-viz run``: each ends in exit 2 and one short line,
or in a short flight whose figures are finite, within a bounded time and memory.

The files are drawn by hypothesis from a valid scene mutated: values of the wrong type,
numbers at the edges (0, -0.0, 5e-324, 1e308, inf, nan, integers of thousands of
digits), unicode and huge strings, arrays and inline tables nested up to 40 deep,
unknown keys, thousands of obstacles (coincident, or scattered), keys dropped, and the
text itself cut short or with bytes spliced in. Derandomized: the same examples on
every run. ``test_fuzzed_scene_files_many`` (``slow``) draws more of them.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import resource
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apf_viz import cli

T_MAX = "sim.t_max=0.5"
"""Each loaded scene flies half a simulated second."""
EXAMPLE_S = 30.0
"""Longest an example may take, s (the issue's bound is 60 s)."""
EXAMPLE_MB = 1024
"""Most the process's peak resident memory may grow in one example, MB (the issue's
bound is 4 GiB)."""


@dataclass(frozen=True)
class BigInt:
    """An integer written with ``digits`` digits (Python will not print one of more
    than 4,300)."""

    digits: int
    negative: bool = False


@dataclass(frozen=True)
class Deep:
    """``leaf`` inside ``depth`` arrays or inline tables."""

    depth: int
    tables: bool
    leaf: object


def toml(value: object) -> str:
    """``value`` as a TOML value (inline tables for dicts)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, BigInt):
        return ("-" if value.negative else "") + "1" + "0" * (value.digits - 1)
    if isinstance(value, Deep):
        if value.tables:
            return "{a = " * value.depth + toml(value.leaf) + "}" * value.depth
        return "[" * value.depth + toml(value.leaf) + "]" * value.depth
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k, ensure_ascii=False)} = {toml(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def document(data: dict) -> str:
    return "".join(f"{json.dumps(k, ensure_ascii=False)} = {toml(v)}\n" for k, v in data.items())


EDGE_FLOATS = [0.0, -0.0, 5e-324, 1e-300, 1e-9, 1e-5, 0.5, 1e6, 1e6 + 1, 1e9, 1e9 * 1.01, 1e308, -1e308,
               math.inf, -math.inf, math.nan, -1.0, 3600.0, 3600.5]  # fmt: skip
EDGE_INTS = [0, 1, -1, 2, 100, 101, 2**31, 2**53 + 1, 2**63 - 1, -(2**63), 10**30]

numbers = st.one_of(
    st.sampled_from(EDGE_FLOATS),
    st.sampled_from(EDGE_INTS),
    st.floats(),
    st.integers(-(2**64), 2**64),
    st.builds(BigInt, st.integers(300, 6000), st.booleans()),
)
strings = st.one_of(
    st.text(max_size=30),
    st.builds(lambda c, n: c * n, st.characters(), st.integers(0, 400_000)),  # huge, maybe multi-byte
)
scalars = st.one_of(numbers, strings, st.booleans())
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                                           max_size=4), max_leaves=12)
deep = st.builds(Deep, st.integers(1, 40), st.booleans(), scalars)
hostile = st.one_of(values, deep)

coordinates = st.floats(-5.0, 105.0, allow_nan=False)
KEYS = {
    "": ["name", "description", "world", "start", "goal", "obstacles", "planner", "quadrotor", "controller", "sim"],
    "world": ["bounds", "altitude"],
    "start": ["position"],
    "goal": ["position", "tolerance"],
    "planner": ["name", "k_a", "k_r", "eta", "d_o", "d_l", "damping", "robot_width", "zhu_agents", "zhu_agent_radius",
                "sensing_range"],
    "quadrotor": ["mass", "jx", "jz", "arm_length", "rotor_speed_max", "hover_speed", "gravity"],
    "controller": ["max_tilt_deg", "kp_z", "kd_z", "kp_att", "kd_att"],
    "sim": ["dt", "control_dt", "record_dt", "t_max", "stall_time", "max_escapes", "flip_tilt_deg", "cycle_time"],
}  # fmt: skip


@st.composite
def scene_files(draw) -> bytes:
    data: dict = {
        "name": draw(st.text(min_size=1, max_size=20)),
        "world": {"bounds": [0.0, 100.0, 0.0, 100.0]},
        "start": {"position": [draw(coordinates), draw(coordinates)]},
        "goal": {"position": [draw(coordinates), draw(coordinates)]},
        "planner": {"name": draw(st.sampled_from(["khatib", "modified", "zhu", "virtual"]))},
    }
    many = draw(st.sampled_from([0, 2, 10, 100, 1500, 2001, 3000]))
    if many:
        if draw(st.booleans()):  # stacked on one spot
            x, y = draw(coordinates), draw(coordinates)
            data["obstacles"] = [{"position": [x, y]}] * many
        else:
            seed = draw(st.integers(0, 10_000))
            data["obstacles"] = [{"position": [(seed * 7 + i * 37) % 97 + 1.5, (seed + i * 53) % 89 + 5.5],
                                  "radius": (i % 7) * 0.3} for i in range(many)]  # fmt: skip
    for _ in range(draw(st.integers(0, 4))):  # mutations
        table = draw(st.sampled_from(list(KEYS)))
        key = draw(st.one_of(st.sampled_from(KEYS[table]), st.text(max_size=12)))
        kind = draw(st.sampled_from(["set", "set", "number", "drop"]))
        where = data if table == "" else data.setdefault(table, {})
        if not isinstance(where, dict):
            continue
        if kind == "drop":
            where.pop(key, None)
        else:
            where[key] = draw(hostile if kind == "set" else numbers)
    text = document(data).encode("utf-8", "surrogatepass")
    cut = draw(st.sampled_from(["none", "none", "none", "truncate", "splice"]))
    if cut == "truncate" and text:
        text = text[: draw(st.integers(0, len(text) - 1))]
    elif cut == "splice":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.binary(min_size=1, max_size=8)) + text[at:]
    return text


def run_in_process(path: Path) -> tuple[int, str, str]:
    """``apf-viz run PATH --set sim.t_max=0.5 --json`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            cli.main(["run", str(path), "--set", T_MAX, "--json"])
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KB on Linux


FOLDER = Path(tempfile.mkdtemp(prefix="apf-viz-fuzz-"))


def check(content: bytes) -> None:
    path = FOLDER / "fuzzed.toml"
    path.write_bytes(content)
    rss, t0 = peak_rss_mb(), time.perf_counter()
    code, out, err = run_in_process(path)
    took, grew = time.perf_counter() - t0, peak_rss_mb() - rss
    assert took < EXAMPLE_S, f"{took:.1f} s"
    assert grew < EXAMPLE_MB, f"peak RSS grew {grew:.0f} MB"
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err[-3000:]
        assert lines[0].startswith("apf-viz: error: ") and len(lines[0]) <= 300, lines[0][:500]
        assert out == ""
        return
    assert code == 0, err[-3000:]
    summary = json.loads(out)
    assert summary["outcome"] != "diverged", summary
    assert summary["time_s"] is not None and 0 <= summary["time_s"] <= 0.5 + 1e-9  # 0: the start is the goal
    for key in ("path_length_m", "max_tilt_deg"):
        assert summary[key] is not None and math.isfinite(summary[key]), summary
    assert all(v is not None and math.isfinite(v) for v in summary["final_position"]), summary


COMMON = {"derandomize": True, "deadline": None, "database": None,
          "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example]}


@given(scene_files())
@settings(max_examples=50, **COMMON)
def test_fuzzed_scene_files_end_in_one_line_or_a_sound_flight(content):
    check(content)


@pytest.mark.slow
@given(scene_files())
@settings(max_examples=500, **COMMON)
def test_fuzzed_scene_files_many(content):
    check(content)
