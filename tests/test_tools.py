"""Looking at results: evaluate, replay (video, trajectory, plots) and the viewer, headless."""

import json
import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from mjland import replay


@pytest.fixture(scope="module")
def short_replay(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("replay") / "landing.mp4")
    return out, replay.replay("land_case1", "autopilot", out, gif=True, time_limit=0.8)


def test_replay_writes_a_readable_video(short_replay):
    out, result = short_replay
    frames = [frame for frame in imageio.get_reader(out).iter_data()]
    assert len(frames) == result["frames"] == 21                   # reset state + 20 control steps
    assert frames[0].shape == (480, 640 + 128 * 3 + 16, 3)
    assert all(frame.std() > 10 for frame in frames)
    assert not np.array_equal(frames[0], frames[-1])                # the aircraft moved
    assert os.path.getsize(out.replace(".mp4", ".gif")) > 1000


def test_trajectory_and_plots_match_the_episode(short_replay):
    out, result = short_replay
    stem = out[:-4]
    for suffix in ("_trajectory.png", "_states.png", "_commands.png"):
        assert os.path.getsize(stem + suffix) > 10_000
    data = np.load(stem + ".npz")
    outcome = json.loads(str(data["outcome"]))
    assert outcome == result["outcome"] and outcome["terminated_by"] == "time_limit"
    assert len(data["time"]) == outcome["steps"] + 1
    assert data["time"][-1] == pytest.approx(outcome["duration_s"])
    assert data["position"][-1, 2] == pytest.approx(outcome["final_height"])
    assert data["position"][0] == pytest.approx([-25.0, 0.0, 12.0])
    assert np.all(np.isnan(data["commands"][0])) and np.all(np.isfinite(data["commands"][1:]))
    assert data["commands"].shape == (21, 6) and data["deflections"].shape == (21, 5)


def test_replay_bad_input(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        replay.replay("land_case1", "autopilot", str(tmp_path / "missing" / "x.mp4"))
    with pytest.raises(ValueError, match="autopilot, zero, random"):
        replay.replay("land_case1", "pilot", str(tmp_path / "x.mp4"))
    with pytest.raises(FileNotFoundError, match="nothere.pt"):
        replay.replay("land_case1", str(tmp_path / "nothere.pt"), str(tmp_path / "x.mp4"))


def _run(*args, env=None):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=300, env=env)


def test_evaluate_autopilot_json_shows_a_landing(tmp_path):
    path = tmp_path / "eval.json"
    result = _run("mjland.evaluate", "--task", "land_case1", "--policy", "autopilot", "--episodes", "2",
                  "--json", str(path))
    assert result.returncode == 0, result.stderr
    report = json.loads(path.read_text())
    assert report["summary"]["success_rate"] == 1.0
    assert report["summary"]["final_height"]["worst"] < 0.2
    assert all(episode["landed"] for episode in report["episodes"])
    assert "| landed | 100% |" in result.stdout
    lines = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 2 and lines[0] == lines[1]                # noise-free and seeded


def test_evaluate_bad_input_names_the_problem(tmp_path):
    for args, message in (((["--policy", "pilot"]), "valid: autopilot"),
                          (["--policy", str(tmp_path / "no.pt")], "no such file"),
                          (["--json", str(tmp_path / "no" / "x.json")], "does not exist")):
        result = _run("mjland.evaluate", "--episodes", "1", *args)
        assert result.returncode != 0 and message in result.stderr


def test_viewer_headless_points_to_replay():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = _run("mjland.viewer", "--task", "land_case1", env=env)
    assert result.returncode == 2
    assert "needs a display" in result.stderr and "mjland.replay" in result.stderr
