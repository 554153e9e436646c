"""The seeds report: each run's chosen policy flown on the report's starts, read back when nothing
changed, and the marks and spread over seeds by hand."""

import io
import json
import os

import pytest

from experiments import seeds, sweep
from mjland import evaluate as evaluation
from mjland.agent.config import preset
from mjland.training import trainer
from mjland.training.settings import RunSettings
from mjland.training.progress import Progress

TINY = dict(conv_channels=(4, 4, 4), downsample=2, actor_hidden=(16,), critic_hidden=(16,), batch_size=8,
            replay_capacity=2_000, learning_starts=50, update_every=20)


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """Two short land_case1 runs (seeds 0 and 1) in one directory."""
    root = tmp_path_factory.mktemp("seeds")
    for seed in (0, 1):
        settings = RunSettings(task="land_case1", agent="paper", seed=seed, steps=120, eval_every=60,
                               eval_episodes=1, checkpoint_every=120, resume_files=False)
        trainer.train(settings, preset("paper", **TINY), str(root / f"land_case1-paper-seed{seed}"),
                      progress=Progress(1, stream=io.StringIO(), interactive=False))
    return root


def test_each_run_flies_its_chosen_policy_on_the_report_starts_and_is_not_flown_twice(two_seeds, tmp_path):
    paths = seeds.run_directories([str(two_seeds / "land_case1-paper-seed*")])
    flown = []
    report = seeds.write_report(paths, str(tmp_path), episodes=2, seed=100, command="test", progress=flown.append)
    assert len(flown) == 2 and [r["seed"] for r in report["runs"]] == [0, 1]
    row = report["runs"][0]
    policy = os.path.join(paths[0], "policy.pt")
    assert row["flights"]["starts"] == evaluation.evaluate_policy("land_case1", policy, 2, 100, perturb=True)["summary"]
    assert row["flights"]["fixed"]["land_case1"] == evaluation.evaluate_policy("land_case1", policy, 1, 100)["summary"]
    assert row["landings"] == round(row["flights"]["starts"]["success_rate"] * 2)
    assert row["landed_ci"] == sweep.wilson_interval(row["landings"], 2)
    for name in (seeds.REPORT_MD, seeds.REPORT_JSON, seeds.REPORT_PNG):
        assert os.path.getsize(tmp_path / name) > 0
    assert "land_case1-paper-seed1" in (tmp_path / seeds.REPORT_MD).read_text()
    # The same report again reads the flights back; other starts fly again.
    again = seeds.write_report(paths, str(tmp_path), episodes=2, seed=100, command="test", progress=flown.append)
    assert len(flown) == 2
    assert json.loads(json.dumps(again["runs"])) == json.loads((tmp_path / seeds.REPORT_JSON).read_text())["runs"]
    seeds.write_report(paths, str(tmp_path), episodes=1, seed=100, command="test", progress=flown.append)
    assert len(flown) == 4


def test_a_pattern_that_matches_no_run_is_named(tmp_path):
    (tmp_path / "not-a-run").mkdir()
    with pytest.raises(ValueError, match="not-a-run"):
        seeds.run_directories([str(tmp_path / "not-a-run")])


def _summary(landed, height, lateral):
    return dict(success_rate=float(landed), final_height=dict(mean=height), lateral_error=dict(mean=lateral))


def test_the_fixed_start_mark_is_the_papers_numbers():
    # Case 1: final height < 0.17 m, lateral error < 0.04 m.
    assert seeds.within_paper("land_case1", _summary(True, 0.10, 0.03))
    assert not seeds.within_paper("land_case1", _summary(True, 0.10, 0.05))
    assert not seeds.within_paper("land_case1", _summary(True, 0.18, 0.03))
    assert not seeds.within_paper("land_case1", _summary(False, 0.10, 0.03))
    assert seeds.within_paper("land_case2", _summary(True, 0.10, 0.45))
    assert seeds.fixed_starts("land_random") == ["land_case1", "land_case2", "land_case3"]


def test_over_seeds_the_median_and_the_worst_seed():
    rows = [dict(task="land_case1", agent="recipe", seed=s, landings=n, report_episodes=100, mark_met=n >= 95,
                 wall_s=w, chosen=dict(wall_s=w / 2)) for s, n, w in ((0, 97, 1500), (1, 90, 1700), (2, 99, 1600))]
    (group,) = seeds.group_rows(rows)
    assert group["seeds"] == [0, 1, 2] and group["marks_met"] == 2
    assert group["landed_rate"]["median"] == pytest.approx(0.97) and group["landed_rate"]["min"] == pytest.approx(0.90)
    assert group["wall_s"]["median"] == 1600 and group["chosen_wall_s"]["max"] == 850
