"""All agent hyperparameters in one place, and the two presets.

`paper`: DDPG as in the paper's Algorithm 1 (Lillicrap et al. 2015): separate image encoders for
actor and critic, OU noise, tau 0.001, Adam 1e-4 / 1e-3, one update per env step.

`fast`: the same deployed actor (image in, six commands out) trained with changes that make it
cheaper and more reliable on a 2-core CPU:
  * asymmetric actor-critic: the critic reads the privileged `state`, not the image (no conv in the
    critic; the actor still sees only the image, so the policy stays end-to-end);
  * twin critics with clipped target-policy smoothing and delayed actor updates (TD3);
  * 3-step returns, tau 0.005, one update every 2 env steps;
  * a smaller actor encoder (16-32-32 filters) on the image average-pooled to 64x64;
  * half the exploration noise (OU sigma 0.1): the roll border is only 15 deg in cases 1-2;
  * warm start from autopilot demonstrations: they fill a replay of their own (a quarter of each
    batch), the actor is behaviour-cloned on them, and a behaviour-cloning term stays in the actor
    loss on the demo samples, with Q normalised by its mean magnitude as in TD3+BC.

`dagger`: `fast` with DAgger relabelling: every transition, the actor's included, carries the
autopilot's command for its state, and behaviour cloning pulls towards those labels on all samples;
the warm start adds three rounds of flying the cloned actor and cloning the labels of what it saw.
The deployed actor is unchanged (image in, six commands out); the autopilot is only a teacher.

`recipe` (the default of `train.py`): `dagger` with the settings of the fine-tune rounds that made
the shipped policies, from the first step: behaviour cloning weighted 40, OU sigma 0.03 and the
actor's weight average (tau 5e-4).

`sensors`: `recipe` whose actor also reads the onboard sensors (IMU and pitot, `mjland.sim.sensors`)
and remembers: it sees the last 4 images and sensor readings, 3 control steps apart (0.36 s at 25 Hz),
so that it can infer what one frame cannot show, such as drift across the runway. It never reads
position, ground velocity or wind; the critic still reads the privileged state.
"""

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class Config:
    # Networks.
    conv_channels: tuple = (32, 32, 32)
    downsample: int = 1                 # 2: average-pool the 128x128 image to 64x64 inside the actor
    frame_stack: int = 1                # the networks read the last k images (rates from differences)
    history_stride: int = 1             # control steps between those k images (and sensor readings)
    actor_sensors: bool = False         # the actor also reads the onboard sensors, the same k readings
    actor_hidden: tuple = (200, 200)
    critic_hidden: tuple = (200, 200)
    critic_input: str = "image"         # "image" (paper) or "state" (asymmetric actor-critic)
    twin_critics: bool = False
    # DDPG / TD3.
    gamma: float = 0.99
    tau: float = 0.001
    lr_actor: float = 1e-4
    lr_critic: float = 1e-3
    # From env step `lr_actor_late_from` on (0 = never) the actor learns at `lr_actor_late`: what the
    # fine-tune rounds that made the shipped policies did to a trained actor (3e-5), inside one run.
    lr_actor_late: float = 0.0
    lr_actor_late_from: int = 0
    batch_size: int = 64
    n_step: int = 1
    policy_delay: int = 1               # actor and target updates every k critic updates
    target_noise: float = 0.0           # std of target-policy smoothing, normalised action units
    target_noise_clip: float = 0.5
    # Exploration: Ornstein-Uhlenbeck in normalised action units (see noise.py).
    ou_theta: float = 0.15
    ou_sigma: float = 0.2
    ou_dt: float = 1.0
    # Data.
    replay_capacity: int = 100_000
    learning_starts: int = 1_000        # env steps before the first update (uniform random actions)
    update_every: int = 1               # env steps per update
    # Demonstrations from the autopilot.
    demo_episodes: int = 0
    bc_pretrain_updates: int = 0
    bc_weight: float = 0.0              # weight of the behaviour-cloning term on demo samples
    # DAgger (Ross et al. 2011): the autopilot labels every stored transition with its command for
    # that state, also those the actor flies; the behaviour-cloning term then covers every sample of
    # a batch, towards the labels, so the actor learns what to do where its own errors take it.
    expert_labels: bool = False
    dagger_iterations: int = 0          # warm start rounds: fly the actor, clone the labels of all data
    dagger_episodes: int = 10           # actor episodes per round (env steps counted as training)
    dagger_updates: int = 1000          # behaviour-cloning updates per round
    # Image augmentation: random shift by up to this many pixels (0 = off).
    augment_pad: int = 0
    # Camera-response jitter of strength a (0 = off): each sampled image stack the actor learns from goes
    # through the tone curve of `mjland.sim.looks` with gain and contrast drawn in [1 - a, 1 + a] and
    # gamma in [1 / (1 + a), 1 + a] (a = 0.5: the photometric sweep's gain 0.5-1.5, contrast 0.5-1.5).
    augment_tone: float = 0.0
    # Each image of a stack standardised to zero mean and unit spread over its pixels before the first
    # convolution: the encoder then reads a gain or contrast change of the camera (short of clipping) as
    # the same image.
    normalise_image: bool = False
    # Polyak averaging of the actor's weights (0 = off): a copy moved this fraction towards the actor
    # after every actor step. When on, evaluations fly the average and policy files hold it, which
    # smooths the swings of the latest updates (exploration still flies the actor itself).
    actor_average_tau: float = 0.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            check_field(field.name, getattr(self, field.name))
        if bool(self.lr_actor_late) != bool(self.lr_actor_late_from):
            raise ValueError("agent options lr_actor_late and lr_actor_late_from go together: both > 0 (the actor's "
                             f"learning rate from that env step on) or both 0, got {self.lr_actor_late!r} and "
                             f"{self.lr_actor_late_from!r}")

    def actor_learning_rate(self, env_step: int) -> float:
        """The actor's learning rate at `env_step` of a run."""
        late = self.lr_actor_late_from and env_step >= self.lr_actor_late_from
        return self.lr_actor_late if late else self.lr_actor


CHOICES = dict(critic_input=("image", "state"))
POSITIVE = {"frame_stack", "history_stride", "downsample", "batch_size", "n_step", "policy_delay", "replay_capacity", "update_every",
            "dagger_episodes", "lr_actor", "lr_critic", "tau", "conv_channels", "actor_hidden", "critic_hidden"}
FRACTIONS = {"gamma", "tau", "actor_average_tau", "augment_tone"}


def check_field(name: str, value) -> None:
    """ValueError naming the option when `value` is not of its type, finite and in its range."""
    kind = type(next(f.default for f in dataclasses.fields(Config) if f.name == name))
    if kind is tuple:
        good = isinstance(value, tuple) and value and all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                                          for v in value)
        if not good:
            raise ValueError(f"agent option {name} must be a non-empty tuple of positive integers, got {value!r}")
        return
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not kind:
        raise ValueError(f"agent option {name} must be a {kind.__name__}, got {value!r}")
    if kind is str and value not in CHOICES.get(name, (value,)):
        raise ValueError(f"agent option {name} must be one of {CHOICES[name]}, got {value!r}")
    if kind in (int, float):
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"agent option {name} must be a finite number >= 0, got {value!r}")
        if name in POSITIVE and value <= 0:
            raise ValueError(f"agent option {name} must be > 0, got {value!r}")
        if name in FRACTIONS and value > 1:
            raise ValueError(f"agent option {name} must be in [0, 1], got {value!r}")


PRESETS = {
    "paper": Config(),
    "fast": Config(
        conv_channels=(16, 32, 32), downsample=2, actor_hidden=(256, 256), critic_hidden=(256, 256),
        critic_input="state", twin_critics=True, tau=0.005, n_step=3, policy_delay=2,
        target_noise=0.2, update_every=2, learning_starts=0, ou_sigma=0.1, demo_episodes=30,
        bc_pretrain_updates=3000, bc_weight=1.0),
}
# `dagger`: `fast` whose behaviour cloning follows the autopilot's labels on the actor's own flights.
PRESETS["dagger"] = dataclasses.replace(PRESETS["fast"], expert_labels=True, dagger_iterations=3)
# `recipe`: `dagger` with the settings the shipped policies' last fine-tune rounds used, from the first
# step: behaviour cloning weighted 40, a third of the exploration noise, the actor's weight average.
PRESETS["recipe"] = dataclasses.replace(PRESETS["dagger"], bc_weight=40.0, ou_sigma=0.03, actor_average_tau=5e-4)
# `sensors`: `recipe` with an actor that reads the IMU and pitot beside the image, and a strided history.
PRESETS["sensors"] = dataclasses.replace(PRESETS["recipe"], actor_sensors=True, frame_stack=4, history_stride=3)
DEFAULT_PRESET = "recipe"
# Options added after files of this format were first written, with the value those files used.
ADDED_OPTIONS = dict(history_stride=1, actor_sensors=False, augment_tone=0.0, normalise_image=False, lr_actor_late=0.0,
                     lr_actor_late_from=0)


def from_saved(saved: dict) -> Config:
    """The Config of a saved dict (checkpoint, policy or flags.json; lists read as tuples), or ValueError
    naming what is unknown, missing or of the wrong type."""
    if not isinstance(saved, dict):
        raise ValueError(f"config must be a dict of agent options, got {type(saved).__name__}")
    fields = {f.name for f in dataclasses.fields(Config)}
    saved = dict(ADDED_OPTIONS, **saved)
    unknown, missing = sorted(set(saved) - fields), sorted(fields - set(saved))
    if unknown or missing:
        raise ValueError(f"config does not match this mjland's agent options: unknown {unknown}, missing {missing}")
    return Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()})


def preset(name: str, **overrides) -> Config:
    """The named preset with fields replaced by `overrides` (unknown names are errors)."""
    if name not in PRESETS:
        raise ValueError(f"Unknown agent preset {name!r}; valid: {', '.join(PRESETS)}")
    fields = {f.name for f in dataclasses.fields(Config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"Unknown agent option(s) {unknown}; valid: {sorted(fields)}")
    return dataclasses.replace(PRESETS[name], **overrides)
