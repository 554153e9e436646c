"""The DDPG agent (the paper's Algorithm 1), with the TD3 and asymmetric-critic options of `fast`.

Batches are dicts of numpy arrays as `ImageReplay.sample` returns them: `image`, `next_image`
(uint8), `state`, `next_state`, `action`, `reward` (n-step sum), `discount` (gamma^k, 0 after a
terminal) and, for an actor that reads the onboard sensors, `sensors` and `next_sensors`, so the TD target is reward + discount * Q'(next, mu'(next)): a terminal cuts the
bootstrap, a time-limit truncation does not.
"""

import copy

import numpy as np
import torch
from torch.nn import functional as F

from mjland.agent.networks import Actor, ConvEncoder, ImageCritic, StateCritic
from mjland.agent.noise import OrnsteinUhlenbeck
from mjland.sim.looks import tone_curve
from mjland.sim.rendering import IMAGE_SIZE


def soft_update(target: torch.nn.Module, source: torch.nn.Module, tau: float) -> None:
    """target <- tau * source + (1 - tau) * target, parameter by parameter."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters()):
            t.mul_(1.0 - tau).add_(s, alpha=tau)


def replicate_pad(images: torch.Tensor, pad: int) -> torch.Tensor:
    """(B, H, W, C) images with `pad` pixels added on every side, edge pixels repeated, in their dtype."""
    b, h, w, c = images.shape
    rows = torch.cat([images[:, :1].expand(b, pad, w, c), images, images[:, -1:].expand(b, pad, w, c)], 1)
    edge = (b, h + 2 * pad, pad, c)
    return torch.cat([rows[:, :, :1].expand(edge), rows, rows[:, :, -1:].expand(edge)], 2)


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator) -> torch.Tensor:
    """Shifts each (B, H, W, C) image by up to `pad` pixels, edges replicated (DrQ).

    Padded and cropped as they are (uint8 from the replay): 10-20 times faster on a CPU than padding
    floats, and the same pixels.
    """
    b, h, w, _ = images.shape
    padded = replicate_pad(images, pad)
    dx, dy = (torch.randint(0, 2 * pad + 1, (2, b), generator=generator)).tolist()
    return torch.stack([padded[i, dy[i]:dy[i] + h, dx[i]:dx[i] + w] for i in range(b)])


def tone_jitter(images: torch.Tensor, strength: float, generator: torch.Generator) -> torch.Tensor:
    """Each (B, H, W, C) uint8 image stack through its own camera tone curve (`looks.tone_curve`), with
    gain and contrast drawn uniformly in [1 - strength, 1 + strength] and gamma log-uniformly in
    [1 / (1 + strength), 1 + strength]: the exposure swings a real camera meets between frames of data."""
    draws = torch.rand(3, len(images), 1, generator=generator, dtype=torch.float64).numpy() * 2.0 - 1.0
    tables = torch.as_tensor(tone_curve(1.0 + strength * draws[0], 1.0 + strength * draws[1],
                                        (1.0 + strength) ** draws[2]), device=images.device)
    levels = images.reshape(len(images), -1).long()
    return torch.gather(tables, 1, levels).reshape(images.shape)


def build_encoder(config) -> ConvEncoder:
    """The image encoder of `config`'s networks."""
    return ConvEncoder(config.conv_channels, IMAGE_SIZE, config.downsample, config.frame_stack,
                       config.normalise_image)


def sensor_readings(config) -> int:
    """The sensor readings an observation of `config`'s actor holds: one per image, or none."""
    return config.frame_stack if config.actor_sensors else 0


def build_actor(config, minimum, maximum) -> Actor:
    return Actor(build_encoder(config), config.actor_hidden, minimum, maximum, sensor_readings(config))


class DDPG:
    """Actor, critic(s), their targets and optimisers, exploration noise and the update rule."""

    def __init__(self, config, action_spec, state_dim: int, device="cpu", seed: int = 0):
        """Args:
          config: an `mjland.agent.config.Config`.
          action_spec: the environment's BoundedArray action spec.
          state_dim: size of the privileged `state` (used by a state critic).
          device: torch device for the networks.
          seed: seeds the network initialisation, the noise and the augmentation.
        """
        self.config, self.device = config, torch.device(device)
        torch.manual_seed(seed)
        self.minimum = np.asarray(action_spec.minimum, dtype=np.float32)
        self.maximum = np.asarray(action_spec.maximum, dtype=np.float32)
        action_dim = len(self.minimum)
        self.actor = build_actor(config, self.minimum, self.maximum).to(self.device)
        self.critics = torch.nn.ModuleList([self._critic(state_dim, action_dim)
                                            for _ in range(2 if config.twin_critics else 1)]).to(self.device)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_average = copy.deepcopy(self.actor) if config.actor_average_tau else None
        self.critic_targets = copy.deepcopy(self.critics)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.lr_actor)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=config.lr_critic)
        self.noise = OrnsteinUhlenbeck(action_dim, np.random.default_rng(seed), config.ou_theta,
                                       config.ou_sigma, config.ou_dt)
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0

    def _critic(self, state_dim, action_dim):
        if self.config.critic_input == "state":
            return StateCritic(state_dim, self.config.critic_hidden, action_dim)
        return ImageCritic(build_encoder(self.config), self.config.critic_hidden, action_dim, sensor_readings(self.config))

    # -- acting ------------------------------------------------------------------------
    @property
    def deployed_actor(self) -> torch.nn.Module:
        """The actor that evaluations fly and policy files hold: the weight average when it is kept."""
        return self.actor if self.actor_average is None else self.actor_average

    def set_actor_weights(self, weights: dict) -> None:
        """The actor, its target and its average all from `weights` (warm start, fine-tuning)."""
        for network in (self.actor, self.actor_target, self.actor_average):
            if network is not None:
                network.load_state_dict(weights)

    def act(self, image: np.ndarray, explore: bool, sensors: np.ndarray = None) -> np.ndarray:
        """Six commands for one (128, 128, frame_stack) uint8 image stack (and its sensor history, as
        `History` gives them): the exploring actor with OU noise added, or else the deployed actor."""
        return self.act_batch(image[None], [self.noise] if explore else None,
                              None if sensors is None else sensors[None])[0]

    def act_batch(self, images: np.ndarray, noises=None, sensors: np.ndarray = None) -> np.ndarray:
        """Commands (B, 6) for a batch of image stacks (and sensor histories): with `noises`, one
        `OrnsteinUhlenbeck` per row, the exploring actor with each row's noise added; else the deployed
        actor. Clipped to the action bounds."""
        actor = self.deployed_actor if noises is None else self.actor
        with torch.no_grad():
            commands = actor(torch.as_tensor(images, device=self.device),
                             None if sensors is None else torch.as_tensor(sensors, device=self.device)).cpu().numpy()
        if noises is not None:
            commands = commands + np.stack([noise() for noise in noises]) * (self.maximum - self.minimum) / 2
        return np.clip(commands, self.minimum, self.maximum)

    # -- learning ----------------------------------------------------------------------
    def _tensors(self, batch: dict) -> dict:
        out = {k: torch.as_tensor(v, device=self.device) for k, v in batch.items()}
        if self.config.augment_pad:
            for key in ("image", "next_image"):
                out[key] = random_shift(out[key], self.config.augment_pad, self.generator)
        if self.config.augment_tone:   # what the actor learns from (the TD target's next images stay as seen)
            out["image"] = tone_jitter(out["image"], self.config.augment_tone, self.generator)
        return out

    @staticmethod
    def _observation(t: dict, prefix: str = "") -> tuple:
        """What the actor reads of a batch: (image, sensors or None), now or `next_`."""
        return t[prefix + "image"], t.get(prefix + "sensors")

    def _q_values(self, critics, t: dict, action: torch.Tensor, prefix: str = "") -> list:
        """Each critic's Q of the batch's state or observation (now or `next_`) and `action`."""
        if self.config.critic_input == "state":
            return [critic(t[prefix + "state"], action) for critic in critics]
        image, sensors = self._observation(t, prefix)
        return [critic(image, action, sensors) for critic in critics]

    def td_target(self, t: dict) -> torch.Tensor:
        """reward + discount * min_i Q'_i(next, mu'(next) + clipped noise)."""
        with torch.no_grad():
            next_action = self.actor_target(*self._observation(t, "next_"))
            if self.config.target_noise:
                scale = self.actor.scale
                noise = (torch.randn(next_action.shape, generator=self.generator).to(self.device)
                         * self.config.target_noise).clamp(-self.config.target_noise_clip,
                                                           self.config.target_noise_clip)
                next_action = torch.max(torch.min(next_action + noise * scale, self.actor.centre + scale),
                                        self.actor.centre - scale)
            next_q = torch.stack(self._q_values(self.critic_targets, t, next_action, "next_")).min(0).values
            return t["reward"] + t["discount"] * next_q

    def update(self, batch: dict, demos: dict = None) -> dict:
        """One critic step (and, every policy_delay, the target update and one actor step).

        Args:
          batch: a replay sample (see the module docstring).
          demos: an optional sample of autopilot demonstrations, learned from like `batch`, whose
            actions also pull the actor through the behaviour-cloning term (with `expert_labels`,
            the `label` of every sample of both does).
        Returns:
          Metrics as floats: critic_loss, q_mean, target_mean and, when the actor stepped, actor_loss.
        """
        if demos is not None:
            batch = {k: np.concatenate([batch[k], demos[k]]) for k in batch}
        t = self._tensors(batch)
        target = self.td_target(t)
        qs = self._q_values(self.critics, t, t["action"])
        critic_loss = sum(F.mse_loss(q, target) for q in qs)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        metrics = dict(critic_loss=critic_loss.item(), q_mean=qs[0].mean().item(), target_mean=target.mean().item())

        self.updates += 1
        delayed_step = self.updates % self.config.policy_delay == 0
        if delayed_step:
            action = self.actor(*self._observation(t))
            q = self._q_values(self.critics[:1], t, action)[0]
            if self.config.bc_weight and (demos is not None or self.config.expert_labels):
                # TD3+BC (Fujimoto and Gu 2021): Q normalised by its mean magnitude, so the
                # behaviour-cloning weight means the same whatever the scale of the returns.
                if self.config.expert_labels:   # DAgger: every sample, towards the autopilot's label
                    cloning = self._bc_loss(action, t["label"])
                else:                           # the demo samples, towards the demonstrated commands
                    n_demo = len(demos["action"])
                    cloning = self._bc_loss(action[-n_demo:], t["action"][-n_demo:])
                actor_loss = -q.mean() / q.abs().mean().detach().clamp_min(1e-6) + self.config.bc_weight * cloning
            else:
                actor_loss = -q.mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
            soft_update(self.actor_target, self.actor, self.config.tau)
            if self.actor_average is not None:
                soft_update(self.actor_average, self.actor, self.config.actor_average_tau)
            metrics["actor_loss"] = actor_loss.item()
            soft_update(self.critic_targets, self.critics, self.config.tau)
        return metrics

    def set_actor_learning_rate(self, lr: float) -> None:
        """The actor's Adam steps at `lr` from now on (its moments are kept)."""
        for group in self.actor_optimizer.param_groups:
            group["lr"] = lr

    def _bc_loss(self, predicted: torch.Tensor, demonstrated: torch.Tensor) -> torch.Tensor:
        """Mean squared error in normalised action units (each command scaled to [-1, 1])."""
        return F.mse_loss(predicted / self.actor.scale, demonstrated / self.actor.scale)

    def behaviour_cloning_update(self, batch: dict) -> float:
        """One supervised actor step towards the demonstrated actions, or with `expert_labels` the
        autopilot's labels (warm start)."""
        t = self._tensors(batch)
        loss = self._bc_loss(self.actor(*self._observation(t)), t["label" if self.config.expert_labels else "action"])
        self.actor_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_optimizer.step()
        self.set_actor_weights(self.actor.state_dict())
        return loss.item()

    # -- persistence -------------------------------------------------------------------
    def state_dict(self) -> dict:
        return dict(actor=self.actor.state_dict(), critics=self.critics.state_dict(),
                    actor_target=self.actor_target.state_dict(), critic_targets=self.critic_targets.state_dict(),
                    actor_optimizer=self.actor_optimizer.state_dict(),
                    critic_optimizer=self.critic_optimizer.state_dict(),
                    noise_state=self.noise.state.copy(), noise_rng=self.noise.rng.bit_generator.state,
                    generator=self.generator.get_state(), updates=self.updates,
                    actor_average=None if self.actor_average is None else self.actor_average.state_dict())

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critics.load_state_dict(state["critics"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_targets.load_state_dict(state["critic_targets"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.noise.state = np.array(state["noise_state"])
        self.noise.rng.bit_generator.state = state["noise_rng"]
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
        if self.actor_average is not None:
            self.actor_average.load_state_dict(state["actor_average"])
