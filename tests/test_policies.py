"""Shipped policies still land their task: a simulator change that breaks them fails here.

When the simulator changes on purpose, retrain and re-ship (commands in policies/*.md).
"""

import pathlib

import pytest

import mjland
from mjland.agent.checkpoint import load_policy_file
from mjland.evaluate import fly

POLICIES = sorted((pathlib.Path(__file__).resolve().parents[1] / "policies").glob("*.pt"))


def test_there_are_shipped_policies():
    assert POLICIES


@pytest.mark.parametrize("path", POLICIES, ids=[p.stem for p in POLICIES])
def test_shipped_policy_lands_its_task(path):
    task = load_policy_file(str(path))["task"]
    env = mjland.load(task, seed=0)
    outcome, _ = fly(env, mjland.load_policy(str(path), env))
    assert outcome["landed"], outcome
    assert outcome["final_height"] < 0.2 and outcome["lateral_error"] < 0.5
