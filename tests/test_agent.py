"""The DDPG agent: noise, targets, networks, behaviour cloning, policy files, and that it learns."""

import dataclasses

import dm_env
import numpy as np
import pytest
import torch
from dm_env import specs

from mjland.agent import checkpoint as ckpt
from mjland.agent.config import preset
from mjland.agent.ddpg import DDPG, soft_update
from mjland.agent.history import History
from mjland.agent.networks import Actor, ConvEncoder, ImageCritic, scaled_image
from mjland.agent.noise import OrnsteinUhlenbeck

SPEC = specs.BoundedArray((6,), np.float64, [-0.35] * 5 + [0.0], [0.35] * 5 + [1.0])
TINY = dict(conv_channels=(4, 4, 4), downsample=2, actor_hidden=(32,), critic_hidden=(32,), batch_size=16,
            replay_capacity=2_000)


def _batch(rng, size=8, discount=0.99):
    return dict(image=rng.integers(0, 256, (size, 128, 128, 1), dtype=np.uint8),
                next_image=rng.integers(0, 256, (size, 128, 128, 1), dtype=np.uint8),
                state=rng.standard_normal((size, 21)).astype(np.float32),
                next_state=rng.standard_normal((size, 21)).astype(np.float32),
                action=rng.uniform(-0.3, 0.3, (size, 6)).astype(np.float32),
                reward=rng.standard_normal(size).astype(np.float32),
                discount=np.full(size, discount, np.float32))


def test_ou_noise_statistics():
    """Stationary std sigma / sqrt(2 theta - theta^2 dt) and lag-one correlation 1 - theta dt."""
    noise = OrnsteinUhlenbeck(2, np.random.default_rng(0), theta=0.15, sigma=0.2, dt=1.0)
    samples = np.array([noise() for _ in range(100_000)])[1_000:]
    expected_std = 0.2 / np.sqrt(2 * 0.15 - 0.15 ** 2)
    assert samples.std(axis=0) == pytest.approx([expected_std] * 2, rel=0.05)
    assert noise.stationary_std == pytest.approx(expected_std)
    lag_one = np.corrcoef(samples[:-1, 0], samples[1:, 0])[0, 1]
    assert lag_one == pytest.approx(0.85, abs=0.01)
    noise.reset()
    assert np.all(noise.state == 0)


def test_soft_update_arithmetic():
    source, target = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    expected = [0.01 * s.detach() + 0.99 * t.detach() for s, t in zip(source.parameters(), target.parameters())]
    soft_update(target, source, 0.01)
    for got, want in zip(target.parameters(), expected):
        torch.testing.assert_close(got.detach(), want)


def test_network_shapes_and_action_bounds():
    encoder = ConvEncoder((32, 32, 32))
    assert encoder.out_features == 32 * 2 * 2          # 128 -> 64 -> 32 -> 16 -> 8 -> 4 -> 2
    actor = Actor(encoder, (200, 200), SPEC.minimum, SPEC.maximum)
    critic = ImageCritic(ConvEncoder((32, 32, 32)), (200, 200), 6)
    images = torch.randint(0, 256, (5, 128, 128, 1), dtype=torch.uint8)
    with torch.no_grad():
        typical = actor(images)
        last = actor.head[-1]                          # saturate the tanh both ways
        last.weight.zero_()
        last.bias.fill_(50.0)
        high = actor(images)
        last.bias.fill_(-50.0)
        low = actor(images)
    assert torch.all(typical <= torch.tensor(SPEC.maximum, dtype=torch.float32))
    assert torch.all(typical >= torch.tensor(SPEC.minimum, dtype=torch.float32))
    assert high.shape == (5, 6) and critic(images, high).shape == (5,)
    assert torch.all(high <= torch.tensor(SPEC.maximum, dtype=torch.float32) + 1e-6)
    assert torch.all(low >= torch.tensor(SPEC.minimum, dtype=torch.float32) - 1e-6)
    torch.testing.assert_close(high, torch.tensor(np.array([SPEC.maximum] * 5), dtype=torch.float32))
    torch.testing.assert_close(low, torch.tensor(np.array([SPEC.minimum] * 5), dtype=torch.float32))


@pytest.mark.parametrize("name", ["paper", "fast"])
def test_terminal_cuts_the_bootstrap_and_truncation_keeps_it(name):
    agent = DDPG(preset(name, **TINY), SPEC, 21)
    rng = np.random.default_rng(0)
    batch = _batch(rng)
    batch["discount"] = np.array([0, 0, 0, 0, 0.99, 0.99, 0.99 ** 3, 0.99], np.float32)
    t = agent._tensors(batch)
    target = agent.td_target(t).numpy()
    np.testing.assert_allclose(target[:4], batch["reward"][:4])            # terminal: reward only
    with torch.no_grad():                                                 # others: r + discount * Q'
        next_action = agent.actor_target(*agent._observation(t, "next_"))
        next_q = agent._q_values(agent.critic_targets[:1], t, next_action, "next_")[0]
    if agent.config.target_noise == 0:
        np.testing.assert_allclose(target[4:], batch["reward"][4:] + batch["discount"][4:] * next_q.numpy()[4:],
                                   rtol=1e-5)
    assert np.all(np.abs(target[4:] - batch["reward"][4:]) > 0)


def test_updates_change_the_networks_and_report_finite_metrics():
    agent = DDPG(preset("fast", **TINY), SPEC, 21)
    before = [p.clone() for p in agent.actor.parameters()]
    rng = np.random.default_rng(1)
    for _ in range(2):
        metrics = agent.update(_batch(rng), demos=_batch(rng, 4))
    assert all(np.isfinite(v) for v in metrics.values()) and "actor_loss" in metrics
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.actor.parameters()))


def _bar_image(columns):
    """A dark image with one bright 8-pixel-wide vertical bar at each given column."""
    images = np.full((len(columns), 128, 128, 1), 30, np.uint8)
    for i, column in enumerate(columns):
        images[i, :, column:column + 8] = 230
    return images


def _bar_return(agent, columns):
    """Mean reward of the noise-free actor on the one-step bar task."""
    actions = np.array([agent.act(image, explore=False) for image in _bar_image(columns)])
    targets = (columns / 120.0) * 0.7 - 0.35
    return float(np.mean(-((actions[:, 0] - targets) ** 2) / 0.35 ** 2))


def test_ddpg_learns_a_one_step_image_task():
    """The first command must follow a bar's position in the image (reward -(a - a*)^2). The critic
    reads the privileged target (the asymmetric critic of `fast`), the actor only the image, so the
    actor learns through the deterministic policy gradient alone: the trained actor beats the
    untrained one clearly, and with the gradient's sign flipped it ends worse (checked by hand)."""
    config = preset("paper", **dict(TINY, critic_input="state", critic_hidden=(64, 64), lr_actor=1e-3,
                                    tau=0.05, batch_size=32))
    agent = DDPG(config, SPEC, 21, seed=0)
    rng = np.random.default_rng(0)
    held_out = rng.integers(0, 121, 64)
    untrained = _bar_return(agent, held_out)
    for _ in range(300):
        columns = rng.integers(0, 121, 32)
        actions = rng.uniform(SPEC.minimum, SPEC.maximum, (32, 6)).astype(np.float32)
        targets = (columns / 120.0) * 0.7 - 0.35
        state = np.zeros((32, 21), np.float32)
        state[:, 0] = targets / 0.35
        batch = dict(image=_bar_image(columns), next_image=_bar_image(columns), state=state, next_state=state,
                     action=actions, reward=(-((actions[:, 0] - targets) ** 2) / 0.35 ** 2).astype(np.float32),
                     discount=np.zeros(32, np.float32))   # one-step episodes: every transition is terminal
        agent.update(batch)
    trained = _bar_return(agent, held_out)
    assert trained > untrained + 0.2
    assert trained > -0.1


def test_a_history_keeps_every_strideth_observation_and_restarts_with_each_episode():
    """The last 3 observations 2 steps apart, oldest first; the first one stands in for those before
    an episode's start, also after a restart."""
    def observation(step):
        return {"image": np.full((2, 2, 1), step, np.uint8), "sensors": np.full(7, step, np.float32)}
    history = History(3, stride=2, sensors=True)
    seen = [history(dm_env.restart(observation(0)))]
    seen += [history(dm_env.transition(0.0, observation(step))) for step in range(1, 6)]
    for step, (images, sensors) in enumerate(seen):
        expected = [max(step - 4, 0), max(step - 2, 0), step]
        assert list(images[0, 0]) == expected and images.shape == (2, 2, 3)
        np.testing.assert_array_equal(sensors, np.repeat(expected, 7))
    images, _ = history(dm_env.restart(observation(9)))
    assert list(images[0, 0]) == [9, 9, 9]
    image_only = History(2)
    assert image_only(dm_env.restart(observation(1)))[1] is None
    with pytest.raises(ValueError, match="sensors=True"):
        history(dm_env.restart({"image": observation(0)["image"]}))


def _sensor_task(rng, size):
    """Images of pure noise and sensor readings whose first gyro reading sets the commanded aileron."""
    sensors = rng.standard_normal((size, 14)).astype(np.float32)
    actions = np.zeros((size, 6), np.float32)
    actions[:, 0] = 0.3 * np.tanh(sensors[:, 0])
    return dict(image=rng.integers(0, 256, (size, 128, 128, 2), dtype=np.uint8), sensors=sensors, action=actions)


def test_an_actor_that_reads_the_sensors_learns_what_only_they_show():
    """Behaviour cloning of a command that follows a sensor reading, on images that carry nothing:
    the actor that reads the sensors learns it; the image-only actor, trained the same way, cannot."""
    config = preset("fast", **dict(TINY, lr_actor=3e-3, frame_stack=2, history_stride=3))
    rng = np.random.default_rng(0)
    train, held_out = _sensor_task(rng, 32), _sensor_task(rng, 64)

    def error(agent):
        actions = np.array([agent.act(image, explore=False, sensors=sensors if agent.config.actor_sensors else None)
                            for image, sensors in zip(held_out["image"], held_out["sensors"])])
        return float(np.mean((actions[:, 0] - held_out["action"][:, 0]) ** 2))
    with_sensors = DDPG(dataclasses.replace(config, actor_sensors=True), SPEC, 21, seed=0)
    image_only = DDPG(config, SPEC, 21, seed=0)
    untrained = error(with_sensors)
    for _ in range(100):   # errors then: 0.0024 with the sensors, 0.044 image-only, 0.043 untrained
        with_sensors.behaviour_cloning_update(train)
        image_only.behaviour_cloning_update({k: v for k, v in train.items() if k != "sensors"})
    assert error(with_sensors) < 0.2 * untrained
    assert error(image_only) > 3 * error(with_sensors)
    with pytest.raises(ValueError, match="reads the onboard sensors"):
        with_sensors.act(held_out["image"][0], explore=False)


@pytest.mark.parametrize("name", ["paper", "sensors"])
def test_updates_with_sensor_histories_reach_every_network(name):
    """A critic step and an actor step on a batch with sensor histories change the actor's weights on
    the sensors; the paper's image critic reads them too."""
    agent = DDPG(preset(name, **dict(TINY, policy_delay=1, frame_stack=2, actor_sensors=True)), SPEC, 21)
    rng = np.random.default_rng(2)
    batch = dict(_batch(rng), image=rng.integers(0, 256, (8, 128, 128, 2), dtype=np.uint8),
                 next_image=rng.integers(0, 256, (8, 128, 128, 2), dtype=np.uint8),
                 sensors=rng.standard_normal((8, 14)).astype(np.float32),
                 next_sensors=rng.standard_normal((8, 14)).astype(np.float32), label=np.zeros((8, 6), np.float32))
    first_layer = agent.actor.head[0].weight.detach().clone()
    metrics = agent.update(batch)
    assert all(np.isfinite(v) for v in metrics.values()) and "actor_loss" in metrics
    sensor_columns = slice(agent.actor.encoder.out_features, None)
    assert not torch.equal(first_layer[:, sensor_columns], agent.actor.head[0].weight[:, sensor_columns])
    if name == "paper":
        assert agent.critics[0].sensors is not None


def test_random_shift_moves_images_by_at_most_pad_pixels():
    from mjland.agent.ddpg import random_shift
    images = torch.zeros(16, 128, 128, 1, dtype=torch.uint8)
    images[:, 60:68, 60:68] = 255
    shifted = random_shift(images, 6, torch.Generator().manual_seed(0))
    assert shifted.shape == images.shape and shifted.dtype == torch.uint8
    rows = [torch.nonzero(s[:, :, 0]).float().mean(0) for s in shifted]
    offsets = torch.stack(rows) - torch.tensor([63.5, 63.5])
    assert offsets.abs().max() <= 6 + 1e-6
    assert len({tuple(o.tolist()) for o in offsets}) > 4          # different shifts per image
    again = random_shift(images, 6, torch.Generator().manual_seed(0))
    assert torch.equal(shifted, again)


def test_random_shift_is_a_crop_of_the_edge_replicated_image():
    """Each image is the crop at its own drawn offset of the image padded by repeating its edge pixels
    (torch's replicate padding, done here on floats as DrQ does), for stacked frames too."""
    from torch.nn import functional as F
    from mjland.agent.ddpg import random_shift
    pad = 4
    images = torch.randint(0, 256, (6, 128, 128, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(1))
    shifted = random_shift(images, pad, torch.Generator().manual_seed(7))
    dx, dy = torch.randint(0, 2 * pad + 1, (2, 6), generator=torch.Generator().manual_seed(7)).tolist()
    padded = F.pad(images.permute(0, 3, 1, 2).float(), (pad,) * 4, mode="replicate").permute(0, 2, 3, 1)
    assert {(x, y) for x, y in zip(dx, dy)} != {(pad, pad)}       # the draws do move the images
    for i in range(6):
        assert torch.equal(shifted[i].float(), padded[i, dy[i]:dy[i] + 128, dx[i]:dx[i] + 128])


def test_tone_jitter_puts_each_sample_through_its_own_camera_tone_curve():
    """Each image stack's pixels map through looks.tone_curve of the gain, contrast and gamma drawn for
    it, within the strength's ranges; strength 0 changes nothing; a seed gives the same draws."""
    from mjland.agent.ddpg import tone_jitter
    from mjland.sim import looks
    images = torch.as_tensor(np.tile(np.arange(256, dtype=np.uint8), (32, 1)).reshape(32, 16, 16, 1))
    assert torch.equal(tone_jitter(images, 0.0, torch.Generator().manual_seed(0)), images)
    jittered = tone_jitter(images, 0.5, torch.Generator().manual_seed(1))
    assert torch.equal(jittered, tone_jitter(images, 0.5, torch.Generator().manual_seed(1)))
    tables = jittered.reshape(32, 256).numpy()            # each row is its sample's curve on every level
    draws = torch.rand(3, 32, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64).numpy() * 2 - 1
    for table, gain, contrast, gamma in zip(tables, 1 + 0.5 * draws[0], 1 + 0.5 * draws[1], 1.5 ** draws[2]):
        np.testing.assert_array_equal(table, looks.tone_curve(gain.item(), contrast.item(), gamma.item()))
    assert len({table.tobytes() for table in tables}) == 32
    gains = 1 + 0.5 * draws[0]
    assert gains.min() >= 0.5 and gains.max() <= 1.5 and gains.max() - gains.min() > 0.5


def test_a_normalising_encoder_reads_a_gain_or_contrast_change_as_the_same_image():
    """With normalise_image the features of an image and of the image at twice the exposure (exact in
    integers, no clipping) or with its contrast halved about mid-grey agree; without, they do not."""
    torch.manual_seed(0)
    image = torch.randint(10, 60, (2, 128, 128, 1), dtype=torch.uint8) * 2   # even levels: halving is exact
    brighter, flatter = image * 2, image // 2 + 64
    normalising, plain = ConvEncoder((4, 4, 4), 128, 2, normalise=True), ConvEncoder((4, 4, 4), 128, 2)
    plain.load_state_dict(normalising.state_dict())
    with torch.no_grad():
        for changed in (brighter, flatter):
            torch.testing.assert_close(normalising(changed), normalising(image), rtol=1e-3, atol=1e-3)
            assert not torch.allclose(plain(changed), plain(image), rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("size", [1, 2, 3, 5])
@pytest.mark.parametrize("frames", [1, 2, 3, 4, 8])
def test_the_scaled_image_is_avg_pool2d_to_the_bit_and_in_its_memory_format(size, frames):
    """The encoder's input is F.avg_pool2d's of the scaled image exactly, with its strides (a convolution
    may compute otherwise on another layout), so policies trained with it fly the same; a remainder row
    and column are dropped as avg_pool2d drops them."""
    images = torch.randint(0, 256, (7, 128, 129, frames), dtype=torch.uint8, generator=torch.Generator().manual_seed(size))
    expected = torch.nn.functional.avg_pool2d(images.permute(0, 3, 1, 2).float() / 255.0, size)
    scaled = scaled_image(images, size)
    assert scaled.shape == expected.shape and scaled.stride() == expected.stride()
    assert torch.equal(scaled, expected)


@pytest.mark.parametrize("normalise", [False, True])
@pytest.mark.parametrize("frames", [1, 4])
def test_a_downsampling_encoder_computes_what_it_computed_on_avg_pool2d(frames, normalise):
    """A downsampling encoder (the `fast` networks) is its convolutions on avg_pool2d's 64x64 image, to
    the bit."""
    torch.manual_seed(frames)
    encoder = ConvEncoder((16, 32, 32), 128, downsample=2, frames=frames, normalise=normalise)
    assert encoder.out_features == 32 * 1 * 1                      # 64 -> 32 -> 16 -> 8 -> 4 -> 2 -> 1
    images = torch.randint(0, 256, (9, 128, 128, frames), dtype=torch.uint8)
    x = torch.nn.functional.avg_pool2d(images.permute(0, 3, 1, 2).float() / 255.0, 2)
    if normalise:
        x = (x - x.mean((2, 3), keepdim=True)) / x.std((2, 3), keepdim=True).clamp_min(1.0 / 255.0)
    with torch.no_grad():
        assert torch.equal(encoder(images), encoder.net(x).flatten(1))


def test_behaviour_cloning_imitates_demonstrated_actions():
    """The warm start: supervised steps pull the actor onto the demonstrations (here a bar-following
    command), and the target actor is kept equal to it."""
    agent = DDPG(preset("fast", **dict(TINY, lr_actor=1e-3)), SPEC, 21, seed=0)
    rng = np.random.default_rng(0)
    columns = rng.integers(0, 121, 64)
    actions = np.zeros((64, 6), np.float32)
    actions[:, 0] = (columns / 120.0) * 0.7 - 0.35
    demos = dict(image=_bar_image(columns), action=actions)
    first = agent.behaviour_cloning_update(demos)
    for _ in range(150):   # the loss ratio measured 0.0054 at 150 updates (0.0011 at 300), against 0.1
        last = agent.behaviour_cloning_update(demos)
    assert last < 0.1 * first
    assert all(torch.equal(a, b) for a, b in zip(agent.actor.parameters(), agent.actor_target.parameters()))


def test_expert_labels_are_the_cloning_target_of_every_sample():
    """With expert_labels the actor is pulled towards each sample's label, not its executed action,
    in the warm start and in the behaviour-cloning term of the DDPG actor loss."""
    rng = np.random.default_rng(0)
    columns = rng.integers(0, 121, 64)
    labels = np.zeros((64, 6), np.float32)
    labels[:, 0] = (columns / 120.0) * 0.7 - 0.35
    batch = dict(_batch(rng, size=64), image=_bar_image(columns), label=labels)
    config = preset("dagger", **dict(TINY, lr_actor=1e-3, policy_delay=1))

    def distance(agent):
        with torch.no_grad():
            return float(((agent.actor(torch.as_tensor(batch["image"])) - torch.as_tensor(labels)) ** 2).mean())

    cloned, relabelled = DDPG(config, SPEC, 21, seed=0), DDPG(dataclasses.replace(config, bc_weight=50.0), SPEC, 21,
                                                             seed=0)
    before = distance(cloned)
    # 80 updates: measured 0.029 and 0.027 of the distance before, the executed actions' 4.3 times further.
    for _ in range(80):
        cloned.behaviour_cloning_update(batch)
        relabelled.update(batch)
    assert distance(cloned) < 0.1 * before and distance(relabelled) < 0.3 * before
    plain = DDPG(dataclasses.replace(config, expert_labels=False), SPEC, 21, seed=0)
    for _ in range(80):
        plain.behaviour_cloning_update(batch)   # the executed actions instead: further from the labels
    assert distance(plain) > 3 * distance(cloned)


def test_actor_average_follows_polyak_and_is_what_evaluations_and_policies_use(tmp_path):
    """average <- tau * actor + (1 - tau) * average after each actor step, by hand for one step; the
    noise-free action and policy.pt come from the average, exploration from the actor."""
    config = preset("fast", **dict(TINY, policy_delay=1, actor_average_tau=0.1))
    agent = DDPG(config, SPEC, 21, seed=0)
    before = [p.detach().clone() for p in agent.actor.parameters()]
    agent.update(_batch(np.random.default_rng(0)))
    for average, start, actor in zip(agent.actor_average.parameters(), before, agent.actor.parameters()):
        torch.testing.assert_close(average.detach(), 0.9 * start + 0.1 * actor.detach())
    image = np.random.default_rng(1).integers(0, 256, (128, 128, 1), dtype=np.uint8)
    with torch.no_grad():
        averaged = agent.actor_average(torch.as_tensor(image[None]))[0].numpy()
    np.testing.assert_allclose(agent.act(image, explore=False), averaged, rtol=1e-6)
    agent.noise.sigma = 0.0   # exploring without noise: the actor itself
    with torch.no_grad():
        online = agent.actor(torch.as_tensor(image[None]))[0].numpy()
    np.testing.assert_allclose(agent.act(image, explore=True), online, rtol=1e-6)
    assert not np.allclose(online, averaged)
    path = str(tmp_path / "policy.pt")
    ckpt.save_policy(path, agent, "land_case1")
    saved = ckpt.load_policy_file(path)["actor"]
    assert all(torch.equal(saved[k], v) for k, v in agent.actor_average.state_dict().items())


def test_saved_configs_must_match_the_agent_options_exactly():
    from mjland.agent.config import from_saved
    saved = dataclasses.asdict(preset("fast"))
    saved["conv_channels"] = list(saved["conv_channels"])        # as JSON holds it
    assert from_saved(saved) == preset("fast")
    with pytest.raises(ValueError, match=r"unknown \['warp_drive'\]"):
        from_saved(dict(saved, warp_drive=True))
    missing = dict(saved)
    del missing["tau"]
    with pytest.raises(ValueError, match=r"missing \['tau'\]"):
        from_saved(missing)
    # Files written before the history stride and the sensor actor existed read as what they were.
    older = {k: v for k, v in saved.items() if k not in ("history_stride", "actor_sensors")}
    assert from_saved(older) == preset("fast")
    with pytest.raises(ValueError, match="agent option tau must be a float, got 'fast'"):
        from_saved(dict(saved, tau="fast"))


@pytest.mark.parametrize("bad, message", [
    (dict(tau=float("nan")), "tau must be a finite number"), (dict(update_every=0), "update_every must be > 0"),
    (dict(gamma=1.5), r"gamma must be in \[0, 1\]"), (dict(critic_input="pixels"), "critic_input must be one of"),
    (dict(conv_channels=(8, -1)), "tuple of positive integers"), (dict(batch_size=2.5), "batch_size must be a int"),
    (dict(lr_actor=-1e-4), "lr_actor must be a finite number >= 0"), (dict(frame_stack=0), "frame_stack must be > 0"),
    (dict(augment_tone=1.5), r"augment_tone must be in \[0, 1\]"), (dict(history_stride=0), "history_stride must be > 0"),
    (dict(actor_sensors=1), "actor_sensors must be a bool")])
def test_agent_options_are_refused_outside_their_range(bad, message):
    with pytest.raises(ValueError, match=message):
        preset("fast", **bad)


def test_the_actors_learning_rate_drops_at_its_env_step_and_the_two_options_go_together():
    config = preset("recipe", lr_actor_late=3e-5, lr_actor_late_from=200_000)
    assert [config.actor_learning_rate(step) for step in (0, 199_999, 200_000, 400_000)] == [1e-4, 1e-4, 3e-5, 3e-5]
    assert preset("recipe").actor_learning_rate(10**9) == 1e-4
    for half in (dict(lr_actor_late=3e-5), dict(lr_actor_late_from=200_000)):
        with pytest.raises(ValueError, match="lr_actor_late and lr_actor_late_from go together"):
            preset("recipe", **half)


def test_an_actor_learning_rate_of_zero_holds_the_actor_and_the_critic_still_learns():
    agent = DDPG(preset("fast", **dict(TINY, policy_delay=1)), SPEC, 21, seed=0)
    actor, critics = ([p.detach().clone() for p in net.parameters()] for net in (agent.actor, agent.critics))
    agent.set_actor_learning_rate(0.0)
    for _ in range(3):
        agent.update(_batch(np.random.default_rng(0)))
    assert all(torch.equal(a, b) for a, b in zip(actor, agent.actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(critics, agent.critics.parameters()))


class _Payload:
    """Pickles as a call that creates `marker`: what a crafted policy file would run on an unsafe load."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def test_policy_and_checkpoint_files_load_without_running_code(tmp_path):
    marker = tmp_path / "payload-ran"
    shipped = ckpt.load_policy_file("policies/land_case1.pt")          # the shipped files load safely
    crafted = tmp_path / "policy.pt"
    torch.save(dict(format=ckpt.POLICY_FORMAT, task="land_case1", config=dataclasses.asdict(shipped["config"]),
                    minimum=shipped["minimum"].tolist(), maximum=shipped["maximum"].tolist(),
                    actor=shipped["actor"], extra=_Payload(marker)), crafted)
    for load in (ckpt.load_policy_file, ckpt.load_checkpoint):
        with pytest.raises(ValueError, match="refused: it holds Python objects"):
            load(str(crafted))
    assert not marker.exists()


def test_policy_files_without_their_parts_are_refused_by_name(tmp_path):
    shipped = ckpt.load_policy_file("policies/land_case1.pt")
    whole = dict(format=ckpt.POLICY_FORMAT, task="land_case1", config=dataclasses.asdict(shipped["config"]),
                 minimum=shipped["minimum"].tolist(), maximum=shipped["maximum"].tolist(), actor=shipped["actor"])
    for missing in ("actor", "minimum"):
        path = tmp_path / f"no-{missing}.pt"
        torch.save({k: v for k, v in whole.items() if k != missing}, path)
        with pytest.raises(ValueError, match=rf"no-{missing}.pt: mjland-policy-2 file without \['{missing}'\]"):
            ckpt.load_policy_file(str(path))
    path = tmp_path / "bad-config.pt"
    torch.save(dict(whole, config=dict(whole["config"], batch_size="64")), path)
    with pytest.raises(ValueError, match="bad-config.pt: policy agent option batch_size must be a int"):
        ckpt.load_policy_file(str(path))
