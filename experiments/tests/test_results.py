"""The report's tools: shipping a run's own choice, the commands that remake it, evaluation, pages."""

import csv
import dataclasses
import json
import os
import re
import shutil

import imageio.v2 as imageio
import numpy as np
import pytest

from experiments import results
from mjland.agent.config import preset
from mjland.training.settings import RunSettings
from mjland.weather import Weather


def _flags_json(**settings):
    record = json.loads(json.dumps(dataclasses.asdict(RunSettings(**dict(dict(task="land_case1", agent="recipe"),
                                                                         **settings)))))
    return dict(settings=record, versions=dict(machine="test CPU", mjland_commit="c" * 40),
                config=json.loads(json.dumps(dataclasses.asdict(preset(record["agent"], demo_episodes=60)))))


@pytest.fixture
def report(tmp_path, monkeypatch):
    """The results module writing into tmp_path, and a finished run holding the shipped case-1 policy."""
    for name, value in dict(POLICIES=tmp_path / "policies", DOCS=tmp_path / "docs", CURVES=tmp_path / "docs" / "curves",
                            RESULTS_JSON=tmp_path / "docs" / "results.json",
                            RESULTS_PAGE=tmp_path / "docs" / "results.md").items():
        monkeypatch.setattr(results, name, str(value))
    monkeypatch.setattr(results, "CONDITIONS", {"fixed start": (1, False, None), "perturbed starts": (None, True, None)})
    (tmp_path / "policies").mkdir()
    run = tmp_path / "runs" / "land_case1-recipe-seed0"
    run.mkdir(parents=True)
    shutil.copyfile(os.path.join(results.ROOT, "policies", "land_case1.pt"), run / "policy.pt")
    flags_json = dict(_flags_json(steps=8000, eval_every=4000), started=dict(steps=4000, wall_budget_s=None),
                      resumes=[dict(steps=8000, wall_budget_s=None, mjland_commit="c" * 40)])
    json.dump(flags_json, open(run / "flags.json", "w"))
    with open(run / "metrics.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", "updates", "wall_s", "name", "value"])
        for step, wall, landed in ((4000, 50.0, 0.0), (8000, 99.0, 1.0)):
            writer.writerow([step, step // 2, wall, "train/return", 1.0])
            for key, value in (("return", 10.0 * landed), ("success_rate", landed), ("final_height", 0.13),
                               ("lateral_error", None if not landed else 0.02)):
                writer.writerow([step, step // 2, wall, f"eval/{key}", value])
    return tmp_path, run


def test_ship_copies_the_runs_own_choice_with_the_commands_that_made_it(report):
    tmp_path, run = report
    written = results.ship(str(run), "land_case1")
    summary = open(written[-1]).read()
    commands = summary.split("```sh\n")[1].split("```")[0].splitlines()
    assert commands[0] == ("python train.py --task land_case1 --agent recipe --seed 0 --eval_every 4000 "
                           "--demo_episodes 60 --steps 4000")
    assert commands[1].endswith("--steps 8000 --resume")
    assert "landed" in summary and "test CPU" in summary and "c" * 40 in summary
    assert len(summary.splitlines()) < 15
    header, rows = results.load_curve(written[2])
    assert header == dict(task="land_case1", agent="recipe", seed="0") and [r["step"] for r in rows] == [4000, 8000]
    os.remove(run / "policy.pt")
    with pytest.raises(ValueError, match="policy.pt: no such file"):
        results.ship(str(run), "land_case1")


def test_train_commands_repeat_every_setting_that_differs():
    flags_json = _flags_json(task="land_random", seed=9, steps=1000, weather=Weather(
        wind=(0.0, 2.0, 0.0), turbulence="light", fraction=0.5), assumed_turbulence="light", perturb=False, threads=1)
    command, = results.train_commands(flags_json, "land_random-mixed")
    assert command == ("python train.py --task land_random --agent recipe --seed 9 --threads 1 "
                       "--assumed_turbulence light --noperturb --wind 0,2,0 --turbulence light "
                       "--turbulence_fraction 0.5 --demo_episodes 60 --logdir runs/land_random-mixed --steps 1000")


def test_evaluate_flies_policy_and_autopilot_on_the_same_starts(report):
    tmp_path, run = report
    results.ship(str(run), "land_case1")
    evaluated = results.evaluate_all(["land_case1"], episodes=2, progress=lambda line: None)
    cells = evaluated["land_case1"]
    assert cells["fixed start"]["policy"]["success_rate"] == 1.0           # the shipped policy lands case 1
    assert cells["fixed start"]["autopilot"]["success_rate"] == 1.0
    assert cells["perturbed starts"]["policy"]["episodes"] == 2


def test_evaluate_merges_tasks_of_one_seed(tmp_path, monkeypatch):
    """Evaluations of different tasks add up in docs/results.json; one of another seed replaces them."""
    monkeypatch.setattr(results, "DOCS", str(tmp_path))
    monkeypatch.setattr(results, "RESULTS_JSON", str(tmp_path / "results.json"))
    monkeypatch.setattr(results, "CONDITIONS", {"perturbed starts": (None, True, None)})
    monkeypatch.setattr(results, "policy_path", lambda task: __file__)
    monkeypatch.setattr(results.evaluation, "evaluate_policy", lambda task, spec, episodes, seed, *args, **options: dict(
        summary=dict(episodes=episodes, success_rate=0.5)))
    lines = []
    results.evaluate_all(["land_case1"], 2, seed=7, progress=lines.append)
    results.evaluate_all(["land_case2"], 2, seed=7, progress=lines.append)
    saved = json.load(open(tmp_path / "results.json"))
    assert sorted(saved) == ["episodes_seed", "land_case1", "land_case2"] and saved["episodes_seed"] == 7
    results.evaluate_all(["land_case2"], 3, seed=8, progress=lines.append)
    saved = json.load(open(tmp_path / "results.json"))
    assert sorted(saved) == ["episodes_seed", "land_case2"] and saved["episodes_seed"] == 8
    assert saved["land_case2"]["perturbed starts"]["policy"]["episodes"] == 3
    assert "dropped the results of land_case1: another seed" in lines


def test_evaluate_can_fly_the_autopilot_alone_and_keep_the_policy_cells(tmp_path, monkeypatch):
    """After a change to the autopilot's law its cells are flown again and the policies' stay as recorded;
    a recorded cell of another seed or episode count is refused, with nothing written."""
    monkeypatch.setattr(results, "DOCS", str(tmp_path))
    monkeypatch.setattr(results, "RESULTS_JSON", str(tmp_path / "results.json"))
    monkeypatch.setattr(results, "CONDITIONS", {"perturbed starts": (None, True, None)})
    monkeypatch.setattr(results, "policy_path", lambda task: __file__)
    flown = []

    def evaluate_policy(task, spec, episodes, seed, *args, **options):
        flown.append(spec)
        return dict(summary=dict(episodes=episodes, success_rate=0.5 if spec == "autopilot" else 0.25))

    monkeypatch.setattr(results.evaluation, "evaluate_policy", evaluate_policy)
    results.evaluate_all(["land_case1"], 2, seed=7, progress=lambda line: None)
    assert flown == [__file__, "autopilot"]
    saved = json.load(open(tmp_path / "results.json"))
    saved["land_case1"]["perturbed starts"]["policy"]["success_rate"] = 0.75   # as if flown by another policy
    (tmp_path / "results.json").write_text(json.dumps(saved))
    flown.clear()
    cells = results.evaluate_all(["land_case1"], 2, seed=7, progress=lambda line: None, fly=["autopilot"])
    assert flown == ["autopilot"]
    assert cells["land_case1"]["perturbed starts"]["policy"]["success_rate"] == 0.75
    before = (tmp_path / "results.json").read_text()
    flown.clear()
    for episodes, seed in ((3, 7), (2, 8)):
        with pytest.raises(ValueError, match="no policy result for land_case1 | perturbed starts"):
            results.evaluate_all(["land_case1"], episodes, seed=seed, progress=lambda line: None, fly=["autopilot"])
    # The kept autopilot cell comes after the flown policy cell: it is refused before the policy flies.
    with pytest.raises(ValueError, match="no autopilot result for land_case1 | perturbed starts"):
        results.evaluate_all(["land_case1"], 3, seed=7, progress=lambda line: None, fly=["policy"])
    assert flown == [] and (tmp_path / "results.json").read_text() == before   # refused before flying
    with pytest.raises(ValueError, match="pilot"):
        results.evaluate_all(["land_case1"], 2, seed=7, fly=["pilot"])


def test_render_replaces_only_the_generated_section(report, monkeypatch):
    tmp_path, run = report
    results.ship(str(run), "land_case1")
    summary = dict(episodes=1, success_rate=1.0, paper_criterion_rate=1.0, final_height=dict(mean=0.13, worst=0.13),
                   lateral_error=dict(mean=0.02, worst=0.02), missed={})
    json.dump(dict(land_case1={"fixed start": dict(policy=summary, autopilot=summary)}, episodes_seed=100),
              open(tmp_path / "docs" / "results.json", "w"))
    page = tmp_path / "docs" / "results.md"
    for broken in ("# results\n", f"{results.BEGIN}\na\n{results.END}\n{results.BEGIN}\nb\n{results.END}\n"):
        page.write_text(broken)
        with pytest.raises(ValueError, match="exactly one pair of results markers"):
            results.render()
        assert page.read_text() == broken   # left as it was
    page.write_text(f"# results\n\n{results.BEGIN}\nold\n{results.END}\n\nafter\n")
    results.render()
    text = page.read_text()
    assert "old" not in text and text.endswith("after\n")
    assert re.search(r"\| land_case1\.pt \| fixed start \| 1 \| 100% \| 100% \| 0.130 / 0.13 \| 0.020 / 0.02 \| - "
                     r"\| 100% \|", text)   # a landing leaves nothing in "not landed: why"
    assert "< 0.17 / < 0.04" in text
    assert "| land_case1-recipe-seed0 | recipe | 8000 | 99 | 1 of 2 | 100% | landed 100% |" in text
    assert os.path.getsize(tmp_path / "docs" / "learning_curves.png") > 10_000


def test_the_gif_tiles_one_landing_per_shipped_policy(report, monkeypatch):
    tmp_path, _ = report
    shutil.copyfile(os.path.join(results.ROOT, "policies", "land_case1.pt"), tmp_path / "policies" / "land_case1.pt")
    monkeypatch.setattr(results, "policy_path", lambda task: str(tmp_path / "policies" / f"{task}.pt"))
    frames = results.landings_gif(str(tmp_path / "landings.gif"))   # one shipped policy: one tile and a blank
    gif = imageio.mimread(str(tmp_path / "landings.gif"))
    width = int(2 * (240 + 128 + 16) * results.GIF_SCALE)
    assert len(gif) == frames > 5 and gif[0].shape[:2] == (int(180 * results.GIF_SCALE), width)
    assert np.asarray(gif[-1])[:, width // 2 + 2:].max() == 0 and np.asarray(gif[-1])[:, :150].std() > 10
