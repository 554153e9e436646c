"""The looks' cost tool: each look's ratio is taken against the plain env of its own round, the
instruction count is the difference of two children over the steps between them, and a bad look is
refused by name. The envs and the children are stubbed: what is tested is the arithmetic and the
pairing, not a timing."""

import json

import pytest

from experiments import looks_speed


class FakeClock:
    """A clock that only the fake envs move: each step of an env advances it by that env's cost."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def fake_envs(clock, costs, made):
    def make_env(look):
        made.append(look)

        def step():
            clock.now += costs[look]
            return False
        return step, lambda: None
    return make_env


def test_each_look_is_timed_against_the_plain_env_of_its_round(monkeypatch):
    clock, made = FakeClock(), []
    costs = {looks_speed.PLAIN: 1.0, "random": 1.25, "fog=light": 1.5}
    monkeypatch.setattr(looks_speed, "make_env", fake_envs(clock, costs, made))
    monkeypatch.setattr(looks_speed.bench, "timed_loop", lambda step, seconds: step())
    ratios = looks_speed.paired_ratios(["random", "fog=light"], rounds=3, seconds=0.001, clock=clock)
    assert made == [looks_speed.PLAIN, "random", "fog=light"]
    assert ratios["random"] == pytest.approx([1.25] * 3)
    assert ratios["fog=light"] == pytest.approx([1.5] * 3)


def test_the_instruction_count_of_a_step_leaves_the_start_up_out(monkeypatch, tmp_path):
    # Start-up 1000 instructions, then 10 a step without looks and 12 with random looks.
    per_step = {looks_speed.PLAIN: 10, "random": 12}
    monkeypatch.setattr(looks_speed.shutil, "which", lambda name: "/usr/bin/valgrind")
    monkeypatch.setattr(looks_speed, "counted_instructions",
                        lambda look, steps, keep_dir=None: 1000 + per_step[look] * steps)
    out = tmp_path / "count.json"
    looks_speed.main(["--clock", "instructions", "--warm_steps", "20", "--steps", "100", "--json", str(out)])
    record = json.loads(out.read_text())
    assert record["instructions_per_step"] == {looks_speed.PLAIN: 10.0, "random": 12.0}
    assert record["ratios"] == {"random": pytest.approx(1.2)}


def test_an_unknown_look_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        looks_speed.main(["--look", "sunset"])
    assert "--look 'sunset'" in capsys.readouterr().err
