"""Training runs: exact resume, the run's own choice of policy, the run directory's rules, refusals
before any work, and the progress a person reads."""

import csv
import dataclasses
import io
import json
import os
import shutil

import dm_env
import numpy as np
import pytest
import torch
from absl import flags

import mjland
from mjland import cli
from mjland.agent import checkpoint as ckpt
from mjland.agent.config import preset
from mjland.agent.ddpg import DDPG
from mjland.autopilot import Autopilot
from mjland.sim.sensors import SENSOR_SIZE
from mjland.tasks import STATE_SIZE
from mjland.training import command, rundir, trainer, validation, workers
from mjland.training.settings import DEFAULT_STEPS, RunSettings
from mjland.training.progress import Progress

TINY = dict(conv_channels=(4, 4, 4), downsample=2, actor_hidden=(32,), critic_hidden=(32,), batch_size=16,
            replay_capacity=2_000)
SPEC_MIN, SPEC_MAX = np.array([-0.35] * 5 + [0.0]), np.array([0.35] * 5 + [1.0])


def _settings(**overrides):
    """A short run's settings; its validations fly in the learner's process (the validator process's
    own tests say it gives the same)."""
    return RunSettings(**dict(dict(task="land_case1", agent="fast", steps=120, eval_every=60,
                                   eval_episodes=1, checkpoint_every=60, perturb=False, validation_process=False),
                              **overrides))


def _config(**overrides):
    return preset("fast", **dict(dict(TINY, demo_episodes=1, bc_pretrain_updates=3), **overrides))


def _quiet():
    return Progress(1, stream=io.StringIO(), interactive=False)


def _train(settings, config, logdir, resume=False):
    return trainer.train(settings, config, str(logdir), resume=resume, progress=_quiet())


def _no_env_workers(specs):
    raise AssertionError("num_envs=1 started env workers")


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory):
    """An uninterrupted run of 160 env steps with num_envs=1 (the default) and env worker processes
    forbidden, and its directory: what the resumed and the killed and resumed default runs must each
    repeat (their tests share one worker, so it flies once)."""
    logdir = tmp_path_factory.mktemp("whole") / "whole"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(workers, "EnvWorkers", _no_env_workers)
        return _train(_settings(steps=160, num_envs=1), _config(), logdir), str(logdir)


@pytest.fixture(scope="module")
def resumed_run(tmp_path_factory):
    """A default run of 60 env steps resumed to 160, and its directory (also the num_envs=1 test's
    default run: one run for both, not a second uninterrupted one)."""
    logdir = tmp_path_factory.mktemp("split") / "split"
    _train(_settings(steps=60), _config(), logdir)
    return _train(_settings(steps=160), _config(), logdir, resume=True), str(logdir)


@pytest.mark.xdist_group("whole_run")
def test_resumed_run_matches_an_uninterrupted_one(whole_run, resumed_run):
    whole, _ = whole_run
    resumed, split = resumed_run
    assert resumed.step == whole.step and resumed.agent.updates == whole.agent.updates
    for a, b in zip(whole.agent.actor.parameters(), resumed.agent.actor.parameters()):
        assert torch.equal(a, b)
    policy = ckpt.load_policy_file(os.path.join(split, "policy_last.pt"))
    assert policy["config"] == _config()
    env = mjland.load("land_case1")
    action = mjland.load_policy(os.path.join(split, "policy.pt"), env)(env.reset())
    assert action.shape == (6,) and np.all(action >= SPEC_MIN) and np.all(action <= SPEC_MAX)


def test_resume_with_another_thread_count_is_refused(tmp_path):
    """Exactness holds at one thread count (see mjland.training.trainer); another is refused, unchanged."""
    _train(_settings(steps=30, threads=1), _config(), tmp_path / "run")
    before = (tmp_path / "run" / "flags.json").read_bytes()
    with pytest.raises(ValueError, match="threads: saved 1, now 2"):
        _train(_settings(steps=60, threads=2), _config(), tmp_path / "run", resume=True)
    assert (tmp_path / "run" / "flags.json").read_bytes() == before


def _logged(logdir):
    """metrics.csv as (step, updates, name, value) rows: everything but the wall-clock and rates."""
    with open(os.path.join(logdir, "metrics.csv")) as f:
        return [(step, updates, name, value) for step, updates, _, name, value in list(csv.reader(f))[1:]
                if not name.endswith("_per_s")]


@pytest.mark.xdist_group("whole_run")
def test_resume_after_a_kill_logs_each_step_once(whole_run, tmp_path, monkeypatch):
    """A kill between checkpoints leaves rows past the last one; the resumed run drops them and logs
    those steps again, so its metrics.csv is an uninterrupted run's."""
    _, whole = whole_run
    killed = str(tmp_path / "killed")
    save, saves = trainer.Trainer.save, []

    def save_then_die_at_the_second(self, wall):
        if saves:
            raise KeyboardInterrupt
        saves.append(self.step)
        save(self, wall)
    monkeypatch.setattr(trainer.Trainer, "save", save_then_die_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        _train(_settings(steps=160), _config(), killed)
    monkeypatch.setattr(trainer.Trainer, "save", save)
    assert max(int(row[0]) for row in _logged(killed)) > saves[0]   # rows past the checkpoint
    _train(_settings(steps=160), _config(), killed, resume=True)
    assert _logged(killed) == _logged(whole)


def test_bad_settings_are_refused_before_the_run_directory_exists(tmp_path):
    logdir = tmp_path / "never"
    for bad, message in ((dict(task="land_moon"), "land_case1, land_case2"), (dict(steps=0), "steps must be"),
                         (dict(eval_episodes=-1), "eval_episodes must be"), (dict(device="tpu"), "device must be"),
                         (dict(wall_budget_s=float("nan")), "wall_budget_s must be"),
                         (dict(threads=-2), "threads must be"), (dict(num_envs=0), "num_envs must be"),
                         (dict(assumed_turbulence="gale"), "unknown turbulence level 'gale'")):
        with pytest.raises(ValueError, match=message):
            _train(_settings(**bad), _config(), logdir)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA device"):
            _settings(device="cuda")
    with pytest.raises(ValueError, match="dagger_iterations needs expert_labels"):
        _train(_settings(), preset("fast", dagger_iterations=1), logdir)
    with pytest.raises(ValueError, match="update_every must be > 0"):
        preset("fast", update_every=0)
    with pytest.raises(ValueError, match="paper, fast"):
        preset("slow")
    with pytest.raises(ValueError, match="n_steps"):
        preset("fast", n_steps=3)
    assert not logdir.exists()


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A finished run of 30 env steps, and its directory: the file of the init_policy tests, and what
    the failed-resume, NaN and resume-record tests copy and resume (their tests share a worker, so it
    flies once). Its wall budget of 600 s, never reached, is the resume-record test's first leg's."""
    logdir = tmp_path_factory.mktemp("short") / "run"
    return _train(_settings(steps=30, wall_budget_s=600.0), _config(), logdir), str(logdir)


@pytest.mark.xdist_group("short_run")
def test_a_resume_that_fails_changes_no_file(short_run, tmp_path):
    logdir = tmp_path / "run"
    shutil.copytree(short_run[1], logdir)   # as `_train(_settings(steps=30, ...), _config(), logdir)` left it
    with pytest.raises(ValueError, match="already holds a run with a checkpoint"):
        _train(_settings(steps=30), _config(), logdir)
    with pytest.raises(ValueError, match="seed: saved 0, now 1"):
        _train(_settings(steps=60, seed=1), _config(), logdir, resume=True)
    checkpoint = logdir / "checkpoint.pt"
    checkpoint.write_bytes(checkpoint.read_bytes()[:1000])
    files = {p.name: p.read_bytes() for p in logdir.iterdir()}
    with pytest.raises(ValueError, match="checkpoint.pt"):
        _train(_settings(steps=60), _config(), logdir, resume=True)
    assert {p.name: p.read_bytes() for p in logdir.iterdir()} == files   # flags.json too
    (logdir / "flags.json").write_text('{"settings": ')
    with pytest.raises(ValueError, match="flags.json: not a readable flags.json file"):
        _train(_settings(steps=60), _config(), logdir, resume=True)
    with pytest.raises(ValueError, match="mjland-policy"):
        mjland.load_policy(str(checkpoint), mjland.load("land_case1"))


def test_a_fresh_start_clears_a_killed_runs_leftovers_and_refuses_foreign_files(tmp_path, monkeypatch):
    """Killed before its first checkpoint, a run leaves flags, metrics, demos, a replay file; a new start
    removes them (and trains on its own demonstrations), `--resume` says there is nothing to resume."""
    logdir = tmp_path / "run"

    def die(self, wall):
        self.replay.save(self.run.file(f"replay-{self.step}.npz"))   # written, then killed before the checkpoint
        raise KeyboardInterrupt
    monkeypatch.setattr(trainer.Trainer, "save", die)
    with pytest.raises(KeyboardInterrupt):
        _train(_settings(steps=60), _config(), logdir)
    monkeypatch.undo()
    (logdir / "replay-60.npz.tmp").write_bytes(b"partial")
    assert {"flags.json", "metrics.csv", "replay-60.npz.tmp"} <= set(os.listdir(logdir))
    with pytest.raises(ValueError, match="killed before its first checkpoint"):
        _train(_settings(steps=60), _config(), logdir, resume=True)
    fresh = _train(_settings(steps=30), _config(bc_pretrain_updates=2), logdir)
    names = os.listdir(logdir)
    assert "replay-60.npz.tmp" not in names and not any(n.startswith("replay-6") for n in names)
    assert len([n for n in names if n.startswith("events.")]) == 1
    assert json.load(open(logdir / "flags.json"))["config"]["bc_pretrain_updates"] == 2
    assert _logged(logdir)[0][0] == "0" and len(fresh.demos) > 0
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"jpeg")
    with pytest.raises(ValueError, match=r"holds files that are not a run's \(holiday.jpg\)"):
        _train(_settings(steps=30), _config(), foreign)
    assert sorted(os.listdir(foreign)) == sorted(["holiday.jpg", rundir.LOCK])   # nothing else written


def test_a_run_directory_takes_one_process_at_a_time(tmp_path):
    """The lock of a live process refuses a second one by its PID; a killed holder leaves no stale lock."""
    import signal
    import subprocess
    import sys
    import time
    logdir = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\nfrom mjland.training import rundir\n"
        f"run = rundir.RunDirectory({str(logdir)!r})\nrun.acquire()\nprint('locked', flush=True)\ntime.sleep(60)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        refusal = f"in use by another training process \\(PID {holder.pid}\\)"
        with pytest.raises(rundir.RunDirectoryInUse, match=refusal):
            _train(_settings(steps=30), _config(), logdir)
        assert os.listdir(logdir) == [rundir.LOCK]          # the refused run wrote nothing
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    time.sleep(0.1)
    run = rundir.RunDirectory(str(logdir))
    run.acquire()                                            # the kill released it
    run.release()


def test_a_full_disk_leaves_no_temporary_file_and_says_so(tmp_path, monkeypatch):
    import errno
    from mjland import files
    target = tmp_path / "flags.json"
    target.write_text('{"kept": true}')

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(files.os, "fsync", full)
    with pytest.raises(files.DiskFullError, match="flags.json: the disk is full"):
        files.atomic_write_json({"new": 1}, str(target))
    assert os.listdir(tmp_path) == ["flags.json"] and json.loads(target.read_text()) == {"kept": True}


@pytest.mark.xdist_group("short_run")
def test_nan_stops_training_with_an_accurate_note_on_the_checkpoint(short_run, tmp_path, monkeypatch):
    logdir = str(tmp_path / "run")
    shutil.copytree(short_run[1], logdir)
    saved = open(os.path.join(logdir, "checkpoint.pt"), "rb").read()
    step = ckpt.load_checkpoint(os.path.join(logdir, "checkpoint.pt"))["step"]
    monkeypatch.setattr(DDPG, "update", lambda self, batch, demos=None: {"critic_loss": float("nan")})
    with pytest.raises(trainer.TrainingDiverged, match=f"non-finite critic_loss .* the checkpoint of env step {step} "
                       ".* is intact"):
        _train(_settings(steps=400), _config(), logdir, resume=True)
    assert open(os.path.join(logdir, "checkpoint.pt"), "rb").read() == saved
    monkeypatch.undo()
    monkeypatch.setattr(DDPG, "behaviour_cloning_update", lambda self, batch: float("nan"))
    with pytest.raises(trainer.TrainingDiverged,
                       match="non-finite behaviour_cloning_loss .* no checkpoint was written"):
        _train(_settings(steps=60), _config(), tmp_path / "cloning")
    monkeypatch.undo()
    monkeypatch.setattr(DDPG, "act", lambda self, image, explore, sensors=None: np.full(6, np.nan, np.float32))
    with pytest.raises(trainer.TrainingDiverged, match="the actor's command is not finite"):
        _train(_settings(steps=60), _config(), tmp_path / "actor")


def test_the_run_picks_its_policy_by_the_validation_rule(tmp_path, monkeypatch):
    """policy.pt is the actor of the best validation (most landings, then the smallest lateral error,
    then the return), policy_last.pt the final one; validations fly the same starts every time."""
    scores = iter([dict(rate=0.2, lateral=0.4, ret=5.0), dict(rate=0.2, lateral=0.1, ret=1.0),
                   dict(rate=0.0, lateral=None, ret=50.0)])
    starts = []

    def scripted(env, agent, episodes):
        env.task.reseed(validation.VALIDATION_SEED)
        env.reset()
        starts.append(env.task.start)
        s = next(scores)
        return {"eval/success_rate": s["rate"], "eval/lateral_error": s["lateral"], "eval/return": s["ret"],
                "eval/paper_criterion_rate": s["rate"]}
    monkeypatch.setattr(validation, "validate", scripted)
    run = _train(_settings(steps=150, eval_every=50), _config(), tmp_path / "run")
    chosen = ckpt.load_policy_file(str(tmp_path / "run" / "policy.pt"))
    last = ckpt.load_policy_file(str(tmp_path / "run" / "policy_last.pt"))
    assert chosen["evaluation"]["eval/lateral_error"] == 0.1 and chosen["step"] < run.step == last["step"]
    assert len(starts) == 3 and len(set(starts)) == 1 and starts[0] != mjland.tasks.CASE1   # perturbed, fixed
    assert validation.selection_score({"eval/success_rate": 0.5, "eval/lateral_error": None, "eval/return": 9.0}) < \
        validation.selection_score({"eval/success_rate": 0.5, "eval/lateral_error": 0.45, "eval/return": 0.0})


def test_wall_budget_and_perturbed_training(tmp_path):
    run = _train(_settings(steps=10_000, wall_budget_s=1e-3, perturb=True), _config(), tmp_path / "run")
    assert run.step < 1_000                                # stopped at the first episode end
    assert run.env.task.start != mjland.tasks.CASE1


@pytest.mark.xdist_group("short_run")
def test_resume_records_the_steps_of_each_leg(short_run, tmp_path):
    logdir = tmp_path / "run"
    shutil.copytree(short_run[1], logdir)   # as `_train(_settings(steps=30, wall_budget_s=600.0), ...)` left it
    _train(_settings(steps=60), _config(), logdir, resume=True)
    saved = json.load(open(logdir / "flags.json"))
    assert saved["settings"]["steps"] == 60 and saved["settings"]["wall_budget_s"] is None
    assert saved["resumes"] == [dict(steps=60, wall_budget_s=None, mjland_commit=rundir.source_commit())]
    assert saved["versions"]["mjland_commit"] == rundir.source_commit()


def _parsed(*argv) -> flags.FlagValues:
    values = flags.FlagValues()
    command.define_flags(values)
    values(["train.py", *argv])
    return values


@pytest.mark.xdist_group("short_run")
def test_resume_takes_the_flags_it_is_not_given_from_the_run(short_run, tmp_path):
    """`--resume --logdir X` continues X as it was started (here another preset, task settings and agent
    options than the defaults); a flag given in its place is checked like any other."""
    logdir = tmp_path / "run"
    shutil.copytree(short_run[1], logdir)   # `_settings(steps=30, wall_budget_s=600.0)`, `_config()`
    settings, config = command.resumed_run(_parsed("--resume", "--logdir", str(logdir), "--steps", "60"), str(logdir))
    assert settings == _settings(steps=60, wall_budget_s=600.0, threads=torch.get_num_threads())
    assert config == _config()
    _train(settings, config, logdir, resume=True)
    assert json.load(open(logdir / "flags.json"))["settings"]["steps"] == 60
    settings, config = command.resumed_run(_parsed("--resume", "--logdir", str(logdir), "--eval_episodes", "2",
                                                   "--tau", "0.5"), str(logdir))
    with pytest.raises(ValueError, match=r"agent.tau: saved 0.005, now 0.5, eval_episodes: saved 1, now 2"):
        _train(settings, config, logdir, resume=True)
    with pytest.raises(ValueError, match="holds no run"):
        command.resumed_run(_parsed("--resume"), str(tmp_path / "nothing"))


def test_weather_flags_change_only_their_own_fields_of_a_recorded_weather():
    recorded = mjland.Weather(wind=(1.0, 0.0, 0.0), wind_draw=3.0, w20_draw=(0.0, 7.7))
    assert cli.weather_from_flags(_parsed(), recorded) == recorded
    assert cli.weather_from_flags(_parsed("--wind_draw", "1"), recorded) == dataclasses.replace(recorded, wind_draw=1.0)
    assert cli.weather_from_flags(_parsed("--wind", "0,2,0", "--w20_draw", "1,2"), recorded) == dataclasses.replace(
        recorded, wind=(0.0, 2.0, 0.0), w20_draw=(1.0, 2.0))
    assert cli.weather_from_flags(_parsed("--turbulence", "light", "--turbulence_fraction", "0.5")) == mjland.Weather(
        turbulence="light", fraction=0.5)
    with pytest.raises(ValueError, match="not both"):
        cli.weather_from_flags(_parsed("--turbulence", "light"), recorded)


def test_source_commit_names_the_checkout_and_its_changes(tmp_path):
    import subprocess
    assert rundir.source_commit(str(tmp_path)) is None       # not a git checkout (an installed wheel)

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                              check=True, capture_output=True, text=True).stdout.strip()
    git("init", "-q")
    (tmp_path / "aero.py").write_text("CL_ALPHA = 5.0\n")
    git("add", "aero.py")
    git("commit", "-qm", "flight model")
    head = git("rev-parse", "HEAD")
    assert rundir.source_commit(str(tmp_path)) == head
    (tmp_path / "notes.txt").write_text("untracked files are not the code\n")
    (tmp_path / "results.json").write_text("{}\n")
    git("add", "results.json")
    git("commit", "-qm", "results")
    head = git("rev-parse", "HEAD")
    (tmp_path / "results.json").write_text('{"landed": 1}\n')   # results written meanwhile are not the code
    assert rundir.source_commit(str(tmp_path)) == head
    (tmp_path / "aero.py").write_text("CL_ALPHA = 4.0\n")
    assert rundir.source_commit(str(tmp_path)) == head + "+modified"
    (tmp_path / "mjland").mkdir()     # asked from a folder below the top, as mjland/ is
    assert rundir.source_commit(str(tmp_path / "mjland")) == head + "+modified"


# The weight-average run also sets update_every: one run of 100 env steps for both tests.
AVERAGING = _config(actor_average_tau=0.05, update_every=4)


@pytest.fixture(scope="module")
def averaged_run(tmp_path_factory):
    """An uninterrupted run of 100 env steps with the actor's weight average and update_every=4."""
    return _train(_settings(steps=100), AVERAGING, tmp_path_factory.mktemp("averaged") / "whole")


@pytest.mark.xdist_group("averaged_run")
def test_update_every_sets_the_update_to_data_ratio(averaged_run):
    assert averaged_run.agent.updates == averaged_run.step // 4


def test_the_late_actor_learning_rate_applies_from_its_env_step(tmp_path):
    """A run whose actor learns at a vanishing rate from its first env step keeps the actor its warm
    start made (that of a run with no RL update), while its critics learn."""
    warm_only = _train(_settings(steps=60), _config(learning_starts=10_000), tmp_path / "warm")
    late = _train(_settings(steps=60), _config(lr_actor_late=1e-12, lr_actor_late_from=1), tmp_path / "late")
    assert warm_only.agent.updates == 0 and late.agent.updates > 10
    for a, b in zip(warm_only.agent.actor.parameters(), late.agent.actor.parameters()):
        assert torch.allclose(a, b, rtol=0, atol=1e-8)
    assert not all(torch.equal(a, b) for a, b in zip(warm_only.agent.critics.parameters(),
                                                     late.agent.critics.parameters()))
    assert late.agent.actor_optimizer.param_groups[0]["lr"] == 1e-12


def test_the_late_actor_learning_rate_applies_to_the_dagger_rounds_cloning(tmp_path):
    """A DAgger round after the late rate's env step clones at that rate: with a vanishing one the
    round leaves the actor as behaviour cloning made it (that of a run whose round makes no update)."""
    dagger = dict(TINY, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=1, dagger_episodes=1)
    no_round_updates = _train(_settings(steps=1), preset("dagger", **dict(dagger, dagger_updates=0)),
                              tmp_path / "none")
    late = _train(_settings(steps=1), preset("dagger", **dict(dagger, dagger_updates=3, lr_actor_late=1e-12,
                                                              lr_actor_late_from=1)), tmp_path / "late")
    assert late.agent.actor_optimizer.param_groups[0]["lr"] == 1e-12
    for a, b in zip(no_round_updates.agent.actor.parameters(), late.agent.actor.parameters()):
        assert torch.allclose(a, b, rtol=0, atol=1e-8)


def test_dagger_rounds_fly_the_actor_and_store_the_autopilots_labels(tmp_path):
    config = preset("dagger", **dict(TINY, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=1,
                                     dagger_episodes=1, dagger_updates=3))
    run = _train(_settings(steps=1), config, tmp_path / "run")
    env = mjland.load("land_case1", state=True)
    env.reset()   # the autopilot bounds its course by the episode's yaw border, set at a reset
    for replay in (run.demos, run.replay):
        pilot = Autopilot(env)   # fed the stored states in order, it gives the stored labels
        steps = len(replay)
        expected = np.array([pilot.act(state) for state in replay._state[:steps]], np.float32)
        np.testing.assert_allclose(replay._label[:steps], expected, atol=1e-6)
    assert not np.allclose(run.demos._action[:len(run.demos)], run.demos._label[:len(run.demos)])
    # The round's episode counts as training env steps: it alone already passes steps=1.
    assert run.step == len(run.replay) > 1 and run.episodes == 1


def test_frame_stacked_actor_trains_and_acts_on_the_last_frames(tmp_path):
    config = preset("dagger", **dict(TINY, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=0,
                                     frame_stack=2))
    _train(_settings(steps=60), config, tmp_path / "run")
    env = mjland.load("land_case1")
    policy = mjland.load_policy(str(tmp_path / "run" / "policy.pt"), env)
    assert policy.actor.encoder.net[0].in_channels == 2
    start = env.reset()
    after = env.step(policy(start))
    policy(start)
    moving = policy(after)                                  # sees the start frame, then this one
    standing = policy(after._replace(step_type=dm_env.StepType.FIRST))   # this frame twice
    assert not np.allclose(moving, standing)


def _fresh_trainer(settings, config, path):
    run = rundir.RunDirectory(str(path))
    run.acquire()
    return trainer.Trainer(settings, config, run, _quiet())


@pytest.mark.xdist_group("short_run")
def test_init_policy_starts_the_actor_from_a_trained_one(short_run, tmp_path):
    first, logdir = short_run
    shipped = os.path.join(logdir, "policy_last.pt")
    averaging = dataclasses.replace(_config(), actor_average_tau=0.01)
    tuned = _fresh_trainer(_settings(steps=30), averaging, tmp_path / "tuned")
    tuned.load_actor(shipped)
    fresh = _fresh_trainer(_settings(steps=30), _config(), tmp_path / "fresh")
    for trained, started, target, average, untouched in zip(
            first.agent.actor.parameters(), tuned.agent.actor.parameters(), tuned.agent.actor_target.parameters(),
            tuned.agent.actor_average.parameters(), fresh.agent.actor.parameters()):
        assert torch.equal(trained, started) and torch.equal(trained, target) and torch.equal(trained, average)
        assert not torch.equal(trained, untouched)
    # A network that does not match, or no file, is refused before the run directory exists.
    with pytest.raises(ValueError, match=r"actor_hidden: saved \(32,\), now \(64,\)"):
        _train(_settings(init_policy=shipped), _config(actor_hidden=(64,)), tmp_path / "wider")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        _train(_settings(init_policy=str(tmp_path / "missing.pt")), _config(), tmp_path / "none")
    assert not (tmp_path / "wider").exists() and not (tmp_path / "none").exists()


@pytest.mark.xdist_group("short_run")
def test_init_policy_widens_a_shorter_frame_stack_to_act_as_it_did(short_run, tmp_path):
    single = os.path.join(short_run[1], "policy_last.pt")
    stacked = dataclasses.replace(_config(), frame_stack=3)
    tuned = _fresh_trainer(_settings(steps=30), stacked, tmp_path / "tuned")
    tuned.load_actor(single)
    env = mjland.load("land_case1")
    old = mjland.load_policy(single, env)
    timestep = env.reset()
    frames = [timestep.observation["image"]]
    for _ in range(2):
        timestep = env.step(old(timestep))
        frames.append(timestep.observation["image"])
    stack = np.concatenate(frames, axis=-1)                # oldest first, as History builds it
    assert tuned.agent.actor.encoder.net[0].in_channels == 3
    with torch.no_grad():
        widened = tuned.agent.actor(torch.as_tensor(stack[None]))[0].numpy()
        newest = old.actor(torch.as_tensor(frames[-1][None]))[0].numpy()
        oldest = old.actor(torch.as_tensor(frames[0][None]))[0].numpy()
    np.testing.assert_allclose(widened, newest, atol=1e-5)  # reads the newest image as the file did
    assert not np.allclose(newest, oldest)                  # (and the frames differ enough to tell)
    # Narrowing is refused, before the run directory exists.
    _train(_settings(steps=30), stacked, tmp_path / "three")
    with pytest.raises(ValueError, match="frame_stack: saved 3, now 1"):
        _train(_settings(init_policy=str(tmp_path / "three" / "policy_last.pt")), _config(), tmp_path / "narrow")
    assert not (tmp_path / "narrow").exists()


@pytest.mark.xdist_group("short_run")
def test_init_policy_widens_an_image_only_actor_to_read_the_sensors_as_it_did(short_run, tmp_path):
    """A one-image, image-only actor starts a `sensors` actor (4 images 3 steps apart and their readings):
    it acts as the file did on the newest image whatever the readings say, and learns from them."""
    single = os.path.join(short_run[1], "policy_last.pt")
    sensing = dataclasses.replace(_config(), frame_stack=4, history_stride=3, actor_sensors=True)
    tuned = _fresh_trainer(_settings(steps=30), sensing, tmp_path / "tuned")
    tuned.load_actor(single)
    old = mjland.load_policy(single, mjland.load("land_case1"))
    rng = np.random.default_rng(0)
    stack = torch.as_tensor(rng.integers(0, 256, (2, 128, 128, 4), dtype=np.uint8))
    readings = [torch.as_tensor(rng.normal(0.0, 5.0, (2, 4 * SENSOR_SIZE)), dtype=torch.float32) for _ in range(2)]
    with torch.no_grad():
        newest = old.actor(stack[..., -1:]).numpy()
        for sensors in readings:
            np.testing.assert_allclose(tuned.agent.actor(stack, sensors).numpy(), newest, atol=1e-5)
    assert not np.allclose(newest, old.actor(stack[..., :1]).detach().numpy())   # the frames differ enough to tell
    tuned.agent.actor(stack, readings[0]).sum().backward()
    assert tuned.agent.actor.head[0].weight.grad[:, -4 * SENSOR_SIZE:].abs().sum() > 0   # the readings' weights learn


@pytest.mark.xdist_group("averaged_run")
def test_the_weight_average_resumes_exactly(averaged_run, tmp_path):
    _train(_settings(steps=50), AVERAGING, tmp_path / "split")
    resumed = _train(_settings(steps=100), AVERAGING, tmp_path / "split", resume=True)
    for a, b, actor in zip(averaged_run.agent.actor_average.parameters(), resumed.agent.actor_average.parameters(),
                           averaged_run.agent.actor.parameters()):
        assert torch.equal(a, b) and not torch.equal(a, actor)


def test_without_resume_files_the_run_keeps_only_record_metrics_and_policies(tmp_path):
    run = _train(_settings(steps=60, resume_files=False), _config(), tmp_path / "run")
    names = set(os.listdir(tmp_path / "run"))
    assert {"flags.json", "metrics.csv", "policy.pt", "policy_last.pt", rundir.LOCK} <= names
    assert not {n for n in names if n.startswith(("replay", "checkpoint", "demos"))}
    assert run.step >= 60


def test_the_printed_disk_estimate_matches_the_run_directory(tmp_path):
    out = io.StringIO()
    # A full replay (1,000 slots, 1,100 steps) dominates the directory as in a real run (its demonstrations'
    # lengths are the estimate's guess); the size needs no updates.
    settings = _settings(steps=1100, eval_every=1100, checkpoint_every=1100)
    config = _config(update_every=1000, replay_capacity=1000)
    run = trainer.train(settings, config, str(tmp_path / "run"), progress=Progress(1100, stream=out, interactive=False))
    printed = next(line for line in out.getvalue().splitlines() if "will hold about" in line)
    estimate = trainer.expected_size_bytes(settings, config, run.agent)
    assert trainer.gigabytes(estimate) in printed
    size = rundir.RunDirectory(str(tmp_path / "run")).size_bytes()
    assert abs(estimate - size) <= 0.1 * size, (estimate, size)


def test_the_log_of_a_redirected_run_reads_as_lines_and_names_the_result(tmp_path, capsys):
    out = io.StringIO()
    config = preset("dagger", **dict(TINY, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=1,
                                     dagger_episodes=1, dagger_updates=3))
    run = trainer.train(_settings(steps=120), config, str(tmp_path / "run"),
                        progress=Progress(120, stream=out, interactive=False))
    log = out.getvalue()
    assert "\r" not in log
    for text in ("demonstrations: 1 autopilot flights ...", "behaviour cloning: 3 updates: done in",
                 "DAgger round 1/1", "validation at step", "will hold about"):
        assert text in log, text
    summary = trainer.result_summary(run)
    assert summary.startswith(f"result: {tmp_path / 'run' / 'policy.pt'} (the actor of the validation at env step")
    assert "policy_last.pt" in summary


def test_the_progress_line_shows_no_rate_inside_a_warm_start_phase(monkeypatch):
    """A DAgger round's env steps come between its cloning updates: no line with a rate or ETA then, and
    the loop's rate after the phase is its own (here 50 env steps/s), not the phase's."""
    from mjland.training import progress as progress_module
    clock = {"now": 1000.0}
    monkeypatch.setattr(progress_module.time, "time", lambda: clock["now"])
    out = io.StringIO()
    report = Progress(10_000, stream=out, interactive=False)
    report.start(0, 0)
    with report.phase("DAgger round 1/1"):
        for step in (100, 200):
            clock["now"] += 100.0              # slow: cloning updates between the flights
            report.update(step, 0, clock["now"] - 1000.0)
    for step in (700, 1200, 1700):
        clock["now"] += 10.0
        report.update(step, step // 2, clock["now"] - 1000.0)
    lines = out.getvalue().splitlines()
    assert lines[0] == "DAgger round 1/1 ..." and lines[1].startswith("DAgger round 1/1: done in")
    assert [line for line in lines if "ETA" in line] == [
        "[3m40s] step 1200/10000 (12%), 50 steps/s, 25 updates/s, ETA 2m56s; last validation: none yet"]


def test_the_rate_leaves_a_validation_out_and_the_eta_keeps_it(monkeypatch):
    """500 env steps in 10 s of training with a 40 s validation inside the interval: the line says 50
    steps/s (the loop's speed, not 500 in 50 s), and the ETA is the average since the loop began,
    validation included (1000 steps in 60 s: the 8000 left take 8 minutes)."""
    from mjland.training import progress as progress_module
    clock = {"now": 1000.0}
    monkeypatch.setattr(progress_module.time, "time", lambda: clock["now"])
    out = io.StringIO()
    report = Progress(10_000, stream=out, interactive=False)
    report.start(1000, 0)
    clock["now"] += 10.0
    report.update(1500, 250, 10.0)
    clock["now"] += 5.0
    with report.pause():
        clock["now"] += 40.0
    report.validation(1500, 55.0, {"eval/success_rate": 0.5, "eval/lateral_error": 0.3, "eval/return": 10.0}, False)
    clock["now"] += 5.0
    report.update(2000, 500, 60.0)
    assert out.getvalue().splitlines()[-1].startswith("[1m00s] step 2000/10000 (20%), 50 steps/s, 25 updates/s, ETA 8m00s")


def test_the_eta_is_the_wall_budget_left_when_the_budget_ends_the_run_first(monkeypatch):
    """1000 env steps in 100 s leave 8000 for 13m20s; a 200 s wall budget at 110 s of the run's wall ends
    it in 1m30s, and the line says so; a budget that outlasts the steps leaves the ETA as it is."""
    from mjland.training import progress as progress_module
    for budget, eta in ((200.0, "ETA 1m30s (the wall budget)"), (5000.0, "ETA 13m20s;")):
        clock = {"now": 1000.0}
        monkeypatch.setattr(progress_module.time, "time", lambda: clock["now"])
        out = io.StringIO()
        report = Progress(10_000, stream=out, interactive=False, wall_budget_s=budget)
        report.start(1000, 0)
        clock["now"] += progress_module.LOG_EVERY_S + 40.0
        report.update(2000, 500, 110.0)
        assert eta in out.getvalue().splitlines()[-1]


def test_a_resumed_run_shows_its_best_validation_until_its_next_one(monkeypatch):
    """The checkpoint keeps the best validation's selection score; the progress line of the resumed run
    shows it in a validation line's words, then each new validation as usual."""
    from mjland.training import progress as progress_module
    from mjland.training.trainer import selection_text
    from mjland.training.validation import selection_score
    for scalars in ({"eval/success_rate": 0.9, "eval/lateral_error": 0.23, "eval/return": 106.9},
                    {"eval/success_rate": 0.0, "eval/lateral_error": None, "eval/return": -40.0}):
        assert selection_text(selection_score(scalars)) == progress_module.validation_text(scalars)
    clock = {"now": 1000.0}
    monkeypatch.setattr(progress_module.time, "time", lambda: clock["now"])
    out = io.StringIO()
    report = Progress(10_000, stream=out, interactive=False)
    report.resumed(selection_text((0.9, -0.23, 106.9)))
    report.start(5000, 2000)
    clock["now"] += progress_module.LOG_EVERY_S
    report.update(6000, 2500, 100.0)
    assert out.getvalue().splitlines()[-1].endswith(
        "last validation: landed 90%, lateral error 0.23 m, return 106.9 (the best before the resume)")
    report.validation(6000, 100.0, {"eval/success_rate": 1.0, "eval/lateral_error": 0.1, "eval/return": 110.0}, True)
    clock["now"] += progress_module.LOG_EVERY_S
    report.update(7000, 3000, 160.0)
    assert out.getvalue().splitlines()[-1].endswith("last validation: landed 100%, lateral error 0.10 m, return 110.0")


def test_steps_default_to_the_tasks_own_and_a_resume_keeps_its_recorded():
    assert set(DEFAULT_STEPS) == set(mjland.TASKS)
    assert RunSettings().steps == 160_000 and RunSettings(task="land_random").steps == 400_000
    for argv, steps in ((["--task", "land_random"], 400_000), (["--task", "land_case3"], 160_000),
                        (["--task", "land_random", "--steps", "500"], 500)):
        values = flags.FlagValues()
        command.define_flags(values)
        values(["train.py"] + argv)
        assert command.settings_from_flags(values).steps == steps, argv
    values = flags.FlagValues()
    command.define_flags(values)
    values(["train.py", "--resume"])
    recorded = RunSettings(task="land_random", steps=160_000)
    assert command.settings_from_flags(values, recorded).steps == 160_000


def test_flags_have_the_agent_options_types_and_refuse_bad_values():
    values = flags.FlagValues()
    command.define_flags(values)
    values(["train.py", "--conv_channels", "8,16", "--tau", "0.01", "--twin_critics=false", "--steps", "500",
            "--wind", "0,2,0", "--turbulence", "light", "--turbulence_fraction", "0.5", "--num_envs", "3"])
    assert command.agent_overrides(values) == dict(conv_channels=(8, 16), tau=0.01, twin_critics=False)
    settings = command.settings_from_flags(values)
    assert settings.steps == 500 and settings.weather == mjland.Weather((0, 2, 0), "light", fraction=0.5)
    assert settings.agent == "recipe" and settings.num_envs == 3
    for bad in (["--tau", "fast"], ["--critic_input", "pixels"], ["--steps", "0"], ["--num_envs", "0"]):
        with pytest.raises(flags.IllegalFlagValueError):
            fresh = flags.FlagValues()
            command.define_flags(fresh)
            fresh(["train.py", *bad])
    fresh = flags.FlagValues()
    command.define_flags(fresh)
    fresh(["train.py", "--conv_channels", "8,x"])
    with pytest.raises(ValueError, match="--conv_channels: expected comma-separated integers"):
        command.agent_overrides(fresh)


def test_a_resume_removes_what_a_kill_left_beside_the_checkpoint(tmp_path):
    """A kill inside a write leaves a .tmp file, and one between the replay and checkpoint writes an
    orphan replay file (up to GBs each); the checkpoint's own replay file stays."""
    run = rundir.RunDirectory(str(tmp_path))
    for name in ("replay-100.npz", "replay-200.npz", "checkpoint.pt.tmp", "replay-300.npz.tmp", "metrics.csv"):
        (tmp_path / name).write_bytes(b"x")
    assert run.remove_orphans("replay-100.npz") == ["checkpoint.pt.tmp", "replay-200.npz", "replay-300.npz.tmp"]
    assert sorted(os.listdir(tmp_path)) == ["metrics.csv", "replay-100.npz"]


def test_the_default_preset_learns_its_teacher_where_an_untrained_actor_does_not(tmp_path):
    """A short `recipe` warm start (demonstrations and cloning, tiny networks) brings the actor's
    commands on a fresh autopilot landing well closer to the autopilot's than an untrained actor's."""
    # 100 cloning updates: the error ratio measured 0.041 (0.037 with 400), against the 0.5 asserted.
    config = preset("recipe", **dict(TINY, demo_episodes=3, bc_pretrain_updates=100, dagger_iterations=0,
                                     lr_actor=1e-3))
    run = _train(_settings(steps=1, agent="recipe"), config, tmp_path / "run")
    untrained = DDPG(config, run.env.action_spec(), STATE_SIZE, seed=0)
    env = mjland.load("land_case2", state=True, seed=7)   # a start and seed the warm start never flew
    pilot, timestep, images, commands = Autopilot(env), env.reset(), [], []
    while not timestep.last():
        command = pilot(timestep)
        images.append(timestep.observation["image"])
        commands.append(command)
        timestep = env.step(command)
    scale = (SPEC_MAX - SPEC_MIN) / 2

    def error(agent):
        acted = np.array([agent.act(image, explore=False) for image in images])
        return float(np.mean(((acted - np.array(commands)) / scale) ** 2))
    assert error(run.agent) < 0.5 * error(untrained), (error(run.agent), error(untrained))


# -- many env workers (--num_envs) ----------------------------------------------------------

def _weights(run):
    return [p.detach().clone() for p in (*run.agent.actor.parameters(), *run.agent.critics.parameters())]


def _same_run(a, b, logdir_a, logdir_b):
    assert (a.step, a.agent.updates, a.episodes) == (b.step, b.agent.updates, b.episodes)
    assert all(torch.equal(x, y) for x, y in zip(_weights(a), _weights(b)))
    assert _logged(logdir_a) == _logged(logdir_b)


@pytest.fixture(scope="module")
def two_worker_run(tmp_path_factory):
    """A run of 160 env steps with two env workers, and its directory."""
    logdir = tmp_path_factory.mktemp("workers") / "whole"
    return _train(_settings(steps=160, num_envs=2), _config(), logdir), str(logdir)


@pytest.fixture(scope="module")
def two_worker_resumed(tmp_path_factory):
    """The same run flown again, with two env workers started anew: 60 env steps, then resumed to 160.
    Returns the resumed run, its directory and a copy of the directory as the first leg left it."""
    root = tmp_path_factory.mktemp("workers-split")
    split, first_leg = root / "split", root / "first_leg"
    _train(_settings(steps=60, num_envs=2), _config(), split)
    shutil.copytree(split, first_leg)
    return _train(_settings(steps=160, num_envs=2), _config(), split, resume=True), str(split), str(first_leg)


@pytest.mark.xdist_group("two_worker_run")   # one worker flies the fixtures once (pytest -n)
def test_num_envs_2_is_reproducible(two_worker_run, two_worker_resumed):
    """A second run of the same settings holds the same weights and metrics: the resumed run, whose
    first leg started its workers from scratch (a third 160-step run would prove nothing more)."""
    whole, logdir = two_worker_run
    again, again_logdir, _ = two_worker_resumed
    _same_run(whole, again, logdir, again_logdir)
    assert workers.seeds(0, 0) != workers.seeds(0, 1) != workers.seeds(1, 1)   # each worker its own draws


@pytest.mark.xdist_group("whole_run")
def test_num_envs_1_is_the_in_process_run(whole_run, resumed_run):
    """With one env nothing changes: no worker process (whole_run flies with them forbidden), the
    weights and metrics of the default run."""
    one, one_logdir = whole_run
    default, default_logdir = resumed_run
    _same_run(default, one, default_logdir, one_logdir)


def _episode_slots(replay):
    """(first slot, steps) of each episode in a replay that has not wrapped: runs of valid transitions."""
    valid = np.concatenate([[False], replay._valid[:replay._size], [False]]).astype(int)
    starts, ends = np.flatnonzero(np.diff(valid) == 1), np.flatnonzero(np.diff(valid) == -1)
    return [(int(start), int(end - start)) for start, end in zip(starts, ends)]


def test_workers_feed_whole_labelled_episodes_at_the_presets_update_ratio(tmp_path):
    """Two workers: one update per update_every env steps as with one env; every episode in the replay
    whole, in the order logged; every label the autopilot's for the state stored with it."""
    config = preset("dagger", **dict(TINY, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=0,
                                     update_every=4))
    run = _train(_settings(steps=200, num_envs=2), config, tmp_path / "run")
    assert run.step >= 200 and run.agent.updates == run.step // 4
    logged = [int(float(value)) for _, _, name, value in _logged(tmp_path / "run") if name == "train/episode_steps"]
    episodes = _episode_slots(run.replay)
    assert [steps for _, steps in episodes] == logged and len(logged) == run.episodes >= 2
    env = mjland.load("land_case1", state=True)
    env.reset()   # the fixed start (perturb=False): the yaw border the workers' autopilots flew with
    for first, steps in episodes:
        pilot = Autopilot(env)   # a fresh autopilot per episode, as each worker's is at a reset
        expected = np.array([pilot.act(state) for state in run.replay._state[first:first + steps]], np.float32)
        np.testing.assert_allclose(run.replay._label[first:first + steps], expected, atol=1e-6)


@pytest.mark.xdist_group("two_worker_run")
def test_a_run_with_workers_resumes_exactly_and_only_with_its_num_envs(two_worker_run, two_worker_resumed,
                                                                         tmp_path):
    """The checkpoint keeps the workers' unfinished episodes (start state and actions); the resumed run
    flies them again and continues as the uninterrupted run did. Another num_envs is refused."""
    whole, logdir = two_worker_run
    resumed, split, first_leg = two_worker_resumed
    saved = ckpt.load_checkpoint(os.path.join(first_leg, "checkpoint.pt"))
    assert any(lane["actions"] for lane in saved["workers"]["lanes"])   # an episode was in flight
    shutil.copytree(first_leg, tmp_path / "split")
    with pytest.raises(ValueError, match="num_envs: saved 2, now 1"):
        _train(_settings(steps=160), _config(), tmp_path / "split", resume=True)
    assert resumed.step > saved["step"] and resumed.episodes > saved["episodes"]
    _same_run(whole, resumed, logdir, split)


# -- looks (--look) ---------------------------------------------------------------------------

def test_a_run_with_random_looks_trains_in_new_looks_and_validates_in_the_same_ones(tmp_path):
    """`look="random"`: each training episode draws a look from `looks.TRAINING`, the validation starts
    fly the same looks at every validation, and the run's record keeps the option."""
    from mjland.sim import looks
    run = _train(_settings(steps=120, look="random"), _config(), tmp_path / "run")
    assert run.episodes >= 2
    trained = run.env.task.look
    assert trained is not None and trained != looks.DEFAULT and looks.TRAINING.outside(trained) == []
    run.env.reset()
    assert run.env.task.look != trained   # a new draw each episode
    validator = validation.Validator(validation.ValidatorSpec("land_case1", mjland.Weather(), "random", run.config,
                                                              2, 1))
    actor = run.agent.deployed_actor.state_dict()
    first = validator.validate(actor)
    last_look = validator.env.task.look
    assert validator.validate(actor) == first
    assert validator.env.task.look == last_look
    record = json.load(open(tmp_path / "run" / "flags.json"))
    assert record["settings"]["look"] == "random"
    spec = workers.WorkerSpec("land_case1", 3, mjland.Weather(), False, False, look="random")
    worker = workers._Episodes(spec)
    worker.begin()
    assert worker.env.task.look is not None   # env workers fly the run's looks too


@pytest.mark.parametrize("look, message", [("dusk", "held out"), ("low_light_noisy", "held out"),
                                           ("sunset", "sunset"), (0.7, "must be a name")])
def test_training_refuses_held_out_and_unknown_looks(look, message):
    with pytest.raises(ValueError, match=message):
        _settings(look=look)


# -- validations in a process of their own (validation_process, the default) -------------------

def _policy_file(logdir):
    return ckpt.load_policy_file(os.path.join(logdir, "policy.pt"))


def _same_policy_file(a, b):
    assert (a["step"], a["evaluation"]) == (b["step"], b["evaluation"])
    assert a["actor"].keys() == b["actor"].keys()
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"])


@pytest.mark.xdist_group("whole_run")
def test_validations_in_their_own_process_give_the_in_process_ones(whole_run, tmp_path):
    """The same validations to the bit (rows, chosen step, its scores and actor) and the same training."""
    whole, whole_dir = whole_run
    apart = _train(_settings(steps=160, validation_process=True), _config(), tmp_path / "apart")
    assert apart.validations is None   # the validator process is closed at the end
    assert (apart.step, apart.agent.updates) == (whole.step, whole.agent.updates)
    assert all(torch.equal(x, y) for x, y in zip(_weights(apart), _weights(whole)))
    assert len({row[0] for row in _logged(tmp_path / "apart") if row[2].startswith("eval/")}) >= 2
    assert sorted(_logged(tmp_path / "apart")) == sorted(_logged(whole_dir))
    _same_policy_file(_policy_file(tmp_path / "apart"), _policy_file(whole_dir))


@pytest.mark.xdist_group("whole_run")
@pytest.mark.parametrize("resumed_apart", [False, True], ids=["resumed_in_process", "resumed_apart"])
def test_a_run_killed_with_a_validation_in_flight_resumes_to_the_uninterrupted_run(
        whole_run, tmp_path, monkeypatch, resumed_apart):
    """Its checkpoint holds a validation in flight whose rows were logged before the kill. The resumed
    run (with or without a validator process: a resume may change it) flies it again, logs each row
    once and trains and chooses what an uninterrupted run did."""
    whole, whole_dir = whole_run
    killed = str(tmp_path / "killed")
    save, collect, in_flight_at_saves = trainer.Trainer.save, trainer.Trainer._collect_validations, []

    def save_noting_in_flight(self, wall):
        save(self, wall)
        in_flight_at_saves.append(len(self.validations.in_flight()))

    def hold_until_a_checkpoint_has_one_then_die(self, logger, wait=False):
        if wait or any(in_flight_at_saves):
            collect(self, logger, wait=True)
            raise KeyboardInterrupt
    monkeypatch.setattr(trainer.Trainer, "save", save_noting_in_flight)
    monkeypatch.setattr(trainer.Trainer, "_collect_validations", hold_until_a_checkpoint_has_one_then_die)
    with pytest.raises(KeyboardInterrupt):
        _train(_settings(steps=160, validation_process=True), _config(), killed)
    monkeypatch.undo()
    held = ckpt.load_checkpoint(os.path.join(killed, "checkpoint.pt"))
    assert [sent["step"] for sent in held["validations"]] == [held["step"]]   # sent just before the checkpoint
    assert {row[0] for row in _logged(killed) if row[2].startswith("eval/")} == {str(held["step"])}
    resumed = _train(_settings(steps=160, validation_process=resumed_apart), _config(), killed, resume=True)
    assert all(torch.equal(x, y) for x, y in zip(_weights(resumed), _weights(whole)))
    rows = _logged(killed)
    assert len(rows) == len(set(rows)) and sorted(rows) == sorted(_logged(whole_dir))
    _same_policy_file(_policy_file(killed), _policy_file(whole_dir))


def test_a_validator_that_fails_says_why():
    spec = validation.ValidatorSpec("land_moon", mjland.Weather(), None, _config(), 1, 1)
    validator = validation.ValidationProcess(spec)
    try:
        validator.send(validation.Validation(0, 0, 0.0, {}))
        with pytest.raises(workers.WorkerError, match=r"validator failed:(.|\n)*land_moon"):
            validator.collect(wait=True)
    finally:
        validator.close()


def test_a_script_without_a_main_guard_starts_server_processes(tmp_path):
    """A server process is a fresh interpreter: it does not run the caller's script again, so a
    script that trains needs no `if __name__ == "__main__":`."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import mjland\n"
        "from mjland.training import workers\n"
        "print('script ran')\n"
        "spec = workers.WorkerSpec('land_case1', 3, mjland.Weather(), False, False)\n"
        "server = workers.ServerProcess(workers._Episodes, spec, 'env worker 0')\n"
        "server.send('begin')\n"
        "print('started at', server.receive().timestep.observation['image'].shape)\n"
        "server.close()\n")
    import subprocess
    import sys
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["script ran", "started at (128, 128, 1)"]


def test_the_learner_and_the_validator_share_the_machines_threads():
    cores = torch.get_num_threads()
    assert trainer.default_threads(True) == max(1, cores // 2) and trainer.default_threads(False) == cores
