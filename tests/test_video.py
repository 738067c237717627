"""Flights as video: `apf-viz run|compare --video FILE` (MP4, GIF), read back with imageio."""

from __future__ import annotations

import dataclasses
import json
import math

import imageio.v2 as imageio
import numpy as np
import pytest
from helpers import apf_here

from apf_viz.flight.flightlog import replay_flight
from apf_viz.output import colours, video
from apf_viz.planning import PLANNERS
from apf_viz.worlds import scene as sc


def _frames(path) -> tuple[int, dict]:
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        return reader.count_frames(), reader.get_meta_data()
    finally:
        reader.close()


def _pixel(xy, bounds, size) -> tuple[int, int]:
    """The frame's pixel (column, row) of a world point, m (the map fills the frame)."""
    xmin, xmax, ymin, ymax = bounds
    w, h = size
    return int((xy[0] - xmin) / (xmax - xmin) * w), int((ymax - xy[1]) / (ymax - ymin) * h)


def test_run_writes_an_mp4_whose_frames_match_its_duration_and_rate(tmp_path, capsys):
    out = tmp_path / "fig7.mp4"
    code, stdout, stderr = apf_here(capsys, "run", "paper_fig7", "--planner", "virtual", "--video", str(out), "--json")
    assert code == 0, stderr
    summary = json.loads(stdout)  # stdout is still one JSON object; the progress bar went to stderr
    assert summary["outcome"] == "goal"
    duration = summary["time_s"]
    count, meta = _frames(out)
    assert count == math.floor(duration * video.RATE[".mp4"] + 1e-9) + 1, "a frame every 1/20 s of flight, 0 s too"
    assert meta["fps"] == video.RATE[".mp4"] and meta["codec"] == "h264"
    assert meta["duration"] == pytest.approx(count / meta["fps"], abs=0.1)
    w, h = meta["size"]
    assert w >= 200 and h >= 200 and w % 2 == 0 and h % 2 == 0
    assert f"wrote {out}: {count} frames, 20 per simulated second" in stderr and "frame" in stderr
    # The last frame: the vehicle (the virtual planner's colour) at its final position, the goal.
    last = imageio.get_reader(out, format="FFMPEG").get_data(count - 1)
    scene = sc.load("paper_fig7")
    col, row = _pixel(summary["final_position"], scene.bounds, (w, h))
    patch = last[row - 2 : row + 3, col - 2 : col + 3].reshape(-1, 3).astype(float)
    nearest = min(colours.delta_e(p, PLANNERS["virtual"].color) for p in patch)
    assert nearest < 25, f"the vehicle's marker at {col, row}: {patch.mean(axis=0)}"
    first = imageio.get_reader(out, format="FFMPEG").get_data(0)
    assert np.abs(first.astype(float) - last).mean() > 1.0, "the flight moves"


def test_compare_writes_a_gif_and_the_options_are_checked_first(tmp_path, capsys):
    out = tmp_path / "fig8.gif"
    code, stdout, stderr = apf_here(capsys, "compare", "paper_fig8", "--set", "sim.t_max=6", "--video", str(out),
                                    "--video-rate", "2", "--json")  # fmt: skip
    assert code == 0, stderr
    runs = json.loads(stdout)
    assert len(runs) == len(PLANNERS)
    gif = imageio.mimread(out)
    assert len(gif) == math.floor(6.0 * 2 + 1e-9) + 1 and min(gif[0].shape[:2]) >= 200
    for args, says in (
        (["--video", str(tmp_path / "x.avi")], "unknown format"),
        (["--video", str(tmp_path / "x.gif"), "--video-rate", "1"], "--video-rate"),
        (["--video", str(tmp_path / "x.mp4"), "--video-rate", "4"], "5 to 120"),
        (["--video", str(tmp_path / "nowhere" / "x.mp4")], "no such directory"),
        (["--video", str(tmp_path / "x.mp4"), "--video-speed", "0"], "--video-speed"),
    ):
        code, stdout, stderr = apf_here(capsys, "run", "paper_fig7", *args)
        assert code == 2 and stdout == "" and len(stderr.strip().splitlines()) == 1 and says in stderr, (args, stderr)


def test_a_video_shows_each_obstacle_as_it_was_when_the_flight_passed(tmp_path):
    """An obstacle added at 4 s is not in the frames before and is in those after."""
    scene = sc.loads(sc.dumps(sc.load("paper_fig7")) + '\n[[edits]]\nt = 4.0\nwhat = "add"\nposition = [20.0, 80.0]'
                     "\nradius = 3.0\n", "edited.toml")  # fmt: skip
    flight = replay_flight(dataclasses.replace(scene, overrides={"sim": {"t_max": 6.0}}), ["modified"])
    out = tmp_path / "edited.mp4"
    info = video.write_video(out, flight.scene(), flight.results(), progress=False)
    assert info.frames == 121
    reader = imageio.get_reader(out, format="FFMPEG")
    col, row = _pixel((20.0, 80.0), scene.bounds, info.size)
    before, after = reader.get_data(70), reader.get_data(90)  # 3.5 s and 4.5 s
    obstacle = np.array(video.OBSTACLE_COLOR, dtype=float)
    assert colours.delta_e(before[row, col], obstacle) > 20 and colours.delta_e(after[row, col], obstacle) < 12


@pytest.mark.slow
def test_a_60_s_flight_at_20_frames_per_second_writes_in_under_30_s(tmp_path):
    """Khatib's APF made slow (k_a = 0.12 N/m) through Fig. 9 times out at 60 s: 1,201 frames."""
    slow = dataclasses.replace(sc.load("paper_fig9"), overrides={"planner": {"k_a": 0.12}, "sim": {"t_max": 60.0}})
    flight = replay_flight(slow, ["khatib"])
    (result,) = flight.results()
    assert result.time_s == pytest.approx(60.0) and result.outcome.value == "timeout"
    info = video.write_video(tmp_path / "long.mp4", flight.scene(), [result], rate=20.0, progress=False)
    assert info.frames == 1201
    assert info.wall_s < 30.0, f"{info.frames} frames in {info.wall_s:.1f} s"
