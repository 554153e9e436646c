"""The training loop: `python train.py --task land_case1 [--agent fast|paper] [--steps N] ...`.

A run directory (`--logdir`, default runs/<task>-<agent>-seed<seed>) holds:
  flags.json        every flag, the resolved agent config, library versions, the code's git commit
                    (of the first run and of each resume) and the machine;
  metrics.csv       step, updates, wall_s, name, value (the same scalars as TensorBoard);
  events.*          TensorBoard scalars;
  checkpoint.pt     agent, optimisers, noise, RNG states and counters, written atomically at
                    episode ends every --checkpoint_every env steps; replay.npz / demos.npz beside it;
  policy.pt         the actor when the run ends (`mjland.load_policy(path, env)`);
  policy_best.pt    the actor at the best evaluation so far (highest success rate, then return),
                    as SB3's EvalCallback keeps best_model: training curves of DDPG are noisy;
  landed/policy-<step>.pt  the actor of every evaluation with a landing, for choosing by other
                    criteria (the paper's touchdown errors) than policy_best.pt's.
`--resume` continues from checkpoint.pt with the same flags (except --steps, which may grow).
`--init_policy P` starts a new run's actor from a trained policy.pt (fine-tuning); the rest of the
agent, the replay and the counters start afresh. With a longer `--frame_stack` than P's, the actor
starts reading the newest images as P did and the older ones with zero weights.
"""

import csv
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from importlib import metadata

import numpy as np
import torch
from absl import flags

import mjland
from mjland.agent import checkpoint as ckpt
from mjland.agent.config import PRESETS, Config, preset, from_saved
from mjland.agent.ddpg import DDPG
from mjland.agent.frames import FrameStack
from mjland.agent.networks import widen_frame_stack
from mjland.agent.replay import ImageReplay
from mjland.autopilot import Autopilot
from mjland.evaluate import fly, summarise
from mjland.sim import turbulence
from mjland.tasks import PERTURBATION, STATE_SIZE

RESUMABLE_CHANGES = {"steps", "device", "wall_budget_s"}   # settings a resumed run may change


def define_flags(flag_values=flags.FLAGS):
    """Defines the command-line flags (once, in the script that runs `main`)."""
    define = dict(flag_values=flag_values)
    flags.DEFINE_string("task", "land_case1", f"Task: one of {', '.join(mjland.TASKS)}.", **define)
    flags.DEFINE_string("agent", "fast", f"Agent preset: one of {', '.join(PRESETS)}.", **define)
    flags.DEFINE_integer("steps", 80_000, "Environment steps to train for (whole episodes: the last may "
                         "run past it).", lower_bound=1, **define)
    flags.DEFINE_integer("seed", 0, "Seed of everything: networks, noise, replay sampling, env draws.", **define)
    flags.DEFINE_string("device", "auto", "auto (CUDA when present), cpu or cuda.", **define)
    flags.DEFINE_string("logdir", None, "Run directory (default runs/<task>-<agent>-seed<seed>).", **define)
    flags.DEFINE_bool("resume", False, "Continue the run in --logdir from its last checkpoint.", **define)
    flags.DEFINE_integer("eval_every", 5_000, "Env steps between noise-free evaluations.", lower_bound=1, **define)
    flags.DEFINE_integer("eval_episodes", 5, "Episodes per evaluation.", lower_bound=1, **define)
    flags.DEFINE_integer("checkpoint_every", 5_000, "Env steps between checkpoints.", lower_bound=1, **define)
    flags.DEFINE_bool("perturb", False, "Train (and evaluate) on starts drawn around the task's own "
                      "(mjland.tasks.PERTURBATION), for policies robust to the start.", **define)
    flags.DEFINE_float("wall_budget_s", None, "Also stop at the first episode end after this many seconds of "
                       "wall-clock (counted from the start of the run, warm start included).", **define)
    flags.DEFINE_string("turbulence", None, "Train under turbulence: light, moderate, severe or W20 in m/s.",
                        **define)
    flags.DEFINE_float("turbulence_fraction", 1.0, "Share of the episodes (training and evaluation) flown in "
                       "--turbulence, drawn per episode; the others are calm.", **define)
    flags.DEFINE_string("teacher_turbulence", None, "The autopilot flies this level's gust margin (or W20 in m/s) "
                        "in every episode, calm or not: labels the camera need not tell apart. Default: each "
                        "episode's own turbulence.", **define)
    flags.DEFINE_string("init_policy", None, "Start the actor (and its target) from this policy.pt's weights: "
                        "fine-tuning a shipped policy. Its network options must match the agent's, except "
                        "that --frame_stack may be longer (the older images start with zero weights).", **define)
    for field in dataclasses.fields(Config):   # every agent option is a flag overriding the preset
        flags.DEFINE_string(field.name, None, f"Agent option (default from the preset): {field.type}.", **define)


def agent_overrides(values) -> dict:
    """The agent options given on the command line, parsed to the Config field types."""
    overrides = {}
    for field in dataclasses.fields(Config):
        text = values[field.name].value
        if text is None:
            continue
        default = getattr(Config(), field.name)
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError("expected true or false")
                overrides[field.name] = text.lower() in ("true", "1")
            elif isinstance(default, tuple):
                overrides[field.name] = tuple(int(x) for x in text.split(","))
            else:
                overrides[field.name] = type(default)(text)
        except ValueError as error:
            raise ValueError(f"--{field.name}={text!r}: {error}") from error
    return overrides


def option_text(value) -> str:
    """An agent option's value as its flag takes it (the inverse of `agent_overrides`)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return ",".join(map(str, value))
    return str(value)


def versions() -> dict:
    names = ("mjland", "torch", "mujoco", "dm-control", "numpy")
    return dict({n: metadata.version(n) for n in names}, python=platform.python_version(),
                machine=f"{_cpu_model()}, {os.cpu_count()} CPUs", cuda=torch.cuda.is_available(),
                mjland_commit=source_commit())


CODE_FILES = ("*.py", "*.xml", "*.toml")   # git pathspecs: what a run's behaviour depends on


def source_commit(path: str = os.path.dirname(os.path.abspath(mjland.__file__))):
    """The git commit of the code at `path`, with "+modified" when tracked code (Python, MJCF, TOML)
    differs from it; None outside a git checkout (an installed wheel) or without git. A run records
    it: the autopilot that labels its demonstrations, the flight model and the agent are the code's,
    not the version number's. Results and docs written meanwhile do not count."""
    def git(*args):
        return subprocess.run(["git", "-C", path, *args], capture_output=True, text=True, timeout=30)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return None
        # Pathspecs from the top of the checkout (":/"), not from `path`: the models and train.py too.
        modified = git("status", "--porcelain", "--untracked-files=no", "--",
                       *(f":/{spec}" for spec in CODE_FILES)).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("+modified" if modified else "")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


class Logger:
    """Scalars to metrics.csv and TensorBoard.

    Args:
      logdir: the run directory.
      resumed_step: for a resumed run, the env step of the checkpoint it continues from: what a kill
        logged after that checkpoint is dropped, as the resumed run logs those steps again.
    """

    def __init__(self, logdir: str, resumed_step: int = None):
        from torch.utils.tensorboard import SummaryWriter
        path = os.path.join(logdir, "metrics.csv")
        new = not os.path.exists(path)
        if not new and resumed_step is not None:
            _drop_rows_after(path, resumed_step)
        self._file = open(path, "a", newline="")
        self._csv = csv.writer(self._file)
        if new:
            self._csv.writerow(["step", "updates", "wall_s", "name", "value"])
        self._tb = SummaryWriter(logdir, purge_step=None if resumed_step is None else resumed_step + 1)

    def log(self, step: int, updates: int, wall: float, scalars: dict) -> None:
        for name, value in scalars.items():
            if value is None:
                continue
            self._csv.writerow([step, updates, f"{wall:.2f}", name, f"{float(value):.6g}"])
            self._tb.add_scalar(name, float(value), step)
        self._file.flush()

    def close(self):
        self._file.close()
        self._tb.close()


def _drop_rows_after(path: str, step: int) -> None:
    """Rewrites metrics.csv without its rows after env step `step`, atomically."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    kept = rows[:1] + [row for row in rows[1:] if row and int(row[0]) <= step]
    with open(f"{path}.tmp", "w", newline="") as f:
        csv.writer(f).writerows(kept)
        f.flush()
        os.fsync(f.fileno())
    os.replace(f"{path}.tmp", path)


def evaluate(env, agent, episodes: int) -> dict:
    """Noise-free episodes: mean return, success rates and mean touchdown metrics."""
    frames = FrameStack(agent.config.frame_stack)

    def policy(timestep):
        return agent.act(frames(timestep), explore=False)
    results = [fly(env, policy) for _ in range(episodes)]
    summary = summarise([outcome for outcome, _ in results], [total for _, total in results])
    scalars = {"eval/return": summary["return_mean"], "eval/success_rate": summary["success_rate"],
               "eval/paper_criterion_rate": summary["paper_criterion_rate"]}
    for key in ("final_height", "lateral_error", "heading_error_deg", "sink_rate", "touchdown_x"):
        scalars[f"eval/{key}"] = summary[key]["mean"] if summary[key] else None
    return scalars


class TrainingDiverged(RuntimeError):
    pass


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """What a run does besides the agent's hyperparameters (the non-agent flags)."""
    task: str = "land_case1"
    agent: str = "fast"
    steps: int = 80_000
    seed: int = 0
    device: str = "auto"
    eval_every: int = 5_000
    eval_episodes: int = 5
    checkpoint_every: int = 5_000
    turbulence: str = None
    turbulence_fraction: float = 1.0
    teacher_turbulence: str = None
    wall_budget_s: float = None
    perturb: bool = False
    init_policy: str = None


class Trainer:
    """Owns the environment, agent, replay and counters of one run."""

    def __init__(self, settings: RunSettings, config: Config, logdir: str, resume: bool):
        self.settings, self.config, self.logdir = settings, config, logdir
        device = settings.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        options = dict(state=True, turbulence=turbulence.parse_level(settings.turbulence),
                       turbulence_fraction=settings.turbulence_fraction,
                       perturbation=PERTURBATION if settings.perturb else None)
        self.env = mjland.load(settings.task, seed=settings.seed, **options)
        self.eval_env = mjland.load(settings.task, seed=settings.seed + 10_000, **options)
        self.agent = DDPG(self.config, self.env.action_spec(), STATE_SIZE, device=device, seed=settings.seed)
        self.rng = np.random.default_rng(settings.seed)
        # The demonstrator, and with expert_labels the labeller.
        self.pilot = Autopilot(self.env, assumed_w20=turbulence.parse_level(settings.teacher_turbulence))
        self.frames = FrameStack(config.frame_stack)   # what the actor sees while training
        self.step = self.episodes = 0
        self.wall_offset = 0.0
        self.next_eval, self.next_checkpoint = settings.eval_every, settings.checkpoint_every
        self.replay_file = None
        self.best_eval = None      # (success rate, return) of the best evaluation so far
        self.recent = []   # (return, landed) of recent training episodes
        if resume:
            self._restore()
        else:
            if settings.init_policy:
                self._load_actor(settings.init_policy)
            labels = dict(state_dim=STATE_SIZE, label_dim=len(self.agent.minimum) if config.expert_labels else 0)
            self.replay = ImageReplay(self.config.replay_capacity, **labels)
            self.demos = ImageReplay(max(1, self.config.demo_episodes * 600), **labels) \
                if self.config.demo_episodes else None
        self.started = time.time() - self.wall_offset   # the wall clock includes the warm start

    # -- persistence -------------------------------------------------------------------
    def _load_actor(self, path: str) -> None:
        """The actor, its target and its average from a policy.pt (the critics, noise and counters start
        afresh)."""
        policy = read_init_policy(path, self.config)
        ckpt.check_action_bounds(path, policy, self.agent.minimum, self.agent.maximum)
        self.agent.set_actor_weights(policy["actor"])

    def _paths(self):
        return (os.path.join(self.logdir, "checkpoint.pt"), os.path.join(self.logdir, "replay.npz"),
                os.path.join(self.logdir, "demos.npz"))

    def save(self, wall: float) -> None:
        path, replay_path, demos_path = self._paths()
        # Replay files first: a kill before the checkpoint leaves the old pair consistent
        # (replay-<step> names keep the old one until the new checkpoint points elsewhere).
        replay_file = f"{replay_path[:-4]}-{self.step}.npz"
        self.replay.save(replay_file)
        if self.demos is not None and not os.path.exists(demos_path):
            self.demos.save(demos_path)
        old, self.replay_file = self.replay_file, os.path.basename(replay_file)
        ckpt.atomic_torch_save(dict(
            format=ckpt.CHECKPOINT_FORMAT, agent=self.agent.state_dict(), step=self.step, episodes=self.episodes,
            wall=wall, recent=self.recent, rng=self.rng.bit_generator.state, torch_rng=torch.get_rng_state(),
            env_rng=self.env.task.rng_state(), eval_rng=self.eval_env.task.rng_state(),
            next_eval=self.next_eval, next_checkpoint=self.next_checkpoint, best_eval=self.best_eval,
            replay_file=self.replay_file, config=dataclasses.asdict(self.config)), path)
        if old and old != self.replay_file:
            os.remove(os.path.join(self.logdir, old))

    def _restore(self) -> None:
        path, _, demos_path = self._paths()
        state = ckpt.load_checkpoint(path)
        saved_config = dataclasses.asdict(from_saved(state["config"]))
        if saved_config != dataclasses.asdict(self.config):
            raise ValueError(f"{path}: saved agent config differs from this run's: "
                             f"{_differences(saved_config, dataclasses.asdict(self.config))}")
        try:
            self.agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError) as error:
            raise ValueError(f"{path}: agent state does not match the agent: {error}") from error
        self.replay_file = state["replay_file"]
        self.replay = ImageReplay.load(os.path.join(self.logdir, self.replay_file))
        self.next_eval, self.next_checkpoint = state["next_eval"], state["next_checkpoint"]
        self.demos = ImageReplay.load(demos_path) if self.config.demo_episodes else None
        self.step, self.episodes, self.wall_offset = state["step"], state["episodes"], state["wall"]
        self.recent = state["recent"]
        self.best_eval = state.get("best_eval")   # absent in checkpoints written before it existed
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.env.task.set_rng_state(state["env_rng"])
        self.eval_env.task.set_rng_state(state["eval_rng"])

    # -- the loop --------------------------------------------------------------------------
    def warm_start(self, logger, progress) -> None:
        """Demonstrations into their own replay, behaviour cloning of the actor, then the DAgger rounds."""
        config = self.config
        if not config.demo_episodes or len(self.demos):
            return
        for _ in range(config.demo_episodes):
            self._fly(self.demos, self._demonstrator)
        self._clone(logger, config.bc_pretrain_updates)
        for _ in range(config.dagger_iterations):
            for _ in range(config.dagger_episodes):
                episode_return = self._fly(self.replay, self._learner, on_step=self._count_step)
                self._end_episode(episode_return, logger, progress, self.settings.steps)
            self._clone(logger, config.dagger_updates)

    def _clone(self, logger, updates: int) -> None:
        """Behaviour-cloning updates on the demonstrations and, once it holds any, the replay."""
        config = self.config
        replay_batch = config.batch_size - config.batch_size // 4 if len(self.replay) else 0
        for i in range(updates):
            batch = self.demos.sample(config.batch_size - replay_batch, self.rng, frame_stack=config.frame_stack)
            if replay_batch:
                extra = self.replay.sample(replay_batch, self.rng, frame_stack=config.frame_stack)
                batch = {k: np.concatenate([batch[k], extra[k]]) for k in batch}
            loss = self.agent.behaviour_cloning_update(batch)
            if i % 100 == 0:
                logger.log(self.step, self.agent.updates, time.time() - self.started,
                           {"losses/behaviour_cloning": loss})

    def _demonstrator(self, timestep):
        """The autopilot's command with the agent's exploration noise on it (state diversity from a
        fixed start; the executed command is stored), and the noise-free command as the label."""
        command = self.pilot(timestep)
        action = command + self.agent.noise() * (self.agent.maximum - self.agent.minimum) / 2
        return np.clip(action, self.agent.minimum, self.agent.maximum), command

    def _learner(self, timestep):
        """The exploring actor (uniform random before learning_starts), and the autopilot's label."""
        label = self.pilot(timestep) if self.config.expert_labels else None
        observation = self.frames(timestep)   # every step, so the stack stays current
        if self.step < self.config.learning_starts:
            return self.rng.uniform(self.agent.minimum, self.agent.maximum).astype(np.float32), label
        return self.agent.act(observation, explore=True), label

    def _fly(self, replay: ImageReplay, act, on_step=None) -> float:
        """One episode of `act(timestep) -> (action, label)` into `replay`; returns its return."""
        timestep, episode_return = self.env.reset(), 0.0
        self.agent.noise.reset()
        replay.add_first(timestep.observation["image"], timestep.observation["state"])
        while not timestep.last():
            action, label = act(timestep)
            timestep = self.env.step(action)
            episode_return += timestep.reward
            replay.add(action, timestep.reward, timestep.discount, timestep.observation["image"],
                       timestep.observation["state"], label=label if self.config.expert_labels else None)
            if on_step is not None:
                on_step()
        return episode_return

    def _count_step(self) -> None:
        self.step += 1

    def _end_episode(self, episode_return: float, logger, progress, total_steps: int) -> float:
        """Logs a finished training episode; returns the wall-clock."""
        self.episodes += 1
        agent, outcome = self.agent, self.env.task.outcome
        self.recent = (self.recent + [(episode_return, outcome["landed"])])[-20:]
        wall = time.time() - self.started
        logger.log(self.step, agent.updates, wall, {
            "train/return": episode_return, "train/landed": float(outcome["landed"]),
            "train/success_rate_20": np.mean([landed for _, landed in self.recent]),
            "train/episode_steps": outcome["steps"], "train/final_height": outcome["final_height"],
            "train/lateral_error": outcome["lateral_error"], "train/noise_std": agent.noise.stationary_std,
            "train/env_steps_per_s": self.step / max(wall, 1e-9), "train/updates_per_s": agent.updates / max(wall, 1e-9),
            "replay/size": len(self.replay)})
        progress(self.step, total_steps, wall, agent.updates, self.recent)
        return wall

    def run(self, total_steps: int, logger, progress) -> None:
        config, agent = self.config, self.agent
        demo_batch = config.batch_size // 4 if self.demos is not None else 0
        budget = self.settings.wall_budget_s
        out_of_time = False

        def train_step():
            self.step += 1
            if self.step >= config.learning_starts and self.step % config.update_every == 0 and len(self.replay):
                self._update(logger, demo_batch)

        while self.step < total_steps and not out_of_time:
            episode_return = self._fly(self.replay, self._learner, on_step=train_step)
            wall = self._end_episode(episode_return, logger, progress, total_steps)
            out_of_time = budget is not None and wall >= budget
            if self.step >= self.next_eval or self.step >= total_steps or out_of_time:
                scalars = evaluate(self.eval_env, agent, self.settings.eval_episodes)
                logger.log(self.step, agent.updates, wall, scalars)
                self._keep_if_best(scalars)
                self._keep_if_landed(scalars)
                self.next_eval = (self.step // self.settings.eval_every + 1) * self.settings.eval_every
            if self.step >= self.next_checkpoint:
                self.next_checkpoint = (self.step // self.settings.checkpoint_every + 1) * self.settings.checkpoint_every
                self.save(wall)
        if self.replay_file != f"replay-{self.step}.npz":   # not saved at this step already
            self.save(time.time() - self.started)

    def _keep_if_landed(self, scalars: dict) -> None:
        if scalars["eval/success_rate"] > 0:
            os.makedirs(os.path.join(self.logdir, "landed"), exist_ok=True)
            ckpt.save_policy(os.path.join(self.logdir, "landed", f"policy-{self.step}.pt"), self.agent,
                             self.settings.task, step=self.step, evaluation=scalars)

    def _keep_if_best(self, scalars: dict) -> None:
        score = (scalars["eval/success_rate"], scalars["eval/return"])
        if self.best_eval is None or score > tuple(self.best_eval):
            self.best_eval = score
            ckpt.save_policy(os.path.join(self.logdir, "policy_best.pt"), self.agent, self.settings.task,
                             step=self.step, evaluation=scalars)

    def _update(self, logger, demo_batch) -> None:
        config = self.config
        batch = self.replay.sample(config.batch_size - demo_batch, self.rng, config.n_step, config.gamma,
                                   config.frame_stack)
        demos = (self.demos.sample(demo_batch, self.rng, config.n_step, config.gamma, config.frame_stack)
                 if demo_batch else None)
        metrics = self.agent.update(batch, demos)
        if not all(math.isfinite(v) for v in metrics.values()):
            raise TrainingDiverged(f"non-finite loss at env step {self.step}, update {self.agent.updates}: "
                                   f"{metrics}; the last good checkpoint in {self.logdir} is intact")
        if self.agent.updates % 100 == 0:
            logger.log(self.step, self.agent.updates, time.time() - self.started,
                       {f"losses/{k}" if "loss" in k else f"q/{k}": v for k, v in metrics.items()})


def read_init_policy(path: str, config: Config) -> dict:
    """The policy file of --init_policy, or ValueError when its actor's network is not `config`'s.

    A longer frame stack than the file's is allowed: its actor is widened to read the newest of
    `config.frame_stack` images as it read its own (`networks.widen_frame_stack`).
    """
    policy = ckpt.load_policy_file(path)
    network = ("conv_channels", "downsample", "frame_stack", "actor_hidden")
    theirs, mine = ({k: getattr(c, k) for k in network} for c in (policy["config"], config))
    if theirs["frame_stack"] < mine["frame_stack"]:
        theirs["frame_stack"] = mine["frame_stack"]
        first_conv = "encoder.net.0.weight"
        policy = dict(policy, actor=dict(policy["actor"], **{
            first_conv: widen_frame_stack(policy["actor"][first_conv], config.frame_stack)}))
    if theirs != mine:
        raise ValueError(f"--init_policy {path}: its actor's network differs from this agent's: "
                         f"{_differences(theirs, mine)}")
    return policy


def _differences(saved: dict, current: dict) -> str:
    keys = sorted(set(saved) | set(current))
    return ", ".join(f"{k}: saved {saved.get(k)!r}, now {current.get(k)!r}"
                     for k in keys if saved.get(k) != current.get(k))


def progress_line(step, total, wall, updates, recent):
    """A one-line progress bar on stderr."""
    width = 24
    done = int(width * step / total)
    returns = [r for r, _ in recent]
    text = (f"\r[{'#' * done}{'.' * (width - done)}] {step}/{total} steps  {step / max(wall, 1e-9):5.1f} steps/s  "
            f"{updates / max(wall, 1e-9):5.1f} updates/s  return {np.mean(returns) if returns else 0:7.1f}  "
            f"success {np.mean([landed for _, landed in recent]) if recent else 0:4.0%}")
    sys.stderr.write(text + ("\n" if step >= total or not sys.stderr.isatty() else ""))
    sys.stderr.flush()


def prepare_logdir(logdir: str, settings: RunSettings, config: Config, resume: bool) -> None:
    """Creates the run directory, or checks that a resumed one was started with the same settings."""
    flags_path = os.path.join(logdir, "flags.json")
    if resume:
        if not os.path.exists(flags_path):
            raise ValueError(f"--resume: {logdir} holds no run (no flags.json)")
        saved = json.load(open(flags_path))
        now = dict(dataclasses.asdict(settings), **{f"agent.{k}": v for k, v in _jsonable(config).items()})
        # Settings added since the run was written read as their defaults.
        before = dict(dataclasses.asdict(RunSettings()), **saved["settings"], **{f"agent.{k}": v for k, v in
                                            _jsonable(from_saved(saved["config"])).items()})
        changed = {k for k in set(now) | set(before) if now.get(k) != before.get(k)} - RESUMABLE_CHANGES
        if changed:
            raise ValueError(f"--resume: flags differ from the run in {logdir}: "
                             + _differences({k: before.get(k) for k in changed}, {k: now.get(k) for k in changed}))
        # The record keeps the steps asked for first and those of every resume.
        saved.setdefault("resumes", []).append(dict(from_steps=saved["settings"]["steps"], to_steps=settings.steps,
                                                    wall_budget_s=settings.wall_budget_s,
                                                    mjland_commit=source_commit()))
        saved["settings"].update(steps=settings.steps, device=settings.device)
        _atomic_json(saved, flags_path)
    elif os.path.exists(os.path.join(logdir, "checkpoint.pt")):
        raise ValueError(f"{logdir} already holds a run: pass --resume to continue it or choose another --logdir")
    os.makedirs(logdir, exist_ok=True)
    if not resume:
        _atomic_json(dict(settings=dataclasses.asdict(settings), config=_jsonable(config), versions=versions(),
                          replay_bytes_per_transition=ImageReplay.required_bytes(1, state_dim=STATE_SIZE)),
                     flags_path)


def _atomic_json(obj, path: str) -> None:
    with open(f"{path}.tmp", "w") as f:
        json.dump(obj, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(f"{path}.tmp", path)


def _jsonable(config: Config) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(config)))   # tuples -> lists, as flags.json holds them


def check_turbulence_settings(settings: RunSettings) -> None:
    """Refuses a bad turbulence level or fraction before the run directory is written."""
    for name in ("turbulence", "teacher_turbulence"):
        level = turbulence.parse_level(getattr(settings, name))
        if level is not None:
            try:
                turbulence.wind_at_20_ft(level)
            except ValueError as error:
                raise ValueError(f"--{name}: {error}") from None
    if not 0.0 <= settings.turbulence_fraction <= 1.0:
        raise ValueError(f"--turbulence_fraction must be in [0, 1], got {settings.turbulence_fraction}")
    if settings.turbulence_fraction < 1.0 and settings.turbulence is None:
        raise ValueError("--turbulence_fraction < 1 needs --turbulence (the level of the other episodes)")


def train(settings: RunSettings, config: Config, logdir: str, resume: bool = False, progress=progress_line):
    """Runs (or resumes) training in `logdir`; returns the Trainer. Raises TrainingDiverged on a NaN loss."""
    if settings.task not in mjland.TASKS:
        raise ValueError(f"Unknown task {settings.task!r}; valid tasks: {', '.join(mjland.TASKS)}")
    if config.dagger_iterations and not (config.expert_labels and config.demo_episodes):
        raise ValueError("dagger_iterations needs expert_labels=true and demo_episodes > 0 (the rounds "
                         "clone the autopilot's labels, starting from the demonstrations)")
    check_turbulence_settings(settings)
    if settings.init_policy and not resume:
        read_init_policy(settings.init_policy, config)   # a bad file is refused before the run directory exists
    prepare_logdir(logdir, settings, config, resume)
    torch.manual_seed(settings.seed)
    trainer = Trainer(settings, config, logdir, resume)
    logger = Logger(logdir, resumed_step=trainer.step if resume else None)
    try:
        trainer.warm_start(logger, progress)
        trainer.run(settings.steps, logger, progress)
    finally:
        logger.close()
    ckpt.save_policy(os.path.join(logdir, "policy.pt"), trainer.agent, settings.task, step=trainer.step)
    return trainer


def main(argv):
    if len(argv) > 1:
        raise ValueError(f"unexpected arguments: {argv[1:]}")
    values = flags.FLAGS
    settings = RunSettings(**{f.name: values[f.name].value for f in dataclasses.fields(RunSettings)})
    config = preset(values.agent, **agent_overrides(values))
    logdir = values.logdir or os.path.join("runs", f"{settings.task}-{settings.agent}-seed{settings.seed}")
    try:
        train(settings, config, logdir, values.resume)
    except TrainingDiverged as error:
        sys.stderr.write(f"\nTraining stopped: {error}\n")
        return 1
    print(f"wrote {os.path.join(logdir, 'policy.pt')}")
    return 0


if __name__ == "__main__":   # python -m mjland.agent.train, the same as the top-level train.py
    from absl import app
    define_flags()
    app.run(main)
