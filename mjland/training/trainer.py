"""The training loop of one run: warm start from the autopilot, DDPG updates, validation, checkpoints.

    from mjland.training import RunSettings, train
    train(RunSettings(task="land_case1", seed=2), preset("recipe"), "runs/case1-seed2")

**The run picks its own policy.** Every `eval_every` env steps the actor flies `eval_episodes`
noise-free episodes from the same validation starts (`mjland.training.validation`), in the learner's
process or, with `validation_process`, in a process of their own while training goes on. `policy.pt`
is the actor of the best validation by the rule fixed there (`selection_score`): most landings, then
the smallest mean lateral error at touchdown, then the highest return. `policy_last.pt` is the actor
when the run ends. A checkpoint keeps the actors of the validations in flight; a run resumed from it
flies them again.

**Resume is exact** (same weights, metrics and validations as an uninterrupted run) on the same
machine class with the same torch thread count: `threads` is a run setting, and a resume with
another count is refused, since the floating-point reductions of a different count differ in
their last bits and the runs then part.

**Many env workers** (`num_envs` N > 1): the training episodes are flown by N worker processes
(`mjland.training.workers`), the actor acting on their N observations at once, and the updates the
round's N env steps call for (one per `update_every`, as with one env) are made while the workers
step. Each worker's episode enters the replay whole when it ends. A run is the same for a given seed
and N, and its resume is exact too: the checkpoint keeps each unfinished episode's start and actions,
and the resumed run flies them again. A resume with another N is refused. The warm start
(demonstrations, DAgger rounds) flies in the learner's process. With N = 1 the env is in the learner's
process.
"""

import dataclasses
import math
import os
import time

import numpy as np
import torch

import mjland
from mjland.agent import checkpoint as ckpt
from mjland.agent.buffer import ImageReplay
from mjland.agent.config import Config, from_saved
from mjland.agent.ddpg import DDPG, sensor_readings
from mjland.agent.history import History
from mjland.agent.networks import SensorScale, widen_for_sensors, widen_frame_stack
from mjland.agent.noise import OrnsteinUhlenbeck
from mjland.autopilot import Autopilot
from mjland.sim.sensors import SENSOR_SIZE
from mjland.tasks import PERTURBATION, STATE_SIZE
from mjland.training import rundir, validation, workers
from mjland.training.progress import Progress, validation_text
from mjland.training.settings import RunSettings
from mjland.training.validation import selection_score

# Settings a resumed run may change (where its validations fly does not change what they give).
RESUMABLE_CHANGES = {"steps", "device", "wall_budget_s", "validation_process"}
EPISODE_STEPS_ESTIMATE = 200   # a landing's control steps, for the disk estimate (case 1: 140, 5.6 s at 25 Hz)


class TrainingDiverged(RuntimeError):
    pass


def check_config(config: Config) -> None:
    """Refuses option combinations the loop cannot run."""
    if config.dagger_iterations and not (config.expert_labels and config.demo_episodes):
        raise ValueError("dagger_iterations needs expert_labels=true and demo_episodes > 0 (the rounds "
                         "clone the autopilot's labels, starting from the demonstrations)")


def expected_size_bytes(settings: RunSettings, config: Config, agent: DDPG) -> int:
    """About what the run directory will hold at the end: the replay and demonstration files (the
    frames of every stored step), the checkpoint (networks, targets, Adam's two moments) and the two
    policy files."""
    def weights(*modules):
        return 4 * sum(p.numel() for module in modules if module is not None for p in module.parameters())
    policies = 2 * weights(agent.actor)
    if not settings.resume_files:
        return policies
    per_slot = ImageReplay.required_bytes(1, **replay_widths(config, len(agent.minimum)))
    episodes = settings.steps / EPISODE_STEPS_ESTIMATE
    replay_slots = min(config.replay_capacity, settings.steps + episodes + EPISODE_STEPS_ESTIMATE / 2)
    demo_slots = config.demo_episodes * (EPISODE_STEPS_ESTIMATE + 1)
    checkpoint = weights(agent.actor_target, agent.critic_targets, agent.actor_average) + 3 * weights(
        agent.actor, agent.critics)
    return int((replay_slots + demo_slots) * per_slot) + checkpoint + policies


def replay_widths(config: Config, action_dim: int) -> dict:
    """The widths of what a run's replays store beside each frame: the critic's state, the expert labels
    (DAgger) and the sensor readings of an actor that reads them."""
    return dict(state_dim=STATE_SIZE, label_dim=action_dim if config.expert_labels else 0,
                sensor_dim=SENSOR_SIZE if config.actor_sensors else 0)


def gigabytes(n: int) -> str:
    return f"{n / 1e9:.2f} GB" if n >= 1e8 else f"{n / 1e6:.0f} MB"


class Trainer:
    """Owns the environments, agent, replays and counters of one run.

    Args:
      settings: the `RunSettings`.
      config: the agent `Config`.
      run: the locked `RunDirectory`.
      progress: the `Progress` reporter.
    """

    def __init__(self, settings: RunSettings, config: Config, run: rundir.RunDirectory, progress: Progress):
        self.settings, self.config, self.run, self.progress = settings, config, run, progress
        self.env = mjland.load(settings.task, seed=settings.seed, state=True, weather=settings.weather,
                               perturbation=PERTURBATION if settings.perturb else None, look=settings.look,
                               sensors=config.actor_sensors)
        # Before the learner's agent: building the in-process validator's agent seeds torch. A validator
        # process builds its own while the warm start runs.
        spec = validation.ValidatorSpec(settings.task, settings.weather, settings.look, config,
                                        settings.eval_episodes, settings.threads)
        self.validations = (validation.ValidationProcess(spec) if settings.validation_process
                            else validation.InProcessValidations(spec, progress.pause))
        self.agent = DDPG(config, self.env.action_spec(), STATE_SIZE, device=settings.resolved_device,
                          seed=settings.seed)
        self.rng = np.random.default_rng(settings.seed)
        # The demonstrator, and with expert_labels the labeller.
        self.pilot = Autopilot(self.env, assumed_w20=settings.assumed_turbulence)
        self.history = History.of(config)   # what the actor sees while training
        self.step = self.episodes = 0
        self.wall_offset = 0.0
        self.next_eval, self.next_checkpoint = settings.eval_every, settings.checkpoint_every
        self.replay_file = None
        self.best_validation = None   # the selection score of the best validation so far
        self.checkpoint_step = None   # env step of the last checkpoint written or resumed from
        self.checkpoint_in_flight = False   # whether it holds validations in flight
        self.owed_validations = []   # validations a resumed run flies again (in flight at its checkpoint)
        self.recent = []   # (return, landed) of recent training episodes
        widths = replay_widths(config, len(self.agent.minimum))
        self.replay = ImageReplay(config.replay_capacity, **widths)
        self.demos = ImageReplay(max(1, config.demo_episodes * 600), **widths) if config.demo_episodes else None
        self.owed_updates = 0      # updates due while the replay held no episode yet (num_envs > 1)
        self.resumed_lanes = None  # the checkpoint's unfinished worker episodes, until they are re-flown
        self.lanes, self.workers = self._start_workers() if settings.num_envs > 1 else (None, None)
        self.started = time.time()

    def _start_workers(self) -> tuple:
        """The `Lane`s and the `EnvWorkers` of num_envs > 1, each worker seeded from the run seed and its
        index (the processes build their envs while the warm start runs)."""
        settings, config = self.settings, self.config
        lanes, specs = [], []
        for index in range(settings.num_envs):
            env_seed, noise_seed = workers.seeds(settings.seed, index)
            specs.append(workers.WorkerSpec(settings.task, env_seed, settings.weather, settings.perturb,
                                            config.expert_labels, settings.assumed_turbulence, settings.look,
                                            config.actor_sensors))
            noise = OrnsteinUhlenbeck(len(self.agent.minimum), np.random.default_rng(noise_seed), config.ou_theta,
                                      config.ou_sigma, config.ou_dt)
            lanes.append(workers.Lane(noise, config))
        return lanes, workers.EnvWorkers(specs)

    def close(self) -> None:
        """Stops the env workers (num_envs > 1) and the validator process."""
        for name in ("workers", "validations"):
            if getattr(self, name) is not None:
                getattr(self, name).close()
                setattr(self, name, None)

    # -- persistence -------------------------------------------------------------------
    def load_actor(self, path: str) -> None:
        """The actor, its target and its average from a policy.pt (the critics, noise and counters start
        afresh)."""
        policy = read_init_policy(path, self.config)
        ckpt.check_action_bounds(path, policy, self.agent.minimum, self.agent.maximum)
        self.agent.set_actor_weights(policy["actor"])

    def save(self, wall: float) -> None:
        """The checkpoint and the replay files it points to (with `resume_files`)."""
        if not self.settings.resume_files:
            return
        # Replay files first: a kill before the checkpoint leaves the old pair consistent
        # (replay-<step> names keep the old one until the new checkpoint points elsewhere).
        replay_file = f"replay-{self.step}.npz"
        self.replay.save(self.run.file(replay_file))
        if self.demos is not None and not os.path.exists(self.run.file(rundir.DEMOS)):
            self.demos.save(self.run.file(rundir.DEMOS))
        old, self.replay_file = self.replay_file, replay_file
        state = dict(
            format=ckpt.CHECKPOINT_FORMAT, agent=self.agent.state_dict(), step=self.step, episodes=self.episodes,
            wall=wall, recent=self.recent, rng=self.rng.bit_generator.state, torch_rng=torch.get_rng_state(),
            env_rng=self.env.task.rng_state(), next_eval=self.next_eval,
            next_checkpoint=self.next_checkpoint, best_validation=self.best_validation, replay_file=self.replay_file,
            config=dataclasses.asdict(self.config))
        if self.lanes is not None:   # what re-flies the workers' unfinished episodes
            state["workers"] = dict(lanes=[lane.state() for lane in self.lanes], owed_updates=self.owed_updates)
        in_flight = self.validations.in_flight()
        if in_flight:   # what a resumed run flies again
            state["validations"] = [dataclasses.asdict(sent) for sent in in_flight]
        ckpt.atomic_torch_save(state, self.run.file(rundir.CHECKPOINT))
        self.checkpoint_step, self.checkpoint_in_flight = self.step, bool(in_flight)
        if old and old != self.replay_file:
            os.remove(self.run.file(old))

    def restore(self) -> None:
        """Everything from the checkpoint, or ValueError naming the file that does not fit."""
        path = self.run.file(rundir.CHECKPOINT)
        state = ckpt.load_checkpoint(path)
        try:
            saved_config = dataclasses.asdict(from_saved(state["config"]))
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
        if saved_config != dataclasses.asdict(self.config):
            raise ValueError(f"{path}: saved agent config differs from this run's: "
                             f"{differences(saved_config, dataclasses.asdict(self.config))}")
        try:
            self.agent.load_state_dict(state["agent"])
            self.rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"])
            self.env.task.set_rng_state(state["env_rng"])
            if self.lanes is not None:
                self.resumed_lanes, self.owed_updates = state["workers"]["lanes"], state["workers"]["owed_updates"]
                for lane, saved in zip(self.lanes, self.resumed_lanes, strict=True):
                    lane.set_noise_state(saved)
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise ValueError(f"{path}: agent or random state does not fit this run: {type(error).__name__}: "
                             f"{error}") from None
        self.replay_file = state["replay_file"]
        self.replay = ImageReplay.load(self.run.file(self.replay_file))
        self.demos = ImageReplay.load(self.run.file(rundir.DEMOS)) if self.config.demo_episodes else None
        self.next_eval, self.next_checkpoint = state["next_eval"], state["next_checkpoint"]
        self.step, self.episodes, self.wall_offset = state["step"], state["episodes"], state["wall"]
        self.recent = [tuple(item) for item in state["recent"]]
        self.best_validation = None if state["best_validation"] is None else tuple(state["best_validation"])
        self.owed_validations = [validation.Validation(**sent) for sent in state.get("validations", [])]
        self.checkpoint_step = self.step
        self.started = time.time() - self.wall_offset

    def _checkpoint_note(self) -> str:
        if not self.settings.resume_files:
            return "this run keeps no checkpoint (--noresume_files)"
        if self.checkpoint_step is None:
            return "no checkpoint was written yet"
        return (f"the checkpoint of env step {self.checkpoint_step} in {self.run.path} is intact "
                "(--resume continues from it)")

    # -- the loop --------------------------------------------------------------------------
    def warm_start(self, logger) -> None:
        """Demonstrations into their own replay, behaviour cloning of the actor, then the DAgger rounds."""
        config = self.config
        if not config.demo_episodes or len(self.demos):
            return
        with self.progress.phase(f"demonstrations: {config.demo_episodes} autopilot flights"):
            for _ in range(config.demo_episodes):
                self._fly(self.demos, self._demonstrator)
        with self.progress.phase(f"behaviour cloning: {config.bc_pretrain_updates} updates"):
            self._clone(logger, config.bc_pretrain_updates)
        for round_ in range(config.dagger_iterations):
            with self.progress.phase(f"DAgger round {round_ + 1}/{config.dagger_iterations}: "
                                     f"{config.dagger_episodes} actor flights, {config.dagger_updates} updates"):
                for _ in range(config.dagger_episodes):
                    episode_return = self._fly(self.replay, self._learner, on_step=self._count_step)
                    self._end_episode(episode_return, self.env.task.outcome, logger)
                self._clone(logger, config.dagger_updates)

    def _clone(self, logger, updates: int) -> None:
        """Behaviour-cloning updates on the demonstrations and, once it holds any, the replay."""
        config = self.config
        self.agent.set_actor_learning_rate(config.actor_learning_rate(self.step))
        replay_batch = config.batch_size - config.batch_size // 4 if len(self.replay) else 0
        history = dict(frame_stack=config.frame_stack, stride=config.history_stride)
        for i in range(updates):
            batch = self.demos.sample(config.batch_size - replay_batch, self.rng, **history)
            if replay_batch:
                extra = self.replay.sample(replay_batch, self.rng, **history)
                batch = {k: np.concatenate([batch[k], extra[k]]) for k in batch}
            loss = self.agent.behaviour_cloning_update(batch)
            self._check_finite(dict(behaviour_cloning_loss=loss))
            if i % 100 == 0:
                logger.log(self.step, self.agent.updates, self.wall(), {"losses/behaviour_cloning": loss})

    def _demonstrator(self, timestep):
        """The autopilot's command with the agent's exploration noise on it (state diversity from a
        fixed start; the executed command is stored), and the noise-free command as the label."""
        command = self.pilot(timestep)
        action = command + self.agent.noise() * (self.agent.maximum - self.agent.minimum) / 2
        return np.clip(action, self.agent.minimum, self.agent.maximum), command

    def _learner(self, timestep):
        """The exploring actor (uniform random before learning_starts), and the autopilot's label."""
        label = self.pilot(timestep) if self.config.expert_labels else None
        images, sensors = self.history(timestep)   # every step, so the history stays current
        if self.step < self.config.learning_starts:
            return self.rng.uniform(self.agent.minimum, self.agent.maximum).astype(np.float32), label
        action = self.agent.act(images, explore=True, sensors=sensors)
        self._check_command(action)
        return action, label

    def _check_command(self, action) -> None:
        if not np.all(np.isfinite(action)):
            raise TrainingDiverged(f"the actor's command is not finite at env step {self.step} "
                                   f"(update {self.agent.updates}): {action}; {self._checkpoint_note()}")

    def _fly(self, replay: ImageReplay, act, on_step=None) -> float:
        """One episode of `act(timestep) -> (action, label)` into `replay`; returns its return."""
        timestep, episode_return = self.env.reset(), 0.0
        self.agent.noise.reset()
        observation = timestep.observation
        replay.add_first(observation["image"], observation["state"], observation.get("sensors"))
        while not timestep.last():
            action, label = act(timestep)
            timestep = self.env.step(action)
            episode_return += timestep.reward
            observation = timestep.observation
            replay.add(action, timestep.reward, timestep.discount, observation["image"], observation["state"],
                       label=label if self.config.expert_labels else None, next_sensors=observation.get("sensors"))
            if on_step is not None:
                on_step()
        return float(episode_return)

    def _count_step(self) -> None:
        self.step += 1

    def wall(self) -> float:
        return time.time() - self.started

    def _end_episode(self, episode_return: float, outcome: dict, logger) -> float:
        """Logs a finished training episode (`outcome`: the task's); returns the wall-clock."""
        self.episodes += 1
        agent = self.agent
        self.recent = (self.recent + [(episode_return, bool(outcome["landed"]))])[-20:]
        wall = self.wall()
        logger.log(self.step, agent.updates, wall, {
            "train/return": episode_return, "train/landed": float(outcome["landed"]),
            "train/success_rate_20": np.mean([landed for _, landed in self.recent]),
            "train/episode_steps": outcome["steps"], "train/final_height": outcome["final_height"],
            "train/lateral_error": outcome["lateral_error"], "train/noise_std": agent.noise.stationary_std,
            "train/env_steps_per_s": self.step / max(wall, 1e-9), "train/updates_per_s": agent.updates / max(wall, 1e-9),
            "replay/size": len(self.replay)})
        self.progress.update(self.step, agent.updates, wall)
        return wall

    def loop(self, logger) -> None:
        demo_batch = self.config.batch_size // 4 if self.demos is not None else 0
        for owed in self.owed_validations:
            self._fly_validation(logger, owed)
        self.owed_validations = []
        if self.workers is None:
            self._in_process_loop(logger, demo_batch)
        else:
            self._worker_loop(logger, demo_batch)
        self._collect_validations(logger, wait=True)
        if self.replay_file != f"replay-{self.step}.npz" or self.checkpoint_in_flight:   # not saved as it ends
            self.save(self.wall())

    def _in_process_loop(self, logger, demo_batch: int) -> None:
        """The loop with num_envs = 1: whole episodes of the env in this process, the updates between steps."""
        config, settings = self.config, self.settings
        out_of_time = False

        def train_step():
            self.step += 1
            if self.step >= config.learning_starts and self.step % config.update_every == 0 and len(self.replay):
                self._update(logger, demo_batch)

        while self.step < settings.steps and not out_of_time:
            episode_return = self._fly(self.replay, self._learner, on_step=train_step)
            wall = self._end_episode(episode_return, self.env.task.outcome, logger)
            out_of_time = self._after_episodes(logger, wall)

    def _after_episodes(self, logger, wall: float) -> bool:
        """Validates and checkpoints when due after episodes ended; returns whether the wall budget is spent."""
        settings = self.settings
        out_of_time = settings.wall_budget_s is not None and wall >= settings.wall_budget_s
        self._collect_validations(logger)
        if self.step >= self.next_eval or self.step >= settings.steps or out_of_time:
            self._validate(logger, wall)
            self.next_eval = (self.step // settings.eval_every + 1) * settings.eval_every
        if self.step >= self.next_checkpoint:
            self.next_checkpoint = (self.step // settings.checkpoint_every + 1) * settings.checkpoint_every
            self.save(wall)
        return out_of_time

    def _worker_loop(self, logger, demo_batch: int) -> None:
        """The loop with num_envs > 1: each round, one action per worker from the current observations,
        the updates the round's env steps call for while the workers step, then their steps recorded
        and the episodes that ended added to the replay, logged, and followed by any validation or
        checkpoint. It stops, as with one env, at the first episode end past `steps` or the wall budget."""
        config, settings = self.config, self.settings
        self._open_lanes()
        done = self.step >= settings.steps
        while not done:
            actions = self._explore()
            self.workers.send_actions(actions)
            for _ in actions:
                self.step += 1
                self.owed_updates += self.step >= config.learning_starts and self.step % config.update_every == 0
            self._pay_updates(logger, demo_batch)
            steps = self.workers.receive()
            finished = [episode for episode in map(workers.Lane.record, self.lanes, actions, steps) if episode]
            if not finished:
                continue
            for episode in finished:
                episode.into(self.replay, config.expert_labels)
            self._pay_updates(logger, demo_batch)
            for episode in finished:
                wall = self._end_episode(episode.total, episode.outcome, logger)
            done = self._after_episodes(logger, wall) or self.step >= settings.steps

    def _open_lanes(self) -> None:
        """Every worker's first episode, or the episodes the checkpoint left unfinished, flown again."""
        if self.resumed_lanes is None:
            for lane, start in zip(self.lanes, self.workers.begin()):
                lane.begin(start)
            return
        unfinished = [(saved["rng_state"], [np.asarray(a) for a in saved["actions"]]) for saved in self.resumed_lanes]
        for lane, (_, actions), (start, steps) in zip(self.lanes, unfinished, self.workers.refly(unfinished)):
            lane.resume(start, actions, steps)
        self.resumed_lanes = None

    def _explore(self) -> list:
        """One command per worker: uniform random before learning_starts, else the exploring actor on the
        workers' observations at once, each with its worker's noise."""
        agent = self.agent
        if self.step < self.config.learning_starts:
            return [self.rng.uniform(agent.minimum, agent.maximum).astype(np.float32) for _ in self.lanes]
        images, sensors = zip(*(lane.observation for lane in self.lanes))
        actions = list(agent.act_batch(np.stack(images), [lane.noise for lane in self.lanes],
                                       None if sensors[0] is None else np.stack(sensors)))
        self._check_command(actions)
        return actions

    def _pay_updates(self, logger, demo_batch: int) -> None:
        """The updates due so far, once the replay holds an episode (the first ones wait for it)."""
        while self.owed_updates and len(self.replay):
            self._update(logger, demo_batch)
            self.owed_updates -= 1

    def _validate(self, logger, wall: float) -> None:
        """A validation of the actor as it is now."""
        actor = {k: v.detach().cpu().clone() for k, v in self.agent.deployed_actor.state_dict().items()}
        self._fly_validation(logger, validation.Validation(self.step, self.agent.updates, wall, actor))

    def _fly_validation(self, logger, sent: validation.Validation) -> None:
        """Sends `sent` to be flown and records what has been flown so far (in the learner's process:
        `sent` itself)."""
        self.validations.send(sent)
        self._collect_validations(logger)

    def _collect_validations(self, logger, wait: bool = False) -> None:
        """Records the validations flown so far (every one sent, with `wait`)."""
        for done in self.validations.collect(wait):
            self._record_validation(logger, done)

    def _record_validation(self, logger, done: validation.Validation) -> None:
        """Logs a flown validation; its actor becomes policy.pt when it is the best so far."""
        logger.log(done.step, done.updates, done.wall, done.scalars)
        score = selection_score(done.scalars)
        best = self.best_validation is None or score > self.best_validation
        if best:
            self.best_validation = score
            ckpt.save_policy(self.run.file(rundir.RESULT), self.agent, self.settings.task, step=done.step,
                             evaluation=done.scalars, actor=done.actor)
        self.progress.validation(done.step, done.wall, done.scalars, best)

    def _update(self, logger, demo_batch) -> None:
        config = self.config
        batch = self.replay.sample(config.batch_size - demo_batch, self.rng, config.n_step, config.gamma,
                                   config.frame_stack, config.history_stride)
        demos = (self.demos.sample(demo_batch, self.rng, config.n_step, config.gamma, config.frame_stack,
                                   config.history_stride) if demo_batch else None)
        self.agent.set_actor_learning_rate(config.actor_learning_rate(self.step))
        metrics = self.agent.update(batch, demos)
        self._check_finite(metrics)
        if self.agent.updates % 100 == 0:
            logger.log(self.step, self.agent.updates, self.wall(),
                       {f"losses/{k}" if "loss" in k else f"q/{k}": v for k, v in metrics.items()})

    def _check_finite(self, metrics: dict) -> None:
        bad = {k: v for k, v in metrics.items() if not math.isfinite(v)}
        if bad:
            raise TrainingDiverged(f"non-finite {', '.join(bad)} at env step {self.step}, update "
                                   f"{self.agent.updates}: {bad}; {self._checkpoint_note()}")


def selection_text(score: tuple) -> str:
    """A `selection_score` in the words of a validation line."""
    success_rate, negative_lateral, total = score
    return validation_text({"eval/success_rate": success_rate, "eval/return": total,
                            "eval/lateral_error": None if negative_lateral == -math.inf else -negative_lateral})


def read_init_policy(path: str, config: Config) -> dict:
    """The policy file of --init_policy, or ValueError when its actor's network is not `config`'s.

    An image-only actor may be widened to what `config` reads, and then acts as it did:
    * to a longer frame stack: it reads the newest of `config.frame_stack` images as it read its own
      (`networks.widen_frame_stack`); from a single image, at any `history_stride`;
    * to the onboard sensors: their history enters its head through weights that start at zero
      (`networks.widen_for_sensors`).
    """
    policy = ckpt.load_policy_file(path)
    network = ("conv_channels", "downsample", "normalise_image", "frame_stack", "history_stride", "actor_sensors",
               "actor_hidden")
    theirs, mine = ({k: getattr(c, k) for k in network} for c in (policy["config"], config))
    actor = dict(policy["actor"])
    if not theirs["actor_sensors"] and theirs["frame_stack"] < mine["frame_stack"]:
        if theirs["frame_stack"] == 1:
            theirs["history_stride"] = mine["history_stride"]   # a single image has no stride
        theirs["frame_stack"] = mine["frame_stack"]
        actor["encoder.net.0.weight"] = widen_frame_stack(actor["encoder.net.0.weight"], config.frame_stack)
    if not theirs["actor_sensors"] and mine["actor_sensors"] and theirs["frame_stack"] == mine["frame_stack"]:
        theirs["actor_sensors"] = True
        scale = SensorScale(sensor_readings(config))
        actor["head.0.weight"] = widen_for_sensors(actor["head.0.weight"], scale.out_features)
        actor["sensors.typical"] = scale.typical
    if theirs != mine:
        raise ValueError(f"--init_policy {path}: its actor's network differs from this agent's: "
                         f"{differences(theirs, mine)}")
    return dict(policy, actor=actor)


def differences(saved: dict, current: dict) -> str:
    keys = sorted(set(saved) | set(current))
    return ", ".join(f"{k}: saved {saved.get(k)!r}, now {current.get(k)!r}"
                     for k in keys if saved.get(k) != current.get(k))


def settings_record(settings: RunSettings) -> dict:
    return rundir.jsonable(settings)


def check_resume(saved: dict, settings: RunSettings, config: Config, path: str) -> None:
    """Refuses a resume whose settings or agent config differ from the run's (except RESUMABLE_CHANGES)."""
    try:
        before = dict(saved["settings"], **{f"agent.{k}": v for k, v in
                                            rundir.jsonable(from_saved(saved["config"])).items()})
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None
    now = dict(settings_record(settings), **{f"agent.{k}": v for k, v in rundir.jsonable(config).items()})
    changed = {k for k in set(now) | set(before) if now.get(k) != before.get(k)} - RESUMABLE_CHANGES
    if changed:
        raise ValueError(f"--resume: flags differ from the run in {os.path.dirname(path)}: "
                         + differences({k: before.get(k) for k in changed}, {k: now.get(k) for k in changed}))


def default_threads(validation_process: bool) -> int:
    """torch's thread count for this machine, halved when a validator shares it (at least one)."""
    return max(1, torch.get_num_threads() // 2) if validation_process else torch.get_num_threads()


def train(settings: RunSettings, config: Config, logdir: str, resume: bool = False, progress: Progress = None):
    """Runs (or resumes) training in `logdir`; returns the Trainer.

    Every setting is checked before the directory is touched. Raises TrainingDiverged on a non-finite
    loss or command, ValueError on bad input (naming it), RunDirectoryInUse when another process
    trains in `logdir`.
    """
    check_config(config)
    if settings.init_policy and not resume:
        read_init_policy(settings.init_policy, config)   # a bad file is refused before the run directory exists
    progress = progress or Progress(settings.steps, wall_budget_s=settings.wall_budget_s)
    threads = settings.threads or default_threads(settings.validation_process)
    settings = dataclasses.replace(settings, threads=threads)
    torch.set_num_threads(threads)
    run = rundir.RunDirectory(logdir)
    run.acquire()
    trainer = None
    try:
        if resume:
            saved = run.read_flags()
            check_resume(saved, settings, config, run.file(rundir.FLAGS))
        torch.manual_seed(settings.seed)
        trainer = Trainer(settings, config, run, progress)
        if resume:
            trainer.restore()
            run.record_resume(saved, settings_record(settings))
            orphans = run.remove_orphans(trainer.replay_file)
            progress.say(f"resumed {logdir} at env step {trainer.step}"
                         + (f"; removed what a kill left: {', '.join(orphans)}" if orphans else ""))
            if trainer.best_validation is not None:
                progress.resumed(selection_text(trainer.best_validation))
        else:
            removed = run.prepare_fresh(dict(settings=settings_record(settings), config=rundir.jsonable(config)))
            if removed:
                progress.say(f"removed a killed run's leftovers in {logdir}: {', '.join(removed)}")
            if settings.init_policy:
                trainer.load_actor(settings.init_policy)
            progress.say(f"training {settings.task} with the {settings.agent} preset, seed {settings.seed}, "
                         f"{settings.steps} env steps, {threads} torch thread(s) on {settings.resolved_device}"
                         + (f", {settings.num_envs} env workers; " if settings.num_envs > 1 else "; ")
                         + f"{logdir} will hold about {gigabytes(expected_size_bytes(settings, config, trainer.agent))}"
                         + ("" if settings.resume_files else " (--noresume_files: not resumable)"))
        logger = rundir.Logger(run, resumed_step=trainer.step if resume else None,
                               revalidated_steps=[owed.step for owed in trainer.owed_validations])
        try:
            progress.start(trainer.step, trainer.agent.updates)
            trainer.warm_start(logger)
            trainer.loop(logger)
        finally:
            progress.close()
            logger.close()
        ckpt.save_policy(run.file(rundir.LAST), trainer.agent, settings.task, step=trainer.step)
    finally:
        if trainer is not None:
            trainer.close()
        run.release()
    return trainer


def result_summary(trainer: Trainer) -> str:
    """Which file is the run's result, and its validation numbers."""
    run = trainer.run
    if not os.path.exists(run.file(rundir.RESULT)):
        return f"no validation ran; the last actor is {run.file(rundir.LAST)}"
    policy = ckpt.load_policy_file(run.file(rundir.RESULT))
    return (f"result: {run.file(rundir.RESULT)} (the actor of the validation at env step {policy['step']}: "
            f"{validation_text(policy['evaluation'])} on {trainer.settings.eval_episodes} validation starts); "
            f"the last actor: {run.file(rundir.LAST)}")


