"""The command-line tools: evaluate, video (trajectory, plots), viewer, and one-line input errors."""

import json
import os
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest

from mjland import video


@pytest.fixture(scope="module")
def short_replay(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("replay") / "landing.mp4")
    return out, video.make_video("land_case1", "autopilot", out, gif=True, time_limit=0.8)


def test_replay_writes_a_readable_video(short_replay):
    out, result = short_replay
    frames = [frame for frame in imageio.get_reader(out).iter_data()]
    assert len(frames) == result["frames"] == 21                   # reset state + 20 control steps
    assert frames[0].shape == (480, 640 + 128 * 3 + 16, 3)
    assert all(frame.std() > 10 for frame in frames)
    assert not np.array_equal(frames[0], frames[-1])                # the aircraft moved
    assert os.path.getsize(out.replace(".mp4", ".gif")) > 1000


def test_every_nth_frame_is_the_frame_a_full_render_yields():
    """`every` renders only the states it keeps (the GIF's cost), and they are the same pixels."""
    import mjland
    env = mjland.load("land_case1", time_limit=0.4)
    trajectory = video.record(env, mjland.load_policy("autopilot", env))
    small = dict(chase_size=(130, 100), onboard_scale=1, overlay=False)
    every_frame = list(video.frames(env, trajectory, **small))
    third = list(video.frames(env, trajectory, every=3, **small))
    assert len(every_frame) == len(trajectory["physics_state"]) == 11 and len(third) == 4
    assert all(np.array_equal(a, b) for a, b in zip(third, every_frame[::3]))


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
        video.make_video("land_case1", "autopilot", str(tmp_path / "missing" / "x.mp4"))
    with pytest.raises(ValueError, match="autopilot, zero, random"):
        video.make_video("land_case1", "pilot", str(tmp_path / "x.mp4"))
    with pytest.raises(FileNotFoundError, match="nothere.pt"):
        video.make_video("land_case1", str(tmp_path / "nothere.pt"), str(tmp_path / "x.mp4"))


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=300, env=env,
                          cwd=cwd)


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


def test_summary_counts_why_episodes_did_not_land():
    from mjland.evaluate import summarise, table
    base = dict(final_height=0.13, lateral_error=0.2, heading_error_deg=2.0, sink_rate=0.5, touchdown_x=20.0)
    outcomes = [dict(base, landed=True, terminated_by="touchdown", missed_limits=[]),
                dict(base, landed=False, terminated_by="touchdown", missed_limits=["lateral", "sink"]),
                dict(base, landed=False, terminated_by="touchdown", missed_limits=["sink"]),
                dict(base, landed=False, terminated_by="position_border", missed_limits=None, lateral_error=None)]
    summary = summarise(outcomes, [1.0] * 4)
    assert summary["success_rate"] == 0.25
    assert summary["missed"] == {"sink": 0.5, "lateral": 0.25, "position_border": 0.25}
    assert "| not landed: sink | 50% |" in table(summary)


def test_evaluate_bad_input_names_the_problem(tmp_path):
    for args, message in (((["--policy", "pilot"]), "valid: autopilot"),
                          (["--policy", str(tmp_path / "no.pt")], "no such file"),
                          (["--json", str(tmp_path / "no" / "x.json")], "does not exist"),
                          (["--json", str(tmp_path.parent)], "is a directory, not a file"),
                          (["--turbulence_axes", "w", "--json", str(tmp_path / "w.json")], "need a turbulence level"),
                          (["--turbulence", "light", "--turbulence_axes", "z", "--json", str(tmp_path / "z.json")],
                           "subset of 'uvw'")):
        result = _run("mjland.evaluate", "--episodes", "1", *args)
        assert result.returncode == 2 and message in result.stderr
        assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())   # nothing written for a refused evaluation


def test_viewer_headless_points_to_replay():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = _run("mjland.viewer", "--task", "land_case1", env=env)
    assert result.returncode == 2
    assert "needs a display" in result.stderr and "mjland.video" in result.stderr


@pytest.mark.parametrize("command, args, message", [
    ("train.py", ["--steps", "10", "--wind", "1,2"], "wind must be three numbers"),
    ("train.py", ["--steps", "10", "--init_policy", "no/such.pt"], "no/such.pt"),
    ("mjland.training", ["--steps", "10", "--turbulence", "gale"], "unknown turbulence level 'gale'"),
    ("mjland.video", ["--out", "no/such/dir/x.mp4"], "does not exist"),
    ("mjland.video", ["--policy", "missing.pt"], "missing.pt"),
    ("mjland.autopilot", ["--turbulence", "light", "--turbulence_axes", "q"], "subset of 'uvw'"),
    ("mjland.autopilot", ["--assumed_turbulence", "gale"], "unknown turbulence level 'gale'"),
    ("mjland.viewer", ["--wind", "a,b,c"], "wind must be three numbers"),
    ("train.py", ["--steps", "10", "--look", "dusk"], "'dusk' is held out"),
    ("train.py", ["--steps", "10", "--look", "gain=bright"], "must be a number"),
    ("experiments.results", ["ship"], "ship needs --run"),
    ("experiments.seeds", ["--runs", "no-such-run*", "--out", "report"], "matches no run directory"),
])
def test_input_errors_end_each_command_with_one_line_and_no_traceback(tmp_path, command, args, message):
    """The project's own input errors: one line on stderr, exit status 2, nothing written."""
    argv = [os.path.join(REPO, command)] if command.endswith(".py") else ["-m", command]
    result = subprocess.run([sys.executable, *argv, *args], capture_output=True, text=True, timeout=300,
                            cwd=tmp_path, env=dict(os.environ, PYTHONPATH=REPO))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert "Traceback" not in result.stderr and len(lines) == 1 and message in lines[0], result.stderr
    assert os.listdir(tmp_path) == []


def test_a_real_bug_keeps_its_traceback():
    from mjland import cli

    def buggy(argv):
        return {}["missing"]
    with pytest.raises(KeyError):
        cli.guarded(buggy)(["prog"])


def test_a_script_beside_a_clone_named_mjland_imports_the_package(tmp_path):
    """From the directory above a clone, the clone's folder would be a namespace package `mjland` if the
    editable install hid the checkout behind an import hook; its .pth entry makes the package win."""
    clone = tmp_path / "mjland"
    clone.mkdir()
    (clone / "README.md").write_text("a clone\n")
    result = subprocess.run([sys.executable, "-c", "import mjland; print(callable(mjland.load))"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "True", result.stderr
