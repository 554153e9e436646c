"""Training an actor that reads the onboard sensors and a strided history (the `sensors` preset):
what it stores, that it resumes exactly, that its policy file flies only where the sensors are."""

import io
import os
import shutil

import numpy as np
import pytest
import torch

import mjland
from mjland.agent.config import preset
from mjland.evaluate import evaluate_policy
from mjland.sim.sensors import SENSOR_SIZE
from mjland.training import trainer
from mjland.training.progress import Progress
from mjland.training.settings import RunSettings

TINY = dict(conv_channels=(4, 4, 4), downsample=2, actor_hidden=(32,), critic_hidden=(32,), batch_size=16,
            replay_capacity=2_000, demo_episodes=1, bc_pretrain_updates=3, dagger_iterations=1, dagger_episodes=1,
            dagger_updates=3)
WINDY = mjland.Weather(wind_draw=3.0)   # a steady wind up to 3 m/s from any direction, drawn per episode


def _train(logdir, steps, resume=False, **settings):
    settings = RunSettings(**dict(dict(task="land_case1", agent="sensors", steps=steps, eval_every=60,
                                       eval_episodes=1, checkpoint_every=60, perturb=False, weather=WINDY),
                                  **settings))
    return trainer.train(settings, preset("sensors", **TINY), str(logdir), resume=resume,
                         progress=Progress(1, stream=io.StringIO(), interactive=False))


def _stored_sensors(replay):
    slots = replay.valid_slots()
    return replay.observations(slots)[1]


@pytest.fixture(scope="module")
def sixty_steps(tmp_path_factory):
    """A sensor run of 60 env steps, and its directory: the policy test's run and, copied, the first leg
    of the resume test (their tests share a worker, so it flies once)."""
    logdir = tmp_path_factory.mktemp("sensors") / "run"
    return _train(logdir, 60), str(logdir)


@pytest.mark.xdist_group("sensor_sixty_steps")
def test_a_sensor_run_stores_the_readings_and_resumes_exactly(sixty_steps, tmp_path):
    whole = _train(tmp_path / "whole", 120)
    shutil.copytree(sixty_steps[1], tmp_path / "split")   # as `_train(tmp_path / "split", 60)` left it
    resumed = _train(tmp_path / "split", 120, resume=True)
    assert resumed.step == whole.step and resumed.agent.updates == whole.agent.updates
    for a, b in zip(whole.agent.actor.parameters(), resumed.agent.actor.parameters()):
        assert torch.equal(a, b)
    for replay in (whole.replay, whole.demos):
        assert replay.sensor_dim == SENSOR_SIZE
        readings = _stored_sensors(replay)
        assert np.all(np.abs(readings[:, 3:6]).max(axis=1) > 1.0)      # specific force: about g in flight
        assert np.all((readings[:, 6] > 5.0) & (readings[:, 6] < 20.0))  # the pitot reads the approach airspeed
    np.testing.assert_array_equal(_stored_sensors(whole.replay), _stored_sensors(resumed.replay))


@pytest.mark.xdist_group("sensor_sixty_steps")
def test_a_sensor_policy_flies_where_the_sensors_are_and_is_refused_where_they_are_not(sixty_steps):
    run, logdir = sixty_steps
    path = os.path.join(logdir, "policy.pt")
    result = evaluate_policy("land_case1", path, 1, seed=3, weather=mjland.Weather(wind=(0, 2, 0)))
    assert result["summary"]["episodes"] == 1
    env = mjland.load("land_case1", sensors=True, seed=3)
    policy, timestep = mjland.load_policy(path, env), env.reset()
    images, sensors = run.history(timestep)   # the first timestep: the history restarts on it
    np.testing.assert_allclose(policy(timestep), run.agent.act(images, explore=False, sensors=sensors), rtol=1e-5)
    with pytest.raises(ValueError, match=r"policy.pt: this actor reads the onboard sensors.*sensors=True"):
        mjland.load_policy(path, mjland.load("land_case1"))


def test_env_workers_feed_the_sensor_readings_of_their_episodes(tmp_path):
    run = _train(tmp_path / "run", 120, num_envs=2)
    readings = _stored_sensors(run.replay)
    assert run.replay.sensor_dim == SENSOR_SIZE and len(readings) == len(run.replay) > 0
    assert np.all((readings[:, 6] > 5.0) & (readings[:, 6] < 20.0))
