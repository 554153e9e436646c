"""The sweep: trials as run directories on in-process Ray, a killed trial resumed without rerunning the
finished one, and the report's numbers by hand."""

import csv
import glob
import json
import os
import signal
import threading
import time

import pytest
from absl import flags

from experiments import sweep
from mjland.agent.checkpoint import load_checkpoint, load_policy_file

# Tiny networks and few updates: a trial of a few hundred env steps takes seconds, not minutes.
TINY_FLAGS = ["--set=conv_channels=4", "--set=actor_hidden=16", "--set=critic_hidden=16", "--set=batch_size=8",
              "--set=learning_starts=100", "--set=update_every=20", "--set=replay_capacity=2000"]
TINY_GRID = dict(conv_channels=[[4]], actor_hidden=[[16]], critic_hidden=[[16]], batch_size=[8],
                 learning_starts=[100], update_every=[20], replay_capacity=[2000])


def trials_of(argv: list) -> list:
    """The trials `python -m experiments.sweep <argv>` would run."""
    values = flags.FlagValues()
    sweep.define_flags(values)
    values(["sweep"] + argv)
    return sweep.trials_from_flags(values)


def metrics_rows(path: str) -> list:
    with open(os.path.join(path, "metrics.csv"), newline="") as f:
        return list(csv.DictReader(f))


def validations(path: str) -> dict:
    """{env step: landed rate} of the run's validations, from its metrics.csv."""
    return {int(r["step"]): float(r["value"]) for r in metrics_rows(path) if r["name"] == "eval/success_rate"}


def kill_at_first_checkpoint(path: str, killed: dict) -> None:
    """Kills the process training in `path` (the pid its run.lock names) once it holds a checkpoint."""
    deadline = time.time() + 400
    while time.time() < deadline:
        if os.path.exists(os.path.join(path, "policy_last.pt")):
            killed["error"] = "the trial finished before it could be killed"
            return
        if os.path.exists(os.path.join(path, "checkpoint.pt")):
            killed["pid"] = int(open(os.path.join(path, "run.lock")).read())
            os.kill(killed["pid"], signal.SIGKILL)
            return
        time.sleep(0.05)
    killed["error"] = "timed out waiting for the trial's checkpoint"


@pytest.fixture(scope="module")
def resumed_sweep(tmp_path_factory):
    """A two-seed sweep on in-process Ray whose seed-1 trial is killed at its first checkpoint while
    seed 0 trains to the end; then the same sweep again. Returns what each stage left."""
    ray = pytest.importorskip("ray", reason="Ray Tune is not installed (pip install -e '.[sweep]')")
    pytest.importorskip("ray.tune", reason="Ray Tune is not installed (pip install -e '.[sweep]')")
    root = tmp_path_factory.mktemp("sweep")
    out, grid = root / "out", root / "grid.json"
    grid.write_text(json.dumps(dict(agents=["paper"], seeds=[0, 1], set=TINY_GRID)))
    argv = [f"--grid={grid}", f"--out={out}", "--steps=160", "--eval_every=80", "--eval_episodes=1",
            "--checkpoint_every=40"]
    trials = trials_of(argv)
    done, victim = (str(out / t.name) for t in trials)
    # Ray starts its workers at nice 15: beside the other test worker (pytest -n) they would barely run.
    environment = pytest.MonkeyPatch()
    environment.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        killed = {}
        killer = threading.Thread(target=kill_at_first_checkpoint, args=(victim, killed), daemon=True)
        killer.start()
        first = sweep.run_sweep(trials, str(out))
        killer.join()
        assert "error" not in killed, killed.get("error")
        state = dict(failed=first, done=done, victim=victim,
                     finished_metrics=open(os.path.join(done, "metrics.csv"), "rb").read(),
                     finished_mtime=os.stat(os.path.join(done, "metrics.csv")).st_mtime_ns,
                     finished_before=os.path.exists(os.path.join(done, "policy_last.pt")),
                     victim_finished=os.path.exists(os.path.join(victim, "policy_last.pt")),
                     checkpoint_step=load_checkpoint(os.path.join(victim, "checkpoint.pt"))["step"])
        state["kept"] = [r for r in metrics_rows(victim) if int(r["step"]) <= state["checkpoint_step"]]
        state["second"] = sweep.run_sweep(trials_of(argv), str(out))   # the same command again
    finally:
        ray.shutdown()
        environment.undo()
    return dict(state, out=out, trials=trials)


@pytest.mark.xdist_group("sweep")   # one worker flies the sweep fixture once (pytest -n)
def test_a_sweep_trains_each_trial_in_its_run_directory(resumed_sweep):
    out, trials = resumed_sweep["out"], resumed_sweep["trials"]
    names = [t.name for t in trials]
    assert names == [f"land_case1-paper-seed{s}-conv_channels=4-actor_hidden=16-critic_hidden=16-batch_size=8-"
                     "learning_starts=100-update_every=20-replay_capacity=2000" for s in (0, 1)]
    report = json.loads((out / "sweep.json").read_text())
    for name, row in zip(names, report["trials"]):
        run = out / name
        for file in ("flags.json", "metrics.csv", "checkpoint.pt", "policy.pt", "policy_last.pt"):
            assert (run / file).exists(), file
        recorded = json.loads((run / "flags.json").read_text())
        assert recorded["settings"]["threads"] == 1 and recorded["settings"]["device"] == "cpu"   # 1 CPU a trial
        assert recorded["config"]["actor_hidden"] == [16] and recorded["settings"]["perturb"] is True
        steps = validations(run)
        assert len(steps) == 2 and min(steps) >= 80 and max(steps) >= 160   # every 80 env steps, and at the end
        assert load_policy_file(str(run / "policy_last.pt"))["step"] == max(steps)
        # Tune received every validation, in the trial's own directory name (the killed trial's in
        # both invocations: a validation logged after its checkpoint is flown again).
        reported = [json.loads(line) for path in glob.glob(str(out / "tune" / "sweep-*" / name / "result.json"))
                    for line in open(path)]
        assert {r["env_steps"]: r["eval/success_rate"] for r in reported} == steps
        assert row["name"] == name and row["status"] == "finished" and row["validations"] == 2
        assert row["final"]["step"] == max(steps) and row["final"]["landed_rate"] == steps[max(steps)]
    group, = report["groups"]
    assert group["group"] == names[0].replace("-seed0", "") and group["seeds"] == [0, 1] and group["finished"] == 2
    finals = [validations(out / name)[max(validations(out / name))] for name in names]
    assert group["final_landed_rate"] == dict(median=sum(finals) / 2, min=min(finals), max=max(finals), n=2)
    assert group["pooled_landed"]["episodes"] == 2
    table = (out / "sweep.md").read_text()
    assert f"| {group['group']} | 0,1 | 2/2 |" in table and all(f"| {name} | finished |" in table for name in names)
    assert (out / "sweep_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # --report_only rebuilds the same report from the run directories.
    (out / "sweep.json").unlink()
    sweep.write_report(str(out))
    assert json.loads((out / "sweep.json").read_text()) == report


@pytest.mark.xdist_group("sweep")   # one worker flies the sweep fixture once (pytest -n)
def test_a_killed_sweep_resumes_without_rerunning_its_finished_trial(resumed_sweep):
    killed, done = resumed_sweep["victim"], resumed_sweep["done"]
    assert list(resumed_sweep["failed"]) == [os.path.basename(killed)] and not resumed_sweep["victim_finished"]
    assert resumed_sweep["finished_before"] and resumed_sweep["second"] == {}
    # The finished trial was not run again: its files are as it left them.
    assert open(os.path.join(done, "metrics.csv"), "rb").read() == resumed_sweep["finished_metrics"]
    assert os.stat(os.path.join(done, "metrics.csv")).st_mtime_ns == resumed_sweep["finished_mtime"]
    assert "resumes" not in json.load(open(os.path.join(done, "flags.json")))
    assert len(glob.glob(os.path.join(os.path.dirname(done), "tune", "sweep-*", os.path.basename(done)))) == 1
    # The killed one resumed from its checkpoint: its rows up to it kept, every validation once.
    assert len(json.load(open(os.path.join(killed, "flags.json")))["resumes"]) == 1
    checkpoint_step = resumed_sweep["checkpoint_step"]
    assert [r for r in metrics_rows(killed) if int(r["step"]) <= checkpoint_step] == resumed_sweep["kept"]
    steps = [int(r["step"]) for r in metrics_rows(killed) if r["name"] == "eval/success_rate"]
    assert steps == sorted(set(steps)) and steps[-1] >= 160
    assert load_policy_file(os.path.join(killed, "policy_last.pt"))["step"] >= 160


def test_grid_names_orders_and_types_its_trials():
    trials = sweep.grid(["land_case1", "land_case2"], ["recipe"], [0, 1],
                        {"lr_actor": [3e-5, 1e-4], "perturb": [False]}, dict(steps=1000))
    assert [t.name for t in trials[:2]] == ["land_case1-recipe-seed0-lr_actor=3e-05-perturb=false",
                                            "land_case1-recipe-seed0-lr_actor=0.0001-perturb=false"]
    assert [t.seed for t in trials] == [0] * 4 + [1] * 4                  # every combination once, seed by seed
    assert trials[0].options == {"lr_actor": 3e-5} and trials[0].settings == dict(steps=1000, perturb=False)
    group = "land_case1-recipe-lr_actor=3e-05-perturb=false"
    assert sweep.group_of(trials[0].name) == sweep.group_of(trials[4].name) == group
    settings = trials[0].run_settings(threads=2, device="cpu")
    assert (settings.steps, settings.perturb, settings.threads, settings.seed) == (1000, False, 2, 0)
    assert trials[0].config().lr_actor == 3e-5 and trials[0].config().bc_weight == 40.0   # the rest is the preset's
    assert sweep.parse_value("actor_hidden", "64x32") == (64, 32) == sweep.parse_value("actor_hidden", [64, 32])
    assert sweep.parse_value("bc_weight", "4") == 4.0 and sweep.parse_value("twin_critics", "False") is False
    assert sweep.parse_value("steps", 500) == 500 and sweep.parse_value("wall_budget_s", 60) == 60.0


def test_a_trial_without_steps_trains_for_its_tasks_default():
    trials = trials_of(["--tasks", "land_case1,land_random"])
    assert [trial.run_settings(threads=1, device="cpu").steps for trial in trials] == [160_000, 400_000]
    trials = trials_of(["--tasks", "land_random", "--steps", "500"])
    assert trials[0].run_settings(threads=1, device="cpu").steps == 500


def test_a_look_reaches_every_trial_and_a_held_out_one_is_refused():
    (trial,) = trials_of(["--look=random"])
    assert trial.run_settings(threads=1, device="cpu").look == "random"
    (trial,) = trials_of(["--look=dusk"])
    with pytest.raises(ValueError, match="'dusk' is held out"):
        trial.run_settings(threads=1, device="cpu")


def test_bad_grids_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="--set lr_critc: not an agent option or a run setting"):
        sweep.parse_value("lr_critc", "1e-3")
    with pytest.raises(ValueError, match="--set steps: '1.5' is not an integer"):
        sweep.parse_value("steps", "1.5")
    with pytest.raises(ValueError, match="--set actor_hidden: '64,x' is not integers written 16x16"):
        sweep.parse_value("actor_hidden", "64,x")
    with pytest.raises(ValueError, match="trial land_case1-recipe-seed0-lr_actor=-1: agent option lr_actor must be"):
        sweep.plan(sweep.grid(["land_case1"], ["recipe"], [0], {"lr_actor": [-1.0]}, {}), str(tmp_path), 1, 0)
    with pytest.raises(ValueError, match="Unknown task 'land_case9'"):
        sweep.plan(sweep.grid(["land_case9"], ["recipe"], [0], {}, {}), str(tmp_path), 1, 0)
    with pytest.raises(ValueError, match="trials named twice"):
        sweep.plan(sweep.grid(["land_case1"], ["recipe"], [0, 0], {}, {}), str(tmp_path), 1, 0)
    with pytest.raises(ValueError, match="--gpus_per_trial 0.5: the Ray cluster has 0 GPUs in all"):
        sweep.check_resources({"CPU": 2.0}, 1, 0.5)
    grid = tmp_path / "grid.json"
    grid.write_text(json.dumps(dict(seed=[0])))
    with pytest.raises(ValueError, match=r"unknown keys \['seed'\]"):
        trials_of([f"--grid={grid}"])
    with pytest.raises(ValueError, match="--seeds: expected integers"):
        trials_of(["--seeds=0,one"])
    with pytest.raises(ValueError, match="holds no run directories"):
        sweep.write_report(str(tmp_path))


def test_wilson_interval_by_hand():
    # p = 5/10, z = 1.96: centre (0.5 + 0.19208) / 1.38415 = 0.5, half 1.96 sqrt(0.025 + 0.0096) / 1.38415 = 0.2634.
    assert sweep.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert sweep.wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert sweep.wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    with pytest.raises(ValueError, match="0 <= successes <= n"):
        sweep.wilson_interval(3, 2)


def test_curve_spread_holds_each_runs_last_validation():
    a = [dict(step=100, success_rate=0.0, lateral_error=None), dict(step=200, success_rate=0.5, lateral_error=0.4),
         dict(step=300, success_rate=1.0, lateral_error=0.2)]
    b = [dict(step=150, success_rate=0.2, lateral_error=0.6), dict(step=250, success_rate=0.4, lateral_error=0.3)]
    xs, median, low, high = sweep.curve_spread([a, b], "step", "success_rate")
    # From b's first validation (150) to b's last (250); a holds 0.0 at 150, 0.5 at 200 and 250.
    assert xs.tolist() == [150, 200, 250]
    assert median.tolist() == pytest.approx([0.1, 0.35, 0.45]) and low.tolist() == [0.0, 0.2, 0.4]
    assert high.tolist() == [0.2, 0.5, 0.5]
    _, median, low, _ = sweep.curve_spread([a, b], "step", "lateral_error")
    # a's first validation had no touchdown: unknown, so b's value alone at 150.
    assert median.tolist() == pytest.approx([0.6, 0.5, 0.35]) and low.tolist() == [0.6, 0.4, 0.3]


def test_groups_aggregate_their_seeds():
    def row(seed, rate, lateral, first, chosen):
        final = dict(landed_rate=rate, landings=round(rate * 10), lateral_error=lateral)
        return dict(group="g", task="land_case1", agent="recipe", seed=seed, episodes=10, status="finished",
                    final=final, first_landing=first and dict(step=first, wall_s=first / 10),
                    chosen=dict(step=chosen, wall_s=chosen / 10, landed_rate=rate))
    group, = sweep.group_summaries([row(0, 0.8, 0.1, 4000, 9000), row(1, 0.0, None, None, 2000),
                                    row(2, 0.5, 0.3, 6000, 8000)])
    assert group["final_landed_rate"] == dict(median=0.5, min=0.0, max=0.8, n=3)
    assert group["final_lateral_error"] == dict(median=pytest.approx(0.2), min=0.1, max=0.3, n=2)
    assert group["landed_seeds"] == 2 and group["first_landing_steps"] == dict(median=5000, min=4000, max=6000, n=2)
    assert group["chosen_wall_s"] == dict(median=800, min=200, max=900, n=3)
    assert group["pooled_landed"]["landings"] == 13 and group["pooled_landed"]["episodes"] == 30
    assert group["pooled_landed"]["ci"] == sweep.wilson_interval(13, 30)
