"""Throughput benchmarks: environment steps/s against a bare MuJoCo floor, and training speed.

    python -m mjland.bench env [--seconds 1.5] [--rounds 5] [--json FILE]
    python -m mjland.bench train [--batch_sizes 32,64,128] [--seconds 2] [--rounds 3] [--threads 1,2]
                                 [--devices auto|cpu|cuda|cpu,cuda] [--camera_options] [--json FILE]
    python -m mjland.bench collect [--seconds 6] [--train_steps 600] [--rounds 3] [--threads 1] [--json FILE]

`env` measures, on land_case1 flown with a fixed level-trim action
(`mjland.sim.aero.level_trim(10.0)`: elevator and throttle, other surfaces 0;
an episode that ends is reset, and the reset counts in the time), one "step" being
one control step of 0.04 s = 10 physics substeps of 4 ms:

  bare mj_step x10        `mujoco.mj_step(nstep=10)` on runway.xml, no aerodynamics, no pixels.
  physics.step(10)        `LandingPhysics.step(10)`: the same plus the per-substep Python aerodynamics;
                          the difference to the row above is the aero overhead.
  env, no observation     everything `control.Environment.step` does except `get_observation`
                          (before_step, physics.step, after_step, get_reward, get_termination, resets).
  floor                   bare MuJoCo on the same scene: mj_step x10 + one 128x128 `mujoco.Renderer`
                          frame of camera 'onboard' (geom group 2 hidden) + greyscale. This is the
                          cheapest an image env can be on this machine.
  env, image direct       `mjland.load('land_case1')`, full `env.step` (128x128 rendered directly).
  env, ..., random looks  the same with `look='random'`: a new look every episode (scene edits,
                          camera response); to be compared with the row above.
  env, image paper        `image_pipeline='paper'`: 640x480 render -> grey -> resize to 128x128.

How to read it: rounds of `--seconds` per configuration are interleaved (A B C ... A B C ...)
so that load on a shared machine hits all configurations alike; the table gives the median
steps/s over rounds with the min-max range, the median's ms/step, and the ratio of that
ms/step to the floor's. A direct image env near 1x the floor spends its time in MuJoCo
and the renderer; the paper pipeline's ratio is the price of rendering 640x480.
Absolute numbers depend on the CPU and the GL backend (printed); compare ratios within one run.

`train` measures, per device (auto: cpu, and cuda when torch sees a GPU), the agent presets
`paper` and `fast` of `mjland.agent.config` (or those `--presets` names), interleaved in the same way
(every preset x batch size and each collection loop once per round):

  updates/s               `DDPG.update` on batches sampled as `Trainer._update` samples them, the
                          sampling included in the time: `paper` draws the whole batch from the
                          replay; `fast` draws batch - batch//4 from it and batch//4 from a second,
                          demonstration replay (n-step returns as the preset sets them). Both replays
                          hold frames rendered by land_case1 (state=True) flown with uniform random
                          actions (the main replay 3000 transitions in a ring of the preset's
                          capacity, the demo replay 1000), not autopilot demonstrations.
  collect env steps/s     the training loop's collection step: `agent.act(image, explore=True)`,
                          `env.step`, `replay.add` on land_case1 with state=True; an episode that
                          ends is reset (OU noise reset, `add_first`) and the reset counts in the time.

A preset whose actor reads a history (`sensors`: 4 images and sensor readings, 3 control steps apart)
samples its stacks from the same replays, which then also hold the sensor readings, and acts on the
stack `History` keeps.

`--camera_options` adds `fast` with each camera option of the agent on (`augment_tone` 0.5: a tone
curve drawn per sample on the actor's images; `normalise_image`: each image standardised before the
encoder, in acting too; `augment_pad` 4: a random shift of up to 4 pixels of every image a batch
holds) and prints its ms per update (and per collection step) over plain `fast`'s.

From these it prints the fast / paper ratio of updates/s at each batch size, the goal check at
batch 64 (fast >= 20 updates/s and >= 5x paper; PASS/FAIL is printed, the exit status stays 0),
the predicted end-to-end training speed 1 / (t_collect + t_update / update_every) in env steps/s
at each preset's default batch size (derived from the two measurements, not measured; it leaves
out evaluation, checkpoints, logging and `fast`'s demonstration collection and behaviour-cloning
warm start), and the replay's bytes per transition. torch's thread count is left at its default
and printed; `--threads 1,2` measures every configuration at each of those counts, interleaved in the
same rounds, prints each preset's ms per update at the others over the first, and derives the rest
from the first.

`collect` measures `--num_envs` (`mjland.training.workers`) on land_case1, in interleaved rounds of:

  collection alone        1 and 2 env workers stepped with uniform random actions, their episodes
                          buffered and added whole to a replay, as the training loop does it.
  reference               1 and 2 processes each flying its own env (`env, image direct` of `env`),
                          started at once, no learner: what this machine gives two env processes,
                          against which the workers' scaling can be read on a loaded machine.
  training loop           `mjland.training.train` runs of `--train_steps` env steps with --num_envs 1
                          and 2: the `recipe` preset's networks, labels and update_every, without its
                          warm start (no demonstrations, cloning or DAgger rounds), no checkpoints, one
                          closing validation; the rate between the first and the last episode end.
  learner's bound         `DDPG.update` alone on the --num_envs 1 run's agent and replay, times
                          update_every: the env steps/s of a loop whose collection were free.

and prints the ratios per round (2 workers / 1 worker; the loop / the learner's bound), the updates
per env step, the per-step costs the model in docs/speed.md rests on, and the load average. The runs
write into a temporary directory that is removed at the end.
"""

import argparse
import dataclasses
import json
import os
import platform
import shlex
import statistics
import sys
import time
from importlib import metadata

import mjland  # noqa: F401  (sets MUJOCO_GL=egl before mujoco/dm_control load)

import mujoco
import numpy as np

from mjland.sim import aero
from mjland.sim.physics import ACTUATORS, asset_path
from mjland.sim.rendering import AIRCRAFT_GROUP, IMAGE_SIZE, to_grey
from mjland.tasks import TIME_LIMIT
from mjland.training.rundir import cpu_model

TASK = "land_case1"
TRIM_SPEED = 10.0           # m/s, the land_case1 start speed
BARE_RESET_X = 50.0         # m: the bare loops restart where the env's episode ends (x border)
FLOOR = "floor: mj_step x10 + render 128 + grey"


def trim_action() -> np.ndarray:
    """The fixed action: level-trim elevator and throttle at 10 m/s, other surfaces neutral."""
    trim = aero.level_trim(TRIM_SPEED)
    action = np.zeros(len(ACTUATORS))
    action[ACTUATORS.index("elevator")] = trim["elevator"]
    action[ACTUATORS.index("throttle")] = trim["throttle"]
    return action


def timed_loop(step, seconds: float) -> tuple:
    """Calls `step()` (which returns True when it reset) for about `seconds`; returns (steps, elapsed, resets)."""
    steps = resets = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        resets += bool(step())
        steps += 1
        now = time.perf_counter()
        if now >= deadline:
            return steps, now - start, resets


# -- configurations: each maker returns a zero-argument `step` callable -----------------------

def initial_state() -> dict:
    """qpos, qvel, act, ctrl of a land_case1 episode start (from the task, without rendering)."""
    env = mjland.load(TASK)
    physics = env.physics
    with physics.reset_context():
        env.task.initialize_episode(physics)
    physics.set_control(trim_action())
    data = physics.data
    return dict(qpos=data.qpos.copy(), qvel=data.qvel.copy(), act=data.act.copy(), ctrl=data.ctrl.copy())


def _bare(state: dict):
    """A bare MjModel/MjData of runway.xml, and a function that resets the data to `state`."""
    model = mujoco.MjModel.from_xml_path(str(asset_path("runway.xml")))
    # Without aerodynamics the aircraft would fall and the camera would film other views than the
    # trimmed env's: with gravity off it coasts at the start's height and speed, like the env.
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)

    def reset():
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.act[:], data.ctrl[:] = (
            state["qpos"], state["qvel"], state["act"], state["ctrl"])
        mujoco.mj_forward(model, data)

    reset()
    return model, data, reset


def make_bare_physics(state: dict):
    """10 `mj_step` substeps without aerodynamics or pixels (reset at the x border)."""
    model, data, reset = _bare(state)

    def step():
        mujoco.mj_step(model, data, nstep=10)
        if data.qpos[0] > BARE_RESET_X:
            reset()
            return True
        return False
    return step, lambda: None


def make_floor(state: dict):
    """The floor: 10 `mj_step` substeps + one 128x128 onboard frame + greyscale (reset at the x border)."""
    model, data, reset = _bare(state)
    renderer = mujoco.Renderer(model, IMAGE_SIZE, IMAGE_SIZE)
    option = mujoco.MjvOption()
    option.geomgroup[AIRCRAFT_GROUP] = 0

    def step():
        mujoco.mj_step(model, data, nstep=10)
        renderer.update_scene(data, camera="onboard", scene_option=option)
        to_grey(renderer.render())
        if data.qpos[0] > BARE_RESET_X:
            reset()
            return True
        return False
    return step, renderer.close


def _task_reset(env):
    with env.physics.reset_context():
        env.task.initialize_episode(env.physics)


def make_aero_physics(state: dict):
    """`LandingPhysics.step(10)` (per-substep Python aerodynamics), no task, no pixels."""
    env = mjland.load(TASK)
    physics, action = env.physics, trim_action()
    _task_reset(env)
    physics.set_control(action)

    def step():
        physics.step(10)
        if physics.position()[0] > BARE_RESET_X:
            _task_reset(env)
            physics.set_control(action)
            return True
        return False
    return step, lambda: None


def make_env_no_observation(state: dict):
    """`control.Environment.step` minus `get_observation`, through the public task/physics API."""
    env = mjland.load(TASK)
    task, physics, action = env.task, env.physics, trim_action()
    n_sub_steps = int(round(env.control_timestep() / physics.timestep()))
    step_limit = int(round(TIME_LIMIT / env.control_timestep()))   # the environment's truncation
    count = [0]
    _task_reset(env)

    def step():
        task.before_step(action, physics)
        physics.step(n_sub_steps)
        task.after_step(physics)
        task.get_reward(physics)
        count[0] += 1
        over = task.get_termination(physics) is not None or count[0] >= step_limit
        if over:
            count[0] = 0
            _task_reset(env)
        return over
    return step, lambda: None


def make_image_env(**options):
    """A `step()` of `mjland.load('land_case1', **options)` at the trim action (resets counted), and its `close`."""
    env = mjland.load(TASK, **options)
    action = trim_action()
    env.reset()

    def step():
        if env.step(action).last():
            env.reset()
            return True
        return False
    return step, env.close


def make_env_direct(state: dict):
    """Full `env.step` of `mjland.load('land_case1')` (128x128 rendered directly)."""
    return make_image_env()


def make_env_random_looks(state: dict):
    """Full `env.step` with `look='random'`: a new `mjland.sim.looks.TRAINING` look every episode."""
    return make_image_env(look="random")


def make_env_paper(state: dict):
    """Full `env.step` with `image_pipeline='paper'` (640x480 -> grey -> 128x128)."""
    return make_image_env(image_pipeline="paper")


CONFIGS = (
    ("bare mj_step x10 (no aero, no pixels)", make_bare_physics),
    ("physics.step(10) (aero, no pixels)", make_aero_physics),
    ("env, no observation (physics only)", make_env_no_observation),
    (FLOOR, make_floor),
    ("env, image direct 128x128", make_env_direct),
    ("env, image direct, random looks", make_env_random_looks),
    ("env, image paper 640x480 -> 128", make_env_paper),
)


# -- measurement and report -------------------------------------------------------------

def interleave(runners: dict, seconds: float, rounds: int, warmup: float = 0.2) -> dict:
    """Warms up each `step` of {name: step}, then runs interleaved rounds (A B C ... A B C ...) of
    `seconds` each; returns {name: dict(samples, resets, steps)} with one steps/s sample per round."""
    for step in runners.values():
        timed_loop(step, warmup)            # first frames, lazy renderers, caches, kernels
    results = {name: dict(samples=[], resets=0, steps=0) for name in runners}
    for _ in range(rounds):
        for name, step in runners.items():
            steps, elapsed, resets = timed_loop(step, seconds)
            results[name]["samples"].append(steps / elapsed)
            results[name]["resets"] += resets
            results[name]["steps"] += steps
    return results


def measure(configs, seconds: float, rounds: int, warmup: float = 0.2) -> dict:
    """Interleaved rounds over `configs`; returns {name: dict(samples, resets)} with steps/s samples."""
    state = initial_state()
    runners, closers = {}, []
    for name, make in configs:
        step, close = make(state)
        runners[name] = step
        closers.append(close)
    results = interleave(runners, seconds, rounds, warmup)
    for close in closers:
        close()
    return results


def summarise_samples(results: dict) -> dict:
    """Adds median, min, max per second and ms per step (of the median) to each entry."""
    for entry in results.values():
        samples = entry["samples"]
        entry.update(median=statistics.median(samples), min=min(samples), max=max(samples))
        entry["ms_per_step"] = 1000.0 / entry["median"]
    return results


def summarise(results: dict) -> dict:
    """Adds median, min, max steps/s, ms/step (of the median) and ratio to the floor."""
    summarise_samples(results)
    floor = results[FLOOR]["ms_per_step"]
    for entry in results.values():
        entry["ratio_to_floor"] = entry["ms_per_step"] / floor
    return results


def machine() -> dict:
    """The machine and software the numbers come from."""
    return dict(cpu=cpu_model(), uname=" ".join(p for p in platform.uname() if p), cpu_count=os.cpu_count(),
                python=platform.python_version(), mujoco=mujoco.__version__,
                dm_control=metadata.version("dm_control"), MUJOCO_GL=os.environ.get("MUJOCO_GL", "unset"),
                LP_NUM_THREADS=os.environ.get("LP_NUM_THREADS", "unset"))


def markdown_table(header, rows) -> str:
    """A markdown table of `header` (column names) and `rows` (sequences of cell strings)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)


def table(results: dict) -> str:
    """The results as a markdown table."""
    return markdown_table(
        ("configuration", "steps/s median", "range", "ms/step", "ratio to floor"),
        [(name, f"{e['median']:.0f}", f"{e['min']:.0f}-{e['max']:.0f}", f"{e['ms_per_step']:.3f}",
          f"{e['ratio_to_floor']:.2f}x") for name, e in results.items()])


def command_line() -> str:
    """The command as it was typed (module form)."""
    return "python -m mjland.bench " + shlex.join(sys.argv[1:])


def print_machine(info: dict, command: str) -> None:
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    print(f"command: {command}")


def write_json(path, payload: dict) -> None:
    if path:
        with open(path, "w") as f:
            json.dump(payload, f, indent=2)
        print(f"wrote {path}")


def run_env(args) -> int:
    """The `env` subcommand: measure, print the table, the ratios and the machine; optionally write JSON."""
    command = command_line()
    print(f"Measuring {len(CONFIGS)} configurations, {args.rounds} interleaved rounds x {args.seconds} s "
          f"(~{len(CONFIGS) * args.rounds * args.seconds:.0f} s) ...", flush=True)
    results = summarise(measure(CONFIGS, args.seconds, args.rounds))
    info = machine()
    floor = results[FLOOR]["ms_per_step"]
    direct = results["env, image direct 128x128"]["ms_per_step"]
    paper = results["env, image paper 640x480 -> 128"]["ms_per_step"]
    aero_us = (results["physics.step(10) (aero, no pixels)"]["ms_per_step"]
               - results["bare mj_step x10 (no aero, no pixels)"]["ms_per_step"]) * 1000.0
    print()
    print(table(results))
    print()
    print(f"env cost / floor:   {direct:.3f} / {floor:.3f} ms = {direct / floor:.2f}x")
    print(f"paper cost / floor: {paper:.3f} / {floor:.3f} ms = {paper / floor:.2f}x")
    print(f"aero overhead: {aero_us:.0f} us per env step (10 substeps)")
    print(f"task {TASK}, fixed level-trim action {np.round(trim_action(), 4).tolist()}, resets counted in the time")
    print_machine(info, command)
    if args.json:
        write_json(args.json, dict(command=command, machine=info, task=TASK, seconds=args.seconds, rounds=args.rounds,
                                   action=trim_action().tolist(), results=results))
    return 0


def add_env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=1.5, help="seconds per configuration per round")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")


# -- train: updates/s and collection env steps/s of the agent presets --------------------------

TRAIN_PRESETS = ("paper", "fast")      # the default rows; --presets names others (`sensors`: 4-frame stacks)
CAMERA_OPTIONS = {"fast+augment_tone": dict(augment_tone=0.5), "fast+normalise_image": dict(normalise_image=True),
                  "fast+augment_pad": dict(augment_pad=4)}
REPLAY_FILL = 3000          # transitions in the main replay (frames rendered under random actions)
DEMO_FILL = 1000            # transitions in the demonstration replay (presets with demonstrations)
GOAL_BATCH, GOAL_UPDATES_PER_S, GOAL_RATIO = 64, 20.0, 5.0


def fill_replays(replay, demos, seed: int = 0) -> None:
    """Fills `replay` with REPLAY_FILL and then `demos` with DEMO_FILL transitions of land_case1
    (state=True) flown with uniform random actions, episodes reset when they end; with the sensor
    readings and the autopilot's labels (DAgger's) when the replays keep them."""
    from mjland.autopilot import Autopilot
    env = mjland.load(TASK, state=True, sensors=bool(replay.sensor_dim), seed=seed)
    pilot = Autopilot(env) if replay.label_dim else None
    spec, rng = env.action_spec(), np.random.default_rng(seed)
    for buffer, count in ((replay, REPLAY_FILL), (demos, DEMO_FILL)):
        added, timestep = 0, None
        while added < count:
            if timestep is None or timestep.last():
                timestep = env.reset()
                if pilot is not None:
                    pilot(timestep)   # its episode starts
                observation = timestep.observation
                buffer.add_first(observation["image"], observation["state"], observation.get("sensors"))
            action = rng.uniform(spec.minimum, spec.maximum).astype(np.float32)
            timestep = env.step(action)
            observation = timestep.observation
            buffer.add(action, timestep.reward, timestep.discount, observation["image"], observation["state"],
                       label=None if pilot is None else pilot(timestep), next_sensors=observation.get("sensors"))
            added += 1
    env.close()


def make_update(agent, config, batch_size: int, replay, demos, rng):
    """One `agent.update` on a batch sampled like `Trainer._update` (sampling included)."""
    demo_batch = batch_size // 4 if config.demo_episodes else 0
    sampling = (config.n_step, config.gamma, config.frame_stack, config.history_stride)

    def step():
        batch = replay.sample(batch_size - demo_batch, rng, *sampling)
        demo = demos.sample(demo_batch, rng, *sampling) if demo_batch else None
        agent.update(batch, demo)
        return False
    return step


def make_collect(agent, seed: int):
    """One collection step of the training loop: act with exploration on the actor's history (`History`),
    env.step, replay.add; an episode that ends is reset (noise reset, add_first) inside the step that
    ended it."""
    from mjland.agent.buffer import ImageReplay
    from mjland.agent.history import History
    from mjland.sim.sensors import SENSOR_SIZE
    from mjland.tasks import STATE_SIZE
    sensors = agent.config.actor_sensors
    env = mjland.load(TASK, state=True, sensors=sensors, seed=seed)
    ring = ImageReplay(10_000, state_dim=STATE_SIZE, sensor_dim=SENSOR_SIZE if sensors else 0)
    history = History.of(agent.config)
    current = [None]

    def reset():
        current[0] = env.reset()
        agent.noise.reset()
        observation = current[0].observation
        ring.add_first(observation["image"], observation["state"], observation.get("sensors"))

    def step():
        images, readings = history(current[0])
        action = agent.act(images, explore=True, sensors=readings)
        timestep = current[0] = env.step(action)
        observation = timestep.observation
        ring.add(action, timestep.reward, timestep.discount, observation["image"], observation["state"],
                 next_sensors=observation.get("sensors"))
        if timestep.last():
            reset()
            return True
        return False
    reset()
    return step, env.close


def train_devices(spec: str) -> list:
    import torch
    if spec == "auto":
        return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    devices = [d.strip() for d in spec.split(",") if d.strip()]
    for device in devices:
        if device not in ("cpu", "cuda"):
            raise ValueError(f"unknown device {device!r}: use auto, cpu, cuda or cpu,cuda")
        if device == "cuda" and not torch.cuda.is_available():
            raise ValueError("--devices cuda: torch sees no CUDA device")
    return devices


def run_train(args) -> int:
    """The `train` subcommand: updates/s and collection env steps/s of each preset, derived numbers."""
    import torch
    from mjland.agent.config import preset
    from mjland.agent.ddpg import DDPG
    from mjland.agent.buffer import ImageReplay
    from mjland.sim.sensors import SENSOR_SIZE
    from mjland.tasks import STATE_SIZE

    command = command_line()
    try:
        devices = train_devices(args.devices)
        batch_sizes = [int(b) for b in args.batch_sizes.split(",") if b.strip()]
        thread_counts = [int(t) for t in args.threads.split(",") if t.strip()]
        if any(t < 1 for t in thread_counts):
            raise ValueError(f"--threads {args.threads}: thread counts must be >= 1")
        configs = {name: preset(name) for name in dict.fromkeys(n.strip() for n in args.presets.split(",") if n.strip())}
        if not configs:
            raise ValueError("--presets names no preset")
        if args.camera_options and "fast" not in configs:
            raise ValueError("--camera_options compares with fast: add it to --presets")
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.camera_options:
        configs.update({name: dataclasses.replace(configs["fast"], **options)
                        for name, options in CAMERA_OPTIONS.items()})
    for config in configs.values():         # the default batch size is needed for the prediction
        if config.batch_size not in batch_sizes:
            batch_sizes.append(config.batch_size)
    batch_sizes = sorted(set(batch_sizes))
    threads = torch.get_num_threads()
    thread_counts = thread_counts or [threads]
    n_configs = len(devices) * len(configs) * (len(batch_sizes) + 1) * len(thread_counts)
    print(f"Measuring {n_configs} configurations on {', '.join(devices)}, {args.rounds} interleaved rounds x "
          f"{args.seconds} s (~{n_configs * args.rounds * args.seconds:.0f} s) after filling the replays ...")
    print(f"torch {torch.__version__}, torch.get_num_threads() = {threads} by default; measured with "
          f"{', '.join(map(str, thread_counts))} thread(s)", flush=True)

    probe = mjland.load(TASK, state=True)
    action_spec = probe.action_spec()
    probe.close()
    capacity = max(c.replay_capacity for c in configs.values())
    keep = dict(state_dim=STATE_SIZE, sensor_dim=SENSOR_SIZE if any(c.actor_sensors for c in configs.values()) else 0,
                label_dim=len(action_spec.minimum) if any(c.expert_labels for c in configs.values()) else 0)
    replay = ImageReplay(capacity, **keep)
    demos = ImageReplay(max(2 * DEMO_FILL, max(c.demo_episodes for c in configs.values()) * 600), **keep)
    fill_start = time.perf_counter()
    fill_replays(replay, demos)
    fill_s = time.perf_counter() - fill_start

    def runner_name(device, what, count):
        return f"{device} {what}" + (f" {count}t" if len(thread_counts) > 1 else "")

    rng = np.random.default_rng(0)
    runners, closers, keys = {}, [], {}
    for device in devices:
        agents = {name: DDPG(config, action_spec, STATE_SIZE, device=device, seed=0) for name, config in configs.items()}
        for batch_size in batch_sizes:          # round order: presets, then thread counts, within each batch size
            for name, config in configs.items():
                for count in thread_counts:
                    key = runner_name(device, f"update {name} b{batch_size}", count)
                    update = make_update(agents[name], config, batch_size, replay, demos, rng)
                    runners[key] = with_threads(count, update)
                    keys[key] = dict(device=device, measurement="updates", preset=name, batch_size=batch_size,
                                     threads=count)
        for i, name in enumerate(configs):
            for count in thread_counts:
                key = runner_name(device, f"collect {name}", count)
                step, close = make_collect(agents[name], seed=1 + i)
                runners[key] = with_threads(count, step)
                closers.append(close)
                keys[key] = dict(device=device, measurement="collect env steps", preset=name, batch_size=None,
                                 threads=count)
    start = time.perf_counter()
    results = summarise_samples(interleave(runners, args.seconds, args.rounds))
    measure_s = time.perf_counter() - start
    for close in closers:
        close()
    for label, entry in results.items():
        entry.update(keys[label])

    def rate(device, measurement, name, batch_size=None):   # the derived numbers: the first thread count's
        what = f"update {name} b{batch_size}" if measurement == "update" else f"collect {name}"
        return results[runner_name(device, what, thread_counts[0])]

    info = dict(machine(), torch=torch.__version__, torch_threads=threads,
                cuda=torch.cuda.get_device_name(0) if "cuda" in devices else "not used")
    torch.set_num_threads(threads)
    print()
    print(markdown_table(
        ("device", "measurement", "preset", "batch", "threads", "per s median", "range", "ms each"),
        [(e["device"], e["measurement"], e["preset"], e["batch_size"] or "-", e["threads"], f"{e['median']:.1f}",
          f"{e['min']:.1f}-{e['max']:.1f}", f"{e['ms_per_step']:.2f}") for e in results.values()]))
    print()
    if len(thread_counts) > 1:
        for device in devices:
            for name, config in configs.items():
                first, *others = (results[runner_name(device, f"update {name} b{config.batch_size}", count)]
                                  ["ms_per_step"] for count in thread_counts)
                print(f"{name} update (batch {config.batch_size}, {device}): "
                      + ", ".join(f"{count} threads {ms / first:.2f}x the ms of {thread_counts[0]}"
                                  for count, ms in zip(thread_counts[1:], others)))
        print()
    derived = {}
    for device in devices:
        d = derived[device] = dict(ratio={}, predicted={})
        if {"fast", "paper"} <= set(configs):
            print_goal(d, device, batch_sizes, rate)
        if args.camera_options:
            d["camera_options"] = {}
            for name in CAMERA_OPTIONS:
                update, collect = (rate(device, m, name, GOAL_BATCH if m == "update" else None)["ms_per_step"]
                                   / rate(device, m, "fast", GOAL_BATCH if m == "update" else None)["ms_per_step"]
                                   for m in ("update", "collect"))
                d["camera_options"][name] = dict(update=update, collect=collect)
                print(f"{name} / fast ({device}): {update:.2f}x the ms per update (batch {GOAL_BATCH}), "
                      f"{collect:.2f}x per collection step")
        print(f"predicted end-to-end training ({device}), derived from the collect and update rows, not measured: "
              f"1 / (t_collect + t_update / update_every)")
        for name, config in configs.items():
            t_collect = rate(device, "collect", name)["ms_per_step"]
            t_update = rate(device, "update", name, config.batch_size)["ms_per_step"]
            predicted = 1000.0 / (t_collect + t_update / config.update_every)
            d["predicted"][name] = predicted
            print(f"  {name:5s} (batch {config.batch_size}, update_every {config.update_every}): "
                  f"1 / ({t_collect:.2f} + {t_update:.2f} / {config.update_every}) ms = {predicted:.1f} env steps/s")
    per = replay.bytes_per_transition
    print(f"replay: {per} B per transition (state_dim {STATE_SIZE}) = {per * 100_000 / 1e6:.1f} MB "
          f"({per * 100_000 / 2 ** 30:.2f} GiB) per 100k transitions")
    print(f"data: replay {len(replay)} + demo replay {len(demos)} transitions rendered from {TASK} (state=True) "
          f"under uniform random actions ({fill_s:.1f} s); a preset with demonstrations samples batch - batch//4 "
          f"from the replay and batch//4 from the demo replay; sampling is inside the timed update; collection = act(explore=True) "
          f"+ env.step + replay.add, resets counted; measured {measure_s:.0f} s")
    print_machine(info, command)
    if args.json:
        write_json(args.json, dict(command=command, machine=info, task=TASK, seconds=args.seconds,
                                   rounds=args.rounds, batch_sizes=batch_sizes, devices=devices,
                                   replay_bytes_per_transition=per, replay_fill=len(replay),
                                   demo_fill=len(demos), results=results, derived=derived))
    return 0


def print_goal(derived: dict, device: str, batch_sizes, rate) -> None:
    """The fast / paper ratios of updates/s and the speed goal into `derived` and printed."""
    ratios = []
    for batch_size in batch_sizes:
        fast, paper = (rate(device, "update", n, batch_size)["median"] for n in ("fast", "paper"))
        derived["ratio"][batch_size] = fast / paper
        ratios.append(f"batch {batch_size}: {fast:.1f} / {paper:.1f} = {fast / paper:.2f}x")
    print(f"fast / paper updates/s ({device}): " + "; ".join(ratios))
    fast, paper = (rate(device, "update", n, GOAL_BATCH)["median"] for n in ("fast", "paper"))
    ok_rate, ok_ratio = fast >= GOAL_UPDATES_PER_S, fast >= GOAL_RATIO * paper
    derived["goal"] = dict(fast=fast, paper=paper, ratio=fast / paper, passed=ok_rate and ok_ratio)
    print(f"goal ({device}, batch {GOAL_BATCH}): {'PASS' if ok_rate and ok_ratio else 'FAIL'}: fast {fast:.1f} "
          f"updates/s {'>=' if ok_rate else '<'} {GOAL_UPDATES_PER_S:.0f} [{'PASS' if ok_rate else 'FAIL'}], "
          f"fast/paper {fast / paper:.2f}x {'>=' if ok_ratio else '<'} {GOAL_RATIO:.0f}x "
          f"[{'PASS' if ok_ratio else 'FAIL'}]")


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--presets", default=",".join(TRAIN_PRESETS),
                        help="comma-separated agent presets (the fast/paper ratio and goal need both)")
    parser.add_argument("--batch_sizes", default="32,64,128", help="comma-separated batch sizes (64 is always added)")
    parser.add_argument("--seconds", type=float, default=2.0, help="seconds per configuration per round")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--devices", default="auto", help="auto (cpu, and cuda when available), cpu, cuda or cpu,cuda")
    parser.add_argument("--camera_options", action="store_true",
                        help="also measure fast with augment_tone 0.5, with normalise_image and with augment_pad 4")
    parser.add_argument("--threads", default="",
                        help="comma-separated torch CPU thread counts, interleaved (default: torch's default); "
                             "the derived numbers use the first")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")


def with_threads(count: int, step):
    """`step` run with `count` torch CPU threads."""
    import torch

    def threaded():
        if torch.get_num_threads() != count:
            torch.set_num_threads(count)
        return step()
    return threaded


# -- collect: collection with env workers, and the training loop against the learner's bound ------

COLLECT_PRESET = "recipe"   # its networks and update_every; the warm start is left out (see run_collect)


def make_worker_collection(count: int, seed: int):
    """One round of `count` env workers flown with uniform random actions, their episodes buffered in
    `Lane`s and added whole to a replay, as `Trainer._worker_loop` collects; returns (round, close)
    where round() returns the env steps it made."""
    from mjland.agent.buffer import ImageReplay
    from mjland.agent.noise import OrnsteinUhlenbeck
    from mjland.tasks import STATE_SIZE
    from mjland.training import workers
    from mjland.weather import CALM
    pool = workers.EnvWorkers([workers.WorkerSpec(TASK, workers.seeds(seed, i)[0], CALM, perturb=True, labels=False)
                               for i in range(count)])
    spec = mjland.load(TASK).action_spec()
    rng = np.random.default_rng(seed)
    lanes = [workers.Lane(OrnsteinUhlenbeck(len(spec.minimum), rng), 1) for _ in range(count)]
    replay = ImageReplay(20_000, state_dim=STATE_SIZE)
    for lane, start in zip(lanes, pool.begin()):
        lane.begin(start)

    def collection_round():
        actions = [rng.uniform(spec.minimum, spec.maximum).astype(np.float32) for _ in lanes]
        pool.send_actions(actions)
        for episode in map(workers.Lane.record, lanes, actions, pool.receive()):
            if episode is not None:
                episode.into(replay, labelled=False)
        return count
    return collection_round, pool.close


def _independent_env(connection) -> None:
    """A bench process: flies `make_env_direct` for the seconds it is sent and replies its steps/s (None stops it)."""
    step, close = make_env_direct(None)
    while (seconds := connection.recv()) is not None:
        steps, elapsed, _ = timed_loop(step, seconds)
        connection.send(steps / elapsed)
    close()


def make_independent_envs(count: int):
    """`count` processes each flying its own env, no learner: what the machine gives `count` env processes at
    once; returns (measure, close) where measure(seconds) returns their env steps/s together."""
    import multiprocessing
    context = multiprocessing.get_context("spawn")
    pipes = [context.Pipe() for _ in range(count)]
    processes = [context.Process(target=_independent_env, args=(theirs,), daemon=True) for _, theirs in pipes]
    for process in processes:
        process.start()

    def measure(seconds):
        for ours, _ in pipes:
            ours.send(seconds)
        return sum(ours.recv() for ours, _ in pipes)

    def close():
        for (ours, _), process in zip(pipes, processes):
            ours.send(None)
            process.join()
    return measure, close


def timed_env_steps(collection_round, seconds: float) -> float:
    """Env steps/s of `collection_round()` (which returns its env steps) called for about `seconds`."""
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        steps += collection_round()
    return steps / (time.perf_counter() - start)


def episode_clock():
    """A quiet `Progress` that also records (time, step, updates) at every training episode end: the
    loop's rate between its first and last episode end leaves out the run's start (worker processes,
    first frames) and its closing validation."""
    import io
    from mjland.training.progress import Progress

    class EpisodeClock(Progress):
        def __init__(self):
            super().__init__(1, stream=io.StringIO(), interactive=False)
            self.marks = []

        def update(self, step, updates, wall):
            self.marks.append((time.perf_counter(), step, updates))

        def rates(self) -> tuple:
            """(env steps/s, updates/s, env steps) between the first and the last episode end."""
            if len(self.marks) < 2:
                raise ValueError(f"only {len(self.marks)} training episode(s) ended: give more --train_steps")
            (t0, s0, u0), (t1, s1, u1) = self.marks[0], self.marks[-1]
            return (s1 - s0) / (t1 - t0), (u1 - u0) / (t1 - t0), s1 - s0
    return EpisodeClock()


def train_round(num_envs: int, steps: int, threads: int, seed: int, workdir: str):
    """A `mjland.training.train` run of `steps` env steps; returns (trainer, env steps/s, updates/s, the env
    steps these rates were measured over)."""
    from mjland.agent.config import preset
    from mjland.training import trainer
    from mjland.training.settings import RunSettings
    config = preset(COLLECT_PRESET, demo_episodes=0, bc_pretrain_updates=0, dagger_iterations=0)
    settings = RunSettings(task=TASK, agent=COLLECT_PRESET, steps=steps, seed=seed, threads=threads,
                           eval_every=10 * steps, eval_episodes=1, checkpoint_every=10 * steps,
                           resume_files=False, num_envs=num_envs)
    clock = episode_clock()
    run = trainer.train(settings, config, os.path.join(workdir, f"n{num_envs}-seed{seed}"), progress=clock)
    return (run, *clock.rates())


def learner_updates_per_s(run, seconds: float) -> float:
    """`DDPG.update` on batches sampled as `Trainer._update` samples them, from `run`'s own replay and agent."""
    config, rng = run.config, np.random.default_rng(0)
    updates, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        run.agent.update(run.replay.sample(config.batch_size, rng, config.n_step, config.gamma, config.frame_stack))
        updates += 1
    return updates / (time.perf_counter() - start)


def load_average() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "unknown"


def run_collect(args) -> int:
    """The `collect` subcommand: collection with 1 and 2 env workers, the training loop with --num_envs 1
    and 2, and the learner's own bound, in interleaved rounds."""
    import tempfile
    import torch
    command = command_line()
    bad = [f"--{name} must be > 0, got {getattr(args, name)}"
           for name in ("seconds", "train_steps", "rounds", "threads") if not getattr(args, name) > 0]
    if bad:
        print(f"error: {'; '.join(bad)}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    print(f"{args.rounds} interleaved rounds: collection with 1 and 2 workers ({args.seconds} s each), training "
          f"runs of {args.train_steps} env steps with --num_envs 1 and 2, the learner alone ({args.seconds} s); "
          f"{COLLECT_PRESET} preset without its warm start, {args.threads} torch thread(s); load average "
          f"{load_average()}", flush=True)
    collections = {count: make_worker_collection(count, seed=count) for count in (1, 2)}
    independent = {count: make_independent_envs(count) for count in (1, 2)}
    samples = {key: [] for key in ("collect 1", "collect 2", "independent 1", "independent 2", "train 1", "train 2",
                                   "updates 1", "updates 2", "learner updates", "window 1", "window 2")}
    loads = [load_average()]
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mjland-bench-") as workdir:
        for count, (collection_round, _) in collections.items():
            timed_env_steps(collection_round, 0.5)   # first frames, caches
            independent[count][0](0.5)
        for round_ in range(args.rounds):
            for count, (collection_round, _) in collections.items():
                samples[f"collect {count}"].append(timed_env_steps(collection_round, args.seconds))
                samples[f"independent {count}"].append(independent[count][0](args.seconds))
            for num_envs in (1, 2):
                run, steps_per_s, updates_per_s, window = train_round(num_envs, args.train_steps, args.threads, round_,
                                                                      workdir)
                samples[f"train {num_envs}"].append(steps_per_s)
                samples[f"updates {num_envs}"].append(updates_per_s)
                samples[f"window {num_envs}"].append(window)
                if num_envs == 1:
                    samples["learner updates"].append(learner_updates_per_s(run, args.seconds))
            loads.append(load_average())
            print(f"round {round_ + 1}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in samples.items())
                  + f"; load average {loads[-1]}", flush=True)
    for _, close in (*collections.values(), *independent.values()):
        close()
    update_every = run.config.update_every
    median = {key: statistics.median(values) for key, values in samples.items()}
    bound = median["learner updates"] * update_every
    per_round = [u * update_every for u in samples["learner updates"]]
    ratios = dict(
        collect=[b / a for a, b in zip(samples["collect 1"], samples["collect 2"])],
        independent=[b / a for a, b in zip(samples["independent 1"], samples["independent 2"])],
        train_2=[t / b for t, b in zip(samples["train 2"], per_round)],
        train_1=[t / b for t, b in zip(samples["train 1"], per_round)])
    print()
    print(markdown_table(
        ("measurement", "env steps/s median", "range", "per round"),
        [(name, f"{median[key]:.1f}", f"{min(samples[key]):.1f}-{max(samples[key]):.1f}",
          ", ".join(f"{v:.1f}" for v in samples[key]))
         for name, key in (("collection alone, 1 worker (random actions)", "collect 1"),
                           ("collection alone, 2 workers (random actions)", "collect 2"),
                           ("reference: 1 env process alone (fixed action, no learner)", "independent 1"),
                           ("reference: 2 env processes at once (fixed action, no learner)", "independent 2"),
                           ("training loop, --num_envs 1", "train 1"),
                           ("training loop, --num_envs 2", "train 2"))]
        + [(f"learner's bound: updates/s alone x update_every {update_every}", f"{bound:.1f}",
            f"{min(per_round):.1f}-{max(per_round):.1f}", ", ".join(f"{v:.1f}" for v in per_round))]))
    print()
    collect_ratio, train_ratio = statistics.median(ratios["collect"]), statistics.median(ratios["train_2"])
    print(f"collection, 2 workers / 1 worker, per round: {', '.join(f'{r:.2f}' for r in ratios['collect'])}; "
          f"median {collect_ratio:.2f}x (goal >= 1.7x: {'PASS' if collect_ratio >= 1.7 else 'FAIL'}); what the machine "
          f"gave 2 independent env processes over 1, per round: {', '.join(f'{r:.2f}' for r in ratios['independent'])}"
          f"; median {statistics.median(ratios['independent']):.2f}x")
    print(f"training loop / learner's bound, per round: --num_envs 2 {', '.join(f'{r:.2f}' for r in ratios['train_2'])}"
          f" (median {train_ratio:.2f}, goal >= 0.90: {'PASS' if train_ratio >= 0.9 else 'FAIL'}); --num_envs 1 "
          f"{', '.join(f'{r:.2f}' for r in ratios['train_1'])} (median {statistics.median(ratios['train_1']):.2f})")
    print(f"updates per env step in the loop: --num_envs 1 {median['updates 1'] / median['train 1']:.3f}, "
          f"--num_envs 2 {median['updates 2'] / median['train 2']:.3f} (1/update_every = {1 / update_every:.3f})")
    learner_ms = 1000.0 / bound
    serial_ms = {n: 1000.0 / median[f"train {n}"] - learner_ms for n in (1, 2)}
    worker_ms = 1000.0 / median["collect 1"]
    print(f"model, per env step: learner {learner_ms:.2f} ms (its updates), what the loop adds beyond them: "
          f"--num_envs 1 {serial_ms[1]:.2f} ms (the env step itself, in the learner's process), --num_envs 2 "
          f"{serial_ms[2]:.2f} ms (acting, messages, episode bookkeeping); one worker collects in {worker_ms:.2f} ms")
    info = dict(machine(), torch=torch.__version__, torch_threads=args.threads,
                load_average_before_and_after_each_round=loads)
    print(f"measured {time.perf_counter() - started:.0f} s; load average before and after each round: "
          f"{', '.join(loads)}")
    print_machine(info, command)
    if args.json:
        write_json(args.json, dict(command=command, machine=info, task=TASK, preset=COLLECT_PRESET,
                                   seconds=args.seconds, rounds=args.rounds, train_steps=args.train_steps,
                                   update_every=update_every, samples=samples, medians=median,
                                   learner_bound_env_steps_per_s=bound, ratios=ratios,
                                   model_ms_per_env_step=dict(learner=learner_ms, loop_beyond_learner=serial_ms,
                                                              one_worker=worker_ms)))
    return 0


def add_collect_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=6.0, help="seconds of each collection and learner measurement")
    parser.add_argument("--train_steps", type=int, default=600, help="env steps of each training run")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of the learner")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers to FILE")


# name -> (help, add_arguments, run)
SUBCOMMANDS = {
    "env": ("environment steps/s against a bare MuJoCo floor", add_env_arguments, run_env),
    "train": ("agent updates/s and collection env steps/s of the paper and fast presets",
              add_train_arguments, run_train),
    "collect": ("collection with 1 and 2 env workers, the training loop with --num_envs 1 and 2 against the "
                "learner's bound", add_collect_arguments, run_collect),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mjland.bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (help_text, add_arguments, _) in SUBCOMMANDS.items():
        add_arguments(sub.add_parser(name, help=help_text))
    args = parser.parse_args(argv)
    return SUBCOMMANDS[args.command][2](args)


if __name__ == "__main__":
    sys.exit(main())
